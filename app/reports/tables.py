"""The report's tables as CSV, each with a JSON sidecar that makes it usable outside WheelSim.

Tables: ``pushes`` (one row per push, both sides, in time order), ``segments`` (one row per
route segment) and ``telemetry`` (the full-rate recording, streamed by
:mod:`app.telemetry_query`; its sidecar is built here). Every column name carries its unit
(``_s``, ``_m``, ``_mps``, ``_n``, ``_nm``, ``_w``, ``_j``, ``_pct``, …); the sidecar repeats
each unit and says what the column means, and carries the session, patient, wheelchair
and scenario, the analysis and its parameters, the software version and the session's
named events — so a CSV handed to a colleague still says what it is.
"""

from __future__ import annotations

import csv
import dataclasses
import datetime as dt
import io
import math
from typing import Any, Literal

from app.reports.context import SessionReport, software_version
from app.telemetry_query import EXPORT_COLUMNS
from engine.analysis import ANALYSIS_VERSION, Push, RouteSegment
from engine.codes import FAULT_CODES, STATE_CODES

Table = Literal["pushes", "segments", "telemetry"]
TABLES: tuple[Table, ...] = ("pushes", "segments", "telemetry")

_UNITS: tuple[tuple[str, str], ...] = (
    ("_per_min", "1/min"),
    ("_mps", "m/s"),
    ("_pct", "%"),
    ("_rad", "rad"),
    ("_nm", "N·m"),
    ("_us", "µs"),
    ("_s", "s"),
    ("_m", "m"),
    ("_n", "N"),
    ("_w", "W"),
    ("_j", "J"),
)

DESCRIPTIONS: dict[str, str] = {
    # telemetry
    "seq": "loop tick sequence number (consecutive; a jump is a recorded gap)",
    "t_s": "session time since the first recorded sample",
    "x_m": "virtual chair position east in the route",
    "y_m": "virtual chair position north in the route",
    "heading_rad": "virtual chair heading, counter-clockwise from east",
    "pitch_rad": "terrain pitch under the chair, > 0 nose up",
    "roll_rad": "terrain roll under the chair, > 0 left side up",
    "speed_left_mps": "left roller rim speed, measured",
    "speed_right_mps": "right roller rim speed, measured",
    "target_left_mps": "left virtual wheel speed the roller follows",
    "target_right_mps": "right virtual wheel speed the roller follows",
    "motor_left_nm": "left roller motor torque command",
    "motor_right_nm": "right roller motor torque command",
    "force_left_n": "left hand-rim force of the user, estimated by the observer",
    "force_right_n": "right hand-rim force of the user, estimated by the observer",
    "hand_left_nm": "left hand torque applied by the simulated rider (sim rig only; else 0)",
    "hand_right_nm": "right hand torque applied by the simulated rider (sim rig only; else 0)",
    "state": "engine state code: "
    + ", ".join(f"{code} {name}" for name, code in STATE_CODES.items()),
    "fault": "latched fault code: 0 none, "
    + ", ".join(f"{code} {name}" for name, code in FAULT_CODES.items()),
    "platform_pitch_rad": "motion platform deck pitch, measured",
    "platform_roll_rad": "motion platform deck roll, measured",
    "lateness_us": "how late the loop tick started against its deadline",
    "exec_us": "loop tick execution time",
    # pushes
    "side": "left or right",
    "number": "push number on its side, from 1",
    "start_s": "start (rim power rose above the onset level)",
    "end_s": "end (rim power fell below the onset level)",
    "push_time_s": "push duration",
    "recovery_time_s": "from this push's end to the next push's start on the same side",
    "cycle_time_s": "from this push's start to the next push's start on the same side",
    "peak_force_n": "peak hand-rim force during the push",
    "mean_force_n": "mean hand-rim force during the push",
    "peak_power_w": "peak rim power (force × rim speed) during the push",
    "mean_power_w": "mean rim power during the push",
    "work_j": "rim work during the push (positive)",
    "negative_work_j": "negative rim work (braking by the hands) over the push cycle (≤ 0)",
    "smoothness": "mean force / peak force over the push (1 = flat, 0.64 = half-sine)",
    # segments
    "slope": "uphill, downhill, cross-slope or level (beyond ± the level band)",
    "surface": "surface under the chair",
    "mean_grade_pct": "mean terrain grade along the heading, > 0 uphill",
    "mean_cross_slope_pct": "mean terrain slope across the heading, > 0 left side up",
    "duration_s": "running time in the segment",
    "distance_m": "distance travelled in the segment",
    "mean_speed_mps": "distance / running time",
    "work_left_j": "positive rim work, left",
    "work_right_j": "positive rim work, right",
    "pushes_left": "pushes started in the segment, left",
    "pushes_right": "pushes started in the segment, right",
}

PUSH_COLUMNS = tuple(f.name for f in dataclasses.fields(Push))
SEGMENT_COLUMNS = tuple(f.name for f in dataclasses.fields(RouteSegment))


def unit_of(column: str) -> str:
    """The unit a column name ends in ("" for a count, a code or a ratio)."""
    for suffix, unit in _UNITS:
        if column.endswith(suffix):
            return unit
    return ""


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if v != v else ("inf" if v > 0 else "-inf"))
    return str(v)


def _csv(columns: tuple[str, ...], rows: list[tuple[Any, ...]]) -> bytes:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(v) for v in row])
    return buf.getvalue().encode()


def pushes_csv(report: SessionReport) -> bytes:
    """One row per push, both sides, in time order; an empty cell is "none" (a side's last
    push has no recovery or cycle)."""
    return _csv(PUSH_COLUMNS, [dataclasses.astuple(p) for p in report.metrics.pushes])


def segments_csv(report: SessionReport) -> bytes:
    return _csv(SEGMENT_COLUMNS, [dataclasses.astuple(s) for s in report.metrics.segments])


def _iso(v: dt.datetime | None) -> str | None:
    if v is None:
        return None
    return (v if v.tzinfo else v.replace(tzinfo=dt.UTC)).isoformat()


def _jsonable(value: Any) -> Any:
    if isinstance(value, dt.datetime):
        return _iso(value)
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def sidecar(report: SessionReport, table: Table) -> dict[str, Any]:
    """The JSON metadata of one table of the report (see the module docstring)."""
    columns = {
        "pushes": PUSH_COLUMNS,
        "segments": SEGMENT_COLUMNS,
        "telemetry": EXPORT_COLUMNS,
    }[table]
    m = report.metrics
    doc: dict[str, Any] = _jsonable(
        {
            "format": "wheelsim-table",
            "format_version": 1,
            "table": table,
            "file": f"session-{report.session.id}-{table}.csv",
            "software": {"name": "wheelsim", "version": software_version()},
            "generated_at": report.generated_at,
            "columns": [
                {"name": c, "unit": unit_of(c), "description": DESCRIPTIONS.get(c, "")}
                for c in columns
            ],
            "rows": {"pushes": len(m.pushes), "segments": len(m.segments)}.get(
                table, report.source_samples
            ),
            "sample_rate_hz": report.source_rate_hz if table == "telemetry" else m.rate_hz,
            "session": dataclasses.asdict(report.session),
            "patient": dataclasses.asdict(report.patient),
            "wheelchair": (
                dataclasses.asdict(report.wheelchair) if report.wheelchair is not None else None
            ),
            "scenario": dataclasses.asdict(report.scenario),
            "analysis": {
                "version": ANALYSIS_VERSION,
                "analysis_rate_hz": m.rate_hz,
                "push_parameters": dataclasses.asdict(m.push_params),
                "segment_parameters": dataclasses.asdict(m.segment_params),
                "summary": m.summary(),
                "route_time_s": report.route_time_s,
            },
            "events": [
                {"t_s": e.t_s, "at": e.at, "kind": e.kind, "message": e.message}
                for e in report.events
            ],
        }
    )
    return doc
