"""The session supervisor: the one state machine of a session and the command it writes.

It owns the session state (idle → homing → ready → running ⇄ paused → finished; any
state → fault or estop; DESIGN §6), accepts or rejects commands against one transition
table, latches faults from :class:`engine.safety.SafetyMonitor`, and each tick returns the
command actually to write: the proposed one (torque-clamped) while running, otherwise the
safe one. Safe outputs (docs/safety.md says why):

- e-stop: zero motor torque from the tick it is seen; the platform held where it is;
- fault: zero motor torque at once (a controlled stop for ``app_heartbeat_lost`` only);
  the platform held, then levelled at ``level_rate_radps`` when the code allows;
- pause / stop: a controlled braking ramp of the rollers to rest, then zero torque; on
  stop the platform is held, then levelled; on pause it is held;
- idle / ready / finished: zero motor torque (the rider's wheels are free).

Not thread-safe: call ``handle`` and ``tick`` from the loop's thread only (the app's
commands reach it through a queue). ``tick`` is real-time safe; ``handle`` is not
(it builds strings and records).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from enum import StrEnum
from types import MappingProxyType

from drivers.base import RigCommand, RigSensors
from engine.safety import SafetyMonitor
from engine.safety_limits import SAFE_ACTIONS, FaultCode, SafetyLimits
from engine.safety_stop import BrakeRamp, LevelRamp

_isfinite = math.isfinite
_new_command = tuple.__new__  # skips the NamedTuple's Python-level __new__ in the loop


class SessionState(StrEnum):
    IDLE = "idle"
    HOMING = "homing"
    READY = "ready"
    RUNNING = "running"
    PAUSED = "paused"
    FINISHED = "finished"
    FAULT = "fault"
    ESTOP = "estop"


class SessionCommand(StrEnum):
    ARM = "arm"
    HOMED = "homed"
    """Internal: the homing routine's completion, never accepted from the app."""
    START = "start"
    PAUSE = "pause"
    RESUME = "resume"
    STOP = "stop"
    ESTOP = "estop"
    CLEAR_FAULT = "clear_fault"
    RESET = "reset"


S, C = SessionState, SessionCommand

TRANSITIONS: MappingProxyType[tuple[SessionState, SessionCommand], SessionState] = MappingProxyType(
    {
        (S.IDLE, C.ARM): S.HOMING,
        (S.HOMING, C.HOMED): S.READY,
        (S.HOMING, C.STOP): S.IDLE,  # abort homing
        (S.READY, C.START): S.RUNNING,
        (S.READY, C.STOP): S.IDLE,  # disarm
        (S.RUNNING, C.PAUSE): S.PAUSED,
        (S.PAUSED, C.RESUME): S.RUNNING,
        (S.RUNNING, C.STOP): S.FINISHED,
        (S.PAUSED, C.STOP): S.FINISHED,
        (S.FINISHED, C.RESET): S.IDLE,
        (S.FAULT, C.CLEAR_FAULT): S.IDLE,
        (S.ESTOP, C.CLEAR_FAULT): S.IDLE,
    }
    | {(state, C.ESTOP): S.ESTOP for state in S}
)
"""Every allowed (state, command) → next state; anything else is rejected, never acted on."""

APP_COMMANDS = frozenset(C) - {C.HOMED}
"""Commands the app may send; ``homed`` is the engine's own event."""

_WATCH_APP = frozenset({S.HOMING, S.RUNNING, S.PAUSED})


def allowed_from(command: SessionCommand) -> tuple[SessionState, ...]:
    """The states in which ``command`` is accepted, in lifecycle order."""
    return tuple(s for s in S if (s, command) in TRANSITIONS)


@dataclass(frozen=True)
class CommandResult:
    """The answer to one command: accepted or not, why, and the state after it."""

    accepted: bool
    reason: str
    state: str


@dataclass(frozen=True)
class FaultRecord:
    """A latched fault or e-stop: its code, what was seen, and when [s, loop clock]."""

    code: FaultCode
    detail: str
    t_s: float


Event = tuple[float, str, str]
"""(t_s, kind, detail) with kind one of: transition, fault, rejected, resync."""


class Supervisor:
    """The session state machine and the safe-output logic around the per-tick checks."""

    def __init__(
        self,
        limits: SafetyLimits,
        level_setpoints_m: tuple[float, ...],
        dt_s: float,
        encoder_step_m: float,
        events_maxlen: int = 256,
    ) -> None:
        if not (_isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be a positive number, got {dt_s!r}")
        level = tuple(float(x) for x in level_setpoints_m)
        stroke = limits.actuator_stroke_m
        if not all(_isfinite(x) and 0.0 <= x <= stroke for x in level):
            raise ValueError(f"level set-points must lie in [0, {stroke:g}] m, got {level!r}")
        self.limits = limits
        self.level_setpoints_m = level
        self.dt_s = dt_s
        self.monitor = SafetyMonitor(limits, encoder_step_m, len(level), dt_s)
        self.events: deque[Event] = deque(maxlen=events_maxlen)
        self.rejected_commands = 0
        self.torque_clamps = 0
        """Ticks on which a proposed torque was clamped to the soft limit."""
        self.unsynced_ticks = 0
        """Running ticks that output zero torque because the resync was not acknowledged."""
        self.latched_breaches = 0
        """Breaches seen while already in fault or e-stop (the first one stays latched)."""
        self._state = S.IDLE
        self._fault: FaultRecord | None = None
        self._needs_resync = True
        self.sweeping = False
        """The loop is stepping the calibration sweep (homing): the rollers are driven, so
        the proposed torque passes (clamped) and every motion check runs as in running."""
        self._soft = limits.torque_soft_limit_nm
        self._stroke = stroke
        # Last tick's inputs that a transition starts from.
        self._last_t = -math.inf
        self._last_violation_t = -math.inf
        self._last_violation = "e-stop command"
        self._last_positions: tuple[float, ...] = ()
        self._last_zero_flags = 0
        self._last_estop = False
        self._last_app_age = math.inf
        self._last_vl = 0.0
        self._last_vr = 0.0
        self._brake = BrakeRamp(limits)
        self._platform = LevelRamp(limits, level, dt_s)

    # --- read-only views -------------------------------------------------------------

    @property
    def state(self) -> SessionState:
        return self._state

    @property
    def fault(self) -> FaultRecord | None:
        """The latched fault or e-stop record; None outside fault and estop."""
        return self._fault

    @property
    def overruns(self) -> int:
        return self.monitor.overruns

    @property
    def needs_resync(self) -> bool:
        """True until the loop has re-synchronised its set-points with the rig.

        Set on every entry into running and on clear_fault. While it is set, a running
        tick outputs zero torque instead of the proposal; the loop resets its renderer to
        the measured state, then calls :meth:`acknowledge_resync`.
        """
        return self._needs_resync

    @property
    def braking(self) -> bool:
        """A controlled braking ramp is in progress."""
        return self._brake.active

    def rebase_tilt(self) -> None:
        """The platform's encoders were re-zeroed (homing): the next attitude is a new
        tilt-rate reference, not a jump of the deck."""
        self.monitor.rebase_tilt()

    def begin_sweep(self) -> None:
        """The calibration sweep starts driving the rollers (homing only)."""
        self.sweeping = True
        self.monitor.reset_motion()

    def end_sweep(self) -> None:
        self.sweeping = False

    def acknowledge_resync(self) -> None:
        if self._needs_resync:
            self._needs_resync = False
            self.events.append((self._last_t, "resync", "set-points re-synchronised"))

    # --- commands --------------------------------------------------------------------

    def handle(self, command: str, t_s: float, authorised: bool = False) -> CommandResult:
        """Apply one command now; a command not allowed in this state is rejected."""
        try:
            cmd = SessionCommand(command)
        except ValueError:
            return self._reject(t_s, f"{command!r} rejected: unknown command")
        if not _isfinite(t_s):
            if cmd is not C.ESTOP:
                return self._reject(t_s, f"{cmd} rejected: time {t_s!r} is not finite")
            t_s = self._last_t  # an e-stop is never refused
        state = self._state
        nxt = TRANSITIONS.get((state, cmd))
        if nxt is None:
            allowed = ", ".join(allowed_from(cmd))
            return self._reject(t_s, f"{cmd} rejected: state is {state}, allowed from {allowed}")
        if cmd is C.CLEAR_FAULT:
            why = self._clear_refusal(authorised)
            if why:
                return self._reject(t_s, f"clear_fault rejected: {why}")
        elif cmd is C.HOMED:
            n = len(self.level_setpoints_m)
            want = (1 << n) - 1
            if self._last_zero_flags & want != want:
                return self._reject(
                    t_s,
                    f"homed rejected: zero sensors {self._last_zero_flags:#b}, "
                    f"all of {want:#b} must be covered",
                )
        if cmd is C.ESTOP:
            if self._last_t >= self._last_violation_t:
                self._last_violation_t = self._last_t
                self._last_violation = "e-stop command"
            if state is not S.ESTOP:
                self._latch(S.ESTOP, FaultRecord(FaultCode.ESTOP_COMMAND, "e-stop command", t_s))
            return CommandResult(True, "estop accepted", str(self._state))
        self._enter(nxt, t_s, f"{cmd}")
        return CommandResult(True, f"{cmd} accepted", str(self._state))

    def _reject(self, t_s: float, reason: str) -> CommandResult:
        self.rejected_commands += 1
        self.events.append((t_s, "rejected", reason))
        return CommandResult(False, reason, str(self._state))

    def _clear_refusal(self, authorised: bool) -> str:
        if not authorised:
            return "not authorised (a clinician must confirm)"
        if self._last_estop:
            return "e-stop input still pressed"
        quiet = self._last_t - self._last_violation_t
        need = self.limits.clear_quiet_s
        if quiet < need:
            return (
                f"cause still present (last breach {self._last_violation} {quiet:.3f} s ago, "
                f"needs {need:g} s clear)"
            )
        age = self._last_app_age
        if age > self.limits.app_heartbeat_timeout_s:
            return f"app heartbeat {age:.3f} s old"
        return ""

    # --- transitions -----------------------------------------------------------------

    def _enter(self, new: SessionState, t_s: float, why: str) -> None:
        old = self._state
        self._state = new
        self.events.append((t_s, "transition", f"{old} → {new} ({why})"))
        if new is S.RUNNING:
            self._needs_resync = True
            self._brake.cancel()
            self.monitor.reset_motion()
        elif new is S.PAUSED:
            self._start_brake(t_s)
            self._hold_platform(level_after_s=None, t_s=t_s)
        elif new is S.FINISHED:
            self._start_brake(t_s)
            self._hold_platform(level_after_s=self.limits.level_delay_s, t_s=t_s)
        elif new is S.IDLE and old in (S.FAULT, S.ESTOP):
            self._fault = None
            self._needs_resync = True
            self._hold_platform(level_after_s=None, t_s=t_s)
        elif new is S.READY or (new is S.IDLE and old is S.HOMING):
            self._hold_platform(level_after_s=None, t_s=t_s)
        # finished → idle (reset) keeps any braking and levelling in progress.

    def _latch(self, new: SessionState, record: FaultRecord) -> None:
        self._fault = record
        self.events.append((record.t_s, "fault", f"{record.code}: {record.detail}"))
        self._enter(new, record.t_s, str(record.code))
        action = SAFE_ACTIONS[record.code]
        if action.brake:
            self._start_brake(record.t_s)
        else:
            self._brake.cancel()
        self._hold_platform(
            level_after_s=self.limits.level_delay_s if action.level else None, t_s=record.t_s
        )

    def _start_brake(self, t_s: float) -> None:
        self._brake.start(t_s, self._last_vl, self._last_vr)

    def _hold_platform(self, level_after_s: float | None, t_s: float) -> None:
        self._platform.hold(t_s, self._last_positions, level_after_s)

    # --- the tick --------------------------------------------------------------------

    def tick(
        self,
        t_s: float,
        sensors: RigSensors,
        proposed: RigCommand,
        speed_left_mps: float,
        speed_right_mps: float,
        pitch_rad: float,
        roll_rad: float,
        overrun: bool,
        app_heartbeat_age_s: float,
    ) -> RigCommand:
        """Check this tick and return the command to write. Real-time safe.

        ``proposed`` is the renderer's command; ``speed_*`` the estimated roller rim speeds
        [m/s]; ``pitch_rad``/``roll_rad`` the platform attitude; ``overrun`` whether the
        previous tick missed its deadline; ``app_heartbeat_age_s`` the time since the app
        was last heard from [s].
        """
        state = self._state
        running = state is S.RUNNING
        sweeping = self.sweeping and state is S.HOMING
        breach = self.monitor.check(
            t_s, sensors, proposed, speed_left_mps, speed_right_mps, pitch_rad, roll_rad,
            overrun, app_heartbeat_age_s, (running and not self._needs_resync) or sweeping,
            state in _WATCH_APP,
        )  # fmt: skip
        self._last_t = t_s
        self._last_estop = sensors.estop_pressed
        if breach is None:
            self._last_positions = sensors.actuator_positions_m
            self._last_zero_flags = sensors.zero_flags
            self._last_app_age = app_heartbeat_age_s
            self._last_vl = speed_left_mps
            self._last_vr = speed_right_mps
        else:
            self._on_breach(t_s, *breach)
            state = self._state
            running = False
        if running:
            if not self._needs_resync:
                left, right, setpoints = proposed
                soft = self._soft
                if (
                    -soft <= left <= soft
                    and -soft <= right <= soft
                    and (not setpoints or 0.0 <= min(setpoints) <= max(setpoints) <= self._stroke)
                ):
                    return proposed  # the common case: nothing to clamp, nothing to copy
                return self._pass(proposed)
            self.unsynced_ticks += 1
            return _new_command(RigCommand, (0.0, 0.0, sensors.actuator_positions_m))
        if state is S.HOMING:
            if sweeping:  # the calibration sweep drives the rollers, within the soft limit
                soft = self._soft
                left = min(soft, max(-soft, proposed[0]))
                right = min(soft, max(-soft, proposed[1]))
                return _new_command(RigCommand, (left, right, ()))
            return _new_command(RigCommand, (0.0, 0.0, self._clamp_setpoints(proposed[2])))
        left = right = 0.0
        if self._brake.active:
            left, right = self._brake.update(t_s, speed_left_mps, speed_right_mps)
        return _new_command(RigCommand, (left, right, self._platform.update(t_s)))

    def report_fault(self, code: FaultCode, detail: str, t_s: float) -> None:
        """A fault the loop found outside the per-tick checks (a failed calibration):
        latched like any other, so it needs an authorised clear and names its cause."""
        if self._state in (S.FAULT, S.ESTOP):
            self.latched_breaches += 1
            return
        self._latch(S.FAULT, FaultRecord(code, detail, t_s))

    def _on_breach(self, t_s: float, code: FaultCode, detail: str) -> None:
        self._last_violation_t = t_s
        self._last_violation = str(code)
        state = self._state
        if state is S.ESTOP or (state is S.FAULT and code is not FaultCode.ESTOP_INPUT):
            self.latched_breaches += 1
            self._brake.cancel()  # a second problem during a controlled stop: torque off
            return
        new = S.ESTOP if code is FaultCode.ESTOP_INPUT else S.FAULT
        self._latch(new, FaultRecord(code, detail, t_s))

    def _pass(self, proposed: RigCommand) -> RigCommand:
        soft = self._soft
        left, right, setpoints = proposed
        clamped = False
        if left > soft or left < -soft:
            left = math.copysign(soft, left)
            clamped = True
        if right > soft or right < -soft:
            right = math.copysign(soft, right)
            clamped = True
        if setpoints and (min(setpoints) < 0.0 or max(setpoints) > self._stroke):
            setpoints = self._clamp_setpoints(setpoints)
            clamped = True
        if not clamped:
            return proposed
        self.torque_clamps += 1
        return _new_command(RigCommand, (left, right, setpoints))

    def _clamp_setpoints(self, setpoints: tuple[float, ...]) -> tuple[float, ...]:
        """Proposed set-points within [0, stroke]; a wrong count means hold, ``()``."""
        if len(setpoints) != len(self.level_setpoints_m):
            return ()
        stroke = self._stroke
        return tuple(min(stroke, max(0.0, x)) for x in setpoints)
