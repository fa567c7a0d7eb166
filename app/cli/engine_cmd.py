"""``wheelsim engine`` (the loop process, standalone) and ``wheelsim bench loop``.

``engine`` starts the real-time loop on the chosen rig and keeps it company: it beats the
app heartbeat, prints the state once a second, and on Ctrl-C shuts the loop down with the
motors safe. ``bench loop`` runs a session with a virtual rider for ``--seconds`` (with an
optional web workload in other processes) and reports the loop's timing figures.
"""

from __future__ import annotations

import argparse
import math
import signal
import statistics
import time
from typing import Any

from app.cli.errors import UsageError
from app.cli.numbers import decimal_float
from app.cli.output import print_json, print_table
from app.engine_host import EngineConfig, EngineError, EngineHandle, SessionSpec
from engine.codes import STATE_CODES

STATE_NAMES = {v: k for k, v in STATE_CODES.items()}


def add_parser(sub: Any) -> None:
    p = sub.add_parser("engine", help="run the real-time engine loop standalone")
    p.add_argument("--rig", choices=["sim", "serial"], default="sim")
    p.add_argument("--port", metavar="URL", help="serial port or pyserial URL (serial rig)")
    p.add_argument("--rate", type=decimal_float, default=1000.0, metavar="HZ")
    p.add_argument("--scenario", default="mixed_course")
    p.add_argument("--rider", default="steady", help="virtual rider (sim rig); 'none' for none")
    p.add_argument(
        "--seconds", type=decimal_float, help="stop after this long (default: until Ctrl-C)"
    )
    p.add_argument("--start", action="store_true", help="arm and start the session at once")
    p.set_defaults(func=run_engine)


def add_bench_parser(bsub: Any) -> None:
    b = bsub.add_parser("loop", help="loop timing: jitter percentiles and missed deadlines")
    b.add_argument("--seconds", type=decimal_float, default=20.0)
    b.add_argument("--rate", type=decimal_float, default=1000.0, metavar="HZ")
    b.add_argument("--load", choices=["none", "web"], default="none")
    b.add_argument("--no-baseline", action="store_true", help="skip the empty-tick baseline run")
    b.add_argument("--json", action="store_true")
    b.set_defaults(func=run_bench_loop)


def _config(args: argparse.Namespace, rider: str | None, max_s: float | None) -> EngineConfig:
    if not (math.isfinite(args.rate) and 100.0 <= args.rate <= 5000.0):
        raise UsageError(f"--rate = {args.rate:g} is out of range: allowed 100 to 5000 Hz")
    return EngineConfig(
        rig=getattr(args, "rig", "sim"),
        port=getattr(args, "port", None),
        rate_hz=args.rate,
        cpu=1,
        session=SessionSpec(scenario=getattr(args, "scenario", "mixed_course"), rider=rider),
        max_seconds=max_s,
    )


def _wait_state(handle: EngineHandle, state: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        handle.beat()
        if handle.status().state == STATE_CODES[state]:
            return
        time.sleep(0.02)
    got = STATE_NAMES.get(handle.status().state, "?")
    raise EngineError(f"the engine did not reach {state} within {timeout_s:g} s (state {got})")


def _arm_and_start(handle: EngineHandle) -> None:
    reply = handle.command("arm")
    if not reply.accepted:
        raise EngineError(reply.reason)
    _wait_state(handle, "ready", 30.0)
    reply = handle.command("start")
    if not reply.accepted:
        raise EngineError(reply.reason)


def run_engine(args: argparse.Namespace) -> int:
    rider = None if args.rider == "none" else args.rider
    try:
        handle = EngineHandle(_config(args, rider, None)).start()
    except EngineError as exc:
        raise UsageError(str(exc)) from None
    stop = {"now": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    print(f"engine running: rt {handle.rt}")
    try:
        if args.start:
            _arm_and_start(handle)
        t_end = None if args.seconds is None else time.monotonic() + args.seconds
        next_print = 0.0
        while not stop["now"] and handle.alive and (t_end is None or time.monotonic() < t_end):
            handle.beat()
            now = time.monotonic()
            if now >= next_print:
                st = handle.status()
                print(
                    f"t={st.t_s:8.2f} s  state={STATE_NAMES.get(st.state, '?'):8s} "
                    f"fault={st.fault}  missed={st.missed}  max_jitter={st.jitter_max_us:.0f} µs"
                )
                next_print = now + 1.0
            time.sleep(0.02)
    except KeyboardInterrupt:
        pass
    except EngineError as exc:
        handle.stop()
        raise UsageError(str(exc)) from None
    final = handle.stop()
    print(f"engine stopped: {final.get('report', final)}")
    return 0


def _fault_label(number: int) -> str:
    from engine.codes import FAULT_CODES

    names = {v: k for k, v in FAULT_CODES.items()}
    return names.get(number, str(number))


def _baseline(seconds: float, rate_hz: float) -> dict[str, Any]:
    """The empty-tick loop in its own real-time process: what this machine allows now."""
    import multiprocessing as mp

    from engine.live.rtsched import bare_loop_jitter

    ctx = mp.get_context("spawn")
    with ctx.Pool(1) as pool:
        result: dict[str, Any] = pool.apply(
            bare_loop_jitter, (seconds, round(1e9 / rate_hz), 80, 1)
        )
    return result


def run_bench_loop(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.seconds) and 1.0 <= args.seconds <= 3600.0):
        raise UsageError(f"--seconds = {args.seconds:g} is out of range: allowed 1 to 3600")
    from app.bench_load import WebLoad

    handle = EngineHandle(_config(args, "steady", None)).start()
    load = None
    try:
        if args.load == "web":
            # Started first: spawning the server takes seconds, and the app heartbeat must
            # keep beating while the session runs.
            load = WebLoad(seconds=args.seconds + 40.0)
            load.start()
        _arm_and_start(handle)
        handle.channel.drain_telemetry(10**7)  # count from here
        end = time.monotonic() + args.seconds
        lateness: list[float] = []
        states: list[float] = []
        faults: dict[int, int] = {}
        while time.monotonic() < end:
            handle.beat()
            for row in handle.channel.drain_telemetry():
                lateness.append(row[-2])
                states.append(row[17])
                code = int(row[18])
                faults[code] = faults.get(code, 0) + 1
            time.sleep(0.01)
        load_stats = load.stop() if load is not None else {}
    finally:
        final = handle.stop()
    baseline: dict[str, Any] = {}
    if not args.no_baseline:
        baseline = _baseline(min(args.seconds, 10.0), args.rate)
    report = final.get("report", {})
    jitter = report.get("jitter_us", {})
    running = sum(1 for s in states if s == STATE_CODES["running"])
    out = {
        "rate_hz": args.rate,
        "load": args.load,
        "seconds": args.seconds,
        "ticks": report.get("ticks", 0),
        "missed": report.get("missed", 0),
        "jitter_us": {k: jitter.get(k) for k in ("p50", "p99", "p999", "max")},
        "rt_priority": bool(handle.rt.get("sched_fifo")),
        "memory_locked": bool(handle.rt.get("memory_locked")),
        "rt_notes": handle.rt.get("notes", []),
        "telemetry_samples": len(lateness),
        "telemetry_lost": handle.channel.lost_samples,
        "running_share": running / len(states) if states else 0.0,
        "lateness_us_median": statistics.median(lateness) if lateness else None,
        "web_load": load_stats,
        "faults_seen": {_fault_label(k): v for k, v in faults.items() if k},
        "baseline_empty_tick": baseline,
    }
    if args.json:
        print_json(out)
        return 0
    print_table(
        f"Loop timing at {args.rate:g} Hz for {args.seconds:g} s, load {args.load}",
        ["figure", "value"],
        [
            ("ticks", out["ticks"]),
            ("missed deadlines", out["missed"]),
            ("jitter p50 µs", jitter.get("p50")),
            ("jitter p99 µs", jitter.get("p99")),
            ("jitter p99.9 µs", jitter.get("p999")),
            ("jitter max µs", jitter.get("max")),
            ("SCHED_FIFO", out["rt_priority"]),
            ("memory locked", out["memory_locked"]),
            ("share of ticks in running", out["running_share"]),
            ("telemetry samples read / lost", f"{len(lateness)} / {out['telemetry_lost']}"),
            (
                "web requests (errors)",
                f"{load_stats.get('requests', 0)} ({load_stats.get('errors', 0)})",
            ),
            ("faults seen (ticks)", out["faults_seen"] or "none"),
            (
                "baseline, empty tick: p99 / p99.9 / max µs, missed",
                f"{baseline.get('p99')} / {baseline.get('p999')} / {baseline.get('max')}, "
                f"{baseline.get('missed')}"
                if baseline
                else "skipped",
            ),
        ],
    )
    return 0
