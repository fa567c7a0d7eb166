"""Per-tick safety checks: every fault path latches its code within the stated ticks.

Each test runs a healthy session at 1 m/s with 3 N·m proposed on a 1 kHz loop, injects
one condition, and checks the code that latches, the tick it latches on, and that the
command written on that very tick is the safe one (zero torque, platform held).
"""

from __future__ import annotations

import math
import random

import pytest

from drivers.base import RigCommand
from engine.params import ParamError, RigParams
from engine.safety import ReversalCounter
from engine.safety_limits import SAFE_ACTIONS, FaultCode, SafetyLimits, describe_limits
from engine.supervisor import SessionState
from tests.engine.test_supervisor import DT_S, LEVEL_M, LIMITS, STEP_M, Harness

FORCE_PER_NM = RigParams().rim_force_per_motor_torque_per_m  # 45.45 N per N·m
RIG_MASS_KG = 5.13  # the sim rig's rim-equivalent inertia per side


def running(pitch_rad: float = 0.0, roll_rad: float = 0.0, speed_mps: float = 1.0) -> Harness:
    """A session running at 1 m/s with 3 N·m proposed and measured, 0.1 s in."""
    h = Harness()
    h.pitch_rad = pitch_rad
    h.roll_rad = roll_rad
    h.rig.speed_mps = [speed_mps, speed_mps]
    h.rig.torque_nm = [3.0, 3.0]
    h.to_running()
    h.proposed = RigCommand(3.0, 3.0, LEVEL_M)
    h.run(100)
    assert h.sup.state is SessionState.RUNNING and h.last.motor_left_torque_nm == 3.0
    return h


def ticks_to_fault(h: Harness, max_ticks: int) -> int:
    """Ticks until the supervisor leaves running; asserts the output of that tick is safe."""
    for k in range(1, max_ticks + 1):
        out = h.step()
        if h.sup.state is not SessionState.RUNNING:
            fault = h.sup.fault
            assert fault is not None
            if not SAFE_ACTIONS[fault.code].brake:
                assert (out.motor_left_torque_nm, out.motor_right_torque_nm) == (0.0, 0.0)
            assert out.actuator_setpoints_m == LEVEL_M  # held where the platform is
            return k
    raise AssertionError(f"no fault within {max_ticks} ticks")


def ramp_speed(h: Harness, target_mps: float, accel_mps2: float = 10.0) -> None:
    """Change both roller speeds at a plausible rate (steps would trip accel_limit)."""
    v = h.rig.speed_mps[0]
    while v != target_mps:
        dv = accel_mps2 * DT_S
        v = min(v + dv, target_mps) if v < target_mps else max(v - dv, target_mps)
        h.rig.speed_mps = [v, v]
        h.step()
    assert h.sup.state is SessionState.RUNNING


def code(h: Harness) -> FaultCode:
    assert h.sup.fault is not None
    return h.sup.fault.code


def test_limits_validate_like_the_other_parameters() -> None:
    assert SafetyLimits().tilt_limit_rad == pytest.approx(math.radians(10.0))
    with pytest.raises(ParamError, match=r"safety.speed_limit_mps = 0.1 is out of range"):
        SafetyLimits(speed_limit_mps=0.1)
    with pytest.raises(ParamError, match="must be finite"):
        SafetyLimits(accel_limit_mps2=math.nan)
    with pytest.raises(ParamError, match="whole number"):
        SafetyLimits(overrun_ticks=2.5)  # type: ignore[arg-type]
    with pytest.raises(ParamError, match="torque_hard_limit_nm must be ≥"):
        SafetyLimits(torque_hard_limit_nm=5.0)
    with pytest.raises(ParamError, match="brake_torque_nm must be ≤"):
        SafetyLimits(brake_torque_nm=9.0)
    assert set(SAFE_ACTIONS) == set(FaultCode)


def test_docs_list_every_limit() -> None:
    from pathlib import Path

    text = (Path(__file__).parents[2] / "docs" / "safety.md").read_text(encoding="utf-8")
    for row in describe_limits():
        assert f"`{row['name']}`" in text, row["name"]
    for c in FaultCode:
        assert f"`{c}`" in text, c


# --- each fault path -----------------------------------------------------------------


def test_torque_beyond_the_soft_limit_is_clamped_beyond_the_hard_limit_faults() -> None:
    h = running()
    assert h.step(RigCommand(9.0, -9.5, LEVEL_M))[:2] == (8.0, -8.0)
    assert h.sup.state is SessionState.RUNNING
    h.proposed = RigCommand(10.5, 3.0, LEVEL_M)
    assert ticks_to_fault(h, 1) == 1 and code(h) is FaultCode.TORQUE_LIMIT
    h = running()
    h.rig.torque_nm = [3.0, -10.2]  # the drive produces more than it was told
    assert ticks_to_fault(h, 1) == 1 and code(h) is FaultCode.TORQUE_LIMIT


def test_speed_limit() -> None:
    h = running()
    ramp_speed(h, 4.0)
    h.run(3)
    assert h.sup.state is SessionState.RUNNING  # 4.0 m/s is allowed, above it is not
    h.rig.speed_mps = [4.01, 4.0]
    assert ticks_to_fault(h, 1) == 1 and code(h) is FaultCode.SPEED_LIMIT


def test_acceleration_limit_over_its_window() -> None:
    """40 m/s² for 20 ms is 0.8 m/s: it shows within two 20 ms windows."""
    h = running()
    for k in range(1, 41):
        h.rig.speed_mps = [1.0 + 40.0 * k * DT_S, 1.0]
        h.step()
        if h.sup.state is not SessionState.RUNNING:
            break
    assert code(h) is FaultCode.ACCEL_LIMIT and k <= 40
    assert h.last[:2] == (0.0, 0.0)
    h = running()
    for k in range(1, 100):  # 25 m/s² sustained stays below the limit
        h.rig.speed_mps = [1.0 + 25.0 * k * DT_S, 1.0]
        h.step()
    assert h.sup.state is SessionState.RUNNING


def test_tilt_limit() -> None:
    h = running(pitch_rad=math.radians(9.9))  # standing at 9.9° is allowed
    h.run(100)
    assert h.sup.state is SessionState.RUNNING
    h = running(roll_rad=-math.radians(9.9))
    h.roll_rad = -math.radians(10.1)  # the limit is checked before the rate
    assert ticks_to_fault(h, 1) == 1 and code(h) is FaultCode.TILT_LIMIT


def test_tilt_rate_limit_over_its_window() -> None:
    """4°/s mean over the 50 ms window trips within two windows; 2.9°/s never does."""
    for rate_dps, trips in ((4.0, True), (2.9, False)):
        h = running()
        for k in range(1, 2001):
            h.pitch_rad = math.radians(rate_dps * k * DT_S)
            h.step()
            if h.sup.state is not SessionState.RUNNING:
                break
        if trips:
            assert code(h) is FaultCode.TILT_RATE_LIMIT and k <= 100
        else:
            assert h.sup.state is SessionState.RUNNING


@pytest.mark.parametrize("position_m", [0.1571, -0.0051])
def test_actuator_travel(position_m: float) -> None:
    h = running()
    h.rig.positions_m = (0.076, position_m)
    assert ticks_to_fault(h, 1) == 1 and code(h) is FaultCode.ACTUATOR_TRAVEL


def test_limit_switch() -> None:
    h = running()
    h.rig.limit_flags = 0b1000  # actuator 1 at its upper switch
    assert ticks_to_fault(h, 1) == 1 and code(h) is FaultCode.LIMIT_SWITCH
    assert h.sup.fault is not None and h.sup.fault.detail == "limit switch flags 0b1000"


def test_encoder_frozen_while_moving() -> None:
    """Counts frozen at 1 m/s (118 counts a tick expected) for encoder_stale_s = 50 ms."""
    h = running()
    h.rig.freeze_counts = True
    assert 50 <= ticks_to_fault(h, 60) <= 51 and code(h) is FaultCode.ENCODER_STALE


def test_encoder_frozen_while_driving_hard() -> None:
    h = running(speed_mps=0.0)  # the estimate says at rest: only the torque tells
    h.rig.torque_nm = [5.0, 3.0]
    h.rig.freeze_counts = True
    # At rest the counts have not changed since the session started 0.1 s ago.
    assert 400 <= ticks_to_fault(h, 600) <= 401 and code(h) is FaultCode.ENCODER_STALE


def test_encoder_at_rest_is_not_stale() -> None:
    h = running(speed_mps=0.0)
    h.rig.torque_nm = [1.0, 1.0]
    h.run(2000)
    assert h.sup.state is SessionState.RUNNING


def test_encoder_jump() -> None:
    """10 m/s for 1 ms is 1185 counts of 8.437 µm: 1200 counts in one tick is a jump."""
    jump_counts = 10.0 * DT_S / STEP_M
    assert jump_counts == pytest.approx(1185.2, abs=0.1)
    h = running()
    h.rig.count_offset = 1060  # + 118 counts of motion = 1178 < 1185
    h.step()
    assert h.sup.state is SessionState.RUNNING
    h.rig.count_offset += 1200
    assert ticks_to_fault(h, 1) == 1 and code(h) is FaultCode.ENCODER_JUMP


def test_an_encoder_jump_is_named_before_the_absurd_speed_it_implies() -> None:
    """20 000 counts in one tick (the emulator's encoder_jump) also read as ~170 m/s from
    the loop's speed estimate: the same tick latches encoder_jump, the cause, not the
    speed limit it implies (seen in the fault bench before the checks were reordered)."""
    h = running()
    h.rig.count_offset += 20_000
    h.rig.speed_mps = [20_000 * STEP_M / DT_S, 1.0]
    assert ticks_to_fault(h, 1) == 1 and code(h) is FaultCode.ENCODER_JUMP


def test_frozen_counts_with_a_collapsing_speed_estimate_are_a_stale_encoder() -> None:
    """Counts frozen at 1 m/s while the loop's speed estimate decays to 0 over 10 ms
    (100 m/s², what a stuck encoder's estimate does): the acceleration window trips first,
    within two 20 ms windows, and names the encoder (encoder_stale), not the chair."""
    h = running()
    h.rig.freeze_counts = True
    for k in range(1, 41):
        h.rig.speed_mps = [max(0.0, 1.0 - 100.0 * k * DT_S), 1.0]
        h.step()
        if h.sup.state is not SessionState.RUNNING:
            break
    assert code(h) is FaultCode.ENCODER_STALE and k <= 40
    assert h.sup.fault is not None and "speed estimate fell" in h.sup.fault.detail
    assert h.last[:2] == (0.0, 0.0)


@pytest.mark.parametrize(
    "where", ["speed", "pitch", "proposed", "measured", "actuator", "app_age", "setpoint"]
)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_any_non_finite_input(where: str, bad: float) -> None:
    h = running()
    if where == "speed":
        h.rig.speed_mps = [1.0, bad]
    elif where == "pitch":
        h.pitch_rad = bad
    elif where == "proposed":
        h.proposed = RigCommand(bad, 3.0, LEVEL_M)
    elif where == "measured":
        h.rig.torque_nm = [bad, 3.0]
    elif where == "actuator":
        h.rig.positions_m = (0.076, bad)
    elif where == "app_age":
        h.app_age_s = bad
    else:
        h.proposed = RigCommand(3.0, 3.0, (bad, 0.076))
    if where == "speed":  # the rig would integrate the NaN into its counts; keep them
        h.rig.freeze_counts = True
    assert ticks_to_fault(h, 1) == 1 and code(h) is FaultCode.NON_FINITE
    assert h.sup.fault is not None and "non-finite input:" in h.sup.fault.detail


@pytest.mark.parametrize(
    ("report", "expected"),
    [("overcurrent", FaultCode.DRIVER_FAULT), ("link_lost", FaultCode.LINK_LOST)],
)
def test_driver_reported_fault(report: str, expected: FaultCode) -> None:
    h = running()
    h.rig.fault = report
    assert ticks_to_fault(h, 1) == 1 and code(h) is expected


def test_driver_heartbeat_seq_must_advance() -> None:
    h = running()
    h.rig.freeze_seq = True
    assert ticks_to_fault(h, 10) == LIMITS.heartbeat_ticks == 5
    assert code(h) is FaultCode.DRIVER_HEARTBEAT_LOST


def test_deadline_overruns_in_a_row() -> None:
    h = running()
    for _ in range(4):  # N − 1 = 4 in a row, then one on time: no fault
        h.overrun = True
        h.run(4)
        h.overrun = False
        h.step()
    assert h.sup.state is SessionState.RUNNING and h.sup.overruns == 16
    h.overrun = True
    assert ticks_to_fault(h, 10) == 5 and code(h) is FaultCode.DEADLINE_OVERRUN


def test_estop_input_acts_on_the_same_tick_from_any_state() -> None:
    h = running()
    h.rig.estop = True
    assert ticks_to_fault(h, 1) == 1
    assert h.sup.state is SessionState.ESTOP and code(h) is FaultCode.ESTOP_INPUT
    h = Harness()
    h.rig.limit_flags = 1
    h.step()
    assert code(h) is FaultCode.LIMIT_SWITCH
    h.rig.estop = True
    h.step()
    assert code(h) is FaultCode.ESTOP_INPUT  # the e-stop overrides a latched fault
    assert str(h.sup.state) == "estop"


def test_app_heartbeat_lost_stops_under_control_and_never_resumes() -> None:
    h = running()
    ramp_speed(h, 1.5)
    h.app_age_s = 0.51
    assert ticks_to_fault(h, 1) == 1 and code(h) is FaultCode.APP_HEARTBEAT_LOST
    assert h.sup.state is SessionState.FAULT and h.sup.braking
    assert h.last.motor_left_torque_nm == 0.0  # the ramp starts at the speed of the wheel
    out = h.run(50)  # the rider holds 1.5 m/s; the ramp is at 1.45 m/s: 5 × 0.05 N·m
    assert out.motor_left_torque_nm == pytest.approx(-0.25)
    h.app_age_s = 0.01  # the app comes back
    h.run(5000)
    assert h.sup.state is SessionState.FAULT  # latched: no resume without a clinician
    assert not h.cmd("resume") and not h.cmd("start")


# --- the oscillation detector ----------------------------------------------------------


def oscillation_ticks(amplitude_n: float, freq_hz: float, max_s: float) -> int | None:
    """Ticks until an instability fault while torque and speed oscillate, else None.

    ±F at f on the 5.13 kg rim mass moves the rim by ±F / (m 2π f) in speed.
    """
    h = running()
    amp_nm = amplitude_n / FORCE_PER_NM
    amp_mps = amplitude_n / (RIG_MASS_KG * 2.0 * math.pi * freq_hz)
    for k in range(1, round(max_s / DT_S) + 1):
        phase = 2.0 * math.pi * freq_hz * k * DT_S
        tau = 0.5 + amp_nm * math.sin(phase)
        v = 1.0 - amp_mps * math.cos(phase)
        h.rig.speed_mps = [v, v]
        h.rig.torque_nm = [tau, tau]
        out = h.step(RigCommand(tau, tau, LEVEL_M))
        if h.sup.state is not SessionState.RUNNING:
            assert code(h) is FaultCode.INSTABILITY and out[:2] == (0.0, 0.0)
            return k
    return None


def test_20hz_50n_oscillation_trips_within_half_a_second() -> None:
    ticks = oscillation_ticks(50.0, 20.0, 0.5)
    assert ticks is not None and ticks * DT_S <= 0.5
    # 6 reversals, one every 25 ms after the first peak at 12.5 ms (+ band): ≈ 0.14 s.
    assert 0.12 <= ticks * DT_S <= 0.16


@pytest.mark.parametrize("freq_hz", [8.0, 50.0, 100.0])
def test_oscillations_across_the_band_trip(freq_hz: float) -> None:
    assert oscillation_ticks(50.0, freq_hz, 0.5) is not None


def test_small_oscillation_below_the_band_does_not_trip() -> None:
    # ±20 N = ±0.44 N·m (0.88 N·m peak to peak < 1 N·m band), 0.012 m/s in speed.
    assert oscillation_ticks(20.0, 20.0, 2.0) is None


def test_reversal_counter_counts_by_hand() -> None:
    rc = ReversalCounter(band=1.0, n=3, window_s=0.5)
    rc.reset(0.0)
    samples = [(0.0, 0.0), (0.1, 2.0), (0.2, 0.5), (0.3, 1.2), (0.35, 2.1), (0.4, 0.0)]
    # 2.0 → 0.5 is a reversal (1.5 > 1); 0.5 → 1.2 is not (0.7); 0.5 → 2.1 is; → 0.0 is.
    flags = [rc.update(x, t) for t, x in samples]
    assert flags == [False, False, False, False, False, True]


def test_one_hertz_pushing_for_a_minute_never_trips() -> None:
    """Pushes of 120–180 N (150 N typical) for 35–45 % of 0.9–1.1 s cycles, 60 s.

    The admittance renderer answers a hand force F with a motor force ≈ −F (1 − 5.13/90)
    (the rig carries 5.13 kg of the 90 kg chair), so the torque swings 0 to −3.3 N·m once a
    push; the chair speed rises ~0.3 m/s a push and decays through rolling resistance.
    Sensor noise: 0.05 N·m and 0.005 m/s.
    """
    rng = random.Random(7)
    h = running()
    v, t_push, cycle, duty, peak = 1.0, 0.0, 1.0, 0.4, 150.0
    mass_kg, drag_nspm = 90.0, 23.0
    for k in range(60_000):
        t = k * DT_S
        if t - t_push >= cycle:
            t_push = t
            cycle, duty, peak = rng.uniform(0.9, 1.1), rng.uniform(0.35, 0.45), rng.gauss(150, 15)
        phase = (t - t_push) / (cycle * duty)
        force = peak * math.sin(math.pi * phase) ** 2 if phase < 1.0 else 0.0
        v += (force - drag_nspm * v) / mass_kg * DT_S
        tau = -force * (1.0 - RIG_MASS_KG / mass_kg) / FORCE_PER_NM + rng.gauss(0, 0.05)
        speed = v + rng.gauss(0, 0.005)
        h.rig.speed_mps = [speed, speed]
        h.rig.torque_nm = [tau, tau]
        h.step(RigCommand(tau, tau, LEVEL_M))
    assert h.sup.state is SessionState.RUNNING, h.sup.fault
    assert 1.0 < v < 1.8  # the synthetic rider really was moving at a normal pace
