"""Compile the 1 kHz hot path with mypyc into .native/ (see drivers/native.py).

Usage: .venv/bin/python scripts/build_native.py [--force] [--quiet]

Up to date (every source the manifest lists unchanged, same interpreter): does nothing.
Otherwise rebuilds into .native/ (the compiler's chatter goes to .native/build.log) and
writes the manifest last, so an interrupted build is never used. Exit 0 when the build is
current, 1 when it failed (the app then runs interpreted, about 2.4x slower).
"""

from __future__ import annotations

import argparse
import ast
import importlib.machinery
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NATIVE = ROOT / ".native"
GROUP = "wheelsim_native"

# The modules of one tick (headless and live), in dependency order. Everything they import
# from the project is hashed too: compiled code makes type assumptions about it.
COMPILED = (
    "engine/terrain.py",
    "engine/chair.py",
    "engine/observer.py",
    "engine/speed_control.py",
    "engine/haptics.py",
    "engine/rider.py",
    "engine/headless.py",
    "drivers/sim/plant.py",
)
PACKAGES = ("engine", "drivers")


def module_name(rel: str) -> str:
    return rel.removesuffix(".py").replace("/", ".")


def module_file(name: str) -> Path | None:
    base = ROOT / name.replace(".", "/")
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def project_imports(path: Path) -> set[str]:
    """Project modules (engine.*, drivers.*) that ``path`` imports at module level, and
    their packages (imports inside functions open other backends lazily: not hashed)."""
    found: set[str] = set()
    for node in _module_level(ast.parse(path.read_text(encoding="utf-8")).body):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{alias.name}" for alias in node.names]
        for name in names:
            if name.split(".")[0] in PACKAGES:
                parts = name.split(".")
                found.update(".".join(parts[:i]) for i in range(1, len(parts) + 1))
    return found


def _module_level(body: list[ast.stmt]) -> list[ast.stmt]:
    """Statements run at import: the module's own, and those inside its if/try blocks
    (``if TYPE_CHECKING:``, optional imports), not function or class bodies."""
    out: list[ast.stmt] = []
    for node in body:
        out.append(node)
        if isinstance(node, ast.If):
            out += _module_level(node.body) + _module_level(node.orelse)
        elif isinstance(node, ast.Try):
            out += _module_level(node.body) + _module_level(node.orelse)
            out += _module_level(node.finalbody)
            for handler in node.handlers:
                out += _module_level(handler.body)
    return out


def hashed_sources() -> list[str]:
    """The compiled modules and, transitively, every project module they import."""
    seen: set[Path] = set()
    todo = [ROOT / rel for rel in COMPILED] + [ROOT / "drivers" / "native.py"]
    todo.append(Path(__file__).resolve())  # the module list and build options
    while todo:
        path = todo.pop()
        if path in seen:
            continue
        seen.add(path)
        for name in project_imports(path):
            file = module_file(name)
            if file is not None and file not in seen:
                todo.append(file)
    return sorted(str(p.relative_to(ROOT)) for p in seen)


def current() -> bool:
    from drivers.native import check_build

    status, _ = check_build(ROOT)
    return status.active


def build() -> int:
    from drivers.native import MANIFEST_FORMAT, sha256_file

    if NATIVE.exists():
        shutil.rmtree(NATIVE)
    (NATIVE / "lib").mkdir(parents=True)
    sources = hashed_sources()
    digests = {rel: sha256_file(ROOT / rel) for rel in sources}
    code = (
        "import sys\n"
        "from setuptools import setup\n"
        "from mypyc.build import mypycify\n"
        f"setup(name='wheelsim-native', ext_modules=mypycify({list(COMPILED)!r},"
        f" opt_level='3', group_name={GROUP!r}, target_dir='.native/build'),"
        " script_args=['build_ext', '--build-lib', '.native/lib',"
        " '--build-temp', '.native/build'])\n"
    )
    log = NATIVE / "build.log"
    env = dict(os.environ, WHEELSIM_NATIVE="0")
    with log.open("w", encoding="utf-8") as out:
        proc = subprocess.run(
            [sys.executable, "-c", code], cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, env=env
        )
    if proc.returncode != 0:
        tail = log.read_text(encoding="utf-8", errors="replace").strip().splitlines()[-5:]
        print("build_native: mypyc build failed; last lines of .native/build.log:", file=sys.stderr)
        for line in tail:
            print(f"  {line}", file=sys.stderr)
        return 1
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    compiled: dict[str, str] = {}
    for rel in COMPILED:
        name = module_name(rel)
        file = Path("lib") / (rel.removesuffix(".py") + suffix)
        compiled[name] = str(file)
    compiled[f"{GROUP}__mypyc"] = str(Path("lib") / f"{GROUP}__mypyc{suffix}")
    for name, rel in compiled.items():
        if not (NATIVE / rel).is_file():
            print(f"build_native: the build did not produce {rel} ({name})", file=sys.stderr)
            return 1
    changed = [rel for rel in sources if sha256_file(ROOT / rel) != digests[rel]]
    if changed:
        print(f"build_native: {changed[0]} changed during the build; run it again", file=sys.stderr)
        return 1
    # Only the compiled files are needed at run time; the C sources and objects are not.
    shutil.rmtree(NATIVE / "build", ignore_errors=True)
    manifest = {
        "format": MANIFEST_FORMAT,
        "ext_suffix": suffix,
        "python": sys.version.split()[0],
        "mypy": _mypy_version(),
        "compiled": compiled,
        "sources": digests,
    }
    tmp = NATIVE / "manifest.json.tmp"
    tmp.write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    tmp.replace(NATIVE / "manifest.json")
    return 0


def _mypy_version() -> str:
    from mypy.version import __version__

    return str(__version__)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--force", action="store_true", help="rebuild even when current")
    parser.add_argument("--quiet", action="store_true", help="say nothing when current")
    args = parser.parse_args()
    # This script reads the sources; it must never itself fail on (or load) a build.
    os.environ["WHEELSIM_NATIVE"] = "0"
    sys.path.insert(0, str(ROOT))
    if not args.force and current():
        if not args.quiet:
            print("build_native: the compiled hot path is current", file=sys.stderr)
        return 0
    print(
        f"build_native: compiling {len(COMPILED)} hot-path modules with mypyc (about 30 s)",
        file=sys.stderr,
    )
    t0 = time.monotonic()
    rc = build()
    if rc == 0:
        print(f"build_native: done in {time.monotonic() - t0:.0f} s", file=sys.stderr)
    return rc


if __name__ == "__main__":
    sys.exit(main())
