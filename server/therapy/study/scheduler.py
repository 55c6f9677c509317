"""Running the protocol on all cores: episodes in a process pool, therapy loops in the parent.

Each run's iteration submits its J episodes at once; finished episodes are recorded in
episode order (so floating-point sums, hence results, never depend on completion order);
after the J-th the parent runs the policy update and submits the next iteration. When the
Stage-1 ``proposed`` run of a task ends, its skill model is fitted and the task's
``reproduced`` run starts. With ``workers=1`` everything runs in this process, and the
results are identical to a parallel run.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from multiprocessing import get_context
from typing import Any

import numpy as np

import policy
from server.therapy.algorithm import TherapyLoop
from server.therapy.study.jobs import EpisodeJob, EpisodeOutcome, init_worker, run_job
from server.therapy.study.protocol import RunSpec, StudyConfig, study_runs, therapy_plan
from server.therapy.study.traces import iteration_record

Progress = Callable[[int], None]


@dataclass
class _Run:
    spec: RunSpec
    loop: TherapyLoop | None = None
    pending: dict[int, EpisodeOutcome] = field(default_factory=dict)
    iterations: list[dict[str, Any]] = field(default_factory=list)
    traces: list[list[dict[str, Any]]] = field(default_factory=list)
    skill_model: policy.SkillModel | None = None


@dataclass
class StudyOutcome:
    """Per-run iteration records plus timing."""

    runs: list[dict[str, Any]]
    wall_time: float
    sim_seconds: float
    skill_models: dict[str, dict[str, Any]]


class _Inline:
    """A synchronous stand-in for the process pool (workers = 1)."""

    def submit(
        self, fn: Callable[[EpisodeJob], EpisodeOutcome], job: EpisodeJob
    ) -> Future[EpisodeOutcome]:
        fut: Future[EpisodeOutcome] = Future()
        fut.set_result(fn(job))
        return fut

    def shutdown(self) -> None:
        return None


class StudyScheduler:
    """Drives every run of a study to completion."""

    def __init__(self, config: StudyConfig, progress: Progress | None = None) -> None:
        self.config = config
        self.progress = progress or (lambda n: None)
        self.runs = {spec.key: _Run(spec) for spec in study_runs(config)}
        self.futures: set[Future[EpisodeOutcome]] = set()
        self.sim_seconds = 0.0

    @property
    def total_episodes(self) -> int:
        """Episodes the whole study will run."""
        return len(self.runs) * self.config.iterations * self.config.episodes

    def run(self) -> StudyOutcome:
        """Run all runs; returns their iteration records."""
        start = time.perf_counter()
        pool = self._pool()
        try:
            for run in self.runs.values():
                if run.spec.depends_on is None:
                    self._begin(run, None, pool)
            while self.futures:
                done, self.futures = wait(self.futures, return_when=FIRST_COMPLETED)
                for fut in sorted(done, key=lambda f: _order(f.result())):
                    self._collect(fut.result(), pool)
        finally:
            pool.shutdown()
        return StudyOutcome(
            runs=[self._run_record(r) for r in self.runs.values()],
            wall_time=time.perf_counter() - start,
            sim_seconds=self.sim_seconds,
            skill_models={k: _skill_summary(r) for k, r in self.runs.items() if r.skill_model},
        )

    def _pool(self) -> Any:
        if self.config.workers == 1:
            init_worker()
            return _Inline()
        # fork: workers inherit the imported modules (fast start); nothing here holds locks
        ctx = get_context("fork")
        return ProcessPoolExecutor(self.config.workers, mp_context=ctx, initializer=init_worker)

    def _begin(self, run: _Run, skill: policy.SkillModel | None, pool: Any) -> None:
        run.loop = TherapyLoop(therapy_plan(run.spec, self.config, skill))
        self._submit_iteration(run, pool)

    def _submit_iteration(self, run: _Run, pool: Any) -> None:
        assert run.loop is not None
        plotted = run.loop.iteration + 1 in self.config.figure_iterations
        for req in run.loop.iteration_requests():
            job = EpisodeJob(
                run.spec.key,
                req.iteration,
                req.episode,
                run.loop.plan.task,
                req.config,
                req.reference,
                plotted,
            )
            self.futures.add(pool.submit(run_job, job))

    def _collect(self, outcome: EpisodeOutcome, pool: Any) -> None:
        run = self.runs[outcome.run]
        run.pending[outcome.episode] = outcome
        self.sim_seconds += outcome.sim_seconds
        self.progress(1)
        if len(run.pending) < self.config.episodes:
            return
        self._finish_iteration(run, pool)

    def _finish_iteration(self, run: _Run, pool: Any) -> None:
        loop = run.loop
        assert loop is not None
        outcomes = [run.pending[j] for j in sorted(run.pending)]
        run.pending = {}
        for o in outcomes:
            loop.record_outcome(policy.Demonstration(o.t, o.x, o.f_therapist), o.metrics)
        result = loop.finish_iteration()
        traces = [o.trace for o in outcomes if o.trace is not None]
        run.iterations.append(iteration_record(result, loop, traces))
        if not loop.done:
            self._submit_iteration(run, pool)
            return
        self._on_run_done(run, pool)

    def _on_run_done(self, run: _Run, pool: Any) -> None:
        dependents = [r for r in self.runs.values() if r.spec.depends_on == run.spec.key]
        if not dependents:
            return
        assert run.loop is not None
        run.skill_model = run.loop.fit_skill_model()
        for dep in dependents:
            self._begin(dep, run.skill_model, pool)

    def _run_record(self, run: _Run) -> dict[str, Any]:
        s = run.spec
        return {
            "key": s.key,
            "task": s.task,
            "method": s.method,
            "stage": s.stage,
            "variant": s.variant,
            "iterations": run.iterations,
        }


def _order(outcome: EpisodeOutcome) -> tuple[str, int, int]:
    return (outcome.run, outcome.iteration, outcome.episode)


def _skill_summary(run: _Run) -> dict[str, Any]:
    model = run.skill_model
    assert model is not None
    loo = np.asarray(getattr(model, "loo_errors", []), dtype=float)
    return {
        "n_components": int(getattr(model, "n_components", 0) or 0),
        "loo_errors": [round(float(v), 6) for v in loo],
        "rows": len(run.loop.skill_samples) if run.loop else 0,
    }
