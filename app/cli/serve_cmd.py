"""``wheelsim serve``: the clinic web app (one uvicorn worker) with the engine on the rig.

With ``--demo`` (the Quick start) it also brings the database schema up to date, creates
the demo clinician with a fresh one-time password and prints it, and starts a session with
a virtual rider so the rig moves at once. Without it, the database must already be at the
current schema (``wheelsim db upgrade``) and users exist (``wheelsim user add``).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from app.cli.db_errors import database_errors, database_problem
from app.cli.errors import UsageError
from app.cli.numbers import decimal_float, decimal_int


def add_parser(sub: Any) -> None:
    p = sub.add_parser("serve", help="run the clinic web app and the engine")
    p.add_argument("--host", default="127.0.0.1", help="bind address (default loopback only)")
    p.add_argument("--port", type=decimal_int, default=8000)
    p.add_argument("--rig", choices=["sim", "serial", "none"], default="sim")
    p.add_argument("--serial-port", metavar="URL", help="serial port or pyserial URL")
    p.add_argument("--rate", type=decimal_float, default=1000.0, metavar="HZ", help="loop rate")
    p.add_argument("--db", metavar="URL", help="SQLAlchemy URL (default SQLite in --data-dir)")
    p.add_argument("--data-dir", type=Path, help="default ~/.local/share/wheelsim")
    p.add_argument("--demo", action="store_true", help="Quick start: demo login and session")
    p.add_argument("--no-viewer", action="store_true", help="do not start the 3-D view")
    p.add_argument(
        "--forwarded-allow-ips",
        metavar="IPS",
        help="trust X-Forwarded-For/-Proto only from these proxy addresses (comma-separated);"
        " by default no forwarded header is trusted",
    )
    p.set_defaults(func=run)


def settings_from(args: argparse.Namespace) -> Any:
    from app.settings import Settings

    values: dict[str, Any] = {
        "host": args.host,
        "port": args.port,
        "rig": args.rig,
        "serial_port": args.serial_port,
        "rate_hz": args.rate,
        "demo": args.demo,
        "viewer": not args.no_viewer,
    }
    if args.db:
        values["db_url"] = args.db
    if args.data_dir:
        values["data_dir"] = args.data_dir
    try:
        return Settings(**values)
    except ValidationError as exc:
        err = exc.errors()[0]
        field = ".".join(str(x) for x in err["loc"])
        raise UsageError(f"{field}: {err['msg']}") from None


class _ReportedStartupFailure(logging.Filter):
    """Drops uvicorn's error records (a traceback) for a startup failure that ``serve``
    reports itself in one line."""

    def __init__(self, services: Any) -> None:
        super().__init__()
        self._services = services

    def filter(self, record: logging.LogRecord) -> bool:
        failure = self._services.extras.get("startup_error")
        return record.levelno < logging.ERROR or startup_problem(self._services, failure) is None


def startup_problem(services: Any, exc: BaseException | None) -> str | None:
    """One line for a startup failure the user can fix (database, rig), else None."""
    from app.engine_host import EngineError

    if exc is None:
        return None
    if isinstance(exc, EngineError):
        return f"the engine did not start: {exc}"
    return database_problem(services.settings.database_url, exc)


def forwarded_options(allow_ips: str | None) -> dict[str, Any]:
    """uvicorn's proxy-header options: off unless the operator names the proxy."""
    if not allow_ips:
        return {"proxy_headers": False, "forwarded_allow_ips": ""}
    names = [ip.strip() for ip in allow_ips.split(",")]
    if any(not ip for ip in names):
        raise UsageError(f"--forwarded-allow-ips: empty address in {allow_ips!r}")
    return {"proxy_headers": True, "forwarded_allow_ips": ",".join(names)}


def run(args: argparse.Namespace) -> int:
    import uvicorn

    from app.db.engine import make_engine
    from app.db.migrate import upgrade
    from app.web import build_services, create_app

    settings = settings_from(args)
    if settings.rig == "serial" and not settings.serial_port:
        raise UsageError("--rig serial needs --serial-port URL")
    password = ""
    with database_errors(settings.database_url):
        if settings.demo:
            upgrade(settings.database_url)
        services = build_services(settings)
        if settings.demo:
            from app.services.demo import ensure_demo_clinician

            with services.session_factory() as db:
                password = ensure_demo_clinician(db)
    if settings.demo:
        from app.services.demo import DEMO_USER

        url = f"http://{settings.host}:{settings.port}"
        sys.stdout.write(
            "\n"
            f"  WheelSim is starting on the simulated rig: {url}\n"
            f"  API documentation:  {url}/docs\n"
            f"  Demo clinician:     {DEMO_USER}\n"
            f"  One-time password:  {password}   (new at every --demo start)\n"
            f"  Database:           {make_engine(settings.database_url).url}\n"
            "  A demo session with a virtual rider starts once the rig has calibrated.\n\n"
        )
        sys.stdout.flush()
    app = create_app(settings, services)
    config = uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        workers=1,
        log_level="info",
        lifespan="on",
        # uvicorn trusts X-Forwarded-For from 127.0.0.1 by default: anything on the host
        # could then pose as any client (to the login throttle and the audit log).
        **forwarded_options(args.forwarded_allow_ips),
    )
    server = uvicorn.Server(config)
    from app.api.routes.viewer_proxy import RedactTickets

    logging.getLogger("uvicorn.access").addFilter(RedactTickets())
    logging.getLogger("uvicorn.error").addFilter(_ReportedStartupFailure(services))
    try:
        server.run()
    except SystemExit:
        # uvicorn exits 3 when the lifespan fails; a cause the user can fix is one line.
        problem = startup_problem(services, services.extras.get("startup_error"))
        if problem is None:
            raise
        raise UsageError(problem) from None
    return 0
