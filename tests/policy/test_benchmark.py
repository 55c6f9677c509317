"""The benchmark returns both medians and their ratio and formats them."""

from __future__ import annotations

from policy.benchmark import format_policy_benchmark, run_policy_benchmark


def test_benchmark_reports_update_and_cholesky_medians_and_ratio() -> None:
    result = run_policy_benchmark(repeats=2)
    assert result["update_median_s"] > 0
    assert result["cholesky_median_s"] > 0
    assert result["ratio"] == result["update_median_s"] / result["cholesky_median_s"]
    assert result["n_via_points"] == 4  # start, two therapist pushes, end
    assert result["update_median_s"] < 2.0  # generous guard only, not a performance assertion
    text = format_policy_benchmark(result)
    assert "cholesky 400x400" in text
    assert "ratio" in text
