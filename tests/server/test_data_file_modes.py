"""The data directory and the files in it are private to the service's account (issue 11,
item 7): the hostile test found ``telerehab.db`` world-readable (0644). SQLite creates the
``-wal`` and ``-shm`` files next to it with the database file's own mode."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from tests.server.server_testkit import make_settings, run_server


def _mode(path: Path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.fixture(autouse=True)
def _permissive_umask() -> object:
    old = os.umask(0o022)  # what most deployments run with
    yield
    os.umask(old)


def test_a_fresh_data_directory_and_its_files_are_owner_only(tmp_path: Path) -> None:
    data = tmp_path / "data"
    with run_server(make_settings(data, None)) as live:
        live.add_user("ther-m", "therapist")  # a write: the WAL and shared-memory files exist
        live.login("ther-m")
        files = sorted(p.name for p in data.iterdir())
        modes = {p.name: _mode(p) for p in data.iterdir()}
    assert _mode(data) == 0o700
    assert {"telerehab.db", "telerehab.db-wal", "telerehab.db-shm", "secret_key"} <= set(files)
    assert {name: mode for name, mode in modes.items() if mode != 0o600} == {}


def test_an_existing_world_readable_database_is_made_private(tmp_path: Path) -> None:
    data = tmp_path / "old"
    data.mkdir(mode=0o755)
    old = data / "telerehab.db"
    old.touch(mode=0o644)
    os.chmod(old, 0o644)
    with run_server(make_settings(data, None)):
        pass
    assert _mode(data) == 0o700
    assert _mode(old) == 0o600
