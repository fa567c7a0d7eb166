"""``wheelsim bench …``: measured figures, printed as percentiles and ratios.

- ``bench fidelity``: every built-in scenario × both rendering modes × both controllers,
  one row each, with the RMS wheel-speed error, end-position error and real-time factor.
- ``bench sim``: the headless loop's speed — a simulated session of ``--minutes`` repeated
  ``--repeat`` times, real-time factor quoted as median and range (the machine is shared).
- ``bench api``: API latency with concurrent clients on the real server, and the loop's
  jitter idle and under that load (:mod:`app.bench_api`).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
from typing import Any

from app.cli.errors import UsageError
from app.cli.numbers import decimal_float, decimal_int
from app.cli.output import print_json, print_table, progress_bar
from app.cli.simulate_cmd import check_duration
from app.simulation import simulate
from drivers.native import status as native_status
from engine.params import SimParams, with_overrides
from engine.rider_profile import load_rider
from engine.scenario import builtin_scenario_names, load_scenario

MODES = ("admittance", "paper")
CONTROLLERS = ("lqr", "pid")


def add_parser(sub: Any) -> None:
    p = sub.add_parser("bench", help="benchmarks (fidelity, sim, api, …)")
    bsub = p.add_subparsers(dest="bench", required=True)
    f = bsub.add_parser("fidelity", help="rendering fidelity per scenario, mode and controller")
    f.add_argument(
        "--duration", type=decimal_float, default=30.0, metavar="S", help="per run (30 s)"
    )
    f.add_argument("--seed", type=decimal_int, default=0)
    f.add_argument(
        "--seeds",
        type=_seed_range,
        metavar="A-B",
        help="also run seeds A to B and report the worst beside --seed's figure",
    )
    f.add_argument("--rate", type=decimal_float, default=1000.0, metavar="HZ")
    f.add_argument("--scenario", action="append", help="only these (repeatable)")
    f.add_argument("--mode", action="append", choices=MODES, help="only these modes")
    f.add_argument("--controller", action="append", choices=CONTROLLERS)
    f.add_argument("--json", action="store_true")
    f.set_defaults(func=run_fidelity)
    s = bsub.add_parser("sim", help="headless speed: real-time factor of the rendered loop")
    s.add_argument("--minutes", type=decimal_float, default=10.0)
    s.add_argument("--repeat", type=decimal_int, default=3)
    s.add_argument("--scenario", default="mixed_course")
    s.add_argument("--rate", type=decimal_float, default=1000.0, metavar="HZ")
    s.add_argument("--seed", type=decimal_int, default=0, help="first seed (run i uses seed + i)")
    s.add_argument(
        "--compare-interpreted",
        action="store_true",
        help="also time each run interpreted (WHEELSIM_NATIVE=0, in a child process), interleaved",
    )
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=run_sim)
    a = bsub.add_parser("api", help="API latency under concurrent clients, and the loop's jitter")
    a.add_argument("--clients", type=decimal_int, default=50)
    a.add_argument(
        "--seconds", type=decimal_float, default=20.0, metavar="S", help="per phase (20 s)"
    )
    a.add_argument("--json", action="store_true")
    a.set_defaults(func=run_api)
    from app.cli import engine_cmd, faults_cmd, soak_cmd

    engine_cmd.add_bench_parser(bsub)
    faults_cmd.add_bench_parser(bsub)
    soak_cmd.add_bench_parser(bsub)
    pl = bsub.add_parser("platform", help="motion platform: tracking error and limits per scenario")
    pl.add_argument(
        "--duration", type=decimal_float, default=60.0, metavar="S", help="per scenario (60)"
    )
    pl.add_argument("--seed", type=decimal_int, default=0)
    pl.add_argument("--rate", type=decimal_float, default=1000.0, metavar="HZ")
    pl.add_argument("--tracker", choices=CONTROLLERS, default="lqr", help="tilt tracker (lqr)")
    pl.add_argument("--scenario", action="append", help="only these (no over-limit row)")
    pl.add_argument("--json", action="store_true")
    pl.set_defaults(func=run_platform)
    t = bsub.add_parser("telemetry", help="recording: bytes per sample, insert rate, CSV export")
    t.add_argument(
        "--minutes", type=decimal_float, default=10.0, help="session length recorded (10)"
    )
    t.add_argument("--repeat", type=decimal_int, default=3, help="CSV export runs, median (3)")
    t.add_argument("--json", action="store_true")
    t.set_defaults(func=run_telemetry)
    r = bsub.add_parser("report", help="wall time to build a session's report (PDF, tables)")
    r.add_argument("--minutes", type=decimal_float, default=60.0, help="session length (60)")
    r.add_argument("--repeat", type=decimal_int, default=3, help="builds, median (3)")
    r.add_argument("--json", action="store_true")
    r.set_defaults(func=run_report)
    v = bsub.add_parser("viewer", help="3-D view: update rate per browser, loop jitter")
    v.add_argument("--clients", type=decimal_int, default=10, help="browsers through /viewer (10)")
    v.add_argument(
        "--seconds", type=decimal_float, default=15.0, metavar="S", help="per phase (15)"
    )
    v.add_argument("--json", action="store_true")
    v.set_defaults(func=run_viewer)
    d = bsub.add_parser("dashboard", help="live page: plot frames per second in headless Chromium")
    d.add_argument(
        "--history-s", type=decimal_float, default=3600.0, metavar="S", help="history (3600)"
    )
    d.add_argument("--seconds", type=decimal_float, default=10.0, metavar="S", help="per row (10)")
    d.add_argument("--window", type=decimal_int, default=3600, choices=(30, 120, 600, 3600))
    d.add_argument(
        "--busy", type=decimal_int, default=0, metavar="N", help="processes spinning throughout (0)"
    )
    d.add_argument("--json", action="store_true")
    d.set_defaults(func=run_dashboard)


def run_dashboard(args: argparse.Namespace) -> int:
    try:
        from app.bench_dashboard import run
    except ImportError as exc:  # playwright is a dev dependency
        raise UsageError(f"bench dashboard needs {exc.name}: pip install 'wheelsim[dev]'") from None
    return run(args)


def run_viewer(args: argparse.Namespace) -> int:
    try:
        from app.bench_viewer import run
    except ImportError as exc:  # httpx is a dev dependency
        raise UsageError(f"bench viewer needs {exc.name}: pip install 'wheelsim[dev]'") from None
    return run(args)


def run_platform(args: argparse.Namespace) -> int:
    from app.bench_platform import run

    return run(args)


def run_report(args: argparse.Namespace) -> int:
    from app.bench_report import run

    return run(args)


def run_telemetry(args: argparse.Namespace) -> int:
    from app.bench_telemetry import run  # imports the database and pyarrow only when asked

    return run(args)


def _seed_range(text: str) -> range:
    """``A-B`` (inclusive, 0 ≤ A ≤ B, at most 100 seeds) for ``--seeds``."""
    try:
        a_text, b_text = text.split("-")
        a, b = int(a_text), int(b_text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected A-B, for example 0-9, got {text!r}") from None
    if not 0 <= a <= b or b - a >= 100:
        raise argparse.ArgumentTypeError(f"{text!r}: need 0 ≤ A ≤ B and at most 100 seeds")
    return range(a, b + 1)


def run_fidelity(args: argparse.Namespace) -> int:
    check_duration(args.duration)
    scenarios = args.scenario or builtin_scenario_names()
    modes = args.mode or list(MODES)
    controllers = args.controller or list(CONTROLLERS)
    combos = [(s, m, c) for s in scenarios for m in modes for c in controllers]
    rows: list[dict[str, Any]] = []
    with progress_bar("bench fidelity", enabled=not args.json) as progress:
        for i, (name, mode, ctrl) in enumerate(combos):
            scenario = load_scenario(name)
            rider = load_rider(scenario.default_rider)
            params = with_overrides(
                SimParams(),
                {
                    "control.mode": mode,
                    "control.controller": ctrl,
                    "control.rate_hz": repr(args.rate),
                },
            )
            res = simulate(params, scenario, rider, args.duration, seed=args.seed)
            row: dict[str, Any] = {
                "scenario": name,
                "mode": mode,
                "controller": ctrl,
                "rider": rider.name,
                "rms_speed_error_pct": res.fidelity.rms_speed_error_pct,
                "end_position_error_m": res.fidelity.end_position_error_m,
                "realtime_factor": res.realtime_factor,
                "distance_m": res.distance_m,
                "duration_s": args.duration,
            }
            if args.seeds is not None:
                per_seed = {
                    seed: simulate(
                        params, scenario, rider, args.duration, seed=seed
                    ).fidelity.rms_speed_error_pct
                    for seed in args.seeds
                }
                worst = max(per_seed, key=lambda k: per_seed[k])
                row["seeds"] = f"{args.seeds.start}-{args.seeds.stop - 1}"
                row["worst_rms_speed_error_pct"] = per_seed[worst]
                row["worst_seed"] = worst
            rows.append(row)
            if progress is not None:
                progress((i + 1) / len(combos))
    if args.json:
        print_json(rows)
        return 0
    print_table(
        f"Rendering fidelity, {args.duration:g} s per run at {args.rate:g} Hz, seed {args.seed}",
        [
            "scenario",
            "mode",
            "controller",
            "rms_speed_error_pct",
            "end_position_error_m",
            "realtime_factor",
            "distance_m",
            *(["worst_rms_pct (seeds)", "worst_seed"] if args.seeds is not None else []),
        ],
        [
            (
                r["scenario"],
                r["mode"],
                r["controller"],
                r["rms_speed_error_pct"],
                r["end_position_error_m"],
                r["realtime_factor"],
                r["distance_m"],
                *(
                    [f"{r['worst_rms_speed_error_pct']:.3f} ({r['seeds']})", r["worst_seed"]]
                    if args.seeds is not None
                    else []
                ),
            )
            for r in rows
        ],
    )
    return 0


def _spread(values: list[float]) -> dict[str, float]:
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def _interpreted_factor(args: argparse.Namespace, seed: int) -> float:
    """The same run in a child process on the interpreted sources (drivers/native.py)."""
    cmd = [sys.executable, "-m", "app.cli.main", "bench", "sim", "--json", "--repeat", "1"]
    cmd += ["--minutes", repr(args.minutes), "--scenario", args.scenario]
    cmd += ["--rate", repr(args.rate), "--seed", str(seed)]
    env = dict(os.environ, WHEELSIM_NATIVE="0")
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise UsageError(f"bench sim: the interpreted run failed: {out.stderr.strip()[-300:]}")
    figures = json.loads(out.stdout)
    if figures["compiled"]["active"]:
        raise UsageError("bench sim: the child run was not interpreted")
    return float(figures["realtime_factor"]["median"])


def run_sim(args: argparse.Namespace) -> int:
    if not 0.0 < args.minutes <= 240.0:
        raise UsageError(f"--minutes = {args.minutes:g} is out of range: allowed 0 to 240")
    if not 1 <= args.repeat <= 50:
        raise UsageError(f"--repeat = {args.repeat} is out of range: allowed 1 to 50")
    scenario = load_scenario(args.scenario)
    rider = load_rider(scenario.default_rider)
    params = with_overrides(SimParams(), {"control.rate_hz": repr(args.rate)})
    build = native_status()
    factors: list[float] = []
    walls: list[float] = []
    us_per_tick: list[float] = []
    interpreted: list[float] = []
    for seed in range(args.seed, args.seed + args.repeat):
        res = simulate(params, scenario, rider, args.minutes * 60.0, seed=seed)
        factors.append(res.realtime_factor)
        walls.append(res.recording.wall_s)
        us_per_tick.append(1e6 * res.recording.wall_s / res.recording.ticks)
        if args.compare_interpreted:
            interpreted.append(_interpreted_factor(args, seed))
    out: dict[str, Any] = {
        "scenario": args.scenario,
        "rate_hz": args.rate,
        "sim_s": args.minutes * 60.0,
        "repeat": args.repeat,
        "compiled": build.to_dict(),
        "realtime_factor": _spread(factors),
        "wall_s": _spread(walls),
        "us_per_tick": {"median": statistics.median(us_per_tick), "min": min(us_per_tick)},
        "target_realtime_factor": 100.0,
        "ratio_to_target": statistics.median(factors) / 100.0,
    }
    if interpreted:
        ratios = [c / i for c, i in zip(factors, interpreted, strict=True)]
        out["interpreted_realtime_factor"] = _spread(interpreted)
        out["speedup_vs_interpreted"] = _spread(ratios)
    if args.json:
        print_json(out)
        return 0
    rows: list[tuple[object, ...]] = [
        ("real-time factor ×", out["realtime_factor"]["median"], min(factors), max(factors)),
        ("loop wall time s", out["wall_s"]["median"], min(walls), max(walls)),
        ("µs per tick", out["us_per_tick"]["median"], min(us_per_tick), max(us_per_tick)),
        ("ratio to the 100× target", out["ratio_to_target"], "", ""),
    ]
    if interpreted:
        spread = out["interpreted_realtime_factor"]
        rows.append(("interpreted real-time ×", spread["median"], spread["min"], spread["max"]))
        speedup = out["speedup_vs_interpreted"]
        rows.append(("compiled / interpreted", speedup["median"], speedup["min"], speedup["max"]))
    kind = "compiled (mypyc)" if build.active else f"interpreted: {build.detail}"
    print_table(
        f"Headless loop speed: {args.minutes:g} min of {args.scenario} at {args.rate:g} Hz, "
        f"{args.repeat} runs, {kind}",
        ["figure", "median", "min", "max"],
        rows,
    )
    return 0


def run_api(args: argparse.Namespace) -> int:
    if not 1 <= args.clients <= 500:
        raise UsageError(f"--clients = {args.clients} is out of range: allowed 1 to 500")
    if not (math.isfinite(args.seconds) and 1.0 <= args.seconds <= 600.0):
        raise UsageError(f"--seconds = {args.seconds:g} is out of range: allowed 1 to 600")
    from app.bench_api import ApiBenchConfig, ApiBenchError, report_rows, run_api_bench

    cfg = ApiBenchConfig(clients=args.clients, seconds=args.seconds)
    try:
        with progress_bar("bench api: idle, then load", enabled=not args.json) as progress:
            out = run_api_bench(cfg, progress).as_dict()
    except ApiBenchError as exc:
        raise UsageError(str(exc)) from None
    if args.json:
        print_json(out)
        return 0
    print_table(
        f"API under {args.clients} clients, {args.seconds:g} s idle then {args.seconds:g} s "
        f"load, loop at {out['server']['rate_hz']:g} Hz",
        ["figure", "idle", "load", "load/idle"],
        report_rows(out),
    )
    return 0
