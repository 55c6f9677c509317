"""Episode and iteration storage: exact round trip, checksums, corruption detection."""

from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import update

from server.db.arrays import RecordCorruptError, RecordShapeError, sha256_hex
from server.db.crud.records import (
    DuplicateRecordError,
    add_episode,
    add_iteration,
    get_episode,
    get_iteration,
    iteration_arrays,
    load_episode_record,
)
from server.db.models import Episode
from tests.server.server_testkit import (
    RECORD_UNITS,
    LiveServer,
    sample_metrics,
    sample_record,
    session_body,
)


@pytest.fixture
def session_id(live: LiveServer) -> int:
    live.add_user("therapist-a", "therapist")
    client = live.as_user("therapist-a")
    patient_id = client.post("/api/patients", json={"code": "p-1"}).json()["id"]
    session: int = client.post("/api/sessions", json=session_body(patient_id)).json()["id"]
    return session


def test_episode_record_round_trips_with_its_checksum_exact_where_it_must_be(
    live: LiveServer, session_id: int
) -> None:
    record = sample_record(1234)
    with live.db() as db:
        row = add_episode(db, session_id, 0, 0, sample_metrics(0, 0), record, units=RECORD_UNITS)
        assert row.record_sha256 == sha256_hex(row.record)
        assert row.record_meta["dtypes"] == {n: str(d) for n, d in loaded_dtypes(record)}
    with live.db() as db:
        loaded = load_episode_record(db, session_id, 0, 0)
    assert list(loaded) == list(record)
    for name, array in record.items():
        narrowed = dict(loaded_dtypes(record))[name] == np.float32
        stored = array.astype(np.float32) if narrowed else array
        np.testing.assert_array_equal(loaded[name], stored)  # float32 rounding, nothing else
        assert loaded[name].dtype == stored.dtype
    np.testing.assert_array_equal(loaded["t"], record["t"])  # full precision (EXACT_FIELDS)
    assert loaded["f_corr"].dtype == np.float32
    assert loaded["overruns"].dtype == record["overruns"].dtype  # integers untouched


def loaded_dtypes(record: dict[str, np.ndarray]) -> list[tuple[str, np.dtype]]:
    """The dtype each field is stored with: float32 for float64 fields outside EXACT_FIELDS."""
    from server.db.arrays import EXACT_FIELDS

    return [
        (n, np.dtype("f4") if a.dtype == np.float64 and n not in EXACT_FIELDS else a.dtype)
        for n, a in record.items()
    ]


def test_corrupted_record_blob_is_detected(live: LiveServer, session_id: int) -> None:
    with live.db() as db:
        row = add_episode(db, session_id, 0, 0, sample_metrics(0, 0), sample_record())
        tampered = bytearray(row.record)
        tampered[len(tampered) // 2] ^= 0xFF
        db.execute(update(Episode).where(Episode.id == row.id).values(record=bytes(tampered)))
        db.commit()
    with live.db() as db, pytest.raises(RecordCorruptError, match="SHA-256"):
        load_episode_record(db, session_id, 0, 0)
    response = live.as_user("therapist-a").get(
        f"/api/sessions/{session_id}/iterations/0/episodes/0/record", params={"format": "npz"}
    )
    assert response.status_code == 500
    assert "integrity check" in response.json()["detail"]


def test_duplicate_episode_is_refused_and_the_first_is_kept(
    live: LiveServer, session_id: int
) -> None:
    with live.db() as db:
        first = add_episode(db, session_id, 0, 1, {"M1": 1.0}, sample_record())
        with pytest.raises(DuplicateRecordError):
            add_episode(db, session_id, 0, 1, {"M1": 2.0}, sample_record())
    with live.db() as db:
        stored = get_episode(db, session_id, 0, 1)
        assert stored is not None
        assert stored.id == first.id
        assert stored.metrics == {"M1": 1.0}


@pytest.mark.parametrize(
    ("record", "message"),
    [
        ({}, "no arrays"),
        ({"t": np.zeros(5), "x": np.zeros((4, 2))}, "differ in length"),
        ({"t": np.array(1.0)}, "scalar"),
        ({"label": np.array(["a", "b"])}, "dtype"),
    ],
)
def test_malformed_records_are_refused_before_storing(
    live: LiveServer, session_id: int, record: dict[str, np.ndarray], message: str
) -> None:
    with live.db() as db:
        with pytest.raises(RecordShapeError, match=message):
            add_episode(db, session_id, 0, 0, {}, record)
        assert get_episode(db, session_id, 0, 0) is None


def test_non_finite_metrics_are_stored_as_null(live: LiveServer, session_id: int) -> None:
    with live.db() as db:
        add_episode(
            db,
            session_id,
            0,
            0,
            {"M1": float("nan"), "M2": np.float64(-1.5), "interventions": np.int64(3)},
            sample_record(),
        )
    with live.db() as db:
        stored = get_episode(db, session_id, 0, 0)
        assert stored is not None
        assert stored.metrics == {"M1": None, "M2": -1.5, "interventions": 3}


def test_iteration_blobs_round_trip_and_verify(live: LiveServer, session_id: int) -> None:
    reference = {"t": np.linspace(0, 1, 50), "x": np.ones((50, 2))}
    mean, cov = np.zeros((20, 2)), np.tile(np.eye(2), (20, 1, 1))
    with live.db() as db:
        add_iteration(
            db,
            session_id,
            0,
            reference=reference,
            gmr_mean=mean,
            gmr_cov=cov,
            via_points=[{"t": 0.5, "x": [0.5, 0.1]}],
            metrics={"M1_mean": 4.0},
            therapist_state={"s": np.ones((20, 2))},
        )
    with live.db() as db:
        row = get_iteration(db, session_id, 0)
        assert row is not None
        arrays = iteration_arrays(row)
    np.testing.assert_array_equal(arrays.reference["x"], reference["x"])
    assert arrays.gmr is not None
    assert arrays.gmr["cov"].shape == (20, 2, 2)
    assert arrays.therapist_state is not None
    assert set(row.checksums) == {"reference", "gmr", "therapist_state"}
