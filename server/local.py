"""Running the app under uvicorn in a background thread on a free loopback port.

Used by the benchmarks (``telerehab bench live|sessions|viz``) and by the tests: one place
for the start/wait/stop dance instead of a copy per caller.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


@contextmanager
def serve_in_thread(
    app: Any, *, name: str = "uvicorn-local", timeout: float = 60.0
) -> Iterator[str]:
    """Serve ``app`` on 127.0.0.1 (free port) until the block ends; yields the base URL."""
    import uvicorn

    config = uvicorn.Config(
        app,
        host="127.0.0.1",
        port=0,
        log_config=None,
        access_log=False,
        lifespan="on",
        log_level="warning",
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, name=name, daemon=True)
    thread.start()
    deadline = time.monotonic() + timeout
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("uvicorn did not start (see the log above)")
        time.sleep(0.02)
    port = server.servers[0].sockets[0].getsockname()[1]
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(timeout)


@contextmanager
def local_service(data_dir: Path, username: str, password: str) -> Iterator[tuple[str, Any]]:
    """The full service (real runner, SQLite under ``data_dir``) with one therapist account."""
    from server.app import create_app
    from server.db.crud.users import create_user
    from server.settings import Settings

    settings = Settings(
        data_dir=data_dir,
        port=0,
        log_level="WARNING",
        argon2_time_cost=1,
        argon2_memory_cost=1024,
        argon2_parallelism=1,
    )
    app = create_app(settings)
    with serve_in_thread(app, name="uvicorn-bench") as base:
        with app.state.session_factory() as db:
            create_user(db, username, "therapist", app.state.passwords.hash(password))
            db.commit()
        yield base, app
