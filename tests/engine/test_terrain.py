"""Terrain grid: bilinear sampling, clamping, smoothing, polygon membership."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from engine.terrain import Terrain, build_terrain, points_in_polygon, smooth_grid


def plane_terrain(gx: float, gy: float, nx: int = 21, ny: int = 11) -> Terrain:
    """z = gx·x + gy·y on a 0.1 m grid from (0, 0); c_rr = 0.01 + 0.001·x."""
    xs = 0.1 * np.arange(nx)
    ys = 0.1 * np.arange(ny)
    x, y = np.meshgrid(xs, ys, indexing="ij")
    return Terrain(
        0.0,
        0.0,
        0.1,
        gx * x + gy * y,
        0.01 + 0.001 * x,
        np.ones_like(x),
        (x > 1.0).astype(np.int32),
        ("tile", "carpet"),
    )


def test_plane_gradient_is_exact_everywhere() -> None:
    t = plane_terrain(0.05, -0.02)
    for x, y in [(0.0, 0.0), (0.37, 0.81), (2.0, 1.0), (1.234, 0.5)]:
        dzdx, dzdy, _, turn = t.sample(x, y)
        assert dzdx == pytest.approx(0.05, abs=1e-12)
        assert dzdy == pytest.approx(-0.02, abs=1e-12)
        assert turn == pytest.approx(1.0)


def test_bilinear_rolling_resistance_between_nodes() -> None:
    t = plane_terrain(0.0, 0.0)
    # c_rr = 0.01 + 0.001·x is linear, so bilinear interpolation reproduces it.
    assert t.sample(0.55, 0.3)[2] == pytest.approx(0.01055, abs=1e-12)


def test_height_bilinear_and_bounds() -> None:
    t = plane_terrain(0.1, 0.2)
    assert t.height_m(1.05, 0.55) == pytest.approx(0.1 * 1.05 + 0.2 * 0.55)
    assert t.bounds == pytest.approx((0.0, 2.0, 0.0, 1.0))
    assert t.shape == (21, 11)


def test_outside_grid_clamps_to_edge() -> None:
    t = plane_terrain(0.1, 0.0)
    assert t.sample(-50.0, 0.5)[2] == pytest.approx(0.01)  # c_rr at x = 0
    assert t.sample(50.0, 0.5)[2] == pytest.approx(0.012)  # c_rr at x = 2 m
    assert t.height_m(50.0, -3.0) == pytest.approx(0.2)  # edge height, flat beyond


def test_surface_at_nearest_node() -> None:
    t = plane_terrain(0.0, 0.0)
    assert t.surface_at(0.5, 0.5) == "tile"
    assert t.surface_at(1.5, 0.5) == "carpet"
    assert t.surface_at(1.04, 0.5) == "tile"  # nearest node x = 1.0 is not > 1.0
    assert t.surface_at(1.06, 0.5) == "carpet"
    assert t.surface_at(99.0, -99.0) == "carpet"


def test_accessors_are_read_only() -> None:
    t = plane_terrain(0.0, 0.0)
    with pytest.raises(ValueError):
        t.heights_m[0, 0] = 1.0
    with pytest.raises(ValueError):
        t.surface_index[0, 0] = 1
    assert t.heights_m.shape == t.surface_index.shape == (21, 11)


def test_rejects_bad_grids() -> None:
    z = np.zeros((3, 3))
    idx = np.zeros((3, 3), dtype=np.int32)
    with pytest.raises(ValueError, match="shape"):
        Terrain(0, 0, 0.1, np.zeros((1, 3)), z[:1], z[:1], idx[:1], ("tile",))
    with pytest.raises(ValueError, match="surface_index"):
        Terrain(0, 0, 0.1, z, z, z, idx + 1, ("tile",))
    with pytest.raises(ValueError, match="non-finite"):
        Terrain(0, 0, 0.1, z + np.nan, z, z, idx, ("tile",))


def test_smoothing_turns_a_step_into_a_ramp_of_the_transition_width() -> None:
    step = np.zeros((101, 5))
    step[50:, :] = 1.0
    smooth = smooth_grid(step, 0.1, 0.5)  # sigma = 0.25 m = 2.5 cells
    assert smooth[:, 2] == pytest.approx(np.sort(smooth[:, 2]))  # still monotone
    assert smooth[49, 2] + smooth[50, 2] == pytest.approx(1.0)  # symmetric about the step
    assert smooth[40, 2] < 1e-4  # 1 m = 4 sigma away: flat again


def test_build_terrain_smooths_resistance_between_surfaces() -> None:
    index = np.zeros((101, 5), dtype=np.int32)
    index[50:, :] = 1
    t = build_terrain(
        0.0,
        0.0,
        0.1,
        np.zeros((101, 5)),
        index,
        ("tile", "carpet"),
        (0.01, 0.03),
        (1.0, 2.0),
        transition_m=0.5,
    )
    assert t.sample(0.0, 0.2)[2] == pytest.approx(0.01)
    assert t.sample(10.0, 0.2)[2] == pytest.approx(0.03)
    assert t.sample(4.95, 0.2)[2] == pytest.approx(0.02, abs=1e-9)  # midway at the edge
    assert t.sample(4.95, 0.2)[3] == pytest.approx(1.5, abs=1e-7)


def test_points_in_polygon_even_odd() -> None:
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    x = np.array([1.0, 3.0, -0.1, 1.9, 1.0])
    y = np.array([1.0, 1.0, 1.0, 1.9, 2.1])
    assert points_in_polygon(x, y, square).tolist() == [True, False, False, True, False]
    # An L-shape: (1.5, 1.5) is in the notch, outside.
    ell = np.array([[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], dtype=float)
    got = points_in_polygon(np.array([0.5, 1.5, 1.5]), np.array([1.5, 0.5, 1.5]), ell)
    assert got.tolist() == [True, True, False]


_ANY = st.floats(allow_nan=False, allow_infinity=True, width=64)


@given(_ANY, _ANY)
def test_sample_is_finite_everywhere(x: float, y: float) -> None:
    t = plane_terrain(0.08, -0.03)
    out = t.sample(x, y)
    assert all(math.isfinite(v) for v in out)
    assert math.isfinite(t.height_m(x, y))
    assert t.surface_at(x, y) in ("tile", "carpet")


def test_sample_nan_maps_to_corner() -> None:
    t = plane_terrain(0.0, 0.0)
    assert t.sample(math.nan, math.nan)[2] == pytest.approx(0.01)
