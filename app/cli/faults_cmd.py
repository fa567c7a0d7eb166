"""``wheelsim bench faults``: every injected fault end to end, one row each.

The engine process runs on the serial rig against the board emulator in its own process
(engine- and app-side faults on the sim rig with the virtual rider); see
:mod:`app.fault_bench` for what is measured and the bounds.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from app.cli.errors import UsageError
from app.cli.numbers import decimal_int
from app.cli.output import print_json, print_table
from app.fault_bench import FAULTS, fmt_ms, run_bench


def add_bench_parser(bsub: Any) -> None:
    b = bsub.add_parser("faults", help="fault injection: detection and safe-state times")
    b.add_argument("--fault", action="append", metavar="NAME", help=f"only these: {FAULTS}")
    b.add_argument("--seed", type=decimal_int, default=0)
    b.add_argument("--json", action="store_true")
    b.set_defaults(func=run_bench_faults)


def run_bench_faults(args: argparse.Namespace) -> int:
    names = args.fault or list(FAULTS)
    unknown = [n for n in names if n not in FAULTS]
    if unknown:
        raise UsageError(f"unknown fault {unknown[0]!r}; known: {', '.join(FAULTS)}")

    def progress(name: str) -> None:
        if not args.json:
            sys.stderr.write(f"bench faults: {name} …\n")

    rows = run_bench(names, seed=args.seed, progress=progress)
    if args.json:
        print_json([r.to_dict() for r in rows])
    else:
        print_table(
            "Fault injection (ms from injection, as seen by the app; ok = safe within bound)",
            ["fault", "code", "detected_ms", "safe_ms", "bound_ms", "ok", "notes"],
            [
                (
                    r.fault,
                    r.code,
                    fmt_ms(r.detected_ms),
                    fmt_ms(r.safe_ms),
                    fmt_ms(r.bound_ms),
                    r.ok,
                    "; ".join(r.notes)[:200],
                )
                for r in rows
            ],
        )
    return 0 if all(r.ok for r in rows) else 1
