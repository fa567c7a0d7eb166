"""The scenario library as the clinic sees it: built-ins synced from the engine's library
(read-only), clinician-authored ones validated on upload.

Validation is the engine's own parser (every field checked, one message naming it) plus the
platform's limits: a route steeper along or across than the platform can tilt is refused at
upload, not clipped during a session — a clinician should learn it before the patient sits
in the chair. Built scenarios are cached by (name, updated_at): building rasterises terrain.
"""

from __future__ import annotations

import functools
import json
import math
import re
from pathlib import Path
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import Scenario as ScenarioRow
from engine.scenario import Scenario, builtin_scenario_names, load_scenario, parse_scenario
from engine.scenario_parse import ScenarioError

PLATFORM_TILT_LIMIT_DEG = 9.5
"""The platform's usable tilt [°] (WheelSims D-Box: ±9.5°; the safety fault is at 10°)."""
PLATFORM_GRADE_LIMIT_PCT = 100.0 * math.tan(math.radians(PLATFORM_TILT_LIMIT_DEG))


class ScenarioRejected(ValueError):
    """An uploaded scenario that the engine or the platform cannot run; names the field."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


_PATH = re.compile(r"^[A-Za-z_][\w.\[\]]*")


def error_path(message: str) -> list[str]:
    """The field path at the head of an engine message, as a ``loc`` list:
    ``terrain.segments[1].grade_pct = 40 is out of range…`` → terrain, segments, 1,
    grade_pct; a message that names no field gives an empty path (the whole document)."""
    head = _PATH.match(message)
    if head is None:
        return []
    return re.findall(r"[A-Za-z_]\w*|\d+", head.group(0))


def build_document(doc: dict[str, Any], name: str) -> Scenario:
    """Parse and build ``doc``; raises :class:`ScenarioRejected` naming the bad field."""
    try:
        scenario = parse_scenario(doc, name)
    except ScenarioError as exc:
        text = str(exc)
        raise ScenarioRejected(".".join(["document", *error_path(text)]), text) from None
    limit = PLATFORM_GRADE_LIMIT_PCT
    if scenario.max_grade_pct > limit:
        raise ScenarioRejected(
            "document.terrain",
            f"grade along the route reaches {scenario.max_grade_pct:.1f} %: the platform shows "
            f"at most {limit:.1f} % (±{PLATFORM_TILT_LIMIT_DEG:g}°)",
        )
    if scenario.max_cross_slope_pct > limit:
        raise ScenarioRejected(
            "document.terrain",
            f"cross-slope reaches {scenario.max_cross_slope_pct:.1f} %: the platform shows at "
            f"most {limit:.1f} % (±{PLATFORM_TILT_LIMIT_DEG:g}°)",
        )
    return scenario


@functools.lru_cache(maxsize=32)
def _built(name: str, builtin: bool, stamp: str, doc_json: str) -> Scenario:
    if builtin:
        return load_scenario(name)
    return parse_scenario(json.loads(doc_json), name)


def built(row: ScenarioRow) -> Scenario:
    return _built(row.name, row.builtin, row.updated_at.isoformat(), json.dumps(row.document))


def sync_builtins(db: Session) -> int:
    """Insert or refresh the engine's built-in scenarios; returns how many are there."""
    names = builtin_scenario_names()
    existing = {r.name: r for r in db.scalars(select(ScenarioRow).where(ScenarioRow.builtin))}
    for name in names:
        sc = load_scenario(name)
        row = existing.get(name)
        if row is None:
            clash = db.scalar(select(ScenarioRow).where(ScenarioRow.name == name))
            if clash is not None:  # an authored scenario took a built-in's name: keep it
                continue
            db.add(
                ScenarioRow(
                    name=name,
                    title=sc.title,
                    description=sc.description,
                    builtin=True,
                    document=sc.source,
                )
            )
        elif row.document != sc.source:
            row.document = sc.source
            row.title, row.description = sc.title, sc.description
    db.commit()
    return len(names)


def public_view(row: ScenarioRow, detail: bool = False) -> dict[str, Any]:
    sc = built(row)
    out: dict[str, Any] = {
        "id": row.id,
        "name": row.name,
        "title": row.title,
        "description": row.description,
        "builtin": row.builtin,
        "length_m": round(sc.length_m, 3),
        "max_grade_pct": round(sc.max_grade_pct, 3),
        "max_cross_slope_pct": round(sc.max_cross_slope_pct, 3),
        "surfaces": list(sc.terrain.surface_names),
        "goals": [
            {"name": g.name, "x_m": g.x_m, "y_m": g.y_m, "radius_m": g.radius_m} for g in sc.goals
        ],
        "default_rider": sc.default_rider,
        "created_at": row.created_at,
        "updated_at": row.updated_at,
    }
    if detail:
        out["document"] = row.document
        out["route_xy_m"] = [(round(x, 3), round(y, 3)) for x, y in sc.route_xy_m]
    return out


def engine_reference(row: ScenarioRow, data_dir: Path) -> str:
    """What the engine's ``load_scenario`` takes: a built-in's name, or a file we write."""
    if row.builtin:
        return row.name
    folder = data_dir / "scenarios"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{row.id}.json"
    path.write_text(json.dumps(row.document), encoding="utf-8")
    return str(path)
