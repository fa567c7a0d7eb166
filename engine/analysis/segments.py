"""The route cut into stretches of one slope class and one surface, with time and effort.

Each running sample is classed by the terrain under the chair: ``uphill`` or ``downhill``
when the grade along the heading is beyond ``±level_band_pct``, else ``cross-slope`` when
the slope across it is beyond that band, else ``level``; and by the surface name. Runs of
one class are the segments; a run shorter than ``min_segment_s`` (a smoothed boundary
between two stretches, a brief wobble of the heading) joins the segment before it (the
first such run, the one after), and each segment is then classed again by its own mean
grade and cross-slope and most common surface, so its label never contradicts its means.
Time counts running samples only, so a pause inside a stretch does not lengthen it.
Effort per side is the positive rim work ∫max(P, 0) dt [J].
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from engine.analysis.pushes import Push

F64 = npt.NDArray[np.float64]
Mask = npt.NDArray[np.bool_]
SLOPE_CLASSES = ("level", "uphill", "downhill", "cross-slope")


@dataclass(frozen=True)
class SegmentParams:
    """``level_band_pct`` [%]: a grade or cross-slope within ±band counts as level (1 %
    is half the usual 2 % pavement cross-slope); ``min_segment_s`` [s] of running time."""

    level_band_pct: float = 1.0
    min_segment_s: float = 2.0

    def __post_init__(self) -> None:
        for name in ("level_band_pct", "min_segment_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a finite number ≥ 0, got {v!r}")


@dataclass(frozen=True)
class RouteSegment:
    """One stretch of the route as driven; times session-relative [s]."""

    number: int
    slope: str
    surface: str
    mean_grade_pct: float
    mean_cross_slope_pct: float
    start_s: float
    end_s: float
    duration_s: float
    distance_m: float
    mean_speed_mps: float
    work_left_j: float
    work_right_j: float
    pushes_left: int
    pushes_right: int


@dataclass(frozen=True)
class SegmentClass:
    """All the segments of one slope class on one surface, summed: the time and effort the
    session spent on, say, uphill pavement. ``mean_grade_pct`` is weighted by time."""

    slope: str
    surface: str
    segments: int
    duration_s: float
    distance_m: float
    mean_speed_mps: float
    mean_grade_pct: float
    work_left_j: float
    work_right_j: float
    pushes_left: int
    pushes_right: int


def segment_classes(segments: tuple[RouteSegment, ...]) -> tuple[SegmentClass, ...]:
    """The segments grouped by (slope, surface), in order of first appearance."""
    groups: dict[tuple[str, str], list[RouteSegment]] = {}
    for g in segments:
        groups.setdefault((g.slope, g.surface), []).append(g)
    out: list[SegmentClass] = []
    for (slope, surface), members in groups.items():
        duration = sum(g.duration_s for g in members)
        distance = sum(g.distance_m for g in members)
        out.append(
            SegmentClass(
                slope=slope,
                surface=surface,
                segments=len(members),
                duration_s=duration,
                distance_m=distance,
                mean_speed_mps=distance / duration if duration > 0 else 0.0,
                mean_grade_pct=(
                    sum(g.mean_grade_pct * g.duration_s for g in members) / duration
                    if duration > 0
                    else 0.0
                ),
                work_left_j=sum(g.work_left_j for g in members),
                work_right_j=sum(g.work_right_j for g in members),
                pushes_left=sum(g.pushes_left for g in members),
                pushes_right=sum(g.pushes_right for g in members),
            )
        )
    return tuple(out)


@dataclass(frozen=True)
class SegmentInputs:
    """Per-sample inputs, all the same length: time [s], running mask, grade and cross-slope
    [%], surface index into ``surface_names``, distance travelled in the sample [m] and
    each side's filtered rim power [W]."""

    t_s: F64
    active: Mask
    grade_pct: F64
    cross_slope_pct: F64
    surface: npt.NDArray[np.int_]
    surface_names: tuple[str, ...]
    step_m: F64
    power_left_w: F64
    power_right_w: F64


def _slope_codes(grade_pct: F64, cross_pct: F64, band: float) -> npt.NDArray[np.int_]:
    """Index into :data:`SLOPE_CLASSES` per sample."""
    slope = np.zeros(len(grade_pct), dtype=np.int_)
    slope[np.abs(cross_pct) > band] = 3
    slope[grade_pct > band] = 1
    slope[grade_pct < -band] = 2
    return slope


def _classes(inp: SegmentInputs, band: float) -> npt.NDArray[np.int_]:
    slope = _slope_codes(inp.grade_pct, inp.cross_slope_pct, band)
    return slope * max(1, len(inp.surface_names)) + inp.surface


def _merged_runs(label: npt.NDArray[np.int_], min_samples: float) -> list[list[int]]:
    """[start, end, label] of runs, short ones joined to a neighbour, equal ones fused."""
    if len(label) == 0:
        return []
    edges = [0, *(np.flatnonzero(np.diff(label) != 0) + 1).tolist(), len(label)]
    out: list[list[int]] = []
    pending: int | None = None  # start of short runs before the first long one
    for a, b in itertools.pairwise(edges):
        if b - a < min_samples:
            if out:
                out[-1][1] = b
            elif pending is None:
                pending = a
            continue
        start = a if pending is None else pending
        pending = None
        if out and out[-1][2] == int(label[a]):
            out[-1][1] = b
        else:
            out.append([start, b, int(label[a])])
    if pending is not None:  # every run was short: one segment of the longest class
        counts = np.bincount(label)
        out.append([pending, len(label), int(np.argmax(counts))])
    return out


def _relabelled(
    runs: list[list[int]],
    inp: SegmentInputs,
    idx: npt.NDArray[np.intp],
    params: SegmentParams,
    n_surf: int,
) -> list[list[int]]:
    """Each merged run classed again by its own mean grade and cross-slope and its most
    common surface (a run that swallowed short ones is described by what it holds), and
    neighbours that now agree fused."""
    out: list[list[int]] = []
    for a, b, _ in runs:
        rows = idx[a:b]
        slope = _slope_codes(
            np.array([inp.grade_pct[rows].mean()]),
            np.array([inp.cross_slope_pct[rows].mean()]),
            params.level_band_pct,
        )[0]
        surface = int(np.argmax(np.bincount(inp.surface[rows], minlength=n_surf)))
        code = int(slope) * n_surf + surface
        if out and out[-1][2] == code:
            out[-1][1] = b
        else:
            out.append([a, b, code])
    if len(out) < len(runs):  # fused neighbours: their means changed, class them again
        return _relabelled(out, inp, idx, params, n_surf)
    return out


def _count_in(sorted_s: F64, lo: float, hi: float) -> int:
    """How many of the sorted times fall in ``[lo, hi)``."""
    return int(np.searchsorted(sorted_s, hi, "left") - np.searchsorted(sorted_s, lo, "left"))


def route_segments(
    inp: SegmentInputs, rate_hz: float, pushes: tuple[Push, ...], params: SegmentParams
) -> tuple[RouteSegment, ...]:
    """The running part of the session cut into segments (see the module docstring)."""
    idx = np.flatnonzero(inp.active)
    if len(idx) == 0:
        return ()
    dt = 1.0 / rate_hz
    label = _classes(inp, params.level_band_pct)[idx]
    n_surf = max(1, len(inp.surface_names))
    t = inp.t_s[idx]
    step = inp.step_m[idx]
    pos_l = np.maximum(inp.power_left_w[idx], 0.0)
    pos_r = np.maximum(inp.power_right_w[idx], 0.0)
    starts = {
        side: np.sort(np.array([p.start_s for p in pushes if p.side == side], dtype=np.float64))
        for side in ("left", "right")
    }
    out: list[RouteSegment] = []
    runs = _relabelled(
        _merged_runs(label, params.min_segment_s * rate_hz - 1e-9), inp, idx, params, n_surf
    )
    for k, (a, b, code) in enumerate(runs):
        start_s, last_s = float(t[a]), float(t[b - 1])
        end_s = last_s + dt
        duration = (b - a) * dt
        distance = float(step[a:b].sum())

        surface = inp.surface_names[code % n_surf] if inp.surface_names else "unknown"
        out.append(
            RouteSegment(
                number=k + 1,
                slope=SLOPE_CLASSES[code // n_surf],
                surface=surface,
                mean_grade_pct=float(inp.grade_pct[idx[a:b]].mean()),
                mean_cross_slope_pct=float(inp.cross_slope_pct[idx[a:b]].mean()),
                start_s=start_s,
                end_s=end_s,
                duration_s=duration,
                distance_m=distance,
                mean_speed_mps=distance / duration if duration > 0 else 0.0,
                work_left_j=float(pos_l[a:b].sum()) * dt,
                work_right_j=float(pos_r[a:b].sum()) * dt,
                pushes_left=_count_in(starts["left"], start_s, end_s),
                pushes_right=_count_in(starts["right"], start_s, end_s),
            )
        )
    return tuple(out)
