"""``wheelsim emulator``: the I/O board in software, on a pseudo-terminal or a serial URL.

With ``--pty`` (the default) it prints the path the host should open (one line, or JSON
with ``--json``); ``--tcp`` listens on loopback instead and prints a ``socket://`` URL (a
pty's bytes wait for an ordinary-priority kernel worker on a busy machine; a loopback
socket's do not), then runs until Ctrl-C or SIGTERM; ``--fault`` starts it with a fault
injected (see ``drivers.serial.FAULTS``).
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading
from typing import Any

from app.cli.errors import UsageError
from app.cli.numbers import decimal_int
from app.cli.output import print_json
from drivers.serial import FAULTS, BoardEmulator
from drivers.serial.emulator import LISTEN_TCP


def add_parser(sub: Any) -> None:
    p = sub.add_parser("emulator", help="run the I/O board emulator on a pty or serial URL")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--pty", action="store_true", help="open a new pseudo-terminal (default)")
    where.add_argument(
        "--tcp",
        action="store_true",
        help="listen on a free loopback TCP port; the host opens the socket:// path it prints",
    )
    where.add_argument("--port", metavar="URL", help="a pyserial URL or device the board opens")
    p.add_argument("--fault", metavar="NAME", help=f"inject a fault: {', '.join(FAULTS)}")
    p.add_argument(
        "--seed", type=decimal_int, default=0, help="seeds the plant noise and wire faults"
    )
    p.add_argument("--actuators", type=decimal_int, default=2, help="platform actuators (1-3)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.fault is not None and args.fault not in FAULTS:
        raise UsageError(f"unknown fault {args.fault!r}; known: {', '.join(FAULTS)}")
    if not 1 <= args.actuators <= 3:
        raise UsageError(f"--actuators must be 1..3, got {args.actuators}")
    try:
        emu = BoardEmulator(
            LISTEN_TCP if args.tcp else args.port,
            actuator_count=args.actuators,
            seed=args.seed,
            fault=args.fault,
        )
    except Exception as exc:  # the port does not open: the user's to fix
        raise UsageError(f"cannot open {args.port!r}: {exc}") from None
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        if args.json:
            print_json({"path": emu.path, "fault": args.fault, "seed": args.seed})
        else:
            sys.stdout.write(f"{emu.path}\n")
        sys.stdout.flush()
        with contextlib.suppress(KeyboardInterrupt):
            emu.serve_forever(stop)
    finally:
        emu.stop()
        signal.signal(signal.SIGTERM, previous)
    return 0
