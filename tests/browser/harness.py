"""The browser tests' harness: the server under test, a page with its screenshots, and
the process checks (what :mod:`tests.browser.conftest`'s fixtures are made of)."""

from __future__ import annotations

import os
import re
import secrets
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

import httpx
from playwright.sync_api import Browser, BrowserContext, Page, expect

USERNAME = "kim"
DISPLAY_NAME = "Kim Clinician"
PASSWORD = secrets.token_urlsafe(16)
DESKTOP = {"width": 1280, "height": 900}


def proc_fields(pid: int) -> list[str] | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def living(match: Any) -> set[int]:
    """Pids of live (not zombie) processes whose stat fields satisfy ``match``."""
    out = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit() and (f := proc_fields(int(entry))) and f[0] != "Z" and match(f):
            out.add(int(entry))
    return out


def in_group(pgid: int) -> set[int]:
    return living(lambda f: int(f[2]) == pgid)  # field 5 of proc(5): the process group


def descendants(root: int) -> set[int]:
    parents = {pid: int(f[1]) for pid in living(lambda f: True) if (f := proc_fields(pid))}
    found: set[int] = set()
    frontier = {root}
    while frontier:
        frontier = {pid for pid, ppid in parents.items() if ppid in frontier} - found
        found |= frontier
    return found


def process_watch(started: set[int]) -> Any:
    """What is left of processes we ``started`` (and of their process groups, which takes
    in what they spawn later, such as Chromium's renderers), as a function to call later.
    Our own group is left out but for the ``started`` themselves: other tests live there."""
    ours = os.getpgrp()
    groups = {int(f[2]) for p in started if (f := proc_fields(p))} - {ours}
    return lambda: (started & living(lambda f: True)) | {p for g in groups for p in in_group(g)}


def gone(pids: Any, timeout_s: float) -> set[int]:
    """Wait for ``pids()`` to be empty; what is left after ``timeout_s`` (then killed)."""
    deadline = time.monotonic() + timeout_s
    while (left := pids()) and time.monotonic() < deadline:
        time.sleep(0.2)
    for pid in left:
        with suppress(OSError):
            os.kill(pid, 9)
    return set(left)


@dataclass
class LiveServer:
    """The server under test and an API client signed in as the clinician."""

    base_url: str
    http: httpx.Client
    csrf: dict[str, str]
    log_path: Path

    def engine(self) -> dict[str, Any]:
        engine: dict[str, Any] = self.http.get("/api/health").json()["engine"]
        return engine

    def make_session(self, identifier: str) -> tuple[int, int]:
        """A patient with a wheelchair and a scheduled virtual-rider session: their ids."""
        from app.bench_api_client import patient_body

        body = patient_body(identifier) | {"full_name": f"Layout Check {identifier}"}
        patient = self.http.post("/api/patients", json=body, headers=self.csrf).json()
        scenario = self.http.get("/api/scenarios").json()[0]
        session = {
            "patient_id": patient["id"],
            "wheelchair_id": patient["wheelchairs"][0]["id"],
            "scenario_id": scenario["id"],
            "scheduled_at": "2026-12-14T09:00:00Z",
            "rider": "steady",
        }
        reply = self.http.post("/api/sessions", json=session, headers=self.csrf)
        assert reply.status_code == 201, reply.text
        return int(patient["id"]), int(reply.json()["id"])

    def clear_fault(self) -> None:
        """Back to idle after a test's E-STOP (a latched e-stop would spoil the next test)."""
        deadline = time.monotonic() + 10.0
        while self.engine()["state"] in ("fault", "estop"):
            reply = self.http.post("/api/faults/clear", headers=self.csrf)
            if reply.status_code == 200:
                return
            # 409 until the cause has been gone for half a second (docs/safety.md)
            assert reply.status_code == 409 and time.monotonic() < deadline, reply.text
            time.sleep(0.2)


def prepare_db(url: str) -> None:
    from app.db.engine import make_engine, make_session_factory
    from app.db.migrate import upgrade
    from app.db.models import User
    from app.security.passwords import hash_password

    upgrade(url)
    engine = make_engine(url)
    try:
        with make_session_factory(engine)() as db:
            db.add(
                User(
                    username=USERNAME,
                    display_name=DISPLAY_NAME,
                    role="clinician",
                    password_hash=hash_password(PASSWORD),
                )
            )
            db.commit()
    finally:
        engine.dispose()


@dataclass
class Tab:
    """One browser context's page, its uncaught errors and its screenshots."""

    page: Page
    base_url: str
    shots_dir: Path
    errors: list[str] = field(default_factory=list)
    shots: int = 0

    def shot(self, name: str) -> Path:
        self.shots += 1
        path = self.shots_dir / f"{self.shots:02d}-{re.sub(r'[^A-Za-z0-9_-]+', '-', name)}.png"
        # The viewport (full-page shots misplace the header). An artifact, not a check: on
        # two loaded cores a shot while the 3-D view's frame starts took up to 17 s.
        self.page.screenshot(path=str(path), timeout=60_000)
        return path

    @contextmanager
    def step(self, name: str) -> Iterator[None]:
        """A step of a walk: screenshot after it, or ``FAILED-<name>`` when it fails."""
        try:
            yield
        except BaseException:
            with suppress(Exception):  # the page may be gone: the error matters more
                self.shot(f"FAILED-{name}")
            raise
        self.shot(name)

    def sign_in(self, then: str = "#/schedule") -> None:
        page = self.page
        page.goto(f"{self.base_url}/ui/#/login?next={quote(then, safe='')}")  # as the app does
        page.get_by_test_id("login-username").fill(USERNAME)
        page.get_by_test_id("login-password").fill(PASSWORD)
        page.get_by_test_id("login-submit").click()
        expect(page.get_by_test_id("user-name")).to_have_text(DISPLAY_NAME)

    def assert_no_page_errors(self) -> None:
        assert not self.errors, f"uncaught errors in the page: {self.errors}"


def new_tab(
    browser: Browser, server: LiveServer, shots_dir: Path, viewport: dict[str, int]
) -> tuple[BrowserContext, Tab]:
    for old in shots_dir.glob("*.png"):
        old.unlink()
    shots_dir.mkdir(parents=True, exist_ok=True)
    context = browser.new_context(viewport=viewport)  # type: ignore[arg-type]
    context.set_default_timeout(15_000)
    page = context.new_page()
    tab = Tab(page, server.base_url, shots_dir)
    page.on("pageerror", lambda exc: tab.errors.append(str(exc)))
    return context, tab
