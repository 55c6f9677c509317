"""Reference validation names the failed bound; iteration 0 is x_e."""

from __future__ import annotations

import numpy as np
import pytest

from policy import (
    Reference,
    ReferenceBounds,
    ReferenceRejected,
    TaskSpec,
    reference_from_desired,
    validate_reference,
)


def _shifted(task: TaskSpec, offset: np.ndarray) -> Reference:
    ref = reference_from_desired(task)
    return Reference(t=ref.t, position=ref.position + offset, velocity=ref.velocity)


def test_iteration_zero_reference_is_the_desired_motion(triangle: TaskSpec) -> None:
    ref = reference_from_desired(triangle)
    np.testing.assert_array_equal(ref.position, triangle.x_e)
    check = validate_reference(ref, triangle, ReferenceBounds())
    assert 0.15 < check.peak_speed < 0.18  # [m/s], min-jerk sides of ~0.29 m in 3.33 s
    assert check.max_deformation == 0.0


@pytest.mark.parametrize(
    ("bounds", "offset", "bound_name"),
    [
        (ReferenceBounds(), np.array([0.5, 0.0]), "workspace_high[x]"),
        (ReferenceBounds(), np.array([0.0, -0.4]), "workspace_low[y]"),
        (ReferenceBounds(max_speed=0.1), np.zeros(2), "max_speed"),
        (ReferenceBounds(max_acceleration=0.05), np.zeros(2), "max_acceleration"),
        (ReferenceBounds(max_deformation=0.01), np.array([0.02, 0.0]), "max_deformation"),
    ],
)
def test_invalid_reference_is_rejected_with_a_message_naming_the_bound(
    triangle: TaskSpec, bounds: ReferenceBounds, offset: np.ndarray, bound_name: str
) -> None:
    with pytest.raises(ReferenceRejected) as info:
        validate_reference(_shifted(triangle, offset), triangle, bounds)
    assert info.value.bound == bound_name
    assert bound_name in str(info.value)
    assert "limit is" in str(info.value)
    assert "found" in str(info.value)
    assert info.value.value > info.value.limit or bound_name.startswith("workspace_low")


def test_rejection_reports_the_value_found_and_the_limit(triangle: TaskSpec) -> None:
    with pytest.raises(
        ReferenceRejected, match=r"max_speed bound violated, found 0\.16\d* .*limit is 0\.1"
    ):
        validate_reference(
            reference_from_desired(triangle), triangle, ReferenceBounds(max_speed=0.1)
        )
