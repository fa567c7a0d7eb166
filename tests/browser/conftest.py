"""The browser tests' world: the real server, real headless Chromium, screenshots.

One server for all of tests/browser (package-scoped: stopped after the last browser test,
so its engine does not run beside the rest of the suite): ``wheelsim serve --rig sim`` with the
3-D view on, a free loopback port, a fresh SQLite database (migrated, one clinician) in a
temporary directory; stopped at the end, and the session fails if a process of its group
(the engine) outlives it. One Chromium: Debian's ``/usr/bin/chromium`` (or
``$WHEELSIM_CHROMIUM``) driven by Playwright, never a downloaded browser. Missing, every test
here fails with one line saying what to install — never a skip: ``scripts/test`` installs
it on CI, and a run that hides the browser tests hides their failures.

Each test gets a fresh browser context; its screenshots go to
``tests/browser/artifacts/<test>/`` (or ``$WHEELSIM_ARTIFACTS/<test>/``), the directory is
printed at the end of the run.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from playwright.sync_api import Browser, sync_playwright

from app.bench_dashboard import BrowserMissingError, chromium_executable, launch_chromium
from tests.browser.harness import (
    DESKTOP,
    PASSWORD,
    USERNAME,
    LiveServer,
    Tab,
    descendants,
    gone,
    in_group,
    new_tab,
    prepare_db,
    process_watch,
)

START_TIMEOUT_S = 60.0
_ARTIFACT_DIRS: set[Path] = set()


@pytest.fixture(scope="package")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    from app.bench_api_server import ApiBenchError, ServerUnderTest

    tmp = tmp_path_factory.mktemp("browser-server")
    db_url = f"sqlite:///{tmp / 'b.db'}"
    prepare_db(db_url)
    server = ServerUnderTest(tmp, db_url, viewer=True)  # with the 3-D view
    group = server.proc.pid  # started in a session (and process group) of its own
    http = httpx.Client(base_url=server.base_url, timeout=15.0)
    try:
        try:
            server.wait_healthy(http, START_TIMEOUT_S)
        except ApiBenchError as exc:
            raise AssertionError(f"the server did not start: {exc}") from None
        deadline = time.monotonic() + START_TIMEOUT_S
        while http.get("/api/health").json()["engine"]["state"] != "idle":
            assert time.monotonic() < deadline, f"engine never idle: {server.log_tail()}"
            time.sleep(0.2)
        login = http.post("/api/auth/login", json={"username": USERNAME, "password": PASSWORD})
        assert login.status_code == 200, login.text
        yield LiveServer(
            server.base_url, http, {"X-CSRF-Token": login.json()["csrf_token"]}, server.log_path
        )
    finally:
        http.close()
        code = server.stop()
        left = gone(lambda: in_group(group), 15.0)
        assert not left, f"the server (exit {code}) left processes behind: {sorted(left)}"


@pytest.fixture(scope="package")
def browser() -> Iterator[Browser]:
    missing = ""
    try:
        chromium_executable()
    except BrowserMissingError as exc:
        missing = str(exc)
    if missing:  # a failure, never a skip: CI installs it (scripts/test)
        pytest.fail(f"browser tests cannot run: {missing}", pytrace=False)
    before = descendants(os.getpid())
    with sync_playwright() as pw:
        chromium = launch_chromium(pw)
        ours = process_watch(descendants(os.getpid()) - before)  # the driver and Chromium
        try:
            yield chromium
        finally:
            chromium.close()
    left = gone(ours, 10.0)
    assert not left, f"Chromium or Playwright's driver left processes behind: {sorted(left)}"


@pytest.fixture(scope="package")
def artifacts() -> Path:
    root = Path(os.environ.get("WHEELSIM_ARTIFACTS") or Path(__file__).parent / "artifacts")
    root.mkdir(parents=True, exist_ok=True)
    _ARTIFACT_DIRS.add(root.resolve())
    return root


@pytest.fixture
def tab(
    browser: Browser, live_server: LiveServer, artifacts: Path, request: pytest.FixtureRequest
) -> Iterator[Tab]:
    """A fresh signed-out page at 1280×900; the engine idle again afterwards."""
    context, tab = new_tab(browser, live_server, artifacts / request.node.name, DESKTOP)
    try:
        yield tab
    finally:
        context.close()
        live_server.clear_fault()


def pytest_terminal_summary(terminalreporter: Any) -> None:
    for path in sorted(_ARTIFACT_DIRS):
        terminalreporter.write_line(f"browser test screenshots: {path}")
