"""The compiled hot path (drivers/native.py): used only when current, and bit-identical.

The build check is tested on a scratch tree; the equivalence test runs the same seeded
simulation here and in a child process forced onto the interpreted sources, and compares
every recorded column bit for bit.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from drivers import native
from drivers.native import MANIFEST_FORMAT, check_build

SUFFIX = importlib.machinery.EXTENSION_SUFFIXES[0]
ROOT = Path(__file__).resolve().parents[2]


def _tree(tmp_path: Path, source: str = "x = 1\n") -> Path:
    (tmp_path / "engine").mkdir()
    (tmp_path / "engine" / "chair.py").write_text(source)
    lib = tmp_path / ".native" / "lib" / "engine"
    lib.mkdir(parents=True)
    (lib / f"chair{SUFFIX}").write_bytes(b"\x7fELF")
    (tmp_path / ".native" / "lib" / f"g__mypyc{SUFFIX}").write_bytes(b"\x7fELF")
    manifest = {
        "format": MANIFEST_FORMAT,
        "ext_suffix": SUFFIX,
        "compiled": {
            "engine.chair": f"lib/engine/chair{SUFFIX}",
            "g__mypyc": f"lib/g__mypyc{SUFFIX}",
        },
        "sources": {"engine/chair.py": hashlib.sha256(source.encode()).hexdigest()},
    }
    (tmp_path / ".native" / "manifest.json").write_text(json.dumps(manifest))
    return tmp_path


def _edit_manifest(root: Path, **changes: object) -> None:
    path = root / ".native" / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest.update(changes)
    path.write_text(json.dumps(manifest))


def test_a_current_build_is_used_with_its_modules_and_library(tmp_path: Path) -> None:
    root = _tree(tmp_path)
    status, files = check_build(root)
    assert status.active, status.detail
    assert status.modules == ("engine.chair",)  # the shared library is not a module
    assert set(files) == {"engine.chair", "g__mypyc"}
    assert files["engine.chair"] == root / ".native" / "lib" / "engine" / f"chair{SUFFIX}"


def test_an_edited_source_makes_the_whole_build_unused(tmp_path: Path) -> None:
    root = _tree(tmp_path)
    (root / "engine" / "chair.py").write_text("x = 2\n")
    status, files = check_build(root)
    assert not status.active
    assert status.detail == "stale: engine/chair.py changed since the build"
    assert files == {}


def test_a_deleted_source_is_stale_too(tmp_path: Path) -> None:
    root = _tree(tmp_path)
    (root / "engine" / "chair.py").unlink()
    status, _ = check_build(root)
    assert status.detail == "stale: engine/chair.py is gone since the build"


def test_no_build_another_interpreter_or_a_bad_manifest_runs_interpreted(tmp_path: Path) -> None:
    assert check_build(tmp_path)[0].detail.startswith("not built")
    root = _tree(tmp_path)
    _edit_manifest(root, ext_suffix=".cpython-312-x86_64-linux-gnu.so")
    status, _ = check_build(root)
    assert not status.active and "cpython-312" in status.detail
    _edit_manifest(root, ext_suffix=SUFFIX, format=99)
    assert check_build(root)[0].detail == "manifest format 99"
    (root / ".native" / "manifest.json").write_text("{not json")
    status, _ = check_build(root)
    assert not status.active and status.detail.startswith("unreadable manifest")


def test_a_missing_compiled_file_is_an_incomplete_build(tmp_path: Path) -> None:
    root = _tree(tmp_path)
    (root / ".native" / "lib" / f"g__mypyc{SUFFIX}").unlink()
    status, _ = check_build(root)
    assert status.detail == f"incomplete build: lib/g__mypyc{SUFFIX} missing"


_CHILD = """
import hashlib, json, sys
import numpy as np
from app.simulation import simulate
from engine.params import SimParams
from engine.rider_profile import load_rider
from engine.scenario import load_scenario
from drivers import native
import engine.chair
res = simulate(SimParams(), load_scenario("ramp_1in12"), load_rider("descent_braking"), 3.0, seed=4)
digest = {k: hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest()
          for k, v in res.recording.columns.items()}
print(json.dumps({"native": native.status().active, "file": engine.chair.__file__,
                  "columns": digest, "fidelity": res.fidelity.to_dict()}))
"""


def _run_child(mode: str) -> dict[str, object]:
    env = dict(os.environ, WHEELSIM_NATIVE=mode)
    out = subprocess.run(
        [sys.executable, "-c", _CHILD],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    result: dict[str, object] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def test_compiled_and_interpreted_runs_agree_bit_for_bit() -> None:
    if not native.status().active:
        pytest.skip(f"compiled build not in use here: {native.status().detail}")
    compiled = _run_child("1")
    interpreted = _run_child("0")
    assert compiled["native"] is True
    assert str(compiled["file"]).endswith(SUFFIX)
    assert interpreted["native"] is False
    assert str(interpreted["file"]).endswith("engine/chair.py")
    assert compiled["columns"] == interpreted["columns"]
    assert compiled["fidelity"] == interpreted["fidelity"]
    assert len(compiled["columns"]) == 16  # type: ignore[arg-type]


def test_the_suite_runs_what_ships_when_ci_requires_it() -> None:
    """CI sets WHEELSIM_NATIVE=require: then this process must run the compiled build."""
    if os.environ.get(native.ENV_VAR, "").lower() != "require":
        pytest.skip("WHEELSIM_NATIVE=require is not set (CI sets it)")
    import engine.chair

    assert native.status().active
    assert engine.chair.__file__ is not None and engine.chair.__file__.endswith(SUFFIX)


def _build_script() -> object:
    spec = importlib.util.spec_from_file_location(
        "build_native", ROOT / "scripts" / "build_native.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_build_hashes_what_the_compiled_code_assumes_and_not_lazy_backends() -> None:
    build = _build_script()
    sources = build.hashed_sources()  # type: ignore[attr-defined]
    for rel in build.COMPILED:  # type: ignore[attr-defined]
        assert rel in sources
    # Imported by compiled modules at module level: their types are assumed compiled-in.
    for rel in ("engine/params.py", "drivers/base.py", "engine/control_design.py"):
        assert rel in sources
    assert "scripts/build_native.py" in sources  # the module list and options
    assert "drivers/native.py" in sources
    # drivers/__init__ opens the serial backend inside a function: not a dependency.
    assert not any(rel.startswith("drivers/serial/") for rel in sources)
