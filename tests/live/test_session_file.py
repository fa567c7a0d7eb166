"""Session files sent with the engine's ``load`` command are untrusted input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.engine_host import SessionSpec, load_session_file


def write(tmp_path: Path, doc: object) -> str:
    path = tmp_path / "session.json"
    path.write_text(json.dumps(doc))
    return str(path)


def test_a_valid_session_file_loads(tmp_path: Path) -> None:
    spec = load_session_file(write(tmp_path, {"scenario": "ramp_1in12", "rider": None, "seed": 3}))
    assert spec == SessionSpec(scenario="ramp_1in12", rider=None, seed=3)


@pytest.mark.parametrize(
    ("doc", "needle"),
    [
        ([1, 2], "JSON object"),
        ({"scenario": "flat_corridor", "speed": 3}, "unknown keys"),
        ({"scenario": 5}, "scenario and rider"),
        ({"seed": "three"}, "seed must be an integer"),
        ({"overrides": [1]}, "overrides an object"),
    ],
)
def test_bad_session_files_are_refused_with_a_reason(
    tmp_path: Path, doc: object, needle: str
) -> None:
    with pytest.raises(ValueError, match=needle):
        load_session_file(write(tmp_path, doc))
