"""The session report: refused while a session can still run; JSON and PDF with the blocks,
the comparison with the previous session of the same task, the therapist interventions, the
safety events (who paused, stopped, e-stopped, when) and the last block's figure."""

from __future__ import annotations

import io
import statistics
from datetime import UTC, datetime, timedelta
from typing import Any

import httpx
import pytest
from pypdf import PdfReader
from sqlalchemy import select

from server.db.crud.records import add_episode, add_iteration, list_episodes
from server.db.crud.sessions import set_session_status
from server.db.models import AuditEntry
from server.export.report_pdf import number
from server.export.safety import lifecycle_incidents, safety_events
from tests.server.server_testkit import RECORD_UNITS, LiveServer, sample_record, session_body

T0 = datetime(2026, 3, 1, 10, 0, tzinfo=UTC)


def _metrics(session: int, iteration: int, episode: int) -> dict[str, Any]:
    """Distinct, known values per session/block/repetition (the report must show them)."""
    return {
        "M1": 7.0 - 2 * session - iteration + 0.13 * episode,
        "M2": -2.2 + 0.1 * session + 0.01 * episode,
        "keypoint_error": 0.031 - 0.008 * session - 0.002 * iteration + 0.0007 * episode,
        "interventions": 3 - session + episode % 2,
    }


@pytest.fixture
def sessions(live: LiveServer) -> dict[str, int]:
    """Two triangle sessions of one patient: the first completed, the second paused,
    resumed and e-stopped by the patient after 2 blocks x 2 repetitions each."""
    live.add_user("therapist-a", "therapist")
    live.add_user("patient-a", "patient")
    patient_id = live.add_patient("therapist-a", "p-0042", "patient-a")
    therapist = live.as_user("therapist-a")
    ids = {}
    for k, name in enumerate(("previous", "current")):
        body = session_body(patient_id, iterations=2, episodes=2)
        ids[name] = therapist.post("/api/sessions", json=body).json()["id"]
        therapist.post(f"/api/sessions/{ids[name]}/start")
        with live.db() as db:
            for i in range(2):
                for j in range(2):
                    record = sample_record(60, seed=j)
                    add_episode(db, ids[name], i, j, _metrics(k, i, j), record, units=RECORD_UNITS)
            add_iteration(
                db,
                ids[name],
                1,
                reference={"t": sample_record(60)["t"]},
                via_points=[
                    {"t": 0.0, "x": [0.4, -0.15], "source": "start"},
                    {"t": 2.5, "x": [0.52, 0.04], "source": "therapist"},
                ],
                metrics={},
            )
    with live.db() as db:
        set_session_status(db, ids["previous"], "completed")
    therapist.post(f"/api/sessions/{ids['current']}/pause", json={"reason": "patient tired"})
    therapist.post(f"/api/sessions/{ids['current']}/resume")
    live.as_user("patient-a").post(f"/api/sessions/{ids['current']}/estop")
    ids["patient"] = patient_id
    return ids


def _block_means(live: LiveServer, session_id: int, key: str) -> list[float]:
    with live.db() as db:
        episodes = list_episodes(db, session_id)
    return [statistics.fmean(e.metrics[key] for e in episodes if e.iteration == i) for i in (0, 1)]


def _totals(live: LiveServer, session_id: int, key: str) -> list[float]:
    with live.db() as db:
        return [e.metrics[key] for e in list_episodes(db, session_id)]


def test_a_session_stopped_before_any_repetition_still_has_a_report(live: LiveServer) -> None:
    live.add_user("therapist-a", "therapist")
    client = live.as_user("therapist-a")
    patient_id = live.add_patient("therapist-a", "p-1")
    session_id = client.post("/api/sessions", json=session_body(patient_id)).json()["id"]
    client.post(f"/api/sessions/{session_id}/start")
    client.post(f"/api/sessions/{session_id}/stop")
    body = client.get(f"/api/sessions/{session_id}/report").json()
    assert (body["blocks"], body["overlay"], body["totals"]["repetitions"]) == ([], None, 0)
    text = _pdf_text(client.get(f"/api/sessions/{session_id}/report.pdf"))
    assert "No repetition was stored." in text
    assert "0 of 6" in text


def test_report_is_refused_while_the_session_can_still_run(live: LiveServer) -> None:
    live.add_user("therapist-a", "therapist")
    client = live.as_user("therapist-a")
    patient_id = live.add_patient("therapist-a", "p-1")
    session_id = client.post("/api/sessions", json=session_body(patient_id)).json()["id"]
    for path in ("report", "report.pdf"):
        response = client.get(f"/api/sessions/{session_id}/{path}")
        assert response.status_code == 409
        assert "completed, stopped, faulted" in response.json()["detail"]


def test_report_compares_each_block_with_the_previous_session_of_the_task(
    live: LiveServer, sessions: dict[str, int]
) -> None:
    report = live.as_user("therapist-a").get(f"/api/sessions/{sessions['current']}/report")
    assert report.status_code == 200, report.text
    body = report.json()
    assert body["status"] == "stopped"
    assert body["patient_code"] == "p-0042"
    assert [b["number"] for b in body["blocks"]] == [1, 2]
    now = _block_means(live, sessions["current"], "M1")
    before = _block_means(live, sessions["previous"], "M1")
    assert [b["assistance"] for b in body["blocks"]] == pytest.approx(now)
    assert [b["previous_assistance"] for b in body["blocks"]] == pytest.approx(before)
    assert body["previous"]["session_id"] == sessions["previous"]
    assert body["totals"]["repetitions"] == 4
    assert body["totals"]["interventions"] == sum(
        _totals(live, sessions["current"], "interventions")
    )
    assert body["overlay"]["block"] == 2
    assert len(body["overlay"]["patient_paths"]) == 2
    assert body["overlay"]["via_points"] == [
        {"t": 2.5, "x": 0.52, "y": 0.04, "source": "therapist"}
    ]


def test_safety_events_name_who_paused_and_e_stopped_and_when(
    live: LiveServer, sessions: dict[str, int]
) -> None:
    body = live.as_user("patient-a").get(f"/api/sessions/{sessions['current']}/report").json()
    events = body["safety_events"]
    assert [(e["kind"], e["who"]) for e in events] == [
        ("pause", "therapist-a (therapist)"),
        ("estop", "patient-a (patient)"),
    ]
    assert events[0]["reason"] == "patient tired"
    assert events[0]["duration"] >= 0
    assert events[0]["ended_at"] is not None
    assert body["safety_source"] == "audit"
    with live.db() as db:
        estop = db.scalars(select(AuditEntry).where(AuditEntry.action == "session.estop")).one()
    assert datetime.fromisoformat(events[1]["at"]) == estop.time


def _pdf_text(response: httpx.Response) -> str:
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "application/pdf"
    reader = PdfReader(io.BytesIO(response.content))
    return "\n".join(page.extract_text() for page in reader.pages)


def test_pdf_parses_and_shows_the_stored_numbers(
    live: LiveServer, sessions: dict[str, int]
) -> None:
    text = _pdf_text(
        live.as_user("therapist-a").get(f"/api/sessions/{sessions['current']}/report.pdf")
    )
    assert "p-0042" in text
    assert "triangle" in text
    assert "proposed" in text
    assert "4 of 4" in text  # repetitions done of planned
    for session in ("current", "previous"):
        for value in _block_means(live, sessions[session], "M1"):
            assert number(value) in text, f"assistance {value} of the {session} session"
        for value in _block_means(live, sessions[session], "keypoint_error"):
            assert number(value, scale=100) in text, f"corner error {value} m, {session}"
    mean_now = statistics.fmean(_totals(live, sessions["current"], "M1"))
    mean_before = statistics.fmean(_totals(live, sessions["previous"], "M1"))
    assert f"{mean_now - mean_before:+.2f}" in text
    interventions = sum(_totals(live, sessions["current"], "interventions"))
    assert f"Therapist interventions {interventions:g}" in text
    assert "Safety events" in text
    assert "EMERGENCY STOP" in text
    assert "patient-a (patient)" in text
    assert "therapist-a" in text
    assert "patient tired" in text


def test_pdf_download_is_audited(live: LiveServer, sessions: dict[str, int]) -> None:
    live.as_user("patient-a").get(f"/api/sessions/{sessions['current']}/report.pdf")
    with live.db() as db:
        entries = db.scalars(select(AuditEntry).where(AuditEntry.action == "session.report")).all()
    assert [(e.actor, e.target) for e in entries] == [
        ("patient-a", f"session:{sessions['current']}")
    ]


def test_safety_section_takes_incident_records_of_the_incidents_api_shape() -> None:
    incident = {
        "id": 7,
        "kind": "link_loss",
        "actor": None,
        "actor_role": None,
        "at": T0,
        "session_time": 12.5,
        "iteration": 2,
        "episode": 1,
        "reason_code": "link.timeout",
        "message": "no input for 0.25 s",
        "ended_at": T0 + timedelta(seconds=3),
        "duration": 3.0,
    }
    (event,) = safety_events([incident])
    assert (event.kind, event.what, event.who) == ("link_loss", "link loss", "system")
    assert event.reason == "link.timeout: no input for 0.25 s"
    assert (event.iteration, event.episode, event.duration) == (2, 1, 3.0)


def _entry(entry_id: int, action: str, seconds: float, actor_id: int | None = 1) -> AuditEntry:
    return AuditEntry(
        id=entry_id,
        time=T0 + timedelta(seconds=seconds),
        actor_id=actor_id,
        actor="ther" if actor_id else None,
        action=action,
        target="session:1",
        details={},
    )


def test_a_pause_lasts_until_whatever_ends_it() -> None:
    entries = [
        _entry(1, "session.start", 0),
        _entry(2, "session.pause", 10),
        _entry(3, "session.resume", 25),
        _entry(4, "session.pause", 40),
        _entry(5, "session.stop", 44),
    ]
    incidents = lifecycle_incidents(entries, {1: "therapist"}, T0)
    assert [(i["kind"], i["session_time"], i["duration"]) for i in incidents] == [
        ("pause", 10.0, 15.0),
        ("pause", 40.0, 4.0),
        ("stop", 44.0, None),
    ]
    assert {i["actor_role"] for i in incidents} == {"therapist"}
