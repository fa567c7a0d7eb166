"""``wheelsim bench report``: wall time to build the report of a simulated session.

The session is the telemetry benchmark's (:func:`app.bench_telemetry.synthesise`: the
headless rendered loop on ``mixed_course`` with its rider, repeated to the length asked,
with the live loop's measurement noise) recorded through the real recorder into a
temporary SQLite file — that part is set-up, not timed. Then, ``repeat`` times, the report
is built from the database as the API builds it: read the session and its events, read and
reduce the telemetry (:mod:`app.reports.load`), analyse (pushes, segments, figures) and
decimate the plots, render the PDF; and the push and segment CSVs with their sidecars.
Each phase's median is printed beside the total's, against the 3 s target for one hour.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

TARGET_S = 3.0
PHASES = ("read_session_s", "read_telemetry_s", "analyse_s", "render_pdf_s", "tables_s")


@dataclass(frozen=True)
class ReportBench:
    minutes: float
    samples: int
    pushes: int
    segments: int
    pdf_bytes: int
    runs_s: tuple[float, ...]
    median_s: float
    phases_median_s: dict[str, float]
    ratio_to_target: float

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["target_s"] = TARGET_S
        out["target_minutes"] = 60.0
        return out


def run_bench(
    minutes: float, repeat: int, progress: Callable[[float], None] | None = None
) -> ReportBench:
    from app.bench_telemetry import record_synthetic_session, synthesise
    from app.db.engine import make_engine, make_session_factory
    from app.db.models import Base
    from app.reports.context import build_session_report
    from app.reports.pdf import render_session_pdf
    from app.reports.tables import pushes_csv, segments_csv, sidecar

    rows = synthesise(minutes * 60.0)
    with tempfile.TemporaryDirectory(prefix="wheelsim-bench-") as tmp:
        engine = make_engine(f"sqlite:///{Path(tmp) / 'bench.db'}")
        Base.metadata.create_all(engine)
        factory = make_session_factory(engine)

        def record_progress(f: float) -> None:
            if progress is not None:
                progress(0.8 * f)

        recorded = record_synthetic_session(factory, rows, record_progress)
        del rows
        runs: list[float] = []
        phases: dict[str, list[float]] = {p: [] for p in PHASES}
        pdf = b""
        for i in range(repeat):
            timings: dict[str, float] = {}
            t0 = time.perf_counter()
            report = build_session_report(factory, recorded.session_id, timings_s=timings)
            t1 = time.perf_counter()
            pdf = render_session_pdf(report)
            t2 = time.perf_counter()
            for table in ("pushes", "segments"):
                json.dumps(sidecar(report, table))
            pushes_csv(report)
            segments_csv(report)
            t3 = time.perf_counter()
            timings["render_pdf_s"] = t2 - t1
            timings["tables_s"] = t3 - t2
            runs.append(t3 - t0)
            for p in PHASES:
                phases[p].append(timings.get(p, 0.0))
            if progress is not None:
                progress(0.8 + 0.2 * (i + 1) / repeat)
        engine.dispose()
    median = statistics.median(runs)
    return ReportBench(
        minutes=minutes,
        samples=recorded.samples,
        pushes=len(report.metrics.pushes),
        segments=len(report.metrics.segments),
        pdf_bytes=len(pdf),
        runs_s=tuple(runs),
        median_s=median,
        phases_median_s={p: statistics.median(v) for p, v in phases.items()},
        ratio_to_target=median / (TARGET_S * minutes / 60.0),
    )


def run(args: argparse.Namespace) -> int:
    """The command: ``wheelsim bench report [--minutes M] [--repeat N] [--json]``."""
    from app.cli.errors import UsageError
    from app.cli.output import print_json, print_table, progress_bar

    if not 0.5 <= args.minutes <= 240.0:
        raise UsageError(f"--minutes = {args.minutes:g} is out of range: allowed 0.5 to 240")
    if not 1 <= args.repeat <= 20:
        raise UsageError(f"--repeat = {args.repeat} is out of range: allowed 1 to 20")
    with progress_bar("bench report", enabled=not args.json) as progress:
        res = run_bench(args.minutes, args.repeat, progress)
    if args.json:
        print_json(res.to_dict())
        return 0
    budget = TARGET_S * args.minutes / 60.0
    print_table(
        f"Report of a {args.minutes:g}-minute session at 1 kHz ({res.samples} samples, "
        f"{res.pushes} pushes, {res.segments} segments; median of {len(res.runs_s)})",
        ["phase", "median s"],
        [
            *((p.removesuffix("_s").replace("_", " "), v) for p, v in res.phases_median_s.items()),
            ("total", res.median_s),
            ("fastest run", min(res.runs_s)),
            (f"target (3 s an hour → {budget:.2f} s)", budget),
            ("ratio to target", res.ratio_to_target),
            ("PDF bytes", res.pdf_bytes),
        ],
    )
    return 0
