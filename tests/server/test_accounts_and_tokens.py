"""Accounts (admin), patient records, token validity, and the browser session cookie."""

from __future__ import annotations

from datetime import timedelta

import jwt

from server.db.types import utcnow
from tests.server.server_testkit import PASSWORD, LiveServer


def test_admin_creates_lists_and_deactivates_accounts(live: LiveServer) -> None:
    live.add_user("admin", "admin")
    admin = live.as_user("admin")
    created = admin.post(
        "/api/users", json={"username": "therapist-z", "role": "therapist", "password": PASSWORD}
    )
    assert created.status_code == 201
    user = created.json()
    assert "password" not in str(user)
    assert user["active"] is True
    duplicate = admin.post(
        "/api/users", json={"username": "therapist-z", "role": "therapist", "password": PASSWORD}
    )
    assert duplicate.status_code == 409
    token = live.login("therapist-z")
    assert admin.get("/api/users").json()["total"] == 2
    assert admin.post(f"/api/users/{user['id']}/deactivate").json()["active"] is False
    assert live.client(token).get("/api/me").status_code == 401
    assert (
        live.client()
        .post("/api/auth/token", data={"username": "therapist-z", "password": PASSWORD})
        .status_code
        == 401
    )
    assert admin.post(f"/api/users/{user['id']}/activate").json()["active"] is True
    assert live.client(token).get("/api/me").status_code == 401  # revoked for good
    assert live.client(live.login("therapist-z")).get("/api/me").status_code == 200


def test_admin_cannot_deactivate_themself(live: LiveServer) -> None:
    admin_id = live.add_user("admin", "admin").id
    response = live.as_user("admin").post(f"/api/users/{admin_id}/deactivate")
    assert response.status_code == 409


def test_admin_sees_no_clinical_data(live: LiveServer) -> None:
    live.add_user("admin", "admin")
    response = live.as_user("admin").get("/api/sessions")
    assert response.status_code == 403
    assert "therapist or patient" in response.json()["detail"]


def test_therapist_cannot_claim_a_patient_account_by_its_username(live: LiveServer) -> None:
    """Issue 11 item 7: a therapist linked ANY unlinked patient account by naming it, and
    the 201 told them the username exists. Naming an account is no longer a way to link
    one: the answer is the same refusal for a real, an unknown and a therapist's username,
    and the account stays unlinked (links come from the record, an invitation or an admin).
    """
    live.add_user("therapist-a", "therapist")
    live.add_user("therapist-b", "therapist")
    live.add_user("patient-a", "patient")
    b = live.as_user("therapist-b")
    claims = [
        b.post("/api/patients", json={"code": "p-0009", "username": name})
        for name in ("patient-a", "nobody-here", "therapist-a")
    ]
    assert {r.status_code for r in claims} == {422}
    assert claims[0].content == claims[1].content == claims[2].content
    assert live.as_user("patient-a").get("/api/me").json()["patient_ids"] == []
    assert b.get("/api/patients").json()["total"] == 0


def test_patient_codes_are_unique_per_therapist(live: LiveServer) -> None:
    live.add_user("therapist-a", "therapist")
    live.add_user("therapist-b", "therapist")
    a, b = live.as_user("therapist-a"), live.as_user("therapist-b")
    created = a.post("/api/patients", json={"code": "p-0001"})
    assert created.status_code == 201
    assert created.json()["code"] == "p-0001"
    assert created.json()["username"] is None
    assert a.post("/api/patients", json={"code": "p-0001"}).status_code == 409
    assert b.post("/api/patients", json={"code": "p-0001"}).status_code == 201


def test_expired_forged_and_garbage_tokens_are_401(live: LiveServer) -> None:
    user = live.add_user("therapist-a", "therapist")
    key = live.app.state.tokens._key
    now = utcnow()
    expired = jwt.encode(
        {
            "sub": str(user.id),
            "role": "therapist",
            "iss": "telerehab",
            "iat": now - timedelta(hours=2),
            "exp": now - timedelta(hours=1),
        },
        key,
    )
    forged = jwt.encode(
        {
            "sub": str(user.id),
            "role": "admin",
            "iss": "telerehab",
            "iat": now,
            "exp": now + timedelta(hours=1),
        },
        "a-different-key-of-enough-length!!",
    )
    for token in (expired, forged, "garbage", jwt.encode({"sub": "1"}, key)):
        response = live.client(token).get("/api/me")
        assert response.status_code == 401
        assert response.headers["www-authenticate"] == "Bearer"


def test_cookie_login_authenticates_the_browser_and_logout_clears_it(live: LiveServer) -> None:
    live.add_user("therapist-a", "therapist")
    with live.client() as browser:
        response = browser.post(
            "/api/auth/login", data={"username": "therapist-a", "password": PASSWORD}
        )
        assert response.status_code == 200
        cookie = response.headers["set-cookie"].lower()
        assert "httponly" in cookie
        assert "samesite=strict" in cookie
        assert browser.get("/api/me").json()["username"] == "therapist-a"
        same_origin = browser.post(
            "/api/patients", json={"code": "p-7"}, headers={"Origin": live.base_url}
        )
        assert same_origin.status_code == 201
        cross = browser.post(
            "/api/patients", json={"code": "p-8"}, headers={"Origin": "https://evil.example"}
        )
        assert cross.status_code == 403
        assert "origin" in cross.json()["detail"]
        assert browser.post("/api/auth/logout").status_code == 204
        assert browser.get("/api/me").status_code == 401
