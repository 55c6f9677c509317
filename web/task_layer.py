"""The task overlay of one view: paths, markers and force arrows in the patient's task plane.

Node names (stable; tests look them up in the browser):

=====================  ==========================================================
``/task/desired``      x_e, the desired motion (black)
``/task/reference``    x_r^i, the reference in use (blue, dotted)
``/task/actual``       the running episode's patient path (dark gray)
``/task/previous``     the previous episodes' paths (light gray, bounded)
``/task/gmr_mean``     GMR mean of the preference model (green), once available
``/task/gmr_band``     its +-2 SD band (translucent green)
``/task/via_points``   via-points of the current reference (red)
``/task/target``       where the reference is now (translucent blue ball, larger than the
                       handle so the handle shows inside it instead of hiding it)
``/task/patient``      the patient handle now (orange ball)
``/forces/...``        human forces as arrows at the handles
=====================  ==========================================================

The research layers (``/task/reference``, ``/task/gmr_mean``, ``/task/gmr_band``,
``/task/via_points``) are hidden unless :meth:`TaskLayer.set_research` shows them (the
therapist panel's "Advanced" toggle).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from control.geometry import SceneGeometry
from control.state import IterationOverlay, LiveFrame
from control.types import SIDES, Side
from web import paths
from web.forces import arrow_points

BLACK, BLUE, GRAY, LIGHT = (20, 20, 20), (30, 90, 230), (90, 90, 90), (175, 175, 175)
GREEN, RED, ORANGE, PURPLE = (30, 160, 70), (220, 30, 30), (245, 140, 30), (150, 60, 200)
FORCE_SCALE = 0.01  # [m/N] arrow length per newton
MIN_ARROW = 0.3  # [N] below this an arrow is hidden


@dataclass(frozen=True)
class LayerStyle:
    """What one role's view draws and how large (the patient view is larger and calmer)."""

    marker_radius: float = 0.034  # [m] patient marker: just over the 3 cm handle grip
    target_radius: float = 0.05  # [m] the target encloses the handle (translucent)
    line: float = 0.004  # [m] world thickness of paths
    history: bool = True  # previous episodes
    model: bool = True  # GMR mean/band and via-points
    arrows: tuple[Side, ...] = SIDES


class TaskLayer:
    """Creates the overlay nodes once and updates them in place."""

    def __init__(self, scene: Any, geometry: SceneGeometry, style: LayerStyle) -> None:
        self.scene, self.geometry, self.style = scene, geometry, style
        self.base, self.height = geometry.patient_base, geometry.task_height
        self.history = paths.PathHistory()
        self._history_version = -1
        self._overlay_previous = False
        self._arrows_visible: dict[str, bool] = {}
        self._via: Any = None
        self.research = False
        self._research_nodes: dict[str, Any] = {}
        self._add_nodes()

    # ---------------------------------------------------------------- construction
    def _add_nodes(self) -> None:
        s, style = self.scene, self.style
        empty, w = paths.EMPTY_SEGMENTS, style.line
        self.desired = s.add_line_segments("/task/desired", empty, BLACK, thickness=w)
        self.reference = s.add_line_segments(
            "/task/reference", empty, BLUE, thickness=w * 1.5, visible=False
        )
        self._research_nodes["reference"] = self.reference
        self.actual = s.add_line_segments("/task/actual", empty, GRAY, thickness=w)
        if style.history:
            self.previous = s.add_line_segments("/task/previous", empty, LIGHT, thickness=w * 0.7)
        r = style.marker_radius
        self.target = s.add_icosphere(
            "/task/target", radius=style.target_radius, color=BLUE, opacity=0.45, cast_shadow=False
        )
        self.patient = s.add_icosphere("/task/patient", radius=r, color=ORANGE, cast_shadow=False)
        self.arrows = {
            side: s.add_arrows(
                f"/forces/{side}",
                np.zeros((1, 2, 3), np.float32),
                ORANGE if side == "patient" else PURPLE,
                shaft_radius=0.009,
                head_radius=0.022,
                head_length=0.04,
                visible=False,
            )
            for side in style.arrows
        }

    # ---------------------------------------------------------------- per iteration
    def show_overlay(self, overlay: IterationOverlay) -> None:
        """Redraw the iteration's static paths (called when the overlay changes)."""
        world = self._world
        self.desired.points = paths.segments(world(overlay.desired), closed=True)
        self.reference.points = paths.dotted(world(overlay.reference))
        if not self.style.model:
            return
        self._show_model(overlay)
        if overlay.previous_paths and self.style.history:
            self._overlay_previous = True
            self.previous.points = paths.many_segments(
                overlay.previous_paths, self.base, self.height
            )

    def _show_model(self, overlay: IterationOverlay) -> None:
        s, shown = self.scene, self.research
        if len(overlay.gmr_mean) >= 2:
            mean = paths.segments(self._world(overlay.gmr_mean, 0.001))
            self._research_nodes["gmr_mean"] = s.add_line_segments(
                "/task/gmr_mean", mean, GREEN, thickness=self.style.line, visible=shown
            )
            vertices, faces = paths.band_mesh(
                overlay.gmr_mean, overlay.gmr_sd, self.base, self.height
            )
            self._research_nodes["gmr_band"] = s.add_mesh_simple(
                "/task/gmr_band",
                vertices,
                faces,
                color=GREEN,
                opacity=0.25,
                side="double",
                cast_shadow=False,
                receive_shadow=False,
                visible=shown,
            )
        if self._via is not None:
            self._via.remove()
            self._via = None
            self._research_nodes.pop("via_points", None)
        if len(overlay.via_points):
            self._via = s.add_point_cloud(
                "/task/via_points",
                self._world(overlay.via_points, 0.002).astype(np.float32),
                RED,
                point_size=0.025,
                point_shape="circle",
                visible=shown,
            )
            self._research_nodes["via_points"] = self._via

    def set_research(self, shown: bool) -> None:
        """Show or hide the research layers (x_r, preference mean and band, via-points)."""
        self.research = bool(shown)
        for node in self._research_nodes.values():
            node.visible = self.research

    # ---------------------------------------------------------------- per frame
    def update(self, frame: LiveFrame) -> None:
        """Move markers and arrows, extend the running path (inside ``server.atomic()``)."""
        self.target.position = self._world(np.asarray(frame.x_r), 0.002)[0]
        patient_xy = (frame.patient[0], frame.patient[1])
        self.patient.position = self._world(patient_xy, 0.002)[0]
        if frame.phase == "episode":
            self.history.add((frame.iteration, frame.episode), patient_xy)
            self.actual.points = paths.segments(self._world(self.history.current))
        if self.style.history and not self._overlay_previous:
            self._show_history()
        self._update_arrows(frame)

    def _show_history(self) -> None:
        if self.history.version != self._history_version:
            self._history_version = self.history.version
            self.previous.points = paths.many_segments(
                list(self.history.previous), self.base, self.height
            )

    def _update_arrows(self, frame: LiveFrame) -> None:
        origins = {
            "patient": _add(self.geometry.patient_base, frame.patient),
            "therapist": _add(self.geometry.therapist_base, frame.therapist),
        }
        forces = {"patient": frame.patient_force, "therapist": frame.therapist_force}
        for side, arrow in self.arrows.items():
            force = forces[side]
            show = bool(np.hypot(*force) >= MIN_ARROW)
            if show:
                arrow.points = arrow_points(origins[side], force, FORCE_SCALE)
            if self._arrows_visible.get(side) != show:
                arrow.visible = show
                self._arrows_visible[side] = show

    def _world(self, xy: Any, lift: float = 0.0) -> Any:
        return paths.to_world(np.asarray(xy, dtype=np.float64), self.base, self.height, lift)


def _add(
    a: tuple[float, float, float], b: tuple[float, float, float]
) -> tuple[float, float, float]:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])
