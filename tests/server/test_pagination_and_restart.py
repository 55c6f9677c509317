"""Paginated lists, and crash recovery: live sessions become ``interrupted`` on restart."""

from __future__ import annotations

from pathlib import Path

from server.db.crud.sessions import get_session
from tests.server.server_testkit import LiveServer, make_settings, run_server, session_body


def _therapist_with_sessions(live: LiveServer, count: int) -> tuple[list[int], int]:
    live.add_user("therapist-a", "therapist")
    client = live.as_user("therapist-a")
    patient_id = client.post("/api/patients", json={"code": "p-1"}).json()["id"]
    ids = [
        client.post("/api/sessions", json=session_body(patient_id)).json()["id"]
        for _ in range(count)
    ]
    return ids, patient_id


def test_session_list_pages_newest_first_with_total(live: LiveServer) -> None:
    ids, _ = _therapist_with_sessions(live, 7)
    client = live.as_user("therapist-a")
    pages = [
        client.get("/api/sessions", params={"limit": 3, "offset": o}).json() for o in (0, 3, 6, 9)
    ]
    assert [p["total"] for p in pages] == [7, 7, 7, 7]
    assert [[i["id"] for i in p["items"]] for p in pages] == [
        ids[::-1][0:3],
        ids[::-1][3:6],
        ids[::-1][6:7],
        [],
    ]
    assert pages[0]["limit"] == 3
    assert pages[1]["offset"] == 3


def test_session_list_filters_by_status_and_patient(live: LiveServer) -> None:
    ids, patient_id = _therapist_with_sessions(live, 3)
    client = live.as_user("therapist-a")
    client.post(f"/api/sessions/{ids[0]}/start")
    running = client.get("/api/sessions", params={"status": "running"}).json()
    assert [i["id"] for i in running["items"]] == [ids[0]]
    assert client.get("/api/sessions", params={"patient_id": patient_id}).json()["total"] == 3
    assert client.get("/api/sessions", params={"patient_id": 999}).json()["total"] == 0


def test_sessions_left_running_or_paused_are_interrupted_after_restart(
    database_url: str, tmp_path: Path
) -> None:
    settings = make_settings(tmp_path, database_url)
    with run_server(settings) as live:
        ids, _ = _therapist_with_sessions(live, 4)
        client = live.as_user("therapist-a")
        client.post(f"/api/sessions/{ids[0]}/start")
        client.post(f"/api/sessions/{ids[1]}/start")
        client.post(f"/api/sessions/{ids[1]}/pause")
        client.post(f"/api/sessions/{ids[2]}/stop")
    with run_server(settings) as restarted:
        client = restarted.as_user("therapist-a")
        statuses = [client.get(f"/api/sessions/{i}").json() for i in ids]
        assert [s["status"] for s in statuses] == [
            "interrupted",
            "interrupted",
            "stopped",
            "created",
        ]
        assert "server restarted while the session was running" in statuses[0]["status_reason"]
        assert statuses[0]["allowed_actions"] == ["resume", "stop", "estop"]
        resumed = client.post(f"/api/sessions/{ids[0]}/resume").json()
        assert resumed["status"] == "running"
        assert client.post(f"/api/sessions/{ids[1]}/stop").json()["status"] == "stopped"
        with restarted.db() as db:
            assert get_session(db, ids[0]).started_at is not None
