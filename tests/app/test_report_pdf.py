"""The session and trends PDFs (app.reports.pdf), read back as text.

One synthetic minute of the mixed course is recorded through the real recorder into a
temp SQLite file and reported (``build_session_report``); the PDFs are rendered with
``compress=False``, so the page streams are plain text: each table cell, paragraph and
footer is one text object (``BT … (…) Tj … ET``), which :func:`pdf_strings` reads back in
drawing order. A table row is then a run of consecutive strings. (Text set in the Unicode
fallback font is subset-encoded and not readable this way; the tests look for its font.)
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import re
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import pytest
from reportlab.lib.rl_accel import fp_str

from app.bench_telemetry import record_synthetic_session, synthesise
from app.db.engine import make_engine, make_session_factory
from app.db.models import Base
from app.reports.context import (
    PatientInfo,
    PlotSeries,
    ReportEvent,
    SessionReport,
    build_session_report,
)
from app.reports.pdf import (
    FAULT_BG,
    TREND_ROWS,
    duration,
    elided,
    num,
    render_session_pdf,
    render_trends_pdf,
)
from app.reports.trends import PatientTrends, TrendPoint
from engine.analysis import Push

_STREAM = re.compile(rb"<<(.*?)>>\s*stream\r?\n(.*?)endstream", re.DOTALL)
_TOKEN = re.compile(rb"\(((?:\\.|[^\\)])*)\)|\bBT\b|\bET\b|T\*", re.DOTALL)
_ESCAPE = re.compile(rb"\\([0-7]{1,3}|.)", re.DOTALL)
_SIMPLE = {b"n": b"\n", b"r": b"\r", b"t": b"\t", b"b": b"\b", b"f": b"\f"}


def _unescape(m: re.Match[bytes]) -> bytes:
    code = m.group(1)
    if code[:1].isdigit():
        return bytes([int(code, 8)])
    return _SIMPLE.get(code, code)


def pdf_strings(pdf: bytes) -> list[str]:
    """The text objects (``BT … ET``) of an uncompressed PDF's page streams in drawing
    order, each as one string: a table cell, a paragraph (its lines joined by "\\n") or a
    footer. Standard fonts are WinAnsi-encoded, which is cp1252."""
    out: list[str] = []
    for head, body in _STREAM.findall(pdf):
        if b"/Filter" in head:  # images and embedded fonts, not page text
            continue
        parts: list[bytes] | None = None
        for m in _TOKEN.finditer(body):
            token = m.group(0)
            if token == b"BT":
                parts = []
            elif token == b"ET" and parts is not None:
                out.append(b"".join(parts).strip(b"\n").decode("cp1252", errors="replace"))
                parts = None
            elif parts is not None:
                parts.append(b"\n" if token == b"T*" else _ESCAPE.sub(_unescape, m.group(1)))
    return out


def pages(pdf: bytes) -> int:
    return len(re.findall(rb"/Type /Page\n", pdf))


def contains_run(strings: Sequence[str], run: Sequence[str]) -> bool:
    n = len(run)
    return any(list(strings[i : i + n]) == list(run) for i in range(len(strings) - n + 1))


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SessionReport]:
    path: Path = tmp_path_factory.mktemp("report") / "report.db"
    engine = make_engine(f"sqlite:///{path}")
    Base.metadata.create_all(engine)
    factory = make_session_factory(engine)
    recorded = record_synthetic_session(factory, synthesise(60.0))
    yield build_session_report(factory, recorded.session_id)
    engine.dispose()


@pytest.fixture(scope="module")
def session_pdf(report: SessionReport) -> bytes:
    return render_session_pdf(report, compress=False)


def test_the_session_pdf_is_a_whole_pdf_with_numbered_pages(session_pdf: bytes) -> None:
    assert session_pdf.startswith(b"%PDF-")
    assert session_pdf.rstrip().endswith(b"%%EOF")
    n = pages(session_pdf)
    assert b"/Count %d" % n in session_pdf
    # One minute: the header and headline figures, the map and the segments, the plots
    # and the pushes, at most a fourth page for what does not fit.
    assert 3 <= n <= 4
    strings = pdf_strings(session_pdf)
    assert [s for s in strings if s.startswith("page ")] == [
        f"page {i} of {n}" for i in range(1, n + 1)
    ]
    footer = "WheelSim session report · patient BENCH · session 1"
    assert strings.count(footer) == n


def test_the_compressed_pdf_has_the_same_pages(report: SessionReport, session_pdf: bytes) -> None:
    packed = render_session_pdf(report)
    assert packed.startswith(b"%PDF-") and pages(packed) == pages(session_pdf)
    assert len(packed) < len(session_pdf)
    assert b"(BENCH) Tj" not in packed  # the page streams are deflated
    assert b"DejaVuSans" not in packed  # no text needed the Unicode font


def test_the_header_names_the_patient_session_and_rates(
    report: SessionReport, session_pdf: bytes
) -> None:
    strings = pdf_strings(session_pdf)
    assert "WheelSim session report" in strings
    assert contains_run(strings, ["Identifier", "BENCH"])
    assert contains_run(strings, ["Session", "1"])
    assert contains_run(strings, ["Wheelchair", "none recorded"])
    # 60 s at 1 kHz recorded; analysed at 200 Hz.
    assert contains_run(strings, ["Samples / lost", "60,000 / 0 (0.00 %)"])
    assert contains_run(strings, ["Loop / analysis rate [Hz]", "1000 / 200"])
    assert contains_run(strings, ["Running / recorded", "1 min 00 s / 1 min 00 s"])


def test_the_headline_table_has_each_sides_push_count(
    report: SessionReport, session_pdf: bytes
) -> None:
    m = report.metrics
    assert m.left.push_count > 10 and m.right.push_count > 10
    strings = pdf_strings(session_pdf)
    row = ["Pushes [count]", str(m.left.push_count), str(m.right.push_count)]
    assert contains_run(strings, [*row, num(m.symmetry.push_count_pct)])
    freq = [num(m.left.push_frequency_per_min), num(m.right.push_frequency_per_min)]
    # pushes per minute of running time: one minute, so the counts themselves
    assert freq == [f"{m.left.push_count:.1f}", f"{m.right.push_count:.1f}"]
    assert contains_run(strings, ["Push frequency [1/min]", *freq])
    assert contains_run(strings, ["Distance [m]", num(m.distance_m)])


def test_every_push_is_listed_when_there_are_at_most_sixty(report: SessionReport) -> None:
    # The first 60 of the rider's pushes (it pushes more often in some minutes than others).
    pushes = report.metrics.pushes[:60]
    sixty = dataclasses.replace(report, metrics=dataclasses.replace(report.metrics, pushes=pushes))
    strings = pdf_strings(render_session_pdf(sixty, compress=False))
    assert f"Pushes ({len(pushes)}, both sides in time order)" in strings
    for p in pushes:
        assert contains_run(strings, [p.side, str(p.number), f"{p.start_s:.2f}"])
    assert not any("omitted" in s for s in strings)


def test_every_route_segment_is_a_row(report: SessionReport, session_pdf: bytes) -> None:
    segments = report.metrics.segments
    assert len(segments) >= 3  # level tile, then the ramp's pavement
    strings = pdf_strings(session_pdf)
    for g in segments:
        cells = [
            str(g.number),
            g.slope,
            g.surface,
            num(g.mean_grade_pct),
            num(g.mean_cross_slope_pct),
        ]
        tail = [num(g.work_right_j), str(g.pushes_left), str(g.pushes_right)]
        assert contains_run(strings, [*cells, num(g.start_s), num(g.duration_s)])
        assert contains_run(strings, tail)
    assert sum(g.pushes_left + g.pushes_right for g in segments) == len(report.metrics.pushes)


def _push(side: str, number: int) -> Push:
    start = 2.0 * number + (0.5 if side == "right" else 0.0)
    return Push(
        side, number, start, start + 0.4, 0.4, 1.6, 2.0, 80.0, 50.0, 60.0, 30.0, 12.0, -0.1, 0.62
    )


@pytest.fixture(scope="module")
def odd_pdf(report: SessionReport) -> bytes:
    """A report with markup in the patient's name and notes, a name outside Windows-1252,
    faults among its events, 150 pushes and no built scenario."""
    pushes = tuple(
        sorted(
            (_push(s, k) for s in ("left", "right") for k in range(1, 76)), key=lambda p: p.start_s
        )
    )
    at = dt.datetime(2026, 3, 4, 10, 0, tzinfo=dt.UTC)

    def gap(k: int) -> ReportEvent:
        return ReportEvent(at, 0.1 * k, "telemetry", f"gap {k}")

    # 250 events: the first and last 100 are listed, and the two faults between them.
    events = (
        ReportEvent(at, 0.0, "state", "engine running"),
        *(gap(k) for k in range(1, 120)),
        ReportEvent(at, 12.5, "fault", "overcurrent <left> & brake"),
        ReportEvent(at, 13.0, "estop", "E-STOP by kim"),
        *(gap(k) for k in range(122, 249)),
        ReportEvent(at, None, "note", "after the last sample"),
    )
    odd = dataclasses.replace(
        report,
        patient=PatientInfo(1, "P<1>&", "Ann <b>& Łukasz", 70.0),
        session=dataclasses.replace(report.session, notes="left < right & tired\nsecond line"),
        metrics=dataclasses.replace(report.metrics, pushes=pushes),
        events=events,
        terrain_scenario=None,
    )
    return render_session_pdf(odd, compress=False)


def test_markup_in_names_and_notes_is_shown_as_written(odd_pdf: bytes) -> None:
    strings = pdf_strings(odd_pdf)
    assert contains_run(strings, ["Identifier", "P<1>&"])
    # "Ł" is in the Unicode font: a subset code, not readable here
    assert any(s.startswith("Ann <b>& ") and s.endswith("ukasz") for s in strings)
    assert "left < right & tired\nsecond line" in {s.removeprefix("Notes: ") for s in strings}
    assert b"/BaseFont /AAAAAA+DejaVuSans" in odd_pdf  # embedded for the "Ł" only
    assert "WheelSim session report · patient P<1>& · session 1" in strings


def test_faults_are_highlighted_and_kept_among_many_events(odd_pdf: bytes) -> None:
    strings = pdf_strings(odd_pdf)
    assert "Events and faults (250, 2 faults)" in strings
    assert contains_run(strings, ["0.00", "10:00:00", "state", "engine running"])
    assert contains_run(strings, ["9.90", "10:00:00", "telemetry", "gap 99"])
    assert "… 20 events omitted here (every fault is listed)." in strings  # 100 … 119
    assert contains_run(strings, ["12.50", "10:00:00", "fault", "overcurrent <left> & brake"])
    assert contains_run(strings, ["13.00", "10:00:00", "estop", "E-STOP by kim"])
    assert "… 28 events omitted here (every fault is listed)." in strings  # 122 … 149
    assert "gap 149" not in strings and "gap 150" in strings
    assert contains_run(strings, ["—", "10:00:00", "note", "after the last sample"])
    fill = fp_str(*FAULT_BG.rgb()).encode() + b" rg"
    assert odd_pdf.count(fill) == 2  # the fault's and the e-stop's rows


def test_more_than_sixty_pushes_lists_the_first_and_last_thirty(odd_pdf: bytes) -> None:
    strings = pdf_strings(odd_pdf)
    assert "… 90 pushes omitted here; the pushes CSV has all 150." in strings
    shown = [k for k in range(1, 76) if contains_run(strings, ["left", str(k), f"{2.0 * k:.2f}"])]
    shown += [
        k for k in range(1, 76) if contains_run(strings, ["right", str(k), f"{2.0 * k + 0.5:.2f}"])
    ]
    # time order alternates left 1, right 1, left 2, …: the first 30 are 15 of each side
    assert sorted(shown) == sorted([*range(1, 16), *range(61, 76)] * 2)


def test_a_scenario_that_no_longer_builds_leaves_only_the_trajectory(odd_pdf: bytes) -> None:
    strings = pdf_strings(odd_pdf)
    assert "The scenario no longer builds: no terrain or route, only the trajectory." in strings


def test_a_session_without_running_time_still_renders(report: SessionReport) -> None:
    """Stopped during homing: no samples to plot, no segments, pushes or events."""
    empty = np.zeros(0)
    series = PlotSeries(*[empty] * len(dataclasses.fields(PlotSeries)))
    metrics = dataclasses.replace(report.metrics, segments=(), pushes=())
    bare = dataclasses.replace(report, series=series, metrics=metrics, events=())
    strings = pdf_strings(render_session_pdf(bare, compress=False))
    assert "No running time: no segments." in strings
    assert "No pushes found." in strings and "No events." in strings


def _point(k: int, **changes: object) -> TrendPoint:
    base = TrendPoint(
        session_id=10 + k,
        date=dt.datetime(2026, 1, 5 + 7 * k, 9, 30, tzinfo=dt.UTC),
        scenario="Mixed course",
        state="completed",
        running_s=600.0 + 60.0 * k,
        distance_m=500.0 + 10.0 * k,
        mean_speed_mps=1.1 + 0.05 * k,
        peak_speed_mps=2.0,
        push_frequency_per_min=30.0 - k,
        mean_peak_force_n=80.0 + k,
        symmetry_peak_force_pct=12.0 - 4.0 * k,
        symmetry_push_count_pct=5.0,
        route_time_s=300.0 - 10.0 * k,
        fidelity_rms_pct=0.5,
    )
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


PATIENT = PatientInfo(7, "P-007", "Bo <Bee> & Co", 68.0)


def test_trends_without_sessions_say_so() -> None:
    pdf = render_trends_pdf(PatientTrends(PATIENT, ()), compress=False)
    assert pdf.startswith(b"%PDF-") and pages(pdf) == 1
    strings = pdf_strings(pdf)
    assert "No analysed sessions yet." in strings
    assert any("Bo <Bee> & Co" in s and "0 analysed sessions" in s for s in strings)


def test_trends_of_one_session_with_missing_figures() -> None:
    point = _point(0, mean_peak_force_n=None, route_time_s=None, symmetry_peak_force_pct=None)
    pdf = render_trends_pdf(PatientTrends(PATIENT, (point,)), compress=False)
    assert pages(pdf) == 1
    strings = pdf_strings(pdf)
    row = [
        "2026-01-05 09:30 UTC",
        "10",
        "Mixed course",
        "10.0",
        "500.0",
        "30.0",
        "—",
        "1.10",
        "—",
        "—",
    ]
    assert contains_run(strings, row)


def test_trends_of_three_sessions_list_them_oldest_first() -> None:
    points = (_point(0), _point(1, scenario="Ramp <steep> & long"), _point(2))
    pdf = render_trends_pdf(PatientTrends(PATIENT, points), compress=False)
    assert pages(pdf) == 1
    strings = pdf_strings(pdf)
    dates = [s for s in strings if s.startswith("2026-01-") and s.endswith("UTC")]
    assert dates == ["2026-01-05 09:30 UTC", "2026-01-12 09:30 UTC", "2026-01-19 09:30 UTC"]
    assert contains_run(strings, ["2026-01-12 09:30 UTC", "11", "Ramp <steep> & long", "11.0"])
    assert contains_run(
        strings,
        [
            "2026-01-19 09:30 UTC",
            "12",
            "Mixed course",
            "12.0",
            "520.0",
            "28.0",
            "82.0",
            "1.20",
            "4.0",
            "280.0",
        ],
    )


def test_trends_of_many_sessions_stay_on_one_page() -> None:
    points = tuple(_point(k % 4, session_id=100 + k) for k in range(30))
    pdf = render_trends_pdf(PatientTrends(PATIENT, points), compress=False)
    assert pages(pdf) == 1
    strings = pdf_strings(pdf)
    assert (
        f"The latest {TREND_ROWS} of 30 sessions are listed; the plots show all of them." in strings
    )
    assert "129" in strings and "111" not in strings


def test_number_formats() -> None:
    assert [num(None), num(float("nan")), num(-0.04), num(2.345, 2), num(7, 0)] == [
        "—",
        "—",
        "0.0",
        "2.35",
        "7",
    ]
    assert [duration(None), duration(42.04), duration(185.0), duration(3725.0)] == [
        "—",
        "42.0 s",
        "3 min 05 s",
        "1 h 02 min",
    ]


def test_elided_keeps_both_ends_and_what_is_asked() -> None:
    assert elided(4, 2, 2) == [0, 1, 2, 3]
    assert elided(10, 2, 2, {5}) == [0, 1, None, 5, None, 8, 9]
    assert elided(10, 2, 2, {2}) == [0, 1, 2, None, 8, 9]
