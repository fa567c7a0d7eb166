"""The clinic web app: ``create_app(settings)`` builds the FastAPI app and its lifespan.

Start-up, in order: the database (refusing an out-of-date schema), the built-in scenarios,
sessions a killed server left running marked interrupted, the engine process, the
recorder draining its telemetry ring, and (issue 5) the 3-D view. Shutdown reverses it:
a running session is marked interrupted, the recorder flushes, the engine stops the motors
and exits. One uvicorn worker: the engine, the recorder and the rig are singular.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles

from app.api.routes import (
    auth,
    control,
    health,
    live,
    patients,
    reports,
    riders,
    scenarios,
    sessions,
    telemetry,
    users,
    viewer_proxy,
)
from app.db.engine import make_engine, make_session_factory
from app.security.body_limit import BodyLimitMiddleware
from app.security.csrf import CSRFMiddleware
from app.security.ratelimit import LoginRateLimiter
from app.security.unicode_guard import UnicodeGuardMiddleware
from app.services.container import Services
from app.services.events import EventBus
from app.services.scenarios import sync_builtins
from app.services.session_control import SessionController
from app.settings import Settings

log = logging.getLogger(__name__)
STATIC_DIR = Path(__file__).resolve().parents[1] / "static"

DESCRIPTION = """\
The clinic API of WheelSim: patients and their wheelchairs, scenarios (routes), sessions
(scheduling and control of the roller rig), telemetry at the full loop rate, events, an
audit log, and a live WebSocket.

**Sign in** with `POST /api/auth/login` (sets an HttpOnly cookie; send the returned
`csrf_token` as `X-CSRF-Token` on every state-changing request), or use a bearer token
from `POST /api/auth/tokens` (`Authorization: Bearer …`, no CSRF header needed).
Roles: *observer* reads (and may press E-STOP), *clinician* also changes data and runs
sessions, *admin* also manages users. Units are SI and named in every field.
"""


def build_services(settings: Settings) -> Services:
    from app.db.migrate import check_schema

    engine = make_engine(settings.database_url)
    check_schema(engine)  # refuses to start on an out-of-date schema (SchemaOutOfDate)
    services = Services(
        settings=settings,
        session_factory=make_session_factory(engine),
        bus=EventBus(),
        login_limiter=LoginRateLimiter(settings.login_attempts_per_minute),
    )
    services.extras["db_engine"] = engine
    return services


async def _start_runtime(services: Services) -> None:
    import sys

    import anyio.to_thread

    from app.db.engine import THREADPOOL_TOKENS

    # Fair GIL hand-over (5 ms by default) keeps the heartbeat and the recorder timely
    # while request threads are busy; a bounded thread pool keeps their number sane.
    sys.setswitchinterval(0.001)
    anyio.to_thread.current_default_thread_limiter().total_tokens = THREADPOOL_TOKENS
    from app.services.engine_service import EngineService, engine_config
    from app.services.recorder import SessionRecorder, mark_interrupted

    settings = services.settings
    with services.session_factory() as db:
        sync_builtins(db)
    interrupted = mark_interrupted(services.session_factory)
    if interrupted:
        log.warning("sessions left running by a stopped server marked interrupted: %s", interrupted)
    if services.bus is None:
        services.bus = EventBus()
    services.bus.bind(asyncio.get_running_loop())
    controller = SessionController(services)
    services.extras["controller"] = controller
    if settings.rig != "none":
        engine = EngineService(
            engine_config(settings.rig, settings.serial_port, settings.rate_hz),
            on_death=controller.engine_died,
        )
        await engine.start()
        services.engine = engine
        services.recorder = SessionRecorder(
            lambda: engine.channel,  # a restarted engine brings a new channel
            services.session_factory,
            bus=services.bus,
            flush_s=settings.recorder_flush_s,
        )
        services.recorder.start()
        if settings.demo:
            await _start_demo_session(services, controller)
    if settings.viewer:
        await _start_viewer(services)


async def _start_viewer(services: Services) -> None:
    from app.services.viewer import RouteViewer

    settings = services.settings
    viewer = RouteViewer(
        services.session_factory,
        services.engine,
        port=settings.viewer_port,
        engine_rate_hz=settings.rate_hz,
        shadows=settings.viewer_shadows,
    )
    await asyncio.to_thread(viewer.start)
    services.viewer = viewer
    services.extras["viewer_url"] = "/viewer/"


async def _start_demo_session(services: Services, controller: SessionController) -> None:
    from sqlalchemy import select

    from app.db.models import TrainingSession, User
    from app.services.demo import DEMO_USER, ensure_demo_session

    with services.session_factory() as db:
        session_id = ensure_demo_session(db)
        user = db.scalar(select(User).where(User.username == DEMO_USER))
        row = db.get(TrainingSession, session_id)
        if user is None or row is None:
            return
        await controller.start(db, row, user, None)
    log.info("demo session %s started (virtual rider 'steady' on mixed_course)", session_id)


async def _stop_runtime(services: Services) -> None:
    if services.viewer is not None:
        await asyncio.to_thread(services.viewer.stop)
        services.viewer = None
    controller = services.extras.get("controller")
    if controller is not None:
        await controller.shutdown()
    if services.recorder is not None:
        await asyncio.to_thread(services.recorder.stop)
    if services.engine is not None:
        await services.engine.stop()
    engine = services.extras.get("db_engine")
    if engine is not None:
        engine.dispose()


class AsciiJSONResponse(JSONResponse):
    """JSON with every non-ASCII character escaped: encodable whatever text it echoes."""

    def render(self, content: object) -> bytes:
        return json.dumps(content, ensure_ascii=True, allow_nan=False).encode("ascii")


async def _validation_error(request: Request, exc: Exception) -> JSONResponse:
    """FastAPI's 422 reply, rendered ASCII-safe: it echoes the input it refused."""
    assert isinstance(exc, RequestValidationError)
    return AsciiJSONResponse({"detail": jsonable_encoder(exc.errors())}, status_code=422)


def create_app(settings: Settings | None = None, services: Services | None = None) -> FastAPI:
    settings = settings or Settings()
    services = services or build_services(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        try:
            await _start_runtime(services)
        except Exception as exc:
            # `wheelsim serve` reports it in one line; what did start is stopped again.
            services.extras["startup_error"] = exc
            with contextlib.suppress(Exception):
                await _stop_runtime(services)
            raise
        try:
            yield
        finally:
            await _stop_runtime(services)

    app = FastAPI(
        title="WheelSim clinic API",
        version="0.1.0",
        description=DESCRIPTION,
        lifespan=lifespan,
    )
    app.state.services = services
    app.add_middleware(CSRFMiddleware)
    app.add_middleware(UnicodeGuardMiddleware)
    app.add_exception_handler(RequestValidationError, _validation_error)
    # Added last, so it runs first: a body too large never reaches the CSRF check or a route.
    app.add_middleware(BodyLimitMiddleware)
    for module in (
        auth,
        users,
        patients,
        riders,
        scenarios,
        sessions,
        telemetry,
        reports,
        control,
        health,
        live,
    ):
        app.include_router(module.router)
    app.include_router(viewer_proxy.router)
    if (STATIC_DIR / "index.html").is_file():
        # The dashboard under /ui/, not at /: a mount at the root would answer every
        # unmatched method on an API path (GET /api/estop) with its own 404 instead of 405.
        app.mount("/ui", StaticFiles(directory=STATIC_DIR, html=True), name="static")

        @app.get("/", include_in_schema=False)
        def dashboard() -> RedirectResponse:
            return RedirectResponse("/ui/")

    return app
