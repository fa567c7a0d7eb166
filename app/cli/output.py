"""Output helpers: JSON for machines, rich tables for people, a progress bar on terminals."""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table


def _clean(value: Any) -> Any:
    """JSON has no inf/nan: write them as null rather than producing invalid JSON."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def print_json(data: Any) -> None:
    sys.stdout.write(json.dumps(_clean(data), indent=2, default=str) + "\n")


def fmt(value: Any) -> str:
    if isinstance(value, float):
        if not math.isfinite(value):
            return "—"
        return f"{value:.4g}" if abs(value) < 1e5 else f"{value:.3e}"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return str(value)


def print_table(title: str, columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    # Escaped: units in brackets ("[m/s]") would otherwise be read as rich markup.
    table = Table(title=escape(title), title_justify="left")
    for col in columns:
        table.add_column(escape(col))
    for row in rows:
        table.add_row(*(escape(fmt(v)) for v in row))
    # Off a terminal (pipes, CI logs) rich would wrap to 80 columns; give it room.
    Console(width=None if sys.stdout.isatty() else 160).print(table)


@contextmanager
def progress_bar(label: str, enabled: bool) -> Iterator[Callable[[float], None] | None]:
    """Yields a callback taking the done fraction, or None when not on a terminal."""
    if not enabled or not sys.stderr.isatty():
        yield None
        return
    with Progress(
        TextColumn(label),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
    ) as prog:
        task = prog.add_task(label, total=1.0)

        def update(fraction: float) -> None:
            prog.update(task, completed=fraction)

        yield update
