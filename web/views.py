"""The two 3D views of one live session, each its own :class:`viser.ViserServer`.

viser has one scene per server and passes no URL parameters to it, so the patient view and
the therapist view are two servers bound to 127.0.0.1 on free ports; browsers reach them only
through the server's authenticated same-origin proxy (``/viz/{session}/{role}/``).

Everything that acts on the session is injected as plain callables (:class:`ViewCallbacks`);
this package never imports the server. A drag or a button press counts only when the viser
client was admitted by the proxy (see :mod:`web.identity`) and the viewer's role may do it:
the therapist's handle on the therapist view, the patient's handle on the patient view (and
only when that side is a browser human).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from control.geometry import SceneGeometry
from control.state import IterationOverlay, LinkStatus, LiveFrame
from control.types import SIDES, Side
from web.forces import DragSpring
from web.identity import Admissions, Viewer, handshake_ticket, live_connection
from web.liveness import FrameLog, HeartbeatStats, Liveness, SentFrame
from web.panels import ACK, PatientPanel, SessionInfo, TherapistPanel
from web.robot import add_robot, body_node, move_bodies
from web.task_layer import ORANGE, PURPLE, LayerStyle, TaskLayer
from web.words import links_text

GRAB_NODE = {side: body_node(f"{side}/handle") + "/grab" for side in SIDES}
PROBE_NODE = "/probe"  # hidden latency probe: position.x = probe_time() at each publish
UNADMITTED_CODE = 4403  # close code for a connection that did not come through the proxy
PROBE_PERIOD = 100.0  # [s] the probe carries perf_counter() modulo this (see probe_time)
STYLES = {
    "patient": LayerStyle(
        marker_radius=0.036, target_radius=0.055, line=0.006, history=False, model=False
    ),
    "therapist": LayerStyle(),
}
CAMERAS = {  # (position, look_at) [m], world frame, z up: the exercise area, not the floor
    "patient": ((1.05, -0.6, 1.05), (0.5, -0.6, 0.4)),  # the patient's workspace, ~50 deg down
    "therapist": ((1.35, 0.0, 1.55), (0.5, 0.0, 0.38)),  # both workspaces, ~54 deg down
}
GRAB_RADIUS = 0.08  # [m] a forgiving grab target around the handle (the grip is 3 cm)
FLOOR = (1.2, 2.4)  # [m] grid under both arms' workspaces (x, y)
HOLD_TIMEOUT = 1.0  # [s] heartbeats answered later than this do not count for the round trip


@dataclass(frozen=True)
class ViewCallbacks:
    """What the views may ask of the session (provided by the server).

    submit_force(side, (fx, fy) [N], stamp [s, time.time()], viewer, seen): a browser
    force; ``seen`` the frame the viewer was looking at when they sent it (the one this view
    sent them one measured round trip ago; None when unknown).
    clear_force(side): release that side's browser force at once.
    lifecycle(action, viewer) -> None | error text: pause | resume | stop | estop.
    """

    submit_force: Callable[[Side, tuple[float, float], float, Viewer, SentFrame | None], None]
    clear_force: Callable[[Side], None]
    lifecycle: Callable[[str, Viewer], str | None]


def probe_time() -> float:
    """``time.perf_counter() % PROBE_PERIOD`` [s].

    viser skips a position that ``np.allclose`` (rtol 1e-5) deems unchanged, so a raw
    perf_counter() of a machine up for days (~1e5 s) would hide updates 33 ms apart; the
    modulo keeps the tolerance below 1 ms. A receiver on the same machine gets the latency as
    ``(time.perf_counter() - x) % PROBE_PERIOD``.
    """
    return time.perf_counter() % PROBE_PERIOD


def drag_role(view: Side) -> Side:
    """The role that may drag on a view: the therapist on the therapist view, the patient on
    the patient view (each pulls their own arm's handle)."""
    return view


class RoleView:
    """One viser server: robot, task layer, probe, a GUI panel and (maybe) a drag handle."""

    def __init__(
        self, role: Side, geometry: SceneGeometry, info: SessionInfo, callbacks: ViewCallbacks
    ) -> None:
        self.role, self.geometry, self.info, self.callbacks = role, geometry, info, callbacks
        self.server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        self.admissions = Admissions()
        self._last_poses: np.ndarray | None = None
        self._handle: tuple[float, float, float] = _handle_world(geometry, role, None)
        self._build_scene()
        self.panel: TherapistPanel | PatientPanel = (
            TherapistPanel(self.server.gui, info, self._press)
            if role == "therapist"
            else PatientPanel(self.server.gui, info, self._press)
        )
        self.spring = DragSpring(self._send_force, self._release_force, liveness=info.input_ttl)
        self.liveness = Liveness(self.server, self.spring.alive)
        self.sent = FrameLog()  # what this view sent its clients, for the drags' seen frame
        if isinstance(self.panel, TherapistPanel):
            self.panel.gain.on_update(self._gain_changed)
            self.panel.advanced.on_update(self._advanced_changed)
        self._add_grab_handle()
        # viser's private connection-level hook (viser 1.1.1 is pinned): runs before the
        # scene is sent, unlike on_client_connect (which waits for the first camera message)
        self.server._websock_server.on_client_connect(self._gate)
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)

    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def draggable(self) -> bool:
        """Whether this view's own handle takes browser forces in this session."""
        return (
            self.info.browser_therapist if self.role == "therapist" else self.info.browser_patient
        )

    # ------------------------------------------------------------------ scene
    def _build_scene(self) -> None:
        scene = self.server.scene
        position, look_at = CAMERAS[self.role]
        self.server.initial_camera.position = position
        self.server.initial_camera.look_at = look_at
        self.server.initial_camera.up = (0.0, 0.0, 1.0)
        scene.add_grid(
            "/floor",
            width=FLOOR[0],
            height=FLOOR[1],
            cell_size=0.1,
            section_size=0.5,
            position=(0.45, 0.0, 0.0),
        )
        self.frames = add_robot(scene, self.geometry)
        for side, base in (
            ("patient", self.geometry.patient_base),
            ("therapist", self.geometry.therapist_base),
        ):
            scene.add_label(f"/labels/{side}", f"{side} arm", position=(base[0], base[1], 1.05))
        self.layer = TaskLayer(scene, self.geometry, STYLES[self.role])
        self.probe = scene.add_frame(PROBE_NODE, show_axes=False, visible=False)

    def _add_grab_handle(self) -> None:
        if not self.draggable:
            return
        ball = self.server.scene.add_icosphere(
            GRAB_NODE[self.role],
            radius=GRAB_RADIUS,
            color=PURPLE if self.role == "therapist" else ORANGE,
            opacity=0.35,
            position=_handle_offset(self.geometry, self.role),
            cast_shadow=False,
        )
        ball.on_drag("left")(self._on_drag)
        self.grab = ball

    # ------------------------------------------------------------------ publishing
    def publish(self, frame: LiveFrame) -> None:
        """Show one live frame (30 Hz, from the server's publisher thread)."""
        self._handle = _handle_world(self.geometry, self.role, frame)
        with self.server.atomic():
            if self._last_poses is None or not np.array_equal(self._last_poses, frame.body_poses):
                move_bodies(self.frames, frame.body_poses)
                self._last_poses = frame.body_poses
            self.layer.update(frame)
            if isinstance(self.panel, TherapistPanel):
                self.panel.update(frame, self.spring.last_force)
            else:
                self.panel.update(frame)
            self.probe.position = (probe_time(), 0.0, 0.0)
        if frame.phase == "episode":
            self.sent.add(frame.iteration, frame.episode, frame.time)
        dragging = self.spring.owner_client()
        if dragging is not None:
            self.liveness.ping(dragging)  # the client must answer for its drag to go on
        self.spring.tick(self._handle)

    def heartbeat(self) -> None:
        """Only the latency probe (no live frame yet)."""
        self.probe.position = (probe_time(), 0.0, 0.0)

    def client_links(self, timeout: float) -> list[tuple[Viewer, HeartbeatStats]]:
        """Every admitted client's heartbeat round trip and loss (``timeout`` [s]: an answer
        later than this counts as lost). Call :meth:`Liveness.ping_all` periodically."""
        stats = self.liveness.stats(timeout)
        out = []
        for client_id, beat in stats.items():
            viewer = self.admissions.viewer_of(client_id)
            if viewer is not None:
                out.append((viewer, beat))
        return out

    def show_links(self, statuses: Sequence[LinkStatus]) -> None:
        """The session's link states on the therapist panel (on change)."""
        if isinstance(self.panel, TherapistPanel):
            self.panel.show_links(links_text(statuses))

    def show_overlay(self, overlay: IterationOverlay) -> None:
        """Redraw the iteration's paths and what became of the corrections (on change)."""
        with self.server.atomic():
            self.layer.show_overlay(overlay)
            if isinstance(self.panel, TherapistPanel):
                self.panel.show_update(overlay)

    def close(self) -> None:
        """Release any force held from this view and stop the server."""
        self.spring.let_go(None)
        self.server.stop()

    # ------------------------------------------------------------------ clients
    async def _gate(self, connection: Any) -> None:
        """viser's connection-level hook, before it sends the client anything: bind the client
        to the viewer of its proxy ticket, or close it (a local process or a browser page
        that reached the loopback port directly, a replayed or expired ticket)."""
        raw = live_connection(self.server, connection.client_id)
        viewer = self.admissions.bind_client(
            connection.client_id, handshake_ticket(self.server, connection.client_id)
        )
        browser = raw is not None and raw.request.headers.get("Origin")
        if viewer is not None and raw is not None and not browser:
            return
        self.admissions.forget(connection.client_id)
        if raw is not None:
            await raw.close(UNADMITTED_CODE, "open this view through the server")

    async def _on_connect(self, client: Any) -> None:
        viewer = self.admissions.viewer_of(client.client_id)
        if viewer is not None:
            client.gui.add_markdown(
                f"Signed in as **{viewer.username}** ({viewer.role}).", order=-1.0
            )

    async def _on_disconnect(self, client: Any) -> None:
        self.spring.let_go(client.client_id)
        self.admissions.forget(client.client_id)
        self.liveness.forget(client.client_id)

    def may_act(self, client_id: int | None) -> Viewer | None:
        """The viewer behind ``client_id`` if it may drag and press buttons here."""
        viewer = self.admissions.viewer_of(client_id)
        return viewer if viewer is not None and viewer.role == drag_role(self.role) else None

    # ------------------------------------------------------------------ drag-to-force
    async def _on_drag(self, event: Any) -> None:
        client_id = int(event.client_id)
        if event.phase == "end":
            self.spring.let_go(client_id)
            return
        viewer = self.may_act(client_id)
        if viewer is None:
            if event.phase == "start":
                _notify(event.client, "Dragging is not yours here", self._refusal())
            return
        grab, pointer = tuple(event.start_position), tuple(event.end_position)
        if event.phase == "start":
            if not self.spring.grab(client_id, viewer, grab, pointer, self._handle):
                _notify(event.client, "Handle in use", "Another window is dragging this handle.")
        else:
            self.spring.move(client_id, grab, pointer, self._handle)

    def _refusal(self) -> str:
        return f"Only the session's {drag_role(self.role)} can drag this handle."

    def _send_force(self, force: tuple[float, float], owner: object) -> None:
        assert isinstance(owner, Viewer)
        self.callbacks.submit_force(self.role, force, time.time(), owner, self._seen())

    def _seen(self) -> SentFrame | None:
        """The frame the dragging client was looking at: sent one round trip ago."""
        client = self.spring.owner_client()
        beat = self.liveness.beats.get(client) if client is not None else None
        if beat is None:
            return None
        return self.sent.seen(beat.stats(HOLD_TIMEOUT).rtt)

    def _release_force(self, _owner: object) -> None:
        self.callbacks.clear_force(self.role)

    def _gain_changed(self, event: Any) -> None:
        """The spring-gain slider: only the admitted therapist (or the server) may change it."""
        slider = event.target
        if event.client_id is not None and self.may_act(event.client_id) is None:
            if slider.value != self.spring.gain:
                slider.value = self.spring.gain  # undo a change from an anonymous client
            return
        self.spring.gain = float(slider.value)

    def _advanced_changed(self, event: Any) -> None:
        """The "Advanced" toggle: research layers for the admitted therapist (or the server)."""
        box = event.target
        if event.client_id is not None and self.may_act(event.client_id) is None:
            if box.value != self.layer.research:
                box.value = self.layer.research  # undo a change from an anonymous client
            return
        with self.server.atomic():
            self.layer.set_research(bool(box.value))

    # ------------------------------------------------------------------ buttons
    def _press(self, action: str, event: Any) -> None:
        """A GUI button (runs on viser's thread pool: may block on the database)."""
        viewer = self.may_act(getattr(event, "client_id", None))
        if action == "clear":
            self.spring.let_go(None)
            self.callbacks.clear_force(self.role)
            return
        if action == "reset_view":
            _reset_camera(event.client, self.role)
            return
        if viewer is None:
            _notify(event.client, "Not allowed", f"Only the session's {self.role} can do this.")
            return
        note = _sent(event.client, action)  # acknowledged before the request is performed
        error = self.callbacks.lifecycle(action, viewer)
        _settled(note, action, error)
        if error is None and isinstance(self.panel, PatientPanel):
            self.panel.acknowledge(action)


class ViewClosed(LookupError):
    """The session's views closed (its last episode ended) while a client was being let in."""


class SessionViews:
    """The patient and therapist views of one session."""

    def __init__(
        self, geometry: SceneGeometry, info: SessionInfo, callbacks: ViewCallbacks
    ) -> None:
        self.info = info
        self.views: dict[Side, RoleView] = {}
        try:
            for role in SIDES:
                self.views[role] = RoleView(role, geometry, info, callbacks)
        except Exception:
            self.close()
            raise

    def port(self, role: str) -> int:
        """Loopback port of a view."""
        return self._view(role).port

    def admit(self, role: str, viewer: Viewer) -> str:
        """A one-time ticket the proxy sends upstream for ``viewer`` (see web.identity)."""
        return self._view(role).admissions.admit(viewer)

    def publish(self, frame: LiveFrame) -> None:
        for view in self.views.values():
            view.publish(frame)

    def heartbeat(self) -> None:
        for view in self.views.values():
            view.heartbeat()

    def ping_all(self) -> None:
        """Send every client of both views a heartbeat (each heartbeat period)."""
        for view in self.views.values():
            view.liveness.ping_all()

    def client_links(self, timeout: float) -> dict[Side, list[tuple[Viewer, HeartbeatStats]]]:
        """Per view, its admitted clients' heartbeat statistics."""
        return {role: view.client_links(timeout) for role, view in self.views.items()}

    def show_links(self, statuses: Sequence[LinkStatus]) -> None:
        """The session's link states on the therapist panel."""
        for view in self.views.values():
            view.show_links(statuses)

    def show_overlay(self, overlay: IterationOverlay) -> None:
        for view in self.views.values():
            view.show_overlay(overlay)

    def close(self) -> None:
        for view in self.views.values():
            view.close()
        self.views = {}

    def _view(self, role: str) -> RoleView:
        if not self.views:
            raise ViewClosed(f"the views of session {self.info.session_id} have closed")
        if role not in self.views:
            raise KeyError(f"unknown view {role!r}; known: {', '.join(SIDES)}")
        return self.views[role]


def _handle_world(
    geometry: SceneGeometry, role: Side, frame: LiveFrame | None
) -> tuple[float, float, float]:
    """World position of the role's own handle [m] (task start before the first frame)."""
    base = geometry.patient_base if role == "patient" else geometry.therapist_base
    local = (0.4, 0.0, geometry.task_height)
    if frame is not None:
        local = frame.patient if role == "patient" else frame.therapist
    return (base[0] + local[0], base[1] + local[1], base[2] + local[2])


def _handle_offset(geometry: SceneGeometry, role: Side) -> tuple[float, float, float]:
    """Where the handle's sphere sits in the handle body's frame (the grab ball goes there)."""
    for body in geometry.bodies:
        if body.name == f"{role}/handle":
            spheres = [g for g in body.geoms if g.kind == "sphere"]
            return spheres[0].pos if spheres else (0.0, 0.0, 0.0)
    known = ", ".join(b.name for b in geometry.bodies if b.name.endswith("handle"))
    raise ValueError(f"the scene has no body '{role}/handle' to drag; handle bodies: {known}")


def _notify(client: Any, title: str, body: str) -> None:
    if client is not None:
        client.add_notification(title, body, auto_close_seconds=4.0, color="red")


def _sent(client: Any, action: str) -> Any:
    """A notification to the pressing client that its request is on its way."""
    if client is None:
        return None
    sent, _ = ACK.get(action, (f"{action} sent", ""))
    return client.add_notification(
        sent, "Waiting for the robot...", loading=True, with_close_button=False, color="yellow"
    )


def _settled(note: Any, action: str, error: str | None) -> None:
    """Turn the 'sent' notification into the outcome."""
    if note is None:
        return
    _, done = ACK.get(action, ("", f"{action} done"))
    note.title = f"Could not {action}" if error else done
    note.body = error or "Confirmed by the server."
    note.color = "red" if error else "green"
    note.loading = False
    note.with_close_button = True
    note.auto_close_seconds = None if error else 6.0


def _reset_camera(client: Any, role: Side) -> None:
    """Back to the view's framing of the exercise area (for the client that asked)."""
    if client is None:
        return
    position, look_at = CAMERAS[role]
    client.camera.up_direction = (0.0, 0.0, 1.0)
    client.camera.position = position
    client.camera.look_at = look_at
