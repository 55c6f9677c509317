"""Episodes (metrics + 1 kHz record) and iterations (policy update results).

The session manager calls ``add_episode`` after each finished episode; it commits at once,
so a crash never loses a completed episode. ``add_iteration`` stores the policy update that
follows the J episodes of an iteration.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, defer

from server.db.arrays import (
    ArrayDict,
    RecordCorruptError,
    decode_arrays,
    encode_arrays,
    sha256_hex,
    validate_record,
)
from server.db.jsonsafe import json_safe
from server.db.models import Episode, Iteration

DEFAULT_SAMPLE_RATE = 1000.0  # [Hz]


class DuplicateRecordError(Exception):
    """An episode or iteration with this key is already stored."""


@dataclass(frozen=True)
class IterationArrays:
    """Decoded blobs of one iteration; ``gmr`` holds ``mean`` (N, d) and ``cov`` (N, d, d)."""

    reference: ArrayDict
    gmr: ArrayDict | None
    therapist_state: ArrayDict | None


def add_episode(
    db: Session,
    session_id: int,
    iteration: int,
    index: int,
    metrics: Mapping[str, Any],
    record: Mapping[str, np.ndarray],
    *,
    units: Mapping[str, str] | None = None,
    sample_rate: float = DEFAULT_SAMPLE_RATE,
    started_at: datetime | None = None,
    partial: bool = False,
) -> Episode:
    """Store one finished episode and commit.

    ``record`` maps field names to arrays of shape (T,) or (T, k) sampled at
    ``sample_rate`` [Hz]; ``units`` maps field names to unit strings (``"m"``, ``"N"``,
    ``"s"``...) and is used for CSV headers. NaN/inf metrics are stored as ``null``.
    Raises ``RecordShapeError`` for unequal lengths or non-numeric arrays and
    ``DuplicateRecordError`` if (session, iteration, index) already exists. ``partial``
    marks an episode cut short by a stop or e-stop (evidence, no metrics).
    """
    n_samples = validate_record(record)
    blob = encode_arrays(record)
    meta = {
        "n_samples": n_samples,
        "sample_rate": float(sample_rate),
        "fields": {name: list(np.shape(value)) for name, value in record.items()},
        "dtypes": {name: str(np.asarray(value).dtype) for name, value in record.items()},
        "units": dict(units or {}),
    }
    row = Episode(
        session_id=session_id,
        iteration=iteration,
        index=index,
        metrics=json_safe(dict(metrics)),
        record=blob,
        record_sha256=sha256_hex(blob),
        record_meta=meta,
        started_at=started_at,
        partial=partial,
    )
    _commit_new(db, row, f"episode {index} of iteration {iteration} in session {session_id}")
    return row


def _commit_new(db: Session, row: Episode | Iteration, what: str) -> None:
    """Insert in a savepoint so a duplicate leaves the caller's other objects usable."""
    try:
        with db.begin_nested():
            db.add(row)
    except IntegrityError:
        db.commit()
        raise DuplicateRecordError(
            f"{what} is already stored (or the session is unknown)"
        ) from None
    db.commit()


def get_episode(db: Session, session_id: int, iteration: int, index: int) -> Episode | None:
    return db.scalar(
        select(Episode).where(
            Episode.session_id == session_id,
            Episode.iteration == iteration,
            Episode.index == index,
        )
    )


def list_episodes(db: Session, session_id: int, iteration: int | None = None) -> Sequence[Episode]:
    """Episodes of a session (optionally one iteration), in (iteration, index) order.

    The blobs are not loaded (deferred) so listing metrics stays cheap.
    """
    query = select(Episode).options(defer(Episode.record)).where(Episode.session_id == session_id)
    if iteration is not None:
        query = query.where(Episode.iteration == iteration)
    return db.scalars(query.order_by(Episode.iteration, Episode.index)).all()


def list_episodes_of_sessions(db: Session, session_ids: Sequence[int]) -> Sequence[Episode]:
    """Episodes (blobs deferred) of several sessions, in (session, iteration, index) order."""
    if not session_ids:
        return []
    query = (
        select(Episode)
        .options(defer(Episode.record))
        .where(Episode.session_id.in_(list(session_ids)))
        .order_by(Episode.session_id, Episode.iteration, Episode.index)
    )
    return db.scalars(query).all()


def episode_record(row: Episode) -> ArrayDict:
    """Decode a row's record after verifying its checksum (``RecordCorruptError``)."""
    return decode_arrays(row.record, row.record_sha256)


def verify_episode(row: Episode) -> bytes:
    """The stored npz bytes, after verifying the checksum."""
    if sha256_hex(row.record) != row.record_sha256:
        raise RecordCorruptError(
            f"episode record (session {row.session_id}, iteration {row.iteration}, "
            f"episode {row.index}) does not match its SHA-256 checksum"
        )
    return row.record


def load_episode_record(db: Session, session_id: int, iteration: int, index: int) -> ArrayDict:
    """The stored record as arrays; raises ``LookupError`` or ``RecordCorruptError``."""
    row = get_episode(db, session_id, iteration, index)
    if row is None:
        raise LookupError(f"no episode {index} of iteration {iteration} in session {session_id}")
    return episode_record(row)


def add_iteration(
    db: Session,
    session_id: int,
    index: int,
    *,
    reference: Mapping[str, np.ndarray],
    via_points: Sequence[Any],
    metrics: Mapping[str, Any],
    gmr_mean: np.ndarray | None = None,
    gmr_cov: np.ndarray | None = None,
    therapist_state: Mapping[str, np.ndarray] | None = None,
) -> Iteration:
    """Store the policy update after iteration ``index`` and commit.

    ``reference``: the next reference, e.g. ``{"t": (T,), "x": (T, 2), "v": (T, 2)}``;
    ``gmr_mean`` (N, d) and ``gmr_cov`` (N, d, d) from GMR; ``via_points`` a JSON-able list
    (e.g. ``[{"t": s, "x": [m, m], "force": [N, N]}]``); ``therapist_state`` arrays such as
    the PLS state ``s_i``.
    """
    blobs: dict[str, bytes | None] = {
        "reference": encode_arrays(reference),
        "gmr": _gmr_blob(gmr_mean, gmr_cov),
        "therapist_state": encode_arrays(therapist_state) if therapist_state else None,
    }
    row = Iteration(
        session_id=session_id,
        index=index,
        reference=blobs["reference"],
        gmr=blobs["gmr"],
        therapist_state=blobs["therapist_state"],
        via_points=json_safe(list(via_points)),
        metrics=json_safe(dict(metrics)),
        checksums={name: sha256_hex(b) for name, b in blobs.items() if b is not None},
    )
    _commit_new(db, row, f"iteration {index} of session {session_id}")
    return row


def _gmr_blob(mean: np.ndarray | None, cov: np.ndarray | None) -> bytes | None:
    arrays = {k: v for k, v in (("mean", mean), ("cov", cov)) if v is not None}
    return encode_arrays(arrays) if arrays else None


def get_iteration(db: Session, session_id: int, index: int) -> Iteration | None:
    return db.scalar(
        select(Iteration).where(Iteration.session_id == session_id, Iteration.index == index)
    )


def list_iterations(db: Session, session_id: int) -> Sequence[Iteration]:
    return db.scalars(
        select(Iteration).where(Iteration.session_id == session_id).order_by(Iteration.index)
    ).all()


def iteration_arrays(row: Iteration) -> IterationArrays:
    """Decode an iteration's blobs, verifying each checksum (``RecordCorruptError``)."""

    def load(name: str, blob: bytes | None) -> ArrayDict | None:
        return None if blob is None else decode_arrays(blob, row.checksums.get(name, ""))

    return IterationArrays(
        reference=decode_arrays(row.reference, row.checksums.get("reference", "")),
        gmr=load("gmr", row.gmr),
        therapist_state=load("therapist_state", row.therapist_state),
    )
