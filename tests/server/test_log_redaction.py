"""No token reaches a log (issue 11, item 6).

The hostile test found 131 full JWTs in uvicorn's log: every ``?token=`` of a WebSocket or
a page URL is written verbatim by uvicorn (its WebSocket lines go to ``uvicorn.error`` at INFO,
its access log prints the full request line). Here a real uvicorn with its access log on
serves requests that carry a token in the query string and in the Authorization header; the
captured output must name the paths but never contain a token.
"""

from __future__ import annotations

import io
import logging
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import pytest
import uvicorn
import websockets.sync.client as ws_client
from fastapi import FastAPI
from websockets.exceptions import InvalidStatus

from server.app import create_app
from server.logs import redact
from tests.server.server_testkit import make_settings


@contextmanager
def _uvicorn_with_access_log(app: FastAPI) -> Iterator[str]:
    config = uvicorn.Config(
        app,
        host="127.0.0.1",
        port=0,
        log_config=None,
        access_log=True,
        log_level="info",
        lifespan="on",
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        assert thread.is_alive(), "uvicorn did not start"
        assert time.monotonic() < deadline, "uvicorn did not start in time"
        time.sleep(0.02)
    port = server.servers[0].sockets[0].getsockname()[1]
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(30)


@contextmanager
def _captured() -> Iterator[io.StringIO]:
    """Everything uvicorn and the service log, from the service's own handler and from a
    plain handler on uvicorn's loggers (as a deployment's own log config would add)."""
    buffer = io.StringIO()
    plain = logging.StreamHandler(buffer)
    ours = [h for h in logging.getLogger("uvicorn").handlers if h.get_name() == "telerehab"]
    old_streams = [h.setStream(buffer) for h in ours if isinstance(h, logging.StreamHandler)]
    names = ("uvicorn.access", "uvicorn.error")
    for name in names:
        logging.getLogger(name).addHandler(plain)
    try:
        yield buffer
    finally:
        for name in names:
            logging.getLogger(name).removeHandler(plain)
        for handler, stream in zip(ours, old_streams, strict=True):
            if stream is not None and isinstance(handler, logging.StreamHandler):
                handler.setStream(stream)


def test_uvicorn_and_service_logs_never_contain_a_token(tmp_path: Path) -> None:
    settings = make_settings(tmp_path, None, log_level="INFO")
    app = create_app(settings)
    with _uvicorn_with_access_log(app) as base, _captured() as log:
        from server.db.crud.users import create_user

        with app.state.session_factory() as db:
            create_user(db, "ther-log", "therapist", app.state.passwords.hash("a-long-pass"))
            db.commit()
        form = {"username": "ther-log", "password": "a-long-pass"}
        token = httpx.post(f"{base}/api/auth/token", data=form).json()["access_token"]
        httpx.get(f"{base}/api/me?token={token}&x=1", headers={"Authorization": f"Bearer {token}"})
        httpx.get(f"{base}/viz/1/therapist/?access_token={token}")
        viz = f"{base.replace('http', 'ws')}/viz/1/therapist?token={token}"
        with pytest.raises(InvalidStatus, match="403"):  # no such session: the URL counts
            ws_client.connect(viz).close()
        with ws_client.connect(f"{base.replace('http', 'ws')}/api/sessions/1/live?token={token}"):
            pass
        time.sleep(0.3)
    text = log.getvalue()
    assert "/api/me" in text, text  # the access log did run
    assert "/api/sessions/1/live" in text, text  # uvicorn's WebSocket line did run
    assert token not in text
    assert token.split(".")[2] not in text  # not even the signature
    assert "token=[redacted]" in text


@pytest.mark.parametrize(
    ("raw", "clean"),
    [
        ("GET /x?token=abc.def-ghi&y=1", "GET /x?token=[redacted]&y=1"),
        ("/live?access_token=s3cr3t", "/live?access_token=[redacted]"),
        ("/a?password=hunter2 HTTP/1.1", "/a?password=[redacted] HTTP/1.1"),
        ("Authorization: Bearer abc.def", "Authorization: Bearer [redacted]"),
        ("'authorization': 'bearer xyz'", "'authorization': 'bearer [redacted]'"),
        (
            "cookie telerehab_session=abc.def; other=1",
            "cookie telerehab_session=[redacted]; other=1",
        ),
        ("nothing to hide /api/sessions?limit=5", "nothing to hide /api/sessions?limit=5"),
    ],
)
def test_redact_removes_credentials_and_keeps_the_rest(raw: str, clean: str) -> None:
    assert redact(raw) == clean


def test_redact_removes_a_bare_jwt() -> None:
    jwt = "eyJhbGciOiJIUzI1NiJ9.eyJzdWIiOiIxIn0.c2lnbmF0dXJlX2hlcmU"
    assert jwt not in redact(f"something went wrong with {jwt} here")
