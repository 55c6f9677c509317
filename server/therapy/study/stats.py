"""Paired statistics across the patients of a population (scipy.stats).

For each claim and task: the fraction of patients for which it holds. For each paired
comparison and task (one value per patient and method, the same patients and noise for both):
the differences d_i = a_i - b_i (proposed - baseline, or last - first iteration), their mean and
median, a percentile-bootstrap 95 % confidence interval of the mean (``BOOTSTRAP`` resamples
from a Generator seeded with ``STATS_SEED``, so the interval is reproducible), the Wilcoxon
signed-rank p-value (two-sided, exact for small n) and the matched-pairs rank-biserial
correlation r = (R+ - R-) / (R+ + R-) over the ranks of |d_i| (d_i = 0 dropped; -1 .. 1, the
sign of the typical difference).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.therapy.study.claims import CLAIMS, check_claims, patients_of, runs_of

STATS_SEED = 20240521  # seed of the bootstrap Generator
BOOTSTRAP = 10_000  # bootstrap resamples
Extract = Callable[[dict[tuple[str, int, str], dict[str, Any]]], tuple[float, float] | None]


def _mean_of(run: dict[str, Any] | None, key: str) -> float | None:
    if run is None:
        return None
    return float(np.mean([it["summary"][key] for it in run["iterations"]]))


def _at(run: dict[str, Any] | None, key: str, index: int) -> float | None:
    return None if run is None else float(run["iterations"][index]["summary"][key])


def _pair(a: float | None, b: float | None, scale: float = 1.0) -> tuple[float, float] | None:
    return None if a is None or b is None else (scale * a, scale * b)


P1, B1, B2 = ("proposed", 1, "default"), ("baseline1", 1, "default"), ("baseline2", 1, "default")
R2, B1S2 = ("reproduced", 2, "default"), ("baseline1", 2, "default")


@dataclass(frozen=True)
class Comparison:
    """A paired quantity: (a, b) per patient; the statistics are about a - b."""

    key: str
    label: str
    unit: str
    extract: Extract


COMPARISONS: tuple[Comparison, ...] = (
    Comparison("m1_vs_b1", "M1 mean, proposed - baseline1", "N",
               lambda r: _pair(_mean_of(r.get(P1), "M1_mean"), _mean_of(r.get(B1), "M1_mean"))),
    Comparison("m1_it1_vs_b1", "M1 iteration 1, proposed - baseline1 (sanity)", "N",
               lambda r: _pair(_at(r.get(P1), "M1_mean", 0), _at(r.get(B1), "M1_mean", 0))),
    Comparison("sparc_vs_b2", "SPARC mean, proposed - baseline2", "-",
               lambda r: _pair(_mean_of(r.get(P1), "M2_mean"), _mean_of(r.get(B2), "M2_mean"))),
    Comparison("sparc_vs_b1", "SPARC mean, proposed - baseline1", "-",
               lambda r: _pair(_mean_of(r.get(P1), "M2_mean"), _mean_of(r.get(B1), "M2_mean"))),
    Comparison("kp_vs_b1", "key-point error (spatial), proposed - baseline1", "cm",
               lambda r: _pair(_mean_of(r.get(P1), "keypoint_error_mean"),
                               _mean_of(r.get(B1), "keypoint_error_mean"), 100.0)),
    Comparison("kpt_vs_b1", "key-point error (at time), proposed - baseline1", "cm",
               lambda r: _pair(_mean_of(r.get(P1), "keypoint_error_at_time_mean"),
                               _mean_of(r.get(B1), "keypoint_error_at_time_mean"), 100.0)),
    Comparison("m1_last_first", "M1 proposed, last - first iteration", "N",
               lambda r: _pair(_at(r.get(P1), "M1_mean", -1), _at(r.get(P1), "M1_mean", 0))),
    Comparison("pushes_last_first", "therapist pushes per episode (proposed), last - first",
               "-", lambda r: _pair(_at(r.get(P1), "therapist_pushes_mean", -1),
                                    _at(r.get(P1), "therapist_pushes_mean", 0))),
    Comparison("impulse_last_first", "therapist impulse (proposed), last - first", "N s",
               lambda r: _pair(_at(r.get(P1), "therapist_impulse_mean", -1),
                               _at(r.get(P1), "therapist_impulse_mean", 0))),
    Comparison("kp_reproduced", "key-point error reproduced (S2), last - first", "cm",
               lambda r: _pair(_at(r.get(R2), "keypoint_error_mean", -1),
                               _at(r.get(R2), "keypoint_error_mean", 0), 100.0)),
    Comparison("m1_stage2_b1", "M1 baseline1, Stage 2 - Stage 1 (sanity)", "N",
               lambda r: _pair(_mean_of(r.get(B1S2), "M1_mean"), _mean_of(r.get(B1), "M1_mean"))),
)  # fmt: skip


def paired_statistics(d: np.ndarray) -> dict[str, Any]:
    """Mean, median, bootstrap 95 % CI of the mean, Wilcoxon p and rank-biserial r of d."""
    d = np.asarray(d, dtype=float)
    out: dict[str, Any] = {"n": int(d.size), "mean": _r(d.mean()), "median": _r(np.median(d))}
    rng = np.random.default_rng(STATS_SEED)
    means = d[rng.integers(0, d.size, size=(BOOTSTRAP, d.size))].mean(axis=1)
    low, high = np.percentile(means, [2.5, 97.5])
    out["ci95"] = [_r(low), _r(high)]
    out["wilcoxon_p"] = _wilcoxon(d)
    out["rank_biserial"] = _rank_biserial(d)
    return out


def _r(value: float) -> float:
    return round(float(value), 6)


def _wilcoxon(d: np.ndarray) -> float | None:
    from scipy.stats import wilcoxon

    if not np.any(d != 0.0):
        return 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return _r(wilcoxon(d).pvalue)


def _rank_biserial(d: np.ndarray) -> float | None:
    from scipy.stats import rankdata

    nz = d[d != 0.0]
    if nz.size == 0:
        return 0.0
    ranks = rankdata(np.abs(nz))
    return _r((ranks[nz > 0].sum() - ranks[nz < 0].sum()) / ranks.sum())


def population_statistics(results: dict[str, Any]) -> dict[str, Any]:
    """Claims per task (fraction of patients) and the paired comparisons (>= 2 patients)."""
    patients = patients_of(results)
    tasks = results["config"]["study"]["tasks"]
    claims = _claim_fractions(results)
    paired = []
    if len(patients) >= 2:
        for task in tasks:
            paired += [row for c in COMPARISONS if (row := _compare(results, c, task, patients))]
    return {"patients": len(patients), "claims": claims, "paired": paired}


def _claim_fractions(results: dict[str, Any]) -> list[dict[str, Any]]:
    checked = check_claims(results)
    rows = []
    for task in results["config"]["study"]["tasks"]:
        for key, name, sanity, _ in CLAIMS:
            mine = [c for c in checked if c.key == key and c.task == task]
            if not mine:
                continue
            held = [c for c in mine if c.passed]
            rows.append(
                {
                    "key": key,
                    "claim": name,
                    "task": task,
                    "sanity": sanity,
                    "holds": len(held),
                    "n": len(mine),
                    "fraction": round(len(held) / len(mine), 6),
                    "failed_patients": [c.patient for c in mine if not c.passed],
                }
            )
    return rows


def _compare(
    results: dict[str, Any], comp: Comparison, task: str, patients: list[int | None]
) -> dict[str, Any] | None:
    pairs = [comp.extract(runs_of(results, p, task)) for p in patients]
    if any(p is None for p in pairs):
        return None
    a = np.array([p[0] for p in pairs if p is not None])
    b = np.array([p[1] for p in pairs if p is not None])
    row = {"key": comp.key, "comparison": comp.label, "unit": comp.unit, "task": task}
    return row | paired_statistics(a - b) | {"a": a.round(6).tolist(), "b": b.round(6).tolist()}


def format_statistics(stats: dict[str, Any]) -> str:
    """The population summary table: claims held by k/N patients, then the paired tests."""
    lines = [f"claims across {stats['patients']} patients (k/N patients for which it holds):"]
    for c in stats["claims"]:
        tag = " [sanity check]" if c["sanity"] else ""
        lines.append(f"  {c['holds']:>3}/{c['n']:<3} {c['task']:9}  {c['claim']}{tag}")
    if stats["paired"]:
        lines.append(
            "\npaired differences over patients: mean [bootstrap 95 % CI], median, "
            "Wilcoxon p, rank-biserial r"
        )
    for row in stats["paired"]:
        low, high = row["ci95"]
        lines.append(
            f"  {row['task']:9}  {row['comparison'] + ' [' + row['unit'] + ']':58} "
            f"{row['mean']:+8.3f} [{low:+.3f}, {high:+.3f}]  median {row['median']:+.3f}  "
            f"p {row['wilcoxon_p']:.3g}  r {row['rank_biserial']:+.2f}"
        )
    return "\n".join(lines)
