"""Shared fixtures for the control tests: one Testbed per test session (snapshots cached)."""

from __future__ import annotations

import pytest

from control.config import EpisodeConfig
from control.episode import Testbed
from control.tasks import DesiredMotion, named_task


@pytest.fixture(scope="session")
def bed() -> Testbed:
    return Testbed(EpisodeConfig())


@pytest.fixture(scope="session")
def triangle() -> DesiredMotion:
    return named_task("triangle")


@pytest.fixture(scope="session")
def rectangle() -> DesiredMotion:
    return named_task("rectangle")
