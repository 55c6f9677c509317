"""Health, readiness, log-in, tokens and the session cookie."""

from __future__ import annotations

from tests.server.server_testkit import PASSWORD, LiveServer


def test_health_answers_ok_without_login(live: LiveServer) -> None:
    response = live.client().get("/api/health")
    assert response.status_code == 200
    assert response.json()["status"] == "ok"
    assert response.json()["time"].endswith("Z")


def test_ready_reports_current_migration(live: LiveServer) -> None:
    body = live.client().get("/api/ready").json()
    assert body["status"] == "ready"
    assert body["migration_current"] == body["migration_head"] is not None


def test_token_login_returns_bearer_token_usable_on_me(live: LiveServer) -> None:
    live.add_user("therapist-a", "therapist")
    response = live.client().post(
        "/api/auth/token", data={"username": "therapist-a", "password": PASSWORD}
    )
    assert response.status_code == 200
    body = response.json()
    assert body["token_type"] == "bearer"
    me = live.client(body["access_token"]).get("/api/me")
    assert me.status_code == 200
    assert me.json()["username"] == "therapist-a"
    assert me.json()["role"] == "therapist"
