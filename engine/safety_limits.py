"""What the safety layer enforces: fault codes, the safe action per code, and the limits.

This module owns the vocabulary shared by the per-tick checks (:mod:`engine.safety`) and
the session supervisor (:mod:`engine.supervisor`): the :class:`FaultCode` a breach latches,
the :data:`SAFE_ACTIONS` table saying what the motors and the platform do for each code,
and :class:`SafetyLimits`, every threshold as a validated field with its unit, range and
one line of documentation (docs/safety.md explains each default). The limits sit a little
above the engine's own operating limits (rig torque limit, platform cueing limits), so the
safety layer only trips when the layer below has already failed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, NamedTuple

from engine.params import ParamError, validate_ranges
from engine.params import ranged as _p


class FaultCode(StrEnum):
    """Why the supervisor left normal operation; the value is the code shown to users."""

    TORQUE_LIMIT = "torque_limit"
    SPEED_LIMIT = "speed_limit"
    ACCEL_LIMIT = "accel_limit"
    TILT_LIMIT = "tilt_limit"
    TILT_RATE_LIMIT = "tilt_rate_limit"
    ACTUATOR_TRAVEL = "actuator_travel"
    ENCODER_STALE = "encoder_stale"
    ENCODER_JUMP = "encoder_jump"
    NON_FINITE = "non_finite"
    DRIVER_FAULT = "driver_fault"
    DRIVER_HEARTBEAT_LOST = "driver_heartbeat_lost"
    APP_HEARTBEAT_LOST = "app_heartbeat_lost"
    DEADLINE_OVERRUN = "deadline_overrun"
    INSTABILITY = "instability"
    LIMIT_SWITCH = "limit_switch"
    ESTOP_INPUT = "estop_input"
    ESTOP_COMMAND = "estop_command"
    LINK_LOST = "link_lost"
    CALIBRATION_FAILED = "calibration_failed"
    HOMING_FAILED = "homing_failed"


class SafeAction(NamedTuple):
    """What the outputs do once a code has latched.

    ``brake``: a controlled braking ramp of the rollers (else zero motor torque at once).
    ``level``: after holding ``level_delay_s``, ramp the platform to level (else hold).
    """

    brake: bool
    level: bool


_ZERO_LEVEL = SafeAction(brake=False, level=True)
_ZERO_HOLD = SafeAction(brake=False, level=False)

SAFE_ACTIONS: dict[FaultCode, SafeAction] = {
    # The control loop or the motion itself misbehaved; the rig's sensors are still
    # trusted, so the platform can be brought back level.
    FaultCode.TORQUE_LIMIT: _ZERO_LEVEL,
    FaultCode.SPEED_LIMIT: _ZERO_LEVEL,
    FaultCode.ACCEL_LIMIT: _ZERO_LEVEL,
    FaultCode.TILT_LIMIT: _ZERO_LEVEL,
    FaultCode.ENCODER_STALE: _ZERO_LEVEL,
    FaultCode.ENCODER_JUMP: _ZERO_LEVEL,
    FaultCode.DEADLINE_OVERRUN: _ZERO_LEVEL,
    FaultCode.INSTABILITY: _ZERO_LEVEL,
    # The roller sweep was refused (blocked wheel, implausible fit, timeout): its own
    # safe_stop has zeroed the motors; nothing else moved.
    FaultCode.CALIBRATION_FAILED: _ZERO_LEVEL,
    # The platform or the link to it cannot be trusted: command no motion, hold.
    FaultCode.TILT_RATE_LIMIT: _ZERO_HOLD,
    FaultCode.ACTUATOR_TRAVEL: _ZERO_HOLD,
    FaultCode.LIMIT_SWITCH: _ZERO_HOLD,
    FaultCode.NON_FINITE: _ZERO_HOLD,
    FaultCode.DRIVER_FAULT: _ZERO_HOLD,
    FaultCode.DRIVER_HEARTBEAT_LOST: _ZERO_HOLD,
    FaultCode.LINK_LOST: _ZERO_HOLD,
    # A platform actuator did not find its zero sensor: its position is not trusted.
    FaultCode.HOMING_FAILED: _ZERO_HOLD,
    # E-stop: the hardware removes drive power anyway; nothing moves until cleared.
    FaultCode.ESTOP_INPUT: _ZERO_HOLD,
    FaultCode.ESTOP_COMMAND: _ZERO_HOLD,
    # The rig is healthy, only the clinic side is gone: a controlled stop, then level.
    FaultCode.APP_HEARTBEAT_LOST: SafeAction(brake=True, level=True),
}

_INT_FIELDS = ("heartbeat_ticks", "overrun_ticks", "instability_reversals")


@dataclass(frozen=True)
class SafetyLimits:
    """Every threshold of the safety layer (DESIGN §6); docs/safety.md says why each."""

    torque_soft_limit_nm: float = _p(
        8.0, "N·m", 0.1, 200.0, "motor torque commands are clamped to ± this (rig limit)"
    )
    torque_hard_limit_nm: float = _p(
        10.0, "N·m", 0.1, 250.0, "a proposed or measured torque beyond ± this faults"
    )
    speed_limit_mps: float = _p(4.0, "m/s", 0.5, 10.0, "roller rim speed that faults")
    accel_limit_mps2: float = _p(
        30.0, "m/s²", 1.0, 500.0, "mean roller acceleration over accel_window_s that faults"
    )
    accel_window_s: float = _p(0.02, "s", 0.001, 1.0, "window of the acceleration check")
    tilt_limit_rad: float = _p(
        math.radians(10.0), "rad", 0.01, 0.5, "platform |pitch| or |roll| that faults"
    )
    tilt_rate_limit_radps: float = _p(
        math.radians(3.0), "rad/s", 0.001, 1.0, "mean tilt rate over tilt_rate_window_s"
    )
    tilt_rate_window_s: float = _p(0.05, "s", 0.001, 1.0, "window of the tilt-rate check")
    actuator_stroke_m: float = _p(0.152, "m", 0.001, 2.0, "actuator travel from its zero")
    actuator_margin_m: float = _p(
        0.005, "m", 0.0, 0.1, "position beyond [0, stroke] by more than this faults"
    )
    encoder_jump_mps: float = _p(
        10.0, "m/s", 1.0, 100.0, "encoder step in one tick implying this speed faults"
    )
    encoder_stale_s: float = _p(
        0.05, "s", 0.002, 1.0, "counts frozen this long while the speed says moving faults"
    )
    encoder_stale_speed_mps: float = _p(
        0.1, "m/s", 0.01, 2.0, "speed estimate above which the counts must change"
    )
    encoder_stale_drive_s: float = _p(
        0.5, "s", 0.01, 5.0, "counts frozen this long while the motor drives hard faults"
    )
    encoder_stale_drive_torque_nm: float = _p(
        4.0, "N·m", 0.1, 200.0, "measured motor torque counted as driving hard"
    )
    heartbeat_ticks: int = _p(5, "ticks", 1, 1000, "ticks without a new driver seq that fault")
    app_heartbeat_timeout_s: float = _p(
        0.5, "s", 0.01, 60.0, "app heartbeat age that stops a session"
    )
    overrun_ticks: int = _p(5, "ticks", 1, 1000, "deadline overruns in a row that fault")
    instability_window_s: float = _p(
        0.5, "s", 0.01, 5.0, "sliding window of the oscillation detector"
    )
    instability_reversals: int = _p(
        6, "1", 3, 1000, "large reversals within the window that fault (≥ (n−1)/2W Hz)"
    )
    instability_torque_band_nm: float = _p(
        1.0, "N·m", 0.01, 100.0, "torque swing counted as a reversal (hysteresis)"
    )
    instability_speed_band_mps: float = _p(
        0.1, "m/s", 0.001, 5.0, "speed swing counted as a reversal (hysteresis)"
    )
    instability_lowpass_hz: float = _p(
        100.0, "Hz", 1.0, 10000.0, "low-pass before the oscillation detector (band top)"
    )
    brake_decel_mps2: float = _p(1.0, "m/s²", 0.05, 10.0, "controlled stop: reference decel")
    brake_torque_nm: float = _p(2.0, "N·m", 0.0, 200.0, "controlled stop: largest braking torque")
    brake_gain_nm_per_mps: float = _p(
        5.0, "N·m/(m/s)", 0.0, 1000.0, "controlled stop: torque per speed error"
    )
    brake_settle_s: float = _p(
        1.0, "s", 0.0, 10.0, "controlled stop: extra time after the ramp before torque off"
    )
    stop_speed_mps: float = _p(0.05, "m/s", 0.0, 1.0, "speed counted as at rest")
    level_delay_s: float = _p(1.0, "s", 0.0, 60.0, "hold the platform this long, then level")
    level_rate_radps: float = _p(
        math.radians(1.0), "rad/s", 0.001, 0.1, "platform tilt rate while levelling"
    )
    actuator_lever_m: float = _p(
        0.457, "m", 0.05, 5.0, "actuator distance from the pivot (0.914 m spacing / 2)"
    )
    clear_quiet_s: float = _p(
        0.5, "s", 0.0, 60.0, "no breach for this long before a fault may be cleared"
    )

    def __post_init__(self) -> None:
        validate_ranges(self, "safety")
        for name in _INT_FIELDS:
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool):
                raise ParamError(f"safety.{name} must be a whole number, got {value!r}")
        if self.torque_hard_limit_nm < self.torque_soft_limit_nm:
            raise ParamError(
                "safety.torque_hard_limit_nm must be ≥ safety.torque_soft_limit_nm "
                f"({self.torque_hard_limit_nm:g} < {self.torque_soft_limit_nm:g} N·m)"
            )
        if self.brake_torque_nm > self.torque_soft_limit_nm:
            raise ParamError(
                "safety.brake_torque_nm must be ≤ safety.torque_soft_limit_nm "
                f"({self.brake_torque_nm:g} > {self.torque_soft_limit_nm:g} N·m)"
            )

    @property
    def level_rate_mps(self) -> float:
        """Largest actuator set-point speed while levelling [m/s]: tilt rate × lever arm.

        Two actuators at ±lever from the pivot moving oppositely at v tilt at v / lever, so
        no actuator faster than this can tilt the platform faster than level_rate_radps.
        """
        return self.level_rate_radps * self.actuator_lever_m


def describe_limits() -> list[dict[str, Any]]:
    """One row per limit: name, default, unit, range, doc (for docs and the CLI)."""
    rows: list[dict[str, Any]] = []
    for f in dataclasses.fields(SafetyLimits):
        meta = f.metadata
        rows.append(
            {
                "name": f"safety.{f.name}",
                "default": f.default,
                "unit": meta["unit"],
                "min": meta["min"],
                "max": meta["max"],
                "doc": meta["doc"],
            }
        )
    return rows
