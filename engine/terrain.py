"""The ground under the virtual chair: a regular height grid with per-cell surfaces.

:class:`Terrain` owns a rasterised, smoothed height field and, per grid node, the
gradient (dz/dx, dz/dy), the rolling-resistance coefficient and the turn factor of the
surface there. It is built once at load time with numpy/scipy (:func:`build_terrain`) and
queried every tick of the 1 kHz loop through :meth:`Terrain.sample`, which is pure Python
over per-node tuples (no numpy scalar indexing, about 1 µs per call) and real-time safe:
no allocation beyond the returned tuple, no I/O, no exceptions for any float input.

Smoothness: the raw height raster (planar segments meet with kinks, surfaces meet with
steps) is smoothed with a Gaussian of ``sigma = transition_m / 2`` *before* the gradients
are taken with :func:`numpy.gradient`, so bilinear interpolation of the gradient grids
gives a slope and cross-slope that vary continuously — no jolt at a segment boundary.
Rolling resistance and turn factor are smoothed with the same Gaussian, so a change of
floor is felt as a ramp in resistance over about ``transition_m`` rather than as a force
step; the surface *name* (:meth:`Terrain.surface_at`) stays the unsmoothed nearest cell.

Outside the grid every query clamps to the edge: the terrain is flat-extended with the
edge values.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.ndimage import gaussian_filter

FloatGrid = npt.NDArray[np.float64]
IndexGrid = npt.NDArray[np.int32]

DEFAULT_RESOLUTION_M = 0.1
DEFAULT_TRANSITION_M = 0.5


def _read_only(a: npt.NDArray[Any]) -> npt.NDArray[Any]:
    """A read-only view (a plain signature: mypyc does not compile value-restricted
    TypeVars the way mypy checks them)."""
    view = a.view()
    view.flags.writeable = False
    return view


class Terrain:
    """A regular height grid with gradients, rolling resistance and turn factor per node.

    Parameters
    ----------
    origin_x_m, origin_y_m : float
        World position [m] of node (0, 0).
    spacing_m : float
        Grid spacing [m], the same along x and y.
    heights_m : ndarray, shape (nx, ny)
        Heights [m], indexed ``[i along x, j along y]``; node (i, j) is at
        ``(origin_x_m + i·spacing_m, origin_y_m + j·spacing_m)``. Used as given (smooth it
        first, or use :func:`build_terrain`).
    rolling_resistance, turn_factor : ndarray, shape (nx, ny)
        Rolling-resistance coefficient c_rr [1] and turn factor [1] per node.
    surface_index : ndarray of int, shape (nx, ny)
        Index into ``surface_names`` per node.
    surface_names : tuple of str
        The surfaces the index refers to.
    """

    def __init__(
        self,
        origin_x_m: float,
        origin_y_m: float,
        spacing_m: float,
        heights_m: FloatGrid,
        rolling_resistance: FloatGrid,
        turn_factor: FloatGrid,
        surface_index: IndexGrid,
        surface_names: tuple[str, ...],
    ) -> None:
        heights = np.array(heights_m, dtype=np.float64)
        if heights.ndim != 2 or heights.shape[0] < 2 or heights.shape[1] < 2:
            raise ValueError(
                f"heights_m must have shape (nx, ny) with nx, ny ≥ 2, got {heights.shape}"
            )
        if not spacing_m > 0.0:
            raise ValueError(f"spacing_m must be positive, got {spacing_m!r}")
        crr = np.array(rolling_resistance, dtype=np.float64)
        turn = np.array(turn_factor, dtype=np.float64)
        index = np.array(surface_index, dtype=np.int32)
        for label, grid in (
            ("rolling_resistance", crr),
            ("turn_factor", turn),
            ("surface_index", index),
        ):
            if grid.shape != heights.shape:
                raise ValueError(f"{label} has shape {grid.shape}, heights_m has {heights.shape}")
        for label, grid in (
            ("heights_m", heights),
            ("rolling_resistance", crr),
            ("turn_factor", turn),
        ):
            if not np.all(np.isfinite(grid)):
                raise ValueError(f"{label} contains non-finite values")
        if index.size and (index.min() < 0 or index.max() >= len(surface_names)):
            raise ValueError("surface_index refers outside surface_names")

        nx, ny = int(heights.shape[0]), int(heights.shape[1])
        self.origin_x_m = float(origin_x_m)
        self.origin_y_m = float(origin_y_m)
        self.spacing_m = float(spacing_m)
        self.surface_names = tuple(surface_names)
        self._heights = heights
        self._surface_index = index
        grad_x, grad_y = np.gradient(heights, self.spacing_m, self.spacing_m)
        self._grad_x: FloatGrid = np.asarray(grad_x, dtype=np.float64)
        self._grad_y: FloatGrid = np.asarray(grad_y, dtype=np.float64)

        # Hot-path state: plain Python floats and one tuple per node, so that sample()
        # never touches numpy (a numpy scalar index costs ~100 ns; ~16 are needed).
        self._inv_h = 1.0 / self.spacing_m
        self._nx = nx
        self._ny = ny
        self._u_max = float(nx - 1)
        self._v_max = float(ny - 1)
        self._i_max = nx - 2
        self._j_max = ny - 2
        stacked = np.stack([grad_x, grad_y, crr, turn], axis=-1).reshape(-1, 4)
        self._nodes: list[tuple[float, float, float, float]] = [
            (a, b, c, d) for a, b, c, d in stacked.tolist()
        ]
        self._heights_flat: list[float] = heights.reshape(-1).tolist()
        self._index_flat: list[int] = index.reshape(-1).tolist()

    # -- hot path -------------------------------------------------------------------------

    def sample(self, x_m: float, y_m: float) -> tuple[float, float, float, float]:
        """(dz/dx [1], dz/dy [1], rolling resistance [1], turn factor [1]) at (x, y) [m].

        Bilinear interpolation of the per-node grids; outside the grid the edge values
        (NaN input maps to the grid's low corner, so the result is always finite).
        Real-time safe, about 1 µs.
        """
        u = (x_m - self.origin_x_m) * self._inv_h
        v = (y_m - self.origin_y_m) * self._inv_h
        if u > self._u_max:
            u = self._u_max
        elif not u >= 0.0:
            u = 0.0
        if v > self._v_max:
            v = self._v_max
        elif not v >= 0.0:
            v = 0.0
        i = int(u)
        if i > self._i_max:
            i = self._i_max
        j = int(v)
        if j > self._j_max:
            j = self._j_max
        fu = u - i
        fv = v - j
        w11 = fu * fv
        w10 = fu - w11
        w01 = fv - w11
        w00 = 1.0 - fu - w01
        nodes = self._nodes
        k = i * self._ny + j
        a0, a1, a2, a3 = nodes[k]
        b0, b1, b2, b3 = nodes[k + 1]
        k += self._ny
        c0, c1, c2, c3 = nodes[k]
        d0, d1, d2, d3 = nodes[k + 1]
        return (
            w00 * a0 + w01 * b0 + w10 * c0 + w11 * d0,
            w00 * a1 + w01 * b1 + w10 * c1 + w11 * d1,
            w00 * a2 + w01 * b2 + w10 * c2 + w11 * d2,
            w00 * a3 + w01 * b3 + w10 * c3 + w11 * d3,
        )

    # -- other queries ----------------------------------------------------------------------

    def _cell_uv(self, x_m: float, y_m: float) -> tuple[float, float]:
        u = (x_m - self.origin_x_m) * self._inv_h
        v = (y_m - self.origin_y_m) * self._inv_h
        u = self._u_max if u > self._u_max else (u if u >= 0.0 else 0.0)
        v = self._v_max if v > self._v_max else (v if v >= 0.0 else 0.0)
        return u, v

    def height_m(self, x_m: float, y_m: float) -> float:
        """Height [m] at (x, y) [m], bilinear; edge height outside the grid."""
        u, v = self._cell_uv(x_m, y_m)
        i = min(int(u), self._i_max)
        j = min(int(v), self._j_max)
        fu, fv = u - i, v - j
        h, ny = self._heights_flat, self._ny
        k = i * ny + j
        return (1.0 - fu) * ((1.0 - fv) * h[k] + fv * h[k + 1]) + fu * (
            (1.0 - fv) * h[k + ny] + fv * h[k + ny + 1]
        )

    def surface_at(self, x_m: float, y_m: float) -> str:
        """Name of the surface of the nearest grid node to (x, y) [m]."""
        u, v = self._cell_uv(x_m, y_m)
        k = int(u + 0.5) * self._ny + int(v + 0.5)
        return self.surface_names[self._index_flat[k]]

    def surface_indices(self, x_m: FloatGrid, y_m: FloatGrid) -> IndexGrid:
        """Vectorised :meth:`surface_at`: the index into :attr:`surface_names` of the
        nearest node to each point [m] (outside the grid: the edge node; NaN: node 0)."""
        u = np.nan_to_num((np.asarray(x_m, dtype=np.float64) - self.origin_x_m) * self._inv_h)
        v = np.nan_to_num((np.asarray(y_m, dtype=np.float64) - self.origin_y_m) * self._inv_h)
        i = np.clip(np.floor(u + 0.5), 0, self._nx - 1).astype(np.intp)
        j = np.clip(np.floor(v + 0.5), 0, self._ny - 1).astype(np.intp)
        return self._surface_index[i, j]

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) [m] of the grid nodes."""
        return (
            self.origin_x_m,
            self.origin_x_m + (self._nx - 1) * self.spacing_m,
            self.origin_y_m,
            self.origin_y_m + (self._ny - 1) * self.spacing_m,
        )

    @property
    def shape(self) -> tuple[int, int]:
        """(nx, ny): nodes along x and along y."""
        return (self._nx, self._ny)

    @property
    def heights_m(self) -> FloatGrid:
        """Read-only (nx, ny) view of the smoothed heights [m]."""
        return _read_only(self._heights)

    @property
    def surface_index(self) -> IndexGrid:
        """Read-only (nx, ny) view of the per-node index into :attr:`surface_names`."""
        return _read_only(self._surface_index)

    @property
    def gradients(self) -> tuple[FloatGrid, FloatGrid]:
        """Read-only (nx, ny) views of dz/dx and dz/dy [1]."""
        return (_read_only(self._grad_x), _read_only(self._grad_y))

    def node_xy_m(self) -> tuple[FloatGrid, FloatGrid]:
        """World x and y [m] of every node, each of shape (nx, ny)."""
        xs = self.origin_x_m + self.spacing_m * np.arange(self._nx, dtype=np.float64)
        ys = self.origin_y_m + self.spacing_m * np.arange(self._ny, dtype=np.float64)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        return gx, gy


def smooth_grid(grid: FloatGrid, spacing_m: float, transition_m: float) -> FloatGrid:
    """Gaussian-smooth a grid with sigma = transition_m / 2; edges extend flat."""
    if transition_m <= 0.0:
        return np.array(grid, dtype=np.float64)
    sigma_cells = 0.5 * transition_m / spacing_m
    out: FloatGrid = gaussian_filter(
        np.asarray(grid, dtype=np.float64), sigma_cells, mode="nearest"
    )
    return out


def build_terrain(
    origin_x_m: float,
    origin_y_m: float,
    spacing_m: float,
    raw_heights_m: FloatGrid,
    surface_index: IndexGrid,
    surface_names: tuple[str, ...],
    rolling_resistance_by_surface: tuple[float, ...],
    turn_factor_by_surface: tuple[float, ...],
    transition_m: float = DEFAULT_TRANSITION_M,
) -> Terrain:
    """Smooth a raw raster (heights and per-surface c_rr / turn factor) into a :class:`Terrain`."""
    index = np.asarray(surface_index, dtype=np.int32)
    crr_raw = np.asarray(rolling_resistance_by_surface, dtype=np.float64)[index]
    turn_raw = np.asarray(turn_factor_by_surface, dtype=np.float64)[index]
    return Terrain(
        origin_x_m,
        origin_y_m,
        spacing_m,
        smooth_grid(raw_heights_m, spacing_m, transition_m),
        smooth_grid(crr_raw, spacing_m, transition_m),
        smooth_grid(turn_raw, spacing_m, transition_m),
        index,
        surface_names,
    )


def points_in_polygon(
    x_m: FloatGrid, y_m: FloatGrid, polygon_xy_m: FloatGrid
) -> npt.NDArray[np.bool_]:
    """Even-odd point-in-polygon test, vectorised over points of any shape.

    ``polygon_xy_m`` has shape (n, 2), n ≥ 3; the polygon closes itself.
    """
    inside = np.zeros(np.shape(x_m), dtype=bool)
    poly = np.asarray(polygon_xy_m, dtype=np.float64)
    xj, yj = poly[-1]
    for xi, yi in poly:
        crosses = (yi > y_m) != (yj > y_m)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = xi + (y_m - yi) * (xj - xi) / (yj - yi)
        inside ^= crosses & (x_m < x_cross)
        xj, yj = xi, yi
    return inside
