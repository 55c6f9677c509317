"""The paper's claims, checked on a study's results.json (used by the CLI and the tests).

Each check returns a :class:`Claim` with the measured values, so a failure says by how much.
Claims are checked per patient and task; ``sanity`` marks the ones that hold by construction
of the set-up (they check the simulation, they are not evidence for the method), with the
reason in :data:`SANITY_WHY`. Key-point errors are spatial (closest approach within +-0.5 s of
the corner's time); the at-time error (mostly phase lag) is reported beside them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

Runs = dict[tuple[str, int, str], dict[str, Any]]  # (method, stage, variant) -> run
Check = Callable[[Runs], tuple[bool, str] | None]

#: Why a sanity check holds by construction.
SANITY_WHY = {
    "m1_iteration1": "at iteration 1 both methods track x_e and baseline 1's stiffness never "
    "drops below K_P = 200 N/m, so against the same patient and band it pulls at least as hard",
    "reference_speed": "validation rejects any reference faster than 0.6 m/s and keeps the old "
    "one; the KMP's own peak speed (v_kmp) and the rejections are reported separately",
    "stage2_force": "the Stage-2 band pulls harder on the same patient against the same "
    "controller; it only shows that the severity is visible",
}


@dataclass(frozen=True)
class Claim:
    """One checked statement for one patient (None: the reference patient) and task."""

    key: str
    name: str
    task: str
    passed: bool
    detail: str
    sanity: bool = False
    patient: int | None = None


def _series(run: dict[str, Any], key: str) -> list[float]:
    return [float(it["summary"][key]) for it in run["iterations"]]


def _mean(values: list[float]) -> float:
    return sum(values) / len(values)


def patients_of(results: dict[str, Any]) -> list[int | None]:
    """Patients that have runs, in order."""
    seen: list[int | None] = []
    for run in results["runs"]:
        if run.get("patient") not in seen:
            seen.append(run.get("patient"))
    return seen


def runs_of(results: dict[str, Any], patient: int | None, task: str) -> Runs:
    """One patient's runs of a task by (method, stage, variant)."""
    return {
        (r["method"], r["stage"], r["variant"]): r
        for r in results["runs"]
        if r.get("patient") == patient and r["task"] == task
    }


def _m1_iteration1(runs: Runs) -> tuple[bool, str] | None:
    prop, b1 = runs.get(("proposed", 1, "default")), runs.get(("baseline1", 1, "default"))
    if prop is None or b1 is None:
        return None
    a, b = _series(prop, "M1_mean")[0], _series(b1, "M1_mean")[0]
    return a < b, f"{a:.2f} vs {b:.2f} N"


def _m1_mean(runs: Runs) -> tuple[bool, str] | None:
    prop, b1 = runs.get(("proposed", 1, "default")), runs.get(("baseline1", 1, "default"))
    if prop is None or b1 is None:
        return None
    a, b = _mean(_series(prop, "M1_mean")), _mean(_series(b1, "M1_mean"))
    return a < b, f"{a:.2f} vs {b:.2f} N"


def _sparc_b2(runs: Runs) -> tuple[bool, str] | None:
    prop, b2 = runs.get(("proposed", 1, "default")), runs.get(("baseline2", 1, "default"))
    if prop is None or b2 is None:
        return None
    a, b = _mean(_series(prop, "M2_mean")), _mean(_series(b2, "M2_mean"))
    return a > b, f"{a:.3f} vs {b:.3f}"


def _proposed(runs: Runs) -> dict[str, Any] | None:
    return runs.get(("proposed", 1, "default"))


def _m1_falls(runs: Runs) -> tuple[bool, str] | None:
    if (prop := _proposed(runs)) is None:
        return None
    m1 = _series(prop, "M1_mean")
    return m1[-1] < 0.6 * m1[0], f"{m1[-1]:.2f} / {m1[0]:.2f} = {m1[-1] / m1[0]:.2f}"


def _m1_no_late_rise(runs: Runs) -> tuple[bool, str] | None:
    if (prop := _proposed(runs)) is None:
        return None
    m1 = _series(prop, "M1_mean")
    rise = m1[-1] / min(m1[-3:])
    return rise <= 1.2, f"last / min(last three) = {rise:.2f}"


def _keypoint(runs: Runs) -> tuple[bool, str] | None:
    if (prop := _proposed(runs)) is None:
        return None
    ke = _mean(_series(prop, "keypoint_error_mean"))
    at = _mean(_series(prop, "keypoint_error_at_time_mean"))
    return ke <= 0.04, f"{100 * ke:.2f} cm (at time {100 * at:.2f} cm)"


def _reference_speed(runs: Runs) -> tuple[bool, str] | None:
    if (prop := _proposed(runs)) is None:
        return None
    its = prop["iterations"]
    peak = max(max(it["reference_peak_speed"], it["next_reference_peak_speed"]) for it in its)
    kmp = max((it["update"]["kmp_peak_speed"] for it in its if it.get("update")), default=0.0)
    return peak <= 0.6, f"max {peak:.3f} m/s (KMP before governor and validation {kmp:.3f})"


def _rejections(runs: Runs) -> tuple[bool, str] | None:
    learned = [
        (m, r)
        for (m, _s, v), r in runs.items()
        if m in ("proposed", "reproduced") and v == "default"
    ]
    if not learned:
        return None
    counts = {m: sum(bool(it["rejected"]) for it in r["iterations"]) for m, r in learned}
    text = ", ".join(f"{m} {n}" for m, n in sorted(counts.items()))
    return max(counts.values()) <= 1, f"rejected updates: {text}"


def _interventions_fall(runs: Runs) -> tuple[bool, str] | None:
    if (prop := _proposed(runs)) is None:
        return None
    pushes, impulse = (
        _series(prop, "therapist_pushes_mean"),
        _series(prop, "therapist_impulse_mean"),
    )
    falls = pushes[-1] < pushes[0] and impulse[-1] < impulse[0]
    return falls, (
        f"pushes per episode {pushes[0]:.2f} -> {pushes[-1]:.2f}, "
        f"impulse {impulse[0]:.2f} -> {impulse[-1]:.2f} N s"
    )


def _stage2_reproduced(runs: Runs) -> tuple[bool, str] | None:
    rep = runs.get(("reproduced", 2, "default"))
    if rep is None:
        return None
    ke, at = _series(rep, "keypoint_error_mean"), _series(rep, "keypoint_error_at_time_mean")
    return ke[-1] <= 0.04 and ke[-1] <= ke[0], (
        f"first {100 * ke[0]:.2f} cm, last {100 * ke[-1]:.2f} cm "
        f"(at time {100 * at[0]:.2f} -> {100 * at[-1]:.2f} cm)"
    )


def _stage2_force(runs: Runs) -> tuple[bool, str] | None:
    s1, s2 = runs.get(("baseline1", 1, "default")), runs.get(("baseline1", 2, "default"))
    if s1 is None or s2 is None:
        return None
    a, b = _mean(_series(s1, "M1_mean")), _mean(_series(s2, "M1_mean"))
    return b > a, f"{b:.2f} vs {a:.2f} N"


#: (key, statement, sanity check?, check) in reporting order.
CLAIMS: tuple[tuple[str, str, bool, Check], ...] = (
    ("m1_iteration1", "M1 proposed < baseline1 at iteration 1", True, _m1_iteration1),
    ("m1_mean", "M1 proposed < baseline1 on average", False, _m1_mean),
    ("sparc_baseline2", "mean SPARC proposed > baseline2", False, _sparc_b2),
    ("m1_falls", "M1 proposed last < 0.6 x first", False, _m1_falls),
    (
        "m1_no_late_rise",
        "M1 proposed rises <= 20 % over the last three iterations",
        False,
        _m1_no_late_rise,
    ),
    ("keypoint", "mean spatial key-point error of proposed <= 4 cm", False, _keypoint),
    (
        "reference_speed",
        "reference peak speed <= 0.6 m/s in every iteration (proposed)",
        True,
        _reference_speed,
    ),
    (
        "rejections",
        "at most one rejected update per run (proposed, reproduced)",
        False,
        _rejections,
    ),
    (
        "interventions_fall",
        "therapist interventions (count and impulse) fall from the first "
        "to the last iteration (proposed)",
        False,
        _interventions_fall,
    ),
    (
        "stage2_reproduced",
        "Stage 2 reproduced ends with key-point error <= 4 cm and <= its first",
        False,
        _stage2_reproduced,
    ),
    (
        "stage2_force",
        "Stage 2 baseline1 needs more corrective force than Stage 1",
        True,
        _stage2_force,
    ),
)


def check_claims(results: dict[str, Any]) -> list[Claim]:
    """Every claim the runs in ``results`` allow to check, per patient and task."""
    claims: list[Claim] = []
    for patient in patients_of(results):
        for task in results["config"]["study"]["tasks"]:
            runs = runs_of(results, patient, task)
            for key, name, sanity, check in CLAIMS:
                outcome = check(runs)
                if outcome is not None:
                    claims.append(Claim(key, name, task, outcome[0], outcome[1], sanity, patient))
    return claims


def format_claims(claims: list[Claim]) -> str:
    """One line per claim: PASS/FAIL, task, statement, measured values; sanity checks marked."""
    lines = []
    for c in claims:
        tag = " [sanity check]" if c.sanity else ""
        lines.append(f"  {'PASS' if c.passed else 'FAIL'}  {c.task:9}  {c.name}{tag}: {c.detail}")
    why = [f"  [sanity check] {c.name}: {SANITY_WHY[c.key]}" for c in _first_of_each(claims)]
    return "\n".join(lines + (["", *why] if why else []))


def _first_of_each(claims: list[Claim]) -> list[Claim]:
    seen: dict[str, Claim] = {}
    for c in claims:
        if c.sanity and c.key not in seen:
            seen[c.key] = c
    return list(seen.values())


def observations(results: dict[str, Any], patient: int | None = None) -> str:
    """Comparisons reported honestly but not asserted: smoothness vs baseline 1, the ablation,
    the speed governor, for one patient (default: the first)."""
    patient = patient if patient is not None else patients_of(results)[0]
    lines = []
    for task in results["config"]["study"]["tasks"]:
        runs = runs_of(results, patient, task)
        lines += _observe_task(task, runs)
    return "\n".join(lines) if lines else "  (none)"


def _observe_task(task: str, runs: Runs) -> list[str]:
    lines = []
    prop, b1 = runs.get(("proposed", 1, "default")), runs.get(("baseline1", 1, "default"))
    if prop is not None and b1 is not None:
        sp, sb = _mean(_series(prop, "M2_mean")), _mean(_series(b1, "M2_mean"))
        word = "smoother" if sp > sb else "less smooth"
        lines.append(f"  {task:9}  proposed is {word} than baseline1: SPARC {sp:.3f} vs {sb:.3f}")
    if prop is not None:
        ups = [it["update"] for it in prop["iterations"] if it.get("update")]
        governed = sum(u["governed"] for u in ups)
        lines.append(f"  {task:9}  speed governor scaled {governed} of {len(ups)} proposed updates")
    lit = runs.get(("proposed", 1, "paper_literal"))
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
    return lines
