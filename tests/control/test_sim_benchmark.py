"""``bench sim`` measures the loop on the physics it steps and reports each study method."""

from __future__ import annotations

import pytest

from control.benchmark import MEASURED, format_sim_benchmark, run_sim_benchmark


@pytest.fixture(scope="module")
def result() -> dict[str, object]:
    return run_sim_benchmark(repeats=1, duration=4.0)


def test_every_measured_method_gets_its_controlled_step_rate(result: dict[str, object]) -> None:
    rates = result["controlled_by_method_steps_per_s"]
    assert isinstance(rates, dict)
    assert tuple(rates) == MEASURED
    assert all(rate > 0.0 for rate in rates.values())
    assert result["controlled_steps_per_s"] == rates["proposed"]


def test_the_headline_ratio_is_proposed_over_bare_stepping(result: dict[str, object]) -> None:
    ratio, controlled, bare = (
        result[k] for k in ("ratio", "controlled_steps_per_s", "bare_steps_per_s")
    )
    assert isinstance(ratio, float)
    assert isinstance(controlled, float)
    assert isinstance(bare, float)
    assert ratio == pytest.approx(controlled / bare)


def test_the_report_names_each_method_with_its_time_per_step(result: dict[str, object]) -> None:
    text = format_sim_benchmark(dict(result))
    for method in MEASURED:
        assert f"controlled step, {method}" in text
    assert "us per step" in text
    assert "the physics the loop steps" in text
