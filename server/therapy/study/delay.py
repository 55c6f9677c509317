"""The delay study's numbers: each arm's metrics against the link delay, and the verdicts.

An *arm* is a method and policy variant: ``proposed`` (the paper's via-point times),
``proposed`` with the view-age correction, ``baseline1`` (a control: its patient arm never
hears from the therapist) and ``baseline2``. A run's value of a metric is the mean over all
its episodes (every iteration). The 95 % confidence band of an arm at a delay is a
percentile bootstrap of the mean over patients (a population), or over the episodes of the
one reference patient (then it shows the episode noise of one patient, not a population).

Degradation of a metric at delay d: its change from the smallest delay, signed so that
positive is worse (M1, key-point error, therapist pushes up; SPARC down). Baseline 2 is
called *unsafe* at the first delay where its samples at a force cap exceed ``CAP_LIMIT`` or
its 3-20 Hz force oscillation exceeds ``OSCILLATION_LIMIT`` (``server.therapy.safety_metrics``;
both limits were set on the reference patient before any population was run).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from control.types import Method
from server.therapy.study.stats import BOOTSTRAP, STATS_SEED, paired_statistics

#: (method, variant) of every arm, and its label.
ARMS: dict[tuple[Method, str], str] = {
    ("proposed", "default"): "proposed",
    ("proposed", "age_corrected"): "proposed, age-corrected",
    ("baseline1", "default"): "baseline 1",
    ("baseline2", "default"): "baseline 2",
}
#: metric key: (axis label, display scale, +1 if larger is worse / -1 if smaller is worse)
METRICS: dict[str, tuple[str, float, int]] = {
    "M1": ("M1 robot assistance [N]", 1.0, 1),
    "M2": ("SPARC [-] (higher is smoother)", 1.0, -1),
    "keypoint_error": ("key-point error, spatial [cm]", 100.0, 1),
    "therapist_pushes": ("therapist pushes per episode", 1.0, 1),
    "force_cap_share": ("samples at a force cap [%]", 100.0, 1),
    "oscillation": ("force oscillation 3-20 Hz [N]", 1.0, 1),
}
COMPARED = ("M1", "M2", "keypoint_error")  # the paper's outcomes: who degrades less
CAP_LIMIT = 0.01  # [-] more than 1 % of the samples at a force cap: unsafe
OSCILLATION_LIMIT = 1.0  # [N] RMS in 3-20 Hz: a force that rings


def delay_ms(run: dict[str, Any]) -> float:
    """The run's one-way link delay [ms]."""
    return round(1000.0 * float(run["link_delay"]), 6)


def episode_values(run: dict[str, Any], key: str) -> np.ndarray:
    """Every episode's value of ``key`` in a run (all iterations)."""
    return np.array([ep[key] for it in run["iterations"] for ep in it["episodes"]], dtype=float)


def run_value(run: dict[str, Any], key: str) -> float:
    """The run's value of ``key``: the mean over all its episodes."""
    return float(episode_values(run, key).mean())


def _ci(values: np.ndarray) -> list[float]:
    if values.size < 2:
        return [float(values.mean())] * 2
    rng = np.random.default_rng(STATS_SEED)
    means = values[rng.integers(0, values.size, size=(BOOTSTRAP, values.size))].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    return [round(float(low), 6), round(float(high), 6)]


def _runs(results: dict[str, Any], task: str, arm: tuple[str, str], ms: float) -> list[Any]:
    return [
        r
        for r in results["runs"]
        if r["task"] == task
        and (r["method"], r["variant"]) == arm
        and r.get("link_delay") is not None
        and delay_ms(r) == ms
    ]


def point(runs: list[dict[str, Any]], key: str) -> dict[str, Any]:
    """Mean and 95 % band of ``key`` over patients (>= 2 runs) or one run's episodes."""
    values = (
        np.array([run_value(r, key) for r in runs])
        if len(runs) > 1
        else episode_values(runs[0], key)
    )
    return {"mean": round(float(values.mean()), 6), "ci95": _ci(values), "n": int(values.size)}


def delays_of(results: dict[str, Any]) -> list[float]:
    """The study's one-way delays [ms], ascending."""
    return sorted({delay_ms(r) for r in results["runs"] if r.get("link_delay") is not None})


def curves(results: dict[str, Any], task: str) -> dict[str, Any]:
    """Per arm and metric: mean and band at every delay (the figure's data)."""
    out: dict[str, Any] = {}
    delays = delays_of(results)
    for arm, label in ARMS.items():
        if not _runs(results, task, arm, delays[0]):
            continue
        out[label] = {
            key: [point(_runs(results, task, arm, ms), key) for ms in delays] for key in METRICS
        }
    return out


def degradation(runs_min: list[Any], runs_at: list[Any], key: str) -> np.ndarray:
    """Per patient: the change of ``key`` from the smallest delay, positive = worse."""
    sign = METRICS[key][2]
    by_patient = {r.get("patient"): run_value(r, key) for r in runs_min}
    return np.array([sign * (run_value(r, key) - by_patient[r.get("patient")]) for r in runs_at])


def compare_at(results: dict[str, Any], task: str, ms: float, key: str) -> dict[str, Any]:
    """Degradation of ``key`` at ``ms`` for proposed (both variants) and baseline 2, and the
    paired difference proposed - baseline 2 over patients (>= 2 patients)."""
    first = delays_of(results)[0]
    row: dict[str, Any] = {"metric": key, "delay_ms": ms}
    for arm in (("proposed", "default"), ("proposed", "age_corrected"), ("baseline2", "default")):
        low, at = _runs(results, task, arm, first), _runs(results, task, arm, ms)
        if low and at:
            row[ARMS[arm]] = round(float(degradation(low, at, key).mean()), 6)
    p_low, p_at = (_runs(results, task, ("proposed", "default"), m) for m in (first, ms))
    b_low, b_at = (_runs(results, task, ("baseline2", "default"), m) for m in (first, ms))
    if len(p_at) >= 2 and len(p_at) == len(b_at):
        d = degradation(p_low, p_at, key) - degradation(b_low, b_at, key)
        row["paired"] = paired_statistics(d)
    if "proposed" in row and "baseline 2" in row:
        row["proposed_degrades_less"] = bool(row["proposed"] < row["baseline 2"])
    return row


def unsafe_delay(results: dict[str, Any], task: str, arm: tuple[str, str]) -> dict[str, Any]:
    """The first delay [ms] at which ``arm`` is at a force cap for more than CAP_LIMIT of
    the samples or oscillates above OSCILLATION_LIMIT (None: at no delay studied)."""
    for ms in delays_of(results):
        runs = _runs(results, task, arm, ms)
        if not runs:
            continue
        cap = float(np.mean([run_value(r, "force_cap_share") for r in runs]))
        osc = float(np.mean([run_value(r, "oscillation") for r in runs]))
        if cap > CAP_LIMIT or osc > OSCILLATION_LIMIT:
            why = "force cap" if cap > CAP_LIMIT else "oscillation"
            return {"delay_ms": ms, "why": why, "cap_share": cap, "oscillation": osc}
    return {"delay_ms": None}


def delay_summary(results: dict[str, Any]) -> dict[str, Any]:
    """The results.json section of a delay study (curves, degradations, safety)."""
    delays = delays_of(results)
    patients = {r.get("patient") for r in results["runs"]}
    summary: dict[str, Any] = {
        "delays_ms": delays,
        "band": "patients" if len(patients) > 1 else "episodes of the reference patient",
        "limits": {"cap_share": CAP_LIMIT, "oscillation": OSCILLATION_LIMIT},
        "tasks": {},
    }
    for task in results["config"]["study"]["tasks"]:
        summary["tasks"][task] = {
            "curves": curves(results, task),
            "degradation": [
                compare_at(results, task, ms, key) for ms in delays[1:] for key in COMPARED
            ],
            "unsafe": {
                ARMS[arm]: unsafe_delay(results, task, arm)
                for arm in (("baseline2", "default"), ("proposed", "default"))
            },
        }
    return summary


def format_delay(summary: dict[str, Any]) -> str:
    """The delay study's verdicts as text (the command prints it)."""
    delays = summary["delays_ms"]
    lines = [f"delay study: one-way link delays {', '.join(f'{d:g}' for d in delays)} ms"]
    for task, part in summary["tasks"].items():
        for row in (r for r in part["degradation"] if r["delay_ms"] == delays[-1]):
            values = "  ".join(f"{arm} {row[arm]:+.3f}" for arm in ARMS.values() if arm in row)
            verdict = row.get("proposed_degrades_less")
            said = (
                ""
                if verdict is None
                else ("  proposed degrades less" if verdict else "  proposed does NOT degrade less")
            )
            lines.append(
                f"  {task:9} {row['metric']:15} worse by at {delays[-1]:g} ms: {values}{said}"
            )
        for arm, where in part["unsafe"].items():
            at = where["delay_ms"]
            text = (
                f"unsafe from {at:g} ms ({where['why']}: cap share {where['cap_share']:.3f}, "
                f"oscillation {where['oscillation']:.2f} N)"
                if at is not None
                else f"within the limits at every delay up to {delays[-1]:g} ms"
            )
            lines.append(f"  {task:9} {arm}: {text}")
    return "\n".join(lines)


def at_delay(results: dict[str, Any], ms: float | None = None) -> dict[str, Any]:
    """``results`` restricted to the runs at one delay [ms] (default: the smallest), for the
    figures, claims and statistics of the standard study; unchanged without a delay study."""
    delays = delays_of(results)
    if not delays:
        return results
    ms = delays[0] if ms is None else ms

    def keep(row: dict[str, Any]) -> bool:
        return row.get("link_delay") is not None and delay_ms(row) == ms

    runs = [r for r in results["runs"] if keep(r)]
    summary = [s for s in results.get("summary", []) if keep(s)]
    return {**results, "runs": runs, "summary": summary}
