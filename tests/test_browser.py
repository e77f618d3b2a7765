"""The web app in a real headless Chromium (see ../shared/TESTING.md): the page's controls change the
server's state, a recording arrives as a download and reads back, two tabs share one simulation, the
arm is drawn, and the Rerun web viewer renders the live stream.

Set PASSIVITY_CBF_SCREENSHOT=path.png to keep the page's screenshot (the README's picture).
"""

from __future__ import annotations

import functools
import io
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from app.web.ui import CAMERA_LOOK_AT, CAMERA_POSITION
from tests.webapp_helpers import rrd_contents, start_app
from tests.webapp_helpers import wait_until as _wait_until
from tests.gen3 import SCENARIOS

CHROMIUM = Path("/usr/bin/chromium")
pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not CHROMIUM.exists(), reason="needs Debian's chromium at /usr/bin/chromium (scripts/setup.sh)"),
]
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]  # fmt: skip
# Headless Chromium renders with SwiftShader on the CPU: on a 2-core machine it and the server's 1 kHz loop take
# both cores, and the page then answers in seconds (7 s for the first query after a camera move, measured), so
# the page's waits are generous; none of them is a performance claim.
TIMEOUT_MS = 60_000
wait_until = functools.partial(_wait_until, timeout=30.0)


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    app = start_app(tmp_path_factory.mktemp("recordings"), rerun=True)
    yield app
    app.stop()


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        context = pw.chromium.launch_persistent_context(
            str(tmp_path_factory.mktemp("profile")), executable_path=str(CHROMIUM), args=ARGS, headless=True,
            accept_downloads=True, viewport={"width": 1200, "height": 720},
        )  # fmt: skip
        context.set_default_timeout(TIMEOUT_MS)
        yield context
        context.close()


@pytest.fixture(scope="module")
def page(browser, served):
    """The first tab, shared by the tests in order (the second test closes it)."""
    page = open_page(browser, served)
    yield page
    if not page.is_closed():
        page.close()


def open_page(browser, app):
    """A tab on the app, once viser counts it as a connected client."""
    clients = set(app.server.get_clients())
    page = browser.new_page()
    page.goto(app.url)
    page.get_by_text("Connected").first.wait_for(timeout=60_000)
    wait_until(lambda: set(app.server.get_clients()) - clients, timeout=60, what="the tab to register")
    page.evaluate("() => new Promise(requestAnimationFrame)")
    close_webgl_warning(page)
    return page


def close_webgl_warning(page) -> None:
    """Close SwiftShader's warning, which would cover the scene in screenshots (it may come late, or close
    by itself)."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    toast = page.locator(".mantine-Notification-root", has_text="Software WebGL").locator("button")
    if toast.count():
        try:
            toast.first.click(timeout=5_000)
        except PlaywrightTimeout:
            pass


def pick(page, label: str, option: str) -> None:
    """Choose `option` in the dropdown `label` (reopening it if a re-render closed it)."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    for _ in range(3):
        page.get_by_role("combobox", name=label).click()
        try:
            page.get_by_role("option", name=option, exact=True).click(timeout=15_000)
            return
        except PlaywrightTimeout:
            page.keyboard.press("Escape")
    raise AssertionError(f"could not pick {option!r} in {label!r}")


def set_slider(page, label: str, value: float) -> None:
    """Type a value into the slider's companion number box (the label points at the slider's root)."""
    slider_id = page.locator("label", has_text=label).first.get_attribute("for")
    box = page.locator(f'[id="{slider_id}"]').locator("xpath=..").get_by_role("textbox")
    box.fill(str(value))
    box.press("Enter")


def screenshot(page) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(page.screenshot(timeout=30_000))).convert("RGB")).astype(int)


def arm_pixels(image: np.ndarray) -> int:
    """Pixels of the arm in the scene's centre (left of the control panel): its grey, tinted to red."""
    h, w, _ = image.shape
    crop = image[h // 6: 5 * h // 6, w // 8: w // 2]
    r, g, b = crop[..., 0], crop[..., 1], crop[..., 2]
    red = (r > 90) & (r > g + 40) & (r > b + 40)
    grey = (abs(r - g) < 12) & (abs(g - b) < 12) & (r > 60) & (r < 200)
    return int((red | grey).sum())


def colour_pixels(image: np.ndarray, rgb: tuple[int, int, int], tol: int = 30) -> int:
    return int((np.abs(image - np.array(rgb)).max(axis=-1) < tol).sum())


# First in the module: the viewer ingests the proxy's whole history before it draws, and on this machine class
# (software WebGL) that took ~45 s after 10 min of serving (app/usage.py). This test is about drawing the stream.
def test_rerun_viewer_draws_the_live_stream(served, browser) -> None:
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    page = browser.new_page()
    page.goto(served.rerun_url)
    greens: list[int] = []

    def drawn() -> bool:
        text = page.locator("body").inner_text()
        assert "Rerun has crashed" not in text and "An error occurred during loading" not in text
        try:
            image = screenshot(page)
        except PlaywrightTimeout:  # a loaded machine: the viewer's canvas was busy; try again
            return False
        greens.append(colour_pixels(image, (40, 170, 90)))  # the μ series' colour
        return greens[-1] > 200 and colour_pixels(image, (66, 135, 245)) > 200  # and V's

    wait_until(drawn, timeout=90, what=lambda: f"the viewer to draw μ and V (green pixel counts {greens})")
    page.close()


def test_page_controls_follow_the_server(served, page, tmp_path: Path) -> None:
    app = served

    # The arm is drawn, tinted toward red once μ sits at ε under the proposed controller.
    wait_until(lambda: app.loop.latest.command.mu < 1.1 * app.loop.params.epsilon, timeout=30, what="μ → ε")
    counts = []
    wait_until(lambda: counts.append(arm_pixels(screenshot(page))) or counts[-1] > 1500, timeout=60,
               what=lambda: f"the arm on screen (arm pixel counts {counts})")  # fmt: skip
    page.evaluate("() => document.querySelectorAll('canvas').forEach(c => c.style.visibility = 'hidden')")
    assert arm_pixels(screenshot(page)) < 300  # negative control: the same page without its 3-D canvas
    page.evaluate("() => document.querySelectorAll('canvas').forEach(c => c.style.visibility = '')")
    page.wait_for_timeout(1500)  # a few status refreshes and plot points
    target = os.environ.get("PASSIVITY_CBF_SCREENSHOT")
    if target:  # a small palette PNG for the README, without SwiftShader's warning
        notes = "document.querySelectorAll('.mantine-Notification-root').forEach(n => n.style.visibility = '{}')"
        page.evaluate(f"() => {notes.format('hidden')}")
        Image.open(io.BytesIO(page.screenshot(timeout=30_000))).quantize(192).save(target, optimize=True)
        page.evaluate(f"() => {notes.format('')}")

    # Reset view: move this tab's camera away (as orbiting does; a mouse drag is unreliable on a loaded
    # machine), then the button brings it back.
    client = app.server.get_clients()[max(app.server.get_clients())]  # this tab: the newest client
    client.camera.position = (1.6, 1.2, 1.4)
    wait_until(lambda: np.linalg.norm(client.camera.position - CAMERA_POSITION) > 0.1, what="the camera to move")
    page.get_by_role("button", name="Reset view").click()
    wait_until(lambda: np.allclose(client.camera.position, CAMERA_POSITION, atol=1e-3)
               and np.allclose(client.camera.look_at, CAMERA_LOOK_AT, atol=1e-3), what="the initial view")  # fmt: skip

    pick(page, "Controller", "standard_qp")
    wait_until(lambda: app.loop.latest.command.controller == "standard_qp", what="the controller switch")
    set_slider(page, "epsilon", 0.05)
    wait_until(lambda: app.loop.session.params.epsilon == 0.05, what="ε = 0.05 in the session")
    pick(page, "Goal preset", "reachable")
    goal = SCENARIOS["reachable"].goal_position
    wait_until(lambda: np.allclose(app.loop.latest.goal.p, goal), what="the reachable goal")
    page.get_by_text("goal preset: reachable").first.wait_for()  # the notice shows on the page

    page.get_by_role("button", name="Start recording").click()
    wait_until(lambda: app.telemetry.recording, what="the recording to start")
    page.wait_for_timeout(800)
    with page.expect_download(timeout=30_000) as download:
        page.get_by_role("button", name="Stop recording").click()
    saved = tmp_path / download.value.suggested_filename
    download.value.save_as(saved)
    assert saved.suffix == ".rrd" and not app.telemetry.recording
    rows, events = rrd_contents(saved)
    assert all(rows.get(p, 0) > 300 for p in ("/plots/V", "/plots/Vdot", "/plots/mu")), rows
    assert "recording started" in events


def test_two_tabs_share_one_simulation_and_a_closed_tab_leaves_it_healthy(served, browser, page, tmp_path: Path) -> None:
    app = served
    first, second = page, open_page(browser, app)
    pick(first, "Controller", "damped_ls")
    wait_until(lambda: app.loop.controller_name == "damped_ls", what="the switch from tab 1")
    second_box = second.get_by_role("combobox", name="Controller")
    wait_until(lambda: second_box.input_value() == "damped_ls", what="tab 2 to show the switch")
    pick(second, "Controller", "proposed")

    first.get_by_role("button", name="Start recording").click()
    wait_until(lambda: app.telemetry.recording, what="the recording to start")
    first.close()  # the tab that started the recording goes away mid-recording
    ticks = app.loop.stats().ticks
    wait_until(lambda: app.loop.stats().ticks > ticks + 200, what="the loop to keep running")
    with second.expect_download(timeout=30_000) as download:
        second.get_by_role("button", name="Stop recording").click()
    saved = tmp_path / "from-second-tab.rrd"
    download.value.save_as(saved)
    assert rrd_contents(saved)[0]["/plots/mu"] > 100
    second.close()
