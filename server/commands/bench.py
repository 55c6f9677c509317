"""``telerehab bench sim|policy [--json]``: benchmarks that print what they measured."""

from __future__ import annotations

import argparse
import json
from typing import Any


def register(subparsers: Any) -> None:
    """Add the ``bench`` sub-command."""
    p = subparsers.add_parser("bench", help="measure simulation or policy speed")
    p.add_argument("target", choices=["sim", "policy"], help="what to measure")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--repeats", type=int, default=None, help="repetitions (default per target)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the chosen benchmark and print its figures."""
    if args.target == "sim":
        from control.benchmark import format_sim_benchmark, run_sim_benchmark

        result = run_sim_benchmark(repeats=args.repeats or 5)
        text = format_sim_benchmark(result)
    else:
        from policy.benchmark import format_policy_benchmark, run_policy_benchmark

        result = run_policy_benchmark(repeats=args.repeats or 15)
        text = format_policy_benchmark(result)
    print(json.dumps(result, indent=2, default=float) if args.json else text)
    return 0
