"""The storage budget: refuse new sessions and repetitions before the records fill the
quota or the disk.

Two bounds, both from the settings: ``storage_quota_mb``, the most the stored records (1 kHz
episode arrays and iteration blobs) may take in the database, and ``storage_reserve_mb``,
the free space kept on the data directory's file system (where the SQLite file lives).
:meth:`StorageBudget.refusal` says, before a session starts or resumes and before each
repetition, whether one more repetition of ``seconds`` still fits; the estimate is the
largest bytes-per-second of the newest stored episodes (``EPISODE_BYTES_PER_SECOND`` before
any is stored), times the repetition's length, times ``MARGIN``.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session

from server.db.crud.records import largest_record_rate, stored_bytes
from server.settings import Settings

MB = 1e6  # [B]
EPISODE_BYTES_PER_SECOND = 200_000.0  # [B/s] a stored record before any is measured (~183k)
MARGIN = 1.5  # headroom on the estimate of the next repetition's record


@dataclass(frozen=True)
class StorageBudget:
    """The quota and the disk reserve of one deployment."""

    quota: float  # [B]; 0 = no quota
    reserve: float  # [B] free disk space to keep
    data_dir: Path

    @classmethod
    def of(cls, settings: Settings) -> StorageBudget:
        return cls(
            settings.storage_quota_mb * MB, settings.storage_reserve_mb * MB, settings.data_dir
        )

    def refusal(self, db: Session, seconds: float) -> str | None:
        """Why one more repetition of ``seconds`` [s] would not fit, or None."""
        upcoming = MARGIN * seconds * (largest_record_rate(db) or EPISODE_BYTES_PER_SECOND)
        if self.quota > 0:
            used = stored_bytes(db)
            if used + upcoming > self.quota:
                return (
                    f"the storage quota is reached: the records take {used / MB:.1f} MB of "
                    f"{self.quota / MB:.1f} MB and a repetition needs about {upcoming / MB:.1f} "
                    "MB more; prune old records (telerehab records prune --older-than DAYS) "
                    "or raise TELEREHAB_STORAGE_QUOTA_MB"
                )
        free = shutil.disk_usage(self.data_dir).free
        if free - upcoming < self.reserve:
            return (
                f"the disk is nearly full: {free / MB:.0f} MB free, {self.reserve / MB:.0f} MB "
                "are kept free; free disk space or prune old records (telerehab records prune "
                "--older-than DAYS)"
            )
        return None


def repetition_seconds(task: Any) -> float:
    """How long one repetition of a stored task lasts [s] (a task name or a polygon)."""
    if isinstance(task, dict):
        return float(task.get("duration", 10.0))
    from control.tasks import named_task

    return float(named_task(task).duration)
