"""Motion cueing: what the platform shows — the terrain's tilt, plus the sustained
accelerations shown as extra tilt, shaped so the deck never moves faster than it may.

The paper's tracked outputs (eq. 11) are ``y = [ẍ ÿ θ φ]``. A pitch/roll platform cannot
translate, so the two accelerations are shown by *tilt coordination*: tilting the deck by
``atan(a/g)`` makes gravity press on the rider as the acceleration would (forward
acceleration → nose up, pressing them into the backrest; a left turn's centripetal
acceleration v·ω → left side up, pressing them outward to the right). Only the sustained
part may be shown this way: the acceleration is low-passed first (a push's 1 Hz pulses are
the rollers' job), and the tilt it adds moves slower than the ~3°/s at which a seated
person starts to perceive the rotation itself. When the acceleration ends the low-pass
decays and the added tilt *washes out* back to the terrain angle at the same bounded rate.

Per axis, each tick: terrain angle + coordination tilt → clipped to the cueing's own tilt
limit → a rate- and acceleration-limited follower (no overshoot) → the optional
speed-dependent vibration → the target the tracker follows, with its rate. The tilt rate
bound is also the bound on the *jerk* of the specific force the tilt produces
(d(g sin θ)/dt ≤ g·θ̇_max = 0.43 m/s³ at 2.5°/s); the tilt acceleration bound keeps that
jerk free of steps. Real-time safe: floats only. Every parameter: :class:`CueingParams`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from engine.params import G_MPS2, ParamError, validate_ranges
from engine.params import ranged as _p

_D = math.radians
_INV_G = 1.0 / G_MPS2


@dataclass(frozen=True)
class CueingParams:
    """Every cueing parameter with its unit, range and default (docs/platform.md: why)."""

    tilt_limit_rad: float = _p(
        _D(9.5), "rad", 0.01, 0.5, "targets are clipped to ± this (safety faults at 10°)"
    )
    rate_limit_radps: float = _p(
        _D(2.5), "rad/s", 0.001, 0.2, "largest target tilt rate (safety faults at 3°/s)"
    )
    accel_limit_radps2: float = _p(
        _D(10.0), "rad/s²", 0.001, 10.0, "largest target tilt acceleration (no rate steps)"
    )
    tc_gain: float = _p(1.0, "1", 0.0, 1.0, "fraction of the sustained acceleration shown as tilt")
    tc_lowpass_s: float = _p(
        1.0, "s", 0.01, 10.0, "time constant of each of the two low-pass poles on a_x, a_y"
    )
    tc_max_rad: float = _p(_D(3.0), "rad", 0.0, 0.2, "largest tilt-coordination angle")
    tc_rate_limit_radps: float = _p(
        _D(2.0), "rad/s", 0.001, 0.2, "coordination tilt rate, below the ~3°/s perception threshold"
    )
    vibration_rad_per_mps: float = _p(
        0.0, "rad/(m/s)", 0.0, 0.01, "vibration amplitude per m/s of chair speed (0 = off)"
    )
    vibration_max_rad: float = _p(_D(0.02), "rad", 0.0, 0.005, "largest vibration amplitude")
    vibration_hz: float = _p(6.0, "Hz", 0.5, 40.0, "vibration frequency")

    def __post_init__(self) -> None:
        validate_ranges(self, "cueing")
        if self.tc_max_rad >= self.tilt_limit_rad:
            raise ParamError("cueing.tc_max_rad must be below cueing.tilt_limit_rad")

    @property
    def vibration_rate_radps(self) -> float:
        """Largest tilt rate the vibration adds [rad/s]: 2π f A_max (0 when off)."""
        if self.vibration_rad_per_mps <= 0.0:
            return 0.0
        return 2.0 * math.pi * self.vibration_hz * self.vibration_max_rad

    @property
    def max_target_rate_radps(self) -> float:
        """Largest rate of the target the tracker receives [rad/s]."""
        return self.rate_limit_radps + self.vibration_rate_radps


def describe_cueing() -> list[dict[str, Any]]:
    """One row per cueing parameter: name, default, unit, range, doc."""
    return [
        {
            "name": f"cueing.{f.name}",
            "default": f.default,
            "unit": f.metadata["unit"],
            "min": f.metadata["min"],
            "max": f.metadata["max"],
            "doc": f.metadata["doc"],
        }
        for f in dataclasses.fields(CueingParams)
    ]


class SmoothLimiter:
    """Follows an input with |rate| ≤ V and |acceleration| ≤ A, without overshoot.

    Each tick the rate heads for the fastest one from which the follower can still stop
    at the input, capped by V, and changes by at most a = A·dt. Stopping is counted in
    ticks, exactly: from rate v the rates v, v − a, v − 2a, … (m + 1 of them while
    positive, m = ⌊v/a⌋) cover dt·((m + 1)v − a·m(m + 1)/2), so the fastest rate that stops
    within a distance |e| is v* = (|e|/dt + a·m(m + 1)/2)/(m + 1) with m consistent. A still
    input is therefore reached without overshoot; an input that moves is followed with a
    lag and the follower never passes beyond the inputs it has been given (tested).
    """

    __slots__ = ("_a_dt", "_dt", "_inv_dt", "_rate", "rate", "value")

    def __init__(self, rate_limit: float, accel_limit: float, dt_s: float) -> None:
        self._rate = rate_limit
        self._dt = dt_s
        self._inv_dt = 1.0 / dt_s
        self._a_dt = accel_limit * dt_s
        self.value = 0.0
        self.rate = 0.0

    def reset(self, value: float, rate: float = 0.0) -> None:
        self.value = value
        self.rate = max(-self._rate, min(self._rate, rate))

    def update(self, target: float) -> float:
        e = target - self.value
        mag = e if e >= 0.0 else -e
        a_dt = self._a_dt
        x = mag * self._inv_dt  # the distance in units of (rate × one tick)
        # m from the continuous estimate v²/2a + v/2 ≈ x, then made consistent.
        m = int(math.sqrt(0.25 + 2.0 * x / a_dt) - 0.5)
        want = (x + 0.5 * a_dt * m * (m + 1)) / (m + 1)
        if want >= (m + 1) * a_dt:
            m += 1
            want = (x + 0.5 * a_dt * m * (m + 1)) / (m + 1)
        elif m > 0 and want < m * a_dt:
            m -= 1
            want = (x + 0.5 * a_dt * m * (m + 1)) / (m + 1)
        if want > self._rate:
            want = self._rate
        if e < 0.0:
            want = -want
        rate = self.rate
        dv = want - rate
        if dv > a_dt:
            dv = a_dt
        elif dv < -a_dt:
            dv = -a_dt
        rate += dv
        self.rate = rate
        self.value += rate * self._dt
        return self.value


class MotionCueing:
    """Targets for the tracker from the terrain angles and the chair's accelerations.

    :meth:`update` takes the terrain's pitch and roll under the chair [rad], the chair's
    longitudinal acceleration and speed and yaw rate, and returns nothing; the targets are
    ``pitch_rad``/``roll_rad`` with their rates. ``clipped_ticks`` counts ticks whose
    input was beyond the tilt limit; ``terrain_clipped`` is set when the terrain alone was.
    """

    def __init__(self, params: CueingParams, dt_s: float) -> None:
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be a positive number, got {dt_s!r}")
        self.params = params
        self.dt_s = dt_s
        p = params
        self._limit = p.tilt_limit_rad
        self._lp = dt_s / (p.tc_lowpass_s + dt_s)
        self._tc_gain = p.tc_gain
        self._tc_max = p.tc_max_rad
        self._tc_step = p.tc_rate_limit_radps * dt_s
        self._vib_gain = p.vibration_rad_per_mps
        self._vib_max = p.vibration_max_rad
        self._vib_w = 2.0 * math.pi * p.vibration_hz
        self.pitch_limiter = SmoothLimiter(p.rate_limit_radps, p.accel_limit_radps2, dt_s)
        self.roll_limiter = SmoothLimiter(p.rate_limit_radps, p.accel_limit_radps2, dt_s)
        self.pitch_rad = 0.0
        self.roll_rad = 0.0
        self.pitch_rate_radps = 0.0
        self.roll_rate_radps = 0.0
        self.tc_pitch_rad = 0.0
        """Tilt-coordination part of the pitch target [rad] (after its own rate limit)."""
        self.tc_roll_rad = 0.0
        self.clipped_ticks = 0
        self.terrain_clipped = False
        self._ax1 = self._ax2 = self._ay1 = self._ay2 = 0.0
        self._t_s = 0.0

    def reset(self, pitch_rad: float, roll_rad: float) -> None:
        """Start from the deck's measured attitude, at rest, with no coordination tilt."""
        self.pitch_limiter.reset(pitch_rad)
        self.roll_limiter.reset(roll_rad)
        self.pitch_rad, self.roll_rad = pitch_rad, roll_rad
        self.pitch_rate_radps = self.roll_rate_radps = 0.0
        self.tc_pitch_rad = self.tc_roll_rad = 0.0
        self._ax1 = self._ax2 = self._ay1 = self._ay2 = 0.0
        self.terrain_clipped = False

    def update(
        self,
        terrain_pitch_rad: float,
        terrain_roll_rad: float,
        accel_mps2: float,
        speed_mps: float,
        yaw_rate_radps: float,
    ) -> None:
        """One tick. Non-finite inputs are treated as 0 (level, no acceleration)."""
        if not (-10.0 < terrain_pitch_rad < 10.0):
            terrain_pitch_rad = 0.0
        if not (-10.0 < terrain_roll_rad < 10.0):
            terrain_roll_rad = 0.0
        ax = accel_mps2 if -1e3 < accel_mps2 < 1e3 else 0.0
        v = speed_mps if -1e3 < speed_mps < 1e3 else 0.0
        ay = v * yaw_rate_radps if -1e3 < yaw_rate_radps < 1e3 else 0.0
        # Sustained accelerations: two first-order low-passes in cascade (critically damped).
        lp = self._lp
        ax1 = self._ax1 = self._ax1 + lp * (ax - self._ax1)
        ax2 = self._ax2 = self._ax2 + lp * (ax1 - self._ax2)
        ay1 = self._ay1 = self._ay1 + lp * (ay - self._ay1)
        ay2 = self._ay2 = self._ay2 + lp * (ay1 - self._ay2)
        tc_p = self.tc_pitch_rad = self._coordination(self.tc_pitch_rad, ax2)
        tc_r = self.tc_roll_rad = self._coordination(self.tc_roll_rad, ay2)
        limit = self._limit
        pitch_in = terrain_pitch_rad + tc_p
        roll_in = terrain_roll_rad + tc_r
        if not (-limit <= pitch_in <= limit and -limit <= roll_in <= limit):
            self.clipped_ticks += 1
            if not (-limit <= terrain_pitch_rad <= limit and -limit <= terrain_roll_rad <= limit):
                self.terrain_clipped = True
            pitch_in = limit if pitch_in > limit else (-limit if pitch_in < -limit else pitch_in)
            roll_in = limit if roll_in > limit else (-limit if roll_in < -limit else roll_in)
        pl, rl = self.pitch_limiter, self.roll_limiter
        pitch = pl.update(pitch_in)
        roll = rl.update(roll_in)
        pitch_rate = pl.rate
        roll_rate = rl.rate
        if self._vib_gain > 0.0:
            self._t_s += self.dt_s
            amp = min(self._vib_max, self._vib_gain * abs(v))
            w = self._vib_w
            wt = w * self._t_s
            s, c = math.sin(wt), math.cos(wt)
            pitch += amp * s
            roll += amp * c
            pitch_rate += amp * w * c
            roll_rate -= amp * w * s
        # The limiter cannot overshoot its clipped input; this is the guarantee anyway.
        pitch = limit if pitch > limit else (-limit if pitch < -limit else pitch)
        roll = limit if roll > limit else (-limit if roll < -limit else roll)
        self.pitch_rad = pitch
        self.roll_rad = roll
        self.pitch_rate_radps = pitch_rate
        self.roll_rate_radps = roll_rate

    def _coordination(self, current: float, accel_mps2: float) -> float:
        """The coordination tilt for a (filtered) acceleration, at a bounded rate."""
        want = self._tc_gain * math.atan(accel_mps2 * _INV_G)
        cap = self._tc_max
        want = cap if want > cap else (-cap if want < -cap else want)
        step = self._tc_step
        if want > current + step:
            return current + step
        if want < current - step:
            return current - step
        return want
