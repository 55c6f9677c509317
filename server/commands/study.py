"""``telerehab study``: the paper's experiment, headless, with figures and a results file."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from control.types import METHODS


def register(subparsers: Any) -> None:
    """Add the ``study`` sub-command."""
    p = subparsers.add_parser("study", help="run the paper's experiment (Algorithm 1 + baselines)")
    p.add_argument("--tasks", default="triangle,rectangle", help="comma list: triangle,rectangle")
    p.add_argument(
        "--methods",
        default=",".join(METHODS),
        help=f"comma list of {', '.join(METHODS)}",
    )
    p.add_argument("--stages", default="1,2", help="comma list of 1, 2")
    p.add_argument("--iterations", type=int, default=None, help="therapy iterations I (10)")
    p.add_argument("--episodes", type=int, default=None, help="episodes per iteration J (5)")
    p.add_argument(
        "--quick", action="store_true", help="reduced protocol: 3 iterations x 2 episodes"
    )
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--seed", type=int, default=0, help="study seed")
    p.add_argument("--no-ablation", action="store_true", help="skip the paper-literal ablation")
    p.add_argument(
        "--figures-only", action="store_true", help="re-render figures from OUT/results.json"
    )
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the study (or only redraw its figures); exit code 2 for bad parameters."""
    from server.therapy.study.claims import check_claims, format_claims, observations
    from server.therapy.study.figures import render_all
    from server.therapy.study.results import summary_table

    if args.figures_only:
        results = json.loads((args.out / "results.json").read_text())
    else:
        try:
            config = _config(args)
        except ValueError as exc:
            print(f"telerehab study: {exc}", file=sys.stderr)
            return 2
        results = _run_study(config, args.out)
    paths = render_all(results, args.out)
    print(summary_table(results))
    print("\nclaims (spatial key-point errors):")
    print(format_claims(check_claims(results)))
    print("\nobservations (not asserted):")
    print(observations(results))
    timing = results.get("timing", {})
    if timing:
        print(
            f"\nwall time {timing['wall_time_s']:.1f} s on {timing['workers']} workers; "
            f"{timing['simulated_s']:.0f} simulated s, {timing['sim_s_per_wall_s']:.1f} "
            "simulated s per wall s"
        )
    print(f"outputs: {args.out}/results.json, episodes.csv, {len(paths)} figures")
    return 0


def _config(args: argparse.Namespace) -> Any:
    from server.therapy.study.protocol import QUICK_EPISODES, QUICK_ITERATIONS, StudyConfig

    iterations = args.iterations or (QUICK_ITERATIONS if args.quick else 10)
    episodes = args.episodes or (QUICK_EPISODES if args.quick else 5)
    kwargs: dict[str, Any] = {
        "tasks": _split(args.tasks),
        "methods": _split(args.methods),
        "stages": tuple(int(s) for s in _split(args.stages)),
        "iterations": iterations,
        "episodes": episodes,
        "seed": args.seed,
        "ablation": not args.no_ablation,
    }
    if args.workers is not None:
        kwargs["workers"] = args.workers
    return StudyConfig(**kwargs)


def _split(text: str) -> tuple[str, ...]:
    return tuple(part.strip() for part in text.split(",") if part.strip())


def _run_study(config: Any, out: Path) -> dict[str, Any]:
    from tqdm import tqdm

    from server.therapy.study.results import build_results, write_outputs
    from server.therapy.study.scheduler import StudyScheduler

    scheduler = StudyScheduler(config)
    with tqdm(total=scheduler.total_episodes, unit="episode", desc="study", file=sys.stderr) as bar:
        scheduler.progress = bar.update
        outcome = scheduler.run()
    results = build_results(config, outcome)
    write_outputs(results, out)
    return results
