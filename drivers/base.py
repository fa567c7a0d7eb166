"""The one small interface between the engine and any rig: read sensors, write actuators.

A driver knows hardware and nothing else. The engine's loop calls ``read`` once per tick
with the time it is about to act on, then ``write`` once with the command; ``safe_stop``
may be called at any time, from the loop, and must put the motors at zero torque at once.
Values crossing this boundary are small immutable ``NamedTuple`` records: they are built
on every tick of a 1 kHz loop, where a frozen dataclass costs several times as much.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol, runtime_checkable


class RigSensors(NamedTuple):
    """One reading of the rig [counts are raw; the engine converts with its rig params].

    The platform fields are empty/zero on a rig without a platform. Build records with all
    fields (``_new_record`` below skips the NamedTuple's slow ``__new__`` in hot paths).
    """

    t_s: float
    """Time of the reading [s] on the loop's clock."""
    encoder_left_counts: int
    encoder_right_counts: int
    motor_left_torque_nm: float
    """Torque the left motor reports it is producing [N·m] (drive current × k_t)."""
    motor_right_torque_nm: float
    estop_pressed: bool
    """The hardware e-stop input (mushroom button or board interlock)."""
    fault: str
    """Empty when healthy, otherwise the driver's reason code (``link_lost`` …)."""
    actuator_positions_m: tuple[float, ...]
    """Platform actuator extensions from their zero [m], one per actuator."""
    limit_flags: int
    """Bit 2i: actuator i at its lower limit switch; bit 2i+1: at its upper one."""
    zero_flags: int
    """Bit i: actuator i's zero (homing) sensor is covered."""
    seq: int
    """The source's sample counter: a reading with an unchanged seq is stale."""


class RigCommand(NamedTuple):
    """Motor torque set-points [N·m] (positive drives the wheel forward) and platform
    actuator extension set-points [m] (empty: hold where they are)."""

    motor_left_torque_nm: float
    motor_right_torque_nm: float
    actuator_setpoints_m: tuple[float, ...] = ()


def _new_record(cls: type[Any], values: tuple[Any, ...]) -> Any:
    """Build a NamedTuple without its Python-level ``__new__`` (0.13 µs instead of 0.7)."""
    return tuple.__new__(cls, values)


def motor_command(
    left_nm: float, right_nm: float, actuators_m: tuple[float, ...] = ()
) -> RigCommand:
    """A :class:`RigCommand`, fast enough to build on every tick."""
    cmd: RigCommand = tuple.__new__(RigCommand, (left_nm, right_nm, actuators_m))
    return cmd


ZERO_COMMAND = RigCommand(0.0, 0.0, ())


@runtime_checkable
class RigDriver(Protocol):
    """What every rig backend (``sim``, ``serial`` …) provides.

    A backend may set ``simulated_time = True`` (the sim rig): its plant advances only by
    the times ``read`` is given, so a loop may run it on a clock of ticks run. Any other
    rig runs on its own clock (a board's rollers keep turning while the host stalls): the
    loop's tick time must then be real time, skipped slots included.
    """

    name: str

    def read(self, t_s: float) -> RigSensors:
        """Sensors at time ``t_s`` [s]; real-time safe (no allocation beyond the record)."""
        ...

    def write(self, command: RigCommand) -> None:
        """Send motor set-points; the driver clamps to its own torque limit as well."""
        ...

    def safe_stop(self) -> None:
        """Zero motor torque immediately; idempotent; never raises."""
        ...

    def close(self) -> None:
        """Release the hardware; the motors are left at zero torque."""
        ...


@runtime_checkable
class HandTorqueInput(Protocol):
    """A simulated rig's human: hand-rim torques applied to the wheels [N·m]."""

    def apply_hand_torque_nm(self, left_nm: float, right_nm: float) -> None: ...
