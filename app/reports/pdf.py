"""The session report and the patient-trends page as PDF (reportlab platypus, A4).

:func:`render_session_pdf` lays out a :class:`SessionReport`: who and what, the headline
figures, the route map and the time plots (:mod:`app.reports.plots`), then the route
segments, the pushes and the events. :func:`render_trends_pdf` puts a patient's
:class:`PatientTrends` on one landscape page. Both are pure: values in, bytes out.

Text is set in the PDF standard fonts, which cover Windows-1252 (Western European)
characters; runs of other characters in names and notes are set in DejaVu Sans (bundled
with matplotlib), so a name is never shown as black squares. Every free text goes through
:func:`markup`, which escapes it for reportlab's paragraph markup. Missing values are
shown as "—".
"""

from __future__ import annotations

import datetime as dt
import io
from collections.abc import Sequence
from typing import Any

from reportlab.lib.pagesizes import A4, landscape
from reportlab.lib.units import mm
from reportlab.platypus import Flowable, KeepTogether, Paragraph, Spacer, Table

from app.reports import plots
from app.reports.context import SessionReport
from app.reports.pdf_kit import (
    BODY,
    CELL,
    DASH,
    EVENT_ROWS_HEAD,
    EVENT_ROWS_TAIL,
    FAULT_BG,
    FAULT_CELL,
    FAULT_KINDS,
    H2,
    PUSH_ROWS_HEAD,
    PUSH_ROWS_TAIL,
    SMALL,
    TITLE,
    TREND_ROWS,
    RasterFlowable,
    document,
    duration,
    elided,
    kv_table,
    markup,
    num,
    numbered_canvas,
    omitted_count,
    omitted_row,
    para,
    table,
    text,
    when,
)
from app.reports.trends import PatientTrends


def _header(report: SessionReport, width: float) -> list[Flowable]:
    s, p, c, sc = report.session, report.patient, report.wheelchair, report.scenario
    m = report.metrics
    date = when(s.started_at) if s.started_at else f"{when(s.scheduled_at)} (scheduled)"
    title = [
        Paragraph("WheelSim session report", TITLE),
        Paragraph(f"Session {s.id} · {markup(sc.title)} · {date} · {markup(s.state)}", BODY),
        Spacer(1, 3 * mm),
    ]
    half = (width - 4 * mm) / 2.0
    ident = kv_table(
        "Report",
        [
            ("Session", str(s.id)),
            ("Date", date),
            ("State", para(s.state)),
            ("Software version", para(report.software_version)),
            ("Generated at", when(report.generated_at, seconds=True)),
        ],
        half,
    )
    patient = [
        ("Identifier", para(p.identifier)),
        ("Name", para(p.full_name)),
        ("Body mass [kg]", num(p.body_mass_kg)),
    ]
    chair: list[tuple[str, Any]] = (
        [("Wheelchair", "none recorded")]
        if c is None
        else [
            ("Wheelchair", para(c.name)),
            ("Chair mass [kg]", num(c.chair_mass_kg)),
            ("Wheel / rim radius [m]", f"{num(c.wheel_radius_m, 3)} / {num(c.rim_radius_m, 3)}"),
            ("Track width [m]", num(c.track_width_m, 3)),
            ("Centre-of-mass offset [m]", num(c.com_offset_m, 3)),
            ("Yaw inertia [kg·m²]", num(c.yaw_inertia_kgm2, 2)),
        ]
    )
    expected = s.samples + s.lost_samples
    lost_pct = 100.0 * s.lost_samples / expected if expected else None
    session = [
        ("Scenario", para(f"{sc.title} ({sc.name})")),
        ("Route length [m]", num(sc.length_m)),
        ("Max grade / cross-slope [%]", f"{num(sc.max_grade_pct)} / {num(sc.max_cross_slope_pct)}"),
        ("Mode / controller", para(f"{s.mode} / {s.controller}")),
        ("Rider", para(s.rider or DASH)),
        ("Running / recorded", f"{duration(m.running_s)} / {duration(m.recorded_s)}"),
        ("Samples / lost", f"{s.samples:,} / {s.lost_samples:,} ({num(lost_pct, 2)} %)"),
        ("Loop / analysis rate [Hz]", f"{num(report.source_rate_hz, 0)} / {num(m.rate_hz, 0)}"),
    ]
    grid = Table(
        [
            [ident, kv_table("Patient", patient, half)],
            [kv_table("Scenario and session", session, half), kv_table("Wheelchair", chair, half)],
        ],
        colWidths=(half + 4 * mm, half),
        hAlign="LEFT",
        style=[
            ("VALIGN", (0, 0), (-1, -1), "TOP"),
            ("LEFTPADDING", (0, 0), (-1, -1), 0),
            ("RIGHTPADDING", (0, 0), (-1, -1), 0),
            ("BOTTOMPADDING", (0, 0), (-1, -1), 3),
        ],
    )
    out = [*title, grid]
    if s.notes.strip():
        out.append(Paragraph(f"<b>Notes:</b> {markup(s.notes)}", BODY))
    return out


def _goals_reached(report: SessionReport) -> str:
    names = [g[0] for g in report.scenario.goals]
    reached = list(report.goal_names_reached)
    if not names:
        return "no goals"
    return f"{len(reached)} of {len(names)}" + (f" ({', '.join(reached)})" if reached else "")


SIDE_ROWS: tuple[tuple[str, str, int, str | None], ...] = (
    ("Pushes [count]", "push_count", 0, "push_count_pct"),
    ("Push frequency [1/min]", "push_frequency_per_min", 1, None),
    ("Mean push time [s]", "mean_push_time_s", 2, "push_time_pct"),
    ("Mean recovery time [s]", "mean_recovery_time_s", 2, None),
    ("Mean cycle time [s]", "mean_cycle_time_s", 2, None),
    ("Mean peak force [N]", "mean_peak_force_n", 1, "peak_force_pct"),
    ("Max peak force [N]", "max_peak_force_n", 1, None),
    ("Mean power [W]", "mean_power_w", 1, None),
    ("Work [J]", "work_j", 1, "work_pct"),
    ("Negative work [J]", "negative_work_j", 1, None),
    ("Smoothness [1]", "mean_smoothness", 2, None),
)
"""(label with unit, :class:`SideSummary` field, decimals, :class:`Symmetry` field)."""


def _headline(report: SessionReport, width: float) -> list[Flowable]:
    m, pp = report.metrics, report.metrics.push_params
    totals = [
        ["Distance [m]", num(m.distance_m), "Mean speed [m/s]", num(m.mean_speed_mps, 2)],
        ["Running time", duration(m.running_s), "Peak speed [m/s]", num(m.peak_speed_mps, 2)],
        ["Goals reached", para(_goals_reached(report)), "Route time [s]", num(report.route_time_s)],
        ["Fidelity estimate [%]", num(m.fidelity_rms_pct), "", ""],
    ]
    w4 = width / 4.0
    rows: list[list[Any]] = [["Per side", "Left", "Right", "Symmetry index [%]"]]
    for label, name, digits, si in SIDE_ROWS:
        rows.append(
            [
                label,
                num(getattr(m.left, name), digits),
                num(getattr(m.right, name), digits),
                num(getattr(m.symmetry, si)) if si else "",
            ]
        )
    note = Paragraph(
        f"A push is a stretch of rim power P = F·v above {pp.onset_power_w:g} W that reaches "
        f"{pp.power_threshold_w:g} W. Symmetry index = 100·(L − R)/((L + R)/2): 0 is "
        "symmetric, positive when the left side did more. Smoothness = mean / peak force "
        "of a push. Fidelity estimate = RMS of roller minus virtual wheel speed over the "
        "mean virtual wheel speed (the loop's own tracking error).",
        SMALL,
    )
    return [
        Paragraph("Headline figures", H2),
        table(totals, (w4,) * 4, header=False, align_from=99),
        Spacer(1, 2 * mm),
        table(rows, (w4 * 1.3, w4 * 0.8, w4 * 0.8, w4 * 1.1)),
        Spacer(1, 1 * mm),
        note,
    ]


def _route_map(report: SessionReport, width: float) -> list[Flowable]:
    scenario = report.terrain_scenario
    caption = (
        "Surfaces and height contours of the terrain; dashed: the route; circles: the "
        "goals; the trajectory coloured by the virtual chair's speed, from the black dot."
        if scenario is not None
        else "The scenario no longer builds: no terrain or route, only the trajectory."
    )
    image = plots.route_map(report.series, scenario, report.scenario.goals, width / 72.0)
    return [KeepTogether([Paragraph("Route map", H2), RasterFlowable(image), para(caption, SMALL)])]


def _over_time(report: SessionReport, width: float) -> list[Flowable]:
    threshold = report.metrics.push_params.power_threshold_w
    image = plots.time_series(report.series, threshold, width / 72.0)
    return [KeepTogether([Paragraph("Over time", H2), RasterFlowable(image)])]


Column = tuple[str, str, int | None]
"""(header with unit, field, decimals; None: the value as text)."""
SEGMENT_COLUMNS: tuple[Column, ...] = (
    ("No.", "number", 0),
    ("Slope", "slope", None),
    ("Surface", "surface", None),
    ("Mean\ngrade\n[%]", "mean_grade_pct", 1),
    ("Mean\ncross-\nslope [%]", "mean_cross_slope_pct", 1),
    ("Start\n[s]", "start_s", 1),
    ("Dura-\ntion\n[s]", "duration_s", 1),
    ("Dis-\ntance\n[m]", "distance_m", 1),
    ("Mean\nspeed\n[m/s]", "mean_speed_mps", 2),
    ("Work L\n[J]", "work_left_j", 1),
    ("Work R\n[J]", "work_right_j", 1),
    ("Pushes\nL\n[count]", "pushes_left", 0),
    ("Pushes\nR\n[count]", "pushes_right", 0),
)
CLASS_COLUMNS: tuple[Column, ...] = (
    ("Slope", "slope", None),
    ("Surface", "surface", None),
    ("Seg-\nments\n[count]", "segments", 0),
    ("Mean\ngrade\n[%]", "mean_grade_pct", 1),
    ("Time\n[s]", "duration_s", 1),
    ("Dis-\ntance\n[m]", "distance_m", 1),
    ("Mean\nspeed\n[m/s]", "mean_speed_mps", 2),
    ("Work L\n[J]", "work_left_j", 1),
    ("Work R\n[J]", "work_right_j", 1),
    ("Pushes\nL\n[count]", "pushes_left", 0),
    ("Pushes\nR\n[count]", "pushes_right", 0),
)
SEGMENT_ROWS_HEAD, SEGMENT_ROWS_TAIL = 40, 20
PUSH_COLUMNS: tuple[Column, ...] = (
    ("Side", "side", None),
    ("No.", "number", 0),
    ("Start\n[s]", "start_s", 2),
    ("Push\n[s]", "push_time_s", 2),
    ("Reco-\nvery\n[s]", "recovery_time_s", 2),
    ("Cycle\n[s]", "cycle_time_s", 2),
    ("Peak\nforce\n[N]", "peak_force_n", 1),
    ("Mean\nforce\n[N]", "mean_force_n", 1),
    ("Peak\npower\n[W]", "peak_power_w", 1),
    ("Mean\npower\n[W]", "mean_power_w", 1),
    ("Work\n[J]", "work_j", 1),
    ("Nega-\ntive\nwork [J]", "negative_work_j", 2),
    ("Smooth-\nness\n[1]", "smoothness", 2),
)


def _cells(row: object, columns: Sequence[Column]) -> list[Any]:
    out: list[Any] = []
    for _, name, digits in columns:
        v = getattr(row, name)
        out.append(num(v, digits) if digits is not None else text(str(v)))
    return out


def _elided_rows(
    items: Sequence[object], columns: Sequence[Column], head: int, tail: int, what: str
) -> tuple[list[list[Any]], list[tuple[Any, ...]]]:
    """A header and the rows of ``items`` (the first ``head`` and last ``tail`` of a longer
    list, a spanning line saying how many were left out), and the spans' table styles."""
    rows: list[list[Any]] = [[c[0] for c in columns]]
    extra: list[tuple[Any, ...]] = []
    shown = elided(len(items), head, tail)
    for k, i in enumerate(shown):
        if i is None:
            extra.append(("SPAN", (0, len(rows)), (-1, len(rows))))
            skipped = omitted_count(shown, k)
            note = f"… {skipped} {what} omitted here; the {what} CSV has all {len(items)}."
            rows.append(omitted_row(len(columns), note))
        else:
            rows.append(_cells(items[i], columns))
    return rows, extra


def _segments(report: SessionReport, width: float) -> list[Flowable]:
    title = Paragraph("Route segments", H2)
    segments = report.metrics.segments
    if not segments:
        return [title, Paragraph("No running time: no segments.", BODY)]
    classes = report.metrics.segment_classes
    by_kind = [
        Paragraph("Time and effort by slope and surface", BODY),
        table(
            [[c[0] for c in CLASS_COLUMNS], *(_cells(k, CLASS_COLUMNS) for k in classes)],
            [17 * mm, 19 * mm, *[(width - 36 * mm) / 9] * 9],
            align_from=2,
        ),
        Spacer(1, 3 * mm),
        Paragraph(f"Each segment ({len(segments)}, in the order driven)", BODY),
    ]
    rows, extra = _elided_rows(
        segments, SEGMENT_COLUMNS, SEGMENT_ROWS_HEAD, SEGMENT_ROWS_TAIL, "segments"
    )
    widths = [8 * mm, 17 * mm, 19 * mm, *[(width - 44 * mm) / 10] * 10]
    return [title, *by_kind, table(rows, widths, align_from=3, extra=extra)]


def _pushes(report: SessionReport, width: float) -> list[Flowable]:
    pushes = report.metrics.pushes
    title = Paragraph(f"Pushes ({len(pushes)}, both sides in time order)", H2)
    if not pushes:
        return [title, Paragraph("No pushes found.", BODY)]
    rows, extra = _elided_rows(pushes, PUSH_COLUMNS, PUSH_ROWS_HEAD, PUSH_ROWS_TAIL, "pushes")
    widths = [12 * mm, 10 * mm, *[(width - 22 * mm) / 11] * 11]
    return [title, table(rows, widths, align_from=1, extra=extra)]


def _events(report: SessionReport, width: float) -> list[Flowable]:
    events = report.events
    faults = {i for i, e in enumerate(events) if e.kind in FAULT_KINDS}
    rows: list[list[Any]] = [["Time [s]", "Clock [UTC]", "Kind", "Message"]]
    extra: list[tuple[Any, ...]] = []
    shown = elided(len(events), EVENT_ROWS_HEAD, EVENT_ROWS_TAIL, faults)
    for k, i in enumerate(shown):
        if i is None:
            extra.append(("SPAN", (0, len(rows)), (-1, len(rows))))
            note = f"… {omitted_count(shown, k)} events omitted here (every fault is listed)."
            rows.append(omitted_row(4, note))
            continue
        e = events[i]
        if i in faults:
            extra += [
                ("BACKGROUND", (0, len(rows)), (-1, len(rows)), FAULT_BG),
                ("FONT", (0, len(rows)), (-1, len(rows)), "Helvetica-Bold", 7.5, 9),
            ]
        style = FAULT_CELL if i in faults else CELL
        clock = (e.at if e.at.tzinfo else e.at.replace(tzinfo=dt.UTC)).astimezone(dt.UTC)
        rows.append(
            [num(e.t_s, 2), clock.strftime("%H:%M:%S"), para(e.kind, style), para(e.message, style)]
        )
    title = Paragraph(
        f"Events and faults ({len(events)}, {len(faults)} fault{'s' * (len(faults) != 1)})", H2
    )
    if not events:
        return [title, Paragraph("No events.", BODY)]
    widths = [16 * mm, 20 * mm, 22 * mm, width - 58 * mm]
    return [
        title,
        table(rows, widths, align_from=99, extra=[("ALIGN", (0, 0), (0, -1), "RIGHT"), *extra]),
    ]


def _story(report: SessionReport, width: float) -> list[Flowable]:
    return [
        *_header(report, width),
        *_headline(report, width),
        *_route_map(report, width),
        *_segments(report, width),
        *_over_time(report, width),
        *_pushes(report, width),
        *_events(report, width),
    ]


def render_session_pdf(report: SessionReport, compress: bool = True) -> bytes:
    """The session's report as an A4 PDF (see the module docstring). ``compress=False``
    leaves the page streams readable, for tests that search the text."""
    buf = io.BytesIO()
    doc = document(buf, f"WheelSim session {report.session.id}", A4, compress)
    doc.subject = f"Session report of patient {report.patient.identifier}"
    footer = (
        f"WheelSim session report · patient {report.patient.identifier} · "
        f"session {report.session.id}"
    )
    doc.build(_story(report, doc.width), canvasmaker=numbered_canvas(footer))
    return buf.getvalue()


# -- the trends page ------------------------------------------------------------------------------


def render_trends_pdf(trends: PatientTrends, compress: bool = True) -> bytes:
    """A patient's trends on one landscape A4 page: who, the figures over session date
    and a table of the latest sessions."""
    buf = io.BytesIO()
    p = trends.patient
    doc = document(buf, f"WheelSim trends of {p.identifier}", landscape(A4), compress)
    pts = trends.points
    story: list[Flowable] = [
        Paragraph("WheelSim patient trends", TITLE),
        Paragraph(
            f"<b>{markup(p.identifier)}</b> · {markup(p.full_name)} · body mass "
            f"{num(p.body_mass_kg)} kg · {len(pts)} analysed session{'s' * (len(pts) != 1)}"
            f" · generated {when(trends.generated_at, seconds=True)}",
            BODY,
        ),
        Spacer(1, 4 * mm),
    ]
    if not pts:
        story.append(Paragraph("No analysed sessions yet.", BODY))
    else:
        story.append(RasterFlowable(plots.trend_panels(pts, width_in=doc.width / 72.0)))
        story.append(Spacer(1, 3 * mm))
        header = [
            "Date\n[UTC]",
            "Session",
            "Scenario",
            "Running\ntime [min]",
            "Distance\n[m]",
            "Push freq.\n[1/min]",
            "Mean peak\nforce [N]",
            "Mean speed\n[m/s]",
            "Peak-force\nsymmetry [%]",
            "Route\ntime [s]",
        ]
        shown = pts[-TREND_ROWS:]
        rows: list[list[Any]] = [header]
        for t in shown:
            title = t.scenario if len(t.scenario) <= 40 else t.scenario[:39] + "…"
            rows.append(
                [
                    when(t.date),
                    str(t.session_id),
                    para(title),
                    num(t.running_s / 60.0),
                    num(t.distance_m),
                    num(t.push_frequency_per_min),
                    num(t.mean_peak_force_n),
                    num(t.mean_speed_mps, 2),
                    num(t.symmetry_peak_force_pct),
                    num(t.route_time_s),
                ]
            )
        widths = [32 * mm, 16 * mm, 60 * mm, *[22.7 * mm] * 7]
        story.append(table(rows, widths, align_from=3))
        if len(pts) > len(shown):
            story.append(
                Paragraph(
                    f"The latest {len(shown)} of {len(pts)} sessions are listed; "
                    "the plots show all of them.",
                    SMALL,
                )
            )
    footer = f"WheelSim patient trends · patient {p.identifier}"
    doc.build(story, canvasmaker=numbered_canvas(footer))
    return buf.getvalue()
