"""Kill the server mid-session (SIGKILL: nothing of its own clean-up runs), then check the
database: consistent, at most 1 s of telemetry lost, and after a restart the session is
marked interrupted with its data intact. The orphaned engine must leave by itself."""

from __future__ import annotations

import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from app.db.engine import make_engine, make_session_factory
from app.db.migrate import upgrade
from app.db.models import User
from app.security.passwords import hash_password
from engine.live.loop import ORPHAN_EXIT_S

PASSWORD = "kill-test-password"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _children(pid: int) -> list[int]:
    kids = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                kids.append(int(entry))
    return kids


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


class Server:
    def __init__(self, tmp: Path, url: str) -> None:
        self.port = _free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        cmd = [
            sys.executable, "-m", "app.cli.main", "serve", "--rig", "sim", "--no-viewer",
            "--port", str(self.port), "--data-dir", str(tmp), "--db", url,
        ]  # fmt: skip
        self.log = open(tmp / f"server-{self.port}.log", "wb")  # noqa: SIM115
        self.proc = subprocess.Popen(cmd, stdout=self.log, stderr=subprocess.STDOUT)
        self.client = httpx.Client(base_url=self.base, timeout=10.0)
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            try:
                if self.client.get("/api/health").json()["engine"]["state"] == "idle":
                    return
            except (httpx.HTTPError, KeyError, ValueError):
                pass
            assert self.proc.poll() is None, (tmp / f"server-{self.port}.log").read_text()
            time.sleep(0.2)
        raise AssertionError("the server did not come up")

    def login(self) -> dict[str, str]:
        r = self.client.post("/api/auth/login", json={"username": "kim", "password": PASSWORD})
        assert r.status_code == 200, r.text
        return {"X-CSRF-Token": r.json()["csrf_token"]}

    def close(self) -> None:
        self.client.close()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(20.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        self.log.close()


@pytest.fixture
def db_url(tmp_path: Path) -> Iterator[str]:
    url = f"sqlite:///{tmp_path / 'clinic.db'}"
    upgrade(url)
    with make_session_factory(make_engine(url))() as db:
        db.add(User(username="kim", role="clinician", password_hash=hash_password(PASSWORD)))
        db.commit()
    yield url


def test_killed_server_loses_under_a_second_and_restart_marks_interrupted(
    tmp_path: Path, db_url: str
) -> None:
    server = Server(tmp_path, db_url)
    engine_pids: list[int] = []
    try:
        csrf = server.login()
        c = server.client
        pid_ = c.post(
            "/api/patients",
            headers=csrf,
            json={"identifier": "K1", "full_name": "Kill Test", "body_mass_kg": 70},
        ).json()["id"]
        scen = next(s for s in c.get("/api/scenarios").json() if s["name"] == "flat_corridor")
        sid = c.post(
            "/api/sessions",
            headers=csrf,
            json={
                "patient_id": pid_,
                "scenario_id": scen["id"],
                "scheduled_at": "2026-12-14T09:00:00Z",
                "rider": "steady",
            },
        ).json()["id"]
        assert c.post(f"/api/sessions/{sid}/start", headers=csrf).status_code == 200
        deadline = time.monotonic() + 60.0
        while c.get("/api/health").json()["engine"]["state"] != "running":
            assert time.monotonic() < deadline, "the session never ran"
            time.sleep(0.1)
        time.sleep(3.0)
        engine_pids = _children(server.proc.pid)
        t_engine_s = c.get("/api/health").json()["engine"]["t_s"]
        server.proc.kill()  # SIGKILL
        server.proc.wait(10.0)
    finally:
        if server.proc.poll() is None:
            server.proc.kill()
        server.close()

    # The orphaned engine brakes on the lost heartbeat and leaves by itself.
    deadline = time.monotonic() + ORPHAN_EXIT_S[1] + 5.0
    while any(_alive(p) for p in engine_pids) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = [p for p in engine_pids if _alive(p)]
    for p in left:
        os.kill(p, signal.SIGKILL)
    assert engine_pids and not left, f"orphaned engine processes {left} kept running"

    # The database is consistent, and holds the telemetry up to < 1 s before the kill.
    path = db_url.removeprefix("sqlite:///")
    con = sqlite3.connect(path)
    try:
        assert con.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        state, t0, samples = con.execute(
            "SELECT state, engine_t0_s, samples FROM sessions WHERE id = ?", (sid,)
        ).fetchone()
        assert state == "running"  # nobody has looked yet
        chunk_sum, t_last = con.execute(
            "SELECT SUM(count), MAX(t_last_s) FROM telemetry_chunks WHERE session_id = ?",
            (sid,),
        ).fetchone()
    finally:
        con.close()
    assert chunk_sum == samples > 2000
    t_kill_s = t_engine_s - t0  # session time at the last health read before the kill
    assert t_last >= t_kill_s - 1.0, f"lost {t_kill_s - t_last:.3f} s of telemetry"

    # Restart: the session left running is marked interrupted; its data is all there.
    server = Server(tmp_path, db_url)
    try:
        csrf = server.login()
        row = server.client.get(f"/api/sessions/{sid}").json()
        assert row["state"] == "interrupted" and row["samples"] == samples
        csv = server.client.get(f"/api/sessions/{sid}/telemetry", params={"format": "csv"})
        assert len(csv.text.strip().split("\n")) == samples + 1
        events = server.client.get(f"/api/sessions/{sid}/events").json()
        assert any(e["message"].startswith("interrupted: the app restarted") for e in events)
    finally:
        server.close()
