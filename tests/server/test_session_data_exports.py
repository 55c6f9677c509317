"""Session data API: iterations, metric aggregates, CSV/NPZ records, summary, FHIR export."""

from __future__ import annotations

import csv
import hashlib
import io
import re
import statistics

import numpy as np
import pytest

from server.db.crud.incidents import IncidentDraft, add_incident
from server.db.crud.records import add_episode, add_iteration
from tests.server.server_testkit import (
    RECORD_UNITS,
    LiveServer,
    sample_metrics,
    sample_record,
    session_body,
)

N_SAMPLES = 400


@pytest.fixture
def stored(live: LiveServer) -> int:
    """A session with 2 iterations x 3 episodes and one stored policy update."""
    live.add_user("therapist-a", "therapist")
    client = live.as_user("therapist-a")
    patient_id = client.post("/api/patients", json={"code": "p-0042"}).json()["id"]
    session_id: int = client.post("/api/sessions", json=session_body(patient_id)).json()["id"]
    client.post(f"/api/sessions/{session_id}/start")
    with live.db() as db:
        for iteration in range(2):
            for episode in range(3):
                add_episode(
                    db,
                    session_id,
                    iteration,
                    episode,
                    sample_metrics(iteration, episode),
                    sample_record(N_SAMPLES, seed=episode),
                    units=RECORD_UNITS,
                )
        add_iteration(
            db,
            session_id,
            0,
            reference={"t": np.linspace(0, 8, 1000), "x": np.zeros((1000, 2))},
            gmr_mean=np.zeros((200, 2)),
            gmr_cov=np.tile(np.eye(2), (200, 1, 1)),
            via_points=[{"t": 2.05, "x": [0.5, 0.1]}],
            metrics={"M1_mean": 5.1},
        )
    return session_id


def test_metrics_aggregate_mean_and_sd_per_iteration(live: LiveServer, stored: int) -> None:
    body = live.as_user("therapist-a").get(f"/api/sessions/{stored}/metrics").json()
    first, second = body["iterations"]
    expected_m1 = [sample_metrics(0, j)["M1"] for j in range(3)]
    assert first["index"] == 0
    assert first["n_episodes"] == 3
    assert first["M1_mean"] == pytest.approx(statistics.fmean(expected_m1))
    assert first["M1_sd"] == pytest.approx(statistics.stdev(expected_m1))
    assert first["keypoint_error_mean"] == pytest.approx(0.02)
    assert second["M1_mean"] == pytest.approx(first["M1_mean"] + 1)
    assert [e["index"] for e in first["episodes"]] == [0, 1, 2]
    assert first["episodes"][1]["M2"] == pytest.approx(-1.51)
    assert first["episodes"][0]["keypoint_error_at_time"] == [0.01, 0.02, 0.03]
    assert first["iteration_metrics"] == {"M1_mean": 5.1}
    assert second["iteration_metrics"] is None


def test_iteration_detail_has_reference_gmr_and_via_points(live: LiveServer, stored: int) -> None:
    client = live.as_user("therapist-a")
    listing = client.get(f"/api/sessions/{stored}/iterations").json()
    assert [i["index"] for i in listing["items"]] == [0]
    detail = client.get(f"/api/sessions/{stored}/iterations/0", params={"max_points": 100}).json()
    assert len(detail["reference"]["t"]) == 100
    assert np.array(detail["gmr_cov"]).shape == (100, 2, 2)
    assert detail["via_points"] == [{"t": 2.05, "x": [0.5, 0.1]}]
    assert client.get(f"/api/sessions/{stored}/iterations/1").status_code == 404


def test_csv_record_has_units_in_the_header_and_one_row_per_sample(
    live: LiveServer, stored: int
) -> None:
    response = live.as_user("therapist-a").get(
        f"/api/sessions/{stored}/iterations/1/episodes/2/record", params={"format": "csv"}
    )
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("text/csv")
    rows = list(csv.reader(io.StringIO(response.text)))
    assert rows[0] == [
        "t[s]",
        "x_x[m]",
        "x_y[m]",
        "x_r_x[m]",
        "x_r_y[m]",
        "f_corr_x[N]",
        "f_corr_y[N]",
        "overruns[1]",
    ]
    assert len(rows) == 1 + N_SAMPLES
    disposition = response.headers["content-disposition"]  # file names count from 1
    assert disposition == f'attachment; filename="session{stored}_iteration2_episode3.csv"'
    record = sample_record(N_SAMPLES, seed=2)
    assert float(rows[5][5]) == pytest.approx(record["f_corr"][4, 0], rel=1e-7)  # float32


def test_npz_record_is_the_stored_blob_with_its_checksum(live: LiveServer, stored: int) -> None:
    response = live.as_user("therapist-a").get(
        f"/api/sessions/{stored}/iterations/0/episodes/1/record", params={"format": "npz"}
    )
    assert response.status_code == 200
    assert hashlib.sha256(response.content).hexdigest() == response.headers["x-checksum-sha256"]
    with np.load(io.BytesIO(response.content)) as archive:
        expected = sample_record(N_SAMPLES, 1)["f_corr"].astype(np.float32)  # stored float32
        np.testing.assert_array_equal(archive["f_corr"], expected)


def test_missing_episode_and_bad_format_are_4xx(live: LiveServer, stored: int) -> None:
    client = live.as_user("therapist-a")
    base = f"/api/sessions/{stored}/iterations/0/episodes"
    assert client.get(f"{base}/9/record").status_code == 404
    bad = client.get(f"{base}/0/record", params={"format": "xlsx"})
    assert bad.status_code == 422
    assert "csv" in bad.json()["detail"]
    assert "npz" in bad.json()["detail"]


def test_fhir_export_is_a_bundle_of_observations_with_ucum_units(
    live: LiveServer, stored: int
) -> None:
    response = live.as_user("therapist-a").get(
        f"/api/sessions/{stored}/export", params={"format": "fhir"}
    )
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("application/fhir+json")
    bundle = response.json()
    assert (bundle["resourceType"], bundle["type"]) == ("Bundle", "collection")
    observations = [e["resource"] for e in bundle["entry"]]
    assert len(observations) == 2 * 3 * 7  # iterations x episodes x metrics
    m1 = next(o for o in observations if o["code"]["coding"][0]["code"] == "M1-corrective-force")
    assert m1["resourceType"] == "Observation"
    assert m1["status"] == "final"
    assert m1["category"][0]["coding"][0]["code"] == "therapy"
    assert m1["subject"] == {"reference": "Patient/p-0042"}
    assert m1["valueQuantity"]["unit"] == "N"
    assert m1["valueQuantity"]["system"] == "http://unitsofmeasure.org"
    assert {o["valueQuantity"]["code"] for o in observations} == {"N", "1", "m"}
    iso_z = re.compile(r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d(\.\d+)?Z$")
    assert iso_z.match(m1["effectivePeriod"]["start"])
    assert iso_z.match(m1["effectivePeriod"]["end"])
    components = {c["code"]["text"]: c for c in m1["component"]}
    assert components["iteration"]["valueInteger"] == 1  # exports count from 1
    assert components["episode"]["valueInteger"] == 1
    numbers = {
        (c["iteration"]["valueInteger"], c["episode"]["valueInteger"])
        for o in observations
        for c in [{x["code"]["text"]: x for x in o["component"]}]
    }
    assert numbers == {(i, j) for i in (1, 2) for j in (1, 2, 3)}
    assert f"session-{stored}-iteration-2-episode-3-M1-corrective-force" in {
        o["identifier"][0]["value"] for o in observations
    }
    assert all(v is not None for o in observations for v in o.values())
    assert len({e["fullUrl"] for e in bundle["entry"]}) == len(bundle["entry"])


def test_fhir_incidents_and_a_cut_short_repetition_count_from_1_like_the_rest(
    live: LiveServer, stored: int
) -> None:
    """Before: an incident's iteration/episode components were the 0-based indices (block 1
    said 0) and its identifier the database id; a cut-short episode with metrics must not
    be exported as results."""
    client = live.as_user("therapist-a")
    client.post(f"/api/sessions/{stored}/pause")
    with live.db() as db:
        add_episode(
            db,
            stored,
            1,
            3,
            sample_metrics(1, 3),
            sample_record(50),
            units=RECORD_UNITS,
            partial=True,
        )
        clamp = IncidentDraft(
            "safety_limit", "human_force_clamped", "clamped", iteration=1, episode=2, duration=0.2
        )
        add_incident(db, stored, clamp)
        db.commit()
    bundle = client.get(f"/api/sessions/{stored}/export").json()
    observations = [e["resource"] for e in bundle["entry"]]
    safety = [o for o in observations if o["category"][0]["coding"][0]["code"] == "safety"]
    assert [o["identifier"][0]["value"] for o in safety] == [
        f"session-{stored}-incident-1",
        f"session-{stored}-incident-2",
    ]
    parts = {c["code"]["text"]: c for c in safety[1]["component"]}
    assert (parts["iteration"]["valueInteger"], parts["episode"]["valueInteger"]) == (2, 3)
    assert parts["duration"]["valueQuantity"]["value"] == 0.2
    results = [o for o in observations if o not in safety]
    assert len(results) == 2 * 3 * 7  # nothing of the cut-short 4th repetition of block 2
    assert not any("episode-4" in o["identifier"][0]["value"] for o in results)


def test_summary_reports_progress_and_trends(live: LiveServer, stored: int) -> None:
    body = live.as_user("therapist-a").get(f"/api/sessions/{stored}/summary").json()
    assert body["episodes_expected"] == 6
    assert body["episodes_stored"] == 6
    assert body["iterations_stored"] == 1
    assert body["M1"]["slope_per_iteration"] == pytest.approx(1.0)
    assert body["session"]["status"] == "running"
    assert body["active_duration_s"] >= 0


def test_patient_can_read_and_export_their_own_session(live: LiveServer, stored: int) -> None:
    live.add_user("patient-x", "patient")
    therapist = live.as_user("therapist-a")
    linked = live.add_patient("therapist-a", "p-0043", "patient-x")
    own = therapist.post("/api/sessions", json=session_body(linked)).json()["id"]
    patient = live.as_user("patient-x")
    assert patient.get(f"/api/sessions/{own}/export").status_code == 200
    assert patient.get(f"/api/sessions/{stored}/export").status_code == 404
