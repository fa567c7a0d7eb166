"""``wheelsim report SESSION_ID --out FILE.pdf [--csv-dir DIR] [--telemetry]``: a session's
report from the command line, the same as ``GET /api/sessions/{id}/report.pdf``.

``--csv-dir`` also writes the push and segment tables as CSV, each with its JSON sidecar
(``session-12-pushes.csv`` and ``session-12-pushes.csv.json``); ``--telemetry`` adds the
full-rate telemetry CSV (about 75 MB for an hour). Every file is written to a temporary
name beside it and renamed into place, so a failure never leaves half a file behind or
spoils an earlier one. Prints the headline figures (``--json``: as JSON).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from app.cli.db_cmd import _add_db_option, _url, open_session_factory
from app.cli.db_errors import database_errors
from app.cli.errors import UsageError
from app.cli.numbers import decimal_float, decimal_int
from app.cli.output import print_json, print_table
from engine.analysis import PushParams


def add_parser(sub: Any) -> None:
    p = sub.add_parser("report", help="a session's PDF report (and CSV tables)")
    p.add_argument("session_id", metavar="SESSION_ID", type=decimal_int)
    p.add_argument("--out", required=True, metavar="FILE.pdf", help="where to write the PDF")
    p.add_argument("--csv-dir", metavar="DIR", help="also write the tables as CSV + JSON here")
    p.add_argument(
        "--telemetry", action="store_true", help="with --csv-dir: the full-rate telemetry too"
    )
    p.add_argument(
        "--power-threshold-w",
        type=decimal_float,
        default=PushParams().power_threshold_w,
        metavar="W",
        help=f"a push must reach this rim power (default {PushParams().power_threshold_w:g} W)",
    )
    _add_db_option(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def _write_atomic(path: Path, parts: Iterable[bytes]) -> int:
    """Write ``path`` whole or not at all; a file-system refusal names the file, not the
    database (the caller reads the database meanwhile)."""
    tmp = path.with_name(f".{path.name}.part")
    size = 0
    try:
        with tmp.open("wb") as fh:
            for part in parts:
                fh.write(part)
                size += len(part)
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise UsageError(f"cannot write {path}: {exc.strerror or exc}") from None
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        raise
    return size


def run(args: argparse.Namespace) -> int:
    from app.reports.context import build_session_report
    from app.reports.pdf import render_session_pdf
    from app.reports.tables import Table, pushes_csv, segments_csv, sidecar
    from app.telemetry_query import csv_stream, iter_telemetry

    try:
        params = PushParams(power_threshold_w=args.power_threshold_w)
    except ValueError as exc:
        raise UsageError(f"--power-threshold-w: {exc}") from None
    if args.session_id < 1:
        raise UsageError(f"SESSION_ID must be ≥ 1, got {args.session_id}")
    out = Path(args.out)
    if out.suffix.lower() != ".pdf":
        raise UsageError(f"--out {out}: the file name must end in .pdf")
    if not out.parent.is_dir():
        raise UsageError(f"--out {out}: no directory {out.parent}")
    csv_dir = Path(args.csv_dir) if args.csv_dir else None
    if csv_dir is not None and not csv_dir.is_dir():
        raise UsageError(f"--csv-dir {csv_dir}: not a directory")
    if args.telemetry and csv_dir is None:
        raise UsageError("--telemetry needs --csv-dir")
    url = _url(args)
    written: list[tuple[str, int]] = []
    with database_errors(url), open_session_factory(url) as factory:
        try:
            report = build_session_report(factory, args.session_id, params)
        except LookupError:
            raise UsageError(f"no session {args.session_id}") from None
        written.append((str(out), _write_atomic(out, [render_session_pdf(report)])))
        if csv_dir is not None:
            sid = args.session_id
            tables: list[tuple[Table, Iterable[bytes]]] = [
                ("pushes", [pushes_csv(report)]),
                ("segments", [segments_csv(report)]),
            ]
            if args.telemetry:
                tables.append(("telemetry", csv_stream(iter_telemetry(factory, sid))))
            for table, body in tables:
                path = csv_dir / f"session-{sid}-{table}.csv"
                written.append((str(path), _write_atomic(path, body)))
                meta = json.dumps(sidecar(report, table), ensure_ascii=False, indent=1)
                side = path.with_name(path.name + ".json")
                written.append((str(side), _write_atomic(side, [meta.encode()])))
    m = report.metrics
    figures = {
        "session_id": args.session_id,
        "state": report.session.state,
        "running_s": m.running_s,
        "distance_m": m.distance_m,
        "mean_speed_mps": m.mean_speed_mps,
        "pushes_left": m.left.push_count,
        "pushes_right": m.right.push_count,
        "push_frequency_per_min": [m.left.push_frequency_per_min, m.right.push_frequency_per_min],
        "symmetry_peak_force_pct": m.symmetry.peak_force_pct,
        "fidelity_rms_pct": m.fidelity_rms_pct,
        "files": [{"path": p, "bytes": n} for p, n in written],
    }
    if args.json:
        print_json(figures)
        return 0
    print_table(
        f"Session {args.session_id} ({report.patient.identifier}, {report.scenario.title})",
        ["figure", "value"],
        [
            ("state", report.session.state),
            ("running time, s", m.running_s),
            ("distance, m", m.distance_m),
            ("mean speed, m/s", m.mean_speed_mps),
            ("pushes left / right", f"{m.left.push_count} / {m.right.push_count}"),
            ("peak-force symmetry, %", m.symmetry.peak_force_pct),
            ("fidelity estimate, % RMS", m.fidelity_rms_pct),
            *((f"wrote {p}", f"{n} bytes") for p, n in written),
        ],
    )
    return 0
