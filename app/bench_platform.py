"""``wheelsim bench platform``: the motion platform on every built-in scenario, and on one
deliberately too steep, each driven by its virtual rider on the sim rig.

Each row is assembled the way ``wheelsim simulate`` assembles a run (:mod:`app.simulation`):
the sim rig calibrated, then a fresh rig with the same seed — whose actuators power up
near level with encoder offsets of up to ± 3 mm — homed onto its zero sensors (the engine
re-zeroes its encoders), then the headless rendered loop with the rider, the platform
driven as the live loop drives it (:func:`engine.headless.run_rendered`). From the ticks:

- ``pitch_rms_error_deg``, ``roll_rms_error_deg``: the deck's measured attitude (forward
  kinematics of the re-zeroed encoders) against the cueing's targets;
- ``max_tilt_deg``: the largest measured |pitch| or |roll|; ``max_terrain_deg`` the
  largest terrain tilt under the chair (before cueing);
- ``max_tilt_rate_deg_s``: the largest mean tilt rate over any 50 ms window (the safety
  layer checks consecutive windows; every window is checked here);
- ``limit_violations``: ticks beyond the platform's limits — tilt beyond ±10°, a 50 ms
  tilt rate beyond 3°/s, an actuator on a limit switch or outside its stroke;
- ``clipped_ticks``, ``warnings``: ticks whose target the cueing clipped at ±9.5°, and the
  session's warning (one at most).

The over-limit row is a 25 % ramp (14°) built here as a document through
:func:`engine.scenario.parse_scenario` — the clinic refuses it at upload; the engine clips.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.cli.errors import UsageError
from app.cli.output import print_json, print_table, progress_bar
from app.simulation import sim_rig_config, start_state
from drivers.sim import SimRigDriver
from engine.calibration import run_calibration
from engine.haptics import HapticRenderer
from engine.headless import Recording, run_rendered
from engine.params import SimParams, with_overrides
from engine.platform import (
    HomingOutcome,
    PlatformConfig,
    PlatformController,
    TrackerParams,
    home_platform,
)
from engine.rider import VirtualRider
from engine.rider_profile import load_rider
from engine.scenario import Scenario, builtin_scenario_names, load_scenario, parse_scenario

Array = NDArray[np.float64]
RATE_WINDOW_S = 0.05
TARGET_RMS_DEG = 0.2
OVER_LIMIT_NAME = "over_limit_ramp_25pct"
OVER_LIMIT_DOC: dict[str, Any] = {
    "format_version": 1,
    "title": "Too steep: a 25 % ramp",
    "description": "2 m flat, then 12 m up at 25 % (14°): beyond the platform's ±9.5°.",
    "default_rider": "sprint",
    "terrain": {
        "kind": "track",
        "width_m": 3.0,
        "segments": [{"length_m": 2.0}, {"length_m": 12.0, "grade_pct": 25.0}, {"length_m": 5.0}],
    },
}
"""The rider that climbs best (``sprint``) gets 2 m up it, then rolls back."""


@dataclass
class PlatformRow:
    scenario: str
    rider: str
    tracker: str
    pitch_rms_error_deg: float
    roll_rms_error_deg: float
    max_tilt_deg: float
    max_tilt_rate_deg_s: float
    limit_violations: int
    max_terrain_deg: float
    clipped_ticks: int
    warnings: int
    homing_s: float
    rezero_error_mm: float
    """Largest |engine frame − truth| of an actuator after homing [mm]."""
    violations: dict[str, int] = field(default_factory=dict)
    warning: str = ""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def evaluate(rec: Recording, config: PlatformConfig, dt_s: float) -> dict[str, Any]:
    """The row's figures from a recording with the platform columns (see the module)."""
    pitch, roll = rec["platform_pitch_rad"], rec["platform_roll_rad"]
    e_p = pitch - rec["platform_target_pitch_rad"]
    e_r = roll - rec["platform_target_roll_rad"]
    tilt = np.maximum(np.abs(pitch), np.abs(roll))
    terrain = np.maximum(
        np.abs(rec["platform_terrain_pitch_rad"]), np.abs(rec["platform_terrain_roll_rad"])
    )
    w = max(1, round(RATE_WINDOW_S / dt_s))
    rate = np.zeros_like(pitch)
    if len(pitch) > w:
        span = w * dt_s
        rate[w:] = np.maximum(np.abs(pitch[w:] - pitch[:-w]), np.abs(roll[w:] - roll[:-w])) / span
    act = config.actuator
    lo, hi = rec["platform_min_extension_m"], rec["platform_max_extension_m"]
    bad = {
        "tilt_beyond_limit": int(np.count_nonzero(tilt > config.tilt_limit_rad)),
        "tilt_rate_beyond_limit": int(np.count_nonzero(rate > config.tilt_rate_limit_radps)),
        "limit_switch": int(np.count_nonzero(rec["platform_limit_flags"])),
        "outside_stroke": int(np.count_nonzero((lo < 0.0) | (hi > act.stroke_m))),
    }
    return {
        "pitch_rms_error_deg": math.degrees(float(np.sqrt(np.mean(e_p**2)))),
        "roll_rms_error_deg": math.degrees(float(np.sqrt(np.mean(e_r**2)))),
        "max_tilt_deg": math.degrees(float(tilt.max())),
        "max_tilt_rate_deg_s": math.degrees(float(rate.max())),
        "max_terrain_deg": math.degrees(float(terrain.max())),
        "violations": bad,
        "limit_violations": int(sum(bad.values())),
    }


def run_row(
    name: str,
    scenario: Scenario,
    params: SimParams,
    config: PlatformConfig,
    duration_s: float,
    seed: int,
) -> PlatformRow:
    rider = load_rider(scenario.default_rider)
    dt = params.control.period_s
    driver = SimRigDriver(sim_rig_config(params, seed))
    cal = run_calibration(
        driver, params.rig, params.chair.wheel_radius_m, rate_hz=params.control.rate_hz
    )
    driver = SimRigDriver(sim_rig_config(params, seed))  # fresh, at rest, as after the sweep
    platform = PlatformController(config, dt)
    t_home, outcome = home_platform(driver, platform)
    if outcome is not HomingOutcome.HOMED:
        raise UsageError(f"bench platform: {name}: {platform.homing_reason}")
    truth = driver.actuators
    frame = platform.correct(driver.read(t_home)).actuator_positions_m
    rezero_mm = 1e3 * max(abs(a - b) for a, b in zip(frame, truth.true_m, strict=True))
    platform.begin_session(scenario.terrain)
    left, right = cal.rim_models()
    renderer = HapticRenderer(params, scenario.terrain, left, right)
    virtual_rider = VirtualRider(rider, scenario.route_xy_m, seed)
    rec = run_rendered(
        renderer,
        driver,
        virtual_rider,
        start_state(scenario),
        duration_s,
        platform=platform,
        start_t_s=t_home,
    )
    figures = evaluate(rec, config, dt)
    warning = platform.take_warning()
    return PlatformRow(
        scenario=name,
        rider=rider.name,
        tracker=config.tracker.kind,
        clipped_ticks=platform.cueing.clipped_ticks,
        warnings=int(bool(warning) or platform.cueing.terrain_clipped),
        homing_s=t_home,
        rezero_error_mm=rezero_mm,
        warning=warning,
        **figures,
    )


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.duration) and 1.0 <= args.duration <= 3600.0):
        raise UsageError(f"--duration = {args.duration:g} is out of range: allowed 1 to 3600 s")
    params = with_overrides(SimParams(), {"control.rate_hz": repr(args.rate)})
    config = replace(PlatformConfig(), tracker=TrackerParams(kind=args.tracker))
    names = args.scenario or builtin_scenario_names()
    jobs: list[tuple[str, Scenario]] = [(n, load_scenario(n)) for n in names]
    if not args.scenario:
        jobs.append((OVER_LIMIT_NAME, parse_scenario(OVER_LIMIT_DOC, OVER_LIMIT_NAME)))
    rows: list[PlatformRow] = []
    with progress_bar("bench platform", enabled=not args.json) as progress:
        for i, (name, scenario) in enumerate(jobs):
            rows.append(run_row(name, scenario, params, config, args.duration, args.seed))
            if progress is not None:
                progress((i + 1) / len(jobs))
    builtin = [r for r in rows if r.scenario != OVER_LIMIT_NAME]
    summary = {
        "duration_s": args.duration,
        "rate_hz": args.rate,
        "seed": args.seed,
        "tracker": args.tracker,
        "target_rms_deg": TARGET_RMS_DEG,
        "worst_rms_error_deg": max(
            (max(r.pitch_rms_error_deg, r.roll_rms_error_deg) for r in builtin), default=0.0
        ),
        "all_within_target": all(
            r.pitch_rms_error_deg <= TARGET_RMS_DEG and r.roll_rms_error_deg <= TARGET_RMS_DEG
            for r in builtin
        ),
        "limit_violations": sum(r.limit_violations for r in rows),
    }
    if args.json:
        print_json({"rows": [r.to_dict() for r in rows], "summary": summary})
        return 0
    columns = [
        "scenario",
        "pitch_rms_error_deg",
        "roll_rms_error_deg",
        "max_tilt_deg",
        "max_tilt_rate_deg_s",
        "limit_violations",
        "max_terrain_deg",
        "clipped_ticks",
        "warnings",
    ]
    print_table(
        f"Platform, {args.duration:g} s per scenario with its rider at {args.rate:g} Hz, "
        f"{args.tracker} tracker, seed {args.seed} (RMS target ≤ {TARGET_RMS_DEG:g}°; "
        f"worst {summary['worst_rms_error_deg']:.4f}°)",
        columns,
        [tuple(getattr(r, c) for c in columns) for r in rows],
    )
    return 0
