"""``wheelsim bench viewer``: the 3-D view's update rate per browser, through the login
proxy, and what serving it does to the loop.

The real server (``wheelsim serve --rig sim``, the view on) runs as a subprocess on a free
loopback port with a fresh SQLite database in a temporary directory. A clinician signs in
and starts a virtual-rider session, so the chair moves and every frame is new. Once the
engine runs, two phases of the same length: *before* (no browser connected; the view's
frame thread runs for nobody) and *during* (N WebSocket clients through ``/viewer``, each
with its own login cookie and viser's subprotocol, as N browsers). Each client decodes
every message (viser's windows: zstd-compressed msgpack) and counts the windows carrying
a pose of the chair: its update rate [Hz], the quietest second, bytes per second, and the
latency from viser's send stamp (``perf_counter``, the same clock here) to receipt. The
loop's jitter in each phase comes from the telemetry the recorder stored
(:func:`app.bench_api_loop.window_figures`). Everything stops by itself.
"""

from __future__ import annotations

import argparse
import asyncio
import datetime as dt
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib.metadata import version
from typing import Any

import httpx
import msgspec
import numpy as np
import zstandard
from websockets.asyncio.client import connect
from websockets.typing import Subprotocol

from app.bench_api_client import patient_body
from app.bench_api_loop import LoopFigures, Window, fault_events, ratio, window_figures
from app.bench_api_server import ApiBenchError, ServerUnderTest, bench_database
from app.cli.errors import UsageError
from app.cli.output import print_json, print_table, progress_bar

TARGET_HZ = 30.0
RATE_TOLERANCE = 0.02
"""A client meets the target at ≥ 98 % of 30 Hz (a window's edges cut a frame or two)."""
BENCH_USER = "bench-viewer"
SCENARIO = "mixed_course"  # the longest built-in route: the rider still pushes at the end
START_TIMEOUT_S = 60.0
RUNNING_TIMEOUT_S = 120.0
SETTLE_S = 1.0
WARMUP_S = 2.0
"""Clients connect and take in the backlog (the terrain mesh) before the clock starts."""
Progress = Callable[[float], None]


@dataclass
class ClientStats:
    """What one client saw in the measured window (``perf_counter`` times [s])."""

    updates_at: list[float] = field(default_factory=list)
    latency_s: list[float] = field(default_factory=list)
    windows: int = 0
    bytes: int = 0
    subprotocol: str | None = None
    error: str = ""

    def rate_hz(self, seconds: float) -> float:
        return len(self.updates_at) / seconds

    def quietest_second(self, start: float, seconds: float) -> int:
        bins = np.floor(np.asarray(self.updates_at) - start).astype(int)
        counts = np.bincount(bins[(bins >= 0) & (bins < int(seconds))], minlength=int(seconds))
        return int(counts.min()) if len(counts) else 0


@dataclass(frozen=True)
class ViewerBenchConfig:
    clients: int = 10
    seconds: float = 15.0
    """Per phase: before, then during."""


def _decode(raw: bytes) -> tuple[list[dict[str, Any]], float]:
    """A viser window: its messages and its send stamp (the server's ``perf_counter``)."""
    size, packed = int.from_bytes(raw[:8], "little"), int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16 : 16 + packed], max_output_size=size)
    window = msgspec.msgpack.decode(inner)
    return window["messages"], float(window["timestampSec"])


async def _client(url: str, cookie: str, start: float, stop: float, stats: ClientStats) -> None:
    headers = {"Cookie": f"wheelsim_session={cookie}"}
    offered = [Subprotocol(f"viser-v{version('viser')}")]
    try:
        async with connect(
            url,
            subprotocols=offered,
            additional_headers=headers,
            max_size=None,
            compression=None,
            open_timeout=20.0,
        ) as ws:
            stats.subprotocol = ws.subprotocol
            while (left := stop - time.perf_counter()) > 0.0:
                try:
                    raw = await asyncio.wait_for(ws.recv(), left)
                except TimeoutError:
                    break
                now = time.perf_counter()
                if now < start or not isinstance(raw, bytes):
                    continue
                messages, sent = _decode(raw)
                stats.windows, stats.bytes = stats.windows + 1, stats.bytes + len(raw)
                if any(m.get("name") == "/chair" for m in messages):
                    stats.updates_at.append(now)
                    stats.latency_s.append(now - sent)
    except Exception as exc:  # a client that fails is reported, not fatal
        stats.error = f"{type(exc).__name__}: {exc}"


# -- set-up through the API ------------------------------------------------------------------
def _ok(reply: httpx.Response, what: str) -> Any:
    if reply.status_code >= 300:
        raise ApiBenchError(f"{what}: HTTP {reply.status_code}: {reply.text[:200]}")
    return reply.json()


def _login(base_url: str, password: str) -> tuple[str, str]:
    """A fresh login (a browser of its own): its cookie and CSRF token."""
    with httpx.Client(base_url=base_url, timeout=30.0) as http:
        body = {"username": BENCH_USER, "password": password}
        csrf = _ok(http.post("/api/auth/login", json=body), "login")["csrf_token"]
        return str(http.cookies["wheelsim_session"]), str(csrf)


def _start_session(http: httpx.Client, headers: dict[str, str]) -> int:
    scenarios = _ok(http.get("/api/scenarios"), "list scenarios")
    scenario_id = next((s["id"] for s in scenarios if s["name"] == SCENARIO), None)
    if scenario_id is None:
        raise ApiBenchError(f"the server has no scenario {SCENARIO!r}")
    body = patient_body("BENCH-VIEW")
    patient = _ok(http.post("/api/patients", json=body, headers=headers), "create patient")
    session = {
        "patient_id": patient["id"],
        "wheelchair_id": patient["wheelchairs"][0]["id"],
        "scenario_id": scenario_id,
        "scheduled_at": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "rider": "steady",
    }
    sid = int(_ok(http.post("/api/sessions", json=session, headers=headers), "session")["id"])
    _ok(http.post(f"/api/sessions/{sid}/start", headers=headers), "start session")
    return sid


def _engine(http: httpx.Client) -> dict[str, Any]:
    engine: dict[str, Any] = _ok(http.get("/api/health"), "health")["engine"]
    return engine


def _wait_running(http: httpx.Client) -> None:
    deadline, state = time.monotonic() + RUNNING_TIMEOUT_S, "?"
    while time.monotonic() < deadline:
        engine = _engine(http)
        state = engine.get("state", "?")
        if state == "running":
            return
        if state in ("fault", "estop", "offline"):
            raise ApiBenchError(f"the engine went to {state}: {engine.get('fault') or ''}")
        time.sleep(0.2)
    raise ApiBenchError(f"the engine did not run within {RUNNING_TIMEOUT_S:g} s ({state})")


def _sleep(seconds: float, progress: Progress | None) -> None:
    t0 = time.monotonic()
    while (left := seconds - (time.monotonic() - t0)) > 0.0:
        time.sleep(min(0.25, left))
        if progress is not None:
            progress(min(1.0, (time.monotonic() - t0) / seconds))


@dataclass(frozen=True)
class _Phase:
    """One measured phase: the engine's status at its start, its wall time, server CPU."""

    engine: dict[str, Any]
    wall_s: float
    cpu_s: float

    @property
    def window(self) -> Window:
        return Window(float(self.engine["t_s"]), self.wall_s)


class _PhaseClock:
    def __init__(self, http: httpx.Client, server: ServerUnderTest) -> None:
        self.http, self.server = http, server
        self.engine, self.t0, self.cpu0 = _engine(http), time.monotonic(), server.cpu_s()

    def end(self) -> _Phase:
        wall = time.monotonic() - self.t0
        return _Phase(self.engine, wall, self.server.cpu_s() - self.cpu0)


async def _watch(
    base_url: str, cookies: list[str], seconds: float, clock: Callable[[], _PhaseClock]
) -> tuple[list[ClientStats], float, _Phase]:
    """N clients: warm-up, then ``seconds`` counted; their stats, the counting's start
    (``perf_counter``) and the phase."""
    url = base_url.replace("http://", "ws://") + "/viewer"  # what the page /viewer/ opens
    start = time.perf_counter() + WARMUP_S
    stats = [ClientStats() for _ in cookies]
    tasks = [
        asyncio.create_task(_client(url, c, start, start + seconds, s))
        for c, s in zip(cookies, stats, strict=True)
    ]
    await asyncio.sleep(max(0.0, start - time.perf_counter()))
    phase = await asyncio.to_thread(clock)
    await asyncio.sleep(max(0.0, start + seconds - time.perf_counter()))
    during = phase.end()
    await asyncio.gather(*tasks)
    return stats, start, during


def run_viewer_bench(cfg: ViewerBenchConfig, progress: Progress | None = None) -> dict[str, Any]:
    with bench_database("wheelsim-bench-viewer-", BENCH_USER) as (data_dir, db_url, password):
        server = ServerUnderTest(data_dir, db_url, viewer=True)
        try:
            with httpx.Client(base_url=server.base_url, timeout=30.0) as http:
                server.wait_healthy(http, START_TIMEOUT_S)
                cookie, csrf = _login(server.base_url, password)
                http.cookies.set("wheelsim_session", cookie)
                sid = _start_session(http, {"X-CSRF-Token": csrf})
                cookies = [_login(server.base_url, password)[0] for _ in range(cfg.clients)]
                _wait_running(http)
                time.sleep(SETTLE_S)
                clock = _PhaseClock(http, server)
                _sleep(cfg.seconds, None if progress is None else (lambda f: progress(0.5 * f)))
                before = clock.end()
                if progress is not None:
                    progress(0.5)
                watch = _watch(
                    server.base_url, cookies, cfg.seconds, lambda: _PhaseClock(http, server)
                )
                stats, start, during = asyncio.run(watch)
                end = _engine(http)
                if progress is not None:
                    progress(1.0)
                _ok(http.post(f"/api/sessions/{sid}/stop", headers={"X-CSRF-Token": csrf}), "stop")
        except httpx.HTTPError as exc:
            raise ApiBenchError(f"talking to the server: {exc}; log: {server.log_tail()}") from None
        finally:
            exit_code = server.stop()
        rate_hz = float(end.get("rate_hz", 1000.0))
        try:
            loops = window_figures(db_url, sid, [before.window, during.window], rate_hz)
        except LookupError as exc:
            raise ApiBenchError(str(exc)) from None
        faults = fault_events(db_url, sid)
    return _summary(cfg, stats, start, loops, end | {"faults": faults}, (before, during), exit_code)


def _summary(
    cfg: ViewerBenchConfig,
    stats: list[ClientStats],
    start: float,
    loops: list[LoopFigures],
    engine_end: dict[str, Any],
    phases: tuple[_Phase, _Phase],
    exit_code: int | None,
) -> dict[str, Any]:
    loop_before, loop_during = loops
    rates = np.array([s.rate_hz(cfg.seconds) for s in stats])
    latency_ms = 1e3 * np.array([x for s in stats for x in s.latency_s])
    p50, p99, top = np.percentile(latency_ms, [50, 99, 100]) if len(latency_ms) else [math.nan] * 3
    quietest = min(s.quietest_second(start, cfg.seconds) for s in stats)
    accepted = sum(1 for s in stats if s.subprotocol is not None and not s.error)
    floor_hz = TARGET_HZ * (1.0 - RATE_TOLERANCE)
    running = loop_before.running_share == 1.0 and loop_during.running_share == 1.0
    return {
        "clients": cfg.clients,
        "seconds": cfg.seconds,
        "clients_connected": accepted,
        "client_errors": sorted({s.error for s in stats if s.error}),
        "update_hz": {
            "p50": float(np.median(rates)),
            "min": float(rates.min()),
            "max": float(rates.max()),
            "per_client": [round(float(r), 2) for r in rates],
        },
        "quietest_second_updates": quietest,
        "windows_per_s_p50": float(np.median([s.windows / cfg.seconds for s in stats])),
        "kbytes_per_s_p50": float(np.median([s.bytes / cfg.seconds / 1e3 for s in stats])),
        "latency_ms": {"p50": float(p50), "p99": float(p99), "max": float(top)},
        "loop_before": loop_before.as_dict(),
        "loop_during": loop_during.as_dict(),
        "jitter_ratio_p99": ratio(loop_during.p99_us, loop_before.p99_us),
        "jitter_ratio_p999": ratio(loop_during.p999_us, loop_before.p999_us),
        "server": {
            "cpu_share_before": phases[0].cpu_s / phases[0].wall_s,
            "cpu_share_during": phases[1].cpu_s / phases[1].wall_s,
            "engine_state_end": str(engine_end.get("state")),
            "fault_end": str(engine_end.get("fault") or ""),
            "rate_hz": float(engine_end.get("rate_hz", 1000.0)),
            "exit_code": exit_code,
            "faults": engine_end["faults"],
        },
        "target_hz": TARGET_HZ,
        "met": {
            "update_rate": accepted == cfg.clients and float(rates.min()) >= floor_hz,
            "loop_kept_running": running,
        },
    }


def report_rows(out: dict[str, Any]) -> list[tuple[Any, ...]]:
    """Rows ``(figure, before, during, during/before)`` for a table."""
    b, d = out["loop_before"], out["loop_during"]
    jb, jd = b["jitter_us"], d["jitter_us"]
    rows: list[tuple[Any, ...]] = [
        (f"loop jitter {name} µs", jb[k], jd[k], ratio(jd[k], jb[k]))
        for name, k in (("p50", "p50"), ("p99", "p99"), ("p99.9", "p999"), ("max", "max"))
    ]
    u, lat, srv = out["update_hz"], out["latency_ms"], out["server"]
    traffic = f"{out['windows_per_s_p50']:.1f} / {out['kbytes_per_s_p50']:.1f}"
    latency = f"{lat['p50']:.1f} / {lat['p99']:.1f} / {lat['max']:.1f}"
    rows += [
        ("missed deadlines", b["missed"], d["missed"], ""),
        ("share of ticks running", b["running_share"], d["running_share"], ""),
        ("server CPU share (1 = a core)", srv["cpu_share_before"], srv["cpu_share_during"], ""),
        ("clients connected", "", f"{out['clients_connected']} of {out['clients']}", ""),
        ("chair updates per client Hz (p50 / min)", "", f"{u['p50']:.2f} / {u['min']:.2f}", ""),
        ("quietest second of any client (updates)", "", out["quietest_second_updates"], ""),
        ("windows per s / kB per s per client (p50)", "", traffic, ""),
        ("send → receipt latency ms (p50 / p99 / max)", "", latency, ""),
        (f"target: ≥ {out['target_hz']:g} Hz to every client", "", "", out["met"]["update_rate"]),
        ("engine running throughout", "", srv["engine_state_end"], out["met"]["loop_kept_running"]),
        *(("engine fault (figures not comparable)", "", f, "") for f in srv["faults"]),
    ]
    return rows


def run(args: argparse.Namespace) -> int:
    if not 1 <= args.clients <= 100:
        raise UsageError(f"--clients = {args.clients} is out of range: allowed 1 to 100")
    if not (math.isfinite(args.seconds) and 2.0 <= args.seconds <= 600.0):
        raise UsageError(f"--seconds = {args.seconds:g} is out of range: allowed 2 to 600")
    cfg = ViewerBenchConfig(clients=args.clients, seconds=args.seconds)
    try:
        with progress_bar("bench viewer: before, then clients", enabled=not args.json) as bar:
            out = run_viewer_bench(cfg, bar)
    except ApiBenchError as exc:
        raise UsageError(str(exc)) from None
    if args.json:
        print_json(out)
        return 0
    print_table(
        f"3-D view to {cfg.clients} clients through /viewer, {cfg.seconds:g} s before and "
        f"{cfg.seconds:g} s with them, loop at {out['server']['rate_hz']:g} Hz",
        ["figure", "before", "during", "during/before"],
        report_rows(out),
    )
    return 0
