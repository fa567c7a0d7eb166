"""Scenario documents: geometry of tracks, smoothness, surfaces, grids, validation."""

from __future__ import annotations

import copy
import itertools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from engine.scenario import (
    Scenario,
    ScenarioError,
    builtin_scenario_names,
    list_scenarios,
    load_scenario,
    parse_scenario,
    resample_polyline,
    track_centreline,
)
from engine.scenario_parse import TrackSpec, validate_document

BUILTINS = [
    "carpet_room",
    "cross_slope_2pct",
    "flat_corridor",
    "mixed_course",
    "ramp_1in12",
    "spin_on_spot",
]


def track(*segments: dict[str, Any], **extra: Any) -> dict[str, Any]:
    return {"terrain": {"kind": "track", "width_m": 2.0, "segments": list(segments)}, **extra}


def along(sc: Scenario, x: float, y: float, heading_rad: float) -> tuple[float, float]:
    """(grade, cross-slope) [1] at (x, y) for a chair heading heading_rad."""
    gx, gy, _, _ = sc.terrain.sample(x, y)
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return gx * c + gy * s, -gx * s + gy * c


# -- geometry -----------------------------------------------------------------------------


def test_ramp_1in12_grades_and_sign() -> None:
    sc = load_scenario("ramp_1in12")  # 3 flat, 6 up, 3 landing, 6 down, 3 flat along +x
    assert along(sc, 6.0, 0.0, 0.0)[0] == pytest.approx(1 / 12, abs=1e-3)  # going up: +
    assert along(sc, 15.0, 0.0, 0.0)[0] == pytest.approx(-1 / 12, abs=1e-3)
    assert along(sc, 15.0, 0.0, math.pi)[0] == pytest.approx(1 / 12, abs=1e-3)  # reversed
    for x in (0.5, 10.5, 20.5):
        gx, gy, _, _ = sc.terrain.sample(x, 0.0)
        assert abs(gx) < 1e-6 and abs(gy) < 1e-6
    assert sc.terrain.height_m(10.5, 0.0) == pytest.approx(0.5, abs=1e-3)  # 6 m × 1/12
    assert sc.max_grade_pct == pytest.approx(100 / 12, abs=0.05)
    assert sc.default_rider == "descent_braking"


def test_cross_slope_left_side_higher() -> None:
    sc = load_scenario("cross_slope_2pct")  # travelling along +x, so left is +y
    gx, gy, crr, _ = sc.terrain.sample(12.5, 0.0)
    assert gy == pytest.approx(0.02, abs=1e-4)
    assert abs(gx) < 1e-6
    assert crr == pytest.approx(0.015)
    assert sc.terrain.height_m(12.5, 0.5) - sc.terrain.height_m(12.5, -0.5) == pytest.approx(
        0.02, abs=1e-4
    )
    assert sc.max_cross_slope_pct == pytest.approx(2.0, abs=0.01)


def test_cross_slope_is_relative_to_travel_direction() -> None:
    # Heading north (+y): the left side is −x, so a 3 % cross-slope gives dz/dx = −0.03.
    doc = track({"length_m": 10.0, "cross_slope_pct": 3.0})
    doc["terrain"]["heading_deg"] = 90.0
    sc = parse_scenario(doc, "north")
    gx, gy, _, _ = sc.terrain.sample(0.0, 5.0)
    assert gx == pytest.approx(-0.03, abs=1e-4)
    assert abs(gy) < 1e-6


def test_arc_quarter_left_turn_end_pose() -> None:
    r = 4.0
    spec = validate_document(track({"length_m": math.pi * r / 2, "turn_deg": 90}))
    assert isinstance(spec.terrain, TrackSpec)
    line = track_centreline(spec.terrain)
    # From (0, 0) heading east, a left quarter circle of radius 4 ends at (4, 4) heading north.
    assert line.x_m[-1] == pytest.approx(4.0, abs=1e-9)
    assert line.y_m[-1] == pytest.approx(4.0, abs=1e-9)
    assert line.heading_rad[-1] == pytest.approx(math.pi / 2)
    assert np.hypot(line.x_m, line.y_m - r) == pytest.approx(np.full(line.x_m.size, r))


def test_right_turn_then_straight() -> None:
    sc = parse_scenario(track({"length_m": math.pi, "turn_deg": -90}, {"length_m": 3.0}), "right")
    # Radius 2 right turn: ends at (2, −2) heading south, then 3 m south to (2, −5).
    assert sc.route_xy_m[-1] == pytest.approx((2.0, -5.0), abs=1e-9)
    assert sc.goals[0].name == "end"
    assert (sc.goals[0].x_m, sc.goals[0].y_m) == pytest.approx((2.0, -5.0), abs=1e-9)


def test_heights_continuous_at_segment_boundaries() -> None:
    spec = validate_document(
        track(
            {"length_m": 2.0, "grade_pct": 10},
            {"length_m": 3.0, "grade_pct": -4},
            {"length_m": 1.0, "turn_deg": 30, "grade_pct": 5},
        )
    )
    assert isinstance(spec.terrain, TrackSpec)
    line = track_centreline(spec.terrain)
    step = np.hypot(np.diff(line.x_m), np.diff(line.y_m))
    assert step.max() < 0.021
    assert np.abs(np.diff(line.z_m)).max() <= 0.10 * step.max() + 1e-12
    assert line.z_m[-1] == pytest.approx(0.2 - 0.12 + 0.05)


@pytest.mark.parametrize("name", BUILTINS)
def test_route_is_smooth_in_every_builtin(name: str) -> None:
    sc = load_scenario(name)
    pts = resample_polyline(sc.route_xy_m, 0.01)
    g = np.array([sc.terrain.sample(x, y) for x, y in pts.tolist()])
    assert np.all(np.isfinite(g))
    jumps = np.abs(np.diff(g[:, :2], axis=0))
    assert jumps.max() < 0.002  # per cm step
    assert np.abs(np.diff(g[:, 2])).max() < 0.001  # c_rr ramps, too


def test_route_dense_and_starts_along_first_segment() -> None:
    for name in BUILTINS:
        sc = load_scenario(name)
        steps = [math.dist(a, b) for a, b in itertools.pairwise(sc.route_xy_m)]
        assert max(steps) <= 0.5 and min(steps) > 0.0
        assert (sc.start_x_m, sc.start_y_m) == sc.route_xy_m[0]
    assert load_scenario("mixed_course").length_m == pytest.approx(60.137, abs=0.01)
    assert load_scenario("flat_corridor").length_m == pytest.approx(30.0)


# -- surfaces -----------------------------------------------------------------------------


def test_surfaces_per_segment() -> None:
    sc = load_scenario("carpet_room")  # 4 m tile then carpet along +x
    assert sc.terrain.surface_at(2.0, 0.0) == "tile"
    assert sc.terrain.surface_at(10.0, 0.0) == "carpet"
    assert sc.terrain.sample(1.0, 0.0)[2:] == pytest.approx((0.010, 1.0))
    assert sc.terrain.sample(10.0, 0.0)[2:] == pytest.approx((0.030, 2.0))
    assert set(sc.surfaces) == {"tile", "carpet"}


def test_patches_polygon_and_circle_and_custom_surface() -> None:
    doc = track(
        {"length_m": 20.0},
        surfaces={"mat": {"rolling_resistance": 0.05, "turn_factor": 2.5}},
        patches=[
            {"surface": "carpet", "polygon": [[4, -1], [8, -1], [8, 1], [4, 1]]},
            {"surface": "mat", "circle": {"x_m": 15.0, "y_m": 0.0, "radius_m": 1.0}},
        ],
    )
    sc = parse_scenario(doc, "patched")
    t = sc.terrain
    assert [t.surface_at(x, 0.0) for x in (2.0, 6.0, 10.0, 15.0, 15.8, 17.0)] == [
        "tile",
        "carpet",
        "tile",
        "mat",
        "mat",
        "tile",
    ]
    assert t.surface_at(6.0, 1.5) == "tile"  # outside the polygon
    assert t.sample(15.0, 0.0)[2:] == pytest.approx((0.05, 2.5), abs=1e-3)
    assert sc.surfaces["mat"].turn_factor == 2.5


def test_builtin_surface_override() -> None:
    doc = track({"length_m": 10.0}, surfaces={"tile": {"rolling_resistance": 0.02}})
    assert parse_scenario(doc, "t").terrain.sample(5.0, 0.0)[2] == pytest.approx(0.02)


# -- grid kind ----------------------------------------------------------------------------


def grid_doc() -> dict[str, Any]:
    # z = 0.05·x on a 0.5 m grid, 5 nodes along x (0..2 m) and 3 along y (0..1 m).
    heights = [[0.05 * 0.5 * i] * 3 for i in range(5)]
    return {
        "title": "Grid",
        "terrain": {
            "kind": "grid",
            "origin_m": [10.0, 20.0],
            "spacing_m": 0.5,
            "heights_m": heights,
            "surface": "grass",
        },
        "route": [[10.0, 20.5], [12.0, 20.5]],
    }


def test_grid_kind_loads() -> None:
    sc = parse_scenario(grid_doc(), "g")
    assert sc.terrain.bounds == pytest.approx((10.0, 12.0, 20.0, 21.0))
    gx, gy, crr, turn = sc.terrain.sample(11.0, 20.5)
    # 1 m (4 sigma) from the grid's edge, beyond which the ground is flat: 0.05 ± 1e-4.
    assert gx == pytest.approx(0.05, abs=1e-4)
    assert abs(gy) < 1e-9
    assert (crr, turn) == pytest.approx((0.06, 3.0))
    assert sc.route_xy_m[0] == (10.0, 20.5) and sc.route_xy_m[-1] == (12.0, 20.5)
    assert max(math.dist(a, b) for a, b in itertools.pairwise(sc.route_xy_m)) <= 0.5
    assert sc.start_heading_rad == pytest.approx(0.0)
    assert sc.title == "Grid" and sc.default_rider == "steady"
    assert sc.source["terrain"]["kind"] == "grid"


def test_explicit_start_and_goals() -> None:
    doc = grid_doc()
    doc["start"] = {"x_m": 11.0, "y_m": 20.2, "heading_deg": 90}
    doc["goals"] = [{"name": "far", "x_m": 12.0, "y_m": 21.0, "radius_m": 0.5}]
    sc = parse_scenario(doc, "g")
    assert (sc.start_x_m, sc.start_y_m, sc.start_heading_rad) == pytest.approx(
        (11.0, 20.2, math.pi / 2)
    )
    assert sc.goals[0].name == "far" and sc.goals[0].radius_m == 0.5


# -- validation ---------------------------------------------------------------------------


def _set(doc: dict[str, Any], path: list[Any], value: Any) -> dict[str, Any]:
    d = copy.deepcopy(doc)
    target = d
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return d


_TRACK = track({"length_m": 5}, {"length_m": 5}, {"length_m": 5})
_BAD: list[tuple[dict[str, Any], str]] = [
    (
        _set(_TRACK, ["terrain", "segments", 2, "grade_pct"], 40),
        "terrain.segments[2].grade_pct = 40 is out of range: allowed -25 to 25 %",
    ),
    (
        _set(_TRACK, ["terrain", "segments", 1, "cross_slope_pct"], -16),
        "terrain.segments[1].cross_slope_pct = -16 is out of range: allowed -15 to 15 %",
    ),
    (
        _set(_TRACK, ["terrain", "segments", 0, "length_m"], 0),
        "terrain.segments[0].length_m = 0 is out of range: allowed above 0 to 500 m",
    ),
    (
        _set(_TRACK, ["terrain", "segments", 0, "length_m"], "5"),
        "terrain.segments[0].length_m must be a number",
    ),
    (
        _set(_TRACK, ["terrain", "segments", 0, "length_m"], True),
        "terrain.segments[0].length_m must be a number",
    ),
    (
        _set(_TRACK, ["terrain", "segments", 0, "length_m"], math.inf),
        "terrain.segments[0].length_m must be finite",
    ),
    (
        _set(_TRACK, ["terrain", "segments", 0, "surface"], "lava"),
        "terrain.segments[0].surface = 'lava' is not a known surface",
    ),
    (
        _set(_TRACK, ["terrain", "segments", 0, "slope"], 1),
        "terrain.segments[0].slope is not a known field",
    ),
    (
        _set(_TRACK, ["terrain", "segments", 0, "turn_deg"], 360),
        "terrain.segments[0].turn_deg = 360 over length_m = 5 is a 0.80 m radius: allowed at least",
    ),
    (
        _set(_TRACK, ["terrain", "width_m"], 0.5),
        "terrain.width_m = 0.5 is out of range: allowed 0.8 to 20 m",
    ),
    (
        _set(_TRACK, ["terrain", "resolution_m"], 0.01),
        "terrain.resolution_m = 0.01 is out of range: allowed 0.02 to 2 m",
    ),
    (_set(_TRACK, ["terrain", "segments"], []), "terrain.segments has 0 items: allowed 1 to 200"),
    (_set(_TRACK, ["terrain", "kind"], "mesh"), "terrain.kind = 'mesh' is not known"),
    (_set(_TRACK, ["terrian"], {}), "terrian is not a known field"),
    (_set(_TRACK, ["route"], [[0, 0], [1, 0]]), "route is not allowed with a track terrain"),
    (
        _set(_TRACK, ["surfaces"], {"mat": {"rolling_resistance": 0.6}}),
        "surfaces.mat.rolling_resistance = 0.6 is out of range: allowed 0 to 0.5",
    ),
    (
        _set(_TRACK, ["patches"], [{"surface": "carpet", "polygon": [[0, 0], [1, 1]]}]),
        "patches[0].polygon has 2 items: allowed 3 to 1000",
    ),
    (
        _set(_TRACK, ["patches"], [{"surface": "carpet"}]),
        "patches[0] needs exactly one of polygon or circle",
    ),
    (
        _set(
            _TRACK,
            ["patches"],
            [{"surface": "carpet", "circle": {"x_m": 0, "y_m": 0, "radius_m": -1}}],
        ),
        "patches[0].circle.radius_m = -1 is out of range",
    ),
    (
        _set(_TRACK, ["goals"], [{"x_m": 0, "y_m": 0, "radius_m": 0.0}]),
        "goals[0].radius_m = 0 is out of range",
    ),
    (_set(_TRACK, ["start"], {"x_m": 0}), "start.y_m is required"),
    (
        _set(_TRACK, ["default_rider"], "Fast Rider!"),
        "default_rider = 'Fast Rider!' is not a valid name",
    ),
    (_set(_TRACK, ["format_version"], 2), "format_version = 2 is not supported"),
    (
        _set(grid_doc(), ["terrain", "heights_m", 3], [0.0, 0.0]),
        "terrain.heights_m[3] has 2 values but row 0 has 3: the grid must be rectangular",
    ),
    (
        _set(grid_doc(), ["terrain", "heights_m"], [[0.0, 0.0]]),
        "terrain.heights_m has 1 items: allowed 2 to 1000",
    ),
    (
        _set(grid_doc(), ["terrain", "heights_m", 1, 1], None),
        "terrain.heights_m[1][1] must be a number",
    ),
    (
        _set(grid_doc(), ["terrain", "spacing_m"], 3),
        "terrain.spacing_m = 3 is out of range: allowed 0.02 to 2 m",
    ),
    (_set(grid_doc(), ["route"], [[0, 0]]), "route has 1 items: allowed 2 to 10000"),
    (_set(grid_doc(), ["route", 1], [0, "x"]), "route[1][1] must be a number"),
    (
        _set(grid_doc(), ["terrain", "surface"], "ice"),
        "terrain.surface = 'ice' is not a known surface",
    ),
]


@pytest.mark.parametrize(("doc", "message"), _BAD, ids=[m.split(" ")[0] for _, m in _BAD])
def test_validation_names_the_field(doc: dict[str, Any], message: str) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(doc, "bad")
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_top_level_must_be_object() -> None:
    with pytest.raises(ScenarioError, match="must be an object"):
        parse_scenario([1, 2], "bad")


def test_raster_too_large_is_refused() -> None:
    doc = track({"length_m": 500.0})
    doc["terrain"]["resolution_m"] = 0.02
    with pytest.raises(ScenarioError, match=r"raise terrain\.resolution_m"):
        parse_scenario(doc, "huge")


def test_json_syntax_error_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.json"
    path.write_text('{\n  "terrain": {"kind": "track",,}\n}\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path))
    msg = str(info.value)
    assert "line 2, column 31" in msg and "\n" not in msg


def test_file_errors_carry_the_path(tmp_path: Path) -> None:
    path = tmp_path / "steep.json"
    path.write_text(json.dumps(track({"length_m": 5, "grade_pct": 30})))
    with pytest.raises(ScenarioError, match=r"steep\.json: terrain\.segments\[0\]\.grade_pct = 30"):
        load_scenario(str(path))
    with pytest.raises(ScenarioError, match="unknown scenario 'nope'"):
        load_scenario("nope")
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(str(tmp_path / "missing.json"))


def test_load_from_file_uses_stem_as_name(tmp_path: Path) -> None:
    path = tmp_path / "my_hall.json"
    path.write_text(json.dumps(track({"length_m": 5})))
    sc = load_scenario(str(path))
    assert sc.name == "my_hall" and sc.title == "my_hall"


# -- library ------------------------------------------------------------------------------


def test_builtin_names_and_cache() -> None:
    assert builtin_scenario_names() == BUILTINS
    assert load_scenario("flat_corridor") is load_scenario("flat_corridor")


@pytest.mark.parametrize("name", BUILTINS)
def test_every_builtin_loads_within_limits(name: str) -> None:
    sc = load_scenario(name)
    nx, ny = sc.terrain.shape
    assert nx * ny < 300_000
    assert sc.max_grade_pct <= 25.0 and sc.max_cross_slope_pct <= 15.0
    assert sc.title and sc.description
    json.dumps(sc.source)  # echoable


def test_list_scenarios_rows() -> None:
    rows = {r["name"]: r for r in list_scenarios()}
    assert set(rows) == set(BUILTINS)
    assert rows["ramp_1in12"]["length_m"] == pytest.approx(21.0)
    assert rows["ramp_1in12"]["max_grade_pct"] == pytest.approx(8.333, abs=0.01)
    assert rows["cross_slope_2pct"]["max_cross_slope_pct"] == pytest.approx(2.0, abs=0.01)
    assert rows["spin_on_spot"]["default_rider"] == "spin"
    assert rows["mixed_course"]["surfaces"] == ["tile", "pavement", "carpet"]
    assert set(rows["flat_corridor"]) == {
        "name",
        "title",
        "description",
        "length_m",
        "max_grade_pct",
        "max_cross_slope_pct",
        "surfaces",
        "default_rider",
    }


def test_docs_example_loads() -> None:
    text = (Path(__file__).parents[2] / "docs" / "scenario-format.md").read_text()
    example = text.split("```json\n", 1)[1].split("```", 1)[0]
    sc = parse_scenario(json.loads(example), "doc_example")
    assert sc.terrain.surface_at(2.0, 0.0) == "carpet"
    assert sc.terrain.surface_at(8.0, 9.0) == "grass"
    assert sc.surfaces["rubber_mat"].rolling_resistance == 0.02
    assert sc.max_grade_pct == pytest.approx(5.0, abs=0.01)
