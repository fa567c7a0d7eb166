"""What the I/O board does with frames, as pure code: the emulator's firmware, caller-clocked.

:class:`BoardModel` owns the board's session (HELLO), its command sequence check, its
watchdog and its physics: the rollers are the simulated rig plant
(:class:`drivers.sim.SimRigDriver`), the platform actuators a first-order lag towards their
set-points with a speed limit inside a 0–0.152 m stroke, limit switches at the stroke ends
(the board stops an actuator that runs onto one), zero sensors near 0 and a hardware e-stop
input. Time is always passed in [s on the board's clock], so tests can step it by hand;
:mod:`drivers.serial.emulator` adds the wire, the real-time loop and fault injection.
"""

from __future__ import annotations

import math

from drivers.base import RigCommand
from drivers.serial.protocol import (
    EN_ACTUATORS,
    EN_MOTORS,
    ERR_BAD_ACTUATOR_COUNT,
    ERR_BAD_VERSION,
    ERR_NOT_READY,
    FAULT_WATCHDOG,
    PROTOCOL_VERSION,
    SEQ_GAP,
    SEQ_OK,
    SEQ_RESYNC,
    ST_ESTOP,
    ST_MOTORS_ON,
    Command,
    Frame,
    Hello,
    SequenceTracker,
    State,
    encode_error,
    encode_hello_ack,
)
from drivers.sim import SimRigConfig, SimRigDriver

STROKE_M = 0.152
"""Actuator stroke [m] (a 6-inch linear actuator)."""
SPEED_LIMIT_MPS = 0.1
ACTUATOR_TAU_S = 0.02
"""Time constant of the actuators' position loop [s]."""
LOWER_SWITCH_M = 0.001
"""At or below this extension the lower limit switch is pressed [m]."""
UPPER_SWITCH_M = STROKE_M - 0.001
ZERO_SENSOR_M = 0.005
"""At or below this extension the zero (homing) sensor is covered [m]."""
WATCHDOG_S = 0.050
"""No valid COMMAND for this long → bridges off, actuators hold, fault ``watchdog``."""
REARM_COMMANDS = 5
"""After a watchdog trip, this many valid in-sequence COMMANDs (or a HELLO) re-arm."""
DEFAULT_BOARD_ID = 0x5753_0001
_I32 = 1 << 32


def _wrap_i32(counts: int) -> int:
    return (counts + (1 << 31)) % _I32 - (1 << 31)


class BoardModel:
    """The board's logic and plant; ``handle`` frames and ``step`` time, both at ``now_s``."""

    def __init__(
        self,
        actuator_count: int = 2,
        sim_config: SimRigConfig | None = None,
        board_id: int = DEFAULT_BOARD_ID,
        version: int = PROTOCOL_VERSION,
        watchdog_s: float = WATCHDOG_S,
        initial_positions_m: tuple[float, ...] | None = None,
    ) -> None:
        if not 1 <= actuator_count <= 3:
            raise ValueError(f"board: actuator_count must be 1..3, got {actuator_count}")
        self.actuator_count = actuator_count
        self.board_id = board_id
        self.version = version
        self.watchdog_s = watchdog_s
        self.plant = SimRigDriver(sim_config)
        self._limit_nm = self.plant.config.motor_torque_limit_nm
        mid = 0.5 * STROKE_M
        pos = initial_positions_m or (mid,) * actuator_count
        if len(pos) != actuator_count:
            raise ValueError("board: one initial position per actuator")
        self.positions_m = [float(x) for x in pos]
        self._setpoints_m = list(self.positions_m)
        # Hardware inputs and injected sensor faults.
        self.estop_pressed = False
        self.encoder_stuck = False
        self.encoder_offset_counts = 0
        self.forced_limit_flags = 0
        self.torque_overreport_nm = 0.0
        """Non-zero: the left drive reports this torque whatever it is told (fault)."""
        """Limit-switch bits forced on (a switch tripped); those actuators are stopped."""
        # Session, sequence and watchdog.
        self.session = False
        self._host_seq = SequenceTracker()
        self.echo_seq = 0
        self._seq = 0
        self._motors_enabled = False
        self._cmd_nm = (0.0, 0.0)
        self._armed = False
        self.watchdog_tripped = False
        self._rearm_count = 0
        self._last_cmd_s = -math.inf
        self._not_run_s = 0.0
        """Time since the latest COMMAND in which the board's loop did not run [s]."""
        self.not_run_s = 0.0
        """All such time, for the counters [s]."""
        self.tripped_at_s = math.nan
        """Board time of the latest watchdog trip [s]."""
        self._t_s: float | None = None
        self._stuck_counts = 0
        self._enc = (0, 0)
        self._torque_nm = (0.0, 0.0)
        self.counts = dict.fromkeys(
            (
                "commands_applied",
                "stale_commands",
                "refused",
                "watchdog_trips",
                "stalls_not_counted",
                "seq_resyncs",
            ),
            0,
        )

    # ------------------------------------------------------------------ frames in
    def handle(self, frame: Frame, now_s: float) -> bytes | None:
        """Act on one decoded frame; returns the reply to send at once, if any."""
        if type(frame) is Command:
            return self._command(frame, now_s)
        if type(frame) is Hello:
            if frame.version != self.version:
                self.counts["refused"] += 1
                return encode_error(
                    self._next_seq(),
                    0,
                    ERR_BAD_VERSION,
                    f"board speaks v{self.version}, host asked v{frame.version}",
                )
            self.session = True
            self._host_seq.reset()
            self.echo_seq = 0
            self._motors_enabled = False
            self._cmd_nm = (0.0, 0.0)
            self._armed = self.watchdog_tripped = False
            self._hold()
            return encode_hello_ack(
                self._next_seq(), frame.seq, self.actuator_count, self.board_id, self.version
            )
        self.counts["refused"] += 1  # a board → host frame sent to the board
        return None

    def _command(self, cmd: Command, now_s: float) -> bytes | None:
        if not self.session:
            self.counts["refused"] += 1
            return encode_error(self._next_seq(), 0, ERR_NOT_READY, "COMMAND before HELLO")
        if cmd.enable & EN_ACTUATORS and len(cmd.setpoints_m) != self.actuator_count:
            self.counts["refused"] += 1
            return encode_error(
                self._next_seq(),
                self.echo_seq,
                ERR_BAD_ACTUATOR_COUNT,
                f"{len(cmd.setpoints_m)} set-points for {self.actuator_count} actuators",
            )
        verdict = self._host_seq.check(cmd.seq)
        if verdict is SEQ_RESYNC:
            # The host's numbering was lost (a forged or corrupt COMMAND far ahead, or a host
            # that started over): act as on a watchdog trip, bridges off until it re-arms.
            self.counts["seq_resyncs"] += 1
            self._trip(now_s)
        elif verdict is not SEQ_OK and verdict is not SEQ_GAP:
            self.counts["stale_commands"] += 1  # replayed, old or far: never applied
            return None
        self.step(now_s)
        if self.watchdog_tripped:
            in_time = now_s - self._last_cmd_s <= self.watchdog_s
            self._rearm_count = self._rearm_count + 1 if verdict is SEQ_OK and in_time else 1
            self._last_cmd_s = now_s
            self._not_run_s = 0.0
            if self._rearm_count < REARM_COMMANDS:
                return None
            self.watchdog_tripped = False
        self._last_cmd_s = now_s
        self._not_run_s = 0.0
        self._armed = True
        self.echo_seq = cmd.seq
        self.counts["commands_applied"] += 1
        self._motors_enabled = bool(cmd.enable & EN_MOTORS)
        self._cmd_nm = (
            (cmd.torque_left_nm, cmd.torque_right_nm) if self._motors_enabled else (0.0, 0.0)
        )
        if cmd.enable & EN_ACTUATORS:
            self._setpoints_m = [min(max(x, 0.0), STROKE_M) for x in cmd.setpoints_m]
        else:
            self._hold()
        self._apply_drive()
        return None

    def _hold(self) -> None:
        self._setpoints_m = list(self.positions_m)

    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq

    # ----------------------------------------------------------------------- time
    @property
    def bridges_on(self) -> bool:
        return (
            self.session and self._motors_enabled and not self.watchdog_tripped
        ) and not self.estop_pressed

    def _apply_drive(self) -> None:
        plant = self.plant
        if self.bridges_on:
            plant.write(RigCommand(self._cmd_nm[0], self._cmd_nm[1]))
        else:
            plant.write(RigCommand(0.0, 0.0))
            plant.safe_stop()  # bridges off: no current, no torque, at once

    def did_not_run(self, dt_s: float) -> None:
        """The board's loop was not running for ``dt_s`` [s] (an emulator's process was not
        scheduled): the watchdog does not count it. A board's firmware always runs, so the
        watchdog measures the host's silence only over time in which the board could have
        heard it; a stall of the host alone still trips it."""
        if dt_s > 0.0:
            self._not_run_s += dt_s
            self.not_run_s += dt_s
            self.counts["stalls_not_counted"] += 1

    def _trip(self, now_s: float) -> None:
        """Bridges off, actuators hold, until the host re-arms (REARM_COMMANDS)."""
        self.watchdog_tripped = True
        self.tripped_at_s = now_s
        self._rearm_count = 0
        self._hold()

    def step(self, now_s: float) -> None:
        """Advance the plant and actuators to ``now_s`` and run the watchdog."""
        silent_s = now_s - self._last_cmd_s - self._not_run_s
        if self._armed and not self.watchdog_tripped and silent_s > self.watchdog_s:
            self.counts["watchdog_trips"] += 1
            self._trip(now_s)
        self._apply_drive()
        last = self._t_s
        self._t_s = now_s
        sensors = self.plant.read(now_s)
        on = self.bridges_on
        self._torque_nm = (
            (sensors.motor_left_torque_nm, sensors.motor_right_torque_nm) if on else (0.0, 0.0)
        )
        if self.torque_overreport_nm:  # a drive that does not do what it is told
            self._torque_nm = (self.torque_overreport_nm, self._torque_nm[1])
        left = sensors.encoder_left_counts + self.encoder_offset_counts
        if self.encoder_stuck:
            left = self._stuck_counts
        else:
            self._stuck_counts = left
        self._enc = (_wrap_i32(left), _wrap_i32(sensors.encoder_right_counts))
        if last is not None and now_s > last:
            self._move_actuators(now_s - last)

    def _move_actuators(self, dt_s: float) -> None:
        holding = self.estop_pressed or self.watchdog_tripped
        frac = 1.0 - math.exp(-dt_s / ACTUATOR_TAU_S)
        max_step = SPEED_LIMIT_MPS * dt_s
        for i, x in enumerate(self.positions_m):
            if holding or self.forced_limit_flags >> (2 * i) & 3:
                continue
            dx = min(max((self._setpoints_m[i] - x) * frac, -max_step), max_step)
            new = x + dx
            # A limit switch stops the actuator running onto it (it may still back off).
            if dx > 0.0 and new > UPPER_SWITCH_M:
                new = max(x, UPPER_SWITCH_M)
            elif dx < 0.0 and new < LOWER_SWITCH_M:
                new = min(x, LOWER_SWITCH_M)
            self.positions_m[i] = min(max(new, 0.0), STROKE_M)

    # ----------------------------------------------------------------- frames out
    def state(self, now_us: int) -> State:
        """The STATE to send now (``step`` first); each call takes a new board seq."""
        limit = zero = 0
        for i, x in enumerate(self.positions_m):
            if x <= LOWER_SWITCH_M:
                limit |= 1 << (2 * i)
            if x >= UPPER_SWITCH_M:
                limit |= 2 << (2 * i)
            if x <= ZERO_SENSOR_M:
                zero |= 1 << i
        status = (ST_ESTOP if self.estop_pressed else 0) | (ST_MOTORS_ON if self.bridges_on else 0)
        return State(
            self._next_seq(),
            self.echo_seq,
            now_us,
            self._enc[0],
            self._enc[1],
            self._torque_nm[0],
            self._torque_nm[1],
            limit | self.forced_limit_flags,
            zero,
            status,
            FAULT_WATCHDOG if self.watchdog_tripped else 0,
            tuple(self.positions_m),
        )

    @property
    def last_command_s(self) -> float:
        """Board time of the latest valid COMMAND [s]."""
        return self._last_cmd_s

    @property
    def commanded_torque_nm(self) -> tuple[float, float]:
        """The torque set-points last applied [N·m] (before the plant's own clamp)."""
        return self._cmd_nm

    @property
    def setpoints_m(self) -> tuple[float, ...]:
        """Where the actuators are heading [m] (their positions when holding)."""
        return tuple(self._setpoints_m)

    @property
    def motor_torque_nm(self) -> tuple[float, float]:
        """Torque the drives produce now [N·m] (0 with the bridges off)."""
        return self._torque_nm if self.bridges_on else (0.0, 0.0)
