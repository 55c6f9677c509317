"""``telerehab bench sim``: bare MuJoCo stepping vs the full controlled 1 kHz step.

All figures are CPU-time medians (``time.thread_time``) over interleaved repetitions in
one run, so a noisy shared machine affects them alike. "Bare" is ``mj_step`` of the same
two-arm physics the loop steps (``load_scene(visual=False)``: no visual geoms) with constant
controls; "controlled" is a complete episode of the proposed method (both impedance
controllers, both simulated humans, the momentum observer, the therapist's pushes, recording
and the record's assembly) divided by its steps, and the same for baseline 1 (its stiffness
schedule) and baseline 2 (the observer run live, its estimate transmitted), the study's other
episodes. A second bare figure of the scene without the 12 Cartesian site actuators is
reported for context.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import mujoco
import numpy as np

from control.config import EpisodeConfig
from control.episode import Testbed
from control.scene import load_scene, models_dir
from control.tasks import DesiredMotion, named_task
from control.types import Method

#: the methods whose controlled step is measured (proposed first: the headline ratio)
MEASURED: tuple[Method, ...] = ("proposed", "baseline1", "baseline2")


def _bare_steps_per_second(model: mujoco.MjModel, steps: int) -> float:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)
    data.ctrl[-14:] = data.qfrc_bias[:14]  # hold against gravity; constant from here on
    start = time.thread_time()
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return steps / (time.thread_time() - start)


def _controlled_steps_per_second(bed: Testbed, task: DesiredMotion, cfg: EpisodeConfig) -> float:
    start = time.thread_time()
    record = bed.run_episode(task, cfg)
    return record.n_samples / (time.thread_time() - start)


def _arms_only_scene() -> mujoco.MjModel:
    """The physics scene without the 12 Cartesian site actuators (and without geoms)."""
    spec = mujoco.MjSpec.from_file(str(models_dir() / "scene.xml"))
    for actuator in list(spec.actuators):
        if "imp_" in actuator.name:
            spec.delete(actuator)
    for geom in list(spec.geoms):
        spec.delete(geom)
    return spec.compile()


def run_sim_benchmark(repeats: int = 5, duration: float = 10.0) -> dict[str, Any]:
    """Median steps/s of bare and controlled stepping and their ratio, measured in one run."""
    task = DesiredMotion(named_task("triangle").corners, duration=duration, name="triangle")
    configs = {m: EpisodeConfig(method=m, stage=1, seed=0) for m in MEASURED}
    bed = Testbed(configs["proposed"])
    for cfg in configs.values():
        bed.run_episode(task, cfg)  # warm-up: the start snapshot is computed once
    scene, arms_only = load_scene(visual=False), _arms_only_scene()
    steps = int(round(duration * 1000)) + 1
    bare, bare_arms = [], []
    controlled: dict[str, list[float]] = {m: [] for m in MEASURED}
    for _ in range(repeats):
        bare.append(_bare_steps_per_second(scene, steps))
        bare_arms.append(_bare_steps_per_second(arms_only, steps))
        for method, cfg in configs.items():
            controlled[method].append(_controlled_steps_per_second(bed, task, cfg))
    b, ba = statistics.median(bare), statistics.median(bare_arms)
    per_method = {m: statistics.median(v) for m, v in controlled.items()}
    c = per_method["proposed"]
    return {
        "bare_steps_per_s": b,
        "bare_arms_only_steps_per_s": ba,
        "controlled_steps_per_s": c,
        "controlled_by_method_steps_per_s": per_method,
        "ratio": c / b,
        "ratio_vs_arms_only": c / ba,
        "controlled_real_time_factor": c / 1000.0,
        "repeats": repeats,
        "steps_per_repeat": steps,
        "spread_controlled": float(np.std(controlled["proposed"]) / c),
    }


def format_sim_benchmark(result: dict[str, Any]) -> str:
    """Human-readable summary of :func:`run_sim_benchmark`."""
    return "\n".join(
        [
            "bench sim (CPU-time medians, one run; bare: the physics the loop steps)",
            f"  bare mj_step, two-arm scene     {result['bare_steps_per_s']:10.0f} steps/s",
            f"  bare mj_step, arms only         "
            f"{result['bare_arms_only_steps_per_s']:10.0f} steps/s",
            f"  controlled step (full episode)  {result['controlled_steps_per_s']:10.0f} steps/s"
            f"  ({result['controlled_real_time_factor']:.1f}x real time)",
            f"  ratio controlled / bare         {result['ratio']:10.3f}   (goal >= 0.25)",
            f"  ratio controlled / arms-only    {result['ratio_vs_arms_only']:10.3f}",
            *(
                f"  controlled step, {method:10}     {rate:10.0f} steps/s"
                f"  ({1e6 / rate:.1f} us per step)"
                for method, rate in result["controlled_by_method_steps_per_s"].items()
            ),
        ]
    )
