"""The report's figures, drawn with matplotlib into RGB images for :mod:`app.reports.pdf`.

Each figure is one :class:`matplotlib.figure.Figure` on its own Agg canvas (no pyplot: no
global figure registry to leak into a long-running server) and is returned as a
:class:`PIL.Image.Image` of the canvas' pixels, so the PDF takes the raster as it is
instead of encoding it to PNG and decoding it again. Sizes are in inches at ``DPI`` dots
per inch; the PDF draws them at the same physical size. Figures are made one at a time
(matplotlib is not thread-safe).
"""

from __future__ import annotations

import datetime as dt
import functools
import io
import math
import threading
from collections.abc import Callable, Sequence
from typing import ParamSpec

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.colors import ListedColormap
from matplotlib.dates import AutoDateLocator, ConciseDateFormatter
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Patch
from numpy.typing import NDArray
from PIL import Image

from app.reports.context import PlotSeries
from app.reports.trends import TrendPoint
from engine.scenario import Scenario

# Nothing here uses pyplot; the backend is set anyway so that a pyplot call in the same
# process (a notebook importing this module) cannot pick an interactive one on a server.
matplotlib.use("Agg")

F64 = NDArray[np.float64]
DPI = 150
LEFT, RIGHT, CENTRE = "#1f77b4", "#d95f02", "#222222"
SURFACE_COLOURS = {
    "tile": "#eceff1",
    "pavement": "#d7d2c8",
    "asphalt": "#c9c9c9",
    "concrete": "#dedede",
    "carpet": "#e7d9ee",
    "grass": "#d6ecc9",
    "gravel": "#efe2c6",
    "wood": "#f1e0c8",
}
SPARE_COLOURS = ("#dbe9f6", "#fbe3d6", "#e2f0d9", "#fff2cc", "#ead1dc", "#d0e0e3")
MAX_TERRAIN_NODES = 250_000
"""The terrain grid is strided down to about this many nodes for the map (a 2 M-node
raster would cost more to draw than the rest of the report)."""


_LOCK = threading.Lock()
_P = ParamSpec("_P")


def _one_at_a_time(draw: Callable[_P, Image.Image]) -> Callable[_P, Image.Image]:
    """Matplotlib is not thread-safe (its font cache and text layout are shared) and the web
    app may render two reports at once on its thread pool: one figure is made at a time."""

    @functools.wraps(draw)
    def locked(*args: _P.args, **kwargs: _P.kwargs) -> Image.Image:
        with _LOCK:
            return draw(*args, **kwargs)

    return locked


def _image(fig: Figure) -> Image.Image:
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="rgba", dpi=DPI)  # the canvas' raw pixels, no PNG round trip
    width, height = fig.canvas.get_width_height(physical=True)
    return Image.frombytes("RGBA", (width, height), buf.getvalue()).convert("RGB")


def _with_gaps(t: F64, *ys: F64) -> tuple[F64, ...]:
    """NaN inserted after every gap in ``t`` (a pause, lost telemetry) so that a line is not
    drawn across it. A gap is a step over five mean steps and at least 0.5 s: the decimated
    series keeps two samples per bucket, so its steps vary up to about four mean steps."""
    if len(t) < 2:
        return (t, *ys)
    limit = max(0.5, 5.0 * float(t[-1] - t[0]) / len(t))
    at = np.flatnonzero(np.diff(t) > limit) + 1
    if len(at) == 0:
        return (t, *ys)
    return tuple(np.insert(np.asarray(a, dtype=np.float64), at, np.nan) for a in (t, *ys))


def _without_jumps(x: F64, y: F64, t: F64, v: F64) -> tuple[F64, F64, F64]:
    """NaN between two samples farther apart than the chair could go (a reset of the
    virtual chair's pose, a repeated recording): a jump is not a path."""
    if len(x) < 2:
        return x, y, v
    step = np.hypot(np.diff(x), np.diff(y))
    reach = 0.5 + 3.0 * np.maximum(np.abs(v[1:]), 1.0) * np.nan_to_num(np.diff(t), nan=0.0)
    at = np.flatnonzero(step > reach) + 1
    if len(at) == 0:
        return x, y, v
    xs, ys, vs = (np.insert(a, at, np.nan) for a in (x, y, v))
    return xs, ys, vs


def _surface_palette(names: tuple[str, ...]) -> list[str]:
    spare = iter(SPARE_COLOURS * (1 + len(names) // len(SPARE_COLOURS)))
    return [SURFACE_COLOURS.get(n.lower()) or next(spare) for n in names]


def _draw_terrain(ax: Axes, scenario: Scenario) -> list[Patch]:
    terrain = scenario.terrain
    nx, ny = terrain.shape
    stride = max(1, math.ceil(math.sqrt(nx * ny / MAX_TERRAIN_NODES)))
    index = terrain.surface_index[::stride, ::stride]
    heights = terrain.heights_m[::stride, ::stride]
    step = terrain.spacing_m * stride
    x0, y0 = terrain.origin_x_m, terrain.origin_y_m
    x1, y1 = x0 + step * (index.shape[0] - 1), y0 + step * (index.shape[1] - 1)
    half = step / 2.0
    palette = _surface_palette(terrain.surface_names)
    ax.imshow(
        index.T,
        origin="lower",
        extent=(x0 - half, x1 + half, y0 - half, y1 + half),
        cmap=ListedColormap(palette),
        vmin=-0.5,
        vmax=len(palette) - 0.5,
        interpolation="nearest",
        zorder=0,
    )
    span = float(heights.max() - heights.min())
    if span > 0.02:  # height contours show the ramps; a flat floor gets none
        gx, gy = terrain.node_xy_m()
        ax.contour(
            gx[::stride, ::stride],
            gy[::stride, ::stride],
            heights,
            levels=8,
            colors="#7a7a7a",
            linewidths=0.4,
            alpha=0.7,
            zorder=1,
        )
    used = np.unique(index)
    return [
        Patch(facecolor=palette[i], edgecolor="#999999", label=terrain.surface_names[i])
        for i in used.tolist()
    ]


@_one_at_a_time
def route_map(
    series: PlotSeries,
    scenario: Scenario | None,
    goals: Sequence[tuple[str, float, float, float]],
    width_in: float = 7.0,
    max_height_in: float = 6.0,
) -> Image.Image:
    """The route seen from above: surfaces and height contours (when the scenario built),
    the route polyline, goals as circles of their radius and the trajectory coloured by
    the virtual chair's speed [m/s]. Equal aspect; the height follows the map's extent."""
    xs: list[F64] = [series.x_m]
    ys: list[F64] = [series.y_m]
    route = np.asarray(scenario.route_xy_m if scenario else (), dtype=np.float64).reshape(-1, 2)
    xs.append(route[:, 0])
    ys.append(route[:, 1])
    for _, gx, gy, r in goals:
        xs.append(np.array([gx - r, gx + r]))
        ys.append(np.array([gy - r, gy + r]))
    allx = np.concatenate(xs)
    ally = np.concatenate(ys)
    finite = np.isfinite(allx) & np.isfinite(ally)
    if finite.any():
        x0, x1 = float(allx[finite].min()), float(allx[finite].max())
        y0, y1 = float(ally[finite].min()), float(ally[finite].max())
    else:
        x0, x1, y0, y1 = 0.0, 1.0, 0.0, 1.0
    pad = 0.04 * max(x1 - x0, y1 - y0, 1.0)
    x0, x1, y0, y1 = x0 - pad, x1 + pad, y0 - pad, y1 + pad
    # Fixed margins [in] rather than constrained layout, which costs as much as drawing.
    left, bottom, top, bar = 0.6, 0.45, 0.15, 0.95
    ax_w = width_in - left - bar
    ax_h = min(max_height_in - bottom - top, max(1.5, ax_w * (y1 - y0) / (x1 - x0)))
    ax_w = min(ax_w, ax_h * (x1 - x0) / (y1 - y0))
    height_in = ax_h + bottom + top
    fig = Figure(figsize=(width_in, height_in), dpi=DPI)
    ax = fig.add_axes((left / width_in, bottom / height_in, ax_w / width_in, ax_h / height_in))
    cax = fig.add_axes(
        ((left + ax_w + 0.1) / width_in, bottom / height_in, 0.14 / width_in, ax_h / height_in)
    )
    handles: list[Patch] = []
    if scenario is not None:
        handles = _draw_terrain(ax, scenario)
    if len(route):
        ax.plot(route[:, 0], route[:, 1], "--", color="#555555", lw=0.9, zorder=2)
    for name, gx, gy, r in goals:
        ax.add_patch(Circle((gx, gy), r, fill=False, ec="#2e7d32", lw=1.2, zorder=3))
        ax.annotate(name, (gx, gy + r), ha="center", va="bottom", fontsize=7, color="#2e7d32")
    t, x, y, v = _with_gaps(series.t_s, series.x_m, series.y_m, series.speed_mps)
    x, y, v = _without_jumps(x, y, t, v)
    if len(x) >= 2:
        pts = np.column_stack((x, y))
        lines = LineCollection(
            list(np.stack((pts[:-1], pts[1:]), axis=1)), cmap="viridis", linewidths=1.4, zorder=4
        )
        lines.set_array(v[:-1])
        ax.add_collection(lines)
        fig.colorbar(lines, cax=cax, label="speed [m/s]")
        cax.tick_params(labelsize=7)
        ax.plot(x[0], y[0], marker="o", ms=5, color="black", zorder=5)  # the start
    else:
        cax.set_visible(False)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.tick_params(labelsize=7)
    if handles:
        ax.legend(handles=handles, loc="best", fontsize=7, framealpha=0.8, title_fontsize=7)
    return _image(fig)


@_one_at_a_time
def time_series(
    series: PlotSeries, power_threshold_w: float, width_in: float = 7.0, height_in: float = 8.0
) -> Image.Image:
    """Four panels over session time [s]: speeds (centre and each roller) [m/s], roller
    motor torques [N·m], rim power [W] with the push threshold, and terrain pitch [deg]."""
    fig = Figure(figsize=(width_in, height_in), dpi=DPI)
    axes = fig.subplots(4, 1, sharex=True)
    fig.subplots_adjust(
        left=0.7 / width_in,
        right=1.0 - 0.1 / width_in,
        bottom=0.45 / height_in,
        top=1.0 - 0.1 / height_in,
        hspace=0.12,
    )
    s = series
    t, v, vl, vr, ml, mr, pl, pr, pitch = _with_gaps(
        s.t_s,
        s.speed_mps,
        s.speed_left_mps,
        s.speed_right_mps,
        s.motor_left_nm,
        s.motor_right_nm,
        s.power_left_w,
        s.power_right_w,
        s.pitch_deg,
    )
    thin = {"lw": 0.6, "alpha": 0.85}
    axes[0].plot(t, vl, color=LEFT, label="left roller", **thin)
    axes[0].plot(t, vr, color=RIGHT, label="right roller", **thin)
    axes[0].plot(t, v, color=CENTRE, lw=0.8, label="centre (virtual)")
    axes[0].set_ylabel("speed [m/s]")
    axes[1].plot(t, ml, color=LEFT, label="left", **thin)
    axes[1].plot(t, mr, color=RIGHT, label="right", **thin)
    axes[1].set_ylabel("motor torque [N·m]")
    axes[2].plot(t, pl, color=LEFT, label="left", **thin)
    axes[2].plot(t, pr, color=RIGHT, label="right", **thin)
    axes[2].axhline(
        power_threshold_w,
        color="black",
        ls="--",
        lw=0.8,
        label=f"push threshold {power_threshold_w:g} W",
    )
    axes[2].set_ylabel("rim power [W]")
    axes[3].plot(t, pitch, color="#6a3d9a", lw=0.8, label="pitch")
    axes[3].axhline(0.0, color="#999999", lw=0.5)
    axes[3].set_ylabel("terrain pitch [deg]")
    axes[3].set_xlabel("session time [s]")
    for ax in axes:
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.tick_params(labelsize=7)
        ax.yaxis.label.set_fontsize(8)
        if ax is not axes[3]:
            ax.legend(loc="upper right", fontsize=6, ncols=3, framealpha=0.8)
    if len(s.t_s):
        axes[3].set_xlim(float(s.t_s[0]), float(s.t_s[-1]))
    return _image(fig)


TREND_PANELS: tuple[tuple[str, str], ...] = (
    ("push_frequency_per_min", "push frequency [1/min]"),
    ("mean_peak_force_n", "mean peak force [N]"),
    ("mean_speed_mps", "mean speed [m/s]"),
    ("symmetry_peak_force_pct", "peak-force symmetry [%]"),
    ("route_time_s", "route time [s]"),
)


@_one_at_a_time
def trend_panels(
    points: Sequence[TrendPoint], width_in: float = 10.5, height_in: float = 2.4
) -> Image.Image:
    """One small panel per trend figure (:data:`TREND_PANELS`) over session date."""
    fig = Figure(figsize=(width_in, height_in), dpi=DPI)
    axes = fig.subplots(1, len(TREND_PANELS))
    fig.subplots_adjust(
        left=0.45 / width_in,
        right=1.0 - 0.1 / width_in,
        bottom=0.5 / height_in,
        top=1.0 - 0.25 / height_in,
        wspace=0.3,
    )
    dates = [p.date for p in points]
    for ax, (name, label) in zip(axes, TREND_PANELS, strict=True):
        values = [getattr(p, name) for p in points]
        xy = [(d, v) for d, v in zip(dates, values, strict=True) if v is not None]
        xy = [(d, v) for d, v in xy if math.isfinite(v)]
        ax.set_title(label, fontsize=8)
        ax.tick_params(labelsize=6)
        ax.grid(True, lw=0.3, alpha=0.5)
        if name == "symmetry_peak_force_pct":
            ax.axhline(0.0, color="#999999", lw=0.6)
        if not xy:
            ax.text(
                0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes, fontsize=8
            )
            ax.set_yticks([])
            ax.set_xticks([])
            continue
        locator = AutoDateLocator(minticks=2, maxticks=4)  # type: ignore[no-untyped-call]
        ax.xaxis.set_major_locator(locator)
        ax.xaxis.set_major_formatter(ConciseDateFormatter(locator))  # type: ignore[no-untyped-call]
        ax.xaxis.get_offset_text().set_fontsize(6)
        ax.plot([d for d, _ in xy], [v for _, v in xy], "o-", ms=3, lw=1.0, color=LEFT)
        if len(xy) == 1:  # a single date has no extent of its own
            d = xy[0][0]
            ax.set_xlim(d - dt.timedelta(days=1), d + dt.timedelta(days=1))
    return _image(fig)
