"""Tickets from the proxy bind viser clients to the authenticated viewer, once."""

from __future__ import annotations

import asyncio
import time

import pytest
import viser

from tests.web.rawclient import connect, in_thread
from web.identity import TICKET_HEADER, Admissions, Viewer, handshake_ticket

THER = Viewer(1, "ther", "therapist")


def test_a_ticket_binds_one_client_once() -> None:
    admissions = Admissions()
    ticket = admissions.admit(THER)
    assert admissions.bind_client(3, ticket) == THER
    assert admissions.bind_client(4, ticket) is None  # replayed
    assert admissions.viewer_of(3) == THER
    assert admissions.viewer_of(4) is None


def test_an_expired_or_missing_ticket_leaves_the_client_anonymous(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    admissions = Admissions(ttl=1.0)
    ticket = admissions.admit(THER)
    real = time.monotonic
    monkeypatch.setattr("web.identity.time.monotonic", lambda: real() + 2.0)
    assert admissions.bind_client(1, ticket) is None
    assert admissions.bind_client(2, None) is None
    assert admissions.bind_client(2, "") is None


def test_forget_drops_a_disconnected_client() -> None:
    admissions = Admissions()
    admissions.bind_client(5, admissions.admit(THER))
    assert admissions.forget(5) == THER
    assert admissions.viewers() == []


def test_the_handshake_header_is_visible_to_the_view_for_pinned_viser() -> None:
    """Guards the one private viser attribute web.identity relies on (viser==1.1.1)."""
    assert viser.__version__ == "1.1.1"
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    seen: list[str | None] = []
    try:

        async def open_and_look() -> None:
            async with connect(
                f"ws://127.0.0.1:{server.get_port()}", headers={TICKET_HEADER: "abc"}
            ):
                for _ in range(50):
                    ids = list(server._websock_server._live_connections)
                    if ids:
                        seen.append(handshake_ticket(server, ids[-1]))
                        return
                    await asyncio.sleep(0.02)

        in_thread(open_and_look)
    finally:
        server.stop()
    assert seen == ["abc"]
    assert handshake_ticket(server, 12345) is None
