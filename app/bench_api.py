"""``wheelsim bench api``: API latency under concurrent clients, and what it does to the loop.

:func:`run_api_bench` starts the real server (``wheelsim serve --rig sim``) as a subprocess
on a fresh SQLite database in a temporary directory, signs in, and starts a virtual-rider
session so that the loop renders and the recorder writes, as in real use. Once the engine
runs it measures two phases of the same length: *idle* (no API traffic) and *load*
(closed-loop clients, :mod:`app.bench_api_client`). Then it stops the session, shuts the
server down with SIGINT and computes the loop's timing for each phase from the telemetry
the recorder stored (:mod:`app.bench_api_loop`): the jitter of the period between consecutive
wake-ups, the missed deadlines, and the ratio load/idle. Only loopback is used and
everything stops by itself.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import httpx

from app.bench_api_client import ClientAuth, LoadResult, LoadTarget, patient_body, run_load
from app.bench_api_loop import LoopFigures, Window, fault_events, ratio, window_figures
from app.bench_api_server import ApiBenchError, ServerUnderTest, bench_database

__all__ = ["ApiBenchConfig", "ApiBenchError", "ApiBenchResult", "report_rows", "run_api_bench"]

TARGET_API_P99_MS = 50.0
TARGET_JITTER_RATIO = 1.10
"""The issue's target: the loop's jitter under load within 10 % of its idle figures."""
BENCH_USER = "bench-clinician"
SCENARIO = "mixed_course"
"""The longest built-in route (~60 m): the virtual rider is still pushing at the end."""
START_TIMEOUT_S = 60.0
RUNNING_TIMEOUT_S = 120.0
SETTLE_S = 1.0
AFTER_LOAD_TIMEOUT_S = 90.0
"""After the run starts and before the idle phase (the first pushes, the recorder's pace)."""

Progress = Callable[[float], None]


@dataclass(frozen=True)
class ApiBenchConfig:
    """What to run: the number of concurrent clients and the length of each phase."""

    clients: int = 50
    seconds: float = 20.0
    """Per phase: idle, then load."""
    seed: int = 0
    request_timeout_s: float = 10.0


@dataclass(frozen=True)
class ServerReport:
    """The server's side: its engine at the end of the load (health), and how it exited."""

    engine_state_end: str
    fault_end: str
    fault_events: tuple[str, ...]
    """The session's fault events (why a loop stopped running), ``"t = … s: message"``."""
    sched_fifo: bool
    memory_locked: bool
    rate_hz: float
    cpu_share_under_load: float
    """CPU time of the server process during the load / the load's wall time (1.0: a core)."""
    stop_error: str
    """Why the session could not be stopped through the API after the load ("" if it was)."""
    exit_code: int | None
    """130 is uvicorn's normal answer to SIGINT after a clean shutdown."""


@dataclass(frozen=True)
class ApiBenchResult:
    """Everything measured; :meth:`as_dict` is the ``--json`` document."""

    config: ApiBenchConfig
    load: LoadResult
    idle_loop: LoopFigures
    load_loop: LoopFigures
    server: ServerReport

    @property
    def jitter_ratio_p99(self) -> float:
        return ratio(self.load_loop.p99_us, self.idle_loop.p99_us)

    @property
    def jitter_ratio_p999(self) -> float:
        return ratio(self.load_loop.p999_us, self.idle_loop.p999_us)

    def met(self) -> dict[str, bool]:
        api = self.load.latency().p99_ms <= TARGET_API_P99_MS
        p99 = self.jitter_ratio_p99 <= TARGET_JITTER_RATIO
        p999 = self.jitter_ratio_p999 <= TARGET_JITTER_RATIO
        clean = self.load.errors == 0
        # A loop that faulted (it stops rendering) is not comparable across the phases.
        running = self.idle_loop.running_share == 1.0 and self.load_loop.running_share == 1.0
        return {
            "api_p99": api,
            "jitter_p99": p99,
            "jitter_p999": p999,
            "no_errors": clean,
            "loop_kept_running": running,
            "all": api and p99 and p999 and clean and running,
        }

    def as_dict(self) -> dict[str, Any]:
        from app.bench_api_client import KINDS

        return {
            "clients": self.config.clients,
            "seconds": self.config.seconds,
            "requests": len(self.load.samples),
            "errors": self.load.errors,
            "rps": self.load.rps,
            "latency_ms": self.load.latency().as_dict(),
            "latency_ms_by_kind": {
                k: {"requests": s.requests, **s.as_dict()}
                for k in KINDS
                if (s := self.load.latency(k)).requests
            },
            "status_counts": self.load.status_counts(),
            "client_cpu_share": self.load.cpu_s / self.load.wall_s,
            "loop_idle": self.idle_loop.as_dict(),
            "loop_load": self.load_loop.as_dict(),
            "jitter_ratio_p99": self.jitter_ratio_p99,
            "jitter_ratio_p999": self.jitter_ratio_p999,
            "targets": {"api_p99_ms": TARGET_API_P99_MS, "jitter_ratio_max": TARGET_JITTER_RATIO},
            "met": self.met(),
            "server": dataclasses.asdict(self.server),
        }


# -- set-up through the API --------------------------------------------------------------------
def _ok(reply: httpx.Response, what: str) -> Any:
    if reply.status_code >= 300:
        raise ApiBenchError(f"{what}: HTTP {reply.status_code}: {reply.text[:200]}")
    return reply.json()


def _login(http: httpx.Client, password: str) -> str:
    """Signs ``http`` in (its cookie jar holds the login); the CSRF token."""
    body = {"username": BENCH_USER, "password": password}
    csrf: str = _ok(http.post("/api/auth/login", json=body), "login")["csrf_token"]
    return csrf


def _client_auths(base_url: str, password: str, token: str, n: int) -> list[ClientAuth]:
    """Even clients: a browser each (its own cookie login); odd ones share a bearer token."""
    auths = []
    for i in range(n):
        if i % 2:
            auths.append(ClientAuth({"Authorization": f"Bearer {token}"}))
            continue
        with httpx.Client(base_url=base_url, timeout=30.0) as http:
            csrf = _login(http, password)
            auths.append(ClientAuth({"X-CSRF-Token": csrf}, dict(http.cookies)))
    return auths


def _start_session(http: httpx.Client, csrf: str) -> LoadTarget:
    headers = {"X-CSRF-Token": csrf}
    scenarios = _ok(http.get("/api/scenarios"), "list scenarios")
    scenario_id = next((s["id"] for s in scenarios if s["name"] == SCENARIO), None)
    if scenario_id is None:
        raise ApiBenchError(f"the server has no scenario {SCENARIO!r}")
    body = patient_body("BENCH-BASE")
    patient = _ok(http.post("/api/patients", json=body, headers=headers), "create patient")
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    session = {
        "patient_id": patient["id"],
        "wheelchair_id": patient["wheelchairs"][0]["id"],
        "scenario_id": scenario_id,
        "scheduled_at": now,
        "rider": "steady",
    }
    sid = _ok(http.post("/api/sessions", json=session, headers=headers), "create session")["id"]
    _ok(http.post(f"/api/sessions/{sid}/start", headers=headers), "start session")
    return LoadTarget(str(http.base_url).rstrip("/"), int(sid), int(patient["id"]))


def _engine(http: httpx.Client) -> dict[str, Any]:
    engine: dict[str, Any] = _ok(http.get("/api/health"), "health")["engine"]
    return engine


def _wait_running(probe: httpx.Client, http: httpx.Client, session_id: int) -> None:
    """Until the engine runs (homing and calibration first); a fault event of the session
    ends the wait at once (the clinic gave up starting it)."""
    deadline = time.monotonic() + RUNNING_TIMEOUT_S
    state, next_events = "?", 0.0
    while time.monotonic() < deadline:
        engine = _engine(probe)
        state = engine.get("state", "?")
        if state == "running":
            return
        if state in ("fault", "estop", "offline"):
            raise ApiBenchError(f"the engine went to {state}: {engine.get('fault') or ''}")
        if time.monotonic() >= next_events:
            path = f"/api/sessions/{session_id}/events"
            faults = _ok(http.get(path, params={"kind": "fault"}), "session events")
            if faults:
                raise ApiBenchError(
                    f"session {session_id} did not start running (engine {state}): "
                    f"{faults[-1]['message']}"
                )
            next_events = time.monotonic() + 1.0
        time.sleep(0.2)
    raise ApiBenchError(
        f"the engine did not reach running within {RUNNING_TIMEOUT_S:g} s (state {state})"
    )


def _after_load(
    probe: httpx.Client, http: httpx.Client, csrf: str, session_id: int
) -> tuple[dict[str, Any], str]:
    """The engine's state and a stopped session, patiently: a server the load has wedged
    may take its database pool's timeout (30 s) to answer. ``({}, reason)`` if it won't."""
    engine: dict[str, Any] = {}
    try:
        reply = probe.get("/api/health", timeout=AFTER_LOAD_TIMEOUT_S)
        if reply.status_code == 200:
            engine = reply.json()["engine"]
        path = f"/api/sessions/{session_id}/stop"
        stop = http.post(path, headers={"X-CSRF-Token": csrf}, timeout=AFTER_LOAD_TIMEOUT_S)
    except httpx.HTTPError as exc:
        # The shutdown still records what was drained: the session ends "interrupted".
        return engine, f"stopping the session: {exc!r}"
    if stop.status_code >= 300:
        return engine, f"stopping the session: HTTP {stop.status_code}: {stop.text[:200]}"
    return engine, ""


def _sleep(seconds: float, progress: Progress | None) -> None:
    t0 = time.monotonic()
    while (left := seconds - (time.monotonic() - t0)) > 0.0:
        time.sleep(min(0.5, left))
        if progress is not None:
            progress(min(1.0, (time.monotonic() - t0) / seconds))


# -- the run ------------------------------------------------------------------------------------
def run_api_bench(cfg: ApiBenchConfig, progress: Progress | None = None) -> ApiBenchResult:
    """The whole bench (set-up, idle, load, tear-down); ``progress`` gets the done fraction
    of the two measured phases."""

    def phase(offset: float) -> Progress | None:
        return None if progress is None else (lambda f: progress(0.5 * (offset + f)))

    with bench_database("wheelsim-bench-api-", BENCH_USER) as (data_dir, db_url, password):
        server = ServerUnderTest(data_dir, db_url)
        try:
            with (
                httpx.Client(base_url=server.base_url, timeout=30.0) as probe,
                httpx.Client(base_url=server.base_url, timeout=30.0) as http,
            ):
                server.wait_healthy(probe, START_TIMEOUT_S)
                csrf = _login(http, password)
                created = http.post(
                    "/api/auth/tokens",
                    json={"name": "bench api"},
                    headers={"X-CSRF-Token": csrf},
                )
                token = _ok(created, "create API token")["token"]
                target = _start_session(http, csrf)
                auths = _client_auths(server.base_url, password, token, cfg.clients)
                _wait_running(probe, http, target.session_id)
                time.sleep(SETTLE_S)
                # Both anchors are read while the server is quiet: their t_s is accurate.
                idle_from, idle_mono = _engine(probe), time.monotonic()
                _sleep(cfg.seconds, phase(0.0))
                load_from, load_mono = _engine(probe), time.monotonic()
                server_cpu0 = server.cpu_s()
                load = run_load(
                    target, auths, cfg.seconds, cfg.request_timeout_s, cfg.seed, phase(1.0)
                )
                server_cpu_s = server.cpu_s() - server_cpu0
                load_end_mono = time.monotonic()
                load_to, stop_error = _after_load(probe, http, csrf, target.session_id)
        except httpx.HTTPError as exc:
            raise ApiBenchError(f"talking to the server: {exc}; log: {server.log_tail()}") from None
        finally:
            exit_code = server.stop()
        rate_hz = float(idle_from.get("rate_hz", 1000.0))
        windows = [
            Window(idle_from["t_s"], load_mono - idle_mono),
            Window(load_from["t_s"], load_end_mono - load_mono),
        ]
        try:
            idle_loop, load_loop = window_figures(db_url, target.session_id, windows, rate_hz)
        except LookupError as exc:
            raise ApiBenchError(str(exc)) from None
        faults = fault_events(db_url, target.session_id)
    server_report = ServerReport(
        engine_state_end=str(load_to.get("state", "unknown (health did not answer)")),
        fault_end=str(load_to.get("fault") or ""),
        fault_events=tuple(faults),
        sched_fifo=bool(idle_from.get("sched_fifo")),
        memory_locked=bool(idle_from.get("memory_locked")),
        rate_hz=rate_hz,
        cpu_share_under_load=server_cpu_s / load.wall_s,
        stop_error=stop_error,
        exit_code=exit_code,
    )
    return ApiBenchResult(cfg, load, idle_loop, load_loop, server_report)


def report_rows(out: dict[str, Any]) -> list[tuple[Any, ...]]:
    """Rows ``(figure, idle, load, load/idle)`` of :meth:`ApiBenchResult.as_dict` for a table."""
    idle, load = out["loop_idle"], out["loop_load"]
    lat = out["latency_ms"]
    rows: list[tuple[Any, ...]] = [
        (
            f"loop jitter {name} µs",
            idle["jitter_us"][key],
            load["jitter_us"][key],
            ratio(load["jitter_us"][key], idle["jitter_us"][key]),
        )
        for name, key in (("p50", "p50"), ("p99", "p99"), ("p99.9", "p999"), ("max", "max"))
    ]
    rows += [
        ("loop ticks", idle["ticks"], load["ticks"], ""),
        (
            "missed deadlines (late / skipped / seq gaps)",
            f"{idle['missed']} ({idle['late_ticks']}/{idle['skipped_slots']}/{idle['seq_gaps']})",
            f"{load['missed']} ({load['late_ticks']}/{load['skipped_slots']}/{load['seq_gaps']})",
            "",
        ),
        ("overruns (work past the next deadline)", idle["overruns"], load["overruns"], ""),
        ("tick work p99 µs", idle["exec_p99_us"], load["exec_p99_us"], ""),
        ("share of ticks running", idle["running_share"], load["running_share"], ""),
        ("API requests (errors)", "", f"{out['requests']} ({out['errors']})", ""),
        ("API requests per s", "", out["rps"], ""),
        (
            "CPU share: server / clients (1 = a core)",
            "",
            f"{out['server']['cpu_share_under_load']:.2f} / {out['client_cpu_share']:.2f}",
            "",
        ),
        (
            "API latency p50 / p95 / p99 / max ms",
            "",
            f"{lat['p50']:.1f} / {lat['p95']:.1f} / {lat['p99']:.1f} / {lat['max']:.1f}",
            "",
        ),
    ]
    targets, met = out["targets"], out["met"]
    server = out["server"]
    end = server["engine_state_end"] + (f" ({server['fault_end']})" if server["fault_end"] else "")
    rows += [
        ("engine state at the end of the load", "", end, met["loop_kept_running"]),
        ("session fault events", "", "; ".join(server["fault_events"]) or "none", ""),
        (f"target: API p99 ≤ {targets['api_p99_ms']:g} ms", "", "", met["api_p99"]),
        (f"target: jitter p99 ratio ≤ {targets['jitter_ratio_max']:g}", "", "", met["jitter_p99"]),
        (
            f"target: jitter p99.9 ratio ≤ {targets['jitter_ratio_max']:g}",
            "",
            "",
            met["jitter_p999"],
        ),
    ]
    return rows
