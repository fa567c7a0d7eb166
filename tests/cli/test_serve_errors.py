"""``wheelsim serve`` on a bad database or rig: one line that names the problem, exit 2.

The command used to print a 113-line traceback for these (and exit 1 or 3)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from app.cli.main import main


def serve_fails(capsys: pytest.CaptureFixture[str], *args: str) -> str:
    assert main(["serve", "--port", "0", "--no-viewer", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    return err


def test_a_file_that_is_not_a_database(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "notes.db").write_text("shopping list\n")
    err = serve_fails(capsys, "--db", f"sqlite:///{tmp_path}/notes.db")
    assert err.endswith("notes.db: file is not a database")


def test_a_corrupt_database_with_demo(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "cut.db").write_bytes(b"SQLite format 3\x00" + bytes(range(256)) * 8)
    err = serve_fails(capsys, "--demo", "--db", f"sqlite:///{tmp_path}/cut.db")
    assert "cut.db: " in err and "database" in err


def test_a_read_only_database(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = tmp_path / "clinic.db"
    assert main(["db", "upgrade", "--db", f"sqlite:///{db}"]) == 0
    capsys.readouterr()
    # mode=ro: read-only even for root, who ignores file permissions.
    err = serve_fails(capsys, "--demo", "--db", f"sqlite:///file:{db}?mode=ro&uri=true")
    assert err.endswith("attempt to write a readonly database")


def test_a_missing_driver(capsys: pytest.CaptureFixture[str]) -> None:
    err = serve_fails(capsys, "--db", "nosuchdialect://u@127.0.0.1:1/x")
    assert err.startswith("wheelsim serve: ") and "nosuchdialect" in err


def test_a_serial_port_that_does_not_exist(tmp_path: Path) -> None:
    # The engine opens the port in its own process during the app's startup.
    args = ["serve", "--port", "0", "--no-viewer", "--data-dir", str(tmp_path)]
    args += ["--demo", "--rig", "serial", "--serial-port", str(tmp_path / "ttyNONE")]
    code = "import sys; from app.cli.main import main; sys.exit(main())"
    done = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 2, done.stderr
    errors = [ln for ln in done.stderr.splitlines() if not ln.startswith("INFO:")]
    assert errors == [
        "wheelsim serve: the engine did not start: SerialLinkError: serial: cannot open "
        f"'{tmp_path / 'ttyNONE'}': [Errno 2] could not open port {tmp_path / 'ttyNONE'}: "
        f"[Errno 2] No such file or directory: '{tmp_path / 'ttyNONE'}'"
    ]
