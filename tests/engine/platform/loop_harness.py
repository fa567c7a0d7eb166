"""The live loop's tick in-process, on a synthetic clock: the platform as the loop runs it.

:class:`LoopHarness` builds a :class:`~engine.live.loop.LiveLoop` on a sim rig and a real
shared-memory channel, and calls its ``_tick`` back to back (no sleeping; the tick clock
advances by one period each call), beating the app heartbeat. Homing is stepped as the
loop steps it: the roller sweep tick by tick on the simulated clock, the design on the
loop's worker thread (the harness ticks on, holding the rig, until it is swapped in), then
the platform onto its zero sensors.
"""

from __future__ import annotations

import time

import pytest

from app.engine_host import SessionSpec, build_session
from app.simulation import sim_rig_config
from drivers.sim import SimActuatorConfig, SimRigDriver
from engine.codes import TELEMETRY_FIELDS
from engine.live.channel import Channel
from engine.live.loop import LiveLoop, make_supervisor
from engine.platform import PlatformConfig, PlatformController

RATE_HZ = 1000.0


class LoopHarness:
    def __init__(
        self,
        monkeypatch: pytest.MonkeyPatch,
        scenario: str = "ramp_1in12",
        rider: str | None = "steady",
        actuators: SimActuatorConfig | None = None,
        seed: int = 0,
        platform: PlatformConfig | None = None,
    ) -> None:
        self.channel = Channel.create(1 << 16)
        self.session = build_session(
            SessionSpec(scenario=scenario, rider=rider, seed=seed), RATE_HZ
        )
        config = sim_rig_config(self.session.params, seed)
        if actuators is not None:
            config = config.replace(actuators=actuators)
        self.driver = SimRigDriver(config)
        n = len(self.driver.read(0.0).actuator_positions_m)
        self.sup = make_supervisor(self.session.params, 1.0 / RATE_HZ, n, platform)
        controller = PlatformController(platform, 1.0 / RATE_HZ) if platform else None
        self.loop = LiveLoop(
            self.driver, self.session, self.sup, self.channel, RATE_HZ, platform=controller
        )
        self.loop._t0_ns = time.monotonic_ns()
        self.rows: list[tuple[float, ...]] = []
        self.ticks = 0
        self.channel.beat()

    def close(self) -> None:
        self.loop.worker.close()
        self.channel.close()

    def command(self, name: str, authorised: bool = False) -> None:
        self.channel.send_command(name, authorised=authorised)

    def tick(self, n: int = 1) -> None:
        loop = self.loop
        for _ in range(n):
            self.ticks += 1
            loop._phys_t_s += loop.dt_s
            now = time.monotonic_ns()
            loop._deadline_ns = now
            loop._tick(loop._phys_t_s, now)
            if self.ticks % 20 == 0:
                self.channel.beat()
                self.rows.extend(self.channel.drain_telemetry())

    def until(self, state: str, max_ticks: int = 60_000) -> int:
        for k in range(max_ticks):
            if self.sup.state == state:
                return k
            self.tick()
        raise AssertionError(f"not {state} after {max_ticks} ticks: {list(self.sup.events)[-4:]}")

    def column(self, name: str) -> list[float]:
        self.rows.extend(self.channel.drain_telemetry())
        i = 1 + TELEMETRY_FIELDS.index(name)  # rows carry seq first
        return [r[i] for r in self.rows]

    def events(self, kind: str) -> list[str]:
        return [d for _, k, d in self.sup.events if k == kind]
