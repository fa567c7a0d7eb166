"""The 3-D view: :class:`RouteViewer` owns a viser server on loopback (its own thread and
event loop) and one frame thread, the only writer of the scene. At ``rate_hz`` (40 Hz) the
frame thread reads ``engine.latest()`` (a shared-memory read that never waits on the loop)
and, only when the sample is new, pushes the chair's pose and trail in one
``server.atomic()`` batch, then moves the follow cameras. Twice a second it asks the
database which session runs and shows its scenario (meshes cached per scenario). GUI
actions and API calls reach it as commands on a queue, never as calls into the engine. A
replay is a finished session's telemetry, loaded by the caller and played by the frame
thread until "back to live" or a session goes live. Browsers reach viser only through
``app.api.routes.viewer_proxy`` (``/viewer/``, behind the login)."""

from __future__ import annotations

import contextlib
import functools
import io
import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import viser
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import Scenario as ScenarioRow
from app.db.models import TrainingSession
from app.services.engine_service import state_name
from app.services.scenarios import built
from app.services.viewer_scene import (
    CHAIR_PARTS,
    F64,
    GOAL_RGB,
    ROUTE_RGB,
    TRAIL_RGB,
    ReplayTrack,
    SceneAssets,
    TrailBuffer,
    camera_view,
    chair_wxyz,
    scene_assets,
    segments,
    status_text,
)
from app.telemetry_query import read_telemetry
from engine.scenario import Scenario

log = logging.getLogger(__name__)

HOST = "127.0.0.1"  # loopback only: the viser port has no login of its own
SESSION_POLL_S = 0.5
STATUS_PERIOD_S = 0.25
CAMERA_MODES = ("follow", "top-down", "free")
SPEEDS = ("0.5", "1", "2", "4", "8")
MAX_SPEED = 16.0
ACTIVE = ("running", "paused")
FINISHED = ("completed", "aborted", "interrupted")
REPLAY_COLUMNS = ("seq", "t_s", "x_m", "y_m", "heading_rad", "pitch_rad", "roll_rad", "state")
NO_SESSIONS = "(no finished sessions)"


class SampleSource(Protocol):  # EngineService
    def latest(self) -> dict[str, float] | None: ...


class ReplayRefused(Exception):
    """A replay that cannot start now (a session is live, or nothing was recorded)."""


@dataclass
class _Camera:
    mode: str = "follow"
    ready: bool = False  # the browser has reported its camera (viser needs that first)
    view: tuple[F64, F64] | None = None


@dataclass
class _Scene:  # the frame thread's state: what is on screen, and from where
    assets: SceneAssets | None = None
    nodes: list[Any] = field(default_factory=list)
    trail_nodes: dict[int, Any] = field(default_factory=dict)
    pose: tuple[float, float, float, float] | None = None  # x, y, z [m], heading [rad]
    sample: dict[str, float] | None = None
    last_seq: int = -1
    live_id: int | None = None
    live_assets: SceneAssets | None = None
    replay: ReplayTrack | None = None
    replay_t0: float = 0.0
    replay_index: int = -1
    frame_t: float = 0.0


@functools.lru_cache(maxsize=8)
def _assets(key: tuple[int, str], scenario: Scenario) -> SceneAssets:
    return scene_assets(scenario, key)  # a Scenario hashes by identity, built() caches it


class RouteViewer:
    """The 3-D view (see the module docstring). ``start`` and ``stop`` block briefly."""

    def __init__(
        self,
        session_factory: Callable[[], Session],
        engine: SampleSource | None = None,
        *,
        port: int = 0,
        rate_hz: float = 40.0,
        engine_rate_hz: float = 1000.0,
        shadows: bool = False,
    ) -> None:
        if not (math.isfinite(rate_hz) and 1.0 <= rate_hz <= 120.0):
            raise ValueError(f"rate_hz must be within 1 to 120, got {rate_hz!r}")
        self._factory, self.engine, self._port = session_factory, engine, port
        self.rate_hz, self.engine_rate_hz = float(rate_hz), float(engine_rate_hz)
        self.shadows = shadows
        self.frames = 0  # frames pushed to the scene: one per new sample
        self._server: viser.ViserServer | None = None
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()
        self._commands: queue.SimpleQueue[tuple[Any, ...]] = queue.SimpleQueue()
        self._trail = TrailBuffer()
        self._scene = _Scene()
        self._cameras: dict[int, _Camera] = {}
        self._gui: dict[str, Any] = {}
        self._choices: dict[str, int] = {}

    @property
    def port(self) -> int:
        assert self._server is not None, "the viewer is not started"
        return int(self._server.get_port())

    def start(self) -> None:
        # viser prints a banner with its raw, login-free URL: the clinic's is /viewer/.
        with contextlib.redirect_stdout(io.StringIO()):
            server = viser.ViserServer(host=HOST, port=self._port, verbose=False)
        self._server = server
        server.scene.set_up_direction("+z")
        # viser's default key light casts shadows through three cascades of 1024² maps,
        # each a pass over the scene every frame (38 draw calls and 118 k triangles a frame
        # instead of 16 and 49 k): without a GPU the view cannot afford them.
        server.scene.configure_default_lights(enabled=True, cast_shadow=self.shadows)
        self._gui["chair"] = server.scene.add_frame("/chair", show_axes=False, visible=False)
        for part in CHAIR_PARTS:
            name, at, q = f"/chair/{part.name}", part.position_m, part.wxyz
            if part.kind == "box":
                server.scene.add_box(name, part.colour, part.size_m, position=at, wxyz=q)
            else:
                radius, width, _ = part.size_m
                server.scene.add_cylinder(name, radius, width, part.colour, position=at, wxyz=q)
        self._build_gui(server)
        server.on_client_connect(self._client_connected)
        server.on_client_disconnect(lambda c: self._commands.put(("left", c.client_id)))
        self._stop.clear()
        self._threads = [
            threading.Thread(target=self._run, name="viewer-frames", daemon=True),
            threading.Thread(target=self._watch_sessions, name="viewer-sessions", daemon=True),
        ]
        for thread in self._threads:
            thread.start()
        log.info("3-D view on %s:%d, served at /viewer/", HOST, self.port)

    def stop(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(5.0)
        server, self._server = self._server, None
        if server is not None:
            server.stop()
            # stop() lets its callback pool wind down by itself: join it (no thread left).
            if (pool := getattr(server, "_thread_executor", None)) is not None:
                pool.shutdown(wait=True, cancel_futures=True)

    # -- what others call (any thread) ---------------------------------------------------
    def replay(self, session_id: int, speed: float = 1.0) -> ReplayTrack:
        """Load a finished session's telemetry (about a sample a frame) for the frame thread
        to play; blocks while reading. ``LookupError``: unknown session; ReplayRefused: a
        session is live, or nothing was recorded; ``ValueError``: speed outside (0, 16]."""
        if not (math.isfinite(speed) and 0.0 < speed <= MAX_SPEED):
            raise ValueError(f"speed must be within (0, {MAX_SPEED:g}], got {speed!r}")
        with self._factory() as db:
            row = db.get(TrainingSession, session_id)
            if row is None:
                raise LookupError(f"session {session_id} not found")
            live = db.scalar(select(TrainingSession).where(TrainingSession.state.in_(ACTIVE)))
            if live is not None:
                raise ReplayRefused(f"session {live.id} is {live.state}: the view shows it live")
            if row.engine_t0_s is None:
                raise ReplayRefused(f"session {session_id} has no recorded telemetry")
            assets = self.assets_for(row.scenario)
        every = max(1, int(self.engine_rate_hz * speed / self.rate_hz))
        table = read_telemetry(self._factory, session_id, every=every)
        if len(table) == 0:
            raise ReplayRefused(f"session {session_id} has no recorded telemetry")
        columns = {name: np.asarray(table.columns[name]) for name in REPLAY_COLUMNS}
        track = ReplayTrack(session_id, assets, columns, float(speed))
        self._commands.put(("replay", track))
        return track

    def assets_for(self, row: ScenarioRow) -> SceneAssets:
        """The scenario's meshes, built once per (scenario, revision)."""
        return _assets((row.id, row.updated_at.isoformat()), built(row))

    # -- GUI: viser's threads, which only queue commands and set GUI state ---------------
    def _build_gui(self, server: viser.ViserServer) -> None:
        gui = server.gui
        self._gui["status"] = gui.add_markdown("Starting…")
        self._gui["legend"] = gui.add_html("")
        with gui.add_folder("Replay a finished session", expand_by_default=False):
            self._gui["pick"] = gui.add_dropdown("Session", (NO_SESSIONS,))
            self._gui["speed"] = gui.add_dropdown("Speed ×", SPEEDS, initial_value="1")
            play, back = gui.add_button("Play"), gui.add_button("Back to live")
        play.on_click(lambda event: self._gui_play(event.client))
        back.on_click(lambda _: self._commands.put(("live",)))

    def _gui_play(self, client: Any) -> None:
        session_id = self._choices.get(str(self._gui["pick"].value))
        try:
            if session_id is not None:
                self.replay(session_id, float(self._gui["speed"].value))
        except (LookupError, ReplayRefused, ValueError) as exc:
            client.add_notification("Replay", str(exc), auto_close_seconds=5.0)

    def _refresh_sessions(self) -> None:
        with self._factory() as db:
            done = TrainingSession.state.in_(FINISHED), TrainingSession.engine_t0_s.is_not(None)
            query = select(TrainingSession).where(*done).order_by(TrainingSession.id.desc())
            rows = db.scalars(query.limit(20)).all()
            self._choices = {
                f"#{r.id} {r.scenario.name} {r.scheduled_at:%Y-%m-%d %H:%M} ({r.state})": r.id
                for r in rows
            }
        self._gui["pick"].options = tuple(self._choices) or (NO_SESSIONS,)

    def _client_connected(self, client: Any) -> None:
        cid = client.client_id
        camera = client.gui.add_dropdown("Camera", CAMERA_MODES, initial_value="follow", order=0)
        camera.on_update(lambda event: self._commands.put(("camera", cid, event.target.value)))
        client.camera.on_update(lambda _: self._commands.put(("camera", cid, None)))

    # -- the frame thread ----------------------------------------------------------------
    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        next_frame = time.monotonic()
        next_status, errors = 0.0, 0
        while not self._stop.is_set():
            now = time.monotonic()
            if now < next_frame:
                self._stop.wait(next_frame - now)
                continue
            # Absolute deadlines: a late frame is made up by the next one, but at least half
            # a period later (viser would send both in one window); far behind, no burst.
            next_frame = max(next_frame + period, now + 0.5 * period)
            try:
                self._drain_commands(now)
                sample = self._next_sample(now)
                if sample is not None:
                    self._push(sample, now)
                if now >= next_status:
                    next_status, sc = now + STATUS_PERIOD_S, self._scene
                    state = state_name(sc.sample["state"]) if sc.sample else "?"
                    title = sc.assets.title if sc.assets is not None else ""
                    text = status_text(title, sc.live_id, sc.replay, sc.sample or {}, state)
                    self._gui["status"].content = text
            except Exception:  # the view must never take the app down: say so, go on
                errors += 1
                if errors <= 3 or errors % 1000 == 0:
                    log.exception("3-D view frame failed (%d so far)", errors)

    def _drain_commands(self, now: float) -> None:
        sc = self._scene
        while True:
            try:
                cmd = self._commands.get_nowait()
            except queue.Empty:
                return
            if cmd[0] == "replay" and sc.live_id is None:
                sc.replay, sc.replay_t0, sc.replay_index = cmd[1], now, -1
                self._show(cmd[1].assets)
            elif cmd[0] == "live" and sc.replay is not None:
                sc.replay, sc.last_seq = None, -1
                self._show(sc.live_assets)
            elif cmd[0] == "camera":  # a mode chosen, or (None) the browser's camera known
                cam = self._cameras.setdefault(cmd[1], _Camera())
                if cmd[2] is not None or not cam.ready:
                    cam.ready, cam.mode = cam.ready or cmd[2] is None, cmd[2] or cam.mode
                    cam.view = None
                    self._place_camera(cmd[1], cam, 0.0)
            elif cmd[0] == "left":
                self._cameras.pop(cmd[1], None)
            elif cmd[0] == "session":  # (id or None, its scenario): from the watcher
                if cmd[2] is not None:
                    sc.live_assets, sc.replay, sc.last_seq = cmd[2], None, -1
                    self._show(cmd[2])
                sc.live_id = cmd[1]

    def _watch_sessions(self) -> None:  # a thread: a slow query must never delay a frame
        live_id: int | None = None
        self._refresh_sessions()
        while not self._stop.wait(SESSION_POLL_S):
            try:
                with self._factory() as db:
                    row = db.scalar(
                        select(TrainingSession).where(TrainingSession.state.in_(ACTIVE))
                    )
                    new_id = row.id if row is not None else None
                    if new_id == live_id:
                        continue
                    assets = self.assets_for(row.scenario) if row is not None else None
                if live_id is not None:
                    self._refresh_sessions()  # the session that ended can be replayed now
                live_id = new_id
                self._commands.put(("session", live_id, assets))
            except Exception:
                log.exception("3-D view: looking up the running session failed")

    def _next_sample(self, now: float) -> dict[str, float] | None:
        sc = self._scene
        if sc.replay is not None:
            i = sc.replay.index_at(now - sc.replay_t0)
            if i == sc.replay_index:
                return None
            sc.replay_index = i
            return sc.replay.sample(i)
        sample = self.engine.latest() if self.engine is not None else None
        if sample is None or int(sample["seq"]) == sc.last_seq:
            return None
        sc.last_seq = int(sample["seq"])
        return sample

    def _push(self, sample: dict[str, float], now: float) -> None:
        x, y, heading = sample["x_m"], sample["y_m"], sample["heading_rad"]
        pitch, roll = sample["pitch_rad"], sample["roll_rad"]
        if not all(math.isfinite(v) for v in (x, y, heading, pitch, roll)):
            return
        sc, server, chair = self._scene, self._server, self._gui["chair"]
        assert server is not None
        z = sc.assets.terrain.height_m(x, y) if sc.assets is not None else 0.0
        with server.atomic():
            chair.position = (x, y, z)
            chair.wxyz = chair_wxyz(heading, pitch, roll)
            chair.visible = True
            redraw, removed = self._trail.add((x, y, z + 0.06))  # over the route
            self._drop_trail(removed)
            for cid, pts in redraw:
                if cid in sc.trail_nodes:
                    sc.trail_nodes[cid].points = segments(pts)
                else:
                    sc.trail_nodes[cid] = server.scene.add_line_segments(
                        f"/trail/{cid}", segments(pts), TRAIL_RGB, thickness=0.04
                    )
        self.frames += 1
        dt, sc.frame_t = now - sc.frame_t, now
        sc.pose, sc.sample = (x, y, z, heading), sample
        for client_id, cam in list(self._cameras.items()):
            if cam.mode == "follow":
                self._place_camera(client_id, cam, dt)

    def _drop_trail(self, chunk_ids: list[int]) -> None:
        for cid in chunk_ids:  # a chunk of one point has no node yet
            if (node := self._scene.trail_nodes.pop(cid, None)) is not None:
                node.remove()

    def _place_camera(self, client_id: int, cam: _Camera, dt: float) -> None:
        client = self._server.get_clients().get(client_id) if self._server else None
        if client is None or not cam.ready:
            return
        sc = self._scene
        bounds = sc.assets.bounds if sc.assets is not None else None
        view = camera_view(cam.mode, sc.pose, bounds, float(client.camera.fov), cam.view, dt)
        if view is None:
            return
        cam.view = view
        with client.atomic():
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position = view[0]
            client.camera.look_at = view[1]

    def _show(self, assets: SceneAssets | None) -> None:
        """Put a scenario on screen (kept if it is there already); the trail starts anew."""
        sc, server = self._scene, self._server
        assert server is not None
        self._drop_trail(self._trail.clear())
        if assets is None or assets is sc.assets:
            return
        for node in sc.nodes:
            node.remove()
        scene = server.scene
        sc.nodes = [
            # A shadow-receiving mesh is the terrain drawn a second time (viser overlays a
            # ShadowMaterial copy): without shadows that doubles the view's dearest draw.
            scene.add_glb("/terrain", assets.glb, receive_shadow=0.4 if self.shadows else False),
            scene.add_line_segments("/route", segments(assets.route_m), ROUTE_RGB, thickness=0.05),
        ]
        for i, (name, x, y, z, radius) in enumerate(assets.goals):
            at = (x, y, z)
            disc = scene.add_cylinder(f"/goal{i}", radius, 0.02, GOAL_RGB, opacity=0.6, position=at)
            sc.nodes += [scene.add_label(f"/goal{i}/label", name, position=(0, 0, 0.6)), disc]
        sc.assets = assets
        self._gui["legend"].content = assets.legend_html
        for client_id, cam in self._cameras.items():
            if cam.mode == "top-down":
                self._place_camera(client_id, cam, 0.0)
