"""Every backend passes the driver contract: ``sim`` on a virtual clock, ``serial`` in real
time over a pseudo-terminal against the board emulator."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import pytest

from drivers import open_driver
from drivers.base import RigDriver
from drivers.serial import BoardEmulator
from drivers.serial.emulator import LISTEN_TCP
from drivers.sim import SimRigDriver
from tests.drivers.contract import CHECKS, ContractBackend


class SimBackend:
    tick_s = 0.001

    def __init__(self) -> None:
        self._t_s = 0.0
        self.driver: SimRigDriver | None = None

    def open(self) -> RigDriver:
        self.driver = open_driver("sim", seed=1)  # type: ignore[assignment]
        assert self.driver is not None
        self.driver.read(self._t_s)
        return self.driver

    def now_s(self) -> float:
        return self._t_s

    def wait_tick(self) -> None:
        self._t_s += self.tick_s

    def set_estop(self, pressed: bool) -> None:
        assert self.driver is not None
        self.driver.estop_pressed = pressed

    def true_motor_torque_nm(self) -> tuple[float, float]:
        assert self.driver is not None
        return self.driver.motor_torque_nm


class SerialBackend:
    tick_s = 0.001

    def __init__(self, emulator: BoardEmulator) -> None:
        self.emulator = emulator

    def open(self) -> RigDriver:
        # The contract is about behaviour, not deadlines (test_emulator.py checks those):
        # generous timeouts keep a loaded CI machine from turning it into a timing test.
        return open_driver("serial", url=self.emulator.path, link_timeout_s=0.5)

    def now_s(self) -> float:
        return time.monotonic()

    def wait_tick(self) -> None:
        """One loop period, and at least one new board sample: a tick is a STATE, so a
        machine loaded by other work stretches time but does not break the contract."""
        sent = self.emulator.counts["states_sent"]
        time.sleep(self.tick_s)
        deadline = time.monotonic() + 0.1
        while self.emulator.counts["states_sent"] == sent and time.monotonic() < deadline:
            time.sleep(0.0002)

    def set_estop(self, pressed: bool) -> None:
        self.emulator.set_estop(pressed)

    def true_motor_torque_nm(self) -> tuple[float, float]:
        return self.emulator.motor_torque_nm


@pytest.fixture(params=["sim", "serial", "serial-tcp"])
def backend(request: pytest.FixtureRequest) -> Iterator[ContractBackend]:
    threads_before = set(threading.enumerate())
    if request.param == "sim":
        yield SimBackend()
    else:  # the board on a pty, and listening on loopback TCP (socket://)
        url = LISTEN_TCP if request.param == "serial-tcp" else None
        with BoardEmulator(url, seed=1, watchdog_s=0.5) as emu:
            yield SerialBackend(emu)
    assert set(threading.enumerate()) <= threads_before, "a backend left a thread running"


@pytest.mark.parametrize("check", sorted(CHECKS))
def test_driver_contract(backend: ContractBackend, check: str) -> None:
    CHECKS[check](backend)
