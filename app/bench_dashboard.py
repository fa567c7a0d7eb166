"""``wheelsim bench dashboard``: the live page's plot frame rate with an hour of history, in
real headless Chromium, while a virtual-rider session feeds the live stream.

The browser is Debian's ``chromium`` (``/usr/bin/chromium``, or ``$WHEELSIM_CHROMIUM``)
driven by Playwright's Python client; a downloaded browser is never used. The real server
(``wheelsim serve --rig sim``, the 3-D view on) runs as a subprocess with a fresh SQLite
database, and a clinician's session with the rider ``steady`` runs throughout. Each row is a
fresh page of ``#/live`` (1280×900) signed in with the bench's cookie: it waits for live
samples, fills the plot buffers with ``--history-s`` of synthetic 50 Hz history through the
dashboard's hook ``window.wheelsimLoadHistory``, shows ``--window`` seconds, and then counts
the plots' frames (``window.wheelsimPlotStats.frames``) from an animation-frame callback for
``--seconds``: frames per whole second (p50, min), JS time per frame, and main-thread long
tasks (> 50 ms; a same-origin 3-D view's frame would share the thread and count too). Row
one has the 3-D view off (``?viewer=off``), for comparison; row two has it embedded as the
live page ships it (its frame-rate cap, the server's shadow setting), measured once viser's
canvas is up and with the chair moving. Row two also says what the view was and did, read
from viser's own hooks in its frame: its canvas in pixels and the device pixel ratio, the
frame cap, the lowest cap the page's governor asked for (``ViewCapGovernor``: the plots
first), the lights casting shadows, the frames three.js rendered per second and how far
the chair moved in the view's scene. ``--busy N`` keeps N processes spinning throughout: the
busy machine that governor is for, on purpose rather than by the VM's neighbours. The
loop's jitter over each row, and over as long with no page open before them (the
reference), comes from the recorded telemetry: a browser rendering WebGL without a GPU
competes with the loop for the CPU.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime as dt
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit

import httpx
import numpy as np
from playwright.sync_api import Browser, Frame, Page, Playwright, WebSocket, sync_playwright
from playwright.sync_api import Error as PlaywrightError

from app.bench_api_client import patient_body
from app.bench_api_loop import Window, fault_events, window_figures
from app.bench_api_server import ApiBenchError, ServerUnderTest, bench_database
from app.cli.errors import UsageError
from app.cli.output import print_json, print_table, progress_bar

CHROMIUM_ENV = "WHEELSIM_CHROMIUM"
DEFAULT_CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = (
    "--no-sandbox",
    "--disable-gpu",
    # The machine's network is closed: without these Chromium stalls on its own requests.
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
)
VIEWPORT = {"width": 1280, "height": 900}
TARGET_FPS = 30.0
WINDOWS_S = (30, 120, 600, 3600)
HISTORY_MAX_S = 5242.0  # the ring buffers: 2**18 samples at 50 Hz
BENCH_USER = "bench-dashboard"
SCENARIO = "mixed_course"  # the longest built-in route: the rider still pushes at the end
RUNNING_TIMEOUT_S = 120.0
PAGE_TIMEOUT_S = 60.0
WARMUP_S = 2.0
OWN_FAULTS_TOLERATED = 3


class BrowserMissingError(Exception):
    """No Chromium where we look: one line saying what to install."""


def chromium_executable() -> str:
    """Debian's Chromium, or ``$WHEELSIM_CHROMIUM``; :class:`BrowserMissingError` if absent."""
    path = os.environ.get(CHROMIUM_ENV) or DEFAULT_CHROMIUM
    if not (os.path.isfile(path) and os.access(path, os.X_OK)):
        raise BrowserMissingError(
            f"no Chromium at {path}: install Debian's package (apt-get install chromium) "
            f"or set {CHROMIUM_ENV} to its path (a downloaded browser is never used)"
        )
    return path


def launch_chromium(playwright: Playwright) -> Browser:
    """Headless Chromium with the flags a closed network and no GPU need."""
    return playwright.chromium.launch(
        executable_path=chromium_executable(), args=list(CHROMIUM_ARGS), headless=True
    )


# Runs in the page: counts the plots' frames from an animation-frame callback (one per
# frame, like the plots' own loop), with each frame's JS time and the long tasks.
MEASURE_JS = """async (seconds) => {
  const stats = window.wheelsimPlotStats;
  const frames = [], frameMs = [], longTasks = [];
  const observer = new PerformanceObserver((list) => {
    for (const e of list.getEntries()) longTasks.push([e.startTime, e.duration]);
  });
  observer.observe({ type: "longtask" });
  const t0 = performance.now(), frames0 = stats.frames, points0 = stats.points;
  let last = stats.frames;
  await new Promise((done) => {
    const tick = () => {
      const now = performance.now();
      for (; last < stats.frames; last++) {
        frames.push(now - t0);
        frameMs.push(stats.lastFrameMs);
      }
      if (now - t0 >= seconds * 1000) done(); else requestAnimationFrame(tick);
    };
    requestAnimationFrame(tick);
  });
  observer.disconnect();
  return { elapsedMs: performance.now() - t0, frames, frameMs, frameCount: stats.frames - frames0,
           longTasks: longTasks.filter(([s]) => s >= t0), points0, points: stats.points,
           drawnPoints: stats.drawnPoints, windowS: stats.windowS };
}"""


# Runs in the 3-D view's frame (another site by default, so Playwright evaluates it there,
# not through the page): viser's test hooks on its window — three.js' renderer counters
# and scene, the chair's node — and the cap the live page put on it, if it could.
VIEWER_JS = """() => {
  const hooks = window.__viserTestpoints, mutable = window.__viserMutable;
  if (!hooks || !mutable || !mutable.scene || !mutable.canvas) return null;
  let shadowLights = 0;
  mutable.scene.traverse((o) => { if (o.isLight && o.castShadow) shadowLights += 1; });
  const node = mutable.nodeRefFromName["/chair"];
  const c = mutable.canvas;
  return { at: performance.now(), frames: hooks.rendererInfo.render.frame,
           canvasPx: [c.width, c.height], cssPx: [c.clientWidth, c.clientHeight],
           dpr: window.devicePixelRatio,
           capHz: window.__wheelsimFrameCap ? window.__wheelsimFrameCap.hz : null,
           shadowLights, chair: node ? [node.position.x, node.position.y, node.position.z] : null };
}"""
# Runs in the page: how it embedded the view (the WebGL renderer it found, cross-site).
EMBED_JS = """() => {
  const box = document.getElementById("viewer"), d = box.dataset;
  return { renderer: d.webglRenderer || "", crossSite: d.crossSite === "true",
           src: document.getElementById("viewer-frame").getAttribute("src"),
           askedHz: d.frameCapHz ? Number(d.frameCapHz) : null,
           lowestHz: d.frameCapLowestHz ? Number(d.frameCapLowestHz) : null,
           capChanges: d.frameCapChanges ? Number(d.frameCapChanges) : 0,
           capChangedMs: d.frameCapChangedMs ? Number(d.frameCapChangedMs) : null,
           pageNowMs: performance.now() };
}"""


def _view_frame(page: Page) -> Frame | None:
    for frame in page.frames:
        if frame is not page.main_frame and "/viewer/" in frame.url:
            return frame
    return None


def _view_state(page: Page) -> dict[str, Any] | None:
    frame = _view_frame(page)
    state = frame.evaluate(VIEWER_JS) if frame is not None else None
    if state is None:
        return None
    return {**state, **page.evaluate(EMBED_JS)}


def _socket_path(url: str) -> str:
    """``/viewer/t/<ticket>`` (the cross-site frame's socket) counts as ``/viewer``."""
    path = urlsplit(url).path.rstrip("/")
    return "/viewer" if path.startswith("/viewer/t/") else path


@dataclass(frozen=True)
class DashboardBenchConfig:
    history_s: float = 3600.0
    seconds: float = 10.0
    window_s: int = 3600
    busy: int = 0  # processes spinning on the CPU throughout: a busy neighbour, on purpose


BUSY_MAX_S = 900.0  # each busy process stops by itself after this, whatever happens to us
BUSY_CODE = "import time\nend = time.monotonic() + {s}\nwhile time.monotonic() < end:\n    pass\n"


@contextlib.contextmanager
def busy_processes(count: int) -> Iterator[None]:
    """``count`` Python processes spinning at normal priority for the block: the busy
    machine the governor of the view's frame rate is for, made on purpose."""
    procs = [
        subprocess.Popen([sys.executable, "-c", BUSY_CODE.format(s=BUSY_MAX_S)])
        for _ in range(count)
    ]
    try:
        yield
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait(5.0)


def _ok(reply: httpx.Response, what: str) -> Any:
    if reply.status_code >= 300:
        raise ApiBenchError(f"{what}: HTTP {reply.status_code}: {reply.text[:200]}")
    return reply.json()


def _engine(http: httpx.Client) -> dict[str, Any]:
    engine: dict[str, Any] = _ok(http.get("/api/health"), "health")["engine"]
    return engine


def _start_session(http: httpx.Client, password: str) -> tuple[int, dict[str, str]]:
    body = {"username": BENCH_USER, "password": password}
    headers = {"X-CSRF-Token": _ok(http.post("/api/auth/login", json=body), "login")["csrf_token"]}
    scenario = next(
        (s for s in _ok(http.get("/api/scenarios"), "scenarios") if s["name"] == SCENARIO), None
    )
    if scenario is None:
        raise ApiBenchError(f"the server has no scenario {SCENARIO!r}")
    patient = _ok(
        http.post("/api/patients", json=patient_body("BENCH-DASH"), headers=headers), "patient"
    )
    session = {
        "patient_id": patient["id"],
        "wheelchair_id": patient["wheelchairs"][0]["id"],
        "scenario_id": scenario["id"],
        "scheduled_at": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "rider": "steady",
    }
    sid = int(_ok(http.post("/api/sessions", json=session, headers=headers), "session")["id"])
    _ok(http.post(f"/api/sessions/{sid}/start", headers=headers), "start session")
    return sid, headers


def _ensure_running(http: httpx.Client, sid: int, headers: dict[str, str]) -> None:
    """Until the engine runs. A fault the loop raised by itself (``deadline_overrun`` on a
    machine that cannot keep it on time; listed in the output) is cleared and the session
    resumed, at most :data:`OWN_FAULTS_TOLERATED` times: a still chair would flatter row two."""
    deadline, state, recovered = time.monotonic() + RUNNING_TIMEOUT_S, "?", 0
    while time.monotonic() < deadline:
        engine = _engine(http)
        state = engine.get("state", "?")
        if state == "running":
            return
        if state == "fault" and engine.get("fault") == "deadline_overrun":
            if recovered == OWN_FAULTS_TOLERATED:
                raise ApiBenchError(f"the loop faulted by itself {recovered + 1} times")
            reply = http.post("/api/faults/clear", headers=headers)
            if reply.status_code == 409:  # the cause must have been gone 0.5 s
                time.sleep(0.2)
                continue
            _ok(reply, "clear fault")
            _ok(http.post(f"/api/sessions/{sid}/resume", headers=headers), "resume")
            recovered += 1
        elif state in ("fault", "estop", "offline"):
            raise ApiBenchError(f"the engine went to {state}: {engine.get('fault') or ''}")
        time.sleep(0.2)
    raise ApiBenchError(f"the engine did not run within {RUNNING_TIMEOUT_S:g} s ({state})")


def _measure_page(
    browser: Browser,
    base_url: str,
    cookie: str,
    viewer: bool,
    cfg: DashboardBenchConfig,
    start_window: Callable[[], Window],
) -> tuple[dict[str, Any], Window]:
    """One row: a fresh signed-in page of the live view; its figures and its window
    (``start_window`` waits for a running engine and says where the window starts)."""
    context = browser.new_context(viewport=VIEWPORT)  # type: ignore[arg-type]
    try:
        context.add_cookies([{"name": "wheelsim_session", "value": cookie, "url": base_url}])
        page = context.new_page()
        received = {"/viewer": 0, "/api/live": 0}  # WebSocket messages, as the network saw

        def on_socket(ws: WebSocket) -> None:
            path = _socket_path(ws.url)
            if path in received:
                ws.on(
                    "framereceived", lambda _payload: received.__setitem__(path, received[path] + 1)
                )

        page.on("websocket", on_socket)
        timeout_ms = 1e3 * PAGE_TIMEOUT_S
        # The page puts the session's recorded telemetry before the live samples once; that
        # must be done before the synthetic history goes before it all.
        with page.expect_response(lambda r: "/telemetry?" in r.url, timeout=timeout_ms) as got:
            page.goto(f"{base_url}/ui/#/live?viewer={'on' if viewer else 'off'}")
        got.value.finished()
        page.wait_for_function(
            "() => { const s = window.wheelsimPlotStats; return s && s.frames && s.points; }",
            timeout=timeout_ms,
        )
        page.wait_for_timeout(500)  # the backfill's prepend runs after its JSON is parsed
        held = int(page.evaluate("(s) => window.wheelsimLoadHistory(s)", cfg.history_s))
        page.select_option("#plot-window", str(cfg.window_s))
        if viewer:
            page.frame_locator("#viewer-frame").locator("canvas").first.wait_for(timeout=timeout_ms)
        page.wait_for_timeout(1e3 * WARMUP_S)
        window = start_window()
        before = dict(received)
        view0 = _view_state(page) if viewer else None
        raw = page.evaluate(MEASURE_JS, cfg.seconds)
        view1 = _view_state(page) if viewer else None
        counts = {k: v - before[k] for k, v in received.items()}
    finally:
        context.close()
    if viewer and (view0 is None or view1 is None):
        raise ApiBenchError("the 3-D view's frame has no viser scene to read")
    row = _row(raw, viewer, held, counts)
    row["view"] = _view(view0, view1) if view0 is not None and view1 is not None else None
    return row, window


def _view(v0: dict[str, Any], v1: dict[str, Any]) -> dict[str, Any]:
    """What the embedded view was (at the row's end) and did over the row."""
    a, b = v0["chair"], v1["chair"]
    moved = math.dist(a, b) if a is not None and b is not None else math.nan
    return {
        "canvas_px": v1["canvasPx"],
        "css_px": v1["cssPx"],
        "device_pixel_ratio": v1["dpr"],
        "frame_cap_hz": v1["capHz"],  # the frame's own, at the row's end
        "cap_asked_hz": v1["askedHz"],  # what the page's governor asks for, at the end
        "cap_lowest_hz": v1["lowestHz"],  # since the page opened
        "cap_changes": v1["capChanges"],
        # > 0: the governor's last change came this long before the row began; < 0 inside it
        "cap_last_change_before_row_s": (
            (v0["pageNowMs"] - v1["capChangedMs"]) / 1e3 if v1["capChangedMs"] else None
        ),
        "webgl_renderer": v1["renderer"],
        "cross_site": v1["crossSite"],
        "frame_src_origin": urlsplit(v1["src"]).netloc or "(same origin)",
        "shadow_casting_lights": v1["shadowLights"],
        "frames_per_s": (v1["frames"] - v0["frames"]) / ((v1["at"] - v0["at"]) / 1e3),
        "chair_moved_m": moved,
    }


def _row(raw: dict[str, Any], viewer: bool, held: int, received: dict[str, int]) -> dict[str, Any]:
    elapsed_s = raw["elapsedMs"] / 1e3
    whole = max(1, int(elapsed_s))
    t = np.asarray(raw["frames"], dtype=np.float64) / 1e3
    per_second = np.bincount(t[t < whole].astype(int), minlength=whole)
    ms = np.asarray(raw["frameMs"] or [math.nan], dtype=np.float64)
    gaps = np.diff(t) * 1e3 if len(t) > 1 else np.asarray([math.nan])
    tasks = np.asarray([d for _, d in raw["longTasks"]] or [0.0], dtype=np.float64)
    return {
        "viewer": viewer,
        "window_s": raw["windowS"],
        "samples_held": held,
        "points_end": raw["points"],
        "drawn_points": raw["drawnPoints"],
        "live_samples_per_s": (raw["points"] - raw["points0"]) / elapsed_s,
        "fps": {
            "p50": float(np.median(per_second)),
            "min": int(per_second.min()),
            "mean": raw["frameCount"] / elapsed_s,
            "per_second": per_second.tolist(),
        },
        "frame_js_ms": {
            "p50": float(np.nanmedian(ms)),
            "p99": float(np.nanquantile(ms, 0.99)),
            "max": float(np.nanmax(ms)),
        },
        "longest_gap_ms": float(np.nanmax(gaps)),
        "long_tasks": {
            "count": len(raw["longTasks"]),
            "total_ms": float(tasks.sum()) if raw["longTasks"] else 0.0,
            "max_ms": float(tasks.max()),
        },
        "live_messages_per_s": received["/api/live"] / elapsed_s,
        "viewer_messages_per_s": received["/viewer"] / elapsed_s,
        "met": int(per_second.min()) >= TARGET_FPS,
    }


def run_dashboard_bench(cfg: DashboardBenchConfig, progress: Any = None) -> dict[str, Any]:
    chromium_executable()  # fail before starting anything
    rows: list[dict[str, Any]] = []
    windows: list[Window] = []
    with (
        bench_database("wheelsim-bench-dashboard-", BENCH_USER) as (data_dir, db_url, password),
        busy_processes(cfg.busy),
    ):
        server = ServerUnderTest(data_dir, db_url, viewer=True)
        try:
            with httpx.Client(base_url=server.base_url, timeout=30.0) as http:
                server.wait_healthy(http, PAGE_TIMEOUT_S)
                sid, headers = _start_session(http, password)
                cookie = str(http.cookies["wheelsim_session"])

                def start_window() -> Window:
                    _ensure_running(http, sid, headers)
                    return Window(float(_engine(http)["t_s"]), cfg.seconds)

                windows.append(start_window())
                time.sleep(cfg.seconds)  # the loop with no page open: the reference
                if progress is not None:
                    progress(1 / 3)
                with sync_playwright() as pw:
                    browser = launch_chromium(pw)
                    try:
                        for i, viewer in enumerate((False, True)):
                            row, window = _measure_page(
                                browser, server.base_url, cookie, viewer, cfg, start_window
                            )
                            rows.append(row)
                            windows.append(window)
                            if progress is not None:
                                progress((i + 2) / 3)
                    finally:
                        browser.close()
                end = _engine(http)
                _ok(http.post(f"/api/sessions/{sid}/stop", headers=headers), "stop session")
        except PlaywrightError as exc:
            raise ApiBenchError(f"in the browser: {str(exc).splitlines()[0]}") from None
        except httpx.HTTPError as exc:
            raise ApiBenchError(f"talking to the server: {exc}; log: {server.log_tail()}") from None
        finally:
            exit_code = server.stop()
        rate_hz = float(end.get("rate_hz", 1000.0))
        try:
            loops = window_figures(db_url, sid, windows, rate_hz)
        except LookupError as exc:
            raise ApiBenchError(str(exc)) from None
        faults = fault_events(db_url, sid)
    for row, loop in zip(rows, loops[1:], strict=True):
        row["loop"] = loop.as_dict()
    return {
        "history_s": cfg.history_s,
        "seconds": cfg.seconds,
        "window_s": cfg.window_s,
        "viewport": f"{VIEWPORT['width']}x{VIEWPORT['height']}",
        "busy_processes": cfg.busy,
        "chromium": chromium_executable(),
        "target_fps": TARGET_FPS,
        "loop_no_page": loops[0].as_dict(),
        "rows": rows,
        "server": {
            "engine_state_end": str(end.get("state")),
            "rate_hz": rate_hz,
            "exit_code": exit_code,
            "faults": faults,
        },
    }


def report_rows(out: dict[str, Any]) -> list[tuple[Any, ...]]:
    """Rows ``(figure, no page, 3-D view off, 3-D view on)`` for a table."""
    off, on = out["rows"]

    def page(f: Any) -> tuple[Any, Any, Any]:
        return "", f(off), f(on)

    def loop(f: Any) -> tuple[Any, Any, Any]:
        return f(out["loop_no_page"]), f(off["loop"]), f(on["loop"])

    def ms(r: dict[str, Any]) -> str:
        return "{p50:.1f} / {p99:.1f} / {max:.1f}".format(**r["frame_js_ms"])

    def view(f: Any) -> tuple[Any, Any, Any]:
        return "", "—", f(on["view"])

    def canvas(v: dict[str, Any]) -> str:
        (w, h), (cw, ch) = v["canvas_px"], v["css_px"]
        return f"{w}×{h} ({cw}×{ch} CSS px at {v['device_pixel_ratio']:g})"

    def config(v: dict[str, Any]) -> str:
        cap = f"{v['frame_cap_hz']:g} Hz" if v["frame_cap_hz"] else "none"
        return f"{cap} / {v['shadow_casting_lights']}"

    def governor(v: dict[str, Any]) -> str:
        if v["cap_lowest_hz"] is None:
            return "none"
        before = v["cap_last_change_before_row_s"]
        when = f", last {before:.1f} s before the row" if before is not None else ""
        return f"{v['cap_lowest_hz']:g} Hz / {v['cap_changes']}{when}"

    rows: list[tuple[Any, ...]] = [
        ("plot frames per second: p50", *page(lambda r: r["fps"]["p50"])),
        ("plot frames per second: quietest second", *page(lambda r: r["fps"]["min"])),
        ("plot frames per second: mean", *page(lambda r: r["fps"]["mean"])),
        ("longest gap between frames ms", *page(lambda r: r["longest_gap_ms"])),
        ("JS per frame ms (p50 / p99 / max)", *page(ms)),
        (
            "long tasks > 50 ms (count / total ms)",
            *page(lambda r: f"{r['long_tasks']['count']} / {r['long_tasks']['total_ms']:.0f}"),
        ),
        ("samples held per series", *page(lambda r: r["points_end"])),
        ("vertices drawn in the last frame", *page(lambda r: r["drawn_points"])),
        ("live messages per s reaching the page", *page(lambda r: r["live_messages_per_s"])),
        ("live samples into the plot buffers per s", *page(lambda r: r["live_samples_per_s"])),
        ("3-D view messages per s (browser)", *page(lambda r: r["viewer_messages_per_s"])),
        ("3-D view embedded from", *view(lambda v: v["frame_src_origin"])),
        ("3-D view canvas px", *view(canvas)),
        ("3-D view frame cap at the end / shadow-casting lights", *view(config)),
        ("3-D view cap: lowest the page asked / changes", *view(governor)),
        ("3-D view frames rendered per s", *view(lambda v: v["frames_per_s"])),
        ("3-D view: chair moved in its scene m", *view(lambda v: v["chair_moved_m"])),
        ("loop jitter p99 µs", *loop(lambda w: w["jitter_us"]["p99"])),
        ("loop jitter max µs", *loop(lambda w: w["jitter_us"]["max"])),
        ("loop missed deadlines", *loop(lambda w: w["missed"])),
        ("share of ticks running", *loop(lambda w: w["running_share"])),
        (f"target: every second ≥ {out['target_fps']:g} fps", *page(lambda r: r["met"])),
    ]
    rows += [(f"engine event {e}", "", "", "") for e in out["server"]["faults"]]
    return rows


def run(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.history_s) and 0.0 <= args.history_s <= HISTORY_MAX_S):
        raise UsageError(
            f"--history-s = {args.history_s:g} is out of range: allowed 0 to {HISTORY_MAX_S:g}"
        )
    if not (math.isfinite(args.seconds) and 2.0 <= args.seconds <= 600.0):
        raise UsageError(f"--seconds = {args.seconds:g} is out of range: allowed 2 to 600")
    cores = os.cpu_count() or 1
    if not 0 <= args.busy <= cores:
        raise UsageError(f"--busy = {args.busy} is out of range: allowed 0 to {cores} (cores)")
    cfg = DashboardBenchConfig(
        history_s=args.history_s, seconds=args.seconds, window_s=args.window, busy=args.busy
    )
    try:
        with progress_bar(
            "bench dashboard: no page, view off, view on", enabled=not args.json
        ) as bar:
            out = run_dashboard_bench(cfg, bar)
    except (ApiBenchError, BrowserMissingError) as exc:
        raise UsageError(str(exc)) from None
    if args.json:
        print_json(out)
        return 0
    print_table(
        f"Live page in headless Chromium ({out['viewport']}, software rendering), "
        f"{cfg.history_s:g} s of history, last {cfg.window_s} s shown, {cfg.seconds:g} s per row, "
        "a virtual-rider session running"
        + (f", {cfg.busy} busy process(es) spinning throughout" if cfg.busy else ""),
        ["figure", "no page open", "3-D view off", "3-D view on"],
        report_rows(out),
    )
    return 0
