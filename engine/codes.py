"""The engine's wire vocabulary, defined once: telemetry fields, state, fault and command codes.

The live loop writes these, the shared block carries them, and the app (recorder, CSV
export, reports, the API) reads them: everything imports them from here, not from the loop
module. Changing a list's order changes the meaning of recorded numbers; append only (and
bump :data:`engine.live.channel.LAYOUT_VERSION` when the shared block's layout changes).
"""

from __future__ import annotations

from engine.safety_limits import FaultCode

TELEMETRY_FIELDS: tuple[str, ...] = (
    "t_s",
    "x_m",
    "y_m",
    "heading_rad",
    "pitch_rad",
    "roll_rad",
    "speed_left_mps",
    "speed_right_mps",
    "target_left_mps",
    "target_right_mps",
    "motor_left_nm",
    "motor_right_nm",
    "force_left_n",
    "force_right_n",
    "hand_left_nm",
    "hand_right_nm",
    "state",
    "fault",
    "platform_pitch_rad",
    "platform_roll_rad",
    "lateness_us",
    "exec_us",
)
"""One telemetry record per tick, in this order (units in the names)."""
N_FIELDS = len(TELEMETRY_FIELDS)

STATE_CODES: dict[str, int] = {
    name: i
    for i, name in enumerate(
        ("idle", "homing", "ready", "running", "paused", "finished", "fault", "estop")
    )
}
"""The supervisor's state as the ``state`` field carries it."""
FAULT_CODES: dict[str, int] = {code.value: i + 1 for i, code in enumerate(FaultCode)}
"""Telemetry carries the fault as a number: 0 none, else 1 + its index in FaultCode."""

COMMANDS: tuple[str, ...] = (
    "arm",
    "start",
    "pause",
    "resume",
    "stop",
    "estop",
    "clear_fault",
    "reset",
    "load",
    "shutdown",
    "hand",
    "test_stall",
)
"""The commands the app sends the engine; on the wire each is 1 + its index."""
COMMAND_CODES = {name: i + 1 for i, name in enumerate(COMMANDS)}

HAND_COMMAND_MAX_S = 0.5
"""A keyboard push holds for at most this long: a lost key-up cannot keep a motor going."""
HAND_COMMAND_MAX_NM = 60.0
"""The largest keyboard push the engine accepts [N·m]."""
