"""The mouse spring (app/world/drag.py) against MuJoCo's formula, and the page's interaction logic
(app/web/interaction_ui.py) against a real viser server and control loop, without a browser; the ledger in
`run --record`."""

from __future__ import annotations

import math
import types
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from app.world.drag import MAX_FORCE_N, ActiveDrag, Spring
from app.world.sim import Sim
from tests.conftest import random_states
from tests.gen3 import SCENE_XML
from tests.test_cli import cli, scalar_series
from tests.webapp_helpers import start_app, wait_until


def test_spring_is_mujocos_perturbation_force_with_the_grab_points_velocity(robot) -> None:
    sim = Sim(robot.joint_names, SCENE_XML)
    m, d = sim.model, sim.data
    q, v = random_states(1, seed=11)[0]
    sim.reset(q, v)
    body = m.body("forearm_link").id
    local = np.array([0.01, -0.12, 0.02])
    target = d.xpos[body] + d.xmat[body].reshape(3, 3) @ local + np.array([0.05, -0.03, 0.08])
    wrench = ActiveDrag(m, Spring(1, body, local, target)).wrench(m, d)
    # Independently: the grab point's velocity from the body's spatial velocity (mj_objectVelocity).
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, body, vel, 0)  # [ω; v at its centre of mass], world
    point = d.xpos[body] + d.xmat[body].reshape(3, 3) @ local
    v_point = vel[3:] + np.cross(vel[:3], point - d.xipos[body])
    k, mass = m.vis.map.stiffness, 1.0 / m.body_invweight0[body, 0]
    expected = -k * mass * (point - target) - math.sqrt(k) * mass * v_point
    assert np.linalg.norm(expected) < MAX_FORCE_N  # this case is below the cap
    assert np.allclose(wrench.point, point) and np.allclose(wrench.force, expected, rtol=1e-10, atol=1e-10)
    far = ActiveDrag(m, Spring(2, body, local, target + np.array([0.0, 0.0, 5.0]))).wrench(m, d)
    assert np.linalg.norm(far.force) == pytest.approx(MAX_FORCE_N) and far.uncapped_force_N > MAX_FORCE_N


def test_rotational_spring_pulls_the_link_back_to_its_grabbed_orientation(robot) -> None:
    """At rest and turned by R R_grabᵀ from the grab, τ = −k_r I log(R R_grabᵀ) (log from pinocchio)."""
    sim = Sim(robot.joint_names, SCENE_XML)
    m, d = sim.model, sim.data
    q, _ = random_states(1, seed=12)[0]
    sim.reset(q)
    body = m.body("spherical_wrist_2_link").id
    R_grab = d.xmat[body].reshape(3, 3).copy()
    drag = ActiveDrag(m, Spring(1, body, np.zeros(3), d.xpos[body].copy(), rotational=True))
    assert np.allclose(drag.wrench(m, d).torque, 0.0)  # at the grab orientation: no torque
    q[4] += 0.1  # joint 5 turns the link
    sim.reset(q)
    R = d.xmat[body].reshape(3, 3)
    expected = -m.vis.map.stiffnessrot / m.body_invweight0[body, 1] * pin.log3(R @ R_grab.T)
    assert np.linalg.norm(expected) > 0.05
    assert np.allclose(drag.wrench(m, d).torque, expected, rtol=1e-9, atol=1e-12)


@pytest.fixture
def app(tmp_path: Path):
    app = start_app(tmp_path / "recordings", scenario="reachable")
    wait_until(lambda: app.loop.latest is not None, what="the first tick")
    yield app
    app.stop()


def forearm(app) -> tuple[int, np.ndarray]:
    sim = app.loop.session.sim
    body = sim.model.body("forearm_link").id
    view = app.panel.robot
    return body, view.data.xpos[body] + view.data.xmat[body].reshape(3, 3) @ np.array([0.0, -0.1, 0.0])


def test_last_grab_wins_across_tabs_and_only_its_owner_moves_or_releases_it(app) -> None:
    drag, sim = app.panel.interaction.drag, app.loop.session.sim
    body, point = forearm(app)
    first = drag.grab(1, body, point)
    wait_until(lambda: sim.drag is not None and sim.drag.grab_id == first.grab_id, what="tab 1's grab")
    second = drag.grab(2, body, point)
    wait_until(lambda: sim.drag.grab_id == second.grab_id, what="tab 2's grab")
    drag.move(1, point + 0.3)  # tab 1's stale drag: ignored
    drag.release(1)
    drag.move(2, point + np.array([0.0, 0.0, 0.1]))
    wait_until(lambda: np.allclose(sim.drag.target, point + [0, 0, 0.1]), what="tab 2's target")
    wait_until(lambda: sim.drag_reading is not None, what="the spring to act")
    app.panel.refresh_status(app.loop.latest)
    assert "**Drag**" in app.panel.status.content and " N" in app.panel.status.content
    drag._on_disconnect(types.SimpleNamespace(client_id=2))  # tab 2 closes mid-drag
    wait_until(lambda: sim.drag is None and sim.drag_reading is None, what="the release")


def test_a_reset_lets_go_and_the_rest_of_that_grab_is_ignored(app) -> None:
    drag, sim = app.panel.interaction.drag, app.loop.session.sim
    body, point = forearm(app)
    drag.grab(1, body, point)
    wait_until(lambda: sim.drag is not None, what="the grab")
    app.loop.reset()
    wait_until(lambda: sim.drag is None, what="the reset to let go")
    drag.move(1, point + np.array([0.0, 0.0, 0.2]))
    ticks = app.loop.stats().ticks
    wait_until(lambda: app.loop.stats().ticks > ticks + 50, what="more ticks")
    assert sim.drag is None


def test_plant_controls_apply_at_the_next_reset_and_bad_values_are_reverted(app) -> None:
    panel, session = app.panel.interaction, app.loop.session
    panel.payload.value = 1.5
    panel.limits.value = True
    wait_until(lambda: session._next_plant is not None and session._next_plant.torque_limits == "gen3",
               what="the request")  # fmt: skip
    assert session.sim.plant.ideal  # not before the reset
    app.panel.refresh_status(app.loop.latest)
    assert "changes at the next reset" in app.panel.status.content
    app.loop.reset()
    wait_until(lambda: session.sim.plant.payload_kg == 1.5, what="the payload after the reset")
    assert session.sim.plant.torque_limits == "gen3" and session.sim.model.actuator_forcelimited.all()
    app.panel.refresh_status(app.loop.latest)
    assert "payload 1.5 kg" in app.panel.status.content and "next reset" not in app.panel.status.content
    panel.damping.value = -3.0  # viser does not validate; the panel does
    assert panel.damping.value == 0.0
    assert any("plant controls" in n.text and n.level == "WARN" for n in app.loop.notices)


def test_reset_ledger_button_restarts_it(app) -> None:
    session = app.loop.session
    app.loop.push(np.array([0.0, 0.0, 20.0]), 0.1)
    wait_until(lambda: session.ledger.supplied != 0.0, what="the push to supply energy")
    pushed_at = app.loop.latest.t
    wait_until(lambda: app.loop.latest.t > pushed_at + 0.2, what="the push to end")
    app.panel.interaction.reset_ledger.value = True  # fires on_click as a click would
    wait_until(lambda: app.loop.latest.supplied_energy == 0.0 and session.ledger.supplied == 0.0, what="a restart")
    assert "passivity ledger restarted" in [n.text for n in app.loop.notices]


def test_run_records_the_ledger_every_step(tmp_path: Path) -> None:
    record = tmp_path / "run.rrd"
    result = cli("run", "--scenario", "reachable", "--duration", "0.3", "--record", str(record), "--quiet")
    assert result.returncode == 0, result.stderr
    series = scalar_series(record)
    assert series["plots/supplied_energy"].shape == (300, 1) and np.all(series["plots/supplied_energy"] == 0.0)
    margin = series["plots/passivity_margin"][:, 0]
    assert margin.shape == (300,) and margin[0] == 0.0 and np.all(margin <= 1e-5)
