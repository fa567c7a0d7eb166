"""The platform as the engine knows it: geometry, actuators, limits, and every stage's
parameters — validated together, once, at configuration time.

:class:`PlatformConfig` is what :class:`engine.platform.controller.PlatformController`
is built from. Its checks tie the stages together: the whole tilt box ± ``tilt_limit_rad``
(the safety layer's 10°) must map into the actuators' usable stroke (inside the limit
switches by ``switch_margin_m``), the zero marks must lie inside it, and no stage may
move the deck faster than the safety layer allows (cueing target rate + vibration ≤
tracker command rate < tilt-rate fault; homing speed × the geometry's tilt rate per
actuator speed below the fault too). docs/platform.md explains every default.

:func:`rig_platform` names the platform each rig backend carries: the sim rig is built to
this design; the serial I/O board's emulator puts its zero sensors at the lower end of the
stroke, outside this deck's tilt workspace, so on it the engine homes the actuators but
holds the deck (no cueing, tilt not measured) until the board follows this design.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from engine.params import ParamError, validate_ranges
from engine.params import ranged as _p
from engine.platform.cueing import CueingParams
from engine.platform.homing import HomingParams
from engine.platform.kinematics import KinematicsError, PlatformGeometry, PlatformKinematics
from engine.platform.targets import TargetParams
from engine.platform.tracker import TrackerParams

_D = math.radians


@dataclass(frozen=True)
class ActuatorSpec:
    """The actuators as the engine models them (all alike) [m, m/s]."""

    stroke_m: float = _p(0.152, "m", 0.01, 1.0, "travel from the retracted end (6-inch actuator)")
    speed_limit_mps: float = _p(
        0.05, "m/s", 0.001, 1.0, "set-points never move faster than this (drive's speed limit)"
    )
    lower_switch_m: float = _p(0.002, "m", 0.0, 0.1, "extension at which the lower switch trips")
    upper_switch_m: float = _p(0.150, "m", 0.01, 1.0, "extension at which the upper switch trips")
    switch_margin_m: float = _p(
        0.003, "m", 0.0, 0.05, "set-points stay this far inside the limit switches"
    )

    def __post_init__(self) -> None:
        validate_ranges(self, "actuator")
        lo, hi = self.min_setpoint_m, self.max_setpoint_m
        if not (0.0 <= self.lower_switch_m < self.upper_switch_m <= self.stroke_m and lo < hi):
            raise ParamError(
                "actuator: need 0 ≤ lower switch < upper switch ≤ stroke with room between "
                "the switch margins"
            )

    @property
    def min_setpoint_m(self) -> float:
        return self.lower_switch_m + self.switch_margin_m

    @property
    def max_setpoint_m(self) -> float:
        return self.upper_switch_m - self.switch_margin_m


@dataclass(frozen=True)
class PlatformConfig:
    """Everything the platform needs. ``geometry=None``: a rig whose deck the engine does
    not know — it homes the actuators, then holds them (no cueing, tilt not measured)."""

    geometry: PlatformGeometry | None = field(default_factory=PlatformGeometry.rear_pair)
    actuator: ActuatorSpec = field(default_factory=ActuatorSpec)
    zero_marks_m: tuple[float, ...] | None = None
    """Each actuator's zero-sensor edge [m]; None: at its level extension."""
    n_actuators: int = 2
    """Used only when ``geometry`` is None (otherwise the geometry's count)."""
    tilt_limit_rad: float = _p(
        _D(10.0), "rad", 0.01, 0.5, "the deck's tilt limit: the safety layer's tilt_limit"
    )
    tilt_rate_limit_radps: float = _p(
        _D(3.0), "rad/s", 0.001, 1.0, "the deck's tilt-rate limit: the safety layer's"
    )
    cueing: CueingParams = field(default_factory=CueingParams)
    tracker: TrackerParams = field(default_factory=TrackerParams)
    homing: HomingParams = field(default_factory=HomingParams)
    targets: TargetParams = field(default_factory=TargetParams)

    def __post_init__(self) -> None:
        validate_ranges(self, "platform")
        act = self.actuator
        lo, hi = act.min_setpoint_m, act.max_setpoint_m
        marks = self.resolved_zero_marks_m
        if not all(lo < z < hi for z in marks):
            raise ParamError(
                f"platform: zero marks {marks!r} m must lie within the usable stroke "
                f"[{lo:g}, {hi:g}] m"
            )
        cue, trk = self.cueing, self.tracker
        if not cue.tilt_limit_rad < trk.command_limit_rad <= self.tilt_limit_rad:
            raise ParamError(
                "platform: need cueing.tilt_limit_rad < tracker.command_limit_rad ≤ "
                "platform.tilt_limit_rad"
            )
        if (
            not cue.max_target_rate_radps
            <= trk.command_rate_limit_radps
            < (self.tilt_rate_limit_radps)
        ):
            raise ParamError(
                "platform: need cueing rate (+ vibration) ≤ tracker.command_rate_limit_radps "
                "< platform.tilt_rate_limit_radps"
            )
        if self.geometry is None:
            return
        kin = PlatformKinematics(self.geometry)
        worst_lo, worst_hi = self._stroke_span(kin, self.tilt_limit_rad)
        if worst_lo < lo or worst_hi > hi:
            raise ParamError(
                f"platform: the tilt box ±{math.degrees(self.tilt_limit_rad):g}° needs "
                f"extensions {worst_lo * 1e3:.1f}–{worst_hi * 1e3:.1f} mm, outside the usable "
                f"stroke {lo * 1e3:.1f}–{hi * 1e3:.1f} mm"
            )
        homing_rate = self.homing.speed_mps * kin.max_tilt_rate_per_speed()
        if homing_rate >= self.tilt_rate_limit_radps:
            raise ParamError(
                f"platform: homing at {self.homing.speed_mps:g} m/s can tilt the deck at "
                f"{math.degrees(homing_rate):.2f}°/s, beyond the tilt-rate limit"
            )

    @staticmethod
    def _stroke_span(kin: PlatformKinematics, limit_rad: float) -> tuple[float, float]:
        """Smallest and largest extension over a grid of the tilt box (corners included)."""
        lo, hi = math.inf, -math.inf
        steps = 8
        for i in range(steps + 1):
            for j in range(steps + 1):
                p = limit_rad * (2.0 * i / steps - 1.0)
                r = limit_rad * (2.0 * j / steps - 1.0)
                try:
                    ext = kin.inverse(p, r)
                except KinematicsError:
                    return -math.inf, math.inf
                lo = min(lo, *ext)
                hi = max(hi, *ext)
        return lo, hi

    @property
    def actuator_count(self) -> int:
        return self.geometry.n_actuators if self.geometry is not None else self.n_actuators

    @property
    def level_extensions_m(self) -> tuple[float, ...]:
        """Extensions [m] with the deck level (mid-stroke for a deck the engine does not know)."""
        if self.geometry is None:
            return (0.5 * self.actuator.stroke_m,) * self.n_actuators
        return PlatformKinematics(self.geometry).level_extensions_m()

    @property
    def resolved_zero_marks_m(self) -> tuple[float, ...]:
        if self.zero_marks_m is not None:
            if len(self.zero_marks_m) != self.actuator_count:
                raise ParamError(
                    f"platform: {len(self.zero_marks_m)} zero marks for "
                    f"{self.actuator_count} actuators"
                )
            return self.zero_marks_m
        return self.level_extensions_m

    @property
    def lever_m(self) -> float:
        """Actuator speed per tilt rate [m/rad] (for the safety layer's levelling speed)."""
        if self.geometry is None:
            return 0.457  # the safety layer's own default (DESIGN §8 spacing / 2)
        return 1.0 / PlatformKinematics(self.geometry).max_tilt_rate_per_speed()


def default_platform(actuator_count: int) -> PlatformConfig | None:
    """The WheelSim platform with ``actuator_count`` actuators (0: none, 2: rear pair,
    3: front centre + rear pair; 1 cannot pitch and roll: a deck the engine does not know,
    homed and held)."""
    if actuator_count == 0:
        return None
    if actuator_count == 2:
        return PlatformConfig()
    if actuator_count == 3:
        return PlatformConfig(geometry=PlatformGeometry.front_and_rear_pair())
    if actuator_count == 1:
        return PlatformConfig(geometry=None, n_actuators=1)
    raise ParamError(f"platform: {actuator_count} actuators are not supported")


SERIAL_BOARD_ZERO_MARK_M = 0.005
"""The serial board emulator's zero sensors cover at ≤ 5 mm (drivers/serial/board.py)."""


def rig_platform(driver_name: str, actuator_count: int) -> PlatformConfig | None:
    """The platform a rig backend carries (see the module docstring)."""
    if actuator_count == 0:
        return None
    if driver_name == "sim":
        return default_platform(actuator_count)
    if not 1 <= actuator_count <= 3:
        raise ParamError(f"platform: {actuator_count} actuators are not supported")
    # Homing only: at 20 mm/s (no geometry is known, so no tilt rate to keep below), from
    # the board's mid-stroke power-up position down to its 5 mm zero sensors in 3.6 s.
    return PlatformConfig(
        geometry=None,
        n_actuators=actuator_count,
        zero_marks_m=(SERIAL_BOARD_ZERO_MARK_M,) * actuator_count,
        actuator=ActuatorSpec(lower_switch_m=0.001, upper_switch_m=0.151, switch_margin_m=0.001),
        homing=HomingParams(speed_mps=0.02),
    )
