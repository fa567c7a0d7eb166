"""``wheelsim reproduce``: the seed paper's roller speed tests (Figures 16–20) on the sim rig.

Calibrates the perturbed sim rig, runs the speed steps (0.5, 0.7, 1.0 m/s) and the ramp
(push) responses with the PID and the LQR speed controllers of :mod:`engine.reproduce`,
prints one metrics row per test (or one JSON object with ``--json``) and writes the
figures as PNG files into ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path
from typing import Any

from app.cli.errors import UsageError
from app.cli.numbers import decimal_float, decimal_int
from app.cli.output import print_json, print_table, progress_bar
from app.simulation import sim_rig_config
from drivers.sim import SimRigDriver
from engine.params import ParamError, SimParams, with_overrides
from engine.reproduce import Reproduction, run_reproduction, write_figures

DEFAULT_OUT = Path("reproduce-out")

COLUMNS = (
    "controller",
    "test",
    "rise [s]",
    "overshoot [%]",
    "settle [s]",
    "ss error [m/s]",
    "track rms [m/s]",
    "torque rms [N·m]",
)
"""Headings of :class:`engine.reproduce.MetricsRow`'s fields: rise 10–90 %, settling into 2 %,
steady-state error over the last 20 % of the hold, roller torque RMS over the whole test.
print_table escapes them, so "[s]" is not read as rich markup."""


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "reproduce",
        help="the paper's speed step and ramp tests, PID against LQR (Figs. 16–20)",
        description=(
            "Calibrate the sim rig, run the speed steps to 0.5, 0.7 and 1.0 m/s and the ramp "
            "(push) responses with PID and LQR, print the metrics and write the figures."
        ),
    )
    p.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        metavar="DIR",
        help=f"directory for the PNG figures, created if missing (default ./{DEFAULT_OUT})",
    )
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--rate", type=decimal_float, metavar="HZ", help="loop rate (default 1000)")
    p.add_argument("--seed", type=decimal_int, default=0, help="seed of the sim rig (default 0)")
    p.set_defaults(func=run)


def build_params(args: argparse.Namespace) -> SimParams:
    """SimParams with ``--rate`` applied; a bad value is a one-line UsageError."""
    if args.seed < 0:
        raise UsageError(f"--seed must be 0 or more, got {args.seed}")
    if args.rate is None:
        return SimParams()
    if not math.isfinite(args.rate):
        raise UsageError(f"--rate must be a finite number of Hz, got {args.rate!r}")
    try:
        return with_overrides(SimParams(), {"control.rate_hz": repr(args.rate)})
    except ParamError as exc:
        raise UsageError(f"--rate: {exc}") from None


def prepare_out(out: Path) -> Path:
    """Create the output directory (and parents); refuse a path that is a file."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {out} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out: cannot create {out}: {exc.strerror}") from None
    return out


def run(args: argparse.Namespace) -> int:
    params = build_params(args)
    out = prepare_out(args.out)
    seed: int = args.seed

    def make_driver() -> SimRigDriver:
        return SimRigDriver(sim_rig_config(params, seed))

    with progress_bar("reproducing", enabled=not args.json) as progress:
        result = run_reproduction(params, make_driver, progress=progress)
    try:
        files = write_figures(result, out)
    except OSError as exc:
        raise UsageError(f"--out: cannot write figures into {out}: {exc.strerror}") from None
    if args.json:
        print_json(to_json(result, files, seed))
        return 0
    print_result(result, files, seed)
    return 0


def to_json(result: Reproduction, files: list[Path], seed: int) -> dict[str, Any]:
    return {
        "rows": [dataclasses.asdict(row) for row in result.rows],
        "files": [str(f) for f in files],
        "parameters": {"seed": seed, "sim_rig": "drivers.sim (perturbed)", **result.parameters},
    }


def print_result(result: Reproduction, files: list[Path], seed: int) -> None:
    cal = result.calibration
    rate_hz = result.parameters["control"]["rate_hz"]
    print_table(
        f"Paper speed tests, sim rig seed {seed}, {rate_hz:g} Hz, calibrated rim mass "
        f"{cal.left.mass_kg:.3f} / {cal.right.mass_kg:.3f} kg (worse side per row)",
        list(COLUMNS),
        [list(dataclasses.asdict(row).values()) for row in result.rows],
    )
    print(f"figures: {', '.join(str(f) for f in files)}")
