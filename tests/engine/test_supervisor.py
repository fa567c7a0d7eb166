"""The session supervisor: transition table, command guards, safe outputs, random sequences.

Times are on a 1 kHz loop (dt = 1 ms). The synthetic rig below is not a plant model: it
echoes what a test tells it (speed, torques, flags) as one consistent RigSensors stream,
with the encoder counts integrated from the speed at the rig's 65536 counts/rev on a
0.088 m roller (8.437 µm per count).
"""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from drivers.base import RigCommand, RigSensors
from engine.params import RigParams
from engine.safety_limits import FaultCode, SafetyLimits
from engine.supervisor import (
    APP_COMMANDS,
    TRANSITIONS,
    SessionCommand,
    SessionState,
    Supervisor,
    allowed_from,
)

DT_S = 0.001
STEP_M = RigParams().encoder_step_m
LEVEL_M = (0.076, 0.076)
LIMITS = SafetyLimits()


class SyntheticRig:
    """A RigSensors stream a test steers field by field; ``sensors()`` advances one tick."""

    def __init__(self, positions_m: tuple[float, ...] = LEVEL_M) -> None:
        self.k = 0
        self.speed_mps = [0.0, 0.0]
        self.pos_m = [0.0, 0.0]
        self.torque_nm = [0.0, 0.0]
        self.estop = False
        self.fault = ""
        self.positions_m = positions_m
        self.limit_flags = 0
        self.zero_flags = 0b11
        self.freeze_seq = False
        self.freeze_counts = False
        self.count_offset = 0
        self.seq = 0

    @property
    def t_s(self) -> float:
        return self.k * DT_S

    def sensors(self) -> RigSensors:
        self.k += 1
        if not self.freeze_seq:
            self.seq += 1
        if not self.freeze_counts:
            for i in (0, 1):
                self.pos_m[i] += self.speed_mps[i] * DT_S
        counts = [round(p / STEP_M) + self.count_offset for p in self.pos_m]
        return RigSensors(
            self.t_s, counts[0], counts[1], self.torque_nm[0], self.torque_nm[1],
            self.estop, self.fault, self.positions_m, self.limit_flags, self.zero_flags,
            self.seq,
        )  # fmt: skip


class Harness:
    """A supervisor and its synthetic rig; ``step`` runs one tick with a proposal."""

    def __init__(self, limits: SafetyLimits = LIMITS, positions_m: tuple[float, ...] = LEVEL_M):
        self.sup = Supervisor(limits, LEVEL_M, DT_S, STEP_M)
        self.rig = SyntheticRig(positions_m)
        self.pitch_rad = 0.0
        self.roll_rad = 0.0
        self.overrun = False
        self.app_age_s = 0.01
        self.proposed = RigCommand(0.0, 0.0, ())
        self.last: RigCommand = RigCommand(0.0, 0.0, ())

    def step(self, proposed: RigCommand | None = None) -> RigCommand:
        sensors = self.rig.sensors()
        self.last = self.sup.tick(
            sensors.t_s, sensors, proposed or self.proposed,
            self.rig.speed_mps[0], self.rig.speed_mps[1], self.pitch_rad, self.roll_rad,
            self.overrun, self.app_age_s,
        )  # fmt: skip
        return self.last

    def run(self, ticks: int) -> RigCommand:
        for _ in range(ticks):
            self.step()
        return self.last

    def cmd(self, command: str, authorised: bool = False) -> bool:
        return self.sup.handle(command, self.rig.t_s, authorised).accepted

    def to_running(self) -> None:
        self.step()
        assert self.cmd("arm") and self.cmd("homed") and self.cmd("start")
        self.sup.acknowledge_resync()
        self.step()
        assert self.sup.state is SessionState.RUNNING


def drive(state: SessionState) -> Harness:
    """A harness whose supervisor is in ``state``, reached by commands and ticks only."""
    h = Harness()
    h.step()
    paths: dict[SessionState, list[str]] = {
        SessionState.IDLE: [],
        SessionState.HOMING: ["arm"],
        SessionState.READY: ["arm", "homed"],
        SessionState.RUNNING: ["arm", "homed", "start"],
        SessionState.PAUSED: ["arm", "homed", "start", "pause"],
        SessionState.FINISHED: ["arm", "homed", "start", "stop"],
        SessionState.ESTOP: ["estop"],
    }
    if state is SessionState.FAULT:
        h.rig.limit_flags = 0b1
        h.step()
        h.rig.limit_flags = 0
    else:
        for c in paths[state]:
            assert h.cmd(c), c
    assert h.sup.state is state
    return h


# --- the table ------------------------------------------------------------------------

ALLOWED = sorted(TRANSITIONS.items())


def test_table_has_every_documented_transition() -> None:
    s, c = SessionState, SessionCommand
    assert TRANSITIONS[(s.IDLE, c.ARM)] is s.HOMING
    assert TRANSITIONS[(s.HOMING, c.HOMED)] is s.READY
    assert TRANSITIONS[(s.READY, c.START)] is s.RUNNING
    assert TRANSITIONS[(s.RUNNING, c.PAUSE)] is s.PAUSED
    assert TRANSITIONS[(s.PAUSED, c.RESUME)] is s.RUNNING
    assert TRANSITIONS[(s.RUNNING, c.STOP)] is s.FINISHED
    assert TRANSITIONS[(s.PAUSED, c.STOP)] is s.FINISHED
    assert TRANSITIONS[(s.FINISHED, c.RESET)] is s.IDLE
    assert TRANSITIONS[(s.FAULT, c.CLEAR_FAULT)] is s.IDLE
    assert TRANSITIONS[(s.ESTOP, c.CLEAR_FAULT)] is s.IDLE
    assert all(TRANSITIONS[(state, c.ESTOP)] is s.ESTOP for state in s)
    # 10 above + 2 aborts (homing/ready → idle on stop) + estop from all 8 states.
    assert len(TRANSITIONS) == 12 + 8
    assert SessionCommand.HOMED not in APP_COMMANDS


@pytest.mark.parametrize(("key", "target"), ALLOWED, ids=[f"{s}-{c}" for (s, c), _ in ALLOWED])
def test_every_allowed_transition_is_accepted(
    key: tuple[SessionState, SessionCommand], target: SessionState
) -> None:
    state, command = key
    h = drive(state)
    if command is SessionCommand.CLEAR_FAULT:
        h.run(500)  # 0.5 s of healthy ticks: the cause is gone
    result = h.sup.handle(command, h.rig.t_s, authorised=True)
    assert result.accepted, result.reason
    assert result.state == target
    assert h.sup.state is target


REJECTED = [(s, c) for s in SessionState for c in SessionCommand if (s, c) not in TRANSITIONS]


@pytest.mark.parametrize(("state", "command"), REJECTED, ids=[f"{s}-{c}" for s, c in REJECTED])
def test_every_other_command_is_rejected_with_its_reason(
    state: SessionState, command: SessionCommand
) -> None:
    h = drive(state)
    before = h.sup.rejected_commands
    result = h.sup.handle(command, h.rig.t_s, authorised=True)
    allowed = ", ".join(allowed_from(command))
    assert not result.accepted
    assert result.reason == f"{command} rejected: state is {state}, allowed from {allowed}"
    assert h.sup.state is state
    assert h.sup.rejected_commands == before + 1
    assert h.sup.events[-1][1:] == ("rejected", result.reason)


def test_reason_reads_as_documented() -> None:
    h = drive(SessionState.PAUSED)
    assert h.sup.handle("start", h.rig.t_s).reason == (
        "start rejected: state is paused, allowed from ready"
    )
    assert h.sup.handle("fly", h.rig.t_s).reason == "'fly' rejected: unknown command"
    assert h.sup.handle("pause", math.nan).reason == "pause rejected: time nan is not finite"
    assert h.sup.handle("estop", math.nan).accepted  # an e-stop is never refused
    assert h.sup.rejected_commands == 3


def test_clear_fault_needs_authorisation_and_the_cause_gone() -> None:
    h = drive(SessionState.FAULT)
    h.rig.limit_flags = 0b10
    h.run(10)
    assert h.sup.handle("clear_fault", h.rig.t_s).reason == (
        "clear_fault rejected: not authorised (a clinician must confirm)"
    )
    reason = h.sup.handle("clear_fault", h.rig.t_s, authorised=True).reason
    assert reason.startswith(
        "clear_fault rejected: cause still present (last breach limit_switch 0.000 s"
    )
    h.rig.limit_flags = 0
    h.run(499)
    assert not h.cmd("clear_fault", authorised=True)  # 0.499 s quiet < 0.5 s
    h.run(1)
    assert h.cmd("clear_fault", authorised=True)
    assert h.sup.state is SessionState.IDLE and h.sup.fault is None
    assert h.sup.needs_resync


def test_clear_estop_needs_the_input_released() -> None:
    h = Harness()
    h.rig.estop = True
    h.run(1000)
    assert h.sup.handle("clear_fault", h.rig.t_s, authorised=True).reason == (
        "clear_fault rejected: e-stop input still pressed"
    )
    h.rig.estop = False
    h.run(500)
    assert h.cmd("clear_fault", authorised=True)


def test_homed_needs_every_zero_sensor_covered() -> None:
    h = Harness()
    h.rig.zero_flags = 0b01
    h.step()
    assert h.cmd("arm")
    assert h.sup.handle("homed", h.rig.t_s).reason == (
        "homed rejected: zero sensors 0b1, all of 0b11 must be covered"
    )
    h.rig.zero_flags = 0b11
    h.step()
    assert h.cmd("homed")


# --- outputs per state ----------------------------------------------------------------


def test_running_passes_the_proposal_only_after_resync() -> None:
    h = Harness()
    h.step()
    assert h.cmd("arm") and h.cmd("homed") and h.cmd("start")
    proposal = RigCommand(3.0, -2.0, (0.08, 0.07))
    assert h.step(proposal) == RigCommand(0.0, 0.0, LEVEL_M)  # not yet resynchronised
    assert h.sup.unsynced_ticks == 1
    h.sup.acknowledge_resync()
    assert h.step(proposal) is proposal  # unchanged, not even copied
    assert h.step(RigCommand(9.0, -8.5, (0.2, -0.1))) == RigCommand(8.0, -8.0, (0.152, 0.0))
    assert h.sup.torque_clamps == 1
    assert h.cmd("pause") and h.cmd("resume")
    assert h.sup.needs_resync  # a resume resynchronises as well


@pytest.mark.parametrize(
    "state", [SessionState.IDLE, SessionState.READY, SessionState.FINISHED, SessionState.HOMING]
)
def test_motors_are_free_outside_a_session(state: SessionState) -> None:
    h = drive(state)
    out = h.run(2000)  # past any braking ramp
    assert (out.motor_left_torque_nm, out.motor_right_torque_nm) == (0.0, 0.0)


def test_estop_command_zeroes_torque_on_the_next_tick() -> None:
    h = Harness()
    h.to_running()
    h.rig.speed_mps = [1.5, 1.5]
    h.proposed = RigCommand(5.0, 5.0, (0.09, 0.06))
    assert h.step().motor_left_torque_nm == 5.0
    assert h.cmd("estop")
    out = h.step()
    assert out == RigCommand(0.0, 0.0, LEVEL_M)  # zero torque, platform held
    assert h.sup.fault is not None and h.sup.fault.code is FaultCode.ESTOP_COMMAND
    assert h.run(5000) == RigCommand(0.0, 0.0, LEVEL_M)  # e-stop never levels or moves


def test_controlled_stop_brakes_to_rest_then_frees_the_wheels() -> None:
    """Stop at 1.5 m/s on a 5.13 kg rim mass, 45.45 N per N·m: the ramp takes 1.5 s."""
    h = Harness()
    h.to_running()
    mass_kg, force_per_nm = 5.13, RigParams().rim_force_per_motor_torque_per_m
    h.rig.speed_mps = [1.5, 1.5]
    h.step()
    assert h.cmd("stop")
    torques = []
    for _ in range(3000):
        out = h.step()
        tau = out.motor_left_torque_nm
        torques.append(tau)
        v = h.rig.speed_mps[0]
        assert tau * v <= 0.0 and abs(tau) <= LIMITS.brake_torque_nm
        v = v + tau * force_per_nm / mass_kg * DT_S
        h.rig.speed_mps = [v, v]
    assert torques[0] < 0.0
    assert not h.sup.braking and torques[-1] == 0.0
    stop_tick = next(i for i, tau in enumerate(torques) if tau == 0.0)
    assert 1.45 <= stop_tick * DT_S <= 1.6  # 1.5 m/s at 1 m/s² plus the loop's lag


def test_platform_holds_then_levels_at_the_configured_rate() -> None:
    """From (0.100, 0.052) m to level 0.076 m: 0.024 m at 7.98 mm/s takes 3.01 s."""
    h = Harness(positions_m=(0.100, 0.052))
    h.pitch_rad = (0.100 - 0.052) / 0.914  # 3.0°
    h.to_running()
    assert h.cmd("stop")
    rate = LIMITS.level_rate_mps
    assert rate == pytest.approx(0.457 * math.radians(1.0))
    prev: tuple[float, ...] = (0.100, 0.052)
    levelling_started = None
    for k in range(5000):
        out = h.step()
        sp = out.actuator_setpoints_m
        for a, b in zip(sp, prev, strict=True):
            assert abs(a - b) <= rate * DT_S + 1e-12
        if k < 999:
            assert sp == (0.100, 0.052)  # held for level_delay_s = 1 s
        elif levelling_started is None and sp != prev:
            levelling_started = k
        h.rig.positions_m = sp  # the actuators follow their set-points
        h.pitch_rad = (sp[0] - sp[1]) / 0.914
        prev = sp
    assert levelling_started is not None and 999 <= levelling_started <= 1001
    assert prev == LEVEL_M
    assert h.sup.fault is None  # levelling never trips the tilt-rate check


# --- random command sequences ---------------------------------------------------------

BREACHES = ["none", "none", "none", "estop_input", "limit_switch", "app_lost", "overrun"]


class SupervisorMachine(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.h = Harness()
        self.h.step()
        self.latched = False  # a fault or e-stop happened and has not been cleared

    @rule(command=st.sampled_from(list(SessionCommand)), authorised=st.booleans())
    def command(self, command: SessionCommand, authorised: bool) -> None:
        sup = self.h.sup
        before = sup.state
        result = sup.handle(command, self.h.rig.t_s, authorised)
        if command is SessionCommand.ESTOP:
            assert result.accepted and sup.state is SessionState.ESTOP
        if command is SessionCommand.CLEAR_FAULT and not authorised:
            assert not result.accepted
        if not result.accepted:
            assert sup.state is before
        if sup.state in (SessionState.FAULT, SessionState.ESTOP):
            self.latched = True
        if result.accepted and command is SessionCommand.CLEAR_FAULT:
            self.latched = False

    @rule(ticks=st.integers(1, 600), breach=st.sampled_from(BREACHES), ack=st.booleans())
    def ticks(self, ticks: int, breach: str, ack: bool) -> None:
        h = self.h
        h.rig.estop = breach == "estop_input"
        h.rig.limit_flags = 1 if breach == "limit_switch" else 0
        h.app_age_s = 1.0 if breach == "app_lost" else 0.01
        h.overrun = breach == "overrun"
        h.rig.speed_mps = [1.2, 1.0]
        h.proposed = RigCommand(3.0, 3.0, (0.08, 0.07))
        if ack:
            h.sup.acknowledge_resync()
        for _ in range(ticks):
            out = h.step()
            self.check_output(out)
        h.rig.estop = False
        h.rig.limit_flags = 0
        h.app_age_s = 0.01
        h.overrun = False

    @precondition(lambda self: self.latched)
    @rule()
    def clear_when_quiet(self) -> None:
        self.h.run(LIMITS_QUIET_TICKS)
        if self.h.sup.handle("clear_fault", self.h.rig.t_s, authorised=True).accepted:
            self.latched = False

    def check_output(self, out: RigCommand) -> None:
        sup = self.h.sup
        tau = (out.motor_left_torque_nm, out.motor_right_torque_nm)
        assert all(math.isfinite(x) and abs(x) <= LIMITS.torque_soft_limit_nm for x in tau)
        if sup.state in (SessionState.FAULT, SessionState.ESTOP):
            self.latched = True
            fault = sup.fault
            assert fault is not None
            if fault.code is FaultCode.APP_HEARTBEAT_LOST:
                speeds = self.h.rig.speed_mps
                assert all(t * v <= 0.0 for t, v in zip(tau, speeds, strict=True))
                assert all(abs(t) <= LIMITS.brake_torque_nm for t in tau)
            else:
                assert tau == (0.0, 0.0)
        if sup.state is not SessionState.RUNNING:
            assert all(abs(t) <= LIMITS.brake_torque_nm for t in tau)

    @invariant()
    def never_running_while_latched(self) -> None:
        if self.latched:
            assert self.h.sup.state is not SessionState.RUNNING


LIMITS_QUIET_TICKS = round(LIMITS.clear_quiet_s / DT_S)

TestSupervisorMachine = SupervisorMachine.TestCase
TestSupervisorMachine.settings = settings(
    max_examples=60,
    stateful_step_count=30,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)


def test_a_fault_reported_by_the_loop_latches_and_needs_an_authorised_clear() -> None:
    h = Harness()
    h.step()
    assert h.cmd("arm")  # homing: the roller sweep runs
    h.sup.report_fault(FaultCode.CALIBRATION_FAILED, "left wheel blocked", h.rig.t_s)
    assert h.sup.state is SessionState.FAULT and h.sup.fault is not None
    assert (h.sup.fault.code, h.sup.fault.detail) == (
        FaultCode.CALIBRATION_FAILED,
        "left wheel blocked",
    )
    out = h.run(5)
    assert (out.motor_left_torque_nm, out.motor_right_torque_nm) == (0.0, 0.0)
    assert not h.cmd("arm")  # latched: no new session until cleared
    assert not h.cmd("clear_fault")  # a clinician must confirm
    assert h.cmd("clear_fault", authorised=True)
    assert h.sup.state is SessionState.IDLE
