"""The simulated rig against answers a reader can check by hand.

Default rig: I_w = 0.10 kg·m², r_w = 0.305 m, I_r = 0.025 kg·m², r_roller = 0.088 m,
I_m = 4e-4 kg·m², N = 4, so m_phys = 0.10/0.305² + (0.025 + 16·4e-4)/0.088²
= 1.07498 + 4.05475 = 5.12973 kg, and 1 N·m of motor torque is 4/0.088 = 45.4545 N at the rim.
"""

from __future__ import annotations

import math

import pytest

from drivers import driver_names, open_driver
from drivers.base import HandTorqueInput, RigCommand, RigDriver
from drivers.sim import (
    FRICTION_FACTOR_RANGE,
    MASS_FACTOR_RANGE,
    SimRigConfig,
    SimRigDriver,
    rim_mass_kg,
)

M_PHYS_KG = 0.10 / 0.305**2 + (0.025 + 16 * 4e-4) / 0.088**2  # 5.12973 kg
FORCE_PER_TORQUE = 4.0 / 0.088  # 45.4545 N per N·m


def ideal(**changes: object) -> SimRigConfig:
    """Nominal rig with no perturbation, noise, friction or lag unless asked for."""
    base: dict[str, object] = {
        "perturb": False,
        "encoder_noise_counts": 0.0,
        "torque_ripple_frac": 0.0,
        "bearing_friction_n": 0.0,
        "viscous_friction_nspm": 0.0,
        "motor_lag_s": 0.0,
    }
    base.update(changes)
    return SimRigConfig(**base)  # type: ignore[arg-type]


def run(driver: SimRigDriver, t_end_s: float, cmd: RigCommand, rate_hz: float = 1000.0) -> None:
    """Loop-style ticks from the driver's clock (or 0) to ``t_end_s``."""
    t0 = driver.time_s
    if t0 is None:
        driver.read(0.0)
        t0 = 0.0
    k0 = round(t0 * rate_hz)
    for k in range(k0 + 1, round(t_end_s * rate_hz) + 1):
        driver.write(cmd)
        driver.read(k / rate_hz)


def test_rim_mass_by_hand() -> None:
    assert abs(M_PHYS_KG - 5.12973) < 1e-5
    assert rim_mass_kg(SimRigConfig()) == pytest.approx(M_PHYS_KG, rel=1e-12)
    d = SimRigDriver(ideal())
    assert d.truth.left.mass_kg == d.truth.right.mass_kg == pytest.approx(M_PHYS_KG)


def test_constant_torque_accelerates_linearly() -> None:
    # τ = 0.5 N·m → F = 22.727 N → a = 4.4305 m/s²; after 1 s v = 4.4305 m/s, p = 2.2153 m.
    d = SimRigDriver(ideal())
    run(d, 1.0, RigCommand(0.5, -0.5))
    a = 0.5 * FORCE_PER_TORQUE / M_PHYS_KG
    assert a == pytest.approx(4.4305, abs=1e-4)
    v_l, v_r = d.wheel_speed_mps
    assert v_l == pytest.approx(a * 1.0, rel=1e-9)
    assert v_r == pytest.approx(-a * 1.0, rel=1e-9)
    assert d.rim_position_m[0] == pytest.approx(0.5 * a, rel=1e-9)


def test_lagged_torque_is_integrated_exactly() -> None:
    # With lag T the drive force is F(1 − e^{−t/T}); v = F/m·(t − T(1 − e^{−t/T})).
    lag = 0.02
    d = SimRigDriver(ideal(motor_lag_s=lag))
    run(d, 0.05, RigCommand(1.0, 1.0))
    t = 0.05
    expected = FORCE_PER_TORQUE / M_PHYS_KG * (t - lag * (1 - math.exp(-t / lag)))
    assert d.wheel_speed_mps[0] == pytest.approx(expected, rel=1e-9)


def test_hand_torque_drives_the_rim() -> None:
    # 10 N·m on a 0.305 m wheel is 32.787 N at the rim; after 0.5 s v = 3.1958 m/s.
    d = SimRigDriver(ideal())
    d.read(0.0)
    d.apply_hand_torque_nm(10.0, math.nan)
    run(d, 0.5, RigCommand(0.0, 0.0))
    assert d.wheel_speed_mps[0] == pytest.approx(10.0 / 0.305 / M_PHYS_KG * 0.5, rel=1e-9)
    assert d.wheel_speed_mps[1] == 0.0


@pytest.mark.parametrize("substep_s", [0.001, 0.0005])
def test_viscous_coast_down_is_exponential(substep_s: float) -> None:
    # b = 5 N·s/m → time constant m/b = 1.02595 s; after one time constant v = v0/e.
    b = 5.0
    d = SimRigDriver(ideal(viscous_friction_nspm=b, substep_s=substep_s))
    d.read(0.0)
    d.apply_hand_torque_nm(0.0, 0.0)
    d._state = (0.0, 0.0, 2.0, 2.0, 0.0, 0.0)  # start coasting at 2 m/s
    tau = M_PHYS_KG / b
    run(d, 3.0, RigCommand(0.0, 0.0))
    assert tau == pytest.approx(1.02595, abs=1e-5)
    assert d.wheel_speed_mps[0] == pytest.approx(2.0 * math.exp(-3.0 / tau), rel=1e-5)
    assert d.rim_position_m[0] == pytest.approx(2.0 * tau * (1 - math.exp(-3.0 / tau)), rel=1e-6)


def test_coulomb_friction_decelerates_at_fc_over_m() -> None:
    # 5 N of Coulomb friction: deceleration 0.97471 m/s², 2 m/s → 1.02529 m/s after 1 s.
    d = SimRigDriver(ideal(bearing_friction_n=5.0))
    d.read(0.0)
    d._state = (0.0, 0.0, 2.0, -2.0, 0.0, 0.0)
    run(d, 1.0, RigCommand(0.0, 0.0))
    assert d.wheel_speed_mps[0] == pytest.approx(2.0 - 5.0 / M_PHYS_KG, rel=1e-6)
    assert d.wheel_speed_mps[1] == pytest.approx(-(2.0 - 5.0 / M_PHYS_KG), rel=1e-6)


def test_blocked_wheel_is_stable() -> None:
    # 1000 N of friction against 45 N of drive: the wheel creeps (tanh), never oscillates.
    d = SimRigDriver(ideal(bearing_friction_n=1000.0, viscous_friction_nspm=20.0))
    run(d, 1.0, RigCommand(1.0, -1.0))
    v_l, v_r = d.wheel_speed_mps
    assert 0.0 < v_l < 0.005 * math.atanh(FORCE_PER_TORQUE / 1000.0) * 1.01
    assert v_r == pytest.approx(-v_l)


def test_torque_is_clamped_to_the_limit() -> None:
    d = SimRigDriver(ideal())
    run(d, 0.01, RigCommand(100.0, -100.0))
    assert d.motor_torque_nm == (8.0, -8.0)
    assert d.read(0.011).motor_left_torque_nm == 8.0


def test_motor_lag_reaches_63_percent_after_one_time_constant() -> None:
    d = SimRigDriver(ideal(motor_lag_s=0.01))
    run(d, 0.01, RigCommand(2.0, 1.0))
    assert d.motor_torque_nm[0] == pytest.approx(2.0 * (1 - math.exp(-1)), rel=1e-12)
    assert d.motor_torque_nm[0] == pytest.approx(1.2642, abs=1e-4)
    assert d.motor_torque_nm[1] == pytest.approx(0.63212, abs=1e-5)


def test_encoder_counts_floor_of_roller_angle() -> None:
    d = SimRigDriver(ideal())
    run(d, 0.3, RigCommand(0.3, -0.2))
    s = d.read(0.3)
    counts_per_m = 65536 / (2 * math.pi * 0.088)  # 118 527 counts per metre of rim
    p_l, p_r = d.rim_position_m
    assert s.encoder_left_counts == math.floor(p_l * counts_per_m)
    assert s.encoder_right_counts == math.floor(p_r * counts_per_m)
    assert s.encoder_right_counts < 0
    assert isinstance(s.encoder_left_counts, int)


def test_encoder_noise_is_about_the_configured_sigma() -> None:
    d = SimRigDriver(SimRigConfig(perturb=False, encoder_noise_counts=3.0))
    counts = [d.read(0.0).encoder_left_counts for _ in range(4000)]
    mean = sum(counts) / len(counts)
    std = math.sqrt(sum((c - mean) ** 2 for c in counts) / len(counts))
    assert std == pytest.approx(3.0, rel=0.1)  # floor adds 1/√12 in quadrature: 3.01


def test_perturbation_is_seeded_and_bounded() -> None:
    assert SimRigDriver(SimRigConfig(seed=7)).truth == SimRigDriver(SimRigConfig(seed=7)).truth
    assert SimRigDriver(SimRigConfig(seed=7)).truth != SimRigDriver(SimRigConfig(seed=8)).truth
    lo_m, hi_m = MASS_FACTOR_RANGE
    lo_f, hi_f = FRICTION_FACTOR_RANGE
    mass_factors = []
    for seed in range(300):
        truth = SimRigDriver(SimRigConfig(seed=seed)).truth
        assert truth.left != truth.right
        for side in (truth.left, truth.right):
            mass_factors.append(side.mass_kg / M_PHYS_KG)
            assert lo_m <= side.mass_kg / M_PHYS_KG <= hi_m
            assert lo_f <= side.coulomb_n / 2.0 <= hi_f
            assert lo_f <= side.viscous_nspm / 0.6 <= hi_f
    assert min(mass_factors) < 0.87 and max(mass_factors) > 1.13  # the whole range is used


def test_same_seed_same_run() -> None:
    readings = []
    for _ in range(2):
        d = SimRigDriver(SimRigConfig(seed=3))
        run(d, 0.2, RigCommand(0.4, 0.1))
        readings.append(d.read(0.2))
    assert readings[0] == readings[1]


def test_non_finite_commands_are_rejected() -> None:
    d = SimRigDriver(ideal())
    d.write(RigCommand(math.nan, 1.0))
    d.write(RigCommand(2.0, math.inf))
    assert d.rejected_commands == 2
    run(d, 0.001, RigCommand(math.nan, 1.0))
    assert d.rejected_commands == 3
    assert d.motor_torque_nm == (0.0, 1.0)


def test_safe_stop_zeroes_torque_within_one_tick() -> None:
    d = SimRigDriver(ideal(motor_lag_s=0.002))
    run(d, 0.1, RigCommand(3.0, -3.0))
    assert d.motor_torque_nm[0] == pytest.approx(3.0)
    d.safe_stop()
    s = d.read(0.101)
    assert (s.motor_left_torque_nm, s.motor_right_torque_nm) == (0.0, 0.0)
    d.safe_stop()  # idempotent
    d.close()
    assert d.motor_torque_nm == (0.0, 0.0)


def test_estop_cuts_the_drives() -> None:
    d = SimRigDriver(ideal())
    d.estop_pressed = True
    run(d, 0.1, RigCommand(3.0, 3.0))
    s = d.read(0.1)
    assert s.estop_pressed
    assert d.wheel_speed_mps == (0.0, 0.0)
    d.fault = "link_lost"
    assert d.read(0.2).fault == "link_lost"


def test_first_read_only_sets_the_clock() -> None:
    d = SimRigDriver(ideal())
    d.write(RigCommand(1.0, 1.0))
    s = d.read(5.0)
    assert s.t_s == 5.0 and d.wheel_speed_mps == (0.0, 0.0)
    d.read(5.01)  # ten substeps
    assert d.wheel_speed_mps[0] == pytest.approx(FORCE_PER_TORQUE / M_PHYS_KG * 0.01, rel=1e-9)
    d.read(5.0)  # time never runs backwards
    assert d.time_s == 5.01


@pytest.mark.parametrize(
    "changes",
    [
        {"wheel_radius_m": 0.0},
        {"roller_radius_m": -0.1},
        {"motor_lag_s": math.nan},
        {"bearing_friction_n": -1.0},
        {"encoder_counts_per_rev": math.inf},
        {"substep_s": 0.0},
        {"seed": 1.5},
    ],
)
def test_config_is_validated(changes: dict[str, object]) -> None:
    with pytest.raises(ValueError, match="sim\\."):
        SimRigConfig(**changes)  # type: ignore[arg-type]


def test_registry_opens_the_sim() -> None:
    assert "sim" in driver_names()
    d = open_driver("sim", seed=4)
    assert isinstance(d, RigDriver) and isinstance(d, HandTorqueInput)
    assert d.name == "sim"
    cfg = SimRigConfig(seed=5)
    d2 = open_driver("sim", config=cfg)
    assert isinstance(d2, SimRigDriver) and d2.config is cfg
    with pytest.raises(ValueError, match=r"unknown driver 'nope'; known: .*sim"):
        open_driver("nope")
