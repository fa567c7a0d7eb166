"""Homing onto the zero sensors on the sim rig, without the loop (``home_platform``).

Defaults: zero marks at the deck's level extension, 76 mm; homing at 5 mm/s; a covered
actuator rises until its sensor clears, 3 mm more, then descends onto the edge. By hand:
from 100 mm (24 mm above the mark) the descent takes 24/5 = 4.8 s; from 60 mm (covered)
the actuator rises 16 + 3 mm and comes down 3 mm: 22/5 = 4.4 s. The encoders start off by
up to ± 3 mm; after homing the engine's frame matches the truth to an encoder step.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from drivers.base import motor_command
from drivers.sim import SimActuatorConfig, SimRigConfig, SimRigDriver
from engine.platform import (
    HomingOutcome,
    HomingParams,
    HomingStatus,
    PlatformConfig,
    PlatformController,
    home_platform,
)

DT = 0.001
MARK_M = 0.076
D = math.radians


def rig(start: tuple[float, float], seed: int = 0, **changes: object) -> SimRigDriver:
    acts = SimActuatorConfig(initial_positions_m=start, **changes)  # type: ignore[arg-type]
    return SimRigDriver(SimRigConfig(seed=seed, actuators=acts))


def engine_frame_error(d: SimRigDriver, p: PlatformController) -> float:
    s = p.correct(d.read(d.time_s or 0.0))
    return max(abs(a - b) for a, b in zip(s.actuator_positions_m, d.actuators.true_m, strict=True))


@pytest.mark.parametrize(
    ("start", "seconds"),
    [
        ((0.100, 0.100), 4.8),  # both above: straight down
        ((0.060, 0.060), 4.4),  # both covered: up past the edge, back down
        ((0.100, 0.060), 4.8),  # one each way (the slower sets the time)
        ((0.0765, 0.0755), 1.3),  # either side of the mark: 0.5 + 3 + 3 mm for the covered
        ((0.110, 0.045), 7.4),  # the ends of the tilt workspace (45 mm: 31 + 3 + 3 mm)
    ],
)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_homing_finds_the_edges_and_re_zeroes(
    start: tuple[float, float], seconds: float, seed: int
) -> None:
    d = rig(start, seed)
    offsets = list(d.actuators.offset_m)
    assert engine_frame_error(d, PlatformController(PlatformConfig(), DT)) > 0.0
    p = PlatformController(PlatformConfig(), DT)
    t, outcome = home_platform(d, p)
    assert outcome is HomingOutcome.HOMED, p.homing_reason
    # The encoder offsets do not change the time: the sensors see the truth and the
    # ramps start where the drives are. Each drive's lag and droop add a few tens of ms.
    assert t == pytest.approx(seconds, abs=0.1)
    # Each drive stopped on its edge, within its lag (5 mm/s × 26 ms) and an encoder step.
    for x in d.actuators.true_m:
        assert MARK_M - 0.0002 <= x <= MARK_M + 1e-9
    # The engine's frame is the truth now, to the encoder step and the slip of the move.
    assert engine_frame_error(d, p) < 2e-5
    assert p.offsets_m == pytest.approx(offsets, abs=2e-5)


def test_a_covered_actuator_rises_by_the_backoff_before_its_final_descent() -> None:
    d = rig((0.060, 0.080))
    p = PlatformController(PlatformConfig(), DT)
    p.start_homing()
    highest = 0.0
    for k in range(1, 8000):
        s = p.correct(d.read(k * DT))
        d.write(motor_command(0.0, 0.0, p.to_rig(p.homing_update(k * DT, s))))
        highest = max(highest, d.actuators.true_m[0])
        if p.homing_outcome() is not HomingOutcome.RUNNING:
            break
    assert p.homing_outcome() is HomingOutcome.REZERO
    assert highest == pytest.approx(MARK_M + 0.003, abs=0.0003)
    p.rezero()
    assert p.homing_outcome() is HomingOutcome.HOMED
    # After the re-zero the routine's hold set-points are in the new frame: the marks.
    s = p.correct(d.read(8000 * DT))
    assert p.homing_update(8000 * DT, s) == pytest.approx((MARK_M, MARK_M), abs=3e-4)


def test_a_dead_zero_sensor_fails_before_the_deck_tilts_too_far() -> None:
    d = rig((0.080, 0.080))
    d.actuators.dead_zero_sensors = 0b10
    p = PlatformController(PlatformConfig(), DT)
    t, outcome = home_platform(d, p)
    assert outcome is HomingOutcome.FAILED
    assert "before every zero sensor was found" in p.homing_reason
    # Actuator 1 alone going down tilts the deck at ~(δ/0.4 m) in pitch and in roll: 9.5°
    # after δ ≈ 66 mm, 13 s at 5 mm/s — the safety layer's 10° is never reached.
    pitch, roll = p.pitch_rad, p.roll_rad
    assert D(9.5) < max(abs(pitch), abs(roll)) < D(9.6)
    assert t == pytest.approx(13.6, abs=0.5)
    assert p.offsets_m == (0.0, 0.0)  # nothing re-zeroed


def test_on_a_deck_the_engine_does_not_know_the_search_stays_inside_the_stroke() -> None:
    d = rig((0.080, 0.080))
    d.actuators.dead_zero_sensors = 0b10
    reading = d.read(0.0).actuator_positions_m[1]  # 80 mm + its power-up offset
    cfg = PlatformConfig(geometry=None, n_actuators=2, zero_marks_m=(MARK_M, MARK_M))
    p = PlatformController(cfg, DT)
    t, outcome = home_platform(d, p)
    assert outcome is HomingOutcome.FAILED
    assert "actuator 1: zero sensor edge not found between 5.0 and 147.0 mm" in p.homing_reason
    # The window is in the encoder's (not yet re-zeroed) frame: (reading − 5 mm) / 5 mm/s.
    assert t == pytest.approx((reading - 0.005) / 0.005, abs=0.01)


def test_a_homing_that_outlasts_its_timeout_fails() -> None:
    d = rig((0.080, 0.080))
    d.actuators.dead_zero_sensors = 0b10
    cfg = dataclasses.replace(PlatformConfig(), homing=HomingParams(timeout_s=2.0))
    p = PlatformController(cfg, DT)
    t, outcome = home_platform(d, p)
    assert outcome is HomingOutcome.FAILED and "no zero sensor edge after 2 s" in p.homing_reason
    assert t == pytest.approx(2.0, abs=0.01)
    # Both actuators stop where they are: the other one had found its edge already.
    assert d.actuators.true_m[0] == pytest.approx(MARK_M, abs=3e-4)
    before = list(d.actuators.true_m)
    for k in range(1, 200):
        d.write(motor_command(0.0, 0.0, p.to_rig(p.homing_update(t + k * DT, d.read(t + k * DT)))))
    assert d.actuators.true_m == pytest.approx(before, abs=1e-4)


def test_a_limit_switch_mid_move_stops_that_actuator_at_once_and_fails() -> None:
    d = rig((0.100, 0.100))
    p = PlatformController(PlatformConfig(), DT)
    p.start_homing()
    tripped_at = None
    for k in range(1, 3000):
        t = k * DT
        if k == 1000:
            d.actuators.forced_limit_flags = 0b10  # actuator 0's upper switch trips
        s = p.correct(d.read(t))
        setpoints = p.homing_update(t, s)
        if tripped_at is None and s.limit_flags:
            tripped_at = (s.actuator_positions_m, setpoints)
        d.write(motor_command(0.0, 0.0, p.to_rig(setpoints)))
    assert p.homing is not None and p.homing.status is HomingStatus.FAILED
    assert "actuator 0 ran onto a limit switch (flags 0b10)" in p.homing_reason
    assert tripped_at is not None
    positions, setpoints = tripped_at
    assert setpoints == positions  # the same tick: held where they are
    assert d.actuators.true_m[1] == pytest.approx(0.100 - 0.005 * 1.0, abs=5e-4)  # held too


def test_homing_speed_is_the_configured_one() -> None:
    d = rig((0.105, 0.105))
    cfg = dataclasses.replace(PlatformConfig(), homing=HomingParams(speed_mps=0.002))
    p = PlatformController(cfg, DT)
    t, outcome = home_platform(d, p)
    assert outcome is HomingOutcome.HOMED
    assert t == pytest.approx((0.105 - MARK_M) / 0.002, abs=0.1)  # 14.5 s


def test_a_deck_that_starts_beyond_the_cueing_limit_may_home_back_towards_level() -> None:
    # 9.8° nose down at power-up (the safety layer faults only beyond 10°): homing brings it
    # back; only a deck tilting *further* than where it started is stopped.
    d = rig((0.110, 0.110))
    p = PlatformController(PlatformConfig(), DT)
    _t, outcome = home_platform(d, p)
    assert outcome is HomingOutcome.HOMED, p.homing_reason
