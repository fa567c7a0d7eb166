"""Homing as phases of the one live loop, on the sim rig (docs/safety.md, "Homing").

Each tick is stepped by hand (:class:`LoopHarness`); the design job runs on the loop's real
worker thread meanwhile. What is asserted: one supervised COMMAND per tick in every phase
(no gap while the design is built), zero torque and held actuators while it is, the
design swapped in at a tick boundary, and the per-tick checks firing during the sweep.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest

from drivers.base import RigCommand, RigSensors
from engine.live.loop import HomingPhase
from tests.engine.platform.loop_harness import LoopHarness


class _Rig:
    """The harness's sim rig behind the loop, with ``read`` and ``write`` replaceable (the
    compiled sim rig's own methods cannot be patched); writes are logged with their tick."""

    def __init__(self, h: LoopHarness) -> None:
        self._inner = h.driver
        self._h = h
        self.writes: list[tuple[int, str, RigCommand]] = []
        self.spoil: Callable[[RigSensors], RigSensors] | None = None
        h.loop.driver = self  # type: ignore[assignment]

    def read(self, t_s: float) -> RigSensors:
        s = self._inner.read(t_s)
        return s if self.spoil is None else self.spoil(s)

    def write(self, command: RigCommand) -> None:
        self.writes.append((self._h.ticks, self._h.loop.homing_phase.value, command))
        self._inner.write(command)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


@pytest.fixture
def harness(monkeypatch: pytest.MonkeyPatch) -> Iterator[LoopHarness]:
    h = LoopHarness(monkeypatch)
    yield h
    h.close()


def test_every_homing_tick_writes_one_supervised_command(harness: LoopHarness) -> None:
    h = harness
    log = _Rig(h)
    h.command("arm")
    first = h.ticks + 1
    h.until("ready")
    last = h.ticks
    ticks = [t for t, _, _ in log.writes if first <= t <= last]
    # One write per tick, from the arm to ready: no gap at all, the design's included.
    assert ticks == list(range(first, last + 1))
    phases = [p for t, p, _ in log.writes if first <= t <= last]
    assert {"sweep", "design", "platform"} <= set(phases)
    # The phases come in order, each once.
    order = [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p]
    assert order[:3] == ["sweep", "design", "platform"], order
    # While the design is built the rollers get zero torque and the actuators are held
    # (no set-points proposed: the supervisor passes the actuators' own positions or none).
    design = [c for _, p, c in log.writes if p == "design"]
    assert design and all(c[0] == 0.0 and c[1] == 0.0 for c in design)
    # The sweep drove the rollers, inside the soft torque limit.
    sweep = [c for _, p, c in log.writes if p == "sweep"]
    soft = h.sup.limits.torque_soft_limit_nm
    assert max(abs(c[0]) for c in sweep) > 0.1
    assert max(max(abs(c[0]), abs(c[1])) for c in sweep) <= soft
    assert h.loop.job_wall_s["design"] > 0.0
    assert h.loop.session.renderer is not None
    assert h.loop.homing_phase is HomingPhase.NONE


def test_the_design_is_swapped_in_at_a_tick_boundary(harness: LoopHarness) -> None:
    h = harness
    h.command("arm")
    while h.loop.homing_phase is not HomingPhase.DESIGN:
        h.tick()
    before = h.loop.session.renderer
    design_ticks = 0
    while h.loop.homing_phase is HomingPhase.DESIGN:
        assert h.loop.session.renderer is before  # untouched until the loop adopts it
        h.tick()
        design_ticks += 1
    assert h.loop.session.renderer is not before
    assert h.loop.homing_phase is HomingPhase.PLATFORM
    assert design_ticks >= 1


def _into_sweep(h: LoopHarness, ticks: int) -> None:
    h.command("arm")
    h.tick(ticks)
    assert h.loop.homing_phase is HomingPhase.SWEEP and h.sup.state == "homing"


def test_an_encoder_jump_during_the_sweep_faults_and_zeroes_the_motors(
    harness: LoopHarness,
) -> None:
    h = harness
    log = _Rig(h)
    _into_sweep(h, 500)
    glitch_tick = h.ticks + 1
    # A count glitch of 20 000 counts (0.17 m in 1 ms), from this reading on.
    log.spoil = lambda s: s._replace(encoder_left_counts=s.encoder_left_counts + 20_000)
    h.tick(2)
    assert h.sup.state == "fault"
    assert h.sup.fault is not None and h.sup.fault.code == "encoder_jump"
    assert h.loop.homing_phase is HomingPhase.NONE  # the sweep is abandoned
    # Zero torque from the glitch's own tick on (the sweep had the rollers driven).
    assert any(c[0] != 0.0 for t, _, c in log.writes if t < glitch_tick)
    after = [c for t, _, c in log.writes if t >= glitch_tick]
    assert len(after) == 2 and all(c[0] == 0.0 and c[1] == 0.0 for c in after)


def test_a_torque_beyond_the_hard_limit_during_the_sweep_faults(harness: LoopHarness) -> None:
    h = harness
    rig = _Rig(h)
    _into_sweep(h, 300)
    hard = h.sup.limits.torque_hard_limit_nm
    # The drive reports more torque than it was told (and than the hard limit).
    rig.spoil = lambda s: s._replace(motor_left_torque_nm=hard * 1.5)
    h.tick(1)
    assert h.sup.fault is not None and h.sup.fault.code == "torque_limit"
    assert h.loop.homing_phase is HomingPhase.NONE


def test_a_lost_driver_during_the_sweep_faults_within_five_ticks(harness: LoopHarness) -> None:
    h = harness
    rig = _Rig(h)
    _into_sweep(h, 300)
    frozen = rig.read(h.loop._phys_t_s)
    rig.spoil = lambda s: frozen  # the same reading again and again: seq never moves
    ticks = 0
    while h.sup.state != "fault" and ticks < 20:
        h.tick()
        ticks += 1
    assert h.sup.fault is not None and h.sup.fault.code == "driver_heartbeat_lost"
    # heartbeat_ticks (5) repeats of the reading; the first of them is a new seq once.
    assert ticks == 6


def test_a_rig_on_its_own_clock_dates_a_tick_when_it_runs(harness: LoopHarness) -> None:
    """A late tick on a board's rig is dated when it woke, not by its slot; the sim rig
    (simulated time) advances one period per tick whenever it wakes."""
    loop = harness.loop
    loop._t0_ns = 0
    loop._phys_t_s = 0.001
    late_wake_ns = 7_300_000  # the 2nd slot's tick, woken 5.3 ms late
    assert loop._simulated_time
    assert loop._tick_time_s(late_wake_ns) == pytest.approx(0.002)
    loop._simulated_time = False
    assert loop._tick_time_s(late_wake_ns) == pytest.approx(0.0073)


def test_a_late_tick_on_a_board_dates_its_sample_on_the_slot_grid(harness: LoopHarness) -> None:
    """The renderer steps one period per tick, so its estimate stands on the slot grid:
    a sample's age is measured from the slot, not from a late wake-up."""
    loop = harness.loop
    loop._t0_ns, loop._deadline_ns = 0, 7_000_000  # the 7th slot, woken 0.55 ms late
    assert loop._sample_age_s(0.00755, 7_550_000, 0.0073) == pytest.approx(0.00025)  # sim
    loop._simulated_time = False
    assert loop._sample_age_s(0.00755, 7_550_000, 0.0073) == pytest.approx(-0.0003)
    assert loop._sample_age_s(0.00699, 6_990_000, 0.0068) == pytest.approx(0.00019)  # early


def test_the_observer_holds_a_steady_speed_through_a_late_tick() -> None:
    """Why: a rim at a steady 2 m/s, sampled on a board's clock; one tick wakes 0.55 ms late.
    Its age taken from the wake-up reads the lateness as motion — the speed estimate dips by
    tens of mm/s, the force estimate swings by tens of N (the instability seen with one
    core kept busy); taken from the slot, the estimate does not move."""
    from engine.control_design import design_force_observer
    from engine.observer import RimForceObserver, RimModel

    dt, v = 0.001, 2.0
    model = RimModel(mass_kg=50.0, coulomb_n=0.0, viscous_nspm=0.0)
    swings = {}
    for dating in ("wake", "slot"):
        obs = RimForceObserver(model, design_force_observer(50.0, dt, 20.0), dt)
        obs.reset(0.0, v)
        worst_v = worst_f = 0.0
        for k in range(1, 200):
            late_s = 0.00055 if k == 100 else 0.0
            sample_t = k * dt + late_s - 0.0003  # the board sampled 0.3 ms before the read
            wake_t = k * dt + late_s
            age = wake_t - sample_t if dating == "wake" else k * dt - sample_t
            obs.update(v * sample_t, 0.0, age)
            if k > 50:
                worst_v = max(worst_v, abs(obs.speed_mps - v))
                worst_f = max(worst_f, abs(obs.hand_force_n))
        swings[dating] = (worst_v, worst_f)
    assert swings["slot"][0] < 1e-6 and swings["slot"][1] < 1e-3
    assert swings["wake"][0] > 0.01 and swings["wake"][1] > 5.0  # what the busy core met


class _CountingRenderer:
    """Delegates to the session's renderer and logs each update's sample seq and age."""

    def __init__(self, inner: Any) -> None:
        self._inner = inner
        self.calls: list[tuple[int, float]] = []

    def update(self, sensors: RigSensors, age_s: float) -> RigCommand:
        self.calls.append((int(sensors.seq), age_s))
        result: RigCommand = self._inner.update(sensors, age_s)
        return result

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


def test_skipped_slots_on_a_board_are_stepped_over_by_the_model(harness: LoopHarness) -> None:
    """A tick that overran whole periods made the loop skip slots; the renderer, one period
    per tick, fell behind the board's rollers by them. Each skipped slot is now one update
    with the last sample again (the model alone), then this tick's sample."""
    harness.command("arm")
    harness.until("ready")
    harness.command("start")
    harness.until("running")
    harness.tick(5)
    loop = harness.loop
    counting = _CountingRenderer(loop.session.renderer)
    loop.session.renderer = counting
    loop._simulated_time = False  # as on the serial rig
    harness.tick()
    before = counting.calls[-1][0]
    loop._skipped_slots = 4
    harness.tick()
    loop._skipped_slots = 0
    assert [seq for seq, _ in counting.calls[-5:-1]] == [before] * 4  # predicted only
    assert counting.calls[-1][0] != before  # then the fresh sample
    assert all(age == 0.0 for _, age in counting.calls[-5:-1])
    harness.tick()
    assert len(counting.calls) == 1 + 5 + 1  # no catch-up without a skip
    assert harness.sup.state == "running"
