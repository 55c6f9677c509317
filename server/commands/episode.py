"""``telerehab episode``: run one 1 kHz episode on the testbed and summarise it."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from control.config import METHODS, EpisodeConfig
from control.errors import ConfigError
from control.record import EpisodeMeta


def register(subparsers: Any) -> None:
    """Add the ``episode`` sub-command."""
    p = subparsers.add_parser("episode", help="run one simulated therapy episode and summarise it")
    p.add_argument("--task", default="triangle", help="triangle or rectangle (default triangle)")
    p.add_argument("--method", default="proposed", choices=list(METHODS))
    p.add_argument("--stage", type=int, default=1, choices=[1, 2], help="patient recovery stage")
    p.add_argument("--seed", type=int, default=0, help="seed of the patient's force noise")
    p.add_argument("--duration", type=float, default=10.0, help="episode duration [s]")
    p.add_argument("--realtime", action="store_true", help="pace the 1 kHz loop to the wall clock")
    p.add_argument("--json", type=Path, help="write the summary as JSON to this file")
    p.add_argument("--plot", type=Path, help="write a PNG of the X-Y paths and forces")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the episode; returns the exit code (2 for invalid parameters)."""
    from control.episode import Testbed
    from control.tasks import named_task
    from server.therapy.bridge import episode_metrics, task_spec

    try:
        task = named_task(args.task, duration=args.duration)
        cfg = EpisodeConfig(method=args.method, stage=args.stage, seed=args.seed)
    except ConfigError as exc:
        print(f"telerehab episode: {exc}", file=sys.stderr)
        return 2
    start = time.perf_counter()
    record = Testbed(cfg).run_episode(task, cfg, realtime=args.realtime)
    wall = time.perf_counter() - start
    summary = _summary(args, episode_metrics(record, task_spec(task)), record.meta, wall)
    print(_format(summary))
    if args.json:
        args.json.write_text(json.dumps(summary, indent=2))
    if args.plot:
        from server.therapy.figures import plot_episode

        plot_episode(record, task, args.plot)
        print(f"plot: {args.plot}")
    return 0


def _summary(
    args: argparse.Namespace, metrics: dict[str, Any], meta: EpisodeMeta, wall: float
) -> dict[str, Any]:
    return {
        "task": args.task,
        "method": args.method,
        "stage": args.stage,
        "seed": args.seed,
        "metrics": metrics,
        "therapist_interventions": meta.interventions,
        "overruns": meta.overruns,
        "wall_time_s": round(wall, 3),
    }


def _format(s: dict[str, Any]) -> str:
    m = s["metrics"]
    corners = ", ".join(f"{1000 * e:.1f}" for e in m["keypoint_errors"])
    return "\n".join(
        [
            f"episode: {s['task']}, {s['method']}, stage {s['stage']}, seed {s['seed']}",
            f"  M1 mean corrective force     {m['M1']:8.3f} N",
            f"  M2 smoothness (SPARC)        {m['M2']:8.3f}",
            f"  RMS error to x_e             {1000 * m['rms_error']:8.2f} mm",
            f"  key-point error (spatial)    {1000 * m['keypoint_error']:8.2f} mm  [{corners}]",
            f"  key-point error (at time)    {1000 * m['keypoint_error_at_time']:8.2f} mm",
            f"  therapist force mean         {m['therapist_force_mean']:8.3f} N,"
            f" {m['interventions']} force events > 10 N",
            f"  wall time {s['wall_time_s']:.2f} s, overruns {s['overruns']}",
        ]
    )
