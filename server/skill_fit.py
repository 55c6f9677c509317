"""The pluggable skill-fitting seam used by ``POST /api/skills``.

A ``SkillFitter`` receives the completed ``proposed`` sessions of one task (ORM rows with
an open DB session: ``row.iteration_rows`` lazy-loads; decode blobs with
``server.db.crud.records.iteration_arrays``) and returns the fitted model as a JSON-able
dict. Raise ``SkillFitError`` for data it cannot fit (answered as 422). The app's default is
the PLS fit of :mod:`server.execution.skill_fitting`; ``create_app(settings,
skill_fitter=...)`` replaces it (the REST tests plug in one that refuses).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from server.db.models import TherapySession

SkillFitter = Callable[[Sequence[TherapySession]], dict[str, Any]]


class SkillFitError(Exception):
    """The sessions cannot be fitted; the message says why and what would work."""
