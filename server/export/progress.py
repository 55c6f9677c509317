"""A patient's progress across sessions: per task, one point per session.

Each point is the mean over the session's complete repetitions (episodes) of robot assistance
(M1 [N]), smoothness (M2, SPARC [1]) and corner accuracy (key-point error [m]), and the sum of
therapist interventions [1]. Repetitions cut short by a stop or e-stop (``Episode.partial``)
are in no number; each point counts them (``cut_short``). Sessions that never started carry
no point.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from server.db.models import Episode, TherapySession
from server.export.metrics import mean_sd, numeric


@dataclass(frozen=True)
class SessionProgress:
    session_id: int
    date: datetime
    status: str
    method: str
    repetitions: int  # complete ones
    cut_short: int  # stopped or e-stopped before their end (in no number)
    assistance: float | None  # [N] mean M1
    smoothness: float | None  # [1] mean SPARC
    corner_error: float | None  # [m] mean key-point error
    interventions: float | None  # [1] summed over the repetitions


@dataclass(frozen=True)
class TaskProgress:
    task: Any
    task_key: str
    label: str
    sessions: list[SessionProgress]


def task_label(task: Any) -> str:
    """``"triangle"`` or ``"custom polygon (4 corners, 10 s)"``."""
    if isinstance(task, str):
        return task
    return f"custom polygon ({len(task['corners'])} corners, {task['duration']:g} s)"


def session_date(session: TherapySession) -> datetime:
    return session.started_at or session.created_at


def _mean(metrics: Iterable[Mapping[str, Any]], key: str) -> float | None:
    return mean_sd(m.get(key) for m in metrics)[0]


def _total(metrics: Sequence[Mapping[str, Any]], key: str) -> float | None:
    values = [v for v in (numeric(m.get(key)) for m in metrics) if v is not None]
    return float(sum(values)) if values else None


def session_progress(session: TherapySession, episodes: Sequence[Episode]) -> SessionProgress:
    """One session's point over its complete repetitions (metrics are ``None`` without)."""
    done = [e for e in episodes if not e.partial]
    metrics = [e.metrics for e in done]
    return SessionProgress(
        session_id=session.id,
        date=session_date(session),
        status=session.status,
        method=session.method,
        repetitions=len(done),
        cut_short=len(episodes) - len(done),
        assistance=_mean(metrics, "M1"),
        smoothness=_mean(metrics, "M2"),
        corner_error=_mean(metrics, "keypoint_error"),
        interventions=_total(metrics, "interventions"),
    )


def progress_by_task(
    sessions: Sequence[TherapySession], episodes: Sequence[Episode]
) -> list[TaskProgress]:
    """Started sessions grouped by task (first seen first), each group oldest first."""
    by_session: dict[int, list[Episode]] = defaultdict(list)
    for episode in episodes:
        by_session[episode.session_id].append(episode)
    groups: dict[str, list[TherapySession]] = {}
    for session in sorted(sessions, key=lambda s: (session_date(s), s.id)):
        if session.status != "created":
            groups.setdefault(session.task_key, []).append(session)
    return [
        TaskProgress(
            task=rows[0].task,
            task_key=key,
            label=task_label(rows[0].task),
            sessions=[session_progress(s, by_session[s.id]) for s in rows],
        )
        for key, rows in groups.items()
    ]
