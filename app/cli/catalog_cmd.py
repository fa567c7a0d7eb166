"""``wheelsim scenarios``, ``wheelsim riders`` and ``wheelsim params``: what is built in."""

from __future__ import annotations

import argparse
from typing import Any

from app.cli.output import print_json, print_table
from engine.params import describe_parameters
from engine.rider_profile import list_riders
from engine.scenario import list_scenarios


def add_parser(sub: Any) -> None:
    p = sub.add_parser("scenarios", help="list the built-in scenarios")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run_scenarios)
    p = sub.add_parser("riders", help="list the built-in virtual riders")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run_riders)
    p = sub.add_parser("params", help="list every parameter --set accepts, with unit and range")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run_params)


def run_scenarios(args: argparse.Namespace) -> int:
    rows = list_scenarios()
    if args.json:
        print_json(rows)
        return 0
    print_table(
        "Built-in scenarios",
        ["name", "length m", "max grade %", "max cross-slope %", "surfaces", "rider", "title"],
        [
            (
                r["name"],
                r["length_m"],
                r["max_grade_pct"],
                r["max_cross_slope_pct"],
                ", ".join(r["surfaces"]),
                r["default_rider"],
                r["title"],
            )
            for r in rows
        ],
    )
    return 0


def run_riders(args: argparse.Namespace) -> int:
    rows = list_riders()
    if args.json:
        print_json(rows)
        return 0
    keys = [k for k in rows[0] if k not in ("description",)] if rows else []
    keys = keys[:8]
    print_table("Built-in virtual riders", keys, [[r.get(k, "") for k in keys] for r in rows])
    return 0


def run_params(args: argparse.Namespace) -> int:
    rows = describe_parameters()
    if args.json:
        print_json(rows)
        return 0
    print_table(
        "Parameters (use --set NAME=VALUE)",
        ["name", "default", "unit", "min", "max", "meaning"],
        [
            (r["name"], r["default"], r["unit"], _blank(r["min"]), _blank(r["max"]), r["doc"])
            for r in rows
        ],
    )
    return 0


def _blank(value: object) -> object:
    return "" if value is None else value
