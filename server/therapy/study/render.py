"""Every figure of a study from its results.json, drawn in parallel processes."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from server.therapy.study import population_figures as pf
from server.therapy.study.delay import at_delay
from server.therapy.study.delay_figures import delay_figure
from server.therapy.study.figures import overlay_figure

Job = tuple[Callable[..., Path | None], tuple[Any, ...]]


_JOBS: list[Job] = []  # set before the pool forks: workers read the jobs, nothing is pickled


def render_all(results: dict[str, Any], out: Path, workers: int | None = None) -> list[Path]:
    """Write every figure into ``out`` (``workers`` processes; default all cores)."""
    out.mkdir(parents=True, exist_ok=True)
    jobs: list[Job] = [(overlay_figure, (run, out)) for run in results["runs"] if _traced(run)]
    standard = at_delay(results)  # a delay study: the standard figures at its smallest delay
    for task in results["config"]["study"]["tasks"]:
        jobs += [
            (pf.fig6_figure, (standard, task, out)),
            (pf.interventions_figure, (standard, task, out)),
        ]
        if "delay_study" in results:
            jobs.append((delay_figure, (results, task, out)))
    jobs.append((pf.severity_figure, (standard, out)))
    paths = _draw(jobs, workers or os.cpu_count() or 1)
    return [p for p in paths if p is not None]


def _traced(run: dict[str, Any]) -> bool:
    return any("trace" in it for it in run["iterations"])


def _draw(jobs: list[Job], workers: int) -> list[Path | None]:
    if workers <= 1 or len(jobs) <= 1:
        return [fn(*args) for fn, args in jobs]
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    _JOBS[:] = jobs
    try:
        with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=get_context("fork")) as pool:
            return list(pool.map(_run_job, range(len(jobs))))
    finally:
        _JOBS.clear()


def _run_job(index: int) -> Path | None:
    fn, args = _JOBS[index]
    return fn(*args)
