"""``telerehab bench sim``: bare MuJoCo stepping vs the full controlled 1 kHz step.

Both figures are CPU-time medians (``time.thread_time``) over interleaved repetitions in
one run, so a noisy shared machine affects both alike. "Bare" is ``mj_step`` of the same
two-arm scene with constant controls; "controlled" is a complete episode of the proposed
method (both impedance controllers, both simulated humans, the momentum observer, the
therapist's pushes, recording and the record's assembly) divided by its steps. A second
bare figure of the scene without the 12 Cartesian site actuators is reported for context.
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
    spec = mujoco.MjSpec.from_file(str(models_dir() / "scene.xml"))
    for actuator in list(spec.actuators):
        if "imp_" in actuator.name:
            spec.delete(actuator)
    return spec.compile()


def run_sim_benchmark(repeats: int = 5, duration: float = 10.0) -> dict[str, Any]:
    """Median steps/s of bare and controlled stepping and their ratio, measured in one run."""
    task = DesiredMotion(named_task("triangle").corners, duration=duration, name="triangle")
    cfg = EpisodeConfig(method="proposed", stage=1, seed=0)
    bed = Testbed(cfg)
    bed.run_episode(task, cfg)  # warm-up: the start snapshot is computed once
    scene, arms_only = load_scene(), _arms_only_scene()
    steps = int(round(duration * 1000)) + 1
    bare, bare_arms, controlled = [], [], []
    for _ in range(repeats):
        bare.append(_bare_steps_per_second(scene, steps))
        bare_arms.append(_bare_steps_per_second(arms_only, steps))
        controlled.append(_controlled_steps_per_second(bed, task, cfg))
    b, ba, c = (statistics.median(x) for x in (bare, bare_arms, controlled))
    return {
        "bare_steps_per_s": b,
        "bare_arms_only_steps_per_s": ba,
        "controlled_steps_per_s": c,
        "ratio": c / b,
        "ratio_vs_arms_only": c / ba,
        "controlled_real_time_factor": c / 1000.0,
        "repeats": repeats,
        "steps_per_repeat": steps,
        "spread_controlled": float(np.std(controlled) / c),
    }


def format_sim_benchmark(result: dict[str, Any]) -> str:
    """Human-readable summary of :func:`run_sim_benchmark`."""
    return "\n".join(
        [
            "bench sim (CPU-time medians, one run)",
            f"  bare mj_step, two-arm scene     {result['bare_steps_per_s']:10.0f} steps/s",
            f"  bare mj_step, arms only         "
            f"{result['bare_arms_only_steps_per_s']:10.0f} steps/s",
            f"  controlled step (full episode)  {result['controlled_steps_per_s']:10.0f} steps/s"
            f"  ({result['controlled_real_time_factor']:.1f}x real time)",
            f"  ratio controlled / bare         {result['ratio']:10.3f}   (goal >= 0.25)",
            f"  ratio controlled / arms-only    {result['ratio_vs_arms_only']:10.3f}",
        ]
    )
