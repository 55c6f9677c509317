"""``telerehab bench engines``: the study engines side by side on one quick population.

Runs the same quick population (tuning seed) on the local process pool and then on a local Ray
instance with the same number of CPUs, and reports each engine's throughput in simulated
seconds per wall second -- inside the scheduler, and for Ray also including the start of the
Ray instance -- their ratio, and whether the numbers are identical (they must be).
"""

from __future__ import annotations

import os
import time
from typing import Any


def run_engines_benchmark(patients: int = 4, workers: int | None = None) -> dict[str, Any]:
    """Measure both engines on ``patients`` quick-protocol patients."""
    from server.therapy.study.protocol import StudyConfig

    cpus = workers or os.cpu_count() or 1
    base = StudyConfig.quick(population=patients, workers=cpus)
    out: dict[str, Any] = {"patients": patients, "workers": cpus, "load_before": _load()}
    local = _measure(base)
    remote = _measure(StudyConfig.quick(population=patients, workers=cpus, engine="ray"))
    out |= {"local": local, "ray": remote, "load_after": _load()}
    out["ray_over_local"] = round(remote["sim_s_per_wall_s"] / local["sim_s_per_wall_s"], 3)
    out["ray_over_local_after_start"] = round(
        remote["sim_s_per_wall_s_after_start"] / local["sim_s_per_wall_s"], 3
    )
    out["ray_over_local_to_results"] = round(
        remote["sim_s_per_wall_s_to_results"] / local["sim_s_per_wall_s_to_results"], 3
    )
    out["identical"] = local.pop("numbers") == remote.pop("numbers")
    return out


def _measure(config: Any) -> dict[str, Any]:
    from server.therapy.study.scheduler import StudyScheduler

    start = time.perf_counter()
    outcome = StudyScheduler(config).run()
    wall = time.perf_counter() - start
    numbers = [{k: v for k, v in run.items() if k != "node"} for run in outcome.runs]
    start = outcome.profile.get("ray_start", 0.0)
    stop = outcome.profile.get("ray_stop", 0.0)  # after the results: Ray's shutdown
    return {
        "wall_s": round(wall, 2),
        "start_s": round(start, 2),
        "stop_s": round(stop, 2),
        "simulated_s": round(outcome.sim_seconds, 1),
        "sim_s_per_wall_s": round(outcome.sim_seconds / wall, 2),
        "sim_s_per_wall_s_after_start": round(outcome.sim_seconds / (wall - start), 2),
        "sim_s_per_wall_s_to_results": round(outcome.sim_seconds / (wall - stop), 2),
        "numbers": numbers,
    }


def _load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def format_engines_benchmark(result: dict[str, Any]) -> str:
    """Human-readable report."""
    lines = [
        f"quick protocol, {result['patients']} patients (tuning seed), {result['workers']} CPUs; "
        f"load {result['load_before']} -> {result['load_after']}"
    ]
    for name in ("local", "ray"):
        r = result[name]
        extra = (
            f" (incl. starting Ray: {r['start_s']:.1f} s, stopping it: {r['stop_s']:.1f} s)"
            if name == "ray"
            else ""
        )
        lines.append(
            f"  {name:5}  {r['wall_s']:7.1f} s wall  {r['sim_s_per_wall_s']:6.2f} simulated s "
            f"per wall s{extra}"
        )
    lines.append(
        f"  ray / local throughput {result['ray_over_local']:.3f} "
        f"({result['ray_over_local_to_results']:.3f} until the results, without Ray's "
        f"shutdown; {result['ray_over_local_after_start']:.3f} after Ray has started); "
        f"identical numbers: {result['identical']}"
    )
    return "\n".join(lines)
