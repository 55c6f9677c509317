"""The paper's claims, checked on a study's results.json (used by the CLI and the tests).

Each check returns a :class:`Claim` with the measured values, so a failure says by how much.
Key-point errors are spatial (closest approach within +-0.5 s of the corner's time).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from control.types import Method


@dataclass(frozen=True)
class Claim:
    """One checked statement."""

    name: str
    task: str
    passed: bool
    detail: str


def _run(
    results: dict[str, Any], task: str, method: Method, stage: int, variant: str = "default"
) -> dict[str, Any] | None:
    for run in results["runs"]:
        if (run["task"], run["method"], run["stage"], run["variant"]) == (
            task,
            method,
            stage,
            variant,
        ):
            return run
    return None


def _series(run: dict[str, Any], key: str) -> list[float]:
    return [float(it["summary"][key]) for it in run["iterations"]]


def check_claims(results: dict[str, Any]) -> list[Claim]:
    """Every claim that the runs in ``results`` allow to check."""
    claims: list[Claim] = []
    for task in results["config"]["study"]["tasks"]:
        claims += _stage1(results, task) + _stage2(results, task)
    return claims


def _stage1(results: dict[str, Any], task: str) -> list[Claim]:
    out: list[Claim] = []
    prop, b1, b2 = (_run(results, task, m, 1) for m in ("proposed", "baseline1", "baseline2"))
    if prop is None:
        return out
    m1 = _series(prop, "M1_mean")
    if b1 is not None:
        b1m1 = _series(b1, "M1_mean")
        mean_p, mean_b = sum(m1) / len(m1), sum(b1m1) / len(b1m1)
        out.append(
            Claim(
                "M1 proposed < baseline1 at iteration 1 and on average",
                task,
                m1[0] < b1m1[0] and mean_p < mean_b,
                f"it1 {m1[0]:.2f} vs {b1m1[0]:.2f} N; mean {mean_p:.2f} vs {mean_b:.2f} N",
            )
        )
    if b2 is not None:
        sp, sb = _mean(_series(prop, "M2_mean")), _mean(_series(b2, "M2_mean"))
        out.append(Claim("mean SPARC proposed > baseline2", task, sp > sb, f"{sp:.3f} vs {sb:.3f}"))
    last3 = m1[-3:]
    out.append(
        Claim(
            "M1 proposed last < 0.6 x first",
            task,
            m1[-1] < 0.6 * m1[0],
            f"{m1[-1]:.2f} / {m1[0]:.2f} = {m1[-1] / m1[0]:.2f}",
        )
    )
    rise = m1[-1] / min(last3)
    out.append(
        Claim(
            "M1 proposed rises <= 20 % over the last three iterations",
            task,
            rise <= 1.2,
            f"last / min(last three) = {rise:.2f}",
        )
    )
    ke = _mean(_series(prop, "keypoint_error_mean"))
    out.append(
        Claim(
            "mean spatial key-point error of proposed <= 4 cm",
            task,
            ke <= 0.04,
            f"{100 * ke:.2f} cm",
        )
    )
    peak = max(it["reference_peak_speed"] for it in prop["iterations"])
    peak = max(peak, max(it["next_reference_peak_speed"] for it in prop["iterations"]))
    out.append(
        Claim(
            "reference peak speed <= 0.6 m/s in every iteration (proposed)",
            task,
            peak <= 0.6,
            f"max {peak:.3f} m/s",
        )
    )
    return out


def _stage2(results: dict[str, Any], task: str) -> list[Claim]:
    out: list[Claim] = []
    rep = _run(results, task, "reproduced", 2)
    if rep is not None:
        ke = _series(rep, "keypoint_error_mean")
        out.append(
            Claim(
                "Stage 2 reproduced ends with key-point error <= 4 cm and <= its first",
                task,
                ke[-1] <= 0.04 and ke[-1] <= ke[0],
                f"first {100 * ke[0]:.2f} cm, last {100 * ke[-1]:.2f} cm",
            )
        )
    b1s1, b1s2 = _run(results, task, "baseline1", 1), _run(results, task, "baseline1", 2)
    if b1s1 is not None and b1s2 is not None:
        a, b = _mean(_series(b1s1, "M1_mean")), _mean(_series(b1s2, "M1_mean"))
        out.append(
            Claim(
                "Stage 2 baseline1 needs more corrective force than Stage 1",
                task,
                b > a,
                f"{b:.2f} vs {a:.2f} N",
            )
        )
    return out


def _mean(values: list[float]) -> float:
    return sum(values) / len(values)


def format_claims(claims: list[Claim]) -> str:
    """One line per claim: PASS/FAIL, task, statement, measured values."""
    return "\n".join(
        f"  {'PASS' if c.passed else 'FAIL'}  {c.task:9}  {c.name}: {c.detail}" for c in claims
    )


def observations(results: dict[str, Any]) -> str:
    """Comparisons reported honestly but not asserted: smoothness vs baseline 1, the ablation."""
    lines = []
    for task in results["config"]["study"]["tasks"]:
        prop, b1 = _run(results, task, "proposed", 1), _run(results, task, "baseline1", 1)
        if prop is not None and b1 is not None:
            sp, sb = _mean(_series(prop, "M2_mean")), _mean(_series(b1, "M2_mean"))
            word = "smoother" if sp > sb else "less smooth"
            lines.append(
                f"  {task:9}  proposed is {word} than baseline1: SPARC {sp:.3f} vs {sb:.3f}"
            )
        lit = _run(results, task, "proposed", 1, "paper_literal")
        if prop is not None and lit is not None:
            parts = []
            for key, unit, scale in (
                ("M1_mean", "N", 1.0),
                ("M2_mean", "", 1.0),
                ("keypoint_error_mean", "cm", 100.0),
            ):
                a, b = _mean(_series(prop, key)), _mean(_series(lit, key))
                parts.append(f"{key.split('_mean')[0]} {scale * a:.2f} vs {scale * b:.2f}{unit}")
            lines.append(f"  {task:9}  default vs paper-literal covariance: " + ", ".join(parts))
    return "\n".join(lines) if lines else "  (none)"
