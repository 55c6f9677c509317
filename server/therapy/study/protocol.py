"""The paper's experimental protocol as a list of runs with dependencies.

For each task (triangle, rectangle):
  Stage 1 (red band, simulated therapist): ``proposed``, ``baseline1``, ``baseline2``, and the
    ablation ``proposed`` with the paper-literal via-point covariance (``variant``
    ``paper_literal``, reported, not asserted);
  then the PLS skill model is fitted on the Stage-1 ``proposed`` run's skill dataset;
  Stage 2 (blue band, no therapist): ``reproduced`` (via-points from the PLS model) and
    ``baseline1`` for comparison.
Seeds: one study seed; every episode's noise seed derives from (seed, stage, iteration,
episode) (:func:`server.therapy.algorithm.episode_seed`), so methods of a stage share their noise
and the results do not depend on how runs are scheduled.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import policy
from control.config import EpisodeConfig
from control.tasks import NAMED_TASKS, named_task
from control.types import METHODS, Method
from server.therapy.algorithm import TherapyPlan, policy_config

STAGE1_METHODS: tuple[Method, ...] = ("proposed", "baseline1", "baseline2")
STAGE2_METHODS: tuple[Method, ...] = ("reproduced", "baseline1")
QUICK_ITERATIONS, QUICK_EPISODES = 3, 2


@dataclass(frozen=True)
class StudyConfig:
    """Parameters of one study (all in one place; written to results.json)."""

    tasks: tuple[str, ...] = ("triangle", "rectangle")
    methods: tuple[Method, ...] = METHODS
    stages: tuple[int, ...] = (1, 2)
    iterations: int = 10
    episodes: int = 5
    seed: int = 0
    ablation: bool = True
    workers: int = field(default_factory=lambda: os.cpu_count() or 1)
    duration: float = 10.0  # episode duration [s]
    figure_iterations: tuple[int, ...] = (1, 3, 6, 9)  # 1-based, as in the paper's figures

    def __post_init__(self) -> None:
        _check_subset("task", self.tasks, tuple(NAMED_TASKS))
        _check_subset("method", self.methods, METHODS)
        _check_subset("stage", self.stages, (1, 2))
        if "reproduced" in self.methods and 2 in self.stages:
            if "proposed" not in self.methods or 1 not in self.stages:
                raise ValueError(
                    "method 'reproduced' (Stage 2) needs the Stage-1 'proposed' run for its "
                    "skill model; add proposed to --methods and 1 to --stages"
                )
            min_rows = policy.PLSConfig().min_rows
            if self.iterations < min_rows:
                raise ValueError(
                    f"method 'reproduced' needs a skill model fitted on >= {min_rows} Stage-1 "
                    f"iterations; got iterations = {self.iterations}"
                )
        if not (1 <= self.iterations <= 100 and 1 <= self.episodes <= 50):
            raise ValueError("iterations must be in [1, 100] and episodes in [1, 50]")
        if self.workers < 1:
            raise ValueError(f"workers = {self.workers}; use 1 or more")

    @classmethod
    def quick(cls, **overrides: object) -> StudyConfig:
        """A reduced protocol (3 iterations x 2 episodes) that still runs every method/stage."""
        base = {"iterations": QUICK_ITERATIONS, "episodes": QUICK_EPISODES}
        return cls(**{**base, **overrides})  # type: ignore[arg-type]

    def to_dict(self) -> dict[str, object]:
        """JSON-ready parameters."""
        return {
            "tasks": list(self.tasks),
            "methods": list(self.methods),
            "stages": list(self.stages),
            "iterations": self.iterations,
            "episodes": self.episodes,
            "seed": self.seed,
            "ablation": self.ablation,
            "workers": self.workers,
            "duration": self.duration,
            "figure_iterations": list(self.figure_iterations),
        }


def _check_subset(what: str, values: tuple[object, ...], known: tuple[object, ...]) -> None:
    bad = [v for v in values if v not in known]
    if bad or not values:
        listed = ", ".join(str(k) for k in known)
        raise ValueError(f"unknown {what} {bad or 'list (empty)'}; known: {listed}")


@dataclass(frozen=True)
class RunSpec:
    """One arm of the study: a task, a method, a stage and a policy variant."""

    task: str
    method: Method
    stage: int
    variant: str = "default"

    @property
    def key(self) -> str:
        """Stable identifier, e.g. ``triangle/proposed/s1/default``."""
        return f"{self.task}/{self.method}/s{self.stage}/{self.variant}"

    @property
    def depends_on(self) -> str | None:
        """Key of the run whose skill model this run needs (``reproduced`` only)."""
        if self.method != "reproduced":
            return None
        return RunSpec(self.task, "proposed", 1).key


def study_runs(config: StudyConfig) -> list[RunSpec]:
    """Every run of the protocol, in a stable order."""
    runs: list[RunSpec] = []
    for task in config.tasks:
        if 1 in config.stages:
            runs += [RunSpec(task, m, 1) for m in STAGE1_METHODS if m in config.methods]
            if config.ablation and "proposed" in config.methods:
                runs.append(RunSpec(task, "proposed", 1, "paper_literal"))
        if 2 in config.stages:
            runs += [RunSpec(task, m, 2) for m in STAGE2_METHODS if m in config.methods]
    return runs


def therapy_plan(
    spec: RunSpec, config: StudyConfig, skill_model: policy.SkillModel | None = None
) -> TherapyPlan:
    """The TherapyPlan of one run."""
    return TherapyPlan(
        task=named_task(spec.task, duration=config.duration),
        method=spec.method,
        stage=spec.stage,
        iterations=config.iterations,
        episodes=config.episodes,
        seed=config.seed,
        episode=EpisodeConfig(),
        policy_config=policy_config(spec.variant),
        skill_model=skill_model,
    )
