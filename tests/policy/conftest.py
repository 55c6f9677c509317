"""Shared fixtures: the triangle task, five noisy 10 s triangles, and their GMM/GMR fit."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from policy import (
    Demonstration,
    GMMConfig,
    GMMParams,
    TaskSpec,
    fit_gmm,
    gmr,
    reference_from_desired,
    resample_demonstrations,
    time_grid,
)
from policy.resample import joint_samples
from policy.synthetic import ToyTherapist, toy_demonstrations, triangle_task


@dataclass(frozen=True)
class Fitted:
    """A GMM/GMR fit on the noisy triangles."""

    samples: np.ndarray
    grid: np.ndarray
    gmm: GMMParams
    mu: np.ndarray
    sigma: np.ndarray


@pytest.fixture(scope="session")
def triangle() -> TaskSpec:
    """The feasibility triangle, 10 s at 1 kHz."""
    return triangle_task()


@pytest.fixture(scope="session")
def noisy_triangles(triangle: TaskSpec) -> list[Demonstration]:
    """Five noisy, lagged, corner-cutting 10 s triangles on x_e, with therapist pushes."""
    rng = np.random.default_rng(7)
    ref = reference_from_desired(triangle)
    return toy_demonstrations(triangle, ref, rng, 5, therapist=ToyTherapist())


@pytest.fixture(scope="session")
def fitted(noisy_triangles: list[Demonstration]) -> Fitted:
    """GMM (C = 10, time-bin init) and GMR on the N = 200 grid."""
    grid = time_grid(10.0, 200)
    samples = joint_samples(grid, resample_demonstrations(noisy_triangles, grid))
    gmm = fit_gmm(samples, GMMConfig())
    mu, sigma = gmr(gmm, grid)
    return Fitted(samples=samples, grid=grid, gmm=gmm, mu=mu, sigma=sigma)
