"""Fixtures for the fast web tests: the scene geometry and a live server whose runner is a
:class:`FakeManager` (real viser views and proxy, no control worker processes)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from control.geometry import SceneGeometry
from tests.web.fakes import FakeManager, home_poses


@pytest.fixture(scope="session")
def geometry() -> SceneGeometry:
    from control.scene import load_scene, scene_geometry

    return scene_geometry(load_scene())


@pytest.fixture(scope="session")
def poses() -> np.ndarray:
    return home_poses()


@dataclass
class World:
    """A running app with a fake manager, a therapist, two patients and one session."""

    live: Any
    manager: FakeManager
    session_id: int
    other_session_id: int

    @property
    def port(self) -> int:
        return int(self.live.base_url.rsplit(":", 1)[1])

    def token(self, username: str) -> str:
        return str(self.live.tokens.get(username) or self.live.login(username))

    def ws_url(self, role: str, session_id: int | None = None, token: str | None = None) -> str:
        sid = self.session_id if session_id is None else session_id
        query = f"?token={token}" if token else ""
        return f"ws://127.0.0.1:{self.port}/viz/{sid}/{role}{query}"


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory, poses: np.ndarray) -> Iterator[World]:
    from tests.server.server_testkit import make_settings, run_server

    manager = FakeManager(poses)
    tmp: Path = tmp_path_factory.mktemp("web")
    with run_server(make_settings(tmp, None), runner=manager) as live:
        live.add_user("ther", "therapist")
        live.add_user("ther2", "therapist")
        live.add_user("pat", "patient")
        live.add_user("pat2", "patient")
        ther = live.as_user("ther")
        p1 = {"id": live.add_patient("ther", "P-1", "pat")}
        p2 = {"id": live.add_patient("ther", "P-2", "pat2")}
        body = {
            "task": "triangle",
            "method": "proposed",
            "stage": 1,
            "patient": {"kind": "browser"},
            "therapist": {"kind": "browser"},
            "iterations": 1,
            "episodes": 2,
            "pace": "realtime",
        }
        s1 = ther.post("/api/sessions", json={**body, "patient_id": p1["id"]}).json()
        s2 = ther.post("/api/sessions", json={**body, "patient_id": p2["id"]}).json()
        assert ther.post(f"/api/sessions/{s1['id']}/start").status_code == 200
        assert live.app.state.views.views(s1["id"]) is not None
        yield World(live, manager, s1["id"], s2["id"])
