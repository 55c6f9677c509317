"""Bad input never crashes and never corrupts: 4xx with the stable error shape naming the field."""

from __future__ import annotations

import json
from typing import Any

import httpx
import pytest

from server.runner import NullRunner
from tests.server.server_testkit import LiveServer, session_body


@pytest.fixture(scope="module")
def therapist(module_live: LiveServer) -> tuple[httpx.Client, int]:
    """Shared by the module: tests compare session counts before and after, never absolute."""
    module_live.add_user("therapist-a", "therapist")
    client = module_live.as_user("therapist-a")
    patient = client.post("/api/patients", json={"code": "p-0042"}).json()
    return client, patient["id"]


def _locs(response: httpx.Response) -> list[str]:
    return [".".join(str(p) for p in e["loc"]) for e in response.json().get("errors", [])]


def _post_raw(client: httpx.Client, body: str) -> httpx.Response:
    return client.post("/api/sessions", content=body, headers={"Content-Type": "application/json"})


def _count_sessions(client: httpx.Client) -> int:
    total: int = client.get("/api/sessions").json()["total"]
    return total


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_numbers_are_refused_naming_the_field(
    therapist: tuple[httpx.Client, int], literal: str
) -> None:
    client, patient_id = therapist
    before = _count_sessions(client)
    body = json.dumps(
        session_body(
            patient_id, task={"corners": [[0.4, 0.0], [0.6, 0.0], [0.5, 0.1]], "duration": 9.0}
        )
    )
    response = _post_raw(client, body.replace("9.0", literal))
    assert response.status_code == 422
    assert any(loc.endswith("duration") for loc in _locs(response)), response.text
    assert _count_sessions(client) == before


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"colour": "blue"}, "colour"),
        ({"iterations": 0}, "iterations"),
        ({"iterations": 51}, "iterations"),
        ({"episodes": 21}, "episodes"),
        ({"iterations": "5"}, "iterations"),
        ({"iterations": True}, "iterations"),
        ({"stage": 3}, "stage"),
        ({"method": "magic"}, "method"),
        ({"pace": "slow"}, "pace"),
        ({"task": "circle"}, "task"),
        ({"task": {"corners": [[0.4, 0.0], [0.6, 0.0]], "duration": 9}}, "corners"),
        ({"task": {"corners": [[0.4, 0.0], [0.6, 0.0], [0.9, 0.1]], "duration": 9}}, "corners"),
        ({"task": {"corners": [[0.4, 0.0], [0.6, 0.0], [0.5, 0.1]], "duration": 2}}, "duration"),
        ({"patient": {"kind": "robot"}}, "patient"),
        ({"patient": {"kind": "simulated", "seed": -1}}, "seed"),
        ({"therapist": {"kind": "simulated", "extra": 1}}, "extra"),
        ({"parameters": {"max_corrective_force": 500}}, "max_corrective_force"),
        ({"parameters": {"gain": 3}}, "gain"),
    ],
)
def test_invalid_session_bodies_answer_422_naming_the_field(
    therapist: tuple[httpx.Client, int], change: dict[str, Any], field: str
) -> None:
    client, patient_id = therapist
    before = _count_sessions(client)
    response = client.post("/api/sessions", json=session_body(patient_id, **change))
    assert response.status_code == 422, response.text
    body = response.json()
    assert set(body) <= {"detail", "errors", "allowed_actions"}
    assert field in body["detail"] or any(field in loc for loc in _locs(response)), body
    assert _count_sessions(client) == before


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"method": "reproduced", "therapist": {"kind": "none"}}, ["skill_id"]),
        (
            {"method": "reproduced", "skill_id": 1, "therapist": {"kind": "simulated"}},
            ["therapist.kind", "'none'"],
        ),
        ({"method": "proposed", "therapist": {"kind": "none"}}, ["therapist.kind", "simulated"]),
        ({"method": "baseline1", "skill_id": 3}, ["skill_id", "reproduced"]),
        ({"pace": "fast", "patient": {"kind": "browser"}}, ["pace", "realtime"]),
        (
            {"task": {"corners": [[0.3, 0.0], [0.7, 0.0], [0.5, 0.3]], "duration": 4.0}},
            ["duration", "needs >="],
        ),
        ({"task": {"corners": [[0.3, 0.0], [0.4, 0.0], [0.5, 0.0]], "duration": 10.0}}, ["line"]),
        (  # a bow tie: its shoelace area is ~0, so it used to read "do they lie on a line?"
            {
                "task": {
                    "corners": [[0.3, -0.1], [0.6, 0.1], [0.6, -0.1], [0.3, 0.1]],
                    "duration": 12,
                }
            },
            ["sides 1-2 and 3-4 cross", "in order around the shape"],
        ),
        (
            {"task": {"corners": [[0.4, 0.0], [0.4, 0.0], [0.5, 0.1]], "duration": 10}},
            ["corners 1 and 2"],
        ),
    ],
)
def test_inconsistent_sessions_explain_what_would_work(
    therapist: tuple[httpx.Client, int], change: dict[str, Any], words: list[str]
) -> None:
    client, patient_id = therapist
    response = client.post("/api/sessions", json=session_body(patient_id, **change))
    assert response.status_code == 422
    for word in words:
        assert word in response.json()["detail"], response.json()


def test_baseline1_may_run_without_therapist(therapist: tuple[httpx.Client, int]) -> None:
    client, patient_id = therapist
    body = session_body(patient_id, method="baseline1", therapist={"kind": "none"})
    assert client.post("/api/sessions", json=body).status_code == 201


def test_custom_polygon_inside_the_workspace_is_accepted(
    therapist: tuple[httpx.Client, int],
) -> None:
    client, patient_id = therapist
    task = {"corners": [[0.35, -0.1], [0.65, -0.1], [0.65, 0.1], [0.35, 0.1]], "duration": 12.0}
    response = client.post("/api/sessions", json=session_body(patient_id, task=task))
    assert response.status_code == 201
    assert response.json()["task"] == task
    assert response.json()["status"] == "created"


def test_malformed_json_answers_422(therapist: tuple[httpx.Client, int]) -> None:
    client, _ = therapist
    response = _post_raw(client, '{"patient_id": 1,')
    assert response.status_code == 422
    assert response.json()["errors"][0]["type"] == "json_invalid"


def test_oversized_body_answers_413(therapist: tuple[httpx.Client, int]) -> None:
    client, _ = therapist
    response = _post_raw(client, json.dumps({"padding": "x" * (2 * 1024 * 1024)}))
    assert response.status_code == 413


@pytest.mark.parametrize(
    "path",
    [
        "/api/sessions/0",
        "/api/sessions/abc",
        "/api/sessions/99999999999999999999",
        "/api/sessions?limit=0",
        "/api/sessions?limit=201",
        "/api/sessions?offset=-1",
        "/api/sessions?status=flying",
    ],
)
def test_out_of_range_path_and_query_values_answer_422(
    therapist: tuple[httpx.Client, int], path: str
) -> None:
    client, _ = therapist
    response = client.get(path)
    assert response.status_code == 422, response.text
    assert response.json()["errors"]


def test_unknown_ids_answer_404_with_a_hint(therapist: tuple[httpx.Client, int]) -> None:
    client, _patient_id = therapist
    assert client.get("/api/sessions/12345").status_code == 404
    response = client.post("/api/sessions", json=session_body(12345))
    assert response.status_code == 404
    assert response.json()["errors"][0]["loc"] == ["body", "patient_id"]


def test_illegal_transition_answers_409_with_allowed_actions(
    therapist: tuple[httpx.Client, int],
) -> None:
    client, patient_id = therapist
    session_id = client.post("/api/sessions", json=session_body(patient_id)).json()["id"]
    response = client.post(f"/api/sessions/{session_id}/pause")
    assert response.status_code == 409
    assert response.json()["allowed_actions"] == ["start", "stop", "estop"]
    assert "cannot pause a session that is created" in response.json()["detail"]
    assert client.get(f"/api/sessions/{session_id}").json()["status"] == "created"


def test_unexpected_error_is_a_logged_500_without_internals(
    module_live: LiveServer, therapist: tuple[httpx.Client, int], monkeypatch: pytest.MonkeyPatch
) -> None:
    client, patient_id = therapist
    session_id = client.post("/api/sessions", json=session_body(patient_id)).json()["id"]
    assert isinstance(module_live.runner, NullRunner)

    def broken(_session_id: int) -> None:
        raise RuntimeError("<object internals>")  # a fault inside the runner: the route fails

    monkeypatch.setattr(module_live.runner, "latest_state", broken)
    response = client.get(f"/api/sessions/{session_id}/state")
    assert response.status_code == 500
    assert set(response.json()) == {"detail"}
    assert "internal server error" in response.json()["detail"]
    assert "object" not in response.json()["detail"]
    assert response.headers["x-request-id"] in response.json()["detail"]


def test_lone_surrogates_in_passwords_and_reasons_never_crash(module_live: LiveServer) -> None:
    module_live.add_user("admin-x", "admin")
    admin = module_live.as_user("admin-x")
    body = '{"username": "odd-pw", "role": "patient", "password": "\\ud800-long-enough"}'
    created = admin.post("/api/users", content=body, headers={"Content-Type": "application/json"})
    assert created.status_code in (201, 422)
    login = module_live.client().post(
        "/api/auth/token",
        content=b"username=odd-pw&password=%ED%A0%80",
        headers={"Content-Type": "application/x-www-form-urlencoded"},
    )
    assert login.status_code == 401
    reason = module_live.as_user("admin-x").post(
        "/api/sessions/1/stop",
        content='{"reason": "\\ud800"}',
        headers={"Content-Type": "application/json"},
    )
    assert reason.status_code < 500


def test_a_bad_username_is_a_422_in_plain_words_with_the_field_given_separately(
    module_live: LiveServer,
) -> None:
    """The text once read "body.username: String should match pattern ..."; people read the
    ``detail``, programs read where the fault lies from ``errors[].loc`` and ``field``."""
    module_live.add_user("admin-v", "admin")
    body = {"username": "no spaces!", "role": "therapist", "password": "a-long-password"}
    response = module_live.as_user("admin-v").post("/api/users", json=body)
    assert response.status_code == 422, response.text
    answer = response.json()
    assert "body." not in answer["detail"]
    where = [(e["loc"], e["field"]) for e in answer["errors"]]
    assert where == [(["body", "username"], "username")]


def test_a_field_error_is_its_message_alone_with_the_field_given_separately(
    therapist: tuple[httpx.Client, int],
) -> None:
    client, _ = therapist
    response = client.post("/api/sessions", json=session_body(999_999))
    assert response.status_code == 404, response.text
    answer = response.json()
    assert answer["detail"].startswith("patient not found"), answer
    assert [e["field"] for e in answer["errors"]] == ["patient_id"]
