"""The one small interface between the engine and any rig: read sensors, write actuators.

A driver knows hardware and nothing else. The engine's loop calls ``read`` once per tick
with the time it is about to act on, then ``write`` once with the command; ``safe_stop``
may be called at any time, from the loop, and must put the motors at zero torque at once.
Values crossing this boundary are small immutable ``NamedTuple`` records: they are built
on every tick of a 1 kHz loop, where a frozen dataclass costs several times as much.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable


class RigSensors(NamedTuple):
    """One reading of the rig [counts are raw; the engine converts with its rig params]."""

    t_s: float
    """Time of the reading [s] on the loop's clock."""
    encoder_left_counts: int
    encoder_right_counts: int
    motor_left_torque_nm: float
    """Torque the left motor reports it is producing [N·m] (drive current × k_t)."""
    motor_right_torque_nm: float
    estop_pressed: bool
    fault: str
    """Empty when healthy, otherwise the driver's reason code (``link_lost`` …)."""


class RigCommand(NamedTuple):
    """Motor torque set-points [N·m], positive drives the wheel forward."""

    motor_left_torque_nm: float
    motor_right_torque_nm: float


ZERO_COMMAND = RigCommand(0.0, 0.0)


@runtime_checkable
class RigDriver(Protocol):
    """What every rig backend (``sim``, ``serial`` …) provides."""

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
