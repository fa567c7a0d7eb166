"""The platform inside the live loop's tick: homing, re-zeroing, set-points, the measured
attitude in the telemetry and the supervisor's tilt checks, faults during homing, and the
warning for a scenario steeper than the platform (docs/platform.md).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path

import pytest

from drivers.sim import SimActuatorConfig
from engine.live.loop import make_supervisor
from engine.params import SimParams
from engine.platform import CueingParams, PlatformConfig, TrackerParams
from tests.engine.platform.loop_harness import LoopHarness

D = math.radians


@pytest.fixture
def harness(monkeypatch: pytest.MonkeyPatch) -> Iterator[LoopHarness]:
    h = LoopHarness(monkeypatch)
    yield h
    h.close()


def test_make_supervisor_takes_the_level_and_the_lever_from_the_kinematics() -> None:
    sup = make_supervisor(SimParams(), 0.001, 2)
    assert sup.level_setpoints_m == pytest.approx((0.076, 0.076), abs=1e-12)
    assert sup.limits.actuator_lever_m == pytest.approx(0.2, rel=1e-9)
    assert sup.limits.level_rate_mps == pytest.approx(D(1.0) * 0.2, rel=1e-9)  # 3.49 mm/s
    assert sup.limits.tilt_limit_rad == pytest.approx(PlatformConfig().tilt_limit_rad)
    assert make_supervisor(SimParams(), 0.001, 0).level_setpoints_m == ()
    three = make_supervisor(SimParams(), 0.001, 3)
    assert len(three.level_setpoints_m) == 3


def test_arm_homes_and_re_zeroes_then_running_drives_and_measures_the_deck(
    harness: LoopHarness,
) -> None:
    h = harness
    truth = list(h.driver.actuators.offset_m)
    h.command("arm")
    h.until("ready")
    assert not h.events("fault"), h.events("fault")
    assert "homing → ready (homed)" in h.events("transition")
    platform = h.loop.platform
    assert platform is not None
    assert platform.offsets_m == pytest.approx(truth, abs=2e-5)
    h.command("start")
    h.until("running")
    h.tick(12_000)  # 12 s: up the 1:12 ramp (4.76°)
    assert h.sup.state == "running", h.events("fault")
    pitch = h.column("platform_pitch_rad")
    roll = h.column("platform_roll_rad")
    assert max(pitch) > D(4.0)
    assert max(abs(r) for r in roll) < D(1.0)
    # What the telemetry shows is the forward kinematics of the re-zeroed encoders, and it
    # agrees with the sim rig's true actuator extensions.
    true_pitch, true_roll, _ = platform.kinematics.forward(tuple(h.driver.actuators.true_m))  # type: ignore[union-attr]
    assert pitch[-1] == pytest.approx(true_pitch, abs=D(0.01))
    assert roll[-1] == pytest.approx(true_roll, abs=D(0.01))
    # It tracks the cueing's target closely.
    assert pitch[-1] == pytest.approx(platform.cueing.pitch_rad, abs=D(0.05))


def test_the_supervisor_sees_the_measured_tilt(harness: LoopHarness) -> None:
    h = harness
    h.command("arm")
    h.until("ready")
    h.command("start")
    h.until("running")
    h.tick(500)
    # A mechanical failure: both rear actuators sink to 30 mm (13° nose up).
    h.driver.actuators.true_m[:] = [0.030, 0.030]
    h.tick(2)
    assert h.sup.state == "fault"
    assert h.sup.fault is not None and h.sup.fault.code == "tilt_limit"
    assert "pitch 13." in h.sup.fault.detail


def test_a_dead_zero_sensor_latches_homing_failed(monkeypatch: pytest.MonkeyPatch) -> None:
    h = LoopHarness(monkeypatch)
    try:
        h.driver.actuators.dead_zero_sensors = 0b01
        h.command("arm")
        h.until("fault")
        assert h.sup.fault is not None and h.sup.fault.code == "homing_failed"
        assert "before every zero sensor was found" in h.sup.fault.detail
        assert h.loop.platform is not None and h.loop.platform.offsets_m == (0.0, 0.0)
        # The app sees the fault's detail in words, not only its code, once published.
        assert h.channel.fault_text() == (0, "")
        h.loop._publish_status(h.ticks, h.loop._phys_t_s)
        number, text = h.channel.fault_text()
        assert number == 1 and text == f"homing_failed: {h.sup.fault.detail}"
        held = list(h.driver.actuators.true_m)
        h.tick(2000)  # held, never levelled (the encoders were not re-zeroed); a drive
        # told to hold where it reads settles short by its droop (≤ 0.2 mm)
        assert h.driver.actuators.true_m == pytest.approx(held, abs=2.5e-4)
    finally:
        h.close()


def test_a_limit_switch_during_homing_latches_limit_switch_at_once(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    start = SimActuatorConfig(initial_positions_m=(0.100, 0.100))
    h = LoopHarness(monkeypatch, actuators=start)
    try:
        h.command("arm")
        h.until("homing")
        h.tick(1500)  # on its way down
        assert h.sup.state == "homing"
        h.driver.actuators.forced_limit_flags = 0b01
        h.tick(1)
        assert h.sup.state == "fault"
        assert h.sup.fault is not None and h.sup.fault.code == "limit_switch"
        held = list(h.driver.actuators.true_m)
        h.tick(500)
        assert h.driver.actuators.true_m == pytest.approx(held, abs=1e-4)
    finally:
        h.close()


def test_an_estop_during_homing_stops_it_and_keeps_the_old_zero(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    start = SimActuatorConfig(initial_positions_m=(0.100, 0.100))
    h = LoopHarness(monkeypatch, actuators=start)
    try:
        h.command("arm")
        h.until("homing")
        h.tick(1000)
        h.command("estop")
        h.tick(1)
        assert h.sup.state == "estop"
        held = list(h.driver.actuators.true_m)
        h.tick(1000)
        assert h.driver.actuators.true_m == pytest.approx(held, abs=2e-4)  # within the lag
        assert h.loop.platform is not None and h.loop.platform.offsets_m == (0.0, 0.0)
    finally:
        h.close()


def test_a_steeper_file_scenario_is_clipped_with_one_warning(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    # A 20 % cross-slope (11.3°, left side up) under a straight route east: a grid, since
    # track segments stop at 15 % (and the clinic refuses anything beyond 16.7 %). No rider
    # holds a chair there for long: it turns and rolls downhill until the speed limit
    # stops the session. Until then the deck never goes beyond the cueing's 9.5°.
    doc = {
        "format_version": 1,
        "title": "Too steep",
        "default_rider": "descent_braking",
        "terrain": {
            "kind": "grid",
            "origin_m": [-3.0, -30.0],
            "spacing_m": 1.0,
            "heights_m": [[0.2 * (j - 30) for j in range(61)] for _ in range(25)],
        },
        "route": [[0.0, 0.0], [18.0, 0.0]],
    }
    path = tmp_path / "steep.json"
    path.write_text(json.dumps(doc))
    h = LoopHarness(monkeypatch, scenario=str(path), rider="descent_braking")
    try:
        h.command("arm")
        h.until("ready")
        h.command("start")
        h.until("running")
        for _ in range(15):
            if h.sup.state != "running":
                break
            h.tick(1000)
        warnings = h.events("warning")
        assert len(warnings) == 1, warnings
        assert "roll 11.3°" in warnings[0] and "clipped to ±9.5°" in warnings[0]
        running = [
            max(abs(p), abs(r))
            for p, r, s in zip(
                h.column("platform_pitch_rad"),
                h.column("platform_roll_rad"),
                h.column("state"),
                strict=True,
            )
            if s == 3.0
        ]
        assert len(running) > 2000 and max(running) < D(9.5) + D(0.01)
    finally:
        h.close()


def test_the_clip_holds_the_deck_at_the_cueing_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    # The same limiter, made to bite on the 1:12 ramp (4.76°) by a 3° cueing limit.
    cfg = PlatformConfig(
        cueing=CueingParams(tilt_limit_rad=D(3.0), tc_max_rad=D(1.0)),
        tracker=TrackerParams(command_limit_rad=D(3.3)),
    )
    h = LoopHarness(monkeypatch, scenario="ramp_1in12", rider="descent_braking", platform=cfg)
    try:
        h.command("arm")
        h.until("ready")
        h.command("start")
        h.until("running")
        h.tick(20_000)
        assert h.sup.state == "running", h.events("fault")
        warnings = h.events("warning")
        assert len(warnings) == 1 and "clipped to ±3°" in warnings[0], warnings
        pitch = h.column("platform_pitch_rad")
        assert max(abs(p) for p in pitch) == pytest.approx(D(3.0), abs=D(0.02))
        assert max(abs(p) for p in pitch) < D(3.0) + D(0.01)
    finally:
        h.close()
