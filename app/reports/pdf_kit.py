"""Reportlab building blocks for WheelSim's PDFs: page styles and colours, the fonts (the
PDF standard fonts for Windows-1252 text, DejaVu Sans from matplotlib for any other
characters, so a name is never shown as black squares), escaping of free text for
reportlab's paragraph markup (:func:`markup`), number and time formatting ("—" for a
missing value), tables with a header row, key–value tables, elision of long tables
(:func:`elided`), raster figures, page numbers and the A4 document. No report content:
:mod:`app.reports.pdf` lays out the pages.
"""

from __future__ import annotations

import datetime as dt
import io
import itertools
import math
from collections.abc import Sequence
from functools import cache
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

import matplotlib
from PIL import Image
from reportlab import rl_config
from reportlab.lib import colors
from reportlab.lib.styles import ParagraphStyle, getSampleStyleSheet
from reportlab.lib.units import mm
from reportlab.lib.utils import ImageReader
from reportlab.pdfbase import pdfmetrics
from reportlab.pdfbase.ttfonts import TTFont
from reportlab.pdfgen.canvas import Canvas
from reportlab.platypus import (
    Flowable,
    Paragraph,
    SimpleDocTemplate,
    Table,
    TableStyle,
)

from app.reports import plots

# Binary streams, not ASCII85: without reportlab's optional C accelerator (rl_accel, not a
# dependency) its pure-Python ASCII85 encoder took 0.1–0.3 s per report for the two
# figures, as long as drawing them; binary streams are what every PDF reader expects.
# Only this module uses reportlab.
rl_config.useA85 = 0

DASH = "—"
PUSH_ROWS_HEAD = PUSH_ROWS_TAIL = 30
EVENT_ROWS_HEAD = EVENT_ROWS_TAIL = 100
TREND_ROWS = 18
"""Sessions listed on the trends page (the latest ones); the plots show all."""
UNICODE_FONT = "WheelSimSans"
FAULT_KINDS = ("fault", "estop")

_base = getSampleStyleSheet()
BODY = ParagraphStyle("body", parent=_base["BodyText"], fontSize=9, leading=11.5)
SMALL = ParagraphStyle("small", parent=BODY, fontSize=7.5, leading=9.5, textColor="#444444")
CELL = ParagraphStyle("cell", parent=BODY, fontSize=7.5, leading=9)
FAULT_CELL = ParagraphStyle("fault_cell", parent=CELL, fontName="Helvetica-Bold")
TITLE = ParagraphStyle("title", parent=_base["Title"], alignment=0, fontSize=18, spaceAfter=2)
H2 = ParagraphStyle("h2", parent=_base["Heading2"], fontSize=12, spaceBefore=8, spaceAfter=4)
GRID = colors.HexColor("#b0b0b0")
HEAD_BG = colors.HexColor("#e8e8e8")
STRIPE = colors.HexColor("#f6f6f6")
FAULT_BG = colors.HexColor("#fbd5d0")


# -- text -----------------------------------------------------------------------------------


@cache
def _unicode_font() -> str:
    ttf = Path(matplotlib.get_data_path()) / "fonts" / "ttf"
    pdfmetrics.registerFont(TTFont(UNICODE_FONT, str(ttf / "DejaVuSans.ttf")))
    pdfmetrics.registerFont(TTFont(UNICODE_FONT + "-Bold", str(ttf / "DejaVuSans-Bold.ttf")))
    pdfmetrics.registerFontFamily(
        UNICODE_FONT,
        normal=UNICODE_FONT,
        bold=UNICODE_FONT + "-Bold",
        italic=UNICODE_FONT,
        boldItalic=UNICODE_FONT + "-Bold",
    )
    return UNICODE_FONT


def _standard(ch: str) -> bool:
    try:
        ch.encode("cp1252")
    except UnicodeEncodeError:
        return False
    return True


def markup(text: str) -> str:
    """``text`` as reportlab paragraph markup: ``&``, ``<`` and ``>`` escaped, line breaks
    kept, and runs of characters outside Windows-1252 set in a Unicode font."""
    out: list[str] = []
    for plain, run in itertools.groupby(text, key=_standard):
        s = escape("".join(run)).replace("\r\n", "\n").replace("\n", "<br/>")
        out.append(s if plain else f'<font name="{_unicode_font()}">{s}</font>')
    return "".join(out)


def para(text: str, style: ParagraphStyle = CELL) -> Paragraph:
    return Paragraph(markup(text), style)


def text(value: str) -> str | Paragraph:
    """A table cell's short text: a plain string (drawn as is, far cheaper than a paragraph,
    and never parsed as markup) unless it needs the Unicode font; free text that may be long
    should be a :func:`para`, which wraps."""
    return value if all(map(_standard, value)) else para(value)


def num(value: float | int | None, digits: int = 1) -> str:
    """``value`` with ``digits`` decimals; "—" for None or a non-finite number."""
    if value is None or not math.isfinite(value):
        return DASH
    s = f"{value:.{digits}f}"
    return s[1:] if s.startswith("-") and float(s) == 0.0 else s  # no "-0.0"


def duration(seconds: float | None) -> str:
    """Seconds as "1 h 02 min", "3 min 05 s" or "42.0 s"; "—" for None."""
    if seconds is None or not math.isfinite(seconds):
        return DASH
    if round(seconds, 1) < 60.0:  # 59.99 s is "1 min 00 s", as its minutes would say
        return f"{seconds:.1f} s"
    total = round(seconds)
    h, rest = divmod(total, 3600)
    m, s = divmod(rest, 60)
    return f"{h} h {m:02d} min" if h else f"{m} min {s:02d} s"


def when(t: dt.datetime | None, seconds: bool = False) -> str:
    """A time in UTC (a naive time is taken as UTC, as the database stores it)."""
    if t is None:
        return DASH
    utc = (t if t.tzinfo else t.replace(tzinfo=dt.UTC)).astimezone(dt.UTC)
    return utc.strftime("%Y-%m-%d %H:%M:%S UTC" if seconds else "%Y-%m-%d %H:%M UTC")


# -- layout pieces ----------------------------------------------------------------------------


class RasterFlowable(Flowable):  # type: ignore[misc]  # reportlab is untyped
    """An RGB image drawn at its physical size (``dpi``), narrowed to the frame if wider."""

    def __init__(self, image: Image.Image, dpi: float = plots.DPI) -> None:
        super().__init__()
        self.image = image
        self.natural = (image.width * 72.0 / dpi, image.height * 72.0 / dpi)

    def wrap(self, availWidth: float, availHeight: float) -> tuple[float, float]:
        w, h = self.natural
        scale = min(1.0, availWidth / w)
        self.width, self.height = w * scale, h * scale
        return self.width, self.height

    def draw(self) -> None:
        self.canv.drawImage(ImageReader(self.image), 0, 0, self.width, self.height)


def numbered_canvas(footer: str) -> type[Canvas]:
    """A canvas that holds its pages back until the end, to write "page i of n"."""

    class NumberedCanvas(Canvas):  # type: ignore[misc]
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self._pages: list[dict[str, Any]] = []

        def showPage(self) -> None:
            self._pages.append(dict(self.__dict__))
            self._startPage()

        def save(self) -> None:
            for i, state in enumerate(self._pages, start=1):
                self.__dict__.update(state)
                self.setFont("Helvetica" if all(map(_standard, footer)) else _unicode_font(), 7.5)
                self.setFillColor(colors.HexColor("#555555"))
                width = self._pagesize[0]
                self.drawString(15 * mm, 9 * mm, footer)
                self.drawRightString(width - 15 * mm, 9 * mm, f"page {i} of {len(self._pages)}")
                super().showPage()
            super().save()

    return NumberedCanvas


def table(
    rows: Sequence[Sequence[Any]],
    widths: Sequence[float] | None = None,
    header: bool = True,
    align_from: int = 1,
    extra: Sequence[tuple[Any, ...]] = (),
) -> Table:
    """A grid table: 7.5 pt, a grey header row repeated on each page, striped rows,
    columns from ``align_from`` on right-aligned (numbers)."""
    style: list[tuple[Any, ...]] = [
        ("FONT", (0, 0), (-1, -1), "Helvetica", 7.5, 9),
        ("GRID", (0, 0), (-1, -1), 0.25, GRID),
        ("VALIGN", (0, 0), (-1, -1), "MIDDLE"),
        ("TOPPADDING", (0, 0), (-1, -1), 1.5),
        ("LEFTPADDING", (0, 0), (-1, -1), 3),
        ("RIGHTPADDING", (0, 0), (-1, -1), 3),
        ("BOTTOMPADDING", (0, 0), (-1, -1), 1.5),
        ("ALIGN", (align_from, 0), (-1, -1), "RIGHT"),
    ]
    if header:
        style += [
            ("FONT", (0, 0), (-1, 0), "Helvetica-Bold", 7.5, 9),
            ("BACKGROUND", (0, 0), (-1, 0), HEAD_BG),
            ("ROWBACKGROUNDS", (0, 1), (-1, -1), [colors.white, STRIPE]),
            ("VALIGN", (0, 0), (-1, 0), "BOTTOM"),
        ]
    t = Table(rows, colWidths=widths, repeatRows=1 if header else 0, hAlign="LEFT")
    t.setStyle(TableStyle([*style, *extra]))
    return t


def kv_table(title: str, pairs: Sequence[tuple[str, Any]], width: float) -> Table:
    """A titled two-column table of labels and values."""
    rows: list[list[Any]] = [[title, ""], *[[k, v] for k, v in pairs]]
    return table(
        rows,
        widths=(0.42 * width, 0.58 * width),
        align_from=99,
        extra=(("SPAN", (0, 0), (-1, 0)), ("ROWBACKGROUNDS", (0, 1), (-1, -1), [colors.white])),
    )


def elided(n: int, head: int, tail: int, keep: set[int] | None = None) -> list[int | None]:
    """Indices ``0 … n-1`` to show: the first ``head``, the last ``tail`` and every index in
    ``keep``, with ``None`` wherever a run of indices is left out."""
    if n <= head + tail:
        return list(range(n))
    shown = sorted({*range(head), *range(n - tail, n), *(keep or ())})
    out: list[int | None] = []
    for a, b in itertools.pairwise([-1, *shown]):
        if b - a > 1:
            out.append(None)
        out.append(b)
    return out


def omitted_count(shown: Sequence[int | None], k: int) -> int:
    """How many indices the ``None`` at ``shown[k]`` stands for."""
    before, after = shown[k - 1], shown[k + 1]
    assert before is not None and after is not None  # elided() never puts two None together
    return after - before - 1


def omitted_row(width: int, text: str) -> list[Any]:
    return [para(text, SMALL), *[""] * (width - 1)]


def document(
    buf: io.BytesIO, report_title: str, pagesize: tuple[float, float], compress: bool
) -> SimpleDocTemplate:
    return SimpleDocTemplate(
        buf,
        pagesize=pagesize,
        leftMargin=15 * mm,
        rightMargin=15 * mm,
        topMargin=14 * mm,
        bottomMargin=16 * mm,
        title=report_title,
        author="WheelSim",
        creator="WheelSim",
        pageCompression=1 if compress else 0,
    )


# -- the session report -------------------------------------------------------------------------
