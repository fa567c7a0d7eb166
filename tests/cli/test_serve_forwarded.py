"""Forwarded headers are trusted only from a proxy the operator names.

uvicorn's default trusts ``X-Forwarded-For`` from 127.0.0.1, so anything on the host could
pose as any client address: reset the login throttle and write a made-up address into the
audit log. ``wheelsim serve`` turns that off unless ``--forwarded-allow-ips`` is given."""

from __future__ import annotations

import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from app.cli.errors import UsageError
from app.cli.serve_cmd import forwarded_options


def test_forwarded_options() -> None:
    assert forwarded_options(None) == {"proxy_headers": False, "forwarded_allow_ips": ""}
    assert forwarded_options("10.0.0.1, 10.0.0.2") == {
        "proxy_headers": True,
        "forwarded_allow_ips": "10.0.0.1,10.0.0.2",
    }
    with pytest.raises(UsageError, match="empty address"):
        forwarded_options("10.0.0.1,,")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _audited_client(tmp_path: Path, *extra: str) -> str:
    """The client address the audit log records for one failed login that claims, in
    ``X-Forwarded-For``, to come from 203.0.113.9."""
    port = _free_port()
    args = ["serve", "--rig", "none", "--no-viewer", "--demo", "--port", str(port)]
    args += ["--data-dir", str(tmp_path), *extra]
    code = "import sys; from app.cli.main import main; sys.exit(main())"
    server = subprocess.Popen(
        [sys.executable, "-c", code, *args], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
    )
    try:
        deadline = time.monotonic() + 60.0
        while True:
            try:
                httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=1.0)
                break
            except httpx.TransportError:
                assert server.poll() is None, server.stderr.read() if server.stderr else ""
                assert time.monotonic() < deadline, "the server did not answer in 60 s"
                time.sleep(0.2)
        reply = httpx.post(
            f"http://127.0.0.1:{port}/api/auth/login",
            json={"username": "nobody", "password": "x"},
            headers={"X-Forwarded-For": "203.0.113.9"},
        )
        assert reply.status_code == 401
    finally:
        server.terminate()
        server.wait(timeout=30)
    with sqlite3.connect(tmp_path / "wheelsim.db") as db:
        (client,) = db.execute(
            "SELECT client FROM audit_log WHERE action = 'auth.login_failed'"
        ).fetchone()
    return str(client)


def test_loopback_is_not_a_trusted_proxy_by_default(tmp_path: Path) -> None:
    assert _audited_client(tmp_path) == "127.0.0.1"


def test_a_named_proxy_is_trusted(tmp_path: Path) -> None:
    assert _audited_client(tmp_path, "--forwarded-allow-ips", "127.0.0.1") == "203.0.113.9"
