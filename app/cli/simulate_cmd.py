"""``wheelsim simulate`` and ``wheelsim demo``: a headless session on the sim rig.

Runs calibration, the rendered loop with a virtual rider and the ground-truth replay, then
prints a summary (or one JSON object with ``--json``) and optionally the per-tick CSV.
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from app.cli.errors import UsageError
from app.cli.numbers import decimal_float, decimal_int
from app.cli.output import print_json, print_table, progress_bar
from app.simulation import SimulationResult, simulate
from engine.params import SimParams, with_overrides
from engine.rider_profile import load_rider
from engine.scenario import load_scenario

MAX_DURATION_S = 4 * 3600.0

CSV_COLUMNS: tuple[tuple[str, str], ...] = (
    ("t_s", "time [s]"),
    ("x_m", "virtual chair x, east [m]"),
    ("y_m", "virtual chair y, north [m]"),
    ("heading_rad", "heading, CCW from east [rad]"),
    ("pitch_rad", "slope under the chair, nose up + [rad]"),
    ("roll_rad", "cross-slope under the chair, left up + [rad]"),
    ("wheel_left_mps", "rendered left rim speed [m/s]"),
    ("wheel_right_mps", "rendered right rim speed [m/s]"),
    ("truth_left_mps", "ground-truth left rim speed [m/s]"),
    ("truth_right_mps", "ground-truth right rim speed [m/s]"),
    ("truth_x_m", "ground-truth x [m]"),
    ("truth_y_m", "ground-truth y [m]"),
    ("hand_left_nm", "left hand-rim torque [N·m]"),
    ("hand_right_nm", "right hand-rim torque [N·m]"),
    ("motor_left_nm", "left motor torque command [N·m]"),
    ("motor_right_nm", "right motor torque command [N·m]"),
    ("est_force_left_n", "estimated left hand-rim force [N]"),
    ("est_force_right_n", "estimated right hand-rim force [N]"),
)


def parse_overrides(items: list[str] | None) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise UsageError(f"--set takes NAME=VALUE (e.g. chair.mass_kg=80), got {item!r}")
        out[name.strip()] = value.strip()
    return out


def add_common_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mode", choices=["admittance", "paper"], help="haptic rendering scheme")
    p.add_argument("--controller", choices=["pid", "lqr"], help="roller speed controller")
    p.add_argument("--rate", type=decimal_float, metavar="HZ", help="loop rate (default 1000)")
    p.add_argument("--seed", type=decimal_int, default=0, help="seed of the sim rig and the rider")
    p.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        help="override a parameter by its documented name (see `wheelsim params`)",
    )


def build_params(args: argparse.Namespace) -> SimParams:
    overrides = parse_overrides(args.set)
    if args.mode:
        overrides["control.mode"] = args.mode
    if args.controller:
        overrides["control.controller"] = args.controller
    if args.rate is not None:
        overrides["control.rate_hz"] = repr(args.rate)
    return with_overrides(SimParams(), overrides)


def add_parser(sub: Any) -> None:
    p = sub.add_parser("simulate", help="run a headless session on the simulated rig")
    p.add_argument("--scenario", default="flat_corridor", help="built-in name or a .json file")
    p.add_argument("--rider", help="built-in name or a .json file (default: the scenario's)")
    p.add_argument(
        "--duration", type=decimal_float, default=60.0, metavar="S", help="simulated seconds"
    )
    add_common_options(p)
    p.add_argument("--out", type=Path, metavar="FILE.csv", help="write the per-tick time series")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=run)

    d = sub.add_parser("demo", help="a 30 s demo session on the mixed course, with its summary")
    d.add_argument("--json", action="store_true")
    d.set_defaults(
        func=run,
        scenario="mixed_course",
        rider=None,
        duration=30.0,
        mode=None,
        controller=None,
        rate=None,
        seed=0,
        set=None,
        out=None,
    )


def check_duration(duration_s: float) -> None:
    if not math.isfinite(duration_s) or not 0.0 < duration_s <= MAX_DURATION_S:
        raise UsageError(
            f"--duration = {duration_s:g} is out of range: allowed 0 to {MAX_DURATION_S:g} s"
        )


def run(args: argparse.Namespace) -> int:
    check_duration(args.duration)
    params = build_params(args)
    scenario = load_scenario(args.scenario)
    rider = load_rider(args.rider or scenario.default_rider)
    if args.out is not None and args.out.parent and not args.out.parent.exists():
        raise UsageError(f"--out: directory {args.out.parent} does not exist")
    with progress_bar("simulating", enabled=not args.json) as progress:
        result = simulate(params, scenario, rider, args.duration, seed=args.seed, progress=progress)
    if args.out is not None:
        write_csv(result, args.out)
    if args.json:
        out = result.to_dict()
        if args.out is not None:
            out["csv"] = str(args.out)
        print_json(out)
    else:
        print_summary(result)
        if args.out is not None:
            print(f"time series written to {args.out} ({result.recording.ticks} rows)")
    return 0


def write_csv(result: SimulationResult, path: Path) -> None:
    rec = result.recording
    ref = result.reference
    data = {
        **rec.columns,
        "truth_left_mps": ref.wheel_left_mps,
        "truth_right_mps": ref.wheel_right_mps,
        "truth_x_m": ref.x_m,
        "truth_y_m": ref.y_m,
    }
    matrix = np.column_stack([data[name] for name, _ in CSV_COLUMNS])
    try:
        with path.open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow([name for name, _ in CSV_COLUMNS])
            np.savetxt(fh, matrix, delimiter=",", fmt="%.7g")
    except OSError as exc:
        raise UsageError(f"--out: cannot write {path}: {exc.strerror}") from None


def print_summary(result: SimulationResult) -> None:
    s = result.summary()
    fid = s["fidelity"]
    note = (
        "Fidelity: the same hand-rim torques replayed open loop on the virtual chair alone. "
        "On long routes with turns and slopes the unsteered replay drifts off the route, "
        "so compare runs of 30 s or less there (README, Figures)."
    )
    print_table(
        f"WheelSim — {s['scenario']} with rider '{s['rider']}' "
        f"({s['mode']}, {s['controller']}, {s['rate_hz']:g} Hz, seed {s['seed']})",
        ["quantity", "value", "unit"],
        [
            ("simulated time", s["sim_s"], "s"),
            ("ticks", s["ticks"], ""),
            ("wall time of the loop", s["wall_s"], "s"),
            ("real-time factor", s["realtime_factor"], "×"),
            ("distance travelled", s["distance_m"], "m"),
            ("mean speed", s["mean_speed_mps"], "m/s"),
            ("end position", f"({s['end_x_m']:.2f}, {s['end_y_m']:.2f})", "m"),
            ("RMS wheel-speed error (worst wheel)", fid["rms_speed_error_pct"], "%"),
            ("end-position error", fid["end_position_error_m"], "m"),
        ],
    )
    print(note)
    cal = result.calibration
    truth = result.truth
    print_table(
        "Calibration (identified before the session; sim truth shown for checking)",
        ["side", "mass kg", "± kg", "coulomb N", "viscous N·s/m", "truth mass", "truth coulomb"],
        [
            (
                side,
                c.mass_kg,
                c.mass_std_kg,
                c.coulomb_n,
                c.viscous_nspm,
                truth[side]["mass_kg"],
                truth[side]["coulomb_n"],
            )
            for side, c in (("left", cal.left), ("right", cal.right))
        ],
    )
