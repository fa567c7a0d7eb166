"""The terrain's tilt under the chair: the platform's pitch and roll before any cueing.

Each tick the terrain's gradient at the chair's pose (the rear-axle midpoint) gives the
chair's exact attitude on that plane (:func:`engine.chair.attitude`: pitch along the
heading, roll across it). The virtual chair has just sampled exactly that for its gravity
forces, so by default the targets take its sines (:meth:`TerrainTargets.from_chair`: no
second terrain sample). An optional preview samples the terrain a little ahead along the
heading instead, so a transition that the rate limit stretches out starts a little before
the chair reaches it (``preview_s`` × speed, capped at ``preview_max_m``); off by default.

Smoothness: the terrain raster is Gaussian-smoothed before its gradients are taken
(:mod:`engine.terrain`), so the target is continuous through segment boundaries — but it is
not slow. A grade step G smoothed with σ changes the pitch at up to G/(σ√(2π)) per metre:
7.6°/m for the 1:12 ramp with the default 0.5 m transition (σ = 0.25 m), 9°/s at 1.2 m/s,
three times the 3°/s the safety layer allows. :func:`route_profile` measures this along a
scenario's route; the cueing's rate and acceleration limiter (:mod:`engine.platform.cueing`)
is what bounds the platform's motion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from engine.chair import TerrainSampler
from engine.params import ranged as _p
from engine.params import validate_ranges


@dataclass(frozen=True)
class TargetParams:
    """Where the terrain is sampled for the platform's tilt."""

    preview_s: float = _p(
        0.0, "s", 0.0, 2.0, "sample the terrain this far ahead (× speed) along the heading"
    )
    preview_max_m: float = _p(1.0, "m", 0.0, 5.0, "largest preview distance")

    def __post_init__(self) -> None:
        validate_ranges(self, "targets")


class TerrainTargets:
    """Pitch and roll [rad] of the terrain under the chair; real-time safe (~2 µs)."""

    def __init__(self, terrain: TerrainSampler, params: TargetParams | None = None) -> None:
        self.terrain = terrain
        self.params = params or TargetParams()
        self._preview_s = self.params.preview_s
        self._preview_max = self.params.preview_max_m
        self.pitch_rad = 0.0
        self.roll_rad = 0.0

    @property
    def samples_ahead(self) -> bool:
        """True when the targets need their own terrain sample (a preview is set)."""
        return self._preview_s > 0.0

    def from_chair(self, sin_pitch: float, sin_roll: float) -> None:
        """Targets from the attitude the chair sampled at its pose (no preview)."""
        self.pitch_rad = math.asin(sin_pitch)
        self.roll_rad = math.asin(sin_roll)

    def update(self, x_m: float, y_m: float, heading_rad: float, speed_mps: float = 0.0) -> None:
        """Sample the terrain at the pose (plus the preview) [m, rad, m/s]."""
        c = math.cos(heading_rad)
        s = math.sin(heading_rad)
        if self._preview_s > 0.0:
            ahead = self._preview_s * speed_mps
            cap = self._preview_max
            ahead = cap if ahead > cap else (-cap if ahead < -cap else ahead)
            x_m += ahead * c
            y_m += ahead * s
        gx, gy, _crr, _turn = self.terrain.sample(x_m, y_m)
        # engine.chair.attitude, inlined (the tests check they agree).
        slope = gx * c + gy * s
        f = math.sqrt(1.0 + slope * slope)
        self.pitch_rad = math.asin(slope / f)
        self.roll_rad = math.asin((gy * c - gx * s) / (math.sqrt(1.0 + gx * gx + gy * gy) * f))


@dataclass(frozen=True)
class RouteProfile:
    """The terrain targets along a route, and how fast they change per metre travelled."""

    distance_m: np.ndarray
    pitch_rad: np.ndarray
    roll_rad: np.ndarray
    max_abs_pitch_rad: float
    max_abs_roll_rad: float
    max_pitch_rate_rad_per_m: float
    max_roll_rate_rad_per_m: float
    max_pitch_curvature_rad_per_m2: float
    max_roll_curvature_rad_per_m2: float

    def max_rate_radps(self, speed_mps: float) -> float:
        """Largest tilt rate [rad/s] of the raw terrain target at a steady speed."""
        return speed_mps * max(self.max_pitch_rate_rad_per_m, self.max_roll_rate_rad_per_m)


def route_profile(
    terrain: TerrainSampler, route_xy_m: tuple[tuple[float, float], ...], step_m: float = 0.02
) -> RouteProfile:
    """The terrain targets sampled every ``step_m`` along a route polyline, heading along it.

    Not real-time: for tests, docs and the bench. Rates are finite differences along the
    path (the route's corners change the heading, hence the split between pitch and roll).
    """
    pts = np.asarray(route_xy_m, dtype=float)
    if len(pts) < 2:
        zero = np.zeros(1)
        return RouteProfile(zero, zero, zero, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.arange(0.0, cum[-1], step_m)
    x = np.interp(s, cum, pts[:, 0])
    y = np.interp(s, cum, pts[:, 1])
    idx = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    d = np.diff(pts, axis=0)
    heading = np.arctan2(d[idx, 1], d[idx, 0])
    pitch = np.empty_like(s)
    roll = np.empty_like(s)
    targets = TerrainTargets(terrain)
    for k in range(len(s)):
        targets.update(float(x[k]), float(y[k]), float(heading[k]))
        pitch[k] = targets.pitch_rad
        roll[k] = targets.roll_rad

    def peak(a: np.ndarray, order: int) -> float:
        if len(a) <= order:
            return 0.0
        return float(np.max(np.abs(np.diff(a, order)))) / step_m**order

    return RouteProfile(
        s,
        pitch,
        roll,
        float(np.max(np.abs(pitch))),
        float(np.max(np.abs(roll))),
        peak(pitch, 1),
        peak(roll, 1),
        peak(pitch, 2),
        peak(roll, 2),
    )
