"""The 3-D view: scene building (hand-checkable numbers), the frame thread fed by a fake
engine, a replay of recorded telemetry, and the login proxy in front of viser (HTTP and
its WebSocket, through the real app on ``rig="none"`` with the view on)."""

from __future__ import annotations

import datetime as dt
import itertools
import math
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import msgspec
import numpy as np
import pytest
import viser
import zstandard
from fastapi.testclient import TestClient
from scipy.spatial.transform import Rotation
from sqlalchemy import select, update
from sqlalchemy.orm import Session, sessionmaker
from starlette.testclient import WebSocketDenialResponse
from starlette.websockets import WebSocketDisconnect

from app.db.models import Patient, Scenario, TrainingSession
from app.services.recorder import SessionRecorder
from app.services.scenarios import sync_builtins
from app.services.viewer import ReplayRefused, RouteViewer
from app.services.viewer_scene import (
    DEFAULT_MAX_TRIANGLES,
    ROUTE_LIFT_M,
    SURFACE_PALETTE,
    ReplayTrack,
    TrailBuffer,
    chair_wxyz,
    follow_camera,
    route_points,
    smooth_towards,
    surface_colour,
    terrain_mesh,
    top_down_camera,
)
from app.settings import Settings
from engine.codes import TELEMETRY_FIELDS
from engine.scenario import load_scenario
from tests.app.conftest import clean_settings
from tests.app.telemetry_rows import FakeRing

SUBPROTOCOL = f"viser-v{viser.__version__}"


# -- scene building -----------------------------------------------------------------------


def test_terrain_mesh_is_bounded_and_coloured_by_surface() -> None:
    scenario = load_scenario("mixed_course")  # 401 × 251 nodes, tile, pavement and carpet
    terrain = scenario.terrain
    mesh = terrain_mesh(terrain)
    # Stride 3: 135 × 85 nodes (every third and the last), 2 triangles per quad.
    assert mesh.stride == 3
    assert mesh.vertices_m.shape == (135 * 85, 3)
    assert len(mesh.faces) == 2 * 134 * 84 <= DEFAULT_MAX_TRIANGLES
    assert len(terrain_mesh(terrain, max_triangles=1000).faces) <= 1000
    xmin, xmax, ymin, ymax = terrain.bounds  # the edges are kept
    v = mesh.vertices_m.astype(np.float64)
    assert (v[:, 0].min(), v[:, 0].max(), v[:, 1].min(), v[:, 1].max()) == pytest.approx(
        (xmin, xmax, ymin, ymax), abs=1e-5
    )
    # Each vertex sits on a raster node: its colour is its node's surface's colour.
    for k in range(0, len(v), 97):
        name = terrain.surface_at(float(v[k, 0]), float(v[k, 1]))
        assert tuple(mesh.vertex_rgb[k]) == SURFACE_PALETTE[name]
        assert v[k, 2] == pytest.approx(terrain.height_m(float(v[k, 0]), float(v[k, 1])), abs=1e-5)
    assert [name for name, _ in mesh.legend] == ["tile", "pavement", "carpet"]
    # Counter-clockwise seen from above: every face normal points up.
    f = mesh.faces.astype(np.intp)
    normal_z = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])[:, 2]
    assert (normal_z > 0).all()


def test_unknown_surfaces_get_a_stable_fallback_colour() -> None:
    assert surface_colour("cobbles") == surface_colour("cobbles")
    assert surface_colour("cobbles") not in SURFACE_PALETTE.values()


@pytest.mark.parametrize("name", ["mixed_course", "carpet_room", "spin_on_spot"])
def test_route_polyline_matches_the_scenario(name: str) -> None:
    scenario = load_scenario(name)
    pts = route_points(scenario.route_xy_m, scenario.terrain)
    plan_length = float(np.sum(np.hypot(*np.diff(pts[:, :2], axis=0).T)))
    assert plan_length == pytest.approx(scenario.length_m, rel=1e-6)
    x, y, z = pts[len(pts) // 2]
    assert z == pytest.approx(scenario.terrain.height_m(x, y) + ROUTE_LIFT_M)


def _axes(heading: float, pitch: float, roll: float) -> tuple[np.ndarray, np.ndarray]:
    """The chair's forward (x) and left (y) axes in the world, by scipy (not our code)."""
    w, x, y, z = chair_wxyz(heading, pitch, roll)
    rot = Rotation.from_quat([x, y, z, w])
    return rot.apply([1.0, 0.0, 0.0]), rot.apply([0.0, 1.0, 0.0])


def test_chair_pose_heading_pitch_and_roll() -> None:
    forward, left = _axes(math.pi / 2, 0.0, 0.0)  # heading 90°: facing north
    assert forward == pytest.approx([0.0, 1.0, 0.0], abs=1e-12)
    assert left == pytest.approx([-1.0, 0.0, 0.0], abs=1e-12)
    forward, left = _axes(math.pi / 2, 0.1, 0.0)  # climbing: the nose rises by sin θ
    assert forward == pytest.approx([0.0, math.cos(0.1), math.sin(0.1)], abs=1e-12)
    forward, left = _axes(0.0, 0.0, 0.1)  # roll > 0: the left side up
    assert forward == pytest.approx([1.0, 0.0, 0.0], abs=1e-12)
    assert left == pytest.approx([0.0, math.cos(0.1), math.sin(0.1)], abs=1e-12)


def test_trail_is_decimated_by_distance_bounded_and_gapless() -> None:
    trail = TrailBuffer(max_points=128, min_step_m=0.1, chunk_points=32)
    drawn: dict[int, np.ndarray] = {}
    for k in range(2501):  # 100 m along x in 4 cm steps: one in three (12 cm ≥ 10 cm) kept
        redraw, removed = trail.add((k / 25, 0.0, 0.0))
        for cid in removed:
            del drawn[cid]
        drawn.update(redraw)
    assert len(drawn) == 128 // 32  # at most four chunks on screen
    chunks = [drawn[cid] for cid in sorted(drawn)]
    for a, b in itertools.pairwise(chunks):
        assert tuple(b[0]) == tuple(a[-1])  # each starts where the last one ended
    steps = np.diff(np.concatenate([c[:, 0] for c in chunks]))
    assert steps[steps > 0] == pytest.approx(0.12)
    assert chunks[-1][-1][0] == pytest.approx(99.96)  # 833 × 0.12 m
    redraw, _ = trail.add((0.0, 0.0, 0.0))  # the chair put back at the start: no line back
    assert redraw == []
    redraw, _ = trail.add((0.2, 0.0, 0.0))
    assert [tuple(p) for p in redraw[0][1]] == [(0.0, 0.0, 0.0), (0.2, 0.0, 0.0)]


def test_follow_camera_is_behind_and_above_and_smooth() -> None:
    eye, look = follow_camera((1.0, 2.0, 0.0), math.pi / 2)  # facing north
    assert eye == pytest.approx([1.0, 2.0 - 3.5, 2.0], abs=1e-12)
    assert look == pytest.approx([1.0, 3.0, 0.4], abs=1e-12)
    step = smooth_towards(np.zeros(3), np.ones(3), dt_s=0.5, tau_s=0.5)
    assert step == pytest.approx(np.full(3, 1.0 - math.exp(-1.0)))
    # Top-down over a 10 m × 4 m area with a 90° field of view: 1.1 × 5 m / tan 45° high.
    eye, look = top_down_camera((0.0, 10.0, 0.0, 4.0), math.pi / 2)
    assert look == pytest.approx([5.0, 2.0, 0.0])
    assert eye == pytest.approx([5.0, 2.0 - 0.0055, 5.5])


def test_replay_track_plays_at_its_speed() -> None:
    t = np.arange(0.0, 10.0, 1.0 / 30.0)
    track = ReplayTrack(1, None, {"t_s": t}, speed=2.0)  # type: ignore[arg-type]
    assert t[track.index_at(1.0)] == pytest.approx(2.0)  # 1 s of wall time at 2×
    assert track.index_at(100.0) == len(t) - 1  # holds the last pose at the end


# -- the frame thread ---------------------------------------------------------------------


class FakeEngine:
    """``latest()`` as EngineService gives it; the test moves ``seq`` by hand."""

    def __init__(self) -> None:
        self.seq = 0

    def latest(self) -> dict[str, float] | None:
        if self.seq == 0:
            return None
        values = dict.fromkeys(TELEMETRY_FIELDS, 0.0)
        values.update(seq=float(self.seq), x_m=0.2 * self.seq, state=3.0)
        return values


def _wait(condition: Callable[[], bool], timeout_s: float = 15.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def _threads_settle(before: set[threading.Thread], timeout_s: float = 5.0) -> list[str]:
    _wait(lambda: not (set(threading.enumerate()) - before), timeout_s)
    return [t.name for t in set(threading.enumerate()) - before]


def test_frames_only_for_new_samples(db_factory: sessionmaker[Session]) -> None:
    before = set(threading.enumerate())
    engine = FakeEngine()
    viewer = RouteViewer(db_factory, engine, rate_hz=60.0)
    viewer.start()
    try:
        time.sleep(0.1)
        assert viewer.frames == 0  # no sample yet
        engine.seq = 1
        assert _wait(lambda: viewer.frames == 1)
        time.sleep(0.2)  # 12 frame periods, the same sample: nothing pushed
        assert viewer.frames == 1
        engine.seq = 2
        assert _wait(lambda: viewer.frames == 2)
        sid = _add_session(db_factory, "running")  # the view loads its scenario
        assert _wait(lambda: viewer._scene.live_id == sid)
        assert viewer._scene.assets is not None
        assert viewer._scene.assets.title == load_scenario("flat_corridor").title
        engine.seq = 3
        assert _wait(lambda: viewer.frames == 3)
    finally:
        viewer.stop()
    assert _threads_settle(before) == []


def _add_session(factory: sessionmaker[Session], state: str) -> int:
    """A session on the built-in flat corridor; its id."""
    with factory() as db:
        sync_builtins(db)
        scenario = db.scalar(select(Scenario).where(Scenario.name == "flat_corridor"))
        assert scenario is not None
        patient = db.scalar(select(Patient))
        if patient is None:
            patient = Patient(identifier="P1", full_name="Pat Ient", body_mass_kg=70.0)
            db.add(patient)
            db.flush()
        row = TrainingSession(
            patient_id=patient.id,
            scenario_id=scenario.id,
            scheduled_at=dt.datetime.now(dt.UTC),
            state=state,
        )
        db.add(row)
        db.commit()
        return row.id


def _finished_session(factory: sessionmaker[Session], seconds: float) -> int:
    """A completed session with ``seconds`` of 1 kHz telemetry (1 m/s along x); its id."""
    sid = _add_session(factory, "running")
    ring = FakeRing()
    recorder = SessionRecorder(ring, factory)
    recorder.attach(sid)
    for k in range(int(seconds * 1000)):
        values = dict.fromkeys(TELEMETRY_FIELDS, 0.0)
        values.update(t_s=50.0 + k / 1000, x_m=k / 1000, state=3.0)
        ring.queued.append((float(k), *(values[name] for name in TELEMETRY_FIELDS)))
    recorder.flush()
    recorder.detach()
    with factory() as db:
        db.execute(update(TrainingSession).values(state="completed"))
        db.commit()
    return sid


def test_replay_of_a_recorded_session(db_factory: sessionmaker[Session]) -> None:
    sid = _finished_session(db_factory, seconds=3.0)
    viewer = RouteViewer(db_factory, None, rate_hz=30.0)
    viewer.start()
    try:
        track = viewer.replay(sid, speed=4.0)
        # 1000 Hz × 4 / 30 Hz: every 133rd sample, 3000 of them → 23, over 2.926 s.
        assert len(track.columns["t_s"]) == 23
        assert track.duration_s == pytest.approx(22 * 133 / 1000)

        # Played in ~0.75 s, a frame per sample if no frame is late; it ends on the last pose.
        def x_shown() -> float:
            return viewer._scene.pose[0] if viewer._scene.pose is not None else math.nan

        assert _wait(lambda: abs(x_shown() - 2.926) < 1e-5)  # x of sample 22 × 133
        assert viewer.frames >= 5
        with pytest.raises(LookupError):
            viewer.replay(sid + 1)
        with db_factory() as db:
            db.execute(update(TrainingSession).values(state="running"))
            db.commit()
        with pytest.raises(ReplayRefused):
            viewer.replay(sid)
    finally:
        viewer.stop()


# -- the proxy, through the real app ------------------------------------------------------


@pytest.fixture
def settings(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Settings:
    """The conftest's settings with the 3-D view on (overrides its fixture)."""
    return clean_settings(tmp_path, monkeypatch, viewer=True, viewer_port=0)


@pytest.fixture
def viewer_client(
    client: TestClient, make_user: Callable[..., object]
) -> Iterator[tuple[TestClient, set[threading.Thread]]]:
    make_user("observer", "otto")
    before = set(threading.enumerate())
    with client:  # the lifespan: built-in scenarios, the viewer
        yield client, before
    assert _threads_settle(before) == []


def _decode(raw: bytes) -> list[dict[str, object]]:
    """One viser window: 16-byte sizes, zstd-compressed msgpack (then raw buffers)."""
    size, packed = int.from_bytes(raw[:8], "little"), int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16 : 16 + packed], max_output_size=size)
    messages: list[dict[str, object]] = msgspec.msgpack.decode(inner)["messages"]
    return messages


def test_proxy_needs_a_login(viewer_client: tuple[TestClient, set[threading.Thread]]) -> None:
    client, _ = viewer_client
    assert client.app.state.services.extras["viewer_url"] == "/viewer/"  # type: ignore[attr-defined]
    page = client.get("/viewer/", headers={"Accept": "text/html"}, follow_redirects=False)
    assert (page.status_code, page.headers["location"]) == (303, "/")
    assert client.get("/viewer/", headers={"Accept": "application/json"}).status_code == 401
    with (
        pytest.raises(WebSocketDenialResponse) as denied,
        client.websocket_connect("/viewer", subprotocols=[SUBPROTOCOL]),
    ):
        pass
    assert denied.value.status_code == 401


def test_proxy_serves_viser_page_and_websocket(
    viewer_client: tuple[TestClient, set[threading.Thread]], login: Callable[..., str]
) -> None:
    client, _ = viewer_client
    csrf = login(client, "otto")
    bare = client.get("/viewer?x=1", follow_redirects=False)
    assert (bare.status_code, bare.headers["location"]) == (307, "/viewer/?x=1")
    page = client.get("/viewer/")
    assert page.status_code == 200
    assert page.headers["content-type"].startswith("text/html")
    assert "<title>Viser</title>" in page.text
    # The page /viewer/ makes viser's client open ws://…/viewer, offering its subprotocol.
    with client.websocket_connect("/viewer", subprotocols=[SUBPROTOCOL]) as ws:
        assert ws.accepted_subprotocol == SUBPROTOCOL
        kinds = {m["type"] for m in _decode(ws.receive_bytes())}
        assert {"BoxMessage", "CylinderMessage", "GuiMarkdownMessage"} <= kinds  # the chair
        assert client.post("/api/auth/logout", headers={"X-CSRF-Token": csrf}).status_code == 204
        t0 = time.monotonic()
        with pytest.raises(WebSocketDisconnect) as closed:
            while True:
                ws.receive_bytes()
        assert closed.value.code == 4401 and time.monotonic() - t0 < 2.0 + 1.0
    evil = {"Origin": "http://evil.example"}
    with (
        pytest.raises(WebSocketDenialResponse) as denied,
        client.websocket_connect("/viewer", subprotocols=[SUBPROTOCOL], headers=evil),
    ):
        pass
    assert denied.value.status_code == 403


def test_replay_route(
    viewer_client: tuple[TestClient, set[threading.Thread]], login: Callable[..., str]
) -> None:
    client, _ = viewer_client
    factory = client.app.state.services.session_factory  # type: ignore[attr-defined]
    sid = _finished_session(factory, seconds=1.0)
    assert client.post(f"/api/sessions/{sid}/replay").status_code == 401
    csrf = {"X-CSRF-Token": login(client, "otto")}  # an observer may: it only moves the view
    reply = client.post(f"/api/sessions/{sid}/replay", params={"speed": 2}, headers=csrf)
    assert reply.status_code == 200, reply.text
    assert reply.json()["session_id"] == sid and reply.json()["speed"] == 2.0
    assert client.post(f"/api/sessions/{sid + 1}/replay", headers=csrf).status_code == 404
    with factory() as db:
        db.execute(update(TrainingSession).values(state="paused"))
        db.commit()
    live = client.post(f"/api/sessions/{sid}/replay", headers=csrf)
    assert live.status_code == 409 and "paused" in live.json()["detail"]
