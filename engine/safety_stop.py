"""The safe outputs' two ramps: a controlled braking stop of the rollers, and the platform
held then levelled. The supervisor decides when each runs (docs/safety.md says why); this
module only computes them, one tick at a time, real-time safe.
"""

from __future__ import annotations

import math

from engine.safety_limits import SafetyLimits

_isfinite = math.isfinite


class BrakeRamp:
    """A controlled stop: each roller tracks a speed ramp to rest at ``brake_decel_mps2``.

    The torque is ``brake_gain × (ramp − speed)``, capped at ``brake_torque_nm`` and zeroed
    whenever it would drive the wheel rather than oppose its motion, so the ramp can slow a
    wheel under the rider's hands but never push it. It ends (zero torque, wheels free)
    when the ramp has reached zero and both wheels are below ``stop_speed_mps``, or
    ``brake_settle_s`` after the ramp's nominal end whatever the wheels do.
    """

    def __init__(self, limits: SafetyLimits) -> None:
        self._decel = limits.brake_decel_mps2
        self._gain = limits.brake_gain_nm_per_mps
        self._cap = limits.brake_torque_nm
        self._rest = limits.stop_speed_mps
        self._settle = limits.brake_settle_s
        self.active = False
        self._t0 = 0.0
        self._v0l = 0.0
        self._v0r = 0.0
        self._timeout_s = 0.0

    def start(self, t_s: float, speed_left_mps: float, speed_right_mps: float) -> None:
        """Begin a ramp from the wheels' present speeds [m/s] (assumed finite)."""
        self.active = True
        self._t0 = t_s
        self._v0l = speed_left_mps
        self._v0r = speed_right_mps
        self._timeout_s = (
            max(abs(speed_left_mps), abs(speed_right_mps)) / self._decel + self._settle
        )

    def cancel(self) -> None:
        self.active = False

    def update(
        self, t_s: float, speed_left_mps: float, speed_right_mps: float
    ) -> tuple[float, float]:
        """Motor torques [N·m] for this tick; (0, 0) once the stop has ended."""
        if not self.active:
            return 0.0, 0.0
        elapsed = t_s - self._t0
        drop = self._decel * elapsed
        v0l, v0r = self._v0l, self._v0r
        ref_l = math.copysign(max(0.0, abs(v0l) - drop), v0l)
        ref_r = math.copysign(max(0.0, abs(v0r) - drop), v0r)
        rest = self._rest
        at_rest = abs(speed_left_mps) < rest and abs(speed_right_mps) < rest
        if (ref_l == 0.0 and ref_r == 0.0 and at_rest) or elapsed > self._timeout_s:
            self.active = False
            return 0.0, 0.0
        return self._torque(ref_l, speed_left_mps), self._torque(ref_r, speed_right_mps)

    def _torque(self, ref_mps: float, v_mps: float) -> float:
        cap = self._cap
        torque = max(-cap, min(cap, self._gain * (ref_mps - v_mps)))
        if torque * v_mps > 0.0 or not _isfinite(torque):
            return 0.0  # the brake may only oppose the motion
        return torque


class LevelRamp:
    """Platform set-points: held where they were, then (optionally) ramped to level.

    Each set-point moves toward its level value by at most ``level_rate_mps × Δt`` per tick
    (Δt the measured tick period, capped at two nominal periods after a stall), so the
    platform tilts at most ``level_rate_radps``.
    """

    def __init__(self, limits: SafetyLimits, level_m: tuple[float, ...], dt_s: float) -> None:
        self._rate = limits.level_rate_mps
        self._step_max = limits.level_rate_mps * 2.0 * dt_s
        self._level = level_m
        self.hold_m: tuple[float, ...] = ()
        self._ramp: list[float] = []
        self._ramp_t = 0.0
        self._level_at = math.inf

    def hold(self, t_s: float, positions_m: tuple[float, ...], level_after_s: float | None) -> None:
        """Hold at ``positions_m`` from now; level from ``t_s + level_after_s`` (None: never).

        ``positions_m`` empty: hold where they are (the driver's meaning of ``()``).
        """
        self.hold_m = positions_m
        self._ramp = list(positions_m) if len(positions_m) == len(self._level) else []
        self._ramp_t = t_s
        self._level_at = math.inf if level_after_s is None else t_s + level_after_s

    def update(self, t_s: float) -> tuple[float, ...]:
        """The set-points for this tick [m]."""
        if t_s < self._level_at or not self._ramp:
            return self.hold_m
        ramp = self._ramp
        step = self._rate * (t_s - max(self._ramp_t, self._level_at))
        step = min(max(step, 0.0), self._step_max)
        self._ramp_t = t_s
        for i, target in enumerate(self._level):
            x = ramp[i]
            ramp[i] = min(x + step, target) if x < target else max(x - step, target)
        return tuple(ramp)
