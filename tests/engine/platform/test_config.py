"""The platform's configuration checks, the rig profiles, and the controller's frames.

By hand, the default deck (two vertical actuators 0.2 m behind the pivot, 0.2 m either
side, 0.4 m long at level, level at 76 mm): at the corner (+10°, +10°) of the tilt box the
right-rear actuator retracts by about 0.2 sin 10° + 0.2 sin 10° = 69.5 mm to ~6.7 mm, inside
the usable stroke 5–147 mm (switches at 2 and 150 mm, 3 mm margins).
"""

from __future__ import annotations

import math

import pytest

from drivers.base import RigCommand, RigSensors
from engine.params import ParamError
from engine.platform import (
    ActuatorSpec,
    CueingParams,
    HomingParams,
    PlatformConfig,
    PlatformController,
    PlatformGeometry,
    PlatformKinematics,
    TrackerParams,
    default_platform,
    rig_platform,
)

D = math.radians


def sensors(positions: tuple[float, ...]) -> RigSensors:
    return RigSensors(0.0, 0, 0, 0.0, 0.0, False, "", positions, 0, 0b11, 1)


def test_default_tilt_box_fits_the_stroke_by_hand() -> None:
    cfg = PlatformConfig()
    kin = PlatformKinematics(cfg.geometry)  # type: ignore[arg-type]
    lo, hi = PlatformConfig._stroke_span(kin, D(10.0))
    assert lo == pytest.approx(0.0067, abs=2e-4) and hi == pytest.approx(0.1456, abs=2e-4)
    assert cfg.actuator.min_setpoint_m == pytest.approx(0.005)
    assert cfg.actuator.max_setpoint_m == pytest.approx(0.147)
    assert cfg.level_extensions_m == pytest.approx((0.076, 0.076))
    assert cfg.resolved_zero_marks_m == cfg.level_extensions_m
    assert cfg.lever_m == pytest.approx(0.2)
    assert cfg.cueing.tilt_limit_rad < cfg.tracker.command_limit_rad < cfg.tilt_limit_rad


def test_inconsistent_configurations_are_refused() -> None:
    with pytest.raises(ParamError, match="tilt box"):
        PlatformConfig(geometry=PlatformGeometry.rear_pair(behind_m=0.457, half_spacing_m=0.457))
    with pytest.raises(ParamError, match="zero marks"):
        PlatformConfig(zero_marks_m=(0.004, 0.076))
    with pytest.raises(ParamError, match="command_limit"):
        PlatformConfig(tracker=TrackerParams(command_limit_rad=D(9.0)))
    with pytest.raises(ParamError, match="command_rate_limit"):
        PlatformConfig(cueing=CueingParams(rate_limit_radps=D(2.9)))
    with pytest.raises(ParamError, match="homing"):
        PlatformConfig(homing=HomingParams(speed_mps=0.011))  # 0.011 × 5 = 3.15°/s
    with pytest.raises(ParamError, match="switch"):
        ActuatorSpec(lower_switch_m=0.1, upper_switch_m=0.05)


def test_rig_profiles() -> None:
    assert rig_platform("sim", 0) is None
    sim = rig_platform("sim", 2)
    assert sim is not None and sim.geometry is not None and sim.actuator_count == 2
    three = default_platform(3)
    assert three is not None and three.actuator_count == 3
    one = default_platform(1)  # one actuator cannot pitch and roll: homed, then held
    assert one is not None and one.geometry is None and one.level_extensions_m == (0.076,)
    with pytest.raises(ParamError, match="not supported"):
        default_platform(4)
    serial = rig_platform("serial", 2)
    assert serial is not None and serial.geometry is None
    assert serial.resolved_zero_marks_m == (0.005, 0.005)
    assert serial.level_extensions_m == (0.076, 0.076)


def test_frames_round_trip_and_stay_cheap_when_nothing_is_corrected() -> None:
    p = PlatformController(PlatformConfig(), 0.001)
    raw = sensors((0.0781, 0.0743))
    assert p.correct(raw) is raw  # not homed yet: the same record
    p.offsets_m = (0.002, -0.0017)
    p._offset = True
    fixed = p.correct(raw)
    assert fixed.actuator_positions_m == pytest.approx((0.0761, 0.0760))
    assert fixed[:7] == raw[:7] and fixed[8:] == raw[8:]
    assert p.to_rig(fixed.actuator_positions_m) == pytest.approx(raw.actuator_positions_m)
    assert p.to_rig(()) == ()
    cmd = RigCommand(1.0, -1.0, (0.0761, 0.0760))
    assert p.to_rig_command(cmd)[2] == pytest.approx((0.0781, 0.0743))
    assert p.to_rig_command(RigCommand(1.0, -1.0, ())) == RigCommand(1.0, -1.0, ())


def test_measure_and_update_edge_cases() -> None:
    p = PlatformController(PlatformConfig(), 0.001)
    assert p.measure((0.076, 0.076)) == pytest.approx((0.0, 0.0), abs=1e-12)
    bad = p.measure((0.076,))
    assert math.isnan(bad[0]) and p.measure_failures == 1

    class Still:
        x_m = y_m = heading_rad = speed_mps = accel_mps2 = yaw_rate_radps = 0.0
        sin_pitch = sin_roll = 0.0

    assert p.update(Still()) == ()  # no session yet: hold
    serial = rig_platform("serial", 2)
    assert serial is not None
    unknown = PlatformController(serial, 0.001)
    assert unknown.measure((0.01, 0.1)) == (0.0, 0.0)
    assert unknown.update(Still()) == ()
