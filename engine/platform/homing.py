"""Homing the platform: each actuator driven slowly onto its zero sensor's edge, then the
encoders re-zeroed there (the drift an encoder gathers by slipping, or its power-up offset,
is removed before a session).

Each actuator's zero sensor (an infrared reflective sensor, paper §System Actuator Design)
reads a reflective strip that runs from the lower end of the stroke up to the *zero mark*:
covered at and below the mark, clear above it. The covered state therefore says on which
side of the mark the actuator is, and the edge is the reference. Per actuator, at
``speed_mps``:

- covered at the start: rise until the sensor clears, go on ``backoff_m``, then
- descend until the sensor covers: that tick's position *is* the mark. Hold there.

The final approach is always downward at the same speed, so the edge is found the same way
every time. The set-point ramps from the measured position and is held at the tick the edge
is seen, so the actuator stops within its drive's lag. An actuator whose ramp would leave
``[min_setpoint_m, max_setpoint_m]`` (kept inside the limit switches) without finding its
edge, or a homing that outlasts ``timeout_s``, fails (and the platform controller fails it
too if the deck tilts beyond the cueing limit first: :meth:`HomingRoutine.abort`); a limit
switch stops every actuator at once (its set-point becomes its position) and fails the
homing — the supervisor latches ``limit_switch`` from the same reading. When every actuator
has found its edge, :attr:`HomingRoutine.corrections_m` holds, per actuator, how far its
encoder reads above the truth: subtract it to re-zero. Works in the engine's (already
corrected) encoder frame. Real-time safe: ``update`` uses floats and one small tuple.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from drivers.base import RigSensors
from engine.params import ParamError, validate_ranges
from engine.params import ranged as _p


@dataclass(frozen=True)
class HomingParams:
    """How the actuators are homed (docs/platform.md: why these values)."""

    speed_mps: float = _p(
        0.005, "m/s", 0.0005, 0.05, "homing speed of each actuator (1.4°/s at a 0.2 m lever)"
    )
    backoff_m: float = _p(
        0.003, "m", 0.0, 0.02, "how far past the edge a covered actuator rises before descending"
    )
    timeout_s: float = _p(
        40.0, "s", 1.0, 600.0, "homing that takes longer fails (the slowest path takes 15 s)"
    )

    def __post_init__(self) -> None:
        validate_ranges(self, "homing")


class HomingPhase(StrEnum):
    RISE = "rise"
    SEEK = "seek"
    DONE = "done"
    FAILED = "failed"


class HomingStatus(StrEnum):
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"


class HomingRoutine:
    """One homing run over every actuator; ``update`` once per tick with the sensors.

    ``zero_marks_m``: each actuator's zero mark [m], where its sensor's edge truly is;
    ``min_setpoint_m``/``max_setpoint_m``: the set-point window the search stays within.
    """

    def __init__(
        self,
        params: HomingParams,
        zero_marks_m: tuple[float, ...],
        min_setpoint_m: float,
        max_setpoint_m: float,
    ) -> None:
        if not all(min_setpoint_m < z < max_setpoint_m for z in zero_marks_m):
            raise ParamError(
                f"homing: zero marks {zero_marks_m!r} m must lie inside the set-point window "
                f"[{min_setpoint_m:g}, {max_setpoint_m:g}] m"
            )
        self.params = params
        self.zero_marks_m = zero_marks_m
        self.n = len(zero_marks_m)
        self._lo = min_setpoint_m
        self._hi = max_setpoint_m
        self.status = HomingStatus.RUNNING
        self.reason = ""
        """Why the homing failed (empty otherwise)."""
        self.phases = [HomingPhase.SEEK] * self.n
        self.corrections_m: tuple[float, ...] = ()
        """Encoder reading minus the truth at each edge [m]; set when done."""
        self._setpoints = [0.0] * self.n
        self._rise_top = [0.0] * self.n
        self._edge = [0.0] * self.n
        self._t0: float | None = None
        self._last_t = 0.0

    @property
    def setpoints_m(self) -> tuple[float, ...]:
        return tuple(self._setpoints)

    def update(self, t_s: float, sensors: RigSensors) -> tuple[float, ...]:
        """Advance one tick; returns the set-points [m] to propose (engine frame)."""
        pos = sensors.actuator_positions_m
        if len(pos) != self.n:
            if self.status is HomingStatus.RUNNING:
                self._fail(f"{len(pos)} actuators reported, {self.n} expected")
            return tuple(self._setpoints) if self._t0 is not None else ()
        if self._t0 is None:
            self._t0 = self._last_t = t_s
            for i, x in enumerate(pos):
                self._setpoints[i] = x
                covered = bool(sensors.zero_flags >> i & 1)
                self.phases[i] = HomingPhase.RISE if covered else HomingPhase.SEEK
                self._rise_top[i] = math.inf
        if self.status is not HomingStatus.RUNNING:
            return tuple(self._setpoints)
        dt = t_s - self._last_t
        self._last_t = t_s
        step = self.params.speed_mps * (dt if 0.0 < dt < 0.1 else 0.0)
        limits = sensors.limit_flags
        if limits:
            for i in range(self.n):
                if limits >> (2 * i) & 3:
                    self._fail(f"actuator {i} ran onto a limit switch (flags {limits:#b})")
            self._hold_all(pos)  # every actuator stops at once, where it is
            return tuple(self._setpoints)
        if t_s - self._t0 > self.params.timeout_s:
            self._hold_all(pos)
            self._fail(f"no zero sensor edge after {self.params.timeout_s:g} s")
            return tuple(self._setpoints)
        done = 0
        for i in range(self.n):
            phase = self.phases[i]
            covered = bool(sensors.zero_flags >> i & 1)
            if phase is HomingPhase.RISE:
                if not covered and self._rise_top[i] == math.inf:
                    self._rise_top[i] = pos[i] + self.params.backoff_m
                if self._setpoints[i] >= self._rise_top[i]:
                    self.phases[i] = HomingPhase.SEEK
                else:
                    self._ramp(i, step, pos)
            elif phase is HomingPhase.SEEK:
                if covered:
                    self._setpoints[i] = pos[i]
                    self._edge[i] = pos[i]
                    self.phases[i] = HomingPhase.DONE
                    done += 1
                else:
                    self._ramp(i, -step, pos)
            else:
                done += 1
            if self.status is not HomingStatus.RUNNING:
                self._hold_all(pos)
                return tuple(self._setpoints)
        if done == self.n:
            self.status = HomingStatus.DONE
            self.corrections_m = tuple(
                e - z for e, z in zip(self._edge, self.zero_marks_m, strict=True)
            )
        return tuple(self._setpoints)

    def abort(self, reason: str, positions_m: tuple[float, ...]) -> None:
        """Fail now (a check outside the routine: the deck tilted too far); hold all."""
        if self.status is HomingStatus.RUNNING and len(positions_m) == self.n:
            self._fail(reason)
            self._hold_all(positions_m)

    def _ramp(self, i: int, step: float, pos: tuple[float, ...]) -> None:
        new = self._setpoints[i] + step
        if not self._lo <= new <= self._hi:
            self._fail(
                f"actuator {i}: zero sensor edge not found between {self._lo * 1e3:.1f} and "
                f"{self._hi * 1e3:.1f} mm"
            )
            return
        self._setpoints[i] = new

    def _hold_all(self, pos: tuple[float, ...]) -> None:
        for i in range(self.n):
            if self.phases[i] is not HomingPhase.DONE or self.status is HomingStatus.FAILED:
                self._setpoints[i] = pos[i]

    def _fail(self, reason: str) -> None:
        if self.status is HomingStatus.RUNNING:
            self.status = HomingStatus.FAILED
            self.reason = f"homing failed: {reason}"
        for i in range(self.n):
            if self.phases[i] is not HomingPhase.DONE:
                self.phases[i] = HomingPhase.FAILED
