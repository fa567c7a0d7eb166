"""Use the mypyc-compiled hot path when it was built from these very sources.

The 1 kHz tick (virtual chair, observer, speed controllers, haptics, rider, terrain lookup,
sim rig plant, headless loop) is plain typed Python. ``scripts/build_native.py`` (run by
``scripts/setup.sh``) compiles those modules with mypyc into ``.native/`` beside the
packages, with a manifest of the SHA-256 of every source they were built from. On the
first import of ``engine`` or ``drivers``, :func:`install` reads the manifest and, only if
every listed source is byte-identical and the build is for this interpreter, puts one
import finder ahead of the others that loads exactly those modules from their compiled
files — all of them or none (compiled modules call each other directly, so a mix of
compiled and edited sources must never load). Otherwise everything runs interpreted, with
the same results bit for bit (tested), about 2.4× slower.

``WHEELSIM_NATIVE``: ``0`` forces the interpreted sources; ``require`` makes an import of
``engine`` or ``drivers`` fail with the reason when the compiled build cannot be used (CI
sets it, so the suite tests what ships); anything else (the default) uses the build when
it is current and says why not in :func:`status`.
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

ENV_VAR = "WHEELSIM_NATIVE"
MANIFEST_FORMAT = 1
ROOT = Path(__file__).resolve().parent.parent
"""The directory holding the ``engine`` and ``drivers`` packages (the checkout)."""
NATIVE_DIR_NAME = ".native"


@dataclass(frozen=True)
class NativeStatus:
    """Whether the compiled hot path is in use, and why (not)."""

    active: bool
    detail: str
    modules: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, object]:
        return {"active": self.active, "detail": self.detail, "modules": list(self.modules)}


class NativeUnavailable(ImportError):
    """``WHEELSIM_NATIVE=require`` and the compiled build cannot be used."""


def sha256_file(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


class _CompiledFinder(importlib.abc.MetaPathFinder):
    """Finds exactly the compiled modules of the manifest, each at its extension file."""

    def __init__(self, files: dict[str, Path]) -> None:
        self.files = files

    def find_spec(
        self,
        fullname: str,
        path: Sequence[str] | None,
        target: ModuleType | None = None,
    ) -> importlib.machinery.ModuleSpec | None:
        file = self.files.get(fullname)
        if file is None:
            return None
        loader = importlib.machinery.ExtensionFileLoader(fullname, str(file))
        return importlib.util.spec_from_file_location(fullname, file, loader=loader)


def check_build(root: Path) -> tuple[NativeStatus, dict[str, Path]]:
    """Read ``root/.native/manifest.json`` and compare it with the sources under ``root``.

    Returns the status and, when usable, module name → compiled file (the compiled
    modules and their shared library). Never raises for a missing or malformed build.
    """
    native = root / NATIVE_DIR_NAME
    manifest_path = native / "manifest.json"
    if not manifest_path.is_file():
        return NativeStatus(False, "not built (scripts/setup.sh builds it)"), {}
    try:
        manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
        if manifest.get("format") != MANIFEST_FORMAT:
            return NativeStatus(False, f"manifest format {manifest.get('format')!r}"), {}
        suffix = str(manifest["ext_suffix"])
        compiled = {str(k): str(v) for k, v in dict(manifest["compiled"]).items()}
        sources = {str(k): str(v) for k, v in dict(manifest["sources"]).items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        return NativeStatus(False, f"unreadable manifest ({exc})"), {}
    here = importlib.machinery.EXTENSION_SUFFIXES[0]
    if suffix != here:
        return NativeStatus(False, f"built for {suffix}, this interpreter loads {here}"), {}
    for rel, digest in sorted(sources.items()):
        src = root / rel
        if not src.is_file():
            return NativeStatus(False, f"stale: {rel} is gone since the build"), {}
        try:
            current = sha256_file(src)
        except OSError as exc:
            return NativeStatus(False, f"stale: {rel} unreadable ({exc})"), {}
        if current != digest:
            return NativeStatus(False, f"stale: {rel} changed since the build"), {}
    files: dict[str, Path] = {}
    for name, rel in compiled.items():
        file = native / rel
        if not file.is_file():
            return NativeStatus(False, f"incomplete build: {rel} missing"), {}
        files[name] = file
    modules = tuple(sorted(n for n in files if not n.endswith("__mypyc")))
    detail = f"mypyc build of {len(modules)} modules in use"
    return NativeStatus(True, detail, modules), files


_status: NativeStatus | None = None


def _load_library(finder: _CompiledFinder, status: NativeStatus) -> NativeStatus:
    """Load the build's shared library now, so a file that will not load (another ABI, a
    truncated or half-rebuilt file) means interpreted code, not a failed import later."""
    library = next((name for name in finder.files if name.endswith("__mypyc")), None)
    if library is None:
        sys.meta_path.remove(finder)
        return NativeStatus(False, "incomplete build: no shared library in the manifest")
    try:
        importlib.import_module(library)
    except (ImportError, OSError) as exc:
        sys.meta_path.remove(finder)
        sys.modules.pop(library, None)
        return NativeStatus(False, f"the compiled library does not load ({exc})")
    return status


def install() -> NativeStatus:
    """Decide once per process; put the finder first when the build is current."""
    global _status
    if _status is not None:
        return _status
    mode = os.environ.get(ENV_VAR, "").strip().lower()
    if mode == "0":
        _status = NativeStatus(False, f"disabled by {ENV_VAR}=0")
        return _status
    status, files = check_build(ROOT)
    loaded = [name for name in status.modules if name in sys.modules]
    if status.active and loaded:
        # Imported interpreted before this ran (cannot happen through the packages'
        # __init__, but a mix must never load).
        status = NativeStatus(False, f"not used: {loaded[0]} was imported interpreted first")
    if status.active:
        finder = _CompiledFinder(files)
        sys.meta_path.insert(0, finder)
        status = _load_library(finder, status)
    if not status.active and mode == "require":
        raise NativeUnavailable(
            f"{ENV_VAR}=require, but the compiled build cannot be used: {status.detail}"
        )
    _status = status
    return status


def status() -> NativeStatus:
    """The decision :func:`install` made (making it now if nothing has imported yet)."""
    return install()
