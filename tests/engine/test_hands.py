"""Keyboard pushes on the sim rig act only while a session runs (issue 14, item 1: a held
key kept pushing the bare rollers after a fault, to 55 m/s)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from tests.engine.platform.loop_harness import LoopHarness


@pytest.fixture
def harness(monkeypatch: pytest.MonkeyPatch) -> Iterator[LoopHarness]:
    h = LoopHarness(monkeypatch, rider=None)
    yield h
    h.close()


def _push(h: LoopHarness, nm: float) -> tuple[bool, str]:
    seq = h.channel.send_command("hand", (nm, nm, 0.5))
    h.tick()
    reply = next(r for r in h.channel.replies() if r.seq == seq)
    return reply.accepted, reply.reason


def test_a_push_is_refused_outside_running_and_stops_at_a_fault(harness: LoopHarness) -> None:
    h = harness
    accepted, reason = _push(h, 5.0)
    assert not accepted and "only while a session runs (state is idle)" in reason
    h.command("arm")
    h.until("ready")
    h.command("start")
    h.until("running")
    accepted, _ = _push(h, 5.0)
    assert accepted
    h.tick(50)
    hands = h.column("hand_left_nm")
    assert hands[-1] == pytest.approx(5.0)  # the push acts while running
    h.command("estop")
    h.tick(3)
    assert h.sup.state == "estop"
    h.tick(100)
    states = h.column("state")
    hands = h.column("hand_left_nm")
    # From the first tick in e-stop on, no hand torque (the key is still held: 0.5 s).
    first = next(i for i, s in enumerate(states) if s == 7.0)
    assert all(v == 0.0 for v in hands[first:])
    accepted, reason = _push(h, 5.0)
    assert not accepted and "state is estop" in reason
