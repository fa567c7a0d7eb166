"""A session's figures from its telemetry: pushes per side, their summaries and symmetry,
distance and speed, route segments, and the rendering-fidelity estimate.

Only running samples count (``running``): homing, pauses and a fault's braking are not
propulsion. Speed is the virtual chair's centre speed, ``(v_L + v_R) / 2`` of the rendered
wheel speeds; distance is its magnitude integrated over running time (not the length of
the x, y path, which a reset of the pose would lengthen), the mean speed is distance over
running time, the peak speed the largest magnitude after low-passing at the push
parameters' speed cut-off.
The **fidelity estimate** is what the session itself can tell about the rendering: the RMS
of measured roller speed minus the virtual wheel speed it should follow, both sides pooled,
over the mean virtual wheel speed [%] (the issue-2 benchmark measures the same against a
ground truth; here there is none, so this is the loop's own tracking error).
**Symmetry** is the symmetry index ``SI = 100 · (L − R) / ((L + R) / 2)`` [%]: 0 is
symmetric, positive means the left side did more; ``None`` when both sides are zero.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields, is_dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from engine.analysis.filters import contiguous_runs, lowpass
from engine.analysis.pushes import Push, PushParams, RimSignals, find_pushes, rim_power
from engine.analysis.segments import (
    RouteSegment,
    SegmentClass,
    SegmentInputs,
    SegmentParams,
    route_segments,
    segment_classes,
)

F64 = npt.NDArray[np.float64]
ANALYSIS_VERSION = 1
"""Bumped whenever a figure's definition changes, so cached summaries are recomputed."""


@dataclass(frozen=True)
class SessionSignals:
    """Telemetry arrays of one session at ``rate_hz``, all the same length; times
    session-relative [s]; ``surface`` indexes ``surface_names`` (empty when unknown)."""

    rate_hz: float
    t_s: F64
    running: npt.NDArray[np.bool_]
    x_m: F64
    y_m: F64
    pitch_rad: F64
    roll_rad: F64
    speed_left_mps: F64
    speed_right_mps: F64
    target_left_mps: F64
    target_right_mps: F64
    force_left_n: F64
    force_right_n: F64
    surface: npt.NDArray[np.int_]
    surface_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0.0):
            raise ValueError(f"rate_hz must be positive, got {self.rate_hz!r}")
        n = len(self.t_s)
        for name, value in vars(self).items():
            if isinstance(value, np.ndarray) and len(value) != n:
                raise ValueError(f"{name} has {len(value)} samples, t_s has {n}")


@dataclass(frozen=True)
class SideSummary:
    """One side's pushes summarised (means over its pushes; ``None`` without pushes)."""

    push_count: int
    push_frequency_per_min: float
    mean_push_time_s: float | None
    mean_recovery_time_s: float | None
    mean_cycle_time_s: float | None
    mean_peak_force_n: float | None
    max_peak_force_n: float | None
    mean_force_n: float | None
    mean_peak_power_w: float | None
    mean_power_w: float | None
    work_j: float
    negative_work_j: float
    mean_smoothness: float | None


@dataclass(frozen=True)
class Symmetry:
    """Symmetry indices [%] of the two sides' figures (see the module docstring)."""

    push_count_pct: float | None
    peak_force_pct: float | None
    work_pct: float | None
    push_time_pct: float | None


@dataclass(frozen=True)
class SessionMetrics:
    """Everything computed from one session's telemetry."""

    analysis_version: int
    rate_hz: float
    recorded_s: float
    running_s: float
    distance_m: float
    mean_speed_mps: float
    peak_speed_mps: float
    fidelity_rms_pct: float | None
    left: SideSummary
    right: SideSummary
    symmetry: Symmetry
    segments: tuple[RouteSegment, ...]
    segment_classes: tuple[SegmentClass, ...]
    """The segments summed per slope class and surface (time and effort on each kind)."""
    pushes: tuple[Push, ...]
    push_params: PushParams = field(default_factory=PushParams)
    segment_params: SegmentParams = field(default_factory=SegmentParams)

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures without the per-push table (that is :attr:`pushes`; leaving it
        out of the conversion, not deleting it after, spares converting thousands)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "pushes":
                continue
            if f.name in ("segments", "segment_classes"):
                out[f.name] = [asdict(s) for s in value]
            elif is_dataclass(value) and not isinstance(value, type):
                out[f.name] = asdict(value)
            else:
                out[f.name] = value
        return out


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def _side_summary(
    pushes: list[Push],
    running_s: float,
    rim: RimSignals,
    active: npt.NDArray[np.bool_],
    dt: float,
) -> SideSummary:
    cycles = [p.cycle_time_s for p in pushes if p.cycle_time_s is not None]
    recoveries = [p.recovery_time_s for p in pushes if p.recovery_time_s is not None]
    power = np.where(active, rim.power_w, 0.0)
    return SideSummary(
        push_count=len(pushes),
        push_frequency_per_min=len(pushes) / running_s * 60.0 if running_s > 0 else 0.0,
        mean_push_time_s=_mean([p.push_time_s for p in pushes]),
        mean_recovery_time_s=_mean(recoveries),
        mean_cycle_time_s=_mean(cycles),
        mean_peak_force_n=_mean([p.peak_force_n for p in pushes]),
        max_peak_force_n=max((p.peak_force_n for p in pushes), default=None),
        mean_force_n=_mean([p.mean_force_n for p in pushes]),
        mean_peak_power_w=_mean([p.peak_power_w for p in pushes]),
        mean_power_w=_mean([p.mean_power_w for p in pushes]),
        work_j=float(sum(p.work_j for p in pushes)),
        negative_work_j=float(np.minimum(power, 0.0).sum()) * dt,
        mean_smoothness=_mean([p.smoothness for p in pushes]),
    )


def symmetry_index(left: float | None, right: float | None) -> float | None:
    """``100 · (L − R) / ((L + R) / 2)`` [%]; ``None`` if either is missing or both are 0."""
    if left is None or right is None or left + right == 0.0:
        return None
    return 100.0 * (left - right) / ((left + right) / 2.0)


def rim_signals(sig: SessionSignals, params: PushParams) -> dict[str, RimSignals]:
    """Both sides' filtered force, speed and rim power, keyed ``left`` and ``right``."""
    rate, t = sig.rate_hz, sig.t_s
    return {
        "left": rim_power(t, sig.force_left_n, sig.speed_left_mps, rate, params),
        "right": rim_power(t, sig.force_right_n, sig.speed_right_mps, rate, params),
    }


def analyse_session(
    sig: SessionSignals,
    push_params: PushParams | None = None,
    segment_params: SegmentParams | None = None,
    rims: dict[str, RimSignals] | None = None,
) -> SessionMetrics:
    """All figures of one session (see the module docstring for their definitions).
    ``rims``: :func:`rim_signals` of ``sig`` with ``push_params``, if already computed."""
    pp = push_params or PushParams()
    sp = segment_params or SegmentParams()
    rate, t, active = sig.rate_hz, sig.t_s, np.asarray(sig.running, dtype=bool)
    dt = 1.0 / rate
    rims = rims if rims is not None else rim_signals(sig, pp)
    by_side = {s: list(find_pushes(t, rims[s], rate, pp, s, active)) for s in rims}
    pushes = tuple(sorted(by_side["left"] + by_side["right"], key=lambda p: p.start_s))
    running_s = float(active.sum()) * dt
    # Distance is the virtual chair's centre speed integrated, not the path's length: a
    # reset of the pose (a new scenario, a rider put back at the start) is not travel.
    centre_raw = (sig.target_left_mps + sig.target_right_mps) / 2.0
    step_active = np.where(active, np.abs(centre_raw) * dt, 0.0)
    distance = float(step_active.sum())
    centre = lowpass(
        centre_raw,
        rate,
        pp.speed_cutoff_hz,
        contiguous_runs(t, rate),
    )
    peak_speed = float(np.abs(centre[active]).max()) if active.any() else 0.0
    left = _side_summary(by_side["left"], running_s, rims["left"], active, dt)
    right = _side_summary(by_side["right"], running_s, rims["right"], active, dt)
    segments = route_segments(
        SegmentInputs(
            t_s=t,
            active=active,
            grade_pct=100.0 * np.tan(sig.pitch_rad),
            cross_slope_pct=100.0 * np.tan(sig.roll_rad),
            surface=sig.surface,
            surface_names=sig.surface_names,
            step_m=step_active,
            power_left_w=rims["left"].power_w,
            power_right_w=rims["right"].power_w,
        ),
        rate,
        pushes,
        sp,
    )
    return SessionMetrics(
        analysis_version=ANALYSIS_VERSION,
        rate_hz=rate,
        recorded_s=float(t[-1] - t[0]) + dt if len(t) else 0.0,
        running_s=running_s,
        distance_m=distance,
        mean_speed_mps=distance / running_s if running_s > 0 else 0.0,
        peak_speed_mps=peak_speed,
        fidelity_rms_pct=_fidelity_pct(sig, active),
        left=left,
        right=right,
        symmetry=Symmetry(
            push_count_pct=symmetry_index(left.push_count, right.push_count),
            peak_force_pct=symmetry_index(left.mean_peak_force_n, right.mean_peak_force_n),
            work_pct=symmetry_index(left.work_j, right.work_j),
            push_time_pct=symmetry_index(left.mean_push_time_s, right.mean_push_time_s),
        ),
        segments=segments,
        segment_classes=segment_classes(segments),
        pushes=pushes,
        push_params=pp,
        segment_params=sp,
    )


def _fidelity_pct(sig: SessionSignals, active: npt.NDArray[np.bool_]) -> float | None:
    if not active.any():
        return None
    err = np.concatenate(
        (
            sig.speed_left_mps[active] - sig.target_left_mps[active],
            sig.speed_right_mps[active] - sig.target_right_mps[active],
        )
    )
    mean_speed = float(
        np.mean(np.abs(np.concatenate((sig.target_left_mps[active], sig.target_right_mps[active]))))
    )
    if mean_speed <= 0.0:
        return None
    return 100.0 * float(np.sqrt(np.mean(err**2))) / mean_speed
