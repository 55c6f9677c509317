"""The pluggable skill-fitting seam used by ``POST /api/skills``.

A ``SkillFitter`` receives the completed ``proposed`` sessions of one task (ORM rows with
an open DB session: ``row.iteration_rows`` lazy-loads; decode blobs with
``server.db.crud.records.iteration_arrays``) and returns the fitted model as a JSON-able
dict. Raise ``SkillFitError`` for data it cannot fit (answered as 422). The real PLS fit is
plugged in with ``create_app(settings, skill_fitter=...)``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from server.db.models import TherapySession

SkillFitter = Callable[[Sequence[TherapySession]], dict[str, Any]]


class SkillFitError(Exception):
    """The sessions cannot be fitted; the message says why and what would work."""


def unavailable_skill_fitter(sessions: Sequence[TherapySession]) -> dict[str, Any]:
    """Default until the policy package's PLS fit is wired in."""
    raise SkillFitError(
        f"found {len(sessions)} usable session(s), but skill fitting is not configured in this "
        "server (start it with a skill_fitter, e.g. the policy package's PLS fit)"
    )
