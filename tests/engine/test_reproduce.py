"""The paper's speed tests: metric helpers on signals with known answers, then a short run.

Hand-checkable references: a first-order response 1 − e^{−t/τ} rises 10→90 % in τ·ln 9 and
enters the 2 % band at τ·ln 50, without overshoot; an underdamped second-order response
with damping ζ overshoots by exp(−πζ/√(1−ζ²)) (16.30 % at ζ = 0.5).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.simulation import sim_rig_config
from drivers.base import RigCommand, RigSensors
from drivers.sim import SimRigDriver
from engine.control_design import design_speed_lqr, design_speed_pid
from engine.observer import RimModel
from engine.params import SimParams
from engine.reproduce import (
    MetricsRow,
    Reproduction,
    ReproductionConfig,
    ResponseTest,
    ResponseTrace,
    centred_average,
    metrics_row,
    overshoot_pct,
    paper_tests,
    rise_time_s,
    rms,
    run_reproduction,
    run_test,
    settling_time_s,
    steady_state_error_mps,
)

TAU_S = 0.1
T_S = np.linspace(0.0, 2.0, 20001)  # 0.1 ms samples
FIRST_ORDER = 1.0 - np.exp(-T_S / TAU_S)


def second_order(zeta: float, omega_radps: float) -> np.ndarray:
    wd = omega_radps * math.sqrt(1.0 - zeta**2)
    envelope = np.exp(-zeta * omega_radps * T_S) / math.sqrt(1.0 - zeta**2)
    return 1.0 - envelope * np.sin(wd * T_S + math.acos(zeta))


# ------------------------------------------------------------------ metric helpers
def test_first_order_rise_settling_and_no_overshoot() -> None:
    assert rise_time_s(T_S, FIRST_ORDER, 0.0, 1.0) == pytest.approx(TAU_S * math.log(9), rel=1e-5)
    assert settling_time_s(T_S, FIRST_ORDER, 0.0, 1.0, 0.0) == pytest.approx(
        TAU_S * math.log(50), rel=1e-5
    )
    assert overshoot_pct(FIRST_ORDER, 0.0, 1.0) == 0.0


def test_metrics_scale_with_the_step_and_mirror_a_fall() -> None:
    rising = 0.2 + 0.5 * FIRST_ORDER  # 0.2 → 0.7 m/s
    falling = 1.0 - 0.5 * FIRST_ORDER  # 1.0 → 0.5 m/s
    for y, y0, y1 in ((rising, 0.2, 0.7), (falling, 1.0, 0.5)):
        assert rise_time_s(T_S, y, y0, y1) == pytest.approx(TAU_S * math.log(9), rel=1e-5)
        assert settling_time_s(T_S, y, y0, y1, 0.0) == pytest.approx(TAU_S * math.log(50), rel=1e-5)
        assert overshoot_pct(y, y0, y1) == 0.0


def test_settling_is_measured_from_the_set_point_change() -> None:
    delayed = np.where(T_S >= 0.5, 1.0 - np.exp(-(T_S - 0.5) / TAU_S), 0.0)
    assert settling_time_s(T_S, delayed, 0.0, 1.0, 0.5) == pytest.approx(
        TAU_S * math.log(50), rel=1e-4
    )


@pytest.mark.parametrize("zeta", [0.2, 0.5, 0.7])
def test_second_order_overshoot(zeta: float) -> None:
    expected = 100.0 * math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta**2))
    y = second_order(zeta, 20.0)
    assert overshoot_pct(y, 0.0, 1.0) == pytest.approx(expected, rel=1e-4)
    if zeta == 0.5:
        assert expected == pytest.approx(16.303, abs=1e-3)


def test_never_reaching_or_never_leaving_the_band() -> None:
    half = 0.5 * FIRST_ORDER
    assert math.isinf(rise_time_s(T_S, half, 0.0, 1.0))
    assert math.isinf(settling_time_s(T_S, half, 0.0, 1.0, 0.0))
    assert settling_time_s(T_S, np.full_like(T_S, 1.01), 0.0, 1.0, 0.0) == 0.0


def test_steady_state_error_uses_the_last_fifth_of_the_hold() -> None:
    t = np.linspace(0.0, 10.0, 10001)
    y = np.where(t < 8.0, 0.9, 0.99)  # only t in [8, 10] counts
    sp = np.ones_like(t)
    assert steady_state_error_mps(t, sp, y, (0.0, 10.0)) == pytest.approx(0.01)
    assert steady_state_error_mps(t, sp, 2.0 - y, (0.0, 10.0)) == pytest.approx(-0.01)


def test_rms_and_centred_average() -> None:
    t = np.linspace(0.0, 1.0, 1000, endpoint=False)
    assert rms(3.0 * np.sin(2 * math.pi * 5 * t)) == pytest.approx(3.0 / math.sqrt(2.0))
    spike = np.array([0.0, 0.0, 3.0, 0.0, 0.0])
    np.testing.assert_allclose(centred_average(spike, 3), [0.0, 1.0, 1.0, 1.0, 0.0])
    # The ends are padded with their own value, so a ramp stays a ramp inside.
    np.testing.assert_allclose(centred_average(np.array([1.0, 2.0, 3.0]), 3), [4 / 3, 2, 8 / 3])
    np.testing.assert_array_equal(centred_average(spike, 1), spike)


# ------------------------------------------------------------------ the tests' shapes
def test_paper_tests_and_set_points() -> None:
    cfg = ReproductionConfig()
    tests = {t.name: t for t in paper_tests(cfg)}
    assert list(tests) == [
        "step_0.5", "step_0.7", "step_1.0", "ramp_0.5", "ramp_0.7", "ramp_1.0"
    ]  # fmt: skip
    ramp = tests["ramp_1.0"]  # 0.2 s at rest, 0.5 s push to 1 m/s, 1 s hold, coast 0.3 m/s²
    t = np.array([0.1, 0.45, 1.0, 2.2, 3.2])
    speed, accel = ramp.setpoint(t)
    np.testing.assert_allclose(speed, [0.0, 0.5, 1.0, 1.0 - 0.3 * 0.5, 1.0 - 0.3 * 1.5])
    np.testing.assert_allclose(accel, [0.0, 2.0, 0.0, -0.3, -0.3])
    step = tests["step_0.7"]
    speed, accel = step.setpoint(np.array([0.19, 0.2, 2.2]))
    np.testing.assert_allclose(speed, [0.0, 0.7, 0.7])
    np.testing.assert_allclose(accel, 0.0)
    with pytest.raises(ValueError, match="step_hold_s"):
        ReproductionConfig(step_hold_s=-1.0)


def test_metrics_row_takes_the_worse_side() -> None:
    test = ResponseTest("step_1.0", "step", 1.0, 0.1, 0.1, 1.1, 1.1)
    t = np.arange(1101) * 1e-3
    left = np.where(t >= 0.1, 1.0 - np.exp(-(t - 0.1) / 0.05), 0.0)
    right = np.where(t >= 0.1, 1.0 - np.exp(-(t - 0.1) / 0.06), 0.0)
    sp, _ = test.setpoint(t)
    torque = np.ones_like(t)
    trace = ResponseTrace("pid", test, t, sp, (left, right), (torque, 2.0 * torque))
    row = metrics_row(trace)
    assert row.rise_time_s == pytest.approx(0.06 * math.log(9), rel=0.01)
    assert row.settling_time_s == pytest.approx(0.06 * math.log(50), rel=0.01)
    assert row.overshoot_pct == 0.0
    assert row.roller_torque_rms_nm == pytest.approx(2.0)


# ------------------------------------------------------------------ runs on the sim rig
PARAMS = SimParams()
SHORT = ReproductionConfig(step_hold_s=0.6, ramp_hold_s=0.5, coast_s=0.3)


def make_driver() -> SimRigDriver:
    return SimRigDriver(sim_rig_config(PARAMS, 3))


@pytest.fixture(scope="module")
def short_run() -> Reproduction:
    return run_reproduction(PARAMS, make_driver, SHORT)


def test_short_reproduction_settles_on_every_test(short_run: Reproduction) -> None:
    rows = short_run.rows
    assert [(r.controller, r.test) for r in rows] == [
        (c, t.name) for c in ("pid", "lqr") for t in paper_tests(SHORT)
    ]
    for row in rows:
        speed = float(row.test.split("_")[1])
        values = [v for v in vars(row).values() if isinstance(v, float)]
        assert all(math.isfinite(v) for v in values), row
        # Within 2 % before the hold ends, and the last fifth of the hold within 1 %.
        assert 0.0 < row.settling_time_s < 0.6, row
        assert abs(row.steady_state_error_mps) < 0.01 * speed, row
        assert row.overshoot_pct < 20.0, row
        assert row.roller_torque_rms_nm > 0.0, row
        if row.test.startswith("ramp"):  # 10-90 % of a 0.5 s ramp is 0.4 s if tracked
            assert row.rise_time_s == pytest.approx(0.4, abs=0.02), row


def test_controllers_are_designed_on_the_calibrated_mass(short_run: Reproduction) -> None:
    cal = short_run.calibration
    truth = make_driver().truth
    assert cal.left.mass_kg == pytest.approx(truth.left.mass_kg, rel=0.02)
    ctl, lag = PARAMS.control, PARAMS.rig.motor_lag_s
    gains = short_run.parameters["controller_gains"]
    for side, m in (("left", cal.left.mass_kg), ("right", cal.right.mass_kg)):
        pid = design_speed_pid(m, lag, ctl.period_s, ctl.speed_bandwidth_hz)
        lqr = design_speed_lqr(m, lag, ctl.period_s, ctl.speed_bandwidth_hz)
        assert gains[f"pid_{side}"] == pid.to_dict()
        assert gains[f"lqr_{side}"] == lqr.to_dict()
    assert short_run.parameters["speed_estimate"] == "engine.observer.RimForceObserver"


class RecordingDriver:
    """The sim rig, logging the calls made on it."""

    name = "recording"

    def __init__(self) -> None:
        self.inner = make_driver()
        self.calls: list[str] = []
        self.read_times: list[float] = []

    def read(self, t_s: float) -> RigSensors:
        self.calls.append("read")
        self.read_times.append(t_s)
        return self.inner.read(t_s)

    def write(self, command: RigCommand) -> None:
        self.calls.append("write")
        self.inner.write(command)

    def safe_stop(self) -> None:
        self.calls.append("safe_stop")
        self.inner.safe_stop()

    def close(self) -> None:
        self.inner.close()


def test_loop_reads_then_writes_each_tick_and_stops() -> None:
    driver = RecordingDriver()
    rim = RimModel(make_driver().truth.left.mass_kg, 2.0, 0.6)
    test = ResponseTest("step_0.5", "step", 0.5, 0.01, 0.01, 0.05, 0.05)
    trace = run_test(driver, test, "lqr", (rim, rim), PARAMS)
    assert trace.time_s.size == 51  # 0 … 50 ms at 1 kHz
    assert driver.calls == ["read", "write"] * 51 + ["safe_stop"]
    assert driver.read_times == pytest.approx([k * 1e-3 for k in range(51)])
    assert isinstance(metrics_row(trace), MetricsRow)
