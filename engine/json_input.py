"""JSON from outside (scenario, rider and session files): bounded in size and depth.

A 5 000-level object or a 100 000-level array crashed the loaders with a
``RecursionError`` traceback, and nothing bounded a file's size (10 MB took 8–9 s to
load). Every file the project reads goes through :func:`read_json_file`: too large, too
deep, not UTF-8 or not JSON is one clear error of the caller's own type.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

MAX_FILE_BYTES = 4 << 20
"""4 MiB: the built-in scenarios and riders are under 2 kB; a route of 10 000 segments is
about 1 MB."""
MAX_DEPTH = 32
"""Nesting levels of objects and arrays: the deepest format (a scenario's segments with
their surfaces) needs 4."""


def depth_of(doc: Any) -> int:
    """How many levels of objects and arrays ``doc`` nests (0 for a number or string);
    iterative, so it cannot itself run out of stack."""
    deepest = 0
    stack: list[tuple[Any, int]] = [(doc, 0)]
    while stack:
        node, depth = stack.pop()
        if isinstance(node, dict):
            children: Any = node.values()
        elif isinstance(node, list):
            children = node
        else:
            continue
        depth += 1
        deepest = max(deepest, depth)
        if depth > MAX_DEPTH:
            break
        stack.extend((child, depth) for child in children)
    return deepest


def parse_json_text(text: str, where: str, error: type[Exception]) -> Any:
    """``text`` decoded; raises ``error(message)`` naming ``where`` on any problem."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(
            f"{where}: invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}"
        ) from None
    except RecursionError:
        raise error(f"{where}: nested more than {MAX_DEPTH} levels deep") from None
    if depth_of(doc) > MAX_DEPTH:
        raise error(f"{where}: nested more than {MAX_DEPTH} levels deep")
    return doc


def read_json_file(path: Path, error: type[Exception], where: str | None = None) -> Any:
    """The JSON document in ``path``, at most :data:`MAX_FILE_BYTES` and :data:`MAX_DEPTH`."""
    shown = where if where is not None else str(path)
    try:
        with path.open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise error(f"{shown}: cannot read: {exc.strerror or exc}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise error(f"{shown}: larger than {MAX_FILE_BYTES} bytes (the limit for a JSON file)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise error(f"{shown}: not UTF-8 text") from None
    return parse_json_text(text, shown, error)
