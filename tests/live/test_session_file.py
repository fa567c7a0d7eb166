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


def test_the_serial_rig_defaults_to_a_slower_observer_under_the_sessions_overrides() -> None:
    """RIG_DEFAULTS: 25 Hz on the serial rig (its extra delay), 40 Hz on the sim rig, and a
    session's own override wins over either."""
    from app.engine_host import build_session

    def bandwidth(rig: str, overrides: dict[str, str]) -> float:
        spec = SessionSpec(scenario="flat_corridor", rider=None, overrides=overrides)
        return float(build_session(spec, 1000.0, rig).params.control.observer_bandwidth_hz)

    assert bandwidth("sim", {}) == 40.0
    assert bandwidth("serial", {}) == 25.0
    assert bandwidth("serial", {"control.observer_bandwidth_hz": "32"}) == 32.0
