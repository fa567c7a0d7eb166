"""``wheelsim bench soak``: consecutive sessions, and every stop no one asked for.

See :mod:`app.bench_soak` for what one session is and what a fault's record holds.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any

from app.cli.errors import UsageError
from app.cli.numbers import decimal_float, decimal_int
from app.cli.output import print_json, print_table


def add_bench_parser(bsub: Any) -> None:
    b = bsub.add_parser("soak", help="N sessions in a row: spontaneous faults, with context")
    b.add_argument("--rig", choices=["sim", "serial"], default="sim")
    b.add_argument("--sessions", type=decimal_int, default=10, metavar="N")
    b.add_argument(
        "--seconds", type=decimal_float, default=60.0, metavar="S", help="running, per session"
    )
    b.add_argument("--load", choices=["none", "web"], default="none")
    b.add_argument("--json", action="store_true")
    b.set_defaults(func=run_bench_soak)


def run_bench_soak(args: argparse.Namespace) -> int:
    from app.bench_soak import SoakSession, run_soak
    from app.engine_host import EngineError

    if not 1 <= args.sessions <= 1000:
        raise UsageError(f"--sessions = {args.sessions} is out of range: allowed 1 to 1000")
    if not (math.isfinite(args.seconds) and 1.0 <= args.seconds <= 3600.0):
        raise UsageError(f"--seconds = {args.seconds:g} is out of range: allowed 1 to 3600")

    def progress(rec: SoakSession) -> None:
        line = f"bench soak: session {rec.index + 1}/{args.sessions}: {rec.result}"
        sys.stderr.write(line + (f" ({rec.fault})" if rec.fault else "") + "\n")

    try:
        out = run_soak(args.rig, args.sessions, args.seconds, args.load, progress)
    except EngineError as exc:
        raise UsageError(str(exc)) from None
    if args.json:
        print_json(out)
    else:
        loop = out["loop"]
        jitter = loop.get("jitter_us") or {}
        print_table(
            f"Soak: {args.sessions} × {args.seconds:g} s on the {args.rig} rig, load {args.load}",
            ["figure", "value"],
            [
                ("spontaneous faults", f"{out['spontaneous_faults']} of {args.sessions}"),
                ("bench errors", out["bench_errors"]),
                ("wall time s", out["wall_s"]),
                ("loop ticks / missed", f"{loop.get('ticks')} / {loop.get('missed')}"),
                ("loop jitter p99 / max µs", f"{jitter.get('p99')} / {jitter.get('max')}"),
                ("web load", _web(out["web_load"])),
            ],
        )
        for rec in out["per_session"]:
            if rec["result"] != "ok":
                where = f"session {rec['index'] + 1}: {rec['result']}"
                print(f"{where}: {rec['fault']} {rec['context']}")
    return 0 if out["spontaneous_faults"] == 0 and out["bench_errors"] == 0 else 1


def _web(stats: dict[str, Any]) -> str:
    if not stats:
        return "—"
    return (
        f"{stats.get('api_requests', 0)} API ({stats.get('api_errors', 0)} errors), "
        f"{stats.get('live_messages', 0)} live messages, "
        f"{len(stats.get('report_builds_s', []))} reports, "
        f"{len(stats.get('csv_exports_s', []))} exports"
    )
