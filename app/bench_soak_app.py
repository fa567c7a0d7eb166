"""``wheelsim bench soak --load web``: the sessions run through the clinic app under load.

The sessions are started and watched the way the dashboard does it, through the HTTP API of
``wheelsim serve`` (its own engine, its own heartbeat agent, its database and recorder),
while other processes load that same web process like a busy clinic:

- 20 API clients (:mod:`app.bench_api_client`'s mix: lists, one session, events, writes);
- 4 live-page clients on the ``/api/live`` WebSocket (50 Hz state messages each);
- every 30 s the PDF report and every 60 s the full-rate CSV export of the last finished
  session (a session of the soak's length, not an hour: say so with the figures).

A spontaneous fault is a session whose engine went to fault or e-stop with nobody asking;
its record keeps the engine's ``fault_detail`` and the health figures at that moment.
"""

from __future__ import annotations

import datetime as dt
import multiprocessing as mp
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import asdict
from typing import Any

import httpx

from app.bench_api import BENCH_USER, _client_auths, _login, _ok
from app.bench_api_client import LatencySummary, LoadTarget, patient_body, run_load
from app.bench_api_server import ServerUnderTest, bench_database
from app.bench_soak import SoakSession
from app.fault_bench import PUSH_NM, BoardProcess

API_CLIENTS = 20
LIVE_CLIENTS = 4
REPORT_EVERY_S = 30.0
EXPORT_EVERY_S = 60.0
SCENARIO = "mixed_course"


def _api_load(target: LoadTarget, auths: list[Any], stop: Any, out: Any) -> None:
    requests = errors = 0
    latencies: list[float] = []
    while not stop.is_set():  # 10 s rounds until the soak is over
        result = run_load(target, auths, 10.0)
        requests += len(result.samples)
        errors += result.errors
        latencies.extend(s.latency_s for s in result.samples)
    out.put(
        {
            "api_requests": requests,
            "api_errors": errors,
            "api_latency_ms": LatencySummary.of(latencies).as_dict() if latencies else {},
        }
    )


def _live_clients(ws_url: str, token: str, stop: Any, out: Any) -> None:
    from websockets.sync.client import connect

    counts = [0] * LIVE_CLIENTS
    errors = [0]

    def client(i: int) -> None:
        while not stop.is_set():
            try:
                with connect(ws_url, additional_headers={"Authorization": f"Bearer {token}"}) as ws:
                    while not stop.is_set():
                        ws.recv(timeout=5.0)
                        counts[i] += 1
            except Exception:  # a dropped stream: count it, reconnect
                errors[0] += 1
                time.sleep(0.5)

    threads = [threading.Thread(target=client, args=(i,)) for i in range(LIVE_CLIENTS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    out.put({"live_messages": sum(counts), "live_reconnects": errors[0]})


def _documents(base_url: str, token: str, stop: Any, latest: Any, out: Any) -> None:
    """Report builds and exports of the newest finished session (``latest``: its id, 0
    before the first); their wall times."""
    headers = {"Authorization": f"Bearer {token}"}
    reports: list[float] = []
    exports: list[float] = []
    errors = 0
    next_report = next_export = time.monotonic()
    with httpx.Client(base_url=base_url, headers=headers, timeout=120.0) as http:
        while not stop.is_set():
            sid = latest.value
            now = time.monotonic()
            if sid and now >= next_report:
                next_report = now + REPORT_EVERY_S
                t0 = time.monotonic()
                if http.get(f"/api/sessions/{sid}/report.pdf").status_code == 200:
                    reports.append(time.monotonic() - t0)
                else:
                    errors += 1
            if sid and now >= next_export:
                next_export = now + EXPORT_EVERY_S
                t0 = time.monotonic()
                reply = http.get(f"/api/sessions/{sid}/telemetry", params={"format": "csv"})
                if reply.status_code == 200:
                    exports.append(time.monotonic() - t0)
                else:
                    errors += 1
            time.sleep(0.5)
    out.put({"report_builds_s": reports, "csv_exports_s": exports, "document_errors": errors})


class ClinicLoad:
    """The three load processes; :meth:`stop` joins them and returns their figures."""

    def __init__(self, base_url: str, password: str, token: str, target: LoadTarget) -> None:
        self._ctx = mp.get_context("spawn")
        self.latest = self._ctx.Value("i", 0)
        self._stop = self._ctx.Event()
        self._out = self._ctx.Queue()
        self._procs: list[Any] = []
        self._args = (base_url, password, token, target)

    def start(self) -> None:
        base_url, password, token, target = self._args
        auths = _client_auths(base_url, password, token, API_CLIENTS)
        ws_url = base_url.replace("http://", "ws://") + "/api/live"
        jobs: list[tuple[Callable[..., None], tuple[Any, ...]]] = [
            (_api_load, (target, auths, self._stop, self._out)),
            (_live_clients, (ws_url, token, self._stop, self._out)),
            (_documents, (base_url, token, self._stop, self.latest, self._out)),
        ]
        for fn, args in jobs:
            p = self._ctx.Process(target=fn, args=args, daemon=True)
            p.start()
            self._procs.append(p)

    def stop(self) -> dict[str, Any]:
        figures: dict[str, Any] = {}
        self._stop.set()
        for _ in self._procs:  # each sends its figures once its round is over
            try:
                figures.update(self._out.get(timeout=180.0))
            except queue.Empty:
                break
        for p in self._procs:
            p.join(10.0)
            if p.is_alive():
                p.kill()
        return figures


def _health(probe: httpx.Client) -> dict[str, Any]:
    engine: dict[str, Any] = _ok(probe.get("/api/health"), "health")["engine"]
    return engine


def _one_session(
    http: httpx.Client,
    probe: httpx.Client,
    headers: dict[str, str],
    body: dict[str, Any],
    index: int,
    seconds: float,
    board: BoardProcess | None,
) -> tuple[SoakSession, int]:
    rec = SoakSession(index)
    t0 = time.monotonic()
    sid = int(_ok(http.post("/api/sessions", json=body, headers=headers), "create session")["id"])
    start = http.post(f"/api/sessions/{sid}/start", headers=headers)
    if start.status_code != 200:
        rec.result, rec.fault = "error", f"start: HTTP {start.status_code}: {start.text[:200]}"
        return rec, sid
    deadline = t0 + seconds + 60.0
    t_run = None
    seen: list[str] = []
    while time.monotonic() < deadline:
        engine = _health(probe)
        state = engine.get("state", "?")
        if not seen or seen[-1] != state:
            seen.append(state)
        if state == "running" and t_run is None:
            t_run = time.monotonic()
            rec.homing_s = round(t_run - t0, 3)
            if board is not None:
                board.call("hand", PUSH_NM, PUSH_NM)
        if state in ("fault", "estop"):
            phase = "running" if t_run is not None else "homing"
            rec.result = f"fault in {phase}"
            rec.fault = str(engine.get("fault_detail") or engine.get("fault") or state)
            rec.context = {
                "engine": {
                    k: engine.get(k)
                    for k in ("missed_deadlines", "jitter_max_us", "t_s", "heartbeat", "recent")
                },
                "since_session_start_s": round(time.monotonic() - t0, 3),
            }
            break
        if t_run is not None and time.monotonic() - t_run >= seconds:
            # The clinician stops it (a planned duration would count the homing too).
            stop = http.post(f"/api/sessions/{sid}/stop", headers=headers)
            if stop.status_code != 200:
                rec.result, rec.fault = "error", f"stop: HTTP {stop.status_code}: {stop.text[:200]}"
            break
        clinic = _ok(http.get(f"/api/sessions/{sid}"), "session")["state"]
        if clinic in ("completed", "aborted", "interrupted"):
            rec.result, rec.fault = "error", f"the session ended {clinic} ({seen})"
            break
        time.sleep(0.25)
    else:
        rec.result, rec.fault = "error", "the session did not complete in time"
    rec.ran_s = round(time.monotonic() - t_run, 3) if t_run is not None else 0.0
    if board is not None:
        board.call("hand", 0.0, 0.0)
    if rec.result != "ok":  # end it as a clinician would: stop, clear the fault
        http.post(f"/api/sessions/{sid}/stop", headers=headers)
        time.sleep(1.5)
        http.post("/api/faults/clear", headers=headers)
    return rec, sid


def session_body(
    http: httpx.Client, headers: dict[str, str], identifier: str, rider: str | None
) -> dict[str, Any]:
    """Create a patient ``identifier`` with one wheelchair; the body of a session for it on
    :data:`SCENARIO`, scheduled now, with ``rider`` (None: the patient pushes)."""
    scenarios = _ok(http.get("/api/scenarios"), "list scenarios")
    patient = _ok(
        http.post("/api/patients", json=patient_body(identifier), headers=headers),
        "create patient",
    )
    return {
        "patient_id": patient["id"],
        "wheelchair_id": patient["wheelchairs"][0]["id"],
        "scenario_id": next(s["id"] for s in scenarios if s["name"] == SCENARIO),
        "scheduled_at": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "rider": rider,
    }


def run_app_soak(
    rig: str, sessions: int, seconds: float, progress: Callable[[SoakSession], None] | None
) -> dict[str, Any]:
    board = BoardProcess(seed=0).start() if rig == "serial" else None
    records: list[SoakSession] = []
    started = time.monotonic()
    load_figures: dict[str, Any] = {}
    loop_end: dict[str, Any] = {}
    try:
        with bench_database("wheelsim-soak-", BENCH_USER) as (data_dir, db_url, password):
            rig_args = ["--rig", rig] + (["--serial-port", board.path] if board else [])
            server = ServerUnderTest(data_dir, db_url, rig_args=rig_args)
            try:
                with (
                    httpx.Client(base_url=server.base_url, timeout=60.0) as http,
                    httpx.Client(base_url=server.base_url, timeout=60.0) as probe,
                ):
                    server.wait_healthy(probe, 60.0)
                    csrf = _login(http, password)
                    headers = {"X-CSRF-Token": csrf}
                    token = _ok(
                        http.post("/api/auth/tokens", json={"name": "soak"}, headers=headers),
                        "create API token",
                    )["token"]
                    body = session_body(
                        http, headers, "SOAK-1", "steady" if board is None else None
                    )
                    # The API clients read a session of their own (created, never run).
                    first = _ok(http.post("/api/sessions", json=body, headers=headers), "session")
                    load = ClinicLoad(
                        server.base_url,
                        password,
                        token,
                        LoadTarget(server.base_url, int(first["id"]), int(body["patient_id"])),
                    )
                    load.start()
                    try:
                        for i in range(sessions):
                            rec, sid = _one_session(http, probe, headers, body, i, seconds, board)
                            records.append(rec)
                            if rec.result == "ok":
                                load.latest.value = sid
                            if progress is not None:
                                progress(rec)
                            time.sleep(2.0)  # the rollers coast down before the next arm
                    finally:
                        load_figures = load.stop()
                    loop_end = _health(probe)
            finally:
                server.stop()
    finally:
        if board is not None:
            board.stop()
    return {
        "rig": rig,
        "sessions": sessions,
        "seconds": seconds,
        "load": "web",
        "via": "wheelsim serve (HTTP API)",
        "wall_s": round(time.monotonic() - started, 1),
        "spontaneous_faults": sum(1 for r in records if r.result.startswith("fault")),
        "bench_errors": sum(1 for r in records if r.result == "error"),
        "loop": {
            "ticks": loop_end.get("tick"),
            "missed": loop_end.get("missed_deadlines"),
            "jitter_us": {"max": loop_end.get("jitter_max_us")},
            "heartbeat": loop_end.get("heartbeat"),
        },
        "driver": {},
        "web_load": load_figures,
        "per_session": [asdict(r) for r in records],
    }
