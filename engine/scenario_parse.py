"""Validation of scenario documents: untrusted JSON in, typed specifications out.

Every field of a scenario document (docs/scenario-format.md) is checked here — unknown
keys, types, finiteness, ranges — and each failure raises :class:`ScenarioError` with one
line naming the field path and what is allowed, e.g.
``terrain.segments[2].grade_pct = 40 is out of range: allowed -25 to 25 %``. The output is
a :class:`ScenarioSpec` of frozen dataclasses that :mod:`engine.scenario` builds terrain
from; nothing past this module sees the raw document except as an echo.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

FORMAT_VERSION = 1
MAX_GRADE_PCT = 25.0
MAX_CROSS_SLOPE_PCT = 15.0
MAX_COORD_M = 10_000.0
_NAME_RE = re.compile(r"^[a-z][a-z0-9_]{0,39}$")


class ScenarioError(ValueError):
    """A scenario that cannot be loaded; the one-line message names the field at fault."""


@dataclass(frozen=True)
class Surface:
    """A floor surface: rolling-resistance coefficient c_rr [1] and turn factor [1].

    The turn factor multiplies the chair's caster/tyre scrub moment M_turn (1 on hard
    floors, higher where the casters sink in).
    """

    name: str
    rolling_resistance: float
    turn_factor: float


@dataclass(frozen=True)
class Goal:
    """A target area on the route: reached when the chair is within radius_m of (x, y)."""

    name: str
    x_m: float
    y_m: float
    radius_m: float


# Built-in surfaces (DESIGN §3, §8: hard floor μ ≈ 0.011–0.013; carpet 0.02–0.04;
# grass/gravel 0.05+). Scenario files may add to or override these.
BUILTIN_SURFACES: dict[str, Surface] = {
    s.name: s
    for s in (
        Surface("tile", 0.010, 1.0),
        Surface("linoleum", 0.011, 1.0),
        Surface("asphalt", 0.015, 1.0),
        Surface("pavement", 0.015, 1.0),
        Surface("carpet", 0.030, 2.0),
        Surface("grass", 0.060, 3.0),
        Surface("gravel", 0.080, 3.0),
    )
}


@dataclass(frozen=True)
class SegmentSpec:
    """One planar piece of a track: straight (turn_deg 0) or a circular arc."""

    length_m: float
    turn_deg: float
    grade_pct: float
    cross_slope_pct: float
    surface: str


@dataclass(frozen=True)
class TrackSpec:
    """A corridor of planar segments laid end to end from an origin and heading."""

    width_m: float
    origin_x_m: float
    origin_y_m: float
    heading_deg: float
    margin_m: float
    segments: tuple[SegmentSpec, ...]


@dataclass(frozen=True)
class GridSpec:
    """A height grid given as data; ``heights_m[i][j]`` is at origin + (i, j)·spacing."""

    origin_x_m: float
    origin_y_m: float
    spacing_m: float
    heights_m: tuple[tuple[float, ...], ...]
    surface: str


@dataclass(frozen=True)
class PatchSpec:
    """A surface laid over the terrain inside a polygon or a circle (later patches win)."""

    surface: str
    polygon_xy_m: tuple[tuple[float, float], ...] | None
    circle_xyr_m: tuple[float, float, float] | None


@dataclass(frozen=True)
class ScenarioSpec:
    """A validated scenario document."""

    title: str | None
    description: str
    default_rider: str
    terrain: TrackSpec | GridSpec
    resolution_m: float
    transition_m: float
    surfaces: dict[str, Surface]
    patches: tuple[PatchSpec, ...]
    route_xy_m: tuple[tuple[float, float], ...] | None
    start: tuple[float, float, float | None] | None  # x_m, y_m, heading_deg (None: along route)
    goals: tuple[Goal, ...] | None


# -- field checkers -----------------------------------------------------------------------


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    return repr(value) if isinstance(value, str) else str(value)


def _object(
    value: Any, path: str, required: tuple[str, ...], optional: tuple[str, ...]
) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ScenarioError(f"{path} must be an object, got {type(value).__name__}")
    for key in value:
        if key not in required and key not in optional:
            allowed = ", ".join((*required, *optional))
            raise ScenarioError(f"{_join(path, str(key))} is not a known field; allowed: {allowed}")
    for key in required:
        if key not in value:
            raise ScenarioError(f"{_join(path, key)} is required")
    return value


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _number(
    value: Any, path: str, lo: float, hi: float, unit: str, *, open_lo: bool = False
) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{path} must be a number, got {_fmt(value)}")
    x = float(value)
    if not math.isfinite(x):
        raise ScenarioError(f"{path} must be finite, got {x!r}")
    if x < lo or x > hi or (open_lo and x == lo):
        low = f"above {lo:g}" if open_lo else f"{lo:g}"
        raise ScenarioError(
            f"{path} = {x:g} is out of range: allowed {low} to {hi:g} {unit}".rstrip()
        )
    return x


def _field(
    d: dict[str, Any],
    key: str,
    path: str,
    default: float,
    lo: float,
    hi: float,
    unit: str,
    *,
    open_lo: bool = False,
) -> float:
    if key not in d:
        return default
    return _number(d[key], _join(path, key), lo, hi, unit, open_lo=open_lo)


def _string(value: Any, path: str, max_len: int) -> str:
    if not isinstance(value, str):
        raise ScenarioError(f"{path} must be a string, got {_fmt(value)}")
    if len(value) > max_len:
        raise ScenarioError(f"{path} is {len(value)} characters long: allowed at most {max_len}")
    return value


def _name(value: Any, path: str) -> str:
    s = _string(value, path, 40)
    if not _NAME_RE.match(s):
        raise ScenarioError(
            f"{path} = {s!r} is not a valid name: use lower-case letters, digits and _"
        )
    return s


def _list(value: Any, path: str, min_len: int, max_len: int) -> list[Any]:
    if not isinstance(value, list):
        raise ScenarioError(f"{path} must be a list, got {type(value).__name__}")
    if not min_len <= len(value) <= max_len:
        raise ScenarioError(f"{path} has {len(value)} items: allowed {min_len} to {max_len}")
    return value


def _xy(value: Any, path: str) -> tuple[float, float]:
    pair = _list(value, path, 2, 2)
    return (
        _number(pair[0], f"{path}[0]", -MAX_COORD_M, MAX_COORD_M, "m"),
        _number(pair[1], f"{path}[1]", -MAX_COORD_M, MAX_COORD_M, "m"),
    )


def _surface_ref(value: Any, path: str, known: dict[str, Surface]) -> str:
    s = _name(value, path)
    if s not in known:
        raise ScenarioError(
            f"{path} = {s!r} is not a known surface; known: {', '.join(sorted(known))}"
        )
    return s


# -- sections -----------------------------------------------------------------------------


def _surfaces(value: Any) -> dict[str, Surface]:
    table = dict(BUILTIN_SURFACES)
    if not isinstance(value, dict):
        raise ScenarioError(
            f"surfaces must be an object of name: {{...}}, got {type(value).__name__}"
        )
    for key, raw in value.items():
        path = f"surfaces.{key}"
        name = _name(key, path)
        d = _object(raw, path, ("rolling_resistance",), ("turn_factor",))
        table[name] = Surface(
            name,
            _number(d["rolling_resistance"], f"{path}.rolling_resistance", 0.0, 0.5, ""),
            _field(d, "turn_factor", path, 1.0, 0.0, 10.0, ""),
        )
    return table


def _segment(value: Any, path: str, width_m: float, known: dict[str, Surface]) -> SegmentSpec:
    d = _object(value, path, ("length_m",), ("turn_deg", "grade_pct", "cross_slope_pct", "surface"))
    seg = SegmentSpec(
        length_m=_number(d["length_m"], f"{path}.length_m", 0.0, 500.0, "m", open_lo=True),
        turn_deg=_field(d, "turn_deg", path, 0.0, -720.0, 720.0, "°"),
        grade_pct=_field(d, "grade_pct", path, 0.0, -MAX_GRADE_PCT, MAX_GRADE_PCT, "%"),
        cross_slope_pct=_field(
            d, "cross_slope_pct", path, 0.0, -MAX_CROSS_SLOPE_PCT, MAX_CROSS_SLOPE_PCT, "%"
        ),
        surface=_surface_ref(d.get("surface", "tile"), f"{path}.surface", known),
    )
    if seg.turn_deg != 0.0:
        radius_m = seg.length_m / math.radians(abs(seg.turn_deg))
        if radius_m < width_m / 2:
            raise ScenarioError(
                f"{path}.turn_deg = {seg.turn_deg:g} over length_m = {seg.length_m:g} is a "
                f"{radius_m:.2f} m radius: allowed at least width_m/2 = {width_m / 2:g} m"
            )
    return seg


def _track(d: dict[str, Any], known: dict[str, Surface]) -> TrackSpec:
    p = "terrain"
    width_m = _field(d, "width_m", p, 2.0, 0.8, 20.0, "m")
    origin = _xy(d["origin_m"], f"{p}.origin_m") if "origin_m" in d else (0.0, 0.0)
    raw_segments = _list(d["segments"], f"{p}.segments", 1, 200)
    segments = tuple(
        _segment(s, f"{p}.segments[{k}]", width_m, known) for k, s in enumerate(raw_segments)
    )
    total_m = sum(s.length_m for s in segments)
    if total_m > 2000.0:
        raise ScenarioError(f"{p}.segments total {total_m:g} m: allowed at most 2000 m")
    return TrackSpec(
        width_m=width_m,
        origin_x_m=origin[0],
        origin_y_m=origin[1],
        heading_deg=_field(d, "heading_deg", p, 0.0, -360.0, 360.0, "°"),
        margin_m=_field(d, "margin_m", p, 3.0, 0.5, 20.0, "m"),
        segments=segments,
    )


def _grid(d: dict[str, Any], known: dict[str, Surface]) -> GridSpec:
    p = "terrain"
    rows = _list(d["heights_m"], f"{p}.heights_m", 2, 1000)
    heights: list[tuple[float, ...]] = []
    for i, row in enumerate(rows):
        rp = f"{p}.heights_m[{i}]"
        values = _list(row, rp, 2, 1000)
        if heights and len(values) != len(heights[0]):
            raise ScenarioError(
                f"{rp} has {len(values)} values but row 0 has {len(heights[0])}: "
                "the grid must be rectangular"
            )
        heights.append(
            tuple(_number(h, f"{rp}[{j}]", -1000.0, 1000.0, "m") for j, h in enumerate(values))
        )
    origin = _xy(d["origin_m"], f"{p}.origin_m")
    return GridSpec(
        origin_x_m=origin[0],
        origin_y_m=origin[1],
        spacing_m=_number(d["spacing_m"], f"{p}.spacing_m", 0.02, 2.0, "m"),
        heights_m=tuple(heights),
        surface=_surface_ref(d.get("surface", "tile"), f"{p}.surface", known),
    )


def _patch(value: Any, path: str, known: dict[str, Surface]) -> PatchSpec:
    d = _object(value, path, ("surface",), ("polygon", "circle"))
    surface = _surface_ref(d["surface"], f"{path}.surface", known)
    if ("polygon" in d) == ("circle" in d):
        raise ScenarioError(f"{path} needs exactly one of polygon or circle")
    if "polygon" in d:
        pts = _list(d["polygon"], f"{path}.polygon", 3, 1000)
        polygon = tuple(_xy(pt, f"{path}.polygon[{k}]") for k, pt in enumerate(pts))
        return PatchSpec(surface, polygon, None)
    cp = f"{path}.circle"
    c = _object(d["circle"], cp, ("x_m", "y_m", "radius_m"), ())
    circle = (
        _number(c["x_m"], f"{cp}.x_m", -MAX_COORD_M, MAX_COORD_M, "m"),
        _number(c["y_m"], f"{cp}.y_m", -MAX_COORD_M, MAX_COORD_M, "m"),
        _number(c["radius_m"], f"{cp}.radius_m", 0.0, 1000.0, "m", open_lo=True),
    )
    return PatchSpec(surface, None, circle)


def _goal(value: Any, path: str) -> Goal:
    d = _object(value, path, ("x_m", "y_m"), ("name", "radius_m"))
    return Goal(
        name=_string(d.get("name", "goal"), f"{path}.name", 80),
        x_m=_number(d["x_m"], f"{path}.x_m", -MAX_COORD_M, MAX_COORD_M, "m"),
        y_m=_number(d["y_m"], f"{path}.y_m", -MAX_COORD_M, MAX_COORD_M, "m"),
        radius_m=_field(d, "radius_m", path, 1.0, 0.1, 50.0, "m"),
    )


_TOP_KEYS = (
    "format_version",
    "title",
    "description",
    "default_rider",
    "surfaces",
    "patches",
    "route",
    "start",
    "goals",
)
_TRACK_KEYS = ("width_m", "origin_m", "heading_deg", "margin_m", "resolution_m", "transition_m")
_GRID_KEYS = ("surface", "resolution_m", "transition_m")


def validate_document(doc: Any) -> ScenarioSpec:
    """Check every field of a scenario document; raise :class:`ScenarioError` on the first fault."""
    d = _object(doc, "", ("terrain",), _TOP_KEYS)
    if "format_version" in d and (
        isinstance(d["format_version"], bool) or d["format_version"] != FORMAT_VERSION
    ):
        raise ScenarioError(
            f"format_version = {_fmt(d['format_version'])} is not supported: "
            f"allowed {FORMAT_VERSION}"
        )
    known = _surfaces(d.get("surfaces", {}))
    raw_terrain = d["terrain"]
    kind = raw_terrain.get("kind") if isinstance(raw_terrain, dict) else None
    terrain: TrackSpec | GridSpec
    if kind == "track":
        t = _object(raw_terrain, "terrain", ("kind", "segments"), _TRACK_KEYS)
        terrain = _track(t, known)
        if "route" in d:
            raise ScenarioError(
                "route is not allowed with a track terrain: the route is the centreline"
            )
        route = None
    elif kind == "grid":
        t = _object(
            raw_terrain, "terrain", ("kind", "origin_m", "spacing_m", "heights_m"), _GRID_KEYS
        )
        terrain = _grid(t, known)
        if "route" not in d:
            raise ScenarioError("route is required with a grid terrain")
        pts = _list(d["route"], "route", 2, 10_000)
        route = tuple(_xy(pt, f"route[{k}]") for k, pt in enumerate(pts))
    else:
        _object(
            raw_terrain,
            "terrain",
            ("kind",),
            (*_TRACK_KEYS, *_GRID_KEYS, "kind", "segments", "spacing_m", "heights_m"),
        )
        raise ScenarioError(f"terrain.kind = {_fmt(kind)} is not known: allowed 'track' or 'grid'")

    start: tuple[float, float, float | None] | None = None
    if "start" in d:
        s = _object(d["start"], "start", ("x_m", "y_m"), ("heading_deg",))
        heading = s.get("heading_deg")
        start = (
            _number(s["x_m"], "start.x_m", -MAX_COORD_M, MAX_COORD_M, "m"),
            _number(s["y_m"], "start.y_m", -MAX_COORD_M, MAX_COORD_M, "m"),
            None if heading is None else _number(heading, "start.heading_deg", -360.0, 360.0, "°"),
        )
    goals = None
    if "goals" in d:
        goals = tuple(
            _goal(g, f"goals[{k}]") for k, g in enumerate(_list(d["goals"], "goals", 1, 100))
        )
    patches = tuple(
        _patch(p, f"patches[{k}]", known)
        for k, p in enumerate(_list(d.get("patches", []), "patches", 0, 100))
    )
    return ScenarioSpec(
        title=_string(d["title"], "title", 200) if "title" in d else None,
        description=_string(d.get("description", ""), "description", 4000),
        default_rider=_name(d.get("default_rider", "steady"), "default_rider"),
        terrain=terrain,
        resolution_m=_field(raw_terrain, "resolution_m", "terrain", 0.1, 0.02, 2.0, "m"),
        transition_m=_field(raw_terrain, "transition_m", "terrain", 0.5, 0.1, 5.0, "m"),
        surfaces=known,
        patches=patches,
        route_xy_m=route,
        start=start,
        goals=goals,
    )
