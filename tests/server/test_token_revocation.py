"""Tokens carry the account's token version; deactivation, a password change and log-out bump
it, so every token issued before is refused from then on (issue 11, item 4).

Before this, a bearer token lived its full hour whatever happened to the account: log-out only
cleared the browser's cookie, and a reactivated account's old tokens worked again.
"""

from __future__ import annotations

import io

import httpx
import pytest

from server.cli import main
from server.db.crud.users import get_user_by_username
from tests.server.server_testkit import PASSWORD, LiveServer

NEW_PASSWORD = "a-brand-new-password"


def _fresh_token(live: LiveServer, username: str, password: str = PASSWORD) -> str:
    """A token that is not cached in ``live.tokens`` (so other helpers never reuse it)."""
    response = httpx.post(
        f"{live.base_url}/api/auth/token", data={"username": username, "password": password}
    )
    assert response.status_code == 200, response.text
    return str(response.json()["access_token"])


def test_an_old_token_is_refused_after_log_out(live: LiveServer) -> None:
    live.add_user("ther-l", "therapist")
    token, other = _fresh_token(live, "ther-l"), _fresh_token(live, "ther-l")
    assert live.client(token).get("/api/me").status_code == 200
    assert live.client(token).post("/api/auth/logout").status_code == 204
    assert live.client(token).get("/api/me").status_code == 401
    assert live.client(other).get("/api/me").status_code == 401  # log-out ends every log-in
    assert live.client(_fresh_token(live, "ther-l")).get("/api/me").status_code == 200


def test_log_out_with_the_cookie_revokes_the_cookie_token_too(live: LiveServer) -> None:
    live.add_user("ther-c", "therapist")
    with live.client() as browser:
        login = browser.post("/api/auth/login", data={"username": "ther-c", "password": PASSWORD})
        token = login.json()["access_token"]
        assert browser.post("/api/auth/logout").status_code == 204
    assert live.client(token).get("/api/me").status_code == 401


def test_changing_your_password_refuses_every_older_token(live: LiveServer) -> None:
    live.add_user("ther-p", "therapist")
    token = _fresh_token(live, "ther-p")
    body = {"current_password": PASSWORD, "new_password": NEW_PASSWORD}
    assert live.client(token).post("/api/me/password", json=body).status_code == 204
    assert live.client(token).get("/api/me").status_code == 401
    fresh = _fresh_token(live, "ther-p", NEW_PASSWORD)
    assert live.client(fresh).get("/api/me").status_code == 200


def test_a_wrong_current_password_changes_nothing(live: LiveServer) -> None:
    live.add_user("ther-w", "therapist")
    token = _fresh_token(live, "ther-w")
    body = {"current_password": "not-my-password", "new_password": NEW_PASSWORD}
    refused = live.client(token).post("/api/me/password", json=body)
    assert refused.status_code == 403
    assert "current password" in refused.json()["detail"]
    assert live.client(token).get("/api/me").status_code == 200


def test_an_admin_password_reset_refuses_the_accounts_older_tokens(live: LiveServer) -> None:
    live.add_user("admin", "admin")
    target = live.add_user("pat-r", "patient")
    token = _fresh_token(live, "pat-r")
    reset = live.as_user("admin").post(
        f"/api/users/{target.id}/password", json={"new_password": NEW_PASSWORD}
    )
    assert reset.status_code == 204, reset.text
    assert live.client(token).get("/api/me").status_code == 401
    assert live.client(_fresh_token(live, "pat-r", NEW_PASSWORD)).get("/api/me").status_code == 200


def test_reactivating_an_account_does_not_revive_its_old_tokens(live: LiveServer) -> None:
    live.add_user("admin", "admin")
    target = live.add_user("ther-d", "therapist")
    token = _fresh_token(live, "ther-d")
    admin = live.as_user("admin")
    assert admin.post(f"/api/users/{target.id}/deactivate").status_code == 200
    assert admin.post(f"/api/users/{target.id}/activate").status_code == 200
    assert live.client(token).get("/api/me").status_code == 401
    assert live.client(_fresh_token(live, "ther-d")).get("/api/me").status_code == 200


def test_password_changes_and_resets_are_audited(live: LiveServer) -> None:
    live.add_user("admin", "admin")
    target = live.add_user("ther-a2", "therapist")
    body = {"current_password": PASSWORD, "new_password": NEW_PASSWORD}
    live.client(_fresh_token(live, "ther-a2")).post("/api/me/password", json=body)
    live.as_user("admin").post(f"/api/users/{target.id}/password", json={"new_password": PASSWORD})
    entries = live.as_user("admin").get("/api/audit", params={"limit": 50}).json()["items"]
    actions = {e["action"] for e in entries if e["target"] == f"user:{target.id}"}
    assert {"user.password_change", "user.password_reset"} <= actions
    assert not any(PASSWORD in str(e) or NEW_PASSWORD in str(e) for e in entries)


def test_cli_deactivation_revokes_the_accounts_tokens(
    live: LiveServer, monkeypatch: pytest.MonkeyPatch
) -> None:
    if live.app.state.engine.dialect.name != "sqlite":
        pytest.skip("the CLI test points at the server's SQLite file")
    live.add_user("ther-cli", "therapist")
    token = _fresh_token(live, "ther-cli")
    settings = live.app.state.settings
    monkeypatch.setattr("sys.stdin", io.StringIO(""))
    code = main(
        [
            "users",
            "--data-dir",
            str(settings.data_dir),
            "--database-url",
            settings.effective_database_url,
            "deactivate",
            "--username",
            "ther-cli",
        ]
    )
    assert code == 0
    with live.db() as db:
        user = get_user_by_username(db, "ther-cli")
        assert user is not None
        assert user.active is False
        assert user.token_version == 1  # a later re-activation does not revive the token
    assert live.client(token).get("/api/me").status_code == 401
