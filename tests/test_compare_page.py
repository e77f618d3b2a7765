"""The web app's compare mode: four arms, one per controller, against a real in-process viser server, and in a
real headless Chromium (the paper preset makes `unconstrained` reset while `proposed` keeps μ ≥ 0.98 ε, read
back from the page's own recording).

Set PASSIVITY_CBF_COMPARE_SCREENSHOT=path.png to keep the page's screenshot of the four arms (the README's).
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from app.web.compare_ui import OFFSETS
from app.telemetry import compare_prefix
from controllers import CONTROLLER_NAMES
from tests.test_browser import CHROMIUM, open_page, pick, screenshot
from tests.test_cli import scalar_series
from tests.webapp_helpers import rrd_contents, start_app, wait_until
from tests.gen3 import SCENARIOS, SCENE_XML


def test_coarse_arms_keep_their_shape_with_a_quarter_of_the_faces() -> None:
    """Compare mode's arms (`coarsen`): every link within its 1 cm clustering of Kinova's mesh, far fewer faces,
    none collapsed."""
    import mujoco

    from app.web.robot_view import ARM_GROUP, coarsen, geom_mesh

    model = mujoco.MjModel.from_xml_path(str(SCENE_XML))
    faces = coarse_faces = 0
    for geom in range(model.ngeom):
        mesh = geom_mesh(model, geom)
        if model.geom_group[geom] != ARM_GROUP or model.geom_type[geom] != mujoco.mjtGeom.mjGEOM_MESH:
            continue
        coarse = coarsen(mesh)
        np.testing.assert_allclose(coarse.bounds, mesh.bounds, atol=0.011)
        assert coarse.area_faces.min() > 0.0 and abs(coarse.area - mesh.area) < 0.25 * mesh.area
        faces, coarse_faces = faces + len(mesh.faces), coarse_faces + len(coarse.faces)
    assert faces > 40_000 and coarse_faces < 0.3 * faces


def all_arms_ticking(app) -> bool:
    return app.loop.compare and all(arm.latest is not None for arm in app.loop.arms)


def test_compare_mode_shares_the_goal_grabs_one_arm_records_four_and_leaving_keeps_the_selected(tmp_path: Path) -> None:
    app = start_app(tmp_path, compare=True, scenario="reachable")
    try:
        wait_until(lambda: all_arms_ticking(app) and app.panel.compare.value and app.panel.compare_view.plot.visible,
                   timeout=30, what="four arms on the page")  # fmt: skip
        assert [arm.label for arm in app.loop.arms] == list(CONTROLLER_NAMES)
        assert [arm.session.controller_name for arm in app.loop.arms] == list(CONTROLLER_NAMES)
        assert not app.panel.plot.visible and not app.panel.robot.ghost.visible  # the single arm's view is hidden
        assert len({id(arm.session) for arm in app.loop.arms}) == 4  # four simulations, not one shared

        # One gizmo moves all four goals (the same pose relative to each base).
        app.panel.gizmo.position = (0.3, 0.4, 0.5)
        app.panel.on_gizmo_moved()
        wait_until(lambda: all(np.allclose(arm.latest.goal.p, (0.3, 0.4, 0.5)) for arm in app.loop.arms),
                   what="every arm's goal to move")  # fmt: skip
        view = app.panel.compare_view
        app.panel.compare_view.render()
        np.testing.assert_allclose(view.goals["damped_ls"].position, (0.3, 0.4, 0.5))  # in its base's frame
        np.testing.assert_allclose(view.frames["damped_ls"].position, OFFSETS["damped_ls"])

        # The mouse spring grabs the arm that was clicked, and only that one.
        drag = next(d for d in app.panel.interaction.drags if d.arm == 1)
        body = app.loop.arms[1].session.sim.model.body("forearm_link").id
        drag.grab(7, body, view.views["damped_ls"].data.xpos[body].copy())
        drag.move(7, view.views["damped_ls"].data.xpos[body] + np.array([0.0, 0.0, 0.2]))
        wait_until(lambda: app.loop.arms[1].session.sim.drag_reading is not None, what="the spring on damped_ls")
        assert [arm.session.sim.drag is not None for arm in app.loop.arms] == [False, True, False, False]
        drag.release(7)
        wait_until(lambda: app.loop.arms[1].session.sim.drag is None, what="the release")

        # A recording holds the four arms under compare/<controller>/, and nothing at the single arm's paths.
        app.panel.start_button.value = True
        wait_until(lambda: app.telemetry.recording, what="the recording to start")
        clock = app.loop.clock
        wait_until(lambda: app.loop.clock > clock + 0.3, what="0.3 s of recording")
        rows, events = rrd_contents(app.panel.save_recording())
        for name in CONTROLLER_NAMES:
            for leaf in ("mu", "V", "Vdot", "epsilon"):
                assert rows.get(f"/{compare_prefix(name)}plots/{leaf}", 0) >= 100, (name, leaf, rows)
        assert "/plots/mu" not in rows and "recording started" in events

        # The dropdown selects an arm (no controller switch); leaving keeps that arm, which carries on.
        app.panel.controller.value = "standard_qp"
        wait_until(lambda: app.loop.controller_name == "standard_qp", what="the selection")
        kept = app.loop.session
        assert kept.controller_name == "standard_qp" and kept is app.loop.arms[2].session
        app.panel.refresh_status(app.loop.latest)
        assert "selected `standard_qp`" in app.panel.status.content and "| resets |" in app.panel.status.content
        before = app.loop.arms[2].latest.t
        app.panel.compare.value = False
        wait_until(lambda: not app.loop.compare and app.panel.plot.visible, what="single mode")
        assert app.loop.session is kept and len(app.loop.arms) == 1
        wait_until(lambda: app.loop.latest.t > before + 0.1, what="the kept arm to carry on without a reset")
        assert not app.panel.compare_view.frames["proposed"].visible
        app.panel.refresh_status(app.loop.latest)
        assert "**Controller** `standard_qp`" in app.panel.status.content
    finally:
        app.stop()


@pytest.mark.browser
@pytest.mark.skipif(not CHROMIUM.exists(), reason="needs Debian's chromium at /usr/bin/chromium (scripts/setup.sh)")
def test_the_paper_preset_resets_unconstrained_while_proposed_keeps_mu(tmp_path: Path) -> None:
    from playwright.sync_api import sync_playwright

    from tests.test_browser import ARGS, TIMEOUT_MS

    target = os.environ.get("PASSIVITY_CBF_COMPARE_SCREENSHOT")
    # A smaller page than the README's picture: software WebGL draws five arms, and the page answers faster.
    viewport = {"width": 1200, "height": 720} if target else {"width": 960, "height": 600}
    app = start_app(tmp_path, compare=True, scenario="reachable")
    try:
        with sync_playwright() as pw:
            context = pw.chromium.launch_persistent_context(
                str(tmp_path / "profile"), executable_path=str(CHROMIUM), args=ARGS, headless=True,
                viewport=viewport,
            )  # fmt: skip
            context.set_default_timeout(TIMEOUT_MS)
            try:
                page = open_page(context, app)
                wait_until(lambda: all_arms_ticking(app), timeout=60, what="four arms")
                page.locator("table").first.wait_for()  # the status table
                assert app.loop.arms[0].resets == 0  # reachable: unconstrained holds

                app.panel.start_button.value = True  # as the button does (the page's own buttons: test_browser.py)
                wait_until(lambda: app.telemetry.recording, what="the recording to start")
                pick(page, "Goal preset", "paper (unreachable)")
                paper = SCENARIOS["paper"].goal_position
                wait_until(lambda: all(np.allclose(arm.latest.goal.p, paper) for arm in app.loop.arms[1:]),
                           what="the paper goal on every arm")  # fmt: skip
                chosen_at = app.loop.clock
                wait_until(lambda: app.loop.arms[0].resets >= 1, timeout=90, what="unconstrained to diverge and reset")
                wait_until(lambda: app.loop.clock > chosen_at + 2.0, timeout=90, what="2 s on the paper goal")
                # The page's table shows the count (a status refresh later).
                resets = page.locator("table tr", has_text="resets").first
                wait_until(lambda: resets.inner_text().split()[1] not in ("0", ""), timeout=30,
                           what=lambda: f"the page to show the reset ({resets.inner_text()!r})")  # fmt: skip
                assert app.loop.arms[3].resets == 0
                # The status table in view and no notification over the scene (SwiftShader's warning may stay).
                page.evaluate("() => { document.querySelectorAll('*')"
                              ".forEach(e => { if (e.scrollTop) e.scrollTop = 0; });"
                              " document.querySelectorAll('.mantine-Notification-root')"
                              ".forEach(n => n.style.visibility = 'hidden'); }")  # fmt: skip
                image = screenshot(page)
                if target:
                    Image.open(io.BytesIO(page.screenshot(timeout=30_000))).quantize(192).save(target, optimize=True)
            finally:
                context.close()
        series = scalar_series(app.panel.save_recording())
        mu = series[f"{compare_prefix('proposed')}plots/mu"][:, 0]
        epsilon = series[f"{compare_prefix('proposed')}plots/epsilon"][:, 0]
        assert mu.size > 1000 and np.all(mu >= 0.98 * epsilon), mu.min() / epsilon[mu.argmin()]
        assert series[f"{compare_prefix('unconstrained')}plots/mu"].size > 0
        # The arms are drawn: the scene holds four arms' worth of their grey (or red, near the singularity).
        h, w, _ = image.shape
        scene = image[: 5 * h // 6, : 2 * w // 3]
        r, g, b = scene[..., 0], scene[..., 1], scene[..., 2]
        assert int(((r > 90) & (r > g + 40) & (r > b + 40)).sum() + ((abs(r - g) < 12) & (abs(g - b) < 12)
                                                                     & (r > 60) & (r < 200)).sum()) > 4000  # fmt: skip
    finally:
        app.stop()
