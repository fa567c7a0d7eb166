"""A clinician's session from sign-in to history, in real headless Chromium.

Sign in; create a patient and their wheelchair; schedule a session with the virtual rider
``steady``; open it live and start it; the plots draw and the 3-D view connects (viser's
canvas in the frame, its WebSocket busy); E-STOP by Escape with the keyboard focus inside
the 3-D view's frame, see the fault, clear it; switch the 3-D view off; resume; E-STOP by
the button, clear it; stop; find the session in the history and download its telemetry
CSV. A screenshot after every step (``FAILED-…`` where one fails).
"""

from __future__ import annotations

import re
import time
import warnings
from urllib.parse import urlsplit

from playwright.sync_api import Page, WebSocket, expect

from tests.browser.harness import DISPLAY_NAME, LiveServer, Tab

RUNNING_TIMEOUT_MS = 60_000  # homing and calibration take a few seconds; a loaded CI more
FAULT_TIMEOUT_MS = 10_000
OWN_FAULTS_TOLERATED = 3
"""The loop faults by itself (``deadline_overrun``: 5 ms without a tick) when the machine
cannot keep it on time — on a shared 2-core VM, a few times a minute with no browser at
all. Such a fault is cleared and the walk goes on (up to this many, each reported as a
warning and a screenshot); any other fault fails the test."""


class EngineWatch:
    """The engine as the live page shows it, and the faults it raised by itself."""

    def __init__(self, tab: Tab) -> None:
        self.tab = tab
        self.own_faults: list[str] = []

    def wait(self, want: str, timeout_ms: float = RUNNING_TIMEOUT_MS) -> None:
        """Until the engine badge reads ``want``; another fault or e-stop on the way fails
        at once, naming it, unless it is the loop's own deadline fault (then clear, resume
        if ``want`` is running, and wait again)."""
        page = self.tab.page
        while True:
            got = page.wait_for_function(
                """(want) => {
                  const s = document.querySelector('[data-testid="engine-state"]')?.textContent;
                  return s === want || (s !== want && (s === "fault" || s === "estop")) ? s : false;
                }""",
                arg=want,
                timeout=timeout_ms,
            ).json_value()
            if got == want:
                return
            self.recover(f"waiting for {want}")
            if want == "running":
                page.get_by_test_id("session-resume").click()

    def recover(self, when: str) -> None:
        """Clear a fault the loop raised by itself; fail on anything else."""
        page = self.tab.page
        title = page.get_by_test_id("fault-title").text_content() or ""
        state = page.get_by_test_id("engine-state").text_content()
        own = state == "fault" and "(deadline_overrun)" in title
        if not own or len(self.own_faults) >= OWN_FAULTS_TOLERATED:
            raise AssertionError(f"engine went to {state} while {when}: {title}")
        self.own_faults.append(f"{when}: {title}")
        self.tab.shot("engine-faulted-by-itself")
        clear_fault(page)

    def settle(self, when: str) -> None:
        """If the loop has faulted by itself, clear it (a stop in a fault ends aborted)."""
        if self.tab.page.get_by_test_id("engine-state").text_content() == "fault":
            self.recover(when)


def plot_stats(page: Page) -> dict[str, float]:
    stats: dict[str, float] = page.evaluate("() => ({ ...window.wheelsimPlotStats })")
    return stats


def expect_estop_shown(page: Page, how: str) -> None:
    expect(page.get_by_test_id("estop-status")).to_have_attribute("data-kind", "sent")
    expect(page.get_by_test_id("estop-status")).to_contain_text(how)
    panel = page.get_by_test_id("fault-panel")
    expect(panel).to_have_attribute("data-state", "fault", timeout=FAULT_TIMEOUT_MS)
    expect(page.get_by_test_id("fault-title")).to_contain_text("E-STOP")
    # The engine's own words, from /api/health's fault_detail.
    expect(page.get_by_test_id("fault-seen")).to_have_text(
        "What the rig saw: estop_command: e-stop command"
    )
    expect(page.get_by_test_id("engine-state")).to_have_text("estop")
    expect(page.get_by_test_id("rig-status")).to_contain_text("estop")


def clear_fault(page: Page) -> None:
    clear = page.get_by_test_id("fault-clear")
    expect(clear).to_be_disabled()  # until the clinician confirms the checks
    page.get_by_test_id("fault-confirm").check()
    expect(clear).to_be_enabled()
    result = page.get_by_test_id("fault-clear-result")
    deadline = time.monotonic() + 10.0
    while True:  # refused until the cause has been gone 0.5 s (docs/safety.md): try again
        clear.click()
        expect(result).not_to_have_text("Clearing…")
        if "cause still present" not in (result.text_content() or ""):
            break
        assert time.monotonic() < deadline, result.text_content()
        page.wait_for_timeout(300)
    expect(result).to_contain_text("Cleared")
    expect(page.get_by_test_id("fault-panel")).to_have_attribute("data-state", "ok")
    expect(page.get_by_test_id("engine-state")).to_have_text("idle")


def test_clinician_walks_a_session_from_sign_in_to_history(
    tab: Tab, live_server: LiveServer
) -> None:
    page = tab.page
    viewer_messages: list[int] = []

    def on_socket(ws: WebSocket) -> None:
        path = urlsplit(ws.url).path.rstrip("/")
        if path == "/viewer" or re.fullmatch(r"/viewer/t/[^/]+", path):
            ws.on("framereceived", lambda _payload: viewer_messages.append(1))

    page.on("websocket", on_socket)

    with tab.step("sign-in"):
        page.goto(live_server.base_url + "/")
        expect(page).to_have_url(re.compile(r"/ui/#/login"))
        tab.sign_in()
        expect(page).to_have_url(re.compile(r"#/schedule"))
        expect(page.get_by_test_id("user-name")).to_have_text(DISPLAY_NAME)
        expect(page.get_by_test_id("user-role")).to_have_text("clinician")

    with tab.step("patient"):
        page.get_by_test_id("nav-patients").click()
        page.get_by_test_id("patient-new").click()
        page.get_by_test_id("patient-identifier").fill("BT-0001")
        page.get_by_test_id("patient-full_name").fill("Bea Browser")
        page.get_by_test_id("patient-birth_date").fill("1984-03-07")
        page.get_by_test_id("patient-body_mass_kg").fill("68.5")
        page.get_by_test_id("patient-submit").click()
        expect(page).to_have_url(re.compile(r"#/patients/\d+$"))
        expect(page.locator("h1")).to_have_text("Bea Browser")

    with tab.step("wheelchair"):
        page.get_by_test_id("wheelchair-add").locator("summary").click()
        form = page.get_by_test_id("wheelchair-form-new")
        form.get_by_test_id("wheelchair-name").fill("Rigid 24-inch")
        form.get_by_test_id("wheelchair-chair_mass_kg").fill("11.5")
        form.get_by_test_id("wheelchair-submit").click()
        chairs = page.get_by_test_id("wheelchair-list").locator("[data-testid^=wheelchair-edit-]")
        expect(chairs).to_have_count(1)
        expect(page.get_by_test_id("wheelchair-list")).to_contain_text("Rigid 24-inch")

    with tab.step("schedule"):
        page.get_by_test_id("patient-schedule").click()
        expect(page.get_by_test_id("schedule-form")).to_be_visible()
        chair = page.get_by_test_id("schedule-wheelchair_id")
        expect(chair.locator("option:checked")).to_contain_text("Rigid 24-inch")
        page.get_by_test_id("schedule-rider").select_option("steady")
        page.get_by_test_id("schedule-submit").click()
        expect(page).to_have_url(re.compile(r"#/schedule\?view=day"))
        opened = page.locator("[data-testid^=session-open-]")
        expect(opened).to_have_count(1)
        sid = int((opened.get_attribute("data-testid") or "").rsplit("-", 1)[1])
        expect(page.get_by_test_id(f"session-{sid}")).to_contain_text("virtual rider: steady")
        expect(page.get_by_test_id(f"session-state-{sid}")).to_have_text("scheduled")

    engine = EngineWatch(tab)
    with tab.step("live-started"):
        opened.click()
        expect(page).to_have_url(re.compile(rf"#/live/{sid}$"))
        expect(page.get_by_test_id("session-panel")).to_contain_text("Bea Browser")
        page.get_by_test_id("session-start").click()
        engine.wait("running")
        expect(page.get_by_test_id("session-state-badge")).to_have_text("running")

    with tab.step("plots-update"):
        first = plot_stats(page)
        assert first["points"] > 0, first
        page.wait_for_function(
            "(n) => window.wheelsimPlotStats.frames >= n + 5", arg=first["frames"]
        )
        page.wait_for_function("(n) => window.wheelsimPlotStats.points > n", arg=first["points"])
        assert plot_stats(page)["drawnPoints"] > 0
        for readout in ("plot-wheel-speed-value-0", "plot-route-speed-value-0"):
            expect(page.get_by_test_id(readout)).to_have_text(re.compile(r"^-?\d+\.\d\d$"))
        expect(page.get_by_test_id("session-samples")).not_to_have_text(re.compile(r"^(–|0)$"))

    with tab.step("3d-view-connected"):
        # The page is on 127.0.0.1: the view comes from localhost, another site (its own
        # browser process), signed in by the ticket in its path (no cookie goes there).
        port = urlsplit(page.url).port
        expect(page.get_by_test_id("viewer-frame")).to_have_attribute(
            "src",
            re.compile(
                rf"^http://localhost:{port}/viewer/t/s\d+\.[A-Za-z0-9_-]{{43}}/\?fixedDpr=0\.75$"
            ),
        )
        expect(page.get_by_test_id("viewer")).to_have_attribute("data-cross-site", "true")
        frame = page.frame_locator("[data-testid=viewer-frame]")
        expect(frame.locator("canvas").first).to_be_attached(timeout=30_000)
        # Software WebGL here (no GPU): viser draws at 3/4 of the canvas' CSS pixels.
        # (viser's WebGL canvas, from its own test hook: not its 0×0 2-D overlay canvas)
        gl_canvas = (
            "() => { const c = (window.__viserMutable || {}).canvas;"
            " return c ? [c.width, c.clientWidth] : [0, 0]; }"
        )
        body, deadline = frame.locator("body"), time.monotonic() + 30.0
        width_px, css_px = 0, 0
        while width_px == 0 and time.monotonic() < deadline:  # sized after its first layout
            page.wait_for_timeout(200)
            width_px, css_px = body.evaluate(gl_canvas)
        assert css_px > 0 and abs(width_px / css_px - 0.75) < 0.01, (width_px, css_px)
        deadline = time.monotonic() + 30.0
        while len(viewer_messages) < 10 and time.monotonic() < deadline:
            page.wait_for_timeout(200)
        assert len(viewer_messages) >= 10, f"the 3-D view's socket got {len(viewer_messages)}"

    with tab.step("estop-escape-in-3d-view"):
        engine.wait("running")
        # The keyboard focus inside the other site's frame: its page posts the key to ours.
        frame.locator("body").press("Escape")
        expect_estop_shown(page, "Escape key")

    with tab.step("estop-cleared"):
        clear_fault(page)

    with tab.step("3d-view-off"):
        # Off for the rest: without a GPU its WebGL takes most of a core from the loop.
        page.get_by_test_id("viewer-toggle").uncheck()
        expect(page.get_by_test_id("viewer-frame")).to_have_attribute("src", "about:blank")
        expect(page.locator("#viewer-note")).to_contain_text("switched off")

    with tab.step("resumed"):
        engine.settle("before resuming")
        page.get_by_test_id("session-resume").click()
        engine.wait("running")

    with tab.step("estop-button"):
        page.get_by_test_id("estop-button").click()
        expect_estop_shown(page, "button")

    with tab.step("estop-cleared-again"):
        clear_fault(page)

    with tab.step("stopped"):
        engine.settle("before stopping")
        page.get_by_test_id("session-stop").click()
        expect(page.get_by_test_id("session-state-badge")).to_have_text("completed")
        expect(page.get_by_test_id("session-stop")).to_be_disabled()

    with tab.step("history"):
        page.get_by_test_id("nav-history").click()
        expect(page).to_have_url(re.compile(r"#/history"))
        expect(page.get_by_test_id("history-patient").locator("option:checked")).to_contain_text(
            "Bea Browser"
        )
        row = page.get_by_test_id(f"history-row-{sid}")
        expect(row).to_contain_text("virtual: steady")
        expect(page.get_by_test_id(f"history-state-{sid}")).to_have_text("completed")
        csv_link = page.get_by_test_id(f"history-csv-{sid}")
        href = csv_link.get_attribute("href")
        assert href == f"/api/sessions/{sid}/telemetry?format=csv", href

    with tab.step("csv"):
        reply = page.request.get(live_server.base_url + href)  # the page's own login cookie
        assert reply.status == 200, reply.status
        lines = reply.text().strip().splitlines()
        header = lines[0].split(",")
        assert {"t_s", "speed_left_mps", "speed_right_mps"} <= set(header), header
        assert len(lines) > 1000, f"{len(lines) - 1} rows"
        assert all(len(line.split(",")) == len(header) for line in lines[1:]), "ragged rows"
        session = live_server.http.get(f"/api/sessions/{sid}").json()
        assert len(lines) - 1 == session["samples"], (len(lines) - 1, session["samples"])

    with tab.step("report"):
        pdf_href = page.get_by_test_id(f"history-report-{sid}").get_attribute("href")
        assert pdf_href == f"/api/sessions/{sid}/report.pdf", pdf_href
        pdf = page.request.get(live_server.base_url + pdf_href)
        assert pdf.status == 200 and pdf.body().startswith(b"%PDF-"), pdf.status
        pushes_href = page.get_by_test_id(f"history-pushes-{sid}").get_attribute("href")
        pushes = page.request.get(live_server.base_url + pushes_href)
        header = pushes.text().splitlines()[0].split(",")
        assert header[:3] == ["side", "number", "start_s"], header
        # The virtual rider pushed: the trend has this session as a point.
        trends = page.get_by_test_id("history-trends-table")
        expect(trends).to_contain_text(f"#{sid}", timeout=30_000)

    tab.assert_no_page_errors()
    for fault in engine.own_faults:
        warnings.warn(f"the loop faulted by itself (cleared, walk went on): {fault}", stacklevel=1)
