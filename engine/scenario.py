"""Scenarios as data: a route over terrain with surfaces, loaded from JSON and validated.

A scenario document (docs/scenario-format.md) is validated by
:mod:`engine.scenario_parse`, then built here into a :class:`Scenario`: a smoothed
:class:`~engine.terrain.Terrain` raster, the route polyline the rider steers along
(sampled at least every 0.5 m), the start pose, goals, and the surfaces in use. Two terrain
kinds exist: ``track`` (planar segments laid along a centreline, each straight or a
circular arc, rasterised by nearest centreline sample) and ``grid`` (heights given as
data, resampled bilinearly). Built-in scenarios live in ``engine/library/*.json`` and are
cached after their first build.
"""

from __future__ import annotations

import functools
import itertools
import json
import math
import types
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.ndimage import map_coordinates
from scipy.spatial import cKDTree

from engine.json_input import read_json_file
from engine.scenario_parse import (
    BUILTIN_SURFACES,
    Goal,
    GridSpec,
    ScenarioError,
    ScenarioSpec,
    Surface,
    TrackSpec,
    validate_document,
)
from engine.terrain import Terrain, build_terrain, points_in_polygon

__all__ = [
    "BUILTIN_SURFACES",
    "Goal",
    "Scenario",
    "ScenarioError",
    "Surface",
    "builtin_scenario_names",
    "list_scenarios",
    "load_scenario",
    "parse_scenario",
]

LIBRARY_DIR = Path(__file__).parent / "library"
CENTRELINE_STEP_M = 0.02  # rasterisation samples: far below the 0.1 m grid
ROUTE_STEP_M = 0.25  # route polyline spacing (the brief asks for ≤ 0.5 m)
MAX_RASTER_CELLS = 2_000_000

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Scenario:
    """A built scenario. Compared by identity: it owns a large terrain raster.

    ``max_grade_pct`` and ``max_cross_slope_pct`` are the largest magnitudes of the
    smoothed terrain's slope along and across the route heading, sampled along the route.
    ``source`` is the validated document as it was given, for echoing in JSON output.
    """

    name: str
    title: str
    description: str
    terrain: Terrain
    route_xy_m: tuple[tuple[float, float], ...]
    start_x_m: float
    start_y_m: float
    start_heading_rad: float
    goals: tuple[Goal, ...]
    surfaces: Mapping[str, Surface]
    default_rider: str
    max_grade_pct: float
    max_cross_slope_pct: float
    source: dict[str, Any]

    @property
    def length_m(self) -> float:
        """Length of the route polyline [m]."""
        pts = self.route_xy_m
        return sum(math.dist(a, b) for a, b in itertools.pairwise(pts))


# -- track geometry -----------------------------------------------------------------------


@dataclass(frozen=True)
class Centreline:
    """A track centreline sampled every ~2 cm: position, heading, height and per-sample data."""

    x_m: F64
    y_m: F64
    heading_rad: F64
    z_m: F64
    grade: F64  # dz/ds [1]
    cross_slope: F64  # dz/dn [1], n to the left
    segment: npt.NDArray[np.int64]


def track_centreline(track: TrackSpec, step_m: float = CENTRELINE_STEP_M) -> Centreline:
    """Lay the segments end to end; z(s) integrates the grade, so it is continuous."""
    x0, y0 = track.origin_x_m, track.origin_y_m
    psi0, z0 = math.radians(track.heading_deg), 0.0
    parts: list[list[F64]] = [[] for _ in range(6)]
    segment_ids: list[npt.NDArray[np.int64]] = []
    for k, seg in enumerate(track.segments):
        n = max(2, math.ceil(seg.length_m / step_m))
        s = np.linspace(0.0, seg.length_m, n + 1)
        if k > 0:
            s = s[1:]  # the previous segment's end is this one's start
        kappa = math.radians(seg.turn_deg) / seg.length_m
        psi = psi0 + kappa * s
        if kappa == 0.0:
            x = x0 + s * math.cos(psi0)
            y = y0 + s * math.sin(psi0)
        else:
            x = x0 + (np.sin(psi) - math.sin(psi0)) / kappa
            y = y0 - (np.cos(psi) - math.cos(psi0)) / kappa
        z = z0 + seg.grade_pct / 100.0 * s
        for store, values in zip(
            parts,
            (
                x,
                y,
                psi,
                z,
                np.full_like(s, seg.grade_pct / 100.0),
                np.full_like(s, seg.cross_slope_pct / 100.0),
            ),
            strict=True,
        ):
            store.append(values)
        segment_ids.append(np.full(s.shape, k, dtype=np.int64))
        x0, y0, psi0, z0 = float(x[-1]), float(y[-1]), float(psi[-1]), float(z[-1])
    xs, ys, psis, zs, grades, crosses = (np.concatenate(p) for p in parts)
    return Centreline(xs, ys, psis, zs, grades, crosses, np.concatenate(segment_ids))


def _raster_axes(lo: float, hi: float, res: float) -> F64:
    n = math.floor((hi - lo) / res + 1e-9) + 1
    return lo + res * np.arange(max(n, 2), dtype=np.float64)


def _check_cells(nx: int, ny: int) -> None:
    if nx * ny > MAX_RASTER_CELLS:
        raise ScenarioError(
            f"terrain: the raster would have {nx * ny} cells ({nx}×{ny}), allowed at most "
            f"{MAX_RASTER_CELLS}; raise terrain.resolution_m or shrink the terrain"
        )


def _rasterise_track(
    track: TrackSpec, line: Centreline, res: float
) -> tuple[F64, F64, F64, npt.NDArray[np.int64]]:
    pad = track.width_m / 2 + track.margin_m
    xs = _raster_axes(float(line.x_m.min()) - pad, float(line.x_m.max()) + pad, res)
    ys = _raster_axes(float(line.y_m.min()) - pad, float(line.y_m.max()) + pad, res)
    _check_cells(xs.size, ys.size)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    tree = cKDTree(np.column_stack([line.x_m, line.y_m]))
    _, idx = tree.query(np.column_stack([gx.ravel(), gy.ravel()]))
    idx = idx.reshape(gx.shape)
    dx, dy = gx - line.x_m[idx], gy - line.y_m[idx]
    cos_p, sin_p = np.cos(line.heading_rad[idx]), np.sin(line.heading_rad[idx])
    # Along-track residual (at most half a sample inside the track) corrects the height
    # for the sample spacing; clamped so that beyond the track's ends the ground is flat.
    ds = np.clip(dx * cos_p + dy * sin_p, -CENTRELINE_STEP_M, CENTRELINE_STEP_M)
    lateral = np.clip(-dx * sin_p + dy * cos_p, -track.width_m / 2, track.width_m / 2)
    heights = line.z_m[idx] + line.grade[idx] * ds + line.cross_slope[idx] * lateral
    return xs, ys, heights, line.segment[idx]


def _resample_grid(grid: GridSpec, res: float) -> tuple[F64, F64, F64]:
    raw = np.asarray(grid.heights_m, dtype=np.float64)
    xs = _raster_axes(grid.origin_x_m, grid.origin_x_m + (raw.shape[0] - 1) * grid.spacing_m, res)
    ys = _raster_axes(grid.origin_y_m, grid.origin_y_m + (raw.shape[1] - 1) * grid.spacing_m, res)
    _check_cells(xs.size, ys.size)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    u = (gx - grid.origin_x_m) / grid.spacing_m
    v = (gy - grid.origin_y_m) / grid.spacing_m
    heights: F64 = map_coordinates(raw, [u, v], order=1, mode="nearest")
    return xs, ys, heights


def resample_polyline(points: tuple[tuple[float, float], ...], step_m: float) -> F64:
    """Polyline through ``points`` with vertices at most ``step_m`` apart; duplicates dropped."""
    pts = np.asarray(points, dtype=np.float64)
    keep = np.concatenate([[True], np.hypot(*np.diff(pts, axis=0).T) > 1e-9])
    pts = pts[keep]
    out = [pts[:1]]
    for a, b in itertools.pairwise(pts):
        n = max(1, math.ceil(float(np.hypot(*(b - a))) / step_m))
        t = np.linspace(0.0, 1.0, n + 1)[1:, None]
        out.append(a + t * (b - a))
    return np.concatenate(out)


def route_slopes_pct(terrain: Terrain, route_xy_m: F64) -> tuple[float, float]:
    """Largest |grade| and |cross-slope| [%] along the route, with the route's own heading."""
    pts = np.asarray(route_xy_m, dtype=np.float64)
    # Sample each route segment at ~5 cm so that no smoothed ramp edge is skipped.
    dense = resample_polyline(tuple(map(tuple, pts.tolist())), 0.05)
    tangent = np.gradient(dense, axis=0)
    heading = np.arctan2(tangent[:, 1], tangent[:, 0])
    max_grade = max_cross = 0.0
    for (x, y), psi in zip(dense.tolist(), heading.tolist(), strict=True):
        gx, gy, _, _ = terrain.sample(x, y)
        c, s = math.cos(psi), math.sin(psi)
        max_grade = max(max_grade, abs(gx * c + gy * s))
        max_cross = max(max_cross, abs(-gx * s + gy * c))
    return 100.0 * max_grade, 100.0 * max_cross


# -- building -----------------------------------------------------------------------------


def _apply_patches(
    spec: ScenarioSpec, xs: F64, ys: F64, surface_of_node: npt.NDArray[np.object_]
) -> None:
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    for patch in spec.patches:
        if patch.polygon_xy_m is not None:
            mask = points_in_polygon(gx, gy, np.asarray(patch.polygon_xy_m, dtype=np.float64))
        else:
            assert patch.circle_xyr_m is not None
            cx, cy, r = patch.circle_xyr_m
            mask = (gx - cx) ** 2 + (gy - cy) ** 2 <= r * r
        surface_of_node[mask] = patch.surface


def build_scenario(spec: ScenarioSpec, name: str, source: dict[str, Any]) -> Scenario:
    """Build terrain, route, start and goals from a validated specification."""
    res = spec.resolution_m
    if isinstance(spec.terrain, TrackSpec):
        line = track_centreline(spec.terrain)
        xs, ys, heights, seg_of_node = _rasterise_track(spec.terrain, line, res)
        seg_surfaces = np.array([s.surface for s in spec.terrain.segments], dtype=object)
        surface_of_node = seg_surfaces[seg_of_node]
        centre = np.column_stack([line.x_m, line.y_m])
        stride = max(1, round(ROUTE_STEP_M / CENTRELINE_STEP_M))
        keep = np.unique(np.append(np.arange(0, len(centre), stride), len(centre) - 1))
        route = centre[keep]
        default_heading = math.radians(spec.terrain.heading_deg)
    else:
        xs, ys, heights = _resample_grid(spec.terrain, res)
        surface_of_node = np.full(heights.shape, spec.terrain.surface, dtype=object)
        assert spec.route_xy_m is not None
        route = resample_polyline(spec.route_xy_m, ROUTE_STEP_M)
        if len(route) < 2:
            raise ScenarioError("route has zero length: give at least two distinct points")
        d = route[1] - route[0]
        default_heading = math.atan2(float(d[1]), float(d[0]))
    _apply_patches(spec, xs, ys, surface_of_node)

    names = tuple(dict.fromkeys(surface_of_node.ravel().tolist()))
    lookup = {n: k for k, n in enumerate(names)}
    index = np.vectorize(lookup.__getitem__, otypes=[np.int32])(surface_of_node)
    terrain = build_terrain(
        float(xs[0]),
        float(ys[0]),
        res,
        heights,
        index,
        names,
        tuple(spec.surfaces[n].rolling_resistance for n in names),
        tuple(spec.surfaces[n].turn_factor for n in names),
        spec.transition_m,
    )
    route_xy = tuple((float(x), float(y)) for x, y in route.tolist())
    if spec.start is None:
        start_x, start_y, heading = route_xy[0][0], route_xy[0][1], default_heading
    else:
        start_x, start_y = spec.start[0], spec.start[1]
        heading = default_heading if spec.start[2] is None else math.radians(spec.start[2])
    goals = spec.goals or (Goal("end", route_xy[-1][0], route_xy[-1][1], 1.0),)
    max_grade, max_cross = route_slopes_pct(terrain, route)
    return Scenario(
        name=name,
        title=spec.title if spec.title is not None else name,
        description=spec.description,
        terrain=terrain,
        route_xy_m=route_xy,
        start_x_m=start_x,
        start_y_m=start_y,
        start_heading_rad=math.atan2(math.sin(heading), math.cos(heading)),
        goals=goals,
        surfaces=types.MappingProxyType({n: spec.surfaces[n] for n in names}),
        default_rider=spec.default_rider,
        max_grade_pct=max_grade,
        max_cross_slope_pct=max_cross,
        source=dict(source),
    )


# -- public API ---------------------------------------------------------------------------


def parse_scenario(doc: Any, name: str) -> Scenario:
    """Validate a decoded JSON document and build it; raises :class:`ScenarioError`."""
    spec = validate_document(doc)
    return build_scenario(spec, name, json.loads(json.dumps(doc)))


def _read_json(path: Path) -> Any:
    return read_json_file(path, ScenarioError)


def builtin_scenario_names() -> list[str]:
    """Names of the scenarios in ``engine/library``, sorted."""
    return sorted(p.stem for p in LIBRARY_DIR.glob("*.json"))


@functools.cache
def _load_builtin(name: str) -> Scenario:
    return parse_scenario(_read_json(LIBRARY_DIR / f"{name}.json"), name)


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in scenario by name, else the scenario in the .json file at that path."""
    if name_or_path in builtin_scenario_names():
        return _load_builtin(name_or_path)
    path = Path(name_or_path)
    if path.suffix.lower() != ".json" and not path.is_file():
        raise ScenarioError(
            f"unknown scenario {name_or_path!r}: not a built-in "
            f"({', '.join(builtin_scenario_names())}) nor a .json file"
        )
    doc = _read_json(path)
    try:
        return parse_scenario(doc, path.stem)
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: {exc}") from None


def list_scenarios() -> list[dict[str, Any]]:
    """One summary row per built-in scenario, for ``wheelsim scenarios``."""
    rows: list[dict[str, Any]] = []
    for name in builtin_scenario_names():
        sc = load_scenario(name)
        rows.append(
            {
                "name": sc.name,
                "title": sc.title,
                "description": sc.description,
                "length_m": round(sc.length_m, 3),
                "max_grade_pct": round(sc.max_grade_pct, 3),
                "max_cross_slope_pct": round(sc.max_cross_slope_pct, 3),
                "surfaces": list(sc.terrain.surface_names),
                "default_rider": sc.default_rider,
            }
        )
    return rows
