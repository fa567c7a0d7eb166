"""The simulated rig's platform actuators: stroke, drive, limit switches, zero sensors, encoders.

Each actuator is a position-controlled linear drive: it moves towards its set-point with a
first-order lag, never faster than its speed limit, inside hard stops at 0 and the stroke.
Its drive closes the loop on its own encoder, so a set-point is in *encoder* coordinates,
and it settles a little short of it (``droop``, the sag of a loaded drive). Two limit
switches trip near the stroke ends; a drive never runs further onto a tripped switch (it
may back off). The zero sensor is an infrared reflective sensor over a strip that runs up
to the zero mark: covered at and below the mark, clear above it. The encoder reports the
true extension plus an offset drawn at power-up and a drift that grows with travel (the
lead screw slipping), quantised — so the readings are off until the engine homes on the
zero sensors and re-zeroes. The platform's pose is *not* computed here: drivers know
actuator extensions and switches, the engine owns the kinematics.

Everything here runs inside ``SimRigDriver.read``: floats only, one exp per new span.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_POSITIVE = ("stroke_m", "speed_limit_mps", "lag_s", "encoder_step_m")
_NON_NEGATIVE = ("offset_max_m", "slip_per_m", "droop_max_m", "initial_spread_m", "lag_spread")


@dataclass(frozen=True)
class SimActuatorConfig:
    """The sim rig's actuators, all alike [SI units]; defaults match docs/platform.md."""

    count: int = 2
    stroke_m: float = 0.152
    speed_limit_mps: float = 0.05
    lag_s: float = 0.02
    """Nominal time constant of the drive's position loop."""
    lag_spread: float = 0.3
    """Each drive's true time constant is the nominal one × a factor uniform in 1 ± this."""
    lower_switch_m: float = 0.002
    """At or below this extension the lower limit switch is pressed."""
    upper_switch_m: float = 0.150
    zero_mark_m: float = 0.076
    """The zero sensor is covered at and below this extension (the deck's level)."""
    encoder_step_m: float = 1e-5
    offset_max_m: float = 0.003
    """Power-up encoder offsets are uniform in ± this."""
    slip_per_m: float = 1e-4
    """Encoder drift per metre travelled (its sign drawn per actuator)."""
    droop_max_m: float = 0.0002
    """Each drive settles short of its set-point by a droop uniform in [0, this]."""
    initial_spread_m: float = 0.004
    """Power-up true positions uniform within ± this of the zero mark (parked level)."""
    initial_positions_m: tuple[float, ...] | None = None
    """True power-up positions [m], overriding the seeded draw."""

    def __post_init__(self) -> None:
        if isinstance(self.count, bool) or not isinstance(self.count, int):
            raise ValueError(f"sim.actuators.count must be an int, got {self.count!r}")
        if not 0 <= self.count <= 3:
            raise ValueError(f"sim.actuators.count must be 0..3, got {self.count}")
        for name in (*_POSITIVE, *_NON_NEGATIVE, "lower_switch_m", "upper_switch_m", "zero_mark_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"sim.actuators.{name} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f"sim.actuators.{name} must be finite and ≥ 0, got {value!r}")
            if name in _POSITIVE and value <= 0.0:
                raise ValueError(f"sim.actuators.{name} must be positive, got {value!r}")
        if not (
            0.0 <= self.lower_switch_m < self.zero_mark_m < self.upper_switch_m <= self.stroke_m
        ):
            raise ValueError(
                "sim.actuators: need 0 ≤ lower switch < zero mark < upper switch ≤ stroke"
            )
        if self.lag_spread >= 1.0:
            raise ValueError("sim.actuators.lag_spread must be below 1")
        if self.initial_positions_m is not None and (
            len(self.initial_positions_m) != self.count
            or not all(0.0 <= x <= self.stroke_m for x in self.initial_positions_m)
        ):
            raise ValueError(
                "sim.actuators.initial_positions_m: one position within the stroke per actuator"
            )


class SimActuators:
    """The bank of actuators; the driver advances it and reads it each tick."""

    def __init__(self, config: SimActuatorConfig, seed: int) -> None:
        cfg = config
        self.config = cfg
        n = cfg.count
        self.n = n
        rng = np.random.default_rng(np.random.SeedSequence([seed, 3]))
        spread = cfg.initial_spread_m
        if cfg.initial_positions_m is not None:
            true = [float(x) for x in cfg.initial_positions_m]
        else:
            true = [cfg.zero_mark_m + float(rng.uniform(-spread, spread)) for _ in range(n)]
        self.true_m = true
        """True extensions [m] (tests and diagnostics only)."""
        self.offset_m = [float(rng.uniform(-cfg.offset_max_m, cfg.offset_max_m)) for _ in range(n)]
        """Encoder reading minus the truth at power-up [m]."""
        self._slip_rate = [cfg.slip_per_m * float(rng.choice((-1.0, 1.0))) for _ in range(n)]
        self.slip_m = [0.0] * n
        """Drift gathered since power-up [m]."""
        self.droop_m = [float(rng.uniform(0.0, cfg.droop_max_m)) for _ in range(n)]
        spread = cfg.lag_spread
        self.lag_s = [cfg.lag_s * float(rng.uniform(1.0 - spread, 1.0 + spread)) for _ in range(n)]
        """True time constant of each drive's position loop [s]."""
        self._q = cfg.encoder_step_m
        self._inv_q = 1.0 / cfg.encoder_step_m
        self._lo = cfg.lower_switch_m
        self._hi = cfg.upper_switch_m
        self._stroke = cfg.stroke_m
        self.setpoints_m = self.readings_m()
        """Set-points in encoder coordinates [m]; at power-up: hold where they are."""
        self.holding = True
        self.forced_limit_flags = 0
        """Limit-switch bits forced on (fault injection); those actuators do not move."""
        self.dead_zero_sensors = 0
        """Zero-sensor bits that never cover (fault injection)."""
        self.rejected = 0
        self._span = -1.0
        self._frac = [0.0] * n
        self._sensed = (self.readings_m(), *self._flags())
        self._settled = False
        """Every drive at rest on its (unchanged) target: nothing to integrate."""

    def error_m(self, i: int) -> float:
        """Encoder reading minus the truth of actuator i, before quantisation [m]."""
        return self.offset_m[i] + self.slip_m[i]

    def readings_m(self) -> tuple[float, ...]:
        """The encoders [m]: truth + offset + drift, quantised to ``encoder_step_m``."""
        q, inv_q = self._q, self._inv_q
        return tuple(
            math.floor((x + self.offset_m[i] + self.slip_m[i]) * inv_q + 0.5) * q
            for i, x in enumerate(self.true_m)
        )

    def _flags(self) -> tuple[int, int]:
        limit = zero = 0
        lo, hi, mark = self._lo, self._hi, self.config.zero_mark_m
        for i, x in enumerate(self.true_m):
            if x <= lo:
                limit |= 1 << (2 * i)
            if x >= hi:
                limit |= 2 << (2 * i)
            if x <= mark:
                zero |= 1 << i
        return limit, zero

    def sense(self) -> tuple[tuple[float, ...], int, int]:
        """(encoder readings [m], limit flags, zero flags) as in
        :class:`drivers.base.RigSensors`, as of the last :meth:`advance`."""
        readings, limit, zero = self._sensed
        return readings, limit | self.forced_limit_flags, zero & ~self.dead_zero_sensors

    def flags(self) -> tuple[int, int]:
        """(limit flags, zero flags) now."""
        _, limit, zero = self.sense()
        return limit, zero

    def command(self, setpoints_m: tuple[float, ...]) -> None:
        """New set-points [m, encoder frame]; ``()`` holds; a wrong count or a non-finite
        value holds and is counted."""
        if setpoints_m is self.setpoints_m:
            return
        if not setpoints_m:
            self.hold()
            return
        if len(setpoints_m) != self.n:
            self.rejected += 1
            self.hold()
            return
        stroke = self._stroke
        out = []
        for x in setpoints_m:
            if not -math.inf < x < math.inf:
                self.rejected += 1
                self.hold()
                return
            out.append(0.0 if x < 0.0 else (stroke if x > stroke else x))
        self.setpoints_m = tuple(out)
        self.holding = False
        self._settled = False

    def hold(self) -> None:
        """Stop where they are (a drive keeps its hold set-point until told otherwise)."""
        if not self.holding:
            self.setpoints_m = self.readings_m()
            self.holding = True
            self._settled = False

    def advance(self, span_s: float, stopped: bool) -> None:
        """Move over ``span_s`` [s]; ``stopped``: drives unpowered (e-stop), nothing moves."""
        if stopped or not self.n or self._settled:
            return
        if abs(span_s - self._span) > 1e-12:
            self._span = span_s
            self._frac = [1.0 - math.exp(-span_s / lag) for lag in self.lag_s]
        fracs = self._frac
        max_step = self.config.speed_limit_mps * span_s
        lo, hi, stroke = self._lo, self._hi, self._stroke
        mark = self.config.zero_mark_m
        q, inv_q = self._q, self._inv_q
        forced = self.forced_limit_flags
        true, offset, slip, droop = self.true_m, self.offset_m, self.slip_m, self.droop_m
        setpoints = self.setpoints_m
        floor = math.floor
        readings = []
        limit = zero = 0
        moving = False
        for i in range(self.n):
            x = true[i]
            if not forced >> (2 * i) & 3:
                dx = (setpoints[i] - offset[i] - slip[i] - droop[i] - x) * fracs[i]
                if dx > max_step:
                    dx = max_step
                elif dx < -max_step:
                    dx = -max_step
                new = x + dx
                # A tripped switch stops the drive running further onto it.
                if dx > 0.0 and new > hi:
                    new = x if x > hi else hi
                elif dx < 0.0 and new < lo:
                    new = x if x < lo else lo
                new = 0.0 if new < 0.0 else (stroke if new > stroke else new)
                step = new - x if new > x else x - new
                if step > 1e-13:
                    moving = True
                slip[i] += self._slip_rate[i] * step
                true[i] = x = new
            readings.append(floor((x + offset[i] + slip[i]) * inv_q + 0.5) * q)
            if x <= lo:
                limit |= 1 << (2 * i)
            if x >= hi:
                limit |= 2 << (2 * i)
            if x <= mark:
                zero |= 1 << i
        self._sensed = (tuple(readings), limit, zero)
        # At rest on a target that cannot change until the next command: skip the work.
        self._settled = not moving and self.holding
