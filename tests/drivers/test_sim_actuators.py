"""The sim rig's platform actuators: drive, stroke, speed limit, switches, zero sensor, encoder.

Defaults: stroke 152 mm, 50 mm/s, position loop τ = 20 ms (× 1 ± 30 % per drive),
switches at 2 and 150 mm, zero sensor covered at and below 76 mm, encoder steps of 10 µm
with a power-up offset within ± 3 mm. ``exact`` below removes the random parts so the
numbers can be checked by hand.
"""

from __future__ import annotations

import itertools
import math

import pytest

from drivers.base import RigCommand
from drivers.sim import SimActuatorConfig, SimRigConfig, SimRigDriver

DT = 0.001


def exact(**changes: object) -> SimRigDriver:
    base: dict[str, object] = {
        "offset_max_m": 0.0,
        "slip_per_m": 0.0,
        "droop_max_m": 0.0,
        "lag_spread": 0.0,
        "initial_positions_m": (0.076, 0.076),
    }
    base.update(changes)
    acts = SimActuatorConfig(**base)  # type: ignore[arg-type]
    return SimRigDriver(SimRigConfig(actuators=acts))


def run(d: SimRigDriver, setpoints: tuple[float, ...], seconds: float) -> list[tuple[float, ...]]:
    t0 = d.time_s if d.time_s is not None else d.read(0.0).t_s
    out = []
    for k in range(1, round(seconds / DT) + 1):
        d.write(RigCommand(0.0, 0.0, setpoints))
        out.append(d.read(t0 + k * DT).actuator_positions_m)
    return out


def test_readings_flags_and_defaults() -> None:
    d = SimRigDriver()
    s = d.read(0.0)
    assert len(s.actuator_positions_m) == 2
    act = d.actuators
    for i in range(2):
        assert abs(act.true_m[i] - 0.076) <= 0.004  # parked within ± 4 mm of the mark
        assert abs(act.offset_m[i]) <= 0.003
        assert s.actuator_positions_m[i] == pytest.approx(act.true_m[i] + act.offset_m[i], abs=5e-6)
    assert s.zero_flags == sum(1 << i for i in range(2) if act.true_m[i] <= 0.076)
    assert s.limit_flags == 0
    assert SimRigDriver(SimRigConfig(actuators=SimActuatorConfig(count=0))).read(0.0)[7:10] == (
        (),
        0,
        0,
    )


def test_first_order_lag_then_speed_limit() -> None:
    d = exact()
    # A 1 mm step: below the speed limit (1 mm × (1 − e^−1/20)/1 ms = 49 mm/s at first),
    # so after one time constant (20 ms) it has covered 63.2 %.
    hist = run(d, (0.077, 0.076), 0.020)
    assert hist[-1][0] - 0.076 == pytest.approx(0.001 * (1 - math.exp(-1.0)), abs=1e-5)
    # A 40 mm step: the 50 mm/s speed limit binds; 0.1 s covers 5 mm.
    d = exact()
    hist = run(d, (0.116, 0.076), 0.1)
    assert hist[-1][0] - 0.076 == pytest.approx(0.005, abs=1e-5)
    steps = [b[0] - a[0] for a, b in itertools.pairwise(hist)]
    assert max(steps) <= 0.05 * DT + 1e-5  # one encoder step of quantisation


def test_set_points_are_clamped_to_the_stroke_and_switches_stop_the_drive() -> None:
    d = exact()
    run(d, (1.0, -1.0), 3.0)  # beyond both ends: clamped to [0, 152] mm, and the
    s = d.read(d.time_s or 0.0)  # drives stop where they trip their switches
    assert d.actuators.true_m[0] == pytest.approx(0.150, abs=1e-12)
    assert d.actuators.true_m[1] == pytest.approx(0.002, abs=1e-12)
    assert s.limit_flags == 0b0110  # actuator 0 upper (bit 1), actuator 1 lower (bit 2)
    assert d.actuators.setpoints_m == (0.152, 0.0)
    # It may back off its switch.
    run(d, (0.100, 0.050), 2.0)
    assert d.actuators.true_m == pytest.approx([0.100, 0.050], abs=1e-6)
    assert d.read(d.time_s or 0.0).limit_flags == 0


def test_zero_sensor_covers_at_and_below_the_mark() -> None:
    d = exact(initial_positions_m=(0.070, 0.080))
    assert d.read(0.0).zero_flags == 0b01
    run(d, (0.080, 0.070), 1.0)
    assert d.read(d.time_s or 0.0).zero_flags == 0b10
    d.actuators.dead_zero_sensors = 0b10
    assert d.read(d.time_s or 0.0).zero_flags == 0


def test_encoder_offset_drift_and_quantisation() -> None:
    d = exact(offset_max_m=0.003, slip_per_m=0.01)
    act = d.actuators
    s = d.read(0.0)
    for i in range(2):
        assert s.actuator_positions_m[i] == pytest.approx(0.076 + act.offset_m[i], abs=5e-6)
        assert round(s.actuator_positions_m[i] / 1e-5) * 1e-5 == pytest.approx(
            s.actuator_positions_m[i], abs=1e-12
        )
    # The drive closes its loop on the encoder: a set-point is where the *encoder* goes.
    target = s.actuator_positions_m[0] + 0.02
    run(d, (target, s.actuator_positions_m[1]), 2.0)
    s2 = d.read(d.time_s or 0.0)
    assert s2.actuator_positions_m[0] == pytest.approx(target, abs=2e-5)
    # 20 mm of travel at 1 % slip: the encoder has drifted 0.2 mm from the truth.
    assert abs(act.slip_m[0]) == pytest.approx(0.0002, rel=0.01)
    assert s2.actuator_positions_m[0] - act.true_m[0] == pytest.approx(
        act.offset_m[0] + act.slip_m[0], abs=6e-6
    )


def test_holds_on_empty_bad_or_non_finite_set_points_and_on_estop() -> None:
    d = exact()
    run(d, (0.090, 0.090), 0.01)
    moving = d.actuators.true_m[0]
    assert 0.076 < moving < 0.090
    run(d, (), 0.5)  # hold: stops where it was told to hold
    held = d.actuators.true_m[0]
    assert held == pytest.approx(moving, abs=2e-5)
    for bad in ((0.1,), (0.1, 0.1, 0.1), (math.nan, 0.1), (0.1, math.inf)):
        run(d, bad, 0.05)
    assert d.actuators.rejected == 4 * 50  # every tick of every bad command
    assert d.actuators.true_m[0] == pytest.approx(held, abs=1e-12)
    d.estop_pressed = True
    run(d, (0.140, 0.140), 0.5)
    assert d.actuators.true_m[0] == pytest.approx(held, abs=1e-12)  # drives unpowered
    d.estop_pressed = False
    d.safe_stop()
    assert d.actuators.holding


def test_forced_limit_flags_stop_that_actuator() -> None:
    d = exact()
    d.actuators.forced_limit_flags = 0b01  # actuator 0's lower switch reports tripped
    run(d, (0.100, 0.100), 1.0)
    s = d.read(d.time_s or 0.0)
    assert s.limit_flags & 0b01
    assert d.actuators.true_m[0] == pytest.approx(0.076, abs=1e-12)
    assert d.actuators.true_m[1] == pytest.approx(0.100, abs=1e-5)


def test_seeded_truth_differs_per_drive_and_is_reproducible() -> None:
    a, b = SimRigDriver(SimRigConfig(seed=4)), SimRigDriver(SimRigConfig(seed=4))
    assert a.actuators.offset_m == b.actuators.offset_m
    assert a.actuators.lag_s == b.actuators.lag_s
    assert all(0.014 <= lag <= 0.026 for lag in a.actuators.lag_s)
    assert a.actuators.lag_s[0] != a.actuators.lag_s[1]
    assert SimRigDriver(SimRigConfig(seed=5)).actuators.offset_m != a.actuators.offset_m


@pytest.mark.parametrize(
    "changes",
    [
        {"count": 4},
        {"count": True},
        {"stroke_m": 0.0},
        {"zero_mark_m": 0.151},
        {"lower_switch_m": 0.08},
        {"lag_spread": 1.0},
        {"initial_positions_m": (0.1,)},
        {"speed_limit_mps": math.nan},
    ],
)
def test_config_is_validated(changes: dict[str, object]) -> None:
    with pytest.raises(ValueError, match=r"sim\.actuators"):
        SimActuatorConfig(**changes)  # type: ignore[arg-type]
