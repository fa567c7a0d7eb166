"""What the 3-D view draws, as plain numpy: the terrain mesh, the route, the chair's pose
and model, its trail and the cameras. Nothing here knows viser or the database, so every
number can be checked by hand in a test (:mod:`app.services.viewer` puts it on screen).

Frames as in DESIGN §2: world x east, y north, z up; the chair's x forward, y left, z up,
its origin at the rear-axle midpoint on the ground. Its attitude is yaw ψ (heading, CCW
from +x), then pitch θ (> 0 nose up), then roll φ (> 0 left side up), each about the axis
the previous rotations left: R = Rz(ψ)·Ry(−θ)·Rx(φ). The minus on θ is because a positive
turn about the left-pointing y axis would put the nose *down*.
"""

from __future__ import annotations

import math
import zlib
from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from engine.scenario import Scenario
from engine.terrain import Terrain

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
RGB = tuple[int, int, int]
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

DEFAULT_MAX_TRIANGLES = 30_000
"""Terrain triangles sent to a browser (~0.6 MB as GLB); the raster is smoothed over
0.5 m, so a 0.3 m mesh on the largest built-in route loses nothing one can see."""

SURFACE_PALETTE: dict[str, RGB] = {
    "tile": (196, 212, 228),  # pale blue-grey: indoor hard floor
    "linoleum": (214, 196, 150),  # sand
    "asphalt": (74, 76, 84),  # near black
    "pavement": (150, 150, 146),  # mid grey
    "carpet": (158, 64, 64),  # brick red
    "grass": (92, 156, 72),  # green
    "gravel": (186, 150, 104),  # tan
}
"""sRGB colours chosen to stay apart in grey-scale as well as in hue."""
FALLBACK_COLOURS: tuple[RGB, ...] = ((124, 92, 176), (56, 142, 160), (214, 132, 40), (168, 168, 56))
"""Violet, teal, orange, olive: for scenario-defined surfaces, by a stable hash of the name."""


def surface_colour(name: str) -> RGB:
    if name in SURFACE_PALETTE:
        return SURFACE_PALETTE[name]
    return FALLBACK_COLOURS[zlib.crc32(name.encode()) % len(FALLBACK_COLOURS)]


# -- terrain ------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TerrainMesh:
    """The terrain raster decimated to a triangle mesh, vertices coloured by surface:
    ``vertices_m`` (V, 3) [m]; ``faces`` (F, 3), counter-clockwise seen from above (normals
    up); ``vertex_rgb`` (V, 3) sRGB; ``vertex_surface`` (V,) indices into ``surface_names``;
    ``stride`` raster nodes per mesh step."""

    vertices_m: F32
    faces: npt.NDArray[np.uint32]
    vertex_rgb: npt.NDArray[np.uint8]
    vertex_surface: npt.NDArray[np.int32]
    surface_names: tuple[str, ...]
    stride: int

    @property
    def legend(self) -> tuple[tuple[str, RGB], ...]:
        """(surface, colour) for each surface that some vertex shows, in scenario order."""
        used = set(np.unique(self.vertex_surface).tolist())
        return tuple(
            (name, surface_colour(name)) for i, name in enumerate(self.surface_names) if i in used
        )


def _decimated(n: int, stride: int) -> npt.NDArray[np.intp]:
    idx = np.arange(0, n, stride)
    return idx if idx[-1] == n - 1 else np.append(idx, n - 1)  # the far edge is kept


def terrain_mesh(terrain: Terrain, max_triangles: int = DEFAULT_MAX_TRIANGLES) -> TerrainMesh:
    """Every ``stride``-th raster node (and the last row and column), the smallest stride
    that keeps the mesh within ``max_triangles``; two triangles per quad."""
    if max_triangles < 2:
        raise ValueError(f"max_triangles must be at least 2, got {max_triangles}")
    nx, ny = terrain.shape
    stride = 1
    while True:
        ix, iy = _decimated(nx, stride), _decimated(ny, stride)
        if 2 * (len(ix) - 1) * (len(iy) - 1) <= max_triangles:
            break
        stride += 1
    gx, gy = terrain.node_xy_m()
    pick = np.ix_(ix, iy)
    vertices = np.stack(
        [gx[pick].ravel(), gy[pick].ravel(), terrain.heights_m[pick].ravel()], axis=1
    ).astype(np.float32)
    surface = terrain.surface_index[pick].ravel().astype(np.int32)
    palette = np.array([surface_colour(n) for n in terrain.surface_names], dtype=np.uint8)
    m = len(iy)
    a, b = np.meshgrid(np.arange(len(ix) - 1), np.arange(m - 1), indexing="ij")
    v00 = (a * m + b).ravel()
    v10, v01 = v00 + m, v00 + 1  # one step east, one step north
    v11 = v10 + 1
    faces = np.concatenate(
        [np.stack([v00, v10, v11], axis=1), np.stack([v00, v11, v01], axis=1)]
    ).astype(np.uint32)
    return TerrainMesh(vertices, faces, palette[surface], surface, terrain.surface_names, stride)


def glb_bytes(mesh: TerrainMesh) -> bytes:
    """The mesh as binary glTF with normals and vertex colours. glTF's COLOR_0 is linear
    light, so the palette's sRGB is linearised first (or every colour shows washed out)."""
    import trimesh  # viser's own dependency; imported only when a scenario is shown

    srgb = mesh.vertex_rgb.astype(np.float64) / 255.0
    linear = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    rgba = np.concatenate([np.round(255.0 * linear), np.full((len(srgb), 1), 255.0)], axis=1)
    tm = trimesh.Trimesh(
        mesh.vertices_m, mesh.faces, vertex_colors=rgba.astype(np.uint8), process=False
    )  # its vertex normals (for smooth shading) are computed by trimesh on export
    data = tm.export(file_type="glb", include_normals=True)
    assert isinstance(data, bytes)
    return data


# -- route --------------------------------------------------------------------------------

ROUTE_RGB: RGB = (30, 110, 230)
TRAIL_RGB: RGB = (250, 170, 30)
GOAL_RGB: RGB = (250, 210, 40)
ROUTE_LIFT_M = 0.03  # the route floats this far above the ground, never hidden by it


def route_points(
    route_xy_m: tuple[tuple[float, float], ...], terrain: Terrain, lift_m: float = ROUTE_LIFT_M
) -> F64:
    """The route polyline on the terrain, (N, 3) [m]."""
    pts = np.array(
        [(x, y, terrain.height_m(x, y) + lift_m) for x, y in route_xy_m], dtype=np.float64
    )
    return pts.reshape(-1, 3)


def segments(points: F64) -> F32:
    """A polyline (N, 3) as N−1 line segments (N−1, 2, 3), as viser draws lines."""
    p = np.asarray(points, dtype=np.float32)
    if len(p) < 2:
        return np.zeros((0, 2, 3), dtype=np.float32)
    return np.stack([p[:-1], p[1:]], axis=1)


@dataclass(frozen=True, eq=False)
class SceneAssets:
    """One scenario ready to draw: mesh (and its GLB), route, goals, legend."""

    key: tuple[int, str]
    title: str
    terrain: Terrain
    mesh: TerrainMesh
    glb: bytes
    route_m: F64
    goals: tuple[tuple[str, float, float, float, float], ...]  # name, x, y, z, radius [m]
    bounds: tuple[float, float, float, float]

    @property
    def legend_html(self) -> str:
        rows = "".join(
            f'<div style="margin:2px 0"><span style="display:inline-block;width:14px;'
            f"height:14px;margin-right:6px;vertical-align:middle;border:1px solid #555;"
            f'background:rgb{rgb}"></span>{name}</div>'
            for name, rgb in self.mesh.legend
        )
        route = f'<span style="color:rgb{ROUTE_RGB}">━</span> route'
        trail = f'<span style="color:rgb{TRAIL_RGB}">━</span> trail'
        return f'<div style="font-size:0.85em">{rows}<div>{route} &nbsp; {trail}</div></div>'


def scene_assets(
    scenario: Scenario, key: tuple[int, str], max_triangles: int = DEFAULT_MAX_TRIANGLES
) -> SceneAssets:
    terrain = scenario.terrain
    mesh = terrain_mesh(terrain, max_triangles)
    goals = tuple(
        (g.name, g.x_m, g.y_m, terrain.height_m(g.x_m, g.y_m) + 0.01, g.radius_m)
        for g in scenario.goals
    )
    route = route_points(scenario.route_xy_m, terrain)
    title = scenario.title or scenario.name
    return SceneAssets(key, title, terrain, mesh, glb_bytes(mesh), route, goals, terrain.bounds)


@dataclass(frozen=True, eq=False)
class ReplayTrack:
    """A finished session's telemetry at about one sample per frame, to play back
    ``speed`` times as fast as it was recorded: column arrays by telemetry name, ``t_s``
    (session time [s]) ascending and not empty."""

    session_id: int
    assets: SceneAssets
    columns: dict[str, F64]
    speed: float

    @property
    def duration_s(self) -> float:
        t = self.columns["t_s"]
        return float(t[-1] - t[0])

    def index_at(self, elapsed_s: float) -> int:
        """The sample to show ``elapsed_s`` of wall time into the replay (the last at the end)."""
        t = self.columns["t_s"]
        return max(0, int(np.searchsorted(t, t[0] + elapsed_s * self.speed, side="right")) - 1)

    def sample(self, i: int) -> dict[str, float]:
        return {name: float(col[i]) for name, col in self.columns.items()}


def status_text(
    title: str,
    live_id: int | None,
    replay: ReplayTrack | None,
    sample: dict[str, float],
    state: str,
) -> str:
    """The GUI's status line (markdown) for what is on screen (``state``: engine state)."""
    if replay is not None:
        t = sample.get("t_s", 0.0) - float(replay.columns["t_s"][0])
        head = f"**Replay** of session {replay.session_id} ({replay.speed:g}×)"
        return f"{head} · {title}  \n{t:.1f} / {replay.duration_s:.1f} s"
    if live_id is None:
        return "No session is running. Finished sessions can be replayed below."
    speed = 0.5 * (sample.get("speed_left_mps", 0.0) + sample.get("speed_right_mps", 0.0))
    return f"**Live**: session {live_id} · {title}  \n{state} · {speed:.2f} m/s"


# -- the chair ----------------------------------------------------------------------------


def chair_wxyz(heading_rad: float, pitch_rad: float, roll_rad: float) -> Quat:
    """Quaternion (w, x, y, z) of R = Rz(ψ)·Ry(−θ)·Rx(φ): chair frame → world (the
    z-y-x Euler product, written out)."""
    cy, sy = math.cos(0.5 * heading_rad), math.sin(0.5 * heading_rad)
    cp, sp = math.cos(-0.5 * pitch_rad), math.sin(-0.5 * pitch_rad)
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


@dataclass(frozen=True)
class ChairPart:
    """One solid of the chair model, in the chair frame [m]."""

    name: str
    kind: str  # "box" (dimensions x, y, z) or "cylinder" (radius, thickness, 0)
    size_m: Vec3
    position_m: Vec3
    wxyz: Quat
    colour: RGB


WHEEL_RADIUS_M = 0.30
TRACK_M = 0.58
_WHEEL_AXIS_Y: Quat = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)  # viser's cylinder axis z → y
_IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)


def _wheel(name: str, side: float) -> ChairPart:
    at = (0.0, side * TRACK_M / 2, WHEEL_RADIUS_M)
    return ChairPart(name, "cylinder", (WHEEL_RADIUS_M, 0.03, 0.0), at, _WHEEL_AXIS_Y, _TYRE)


_SEAT, _TYRE = (40, 92, 168), (36, 36, 40)
CHAIR_PARTS: tuple[ChairPart, ...] = (
    ChairPart("seat", "box", (0.46, 0.46, 0.06), (0.12, 0.0, 0.50), _IDENTITY, _SEAT),
    ChairPart("back", "box", (0.05, 0.46, 0.42), (-0.10, 0.0, 0.74), _IDENTITY, _SEAT),
    ChairPart("footrest", "box", (0.14, 0.34, 0.03), (0.58, 0.0, 0.12), _IDENTITY, _TYRE),
    _wheel("wheel_left", 1.0),
    _wheel("wheel_right", -1.0),
)
"""A chair about 0.7 m long (axle to footrest) and 0.6 m wide: seat, backrest, footrest
(shows which way is forward), two 0.6 m drive wheels on the axle at the origin."""


# -- trail --------------------------------------------------------------------------------


MAX_STEP_M = 3.0  # between frames: a reset, not motion (3 m/s at a 16× replay: 1.6 m)


class TrailBuffer:
    """The chair's recent path: a point every ``min_step_m`` of travel, at most
    ``max_points``, kept in chunks of ``chunk_points`` so that a browser is sent only the
    chunk that grows (a full chunk never changes; the oldest is dropped when over).

    :meth:`add` returns the chunks to (re)draw and the ids of chunks to remove; each chunk
    starts at the previous chunk's last point, so the line has no gaps, except after a
    jump of over ``MAX_STEP_M`` (the engine reset the chair): no line across the floor.
    """

    def __init__(self, max_points: int = 2000, min_step_m: float = 0.1, chunk_points: int = 64):
        if chunk_points < 2 or max_points < chunk_points:
            raise ValueError("need 2 ≤ chunk_points ≤ max_points")
        self.max_chunks = max(1, max_points // chunk_points)
        self.min_step_m = float(min_step_m)
        self.chunk_points = chunk_points
        self._chunks: deque[tuple[int, list[Vec3]]] = deque()
        self._next_id = 0

    def clear(self) -> list[int]:
        """Forget the trail; the ids of the chunks to remove."""
        gone = [cid for cid, _ in self._chunks]
        self._chunks.clear()
        return gone

    def add(self, point: Vec3) -> tuple[list[tuple[int, F64]], list[int]]:
        if not all(math.isfinite(v) for v in point):
            return [], []
        step = math.dist(self._chunks[-1][1][-1][:2], point[:2]) if self._chunks else math.inf
        if step < self.min_step_m:
            return [], []
        removed: list[int] = []
        if step > MAX_STEP_M or len(self._chunks[-1][1]) >= self.chunk_points:
            start = [self._chunks[-1][1][-1]] if step <= MAX_STEP_M else []
            self._chunks.append((self._next_id, start))
            self._next_id += 1
            while len(self._chunks) > self.max_chunks:
                removed.append(self._chunks.popleft()[0])
        cid, pts = self._chunks[-1]
        pts.append(point)
        if len(pts) < 2:
            return [], removed
        return [(cid, np.array(pts, dtype=np.float64))], removed


# -- cameras ------------------------------------------------------------------------------

FOLLOW_BACK_M = 3.5
FOLLOW_UP_M = 2.0
FOLLOW_TAU_S = 0.5
"""The follow camera closes the gap to its target with this time constant: smooth, yet
less than a second behind a turn."""


def follow_camera(position_m: Vec3, heading_rad: float) -> tuple[F64, F64]:
    """(eye, look-at) [m]: behind the chair and above it, looking a little ahead of it."""
    p = np.asarray(position_m, dtype=np.float64)
    forward = np.array([math.cos(heading_rad), math.sin(heading_rad), 0.0])
    eye = p - FOLLOW_BACK_M * forward + np.array([0.0, 0.0, FOLLOW_UP_M])
    look = p + 1.0 * forward + np.array([0.0, 0.0, 0.4])
    return eye, look


def smooth_towards(current: F64, target: F64, dt_s: float, tau_s: float = FOLLOW_TAU_S) -> F64:
    """First-order lag: exact for any frame period, so a late frame does not overshoot."""
    alpha = 1.0 - math.exp(-max(0.0, dt_s) / tau_s)
    out: F64 = current + alpha * (target - current)
    return out


def top_down_camera(bounds: tuple[float, float, float, float], fov_rad: float) -> tuple[F64, F64]:
    """(eye, look-at) [m] high above the middle of ``bounds`` (xmin, xmax, ymin, ymax), so
    the whole area fits the vertical field of view, north up on screen."""
    xmin, xmax, ymin, ymax = bounds
    centre = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2, 0.0])
    half = 0.5 * max(xmax - xmin, ymax - ymin, 1.0)
    height = 1.1 * half / math.tan(0.5 * fov_rad)
    # A hair south of straight down: with z up, straight down leaves "up" on screen undefined.
    eye = centre + np.array([0.0, -1e-3 * height, height])
    return eye, centre


def camera_view(
    mode: str,
    pose: tuple[float, float, float, float] | None,
    bounds: tuple[float, float, float, float] | None,
    fov_rad: float,
    previous: tuple[F64, F64] | None = None,
    dt_s: float = 0.0,
) -> tuple[F64, F64] | None:
    """(eye, look-at) for a camera ``mode`` ("follow": ``pose`` (x, y, z, ψ) smoothed from
    ``previous``; "top-down": ``bounds``), or None when there is nothing to aim at."""
    if mode == "top-down" and bounds is not None:
        return top_down_camera(bounds, fov_rad)
    if mode != "follow" or pose is None:
        return None
    eye, look = follow_camera(pose[:3], pose[3])
    if previous is not None:
        eye, look = smooth_towards(previous[0], eye, dt_s), smooth_towards(previous[1], look, dt_s)
    return eye, look
