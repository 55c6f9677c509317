"""SessionViews without a browser: one frame per body, poses applied per frame, overlay and
markers, and who may drag or press a button."""

from __future__ import annotations

import contextlib
import functools
import io
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from control.geometry import SceneGeometry
from control.state import IterationOverlay, LiveFrame
from control.types import Side
from tests.web.rawclient import in_thread  # own event loop: Playwright may hold the main one
from web import SessionInfo, SessionViews, ViewCallbacks, Viewer
from web.panels import progress_percent, progress_text
from web.robot import body_node, capsule_mesh
from web.views import GRAB_NODE, PROBE_NODE

THER = Viewer(1, "ther", "therapist")
PAT = Viewer(2, "pat", "patient")


@dataclass
class Calls:
    forces: list[tuple[str, tuple[float, float], Viewer]] = field(default_factory=list)
    clears: list[str] = field(default_factory=list)
    actions: list[tuple[str, Viewer]] = field(default_factory=list)

    def action(self, action: str, viewer: Viewer) -> str | None:
        """Record a button press; the lifecycle answers nothing (it went through)."""
        self.actions.append((action, viewer))
        return None

    def callbacks(self) -> ViewCallbacks:
        return ViewCallbacks(
            lambda side, f, t, v, seen: self.forces.append((side, f, v)),
            self.clears.append,
            self.action,
        )


@pytest.fixture(scope="module")
def setup(geometry: SceneGeometry) -> Iterator[tuple[SessionViews, Calls]]:
    calls = Calls()
    info = SessionInfo(4, "proposed", 2, 3, "P-1", browser_patient=False, browser_therapist=True)
    with contextlib.redirect_stdout(io.StringIO()):
        views = SessionViews(geometry, info, calls.callbacks())
    yield views, calls
    with contextlib.redirect_stdout(io.StringIO()):
        views.close()


def frame(poses: np.ndarray, **changes: Any) -> LiveFrame:
    base = LiveFrame(
        time=1.0,
        iteration=0,
        episode=0,
        status="running",
        phase="episode",
        x_e=(0.5, 0.0),
        x_r=(0.5, 0.01),
        patient=(0.5, 0.0, 0.4),
        therapist=(0.5, 0.0, 0.4),
        corrective_force=(1.0, 0.0),
        patient_force=(0.0, 0.0),
        therapist_force=(0.0, 0.0),
        f_ext_therapist=(0.0, 0.0),
        body_poses=poses,
        wall_time=1.0,
    )
    return replace(base, **changes)


def nodes(views: SessionViews, role: Side) -> dict[str, Any]:
    return dict(views.views[role].server.scene._handle_from_node_name)


def test_capsule_mesh_is_closed_and_spans_its_length() -> None:
    vertices, faces = capsule_mesh(0.05, 0.1)
    assert faces.max() < len(vertices)
    assert vertices[:, 2].max() == pytest.approx(0.15)
    assert vertices[:, 2].min() == pytest.approx(-0.15)


def test_one_frame_per_body_with_its_geoms_as_children(
    setup: tuple[SessionViews, Calls], geometry: SceneGeometry
) -> None:
    views, _ = setup
    names = nodes(views, "therapist")
    for body in geometry.bodies:
        assert body_node(body.name) in names
        children = [
            n for n in names if n.startswith(body_node(body.name) + "/g") and n[-1].isdigit()
        ]
        assert len(children) == len(body.geoms)


def test_publishing_moves_only_body_frames_and_shows_the_robot(
    setup: tuple[SessionViews, Calls], poses: np.ndarray
) -> None:
    views, _ = setup
    view = views.views["patient"]
    assert not view.frames[0].visible  # no pose yet: hidden
    moved = poses.copy()
    moved[:, 0] += 0.01
    views.publish(frame(moved))
    assert np.allclose(view.frames[3].position, moved[3, :3])
    assert np.allclose(view.frames[3].wxyz, moved[3, 3:])
    assert all(f.visible for f in view.frames)


def test_markers_follow_the_reference_and_the_patient_handle(
    setup: tuple[SessionViews, Calls], poses: np.ndarray, geometry: SceneGeometry
) -> None:
    views, _ = setup
    views.publish(frame(poses, x_r=(0.55, 0.05), patient=(0.45, -0.02, 0.4)))
    layer = views.views["therapist"].layer
    base = geometry.patient_base
    assert np.allclose(layer.target.position[:2], (0.55 + base[0], 0.05 + base[1]))
    assert np.allclose(layer.patient.position[:2], (0.45 + base[0], -0.02 + base[1]))


def test_force_arrows_show_only_above_the_threshold(
    setup: tuple[SessionViews, Calls], poses: np.ndarray
) -> None:
    views, _ = setup
    arrows = views.views["therapist"].layer.arrows
    views.publish(frame(poses, therapist_force=(12.0, 0.0)))
    assert arrows["therapist"].visible
    assert not arrows["patient"].visible
    views.publish(frame(poses, therapist_force=(0.0, 0.0)))
    assert not arrows["therapist"].visible


def test_the_overlay_draws_the_model_on_the_therapist_view_only(
    setup: tuple[SessionViews, Calls],
) -> None:
    views, _ = setup
    t = np.linspace(0, 2 * np.pi, 50)
    path = np.column_stack([0.5 + 0.1 * np.cos(t), 0.1 * np.sin(t)])
    overlay = IterationOverlay(1, path, path, path, np.full_like(path, 0.01), path[:2])
    views.show_overlay(overlay)
    therapist, patient = nodes(views, "therapist"), nodes(views, "patient")
    for name in ("/task/gmr_mean", "/task/gmr_band", "/task/via_points"):
        assert name in therapist
        assert name not in patient
    for name in ("/task/desired", "/task/reference", "/task/actual", PROBE_NODE):
        assert name in therapist
        assert name in patient


def test_finished_episodes_become_the_gray_history(
    setup: tuple[SessionViews, Calls], poses: np.ndarray
) -> None:
    views, _ = setup
    layer = views.views["therapist"].layer
    for episode in (0, 1):
        for k in range(5):
            views.publish(frame(poses, episode=episode, patient=(0.5 + 0.01 * k, 0.0, 0.4)))
    assert len(layer.history.previous) == 1
    assert layer.previous.points.shape[0] >= 4


def test_only_a_draggable_side_gets_a_grab_handle(setup: tuple[SessionViews, Calls]) -> None:
    views, _ = setup
    assert GRAB_NODE["therapist"] in nodes(views, "therapist")
    assert GRAB_NODE["patient"] not in nodes(views, "patient")  # simulated patient


def drag_event(client_id: int, phase: str, pull: float = 0.1) -> SimpleNamespace:
    client = SimpleNamespace(notes=[])
    client.add_notification = lambda title, body, **kw: client.notes.append(title)
    return SimpleNamespace(
        client_id=client_id,
        client=client,
        phase=phase,
        start_position=(0.5, 0.6, 0.4),
        end_position=(0.5 + pull, 0.6, 0.4),
    )


def test_drags_count_only_for_the_admitted_therapist(setup: tuple[SessionViews, Calls]) -> None:
    views, calls = setup
    view = views.views["therapist"]
    view.admissions.bind_client(10, views.admit("therapist", THER))
    view.admissions.bind_client(11, views.admit("therapist", PAT))
    calls.forces.clear()
    anonymous = drag_event(12, "start")
    for event in (anonymous, drag_event(11, "start")):
        in_thread(functools.partial(view._on_drag, event))
    assert calls.forces == []
    assert anonymous.client.notes == ["Dragging is not yours here"]
    in_thread(lambda: view._on_drag(drag_event(10, "start")))
    in_thread(lambda: view._on_drag(drag_event(10, "update", pull=0.2)))
    assert [(s, v) for s, _, v in calls.forces] == [("therapist", THER)] * 2
    assert calls.forces[-1][1][0] == pytest.approx(20.0, rel=0.2)
    in_thread(lambda: view._on_drag(drag_event(10, "end")))
    assert calls.clears[-1] == "therapist"
    assert not view.spring.active


def test_buttons_act_as_the_admitted_viewer_and_refuse_anonymous_clients(
    setup: tuple[SessionViews, Calls],
) -> None:
    views, calls = setup
    view = views.views["therapist"]
    view.admissions.bind_client(20, views.admit("therapist", THER))
    view._press("pause", drag_event(20, "click"))
    anonymous = drag_event(21, "click")
    view._press("estop", anonymous)
    assert calls.actions[-1] == ("pause", THER)
    assert ("estop", THER) not in calls.actions
    assert anonymous.client.notes == ["Not allowed"]
    view._press("clear", anonymous)  # releasing is always allowed
    assert calls.clears[-1] == "therapist"


def test_progress_is_one_based_and_complete_at_the_end(poses: np.ndarray) -> None:
    info = SessionInfo(1, "proposed", 2, 3)
    f = frame(poses, iteration=1, episode=2)
    assert progress_text(f, info) == ("Block 2 of 2", "Repetition 3 of 3")
    assert progress_percent(f, info) == pytest.approx(100 * 5 / 6)
    assert progress_percent(replace(f, status="completed"), info) == 100.0


def test_the_gain_slider_sets_the_spring_for_the_therapist_only(
    setup: tuple[SessionViews, Calls],
) -> None:
    views, _ = setup
    view = views.views["therapist"]
    view.admissions.bind_client(30, views.admit("therapist", THER))
    mine = SimpleNamespace(value=250.0)  # the slider as the therapist's client set it
    view._gain_changed(SimpleNamespace(client_id=30, target=mine))
    assert view.spring.gain == 250.0
    theirs = SimpleNamespace(value=40.0)  # ... and as an anonymous client set it
    view._gain_changed(SimpleNamespace(client_id=31, target=theirs))
    assert view.spring.gain == 250.0
    assert theirs.value == 250.0  # put back
