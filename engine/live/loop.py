"""The live control loop: one tick every period, against absolute deadlines.

Each tick, in this order (ros2_control's read → update → write, with the measured time):
read the driver (platform encoders re-zeroed, the deck's attitude by forward kinematics)
→ commands from the app → estimate + virtual chair + haptics and the platform's set-points
(only while running; homing set-points while homing) → supervisor clamps or replaces the
command → write the driver → the virtual rider's hands (sim rig) → one telemetry sample
into the shared ring. Nothing in a tick
does I/O but the driver and the shared block, designs gains or allocates more than a few
small tuples; session set-up (scenario, gains, calibration) happens in :meth:`load` and
in the homing state, never in a running tick.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from drivers.base import HandTorqueInput, RigDriver, RigSensors, motor_command
from engine.calibration import CalibrationError, run_calibration
from engine.chair import ChairState
from engine.haptics import HapticRenderer
from engine.live.channel import Channel, EngineStatus
from engine.live.link_hold import link_held
from engine.live.rtsched import JitterStats, sleep_until_ns
from engine.params import SimParams
from engine.platform import (
    HomingOutcome,
    PlatformConfig,
    PlatformController,
    default_platform,
    rig_platform,
)
from engine.rider import VirtualRider
from engine.safety_limits import FaultCode, SafetyLimits
from engine.scenario import Scenario
from engine.supervisor import Supervisor

STATE_CODES: dict[str, int] = {
    name: i
    for i, name in enumerate(
        ("idle", "homing", "ready", "running", "paused", "finished", "fault", "estop")
    )
}
FAULT_CODES: dict[str, int] = {code.value: i + 1 for i, code in enumerate(FaultCode)}
"""Telemetry carries the fault as a number: 0 none, else 1 + its index in FaultCode."""
HAND_COMMAND_MAX_S = 0.5
"""A keyboard push holds for at most this long: a lost key-up cannot keep a motor going."""
HAND_COMMAND_MAX_NM = 60.0
ORPHAN_EXIT_S = (2.0, 10.0)
"""With the app process gone: leave once the motors are safe and ≥ 2 s have passed (the
heartbeat timeout has braked the rollers by then), at the latest after 10 s."""
TEST_STALL_MAX_TICKS = 10_000
TEST_STALL_MAX_MS = 20.0


def make_supervisor(
    params: SimParams,
    dt_s: float,
    actuator_count: int,
    platform: PlatformConfig | None = None,
) -> Supervisor:
    """The supervisor for this rig: torque limits from the rig parameters; the platform's
    level set-points from its kinematics, its stroke and lever arm from its geometry
    (``platform`` None: the default platform for that many actuators)."""
    config = platform if platform is not None else default_platform(actuator_count)
    if config is None:
        limits = SafetyLimits(
            torque_soft_limit_nm=params.rig.motor_torque_limit_nm,
            torque_hard_limit_nm=1.25 * params.rig.motor_torque_limit_nm,
        )
        return Supervisor(limits, (), dt_s, params.rig.encoder_step_m)
    limits = SafetyLimits(
        torque_soft_limit_nm=params.rig.motor_torque_limit_nm,
        torque_hard_limit_nm=1.25 * params.rig.motor_torque_limit_nm,
        tilt_limit_rad=config.tilt_limit_rad,
        tilt_rate_limit_radps=config.tilt_rate_limit_radps,
        actuator_stroke_m=config.actuator.stroke_m,
        actuator_lever_m=config.lever_m,
    )
    return Supervisor(limits, config.level_extensions_m, dt_s, params.rig.encoder_step_m)


@dataclass
class LoopSession:
    """What one patient session needs, built outside the loop (gains designed here)."""

    params: SimParams
    scenario: Scenario
    rider: VirtualRider | None = None
    renderer: HapticRenderer | None = None
    calibration: dict[str, object] = field(default_factory=dict)


@dataclass
class LoopReport:
    ticks: int
    missed: int
    jitter_us: dict[str, float | int]
    overruns_max_run: int
    commands: int
    rejected: int


class LiveLoop:
    """Runs the session's ticks until shut down; owns time and nothing else."""

    def __init__(
        self,
        driver: RigDriver,
        session: LoopSession,
        supervisor: Supervisor,
        channel: Channel,
        rate_hz: float,
        on_load: Callable[[str], LoopSession] | None = None,
        test_hooks: bool = False,
        platform: PlatformController | None = None,
    ) -> None:
        self.driver = driver
        self.human: HandTorqueInput | None = driver if isinstance(driver, HandTorqueInput) else None
        self.session = session
        self.supervisor = supervisor
        self.channel = channel
        self.period_ns = round(1e9 / rate_hz)
        self.dt_s = self.period_ns * 1e-9
        if platform is None:
            config = rig_platform(driver.name, len(supervisor.level_setpoints_m))
            platform = PlatformController(config, self.dt_s) if config is not None else None
        self.platform = platform
        """The deck's pipeline (None: a rig without one); its config is the rig's own."""
        self.on_load = on_load
        self.stats = JitterStats(self.period_ns)
        self.running = True
        self.commands = 0
        self.rejected = 0
        self._hand = (0.0, 0.0)
        self._hand_until_s = -1.0
        self._overrun = False
        self._t0_ns = 0
        self._speed = (0.0, 0.0)
        """Encoder speed estimate [m/s] for the ticks the renderer does not run (a braking
        ramp needs the wheels' real speed, not 0)."""
        self._last_counts: tuple[int, int] | None = None
        self.rt_fifo = False
        self.rt_locked = False
        self.calibration_error = ""
        self._phys_t_s = 0.0
        self.test_hooks = test_hooks
        """Accept ``test_stall`` (fault-injection benches and tests only; off by default)."""
        self._stall_ticks = 0
        self._stall_ns = 0
        self.parent_pid = 0
        """The app's pid: when it dies (even by SIGKILL) the loop stops the motors and ends,
        rather than living on as an orphan that holds the rig and real-time priority."""
        self._orphan_t_s: float | None = None
        self._status_tick = 0
        self._fault_shown: object = None  # the FaultRecord whose detail the channel holds
        self._faults_shown = 0
        self.exit_reason = ""

    def request_stop(self, reason: str) -> None:
        """Async-signal-safe: only sets flags; the loop ends after the current tick."""
        self.exit_reason = reason
        self.running = False

    # -- commands ------------------------------------------------------------------------
    def _handle_commands(self, t_s: float) -> str:
        """Apply every pending command; returns a non-empty reason if motion must abort."""
        abort = ""
        while True:
            cmd = self.channel.poll_command()
            if cmd is None:
                return abort
            seq, name, authorised, args, text = cmd
            self.commands += 1
            state_code = STATE_CODES.get(self.supervisor.state, -1)
            if name == "shutdown":
                self.running = False
                self.supervisor.handle("stop", t_s)
                self.channel.reply(seq, True, state_code, "shutting down")
                abort = "shutdown"
                continue
            if name == "hand":
                ok, reason = self._hand_command(t_s, args)
            elif name == "load":
                ok, reason = self._load(text)
            elif name == "test_stall":
                ok, reason = self._test_stall(args)
            elif name == "invalid":
                ok, reason = False, "malformed command slot"
            else:
                result = self.supervisor.handle(name, t_s, authorised=authorised)
                ok, reason = result.accepted, result.reason
                if ok and name in ("estop", "stop"):
                    abort = name
                if ok and name == "arm":
                    # Every session calibrates afresh (and re-homes): the last session's
                    # renderer has drifted and the rider's chair may have changed.
                    self.session.renderer = None
                    # The new renderer starts the chair at the route's start: so must the
                    # virtual rider (its route progress and push rhythm), or after a cleared
                    # fault it thinks it has arrived and stops pushing.
                    if self.session.rider is not None:
                        self.session.rider.reset()
            if not ok:
                self.rejected += 1
            self.channel.reply(seq, ok, STATE_CODES.get(self.supervisor.state, -1), reason)

    def _hand_command(self, t_s: float, args: tuple[float, ...]) -> tuple[bool, str]:
        if self.human is None:
            return False, "hand: this rig has no simulated hands (a real patient is on it)"
        left, right, hold = args[0], args[1], args[2]
        if not all(math.isfinite(v) for v in (left, right, hold)):
            return False, "hand: non-finite torque or duration"
        if abs(left) > HAND_COMMAND_MAX_NM or abs(right) > HAND_COMMAND_MAX_NM:
            return False, f"hand: torque beyond ±{HAND_COMMAND_MAX_NM:g} N·m"
        self._hand = (left, right)
        self._hand_until_s = t_s + min(max(hold, 0.0), HAND_COMMAND_MAX_S)
        return True, "ok"

    def _test_stall(self, args: tuple[float, ...]) -> tuple[bool, str]:
        """Fault injection: busy-wait ``args[1]`` ms after each of the next ``args[0]`` ticks."""
        if not self.test_hooks:
            return False, "test_stall rejected: test hooks are off in this engine"
        ticks, ms = args[0], args[1]
        if not (
            math.isfinite(ticks)
            and math.isfinite(ms)
            and 1 <= ticks <= TEST_STALL_MAX_TICKS
            and 0.0 < ms <= TEST_STALL_MAX_MS
        ):
            return False, (
                f"test_stall rejected: ticks 1..{TEST_STALL_MAX_TICKS}, "
                f"ms in (0, {TEST_STALL_MAX_MS:g}]"
            )
        self._stall_ticks = int(ticks)
        self._stall_ns = int(ms * 1e6)
        return True, "ok"

    def _load(self, text: str) -> tuple[bool, str]:
        if self.supervisor.state not in ("idle", "finished"):
            return False, f"load rejected: state is {self.supervisor.state}, allowed from idle"
        if self.on_load is None:
            return False, "load: not supported by this engine"
        try:
            with link_held(self.driver):  # building a session (its terrain) sends no COMMAND
                self.session = self.on_load(text)
        except Exception as exc:  # untrusted input must never take the loop down
            return False, f"load failed: {exc}"
        return True, "loaded"

    # -- homing: calibration of the rollers ------------------------------------------------
    def _home(self) -> None:
        session = self.session
        t0 = self._t0_ns

        def clock() -> float:
            return (time.monotonic_ns() - t0) * 1e-9

        sweep_ticks = [0]

        def abort() -> str:
            # Called every tick of the sweep: keep the status block fresh (the app sees
            # "homing", not the stale state of before the arm, and the engine's beat).
            sweep_ticks[0] += 1
            if sweep_ticks[0] % 10 == 1:
                self._publish_status(self._status_tick, clock())
            reason = self._handle_commands(clock())
            if reason:
                return reason
            if not self.running:  # SIGTERM during the sweep
                return self.exit_reason or "stopping"
            # The sweep moves the wheels: a lost app stops it, as it stops a session.
            counter, beat_ns = self.channel.app_heartbeat()
            limit = self.supervisor.limits.app_heartbeat_timeout_s
            if counter > 0 and (time.monotonic_ns() - beat_ns) * 1e-9 > limit:
                return "app heartbeat lost"
            return ""

        try:
            cal = run_calibration(
                self.driver,
                session.params.rig,
                session.params.chair.wheel_radius_m,
                rate_hz=1e9 / self.period_ns,
                clock=clock,
                abort=abort,
                hold=lambda: link_held(self.driver),
            )
        except CalibrationError as exc:
            # A refused sweep latches a fault with its reason (the app and the telemetry
            # show it; a clinician clears it): the motors are already at zero (the sweep's
            # safe_stop) and nothing has moved the platform. A sweep aborted by a stop or
            # an e-stop command has left homing already and keeps that state.
            self.calibration_error = str(exc)
            if self.supervisor.state == "homing":
                self.supervisor.report_fault(FaultCode.CALIBRATION_FAILED, str(exc), clock())
            self._resume_clock(clock())
            return
        left, right = cal.rim_models()
        platform = self.platform
        with link_held(self.driver):  # the controllers' design sends no COMMAND
            renderer = HapticRenderer(session.params, session.scenario.terrain, left, right)
            if platform is not None:
                platform.begin_session(session.scenario.terrain)
        session.renderer = renderer
        session.calibration = cal.to_dict()
        # ``homed`` follows once the platform has found its zero sensors and re-zeroed
        # (see _homing_step); a rig without actuators is there already.
        if platform is not None:
            platform.start_homing()
        if not self.supervisor.level_setpoints_m:
            self.supervisor.handle("homed", clock())
        self._resume_clock(clock())

    def _resume_clock(self, t_s: float) -> None:
        """The sweep ran its own deadlines and clock: resume ours from now (after a failed
        sweep too, or the next tick would count the whole sweep as one late tick)."""
        self._deadline_ns = time.monotonic_ns() + self.period_ns
        self._phys_t_s = t_s
        self.stats._last_ns = 0
        self._last_counts = None  # the sweep moved the wheels: no speed across it

    # -- the loop ------------------------------------------------------------------------
    def run(self, max_seconds: float | None = None) -> LoopReport:
        period = self.period_ns
        self._t0_ns = time.monotonic_ns()
        self._deadline_ns = self._t0_ns + period
        end_ns = None if max_seconds is None else self._t0_ns + int(max_seconds * 1e9)
        stats = self.stats
        overrun_run = 0
        max_run = 0
        tick = 0
        while self.running:
            now = sleep_until_ns(self._deadline_ns)
            stats.record(now)
            # The tick acts on its own slot of the tick clock (one nominal period after the
            # last), not on when the OS woke us: the renderer integrates with the nominal
            # period and a simulated rig advances by exactly it, so a late wake-up costs
            # timing (counted below) but never skews the physics.
            self._phys_t_s += self.dt_s
            self._tick(self._phys_t_s, now)
            if self._stall_ticks:  # test hook (off unless test_hooks): an overrunning tick
                self._stall_ticks -= 1
                spin_until = time.monotonic_ns() + self._stall_ns
                while time.monotonic_ns() < spin_until:
                    pass
            tick += 1
            self._deadline_ns += period
            after = time.monotonic_ns()
            if after > self._deadline_ns:
                stats.missed += 1
                overrun_run += 1
                max_run = max(max_run, overrun_run)
                self._overrun = True
                # Never try to catch up with a burst of late ticks: skip to the next slot.
                if after > self._deadline_ns + period:
                    missed = (after - self._deadline_ns) // period
                    self._deadline_ns += missed * period
            else:
                overrun_run = 0
                self._overrun = False
            self._status_tick = tick
            if tick % 10 == 0:
                self._publish_status(tick, self._phys_t_s)
                if self.parent_pid and tick % 100 == 0 and self._orphaned(self._phys_t_s):
                    break
            if end_ns is not None and now >= end_ns:
                break
        self.driver.safe_stop()
        self._publish_status(tick, (time.monotonic_ns() - self._t0_ns) * 1e-9)
        return LoopReport(
            tick, stats.missed, stats.summary(), max_run, self.commands, self.rejected
        )

    def _orphaned(self, t_s: float) -> bool:
        """True once the app is gone and it is time to leave (see ORPHAN_EXIT_S)."""
        if os.getppid() == self.parent_pid:
            return False
        if self._orphan_t_s is None:
            self._orphan_t_s = t_s
            self.supervisor.events.append((t_s, "fault", "app process gone"))
        waited = t_s - self._orphan_t_s
        moving = self.supervisor.state in ("running", "paused", "homing")
        if waited >= ORPHAN_EXIT_S[1] or (waited >= ORPHAN_EXIT_S[0] and not moving):
            self.exit_reason = "app process gone"
            return True
        return False

    def _tick(self, t_s: float, now_ns: int) -> None:
        driver = self.driver
        sup = self.supervisor
        platform = self.platform
        sensors = driver.read(t_s)
        deck_pitch = deck_roll = 0.0
        if platform is not None:
            sensors = platform.correct(sensors)
            deck_pitch, deck_roll = platform.measure(sensors.actuator_positions_m)
        self._handle_commands(t_s)
        state = sup.state
        if state == "homing" and self.session.renderer is None:
            self._home()
            return
        renderer = self.session.renderer
        self._update_speed(sensors)
        homing = state == "homing"
        if homing:
            # Calibrated: drive the platform actuators slowly onto their zero sensors.
            setpoints = platform.homing_update(t_s, sensors) if platform is not None else ()
            proposed = motor_command(0.0, 0.0, setpoints)
            speed_l, speed_r = self._speed
            chair = None
        elif state == "running" and renderer is not None:
            if sup.needs_resync:
                self._resync(renderer, sensors)
            # The sample's age at this tick (a serial board's sample time is its own; the
            # sim rig's is the tick's: 0).
            proposed = renderer.update(sensors, t_s - sensors.t_s)
            if platform is not None:
                proposed = motor_command(proposed[0], proposed[1], platform.update(renderer.chair))
                if platform.warning:  # the first clipped target of the session
                    sup.events.append((t_s, "warning", platform.take_warning()))
            speed_l = renderer.obs_left.speed_mps
            speed_r = renderer.obs_right.speed_mps
            chair = renderer.chair
        else:
            proposed = motor_command(0.0, 0.0)
            speed_l, speed_r = self._speed
            chair = None
        hb_counter, hb_ns = self.channel.app_heartbeat()
        hb_age = (now_ns - hb_ns) * 1e-9 if hb_counter > 0 else 0.0
        pitch = math.asin(chair.sin_pitch) if chair is not None else 0.0
        roll = math.asin(chair.sin_roll) if chair is not None else 0.0
        final = sup.tick(
            t_s, sensors, proposed, speed_l, speed_r, deck_pitch, deck_roll, self._overrun, hb_age
        )
        driver.write(final if platform is None else platform.to_rig_command(final))
        if homing and sup.state == "homing":
            self._homing_step(t_s, sensors)
        hand_l, hand_r = self._hands(t_s, chair, sensors)
        exec_us = (time.monotonic_ns() - now_ns) * 1e-3
        lateness_us = (now_ns - self._deadline_ns) * 1e-3
        self.channel.write_telemetry(
            (
                t_s,
                chair.x_m if chair is not None else 0.0,
                chair.y_m if chair is not None else 0.0,
                chair.heading_rad if chair is not None else 0.0,
                pitch,
                roll,
                speed_l,
                speed_r,
                renderer.target_left_mps if renderer is not None else 0.0,
                renderer.target_right_mps if renderer is not None else 0.0,
                final[0],
                final[1],
                renderer.obs_left.hand_force_n if renderer is not None else 0.0,
                renderer.obs_right.hand_force_n if renderer is not None else 0.0,
                hand_l,
                hand_r,
                float(STATE_CODES.get(sup.state, -1)),
                float(self.fault_number()),
                deck_pitch if deck_pitch == deck_pitch else 0.0,  # NaN: FK failed, faulted
                deck_roll if deck_roll == deck_roll else 0.0,
                lateness_us,
                exec_us,
            )
        )

    def _homing_step(self, t_s: float, sensors: RigSensors) -> None:
        """After a homing tick's write: re-zero once every edge is found (the frame changes
        between two ticks), then ``homed`` on the next tick; a failed homing faults."""
        sup = self.supervisor
        platform = self.platform
        if platform is None:
            want = (1 << len(sensors.actuator_positions_m)) - 1
            if sensors.zero_flags & want == want:
                sup.handle("homed", t_s)
            return
        outcome = platform.homing_outcome()
        if outcome is HomingOutcome.REZERO:
            platform.rezero()
            sup.rebase_tilt()
        elif outcome is HomingOutcome.HOMED:
            want = (1 << len(sensors.actuator_positions_m)) - 1
            if sensors.zero_flags & want == want:
                sup.handle("homed", t_s)
        elif outcome is HomingOutcome.FAILED:
            sup.report_fault(FaultCode.HOMING_FAILED, platform.homing_reason, t_s)

    def _hands(self, t_s: float, chair: object, sensors: RigSensors) -> tuple[float, float]:
        """The simulated person's hand-rim torques for the next period (sim rig only)."""
        human = self.human
        if human is None:
            return 0.0, 0.0
        left = right = 0.0
        rider = self.session.rider
        renderer = self.session.renderer
        if rider is not None and renderer is not None and self.supervisor.state == "running":
            c = renderer.chair
            speeds = getattr(self.driver, "wheel_speed_mps", (c.speed_mps, c.speed_mps))
            left, right = rider.torque_nm(
                t_s, c.x_m, c.y_m, c.heading_rad, speeds[0], speeds[1], c.sin_pitch
            )
        if t_s < self._hand_until_s:
            left += self._hand[0]
            right += self._hand[1]
        human.apply_hand_torque_nm(left, right)
        return left, right

    def _update_speed(self, sensors: RigSensors) -> None:
        """Low-passed (10 ticks) encoder difference, every tick, so it is warm on leaving
        running."""
        counts = (sensors.encoder_left_counts, sensors.encoder_right_counts)
        last = self._last_counts
        self._last_counts = counts
        if last is None:
            return
        k = self.session.params.rig.encoder_step_m / self.dt_s
        a = 0.1
        vl, vr = self._speed
        self._speed = (
            vl + a * ((counts[0] - last[0]) * k - vl),
            vr + a * ((counts[1] - last[1]) * k - vr),
        )

    def _resync(self, renderer: HapticRenderer, sensors: RigSensors) -> None:
        c = renderer.chair
        renderer.reset(ChairState(c.x_m, c.y_m, c.heading_rad), sensors)
        if self.platform is not None:
            self.platform.reset(sensors.actuator_positions_m)
        self.supervisor.acknowledge_resync()

    def fault_number(self) -> int:
        fault = self.supervisor.fault
        return 0 if fault is None else FAULT_CODES.get(str(fault.code), -1)

    def _publish_status(self, tick: int, t_s: float) -> None:
        s = self.stats
        fault = self.supervisor.fault
        if fault is not None and fault is not self._fault_shown:  # a newly latched one
            self._fault_shown = fault
            self._faults_shown += 1
            self.channel.write_fault_text(self._faults_shown, f"{fault.code}: {fault.detail}")
        self.channel.write_status(
            EngineStatus(
                tick=tick,
                t_s=t_s,
                state=STATE_CODES.get(self.supervisor.state, -1),
                fault=self.fault_number(),
                sched_fifo=self.rt_fifo,
                memory_locked=self.rt_locked,
                missed=s.missed,
                # Percentiles scan the histogram: too slow for a tick. The app computes
                # them from the per-tick lateness in the telemetry instead.
                jitter_p99_us=0.0,
                jitter_p999_us=0.0,
                jitter_max_us=s.max_us,
                heartbeat_ns=time.monotonic_ns(),
            )
        )
