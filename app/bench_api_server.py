"""The server under test of ``wheelsim bench api``: ``wheelsim serve`` as a subprocess.

On the simulated rig without the 3-D view, on loopback and a free port, with a database of
its own; its output goes to a log file whose tail explains a failed start. Stopped the way
an operator stops it (SIGINT: uvicorn's graceful shutdown), harder only if that hangs.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import httpx

SHUTDOWN_TIMEOUT_S = 30.0


class ApiBenchError(Exception):
    """The bench could not run (the server did not start, a set-up request failed)."""


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def prepare_db(url: str, username: str, password: str) -> None:
    """Migrate a fresh database and add one clinician."""
    from app.db.engine import make_engine, make_session_factory
    from app.db.migrate import upgrade
    from app.db.models import User
    from app.security.passwords import hash_password

    upgrade(url)
    engine = make_engine(url)
    try:
        with make_session_factory(engine)() as db:
            hashed = hash_password(password)
            db.add(User(username=username, role="clinician", password_hash=hashed))
            db.commit()
    finally:
        engine.dispose()


@contextlib.contextmanager
def bench_database(prefix: str, username: str) -> Iterator[tuple[Path, str, str]]:
    """A temporary data directory with a migrated SQLite database holding one clinician
    ``username`` with a fresh random password: yields ``(data_dir, db_url, password)``;
    removed afterwards (so read the database before leaving the ``with``)."""
    password = secrets.token_urlsafe(16)
    with tempfile.TemporaryDirectory(prefix=prefix) as tmp:
        data_dir = Path(tmp)
        db_url = f"sqlite:///{data_dir / 'b.db'}"
        prepare_db(db_url, username, password)
        yield data_dir, db_url, password


class ServerUnderTest:
    """``wheelsim serve`` in a process group of its own: a Ctrl-C on the bench must not
    reach it (and its engine) before the bench has stopped the session."""

    def __init__(
        self,
        data_dir: Path,
        db_url: str,
        viewer: bool = False,
        rig_args: list[str] | None = None,
    ) -> None:
        """``viewer``: serve the 3-D view too (the viewer and dashboard benches, the browser
        tests); the API bench measures the API alone. ``rig_args``: instead of
        ``--rig sim`` (the soak's serial rig: ``--rig serial --serial-port PATH``)."""
        self.port = _free_port()
        self.base_url = f"http://127.0.0.1:{self.port}"
        self.log_path = data_dir / "server.log"
        root = str(Path(__file__).resolve().parents[1])
        env = {
            k: v
            for k, v in os.environ.items()
            if not k.upper().startswith("WHEELSIM_") or k == "WHEELSIM_NATIVE"  # CI's require
        }
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
        cmd = [sys.executable, "-m", "app.cli.main", "serve", *(rig_args or ["--rig", "sim"])]
        cmd += [] if viewer else ["--no-viewer"]
        cmd += ["--port", str(self.port), "--data-dir", str(data_dir), "--db", db_url]
        with open(self.log_path, "wb") as log:
            self.proc = subprocess.Popen(
                cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True
            )

    def cpu_s(self) -> float:
        """CPU time the server process has used [s] (its engine is another process); NaN
        where ``/proc`` is not there."""
        try:
            fields = Path(f"/proc/{self.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            return float("nan")
        # utime and stime: fields 14 and 15 of proc(5), counted after the command name.
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def log_tail(self, lines: int = 5) -> str:
        try:
            text = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(text[-lines:])

    def wait_healthy(self, http: httpx.Client, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise ApiBenchError(
                    f"the server exited with code {self.proc.returncode}: {self.log_tail()}"
                )
            try:
                reply = http.get("/api/health")
                if reply.status_code == 200 and reply.json().get("status") == "ok":
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise ApiBenchError(f"the server was not healthy within {timeout_s:g} s")

    def stop(self) -> int | None:
        """SIGINT (uvicorn's graceful shutdown), then harder; the exit code."""
        for sig, wait_s in ((signal.SIGINT, SHUTDOWN_TIMEOUT_S), (signal.SIGTERM, 10.0)):
            if self.proc.poll() is not None:
                break
            self.proc.send_signal(sig)
            try:
                self.proc.wait(wait_s)
            except subprocess.TimeoutExpired:
                continue
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10.0)
        return self.proc.returncode
