"""Calibration on the perturbed simulated rig: the identified values against the plant's truth.

The sim rig's true mass is the nominal 5.130 kg scaled by 0.85–1.15 per side, its friction
the nominal 2 N and 0.6 N·s/m scaled by 0.5–2, so nothing is identified by luck. The
renderer integrates any friction error into speed drift (0.07 N → ~1.4 mm/s per second on a
49 kg virtual half-chair), hence the tolerances of 0.01 N and 0.05 % below.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.base import RigCommand, RigSensors
from drivers.sim import SimRigConfig, SimRigDriver
from engine.calibration import (
    CalibrationError,
    CalibrationResult,
    SideCalibration,
    check_plausible,
    run_calibration,
)
from engine.params import RigParams

RIG = RigParams()
WHEEL_RADIUS_M = 0.305


class RecordingDriver:
    """A sim driver that logs the calls the calibration makes."""

    name = "recording"

    def __init__(self, inner: SimRigDriver) -> None:
        self.inner = inner
        self.calls: list[str] = []
        self.last_command = RigCommand(math.nan, math.nan)

    def read(self, t_s: float) -> RigSensors:
        self.calls.append("read")
        return self.inner.read(t_s)

    def write(self, command: RigCommand) -> None:
        self.calls.append("write")
        self.last_command = command
        self.inner.write(command)

    def safe_stop(self) -> None:
        self.calls.append("safe_stop")
        self.inner.safe_stop()

    def close(self) -> None:
        self.inner.close()


SEEDS = range(16)


def _errors(seed: int) -> list[tuple[float, float, float, float, float, float]]:
    """Per side: (mass, Coulomb, viscous) error and its reported standard uncertainty."""
    driver = SimRigDriver(SimRigConfig(seed=seed))
    result = run_calibration(driver, RIG, WHEEL_RADIUS_M)
    out = []
    for cal, truth in ((result.left, driver.truth.left), (result.right, driver.truth.right)):
        out.append(
            (
                cal.mass_kg - truth.mass_kg,
                cal.mass_std_kg,
                cal.coulomb_n - truth.coulomb_n,
                cal.coulomb_std_n,
                cal.viscous_nspm - truth.viscous_nspm,
                cal.viscous_std_nspm,
            )
        )
    return out


@pytest.mark.parametrize("seed", SEEDS)
def test_identifies_the_perturbed_rig(seed: int) -> None:
    driver = SimRigDriver(SimRigConfig(seed=seed))
    result = run_calibration(driver, RIG, WHEEL_RADIUS_M)
    for cal, truth in ((result.left, driver.truth.left), (result.right, driver.truth.right)):
        assert cal.mass_kg == pytest.approx(truth.mass_kg, rel=5e-4)
        assert abs(cal.coulomb_n - truth.coulomb_n) <= 0.01
        assert abs(cal.viscous_nspm - truth.viscous_nspm) <= 0.01
        # The friction force at 1 m/s, which the renderer integrates into speed drift.
        at_1mps = cal.coulomb_n + cal.viscous_nspm - truth.coulomb_n - truth.viscous_nspm
        assert abs(at_1mps) <= 0.01
        assert 0.0 < cal.mass_std_kg < 1e-3 * cal.mass_kg
        assert cal.coulomb_std_n > 0.0 and cal.viscous_std_nspm > 0.0
        assert 0.0 < cal.rms_residual_n < 1.0
    assert 2.0 < result.duration_s < 8.0  # "a few seconds in all"
    assert driver.motor_torque_nm == (0.0, 0.0)


def test_reported_uncertainties_cover_the_errors() -> None:
    e = np.array([row for seed in SEEDS for row in _errors(seed)])
    ratios = e[:, 0::2] / e[:, 1::2]  # error / std for mass, Coulomb, viscous over 32 sides
    rms = np.sqrt(np.mean(ratios**2, axis=0))
    assert np.all((rms > 0.5) & (rms < 2.0)), rms
    assert np.max(np.abs(ratios)) < 4.0


def test_ripple_the_drive_reports_is_accounted_for() -> None:
    # 30 % of the torque limit as ripple (109 N σ at the rim): the drive reports it, so the
    # fit subtracts it rather than averaging it out.
    driver = SimRigDriver(SimRigConfig(seed=0, torque_ripple_frac=0.3))
    result = run_calibration(driver, RIG, WHEEL_RADIUS_M)
    assert result.left.mass_kg == pytest.approx(driver.truth.left.mass_kg, rel=1e-3)
    assert result.left.coulomb_n == pytest.approx(driver.truth.left.coulomb_n, abs=0.01)


def test_reaches_the_sweep_speed_and_reverses() -> None:
    class SpeedLog(RecordingDriver):
        """Logs the true left rim speed at every read (a wrapper: the compiled driver's
        methods cannot be replaced on the instance)."""

        def __init__(self, inner: SimRigDriver) -> None:
            super().__init__(inner)
            self.speeds: list[float] = []

        def read(self, t_s: float) -> RigSensors:
            self.speeds.append(self.inner.wheel_speed_mps[0])
            return self.inner.read(t_s)

    rec = SpeedLog(SimRigDriver(SimRigConfig(seed=1)))
    run_calibration(rec, RIG, WHEEL_RADIUS_M)
    speeds = rec.speeds
    assert 2.5 <= max(speeds) < 2.6
    assert -0.9 < min(speeds) <= -0.8
    assert abs(speeds[-1]) < 0.05


def test_reads_then_writes_and_ends_with_safe_stop() -> None:
    rec = RecordingDriver(SimRigDriver(SimRigConfig(seed=2)))
    run_calibration(rec, RIG, WHEEL_RADIUS_M)
    assert rec.calls[:4] == ["read", "write", "read", "write"]
    assert rec.calls[-1] == "safe_stop"
    assert "write write" not in " ".join(rec.calls)
    assert rec.last_command == RigCommand(0.0, 0.0)


def test_blocked_wheel_is_refused_and_motors_end_at_zero() -> None:
    rec = RecordingDriver(SimRigDriver(SimRigConfig(seed=3, bearing_friction_n=400.0)))
    with pytest.raises(CalibrationError, match=r"did not reach 2\.5 m/s"):
        run_calibration(rec, RIG, WHEEL_RADIUS_M)
    assert rec.calls[-1] == "safe_stop"
    assert rec.inner.motor_torque_nm == (0.0, 0.0)
    # Bounded: at most one phase timeout (6 s) of ticks before giving up.
    assert rec.calls.count("read") <= 6_100


class NoisyTorqueSensor(RecordingDriver):
    """A drive whose reported torque carries noise it does not produce (a bad current sense)."""

    def __init__(self, inner: SimRigDriver, sigma_nm: float) -> None:
        super().__init__(inner)
        self.rng = np.random.default_rng(0)
        self.sigma_nm = sigma_nm

    def read(self, t_s: float) -> RigSensors:
        s = super().read(t_s)
        n_l, n_r = self.rng.standard_normal(2) * self.sigma_nm
        return s._replace(
            motor_left_torque_nm=s.motor_left_torque_nm + n_l,
            motor_right_torque_nm=s.motor_right_torque_nm + n_r,
        )


def test_noisy_torque_reading_gives_an_implausible_result_that_is_refused() -> None:
    # 30 % of the torque limit as reading noise (109 N σ at the rim) swamps the friction.
    rec = NoisyTorqueSensor(SimRigDriver(SimRigConfig(seed=0)), 0.3 * 8.0)
    with pytest.raises(CalibrationError, match=r"negative friction|uncertainty|outside"):
        run_calibration(rec, RIG, WHEEL_RADIUS_M)
    assert rec.inner.motor_torque_nm == (0.0, 0.0)


def test_a_massless_wheel_overspeeds_and_is_refused() -> None:
    cfg = SimRigConfig(wheel_inertia_kgm2=1e-6, roller_inertia_kgm2=0.0, motor_inertia_kgm2=0.0)
    with pytest.raises(CalibrationError, match="overspeed"):
        run_calibration(SimRigDriver(cfg), RIG, WHEEL_RADIUS_M)


def test_estop_and_fault_abort() -> None:
    driver = SimRigDriver(SimRigConfig(seed=0))
    driver.estop_pressed = True
    with pytest.raises(CalibrationError, match="e-stop"):
        run_calibration(driver, RIG, WHEEL_RADIUS_M)
    driver = SimRigDriver(SimRigConfig(seed=0))
    driver.fault = "link_lost"
    with pytest.raises(CalibrationError, match="link_lost"):
        run_calibration(driver, RIG, WHEEL_RADIUS_M)


def test_abort_hook_stops_the_sweep_with_the_motors_at_zero() -> None:
    rec = RecordingDriver(SimRigDriver(SimRigConfig(seed=0)))
    polls = iter(range(10**6))

    def abort() -> str:
        return "stop requested" if next(polls) >= 500 else ""

    with pytest.raises(CalibrationError, match="calibration aborted: stop requested"):
        run_calibration(rec, RIG, WHEEL_RADIUS_M, abort=abort)
    assert rec.calls.count("read") == 501
    assert rec.calls[-1] == "safe_stop"
    assert rec.inner.motor_torque_nm == (0.0, 0.0)


def test_paced_by_a_clock() -> None:
    # A fake clock that moves 1 ms per call: paced, but as fast as the headless run.
    ticks = iter(range(10**7))

    def clock() -> float:
        return 100.0 + next(ticks) * 0.001

    driver = SimRigDriver(SimRigConfig(seed=4))
    result = run_calibration(driver, RIG, WHEEL_RADIUS_M, clock=clock)
    assert result.left.mass_kg == pytest.approx(driver.truth.left.mass_kg, rel=1e-3)


GOOD = SideCalibration(5.0, 0.01, 2.0, 0.03, 0.6, 0.02, 0.08)


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"mass_kg": 0.2}, "mass 0.2 kg is outside 0.3-50 kg"),
        ({"mass_kg": 60.0}, "outside"),
        ({"coulomb_n": -0.1}, "negative friction"),
        ({"viscous_nspm": -0.1}, "negative friction"),
        ({"mass_std_kg": 0.3}, "mass uncertainty 6.0 % exceeds 5 %"),
        ({"mass_kg": math.nan}, "not finite"),
    ],
)
def test_implausible_values_are_refused(changes: dict[str, float], reason: str) -> None:
    check_plausible("left", GOOD)
    bad = SideCalibration(**{**GOOD.__dict__, **changes})
    with pytest.raises(CalibrationError, match=reason):
        check_plausible("left", bad)


def test_result_to_dict() -> None:
    result = CalibrationResult(GOOD, GOOD, 4.2)
    d = result.to_dict()
    assert d["duration_s"] == 4.2
    assert d["left"]["mass_kg"] == 5.0 and d["right"]["viscous_std_nspm"] == 0.02


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="rate_hz"):
        run_calibration(SimRigDriver(), RIG, WHEEL_RADIUS_M, rate_hz=0.0)
    with pytest.raises(ValueError, match="wheel_radius_m"):
        run_calibration(SimRigDriver(), RIG, -1.0)


class RepeatingDriver(RecordingDriver):
    """Every third read returns the previous reading again (a serial link's next STATE had
    not arrived yet): same seq, same sample time."""

    def __init__(self, inner: SimRigDriver) -> None:
        super().__init__(inner)
        self.reads = 0
        self.last: RigSensors | None = None

    def read(self, t_s: float) -> RigSensors:
        self.reads += 1
        if self.last is not None and self.reads % 3 == 0:
            return self.last
        self.last = self.inner.read(t_s)
        return self.last


def test_a_repeated_reading_is_not_a_tick_without_motion() -> None:
    # A third of the ticks repeated: before, each became a ~0 s tick with no motion, and
    # every 0.2 s window containing one was dropped ("too little motion to identify").
    driver = SimRigDriver(SimRigConfig(seed=0))
    result = run_calibration(RepeatingDriver(driver), RIG, WHEEL_RADIUS_M)
    for cal, truth in ((result.left, driver.truth.left), (result.right, driver.truth.right)):
        assert cal.mass_kg == pytest.approx(truth.mass_kg, rel=0.01)
        assert abs(cal.coulomb_n - truth.coulomb_n) <= 0.1
        assert abs(cal.viscous_nspm - truth.viscous_nspm) <= 0.1
