"""Keyboard and tablet checks of the dashboard, in real headless Chromium.

- Tab from the top of the page reaches the E-STOP (the skip link first), its focus ring is
  drawn, and Space on it presses it; Escape presses it from inside a text field.
- At 1024×768 (a tablet on its side) no page scrolls sideways and the E-STOP is on screen.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import Browser, Page, expect

from tests.browser.harness import LiveServer, Tab, new_tab

MAX_TABS = 120
TABLET = {"width": 1024, "height": 768}


def focused(page: Page) -> dict[str, Any]:
    """The focused element: its test id and what draws its focus."""
    info: dict[str, Any] = page.evaluate(
        """() => {
          const el = document.activeElement;
          const css = getComputedStyle(el);
          return { testid: el.dataset.testid || el.id || el.tagName,
                   focusVisible: el.matches(":focus-visible"),
                   outlineStyle: css.outlineStyle, outlineWidth: parseFloat(css.outlineWidth),
                   boxShadow: css.boxShadow };
        }"""
    )
    return info


def test_tab_reaches_the_estop_with_a_visible_focus_ring(tab: Tab, live_server: LiveServer) -> None:
    page = tab.page
    # The 3-D view off: its start-up (a second renderer process, SwiftShader) competes
    # for the two cores with the server that answers the E-STOP, and is not the point here.
    tab.sign_in("#/live?viewer=off")
    expect(page.locator("h1")).to_be_focused()  # the router focuses the page's heading
    # Tab from the top of the document: a probe before everything, out of the tab order.
    page.evaluate(
        """() => { const p = document.createElement("span"); p.id = "tab-probe"; p.tabIndex = -1;
                   document.body.prepend(p); p.focus(); }"""
    )
    page.keyboard.press("Tab")
    page.evaluate("() => document.getElementById('tab-probe').remove()")
    assert focused(page)["testid"] == "skip-link", focused(page)
    tab.shot("skip-link-focused")
    seen = []
    for _ in range(MAX_TABS):
        info = focused(page)
        seen.append(info["testid"])
        if info["testid"] == "estop-button":
            break
        page.keyboard.press("Tab")
    else:
        pytest.fail(f"{MAX_TABS} Tab presses never reached the E-STOP: {seen}")
    tab.shot("estop-focused")
    assert info["focusVisible"], info
    # app.css: a 5 px dark outline and an 11 px yellow halo on the E-STOP.
    assert info["outlineStyle"] != "none" and info["outlineWidth"] >= 3, info
    assert info["boxShadow"] not in ("", "none"), info

    page.keyboard.press("Space")
    expect(page.get_by_test_id("estop-status")).to_have_attribute("data-kind", "sent")
    expect(page.get_by_test_id("rig-status")).to_contain_text("estop", timeout=5_000)
    tab.shot("estop-by-space")
    live_server.clear_fault()
    expect(page.get_by_test_id("rig-status")).to_contain_text("idle", timeout=5_000)

    page.get_by_test_id("nav-patients").click()
    page.get_by_test_id("patient-search").fill("somebody")
    page.get_by_test_id("patient-search").press("Escape")  # in a text field: still E-STOP
    expect(page.get_by_test_id("estop-status")).to_contain_text("Escape key")
    expect(page.get_by_test_id("estop-status")).to_have_attribute("data-kind", "sent")
    expect(page.get_by_test_id("rig-status")).to_contain_text("estop", timeout=5_000)
    tab.shot("estop-by-escape-in-search")
    tab.assert_no_page_errors()


@pytest.fixture
def tablet(
    browser: Browser, live_server: LiveServer, artifacts: Path, request: pytest.FixtureRequest
) -> Iterator[Tab]:
    context, tab = new_tab(browser, live_server, artifacts / request.node.name, TABLET)
    try:
        yield tab
    finally:
        context.close()


def test_tablet_1024x768_has_no_sideways_scroll(tablet: Tab, live_server: LiveServer) -> None:
    patient_id, session_id = live_server.make_session("TAB-1024")
    scenario_id = live_server.http.get("/api/scenarios").json()[0]["id"]
    routes = [
        "#/patients",
        f"#/patients/{patient_id}",
        "#/scenarios",
        f"#/scenarios/{scenario_id}",
        "#/scenarios/new",
        "#/schedule?view=week&date=2026-12-14",
        f"#/schedule/new?patient={patient_id}",
        f"#/live/{session_id}?viewer=off",  # the layout; the 3-D view's load is not the point
        f"#/history/{patient_id}",
    ]
    page = tablet.page
    tablet.sign_in("#/patients")
    wide = []
    for route in routes:
        page.goto(f"{live_server.base_url}/ui/{route}")
        expect(page.locator("main h1")).to_be_visible()
        page.wait_for_load_state("networkidle")
        sizes = page.evaluate(
            """() => ({ scroll: document.documentElement.scrollWidth,
                        client: document.documentElement.clientWidth,
                        estop: document.querySelector('[data-testid="estop-button"]')
                                 .getBoundingClientRect().toJSON() })"""
        )
        tablet.shot(route.split("?")[0].strip("#/").replace("/", "-") or "root")
        if sizes["scroll"] > sizes["client"]:
            wide.append(f"{route}: {sizes['scroll']} px wide in {sizes['client']} px")
        box = sizes["estop"]
        assert box["left"] >= 0 and box["right"] <= TABLET["width"], (route, box)
        assert box["top"] >= 0 and box["bottom"] <= TABLET["height"], (route, box)
        assert box["width"] >= 44 and box["height"] >= 44, (route, box)
    assert not wide, f"pages scroll sideways at 1024×768: {wide}"
    tablet.assert_no_page_errors()
