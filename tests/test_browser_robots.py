"""The robot chooser in a real headless Chromium: the page switches to the Franka Panda at the next Reset
(every arm becomes the Panda, drawn on the page) and its goal gizmo drags with the mouse, moving the goal the
Panda tracks.

Set PASSIVITY_CBF_PANDA_SCREENSHOT=path.png to keep the page's screenshot on the Panda (the README's picture)."""

from __future__ import annotations

import io
import os

import numpy as np
import pytest
from PIL import Image

from app.world.robots import load_robot
from tests.test_browser import CHROMIUM, arm_pixels, pick, screenshot
from tests.test_browser_drag import drag, on_screen
from tests.test_browser_drag import page, served  # noqa: F401 - the same fixtures, this module's own instances
from tests.webapp_helpers import wait_until

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not CHROMIUM.exists(), reason="needs Debian's chromium at /usr/bin/chromium (scripts/setup.sh)"),
]


def test_the_page_switches_to_the_panda_and_drags_its_goal(served, page) -> None:
    app = served
    pick(page, "Robot", "panda")
    page.get_by_text("robot → panda at the next Reset").first.wait_for()
    assert app.loop.robot == "gen3"  # not before the Reset
    page.get_by_role("button", name="Reset", exact=True).click()
    wait_until(lambda: app.loop.robot == "panda" and "Franka Panda" in app.panel.header.content, timeout=60,
               what="every arm to become the Panda")  # fmt: skip
    goal = load_robot("panda").scenarios["reachable"]
    wait_until(lambda: np.allclose(app.loop.latest.goal.p, goal.goal_position), what="the Panda's reachable goal")
    page.get_by_text("Franka Panda in MuJoCo").first.wait_for()
    counts = []
    wait_until(lambda: counts.append(arm_pixels(screenshot(page))) or counts[-1] > 800, timeout=60,
               what=lambda: f"the Panda on screen (arm pixel counts {counts})")  # fmt: skip
    wait_until(lambda: app.loop.latest.t > 2.0, timeout=60, what="the Panda to settle on its goal")
    target = os.environ.get("PASSIVITY_CBF_PANDA_SCREENSHOT")
    if target:
        page.evaluate("() => document.querySelectorAll('.mantine-ScrollArea-viewport').forEach(v => v.scrollTop = 0)")
        page.wait_for_timeout(1000)
        Image.open(io.BytesIO(page.screenshot(timeout=30_000))).quantize(192).save(target, optimize=True)

    # Drag the gizmo's x arrow (its local x axis, 0.18 m out at scale 0.25) 120 px along its screen direction.
    before = app.loop.goal.p.copy()
    axis = app.loop.goal.R[:, 0]
    start = np.array(on_screen(page, app, before + 0.18 * axis))
    tip = np.array(on_screen(page, app, before + 0.25 * axis))
    direction = (tip - start) / np.linalg.norm(tip - start)
    drag(page, tuple(start), tuple(120.0 * direction), None, hold_ms=300)
    wait_until(lambda: np.linalg.norm(app.loop.goal.p - before) > 0.03, timeout=30,
               what=lambda: f"the goal to move (it is {app.loop.goal.p}, was {before})")  # fmt: skip
    moved = app.loop.goal.p - before
    assert abs(moved @ axis) > 0.9 * np.linalg.norm(moved)  # along the dragged arrow
    wait_until(lambda: np.allclose(app.loop.latest.goal.p, app.loop.goal.p), what="the Panda to track the new goal")
