"""``wheelsim calibrate``: the pre-session spin-up/coast-down identification on the sim rig."""

from __future__ import annotations

import argparse
from dataclasses import asdict
from typing import Any

from app.cli.output import print_json, print_table
from app.cli.simulate_cmd import add_common_options, build_params
from app.simulation import sim_rig_config
from drivers.sim import SimRigDriver
from engine.calibration import run_calibration


def add_parser(sub: Any) -> None:
    p = sub.add_parser("calibrate", help="identify each side's rim inertia and friction")
    add_common_options(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    params = build_params(args)
    driver = SimRigDriver(sim_rig_config(params, args.seed))
    cal = run_calibration(
        driver, params.rig, params.chair.wheel_radius_m, rate_hz=params.control.rate_hz
    )
    truth = driver.truth
    truths = {"left": truth.left, "right": truth.right}
    if args.json:
        out = cal.to_dict()
        out["seed"] = args.seed
        out["sim_rig_truth"] = {side: asdict(t) for side, t in truths.items()}
        print_json(out)
        return 0
    rows = []
    for side, c in (("left", cal.left), ("right", cal.right)):
        t = truths[side]
        rows.append(
            (
                side,
                "rim mass kg",
                c.mass_kg,
                c.mass_std_kg,
                t.mass_kg,
                100 * (c.mass_kg - t.mass_kg) / t.mass_kg,
            )
        )
        rows.append(
            (
                side,
                "coulomb N",
                c.coulomb_n,
                c.coulomb_std_n,
                t.coulomb_n,
                100 * (c.coulomb_n - t.coulomb_n) / t.coulomb_n,
            )
        )
        rows.append(
            (
                side,
                "viscous N·s/m",
                c.viscous_nspm,
                c.viscous_std_nspm,
                t.viscous_nspm,
                100 * (c.viscous_nspm - t.viscous_nspm) / t.viscous_nspm,
            )
        )
    print_table(
        f"Calibration, seed {args.seed}: {cal.duration_s:.2f} s sweep 0 → 2.5 m/s per side",
        ["side", "quantity", "identified", "± std", "sim truth", "error %"],
        rows,
    )
    return 0
