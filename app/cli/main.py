"""Entry point of the ``wheelsim`` console script.

Each command lives in its own module exposing ``add_parser(subparsers)`` (which registers
the command and sets ``func``) and a ``run(args) -> int``. Every error a user can cause
(unknown scenario, out-of-range parameter, malformed file) is printed as one line and
exits with code 2; a traceback means a bug.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from app.cli import (
    bench_cmd,
    calibrate_cmd,
    catalog_cmd,
    db_cmd,
    emulator_cmd,
    engine_cmd,
    report_cmd,
    reproduce_cmd,
    serve_cmd,
    simulate_cmd,
    user_cmd,
)
from app.cli.errors import EXIT_USAGE, UsageError
from app.engine_host import EngineError
from engine.calibration import CalibrationError
from engine.params import ParamError
from engine.rider_profile import RiderError
from engine.scenario_parse import ScenarioError

COMMANDS = (
    simulate_cmd,
    calibrate_cmd,
    catalog_cmd,
    bench_cmd,
    reproduce_cmd,
    emulator_cmd,
    engine_cmd,
    db_cmd,
    serve_cmd,
    user_cmd,
    report_cmd,
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"wheelsim: {message}\n")
        raise SystemExit(EXIT_USAGE)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="wheelsim",
        description="Manual-wheelchair roller-rig simulator and clinic (simulated rig by default).",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for module in COMMANDS:
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code: int = args.func(args)
        return code
    except (
        UsageError,
        ParamError,
        ScenarioError,
        RiderError,
        CalibrationError,
        EngineError,
    ) as exc:
        sys.stderr.write(f"wheelsim {args.command}: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write("wheelsim: interrupted\n")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
