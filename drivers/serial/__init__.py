"""The I/O board on a serial link: wire protocol, host driver, and a software board.

Re-exports :class:`SerialRigDriver` (the ``serial`` backend), its errors, and
:class:`BoardEmulator` (the board on a pseudo-terminal, for tests and ``wheelsim emulator``).
The protocol is pure code in :mod:`drivers.serial.protocol`.
"""

from drivers.serial.driver import SerialLinkError, SerialProtocolError, SerialRigDriver
from drivers.serial.emulator import FAULTS, BoardEmulator

__all__ = ["FAULTS", "BoardEmulator", "SerialLinkError", "SerialProtocolError", "SerialRigDriver"]
