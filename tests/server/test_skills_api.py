"""Skill models: fit from completed proposed sessions (pluggable fitter), list, use."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import httpx
import pytest

from server.db.crud.sessions import set_session_status
from server.db.models import TherapySession
from tests.server.server_testkit import LiveServer, make_settings, run_server, session_body


def fake_fitter(sessions: Sequence[TherapySession]) -> dict[str, Any]:
    return {
        "kind": "fake-pls",
        "n_sessions": len(sessions),
        "iterations": [len(s.iteration_rows) for s in sessions],
    }


@pytest.fixture
def fitted(database_url: str, tmp_path: Path) -> Iterator[tuple[LiveServer, httpx.Client, int]]:
    with run_server(make_settings(tmp_path, database_url), skill_fitter=fake_fitter) as live:
        live.add_user("therapist-a", "therapist")
        client = live.as_user("therapist-a")
        patient_id = client.post("/api/patients", json={"code": "p-1"}).json()["id"]
        yield live, client, patient_id


def _completed_session(
    live: LiveServer, client: httpx.Client, patient_id: int, **overrides: Any
) -> int:
    session_id: int = client.post(
        "/api/sessions", json=session_body(patient_id, **overrides)
    ).json()["id"]
    client.post(f"/api/sessions/{session_id}/start")
    with live.db() as db:
        set_session_status(db, session_id, "completed")
    return session_id


def test_fit_without_completed_sessions_names_the_task(
    fitted: tuple[LiveServer, httpx.Client, int],
) -> None:
    _, client, _ = fitted
    response = client.post("/api/skills", json={"task": "rectangle"})
    assert response.status_code == 422
    assert response.json()["detail"].endswith(
        "no completed proposed sessions of yours for task rectangle"
    )


def test_fit_stores_the_fitters_model_and_it_can_drive_a_reproduced_session(
    fitted: tuple[LiveServer, httpx.Client, int],
) -> None:
    live, client, patient_id = fitted
    used = [_completed_session(live, client, patient_id) for _ in range(2)]
    _completed_session(live, client, patient_id, task="rectangle")
    response = client.post("/api/skills", json={"task": "triangle", "name": "therapist A"})
    assert response.status_code == 201, response.text
    skill = response.json()
    assert skill["source_session_ids"] == used
    assert skill["model"] == {"kind": "fake-pls", "n_sessions": 2, "iterations": [0, 0]}
    assert client.get(f"/api/skills/{skill['id']}").json() == skill
    assert client.get("/api/skills").json()["total"] == 1
    reproduced = session_body(
        patient_id, method="reproduced", therapist={"kind": "none"}, skill_id=skill["id"]
    )
    assert client.post("/api/sessions", json=reproduced).status_code == 201
    other_task = {**reproduced, "task": "rectangle"}
    mismatch = client.post("/api/sessions", json=other_task)
    assert mismatch.status_code == 422
    assert "fitted for task triangle" in mismatch.json()["detail"]


def test_fit_with_unusable_session_ids_lists_them(
    fitted: tuple[LiveServer, httpx.Client, int],
) -> None:
    live, client, patient_id = fitted
    good = _completed_session(live, client, patient_id)
    running = client.post("/api/sessions", json=session_body(patient_id)).json()["id"]
    response = client.post("/api/skills", json={"task": "triangle", "session_ids": [good, running]})
    assert response.status_code == 422
    assert str([running]) in response.json()["detail"]


def test_default_fitter_explains_that_fitting_is_not_configured(live: LiveServer) -> None:
    live.add_user("therapist-a", "therapist")
    client = live.as_user("therapist-a")
    patient_id = client.post("/api/patients", json={"code": "p-1"}).json()["id"]
    _completed_session(live, client, patient_id)
    response = client.post("/api/skills", json={"task": "triangle"})
    assert response.status_code == 422
    assert "not configured" in response.json()["detail"]


def test_reproduced_session_with_unknown_skill_answers_404(live: LiveServer) -> None:
    live.add_user("therapist-a", "therapist")
    client = live.as_user("therapist-a")
    patient_id = client.post("/api/patients", json={"code": "p-1"}).json()["id"]
    body = session_body(patient_id, method="reproduced", therapist={"kind": "none"}, skill_id=42)
    response = client.post("/api/sessions", json=body)
    assert response.status_code == 404
    assert response.json()["errors"][0]["loc"] == ["body", "skill_id"]


def test_a_skill_model_can_be_renamed_and_an_unused_one_deleted_both_audited(
    fitted: tuple[LiveServer, httpx.Client, int],
) -> None:
    live, client, patient_id = fitted
    _completed_session(live, client, patient_id)
    skill_id = client.post("/api/skills", json={"task": "triangle"}).json()["id"]
    renamed = client.patch(f"/api/skills/{skill_id}", json={"name": "March cohort"})
    assert renamed.status_code == 200, renamed.text
    assert renamed.json()["name"] == "March cohort"
    assert client.patch(f"/api/skills/{skill_id}", json={"name": "a\nb"}).status_code == 422
    assert client.delete(f"/api/skills/{skill_id}").status_code == 204
    assert client.get(f"/api/skills/{skill_id}").status_code == 404
    live.add_user("auditor", "admin")
    actions = [e["action"] for e in live.as_user("auditor").get("/api/audit").json()["items"]]
    assert {"skill.rename", "skill.delete"} <= set(actions)


def test_a_skill_model_a_session_uses_is_not_deleted_and_the_answer_names_the_session(
    fitted: tuple[LiveServer, httpx.Client, int],
) -> None:
    live, client, patient_id = fitted
    _completed_session(live, client, patient_id)
    skill_id = client.post("/api/skills", json={"task": "triangle"}).json()["id"]
    body = session_body(
        patient_id, method="reproduced", therapist={"kind": "none"}, skill_id=skill_id
    )
    session_id = client.post("/api/sessions", json=body).json()["id"]
    response = client.delete(f"/api/skills/{skill_id}")
    assert response.status_code == 409
    assert f"#{session_id}" in response.json()["detail"]
    assert client.get(f"/api/skills/{skill_id}").status_code == 200
