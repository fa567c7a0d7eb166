"""The live control loop: one tick every period, against absolute deadlines.

Each tick, in this order (ros2_control's read → update → write, with the measured time):
read the driver (platform encoders re-zeroed, the deck's attitude by forward kinematics)
→ commands from the app → estimate + virtual chair + haptics and the platform's set-points
(only while running; homing set-points while homing) → supervisor clamps or replaces the
command → write the driver → the virtual rider's hands (sim rig) → one telemetry sample
into the shared ring. Nothing in a tick
does I/O but the driver and the shared block, designs gains or allocates more than a few
small tuples.

Homing is a lifecycle of phases the same loop steps tick by tick, every tick under the
supervisor with its checks (docs/safety.md): the calibration sweep (the rollers driven by
:class:`~engine.calibration.CalibrationSweep`), then the design (the fit, the controllers
and observers, the platform's terrain targets: too slow for a tick, so built by
:class:`~engine.live.worker.OffTickWorker` while the loop holds the rig with zero torque),
then the platform onto its zero sensors. A loaded session's scenario is built off the tick
the same way. Results are swapped in at a tick boundary; only the loop thread writes to
the driver.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

from drivers.base import HandTorqueInput, RigCommand, RigDriver, RigSensors, motor_command
from engine.calibration import CalibrationError, CalibrationSweep, SweepData, fit_sweep
from engine.chair import ChairState
from engine.codes import FAULT_CODES, HAND_COMMAND_MAX_NM, HAND_COMMAND_MAX_S, STATE_CODES
from engine.haptics import HapticRenderer
from engine.live.channel import Channel, EngineStatus
from engine.live.design_process import DesignProcess
from engine.live.rtsched import JitterStats, sleep_until_ns
from engine.live.worker import JobResult, OffTickWorker
from engine.params import SimParams
from engine.platform import (
    HomingOutcome,
    PlatformConfig,
    PlatformController,
    TerrainTargets,
    default_platform,
    rig_platform,
)
from engine.rider import VirtualRider
from engine.safety_limits import FaultCode, SafetyLimits
from engine.scenario import Scenario
from engine.supervisor import Supervisor

ORPHAN_EXIT_S = (2.0, 10.0)
"""With the app process gone: leave once the motors are safe and ≥ 2 s have passed (the
heartbeat timeout has braked the rollers by then), at the latest after 10 s."""
OVERRUN_LOG_MAX = 100
MAX_CATCH_UP_SLOTS = 100
"""Skipped slots a board rig's renderer steps over by its model (100 ms); a longer blind
spell is left for the per-tick checks to judge."""
TEST_STALL_MAX_TICKS = 10_000
TEST_STALL_MAX_MS = 20.0


_HOLD = motor_command(0.0, 0.0)
"""Zero torque, the platform held: what homing proposes while it waits for a design."""


def _design(
    session: LoopSession,
    data: SweepData,
    platform: PlatformController | None,
    designer: DesignProcess | None = None,
) -> SessionDesign:
    """The design job (off the tick): fit the sweep, design the renderer's observers and
    controllers on it, and build the platform's terrain targets. With ``designer`` the fit
    and the gains come from the design process (no interpreter lock shared with the loop);
    only building the renderer from them happens here."""
    if designer is not None:
        result = designer.request(session.params, data)
        cal, gains = result.calibration, result.renderer
    else:
        cal, gains = fit_sweep(data, session.params.rig), None
    left, right = cal.rim_models()
    renderer = HapticRenderer(session.params, session.scenario.terrain, left, right, gains)
    targets = None
    if platform is not None:
        targets = TerrainTargets(session.scenario.terrain, platform.config.targets)
    return SessionDesign(cal.to_dict(), renderer, targets)


def warm_up(session: LoopSession, data: SweepData, designer: DesignProcess | None) -> float:
    """Run one design on ``data`` (a simulated rig's sweep) before real time and before the
    rig is opened; returns its wall time [s].

    The first design in a process pays for lazy imports and first calls (SciPy's and
    python-control's modules, LAPACK set-up): in the design process, and for building the
    renderer, here. Paid in the first arm's design phase instead, it held the interpreter
    lock in long stretches and the loop overran 3–8 ticks in a row.
    """
    t0 = time.monotonic()
    _design(session, data, None, designer)
    return time.monotonic() - t0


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


class HomingPhase(Enum):
    """Where homing is (the supervisor's state is ``homing`` throughout)."""

    NONE = "none"
    SWEEP = "sweep"
    DESIGN = "design"
    PLATFORM = "platform"


@dataclass(frozen=True)
class SessionDesign:
    """What the design job hands the loop: the calibration and what was designed on it."""

    calibration: dict[str, object]
    renderer: HapticRenderer
    targets: TerrainTargets | None


@dataclass
class LoopReport:
    ticks: int
    missed: int
    jitter_us: dict[str, float | int]
    overruns_max_run: int
    commands: int
    rejected: int
    overrun_runs: list[tuple[float, int, str, str]] = field(default_factory=list)
    """Runs of ≥ 3 overruns in a row: (tick time [s] at the run's end, its length, the
    supervisor's state and the homing phase then), the first :data:`OVERRUN_LOG_MAX`."""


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
        loop_cpu: int | None = None,
        designer: DesignProcess | None = None,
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
        self._skipped_slots = 0
        """Slots the loop skipped before this tick (a tick that overran a whole period)."""
        self._last_render_sensors: RigSensors | None = None
        self._t0_ns = 0
        self._speed = (0.0, 0.0)
        """Encoder speed estimate [m/s] for the ticks the renderer does not run (a braking
        ramp needs the wheels' real speed, not 0)."""
        self._last_counts: tuple[int, int] | None = None
        self.rt_fifo = False
        self.rt_locked = False
        self.calibration_error = ""
        self._phys_t_s = 0.0
        self._simulated_time = bool(getattr(driver, "simulated_time", False))
        self.test_hooks = test_hooks
        """Accept ``test_stall`` (fault-injection benches and tests only; off by default)."""
        self._stall_ticks = 0
        self._stall_ns = 0
        self.parent_pid = 0
        """The app's pid: when it dies (even by SIGKILL) the loop stops the motors and ends,
        rather than living on as an orphan that holds the rig and real-time priority."""
        self._orphan_t_s: float | None = None
        self.designer = designer
        """The design process (engine/live/design_process.py); None: design in the worker."""
        self.worker = OffTickWorker(loop_cpu)
        """Builds designs and sessions off the tick (started before real-time is entered)."""
        self._job = ""
        """What the worker is doing for us: "design", "load" or ""."""
        self._load_seq = -1
        self.homing_phase = HomingPhase.NONE
        self._sweep: CalibrationSweep | None = None
        self._sweep_refused = ""
        """Why the sweep refused to go on this tick (latched after the tick's checks)."""
        self.job_wall_s: dict[str, float] = {}
        """Wall time of the last design and load job [s] (the engine's final report)."""
        self._status_tick = 0
        self.overrun_runs: list[tuple[float, int, str, str]] = []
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
                if ok:  # answered when the build is done (see _adopt)
                    self._load_seq = seq
                    continue
            elif name == "test_stall":
                ok, reason = self._test_stall(args)
            elif name == "invalid":
                ok, reason = False, "malformed command slot"
            elif name == "arm" and self._job == "load":
                ok, reason = False, "arm rejected: the session is still loading"
            else:
                result = self.supervisor.handle(name, t_s, authorised=authorised)
                ok, reason = result.accepted, result.reason
                if ok and name in ("estop", "stop"):
                    abort = name
                if ok and name == "arm":
                    # Every session calibrates afresh (and re-homes): the last session's
                    # renderer has drifted and the rider's chair may have changed.
                    self.session.renderer = None
                    self._end_homing()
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
        state = self.supervisor.state
        if state != "running":
            return False, f"hand: keyboard pushes act only while a session runs (state is {state})"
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
        """Start building the session ``text`` names off the tick; (True, "") when it is
        under way (the reply follows when it is built)."""
        if self.supervisor.state not in ("idle", "finished"):
            return False, f"load rejected: state is {self.supervisor.state}, allowed from idle"
        if self.on_load is None:
            return False, "load: not supported by this engine"
        if self._job:
            return False, f"load rejected: the engine is busy ({self._job})"
        on_load = self.on_load
        self.worker.submit(lambda: on_load(text))
        self._job = "load"
        return True, ""

    # -- homing: a lifecycle of phases, one step per tick ----------------------------------
    def _homing_command(self, t_s: float, sensors: RigSensors) -> RigCommand:
        """This homing tick's proposal (the supervisor checks and clamps it)."""
        phase = self.homing_phase
        if phase is HomingPhase.NONE:
            self._sweep = CalibrationSweep(self.session.params.rig, 1e9 / self.period_ns)
            self.supervisor.begin_sweep()
            self.homing_phase = phase = HomingPhase.SWEEP
        if phase is HomingPhase.SWEEP:
            sweep = self._sweep
            assert sweep is not None
            try:
                command = sweep.step(t_s, sensors)
            except CalibrationError as exc:
                # Latched after this tick's checks: a count glitch reads as an overspeed
                # to the sweep too, and the supervisor's code (encoder_jump) names it.
                self._sweep_refused = str(exc)
                return _HOLD
            if sweep.done:
                self._sweep = None
                self.supervisor.end_sweep()
                self.homing_phase = HomingPhase.DESIGN
                session, data, platform = self.session, sweep.data(), self.platform
                designer = self.designer
                self.worker.submit(lambda: _design(session, data, platform, designer))
                self._job = "design"
            return command
        if phase is HomingPhase.PLATFORM and self.platform is not None:
            return motor_command(0.0, 0.0, self.platform.homing_update(t_s, sensors))
        return _HOLD  # the design is being built: zero torque, the platform held

    def _calibration_failed(self, reason: str, t_s: float) -> None:
        """A refused sweep or fit latches a fault with its reason (the app and the
        telemetry show it; a clinician clears it); the supervisor zeroes the motors."""
        self._end_homing()
        if self.supervisor.state == "homing":
            self.calibration_error = reason
            self.supervisor.report_fault(FaultCode.CALIBRATION_FAILED, reason, t_s)

    def _end_homing(self) -> None:
        """Homing is over or abandoned (stop, e-stop, fault, a new arm)."""
        if self._job == "design":
            self.worker.abandon()
            self._job = ""
        self._sweep = None
        self.supervisor.end_sweep()
        self.homing_phase = HomingPhase.NONE

    def _adopt(self, done: JobResult[object], t_s: float) -> None:
        """A job finished: swap its result in at this tick boundary."""
        job, self._job = self._job, ""
        self.job_wall_s[job] = done.wall_s
        if job == "load":
            ok = not done.error and self.supervisor.state in ("idle", "finished")
            if ok:
                assert isinstance(done.value, LoopSession)
                self.session = done.value
                reason = "loaded"
            elif done.error:
                reason = f"load failed: {done.error}"
            else:
                reason = f"load dropped: state is {self.supervisor.state}"
            if not ok:
                self.rejected += 1
            self.channel.reply(
                self._load_seq, ok, STATE_CODES.get(self.supervisor.state, -1), reason
            )
            return
        if self.supervisor.state != "homing" or self.homing_phase is not HomingPhase.DESIGN:
            return  # homing was left meanwhile
        if done.error:
            self._calibration_failed(done.error, t_s)
            return
        design = done.value
        assert isinstance(design, SessionDesign)
        self.session.renderer = design.renderer
        self.session.calibration = design.calibration
        platform = self.platform
        self.homing_phase = HomingPhase.PLATFORM
        # ``homed`` follows once the platform has found its zero sensors and re-zeroed
        # (see _homing_step); a rig without actuators is there already.
        if platform is not None:
            platform.begin_session(self.session.scenario.terrain, design.targets)
            platform.start_homing()
        if not self.supervisor.level_setpoints_m:
            self.supervisor.handle("homed", t_s)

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
            # The tick's time (see _tick_time_s): the sim rig's plant stands still while
            # this process does, so there one tick is one period and a late wake-up costs
            # timing (counted below) but never skews the physics; a rig on its own clock
            # (a board) kept moving, so its ticks are dated when they run.
            self._phys_t_s = self._tick_time_s(now)
            self._tick(self._phys_t_s, now)
            self._skipped_slots = 0  # consumed by this tick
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
                    self._skipped_slots = int(missed)
            else:
                if overrun_run >= 3 and len(self.overrun_runs) < OVERRUN_LOG_MAX:
                    self.overrun_runs.append(
                        (
                            self._phys_t_s,
                            overrun_run,
                            str(self.supervisor.state),
                            self.homing_phase.value,
                        )
                    )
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
        self.worker.close()
        self._publish_status(tick, (time.monotonic_ns() - self._t0_ns) * 1e-9)
        return LoopReport(
            tick,
            stats.missed,
            stats.summary(),
            max_run,
            self.commands,
            self.rejected,
            list(self.overrun_runs),
        )

    def _tick_time_s(self, now_ns: int) -> float:
        """This tick's time [s]: one period after the last on a rig in simulated time;
        on a rig on its own clock, when the tick woke (``now_ns``).

        A board's rollers keep turning while this process stalls. Counting ticks run let
        the tick clock fall behind the board's by every stall; dating a late tick by its
        slot did too, for that tick: after a 7 ms stall the driver saw a sample 7 ms newer
        than the tick, restarted its usual phase (> 5 ms off) and dated the sample as of
        the tick, and 7 ms of motion in 1 ms latched `encoder_jump` in the calibration
        sweep. Dated when it runs, the phase between tick and board stays put."""
        if self._simulated_time:
            return self._phys_t_s + self.dt_s
        return (now_ns - self._t0_ns) * 1e-9

    def _sample_age_s(self, t_s: float, now_ns: int, sample_t_s: float) -> float:
        """How long before the renderer's estimate the sample was taken [s].

        The renderer steps its observers and its virtual chair one period per tick, so its
        estimate stands on the slot grid, not at the tick's wake-up. A tick on a board's rig
        that woke late (0.2-0.9 ms every half second or so while an ordinary process had
        the other core and the kernel's load balancing put work on this one) measured a
        sample's age from the wake-up, and the observer took the lateness for motion:
        v × 0.5 ms is 1 mm at 2 m/s, a speed dip of 0.05 m/s in one tick and a force
        spike the other way on the next, short tick; a few of them in half a second latched
        `instability` (serial fault rows, one core kept busy). On the slot grid the age is
        the wake-up's less the lateness. The sim rig (simulated time) is dated by its slot
        already."""
        if self._simulated_time:
            return t_s - sample_t_s
        late_s = max(0, now_ns - self._deadline_ns) * 1e-9
        return t_s - late_s - sample_t_s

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
        if self._job and self.worker.pending is not None:
            done = self.worker.poll()
            if done is not None:
                self._adopt(done, t_s)
        state = sup.state
        if state != "homing" and self.homing_phase is not HomingPhase.NONE:
            self._end_homing()
        renderer = self.session.renderer
        self._update_speed(sensors)
        homing = state == "homing"
        if homing:
            # The sweep, then the design (off the tick), then the platform onto its zero
            # sensors: each a phase of this one loop (see the module's docstring).
            proposed = self._homing_command(t_s, sensors)
            sweep = self._sweep
            speed_l, speed_r = (
                sweep.speed_mps if sweep is not None and sweep.speed_ready else self._speed
            )
            chair = None
        elif state == "running" and renderer is not None:
            resynced = sup.needs_resync
            if resynced:
                self._resync(renderer, sensors)
            skipped = 0 if resynced else self._skipped_slots
            last = self._last_render_sensors
            if skipped and last is not None and not self._simulated_time:
                # The board's rollers kept turning through the skipped slots: step the
                # model over them (the last sample again: predicted, not measured), so the
                # estimate stands on this tick's slot (see _sample_age_s).
                for _ in range(min(skipped, MAX_CATCH_UP_SLOTS)):
                    renderer.update(last, 0.0)
            proposed = renderer.update(sensors, self._sample_age_s(t_s, now_ns, sensors.t_s))
            self._last_render_sensors = sensors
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
        if chair is None:
            self._last_render_sensors = None  # the next rendered tick starts afresh
        hb_counter, hb_ns = self.channel.app_heartbeat()
        hb_age = (now_ns - hb_ns) * 1e-9 if hb_counter > 0 else 0.0
        pitch = math.asin(chair.sin_pitch) if chair is not None else 0.0
        roll = math.asin(chair.sin_roll) if chair is not None else 0.0
        final = sup.tick(
            t_s, sensors, proposed, speed_l, speed_r, deck_pitch, deck_roll, self._overrun, hb_age
        )
        driver.write(final if platform is None else platform.to_rig_command(final))
        if homing:
            if self._sweep_refused:
                reason, self._sweep_refused = self._sweep_refused, ""
                self._calibration_failed(reason, t_s)
            if sup.state == "homing" and self.homing_phase is HomingPhase.PLATFORM:
                self._homing_step(t_s, sensors)
            if sup.state != "homing":  # homed, or a fault, stop or e-stop this tick
                self._end_homing()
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
        # A simulated hand never acts on a rig that is not rendering a session: in a fault
        # the motors are off, and a held key spun the bare rollers to 55 m/s (issue 14).
        if self.supervisor.state != "running":
            self._hand_until_s = -1.0
        elif t_s < self._hand_until_s:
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
