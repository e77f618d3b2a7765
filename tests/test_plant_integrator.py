"""The plant's integrator (`--integrator`, app/world/sim.py): the Runge-Kutta step is MuJoCo's own, and it follows
the held-torque dynamics far closer than the semi-implicit Euler step.

Observed before the proposed controller's energy account (16 random goals of seed 4711, `reachable`, 3 s at 1 kHz,
`proposed`): with Euler plant steps 13 of 16 within the ledger's 10 µJ (max 2.2e-5 J), with RK4 16 of 16 (max 6.8e-6
J). The account now gives back what either step creates (tests/test_energy_account.py).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from app.studies.runspec import RunSpec
from app.world.drag import ActiveDrag, Spring
from app.world.robots import get_scenario
from app.world.session import Session
from app.world.sim import Sim
from controllers import RobotModel
from tests.conftest import random_states
from tests.gen3 import ROBOT_XML, SCENE_XML
from tests.test_cli import usage_error


def gen3_sim(integrator: str, timestep: float = 0.001) -> Sim:
    return Sim(RobotModel.from_mjcf(ROBOT_XML).joint_names, SCENE_XML, timestep=timestep, integrator=integrator)


def test_the_rk4_step_is_mujocos_own_rk4_step_with_a_push_and_the_spring() -> None:
    """`Sim.step` under "rk4" splits the step to apply the spring and read the external torque at its start; the
    state it reaches is `mj_step`'s with the RK4 integrator, bit for bit, on a raw MuJoCo model given the same
    torques, push and spring."""
    sim = gen3_sim("rk4")
    raw_m = mujoco.MjModel.from_xml_path(str(SCENE_XML))
    raw_m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    raw_m.opt.disableflags = sim.model.opt.disableflags
    raw_d = mujoco.MjData(raw_m)
    q, v = random_states(1, seed=3)[0]
    sim.reset(q, v)
    raw_d.qpos[sim.map.qpos], raw_d.qvel[sim.map.dof] = q, v
    mujoco.mj_forward(raw_m, raw_d)
    body = sim.model.body("forearm_link").id
    spring = Spring(1, body, np.array([0.0, -0.1, 0.0]), np.array([0.3, 0.2, 0.5]))
    raw_drag = ActiveDrag(raw_m, spring)
    rng = np.random.default_rng(5)
    for k in range(300):
        tau = rng.normal(0.0, 5.0, 7)
        sim.set_torque(tau)
        raw_d.ctrl[sim.map.actuator] = tau
        push = np.array([0.0, 30.0, -10.0]) if 50 <= k < 150 else np.zeros(3)
        sim.set_push(push)
        sim.set_drag(spring if k >= 100 else None)
        sim.step()
        if push.any():
            raw_d.xfrc_applied[sim._tool_body] = sim.data.xfrc_applied[sim._tool_body]
        else:
            raw_d.xfrc_applied[:] = 0.0
        if k >= 100:
            mujoco.mj_step1(raw_m, raw_d)
            raw_drag.apply(raw_m, raw_d)
        mujoco.mj_step(raw_m, raw_d)
        assert np.array_equal(sim.data.qpos, raw_d.qpos) and np.array_equal(sim.data.qvel, raw_d.qvel), k
        if push.any() or k >= 100:
            assert len(sim.external) == 1 and np.abs(sim.external[0].tau).max() > 0.1


def test_rk4_follows_the_held_torque_dynamics_closer_than_euler() -> None:
    """From random moving states, one 1 ms step with a held torque against 1000 RK4 steps of 1 µs: Euler is off by
    ~½h²|q̈| (its position moves with the end velocity), RK4 by orders of magnitude less."""
    for q, v in random_states(6, seed=11):
        tau = np.random.default_rng(0).normal(0.0, 10.0, 7)
        ends = {}
        for name, h, n in (("euler", 1e-3, 1), ("rk4", 1e-3, 1), ("fine", 1e-6, 1000)):
            sim = gen3_sim("rk4" if name != "euler" else "euler", timestep=h)
            sim.reset(q, v)
            sim.set_torque(tau)
            sim.step(n)
            ends[name] = np.concatenate(sim.state())
        euler_error = np.abs(ends["euler"] - ends["fine"]).max()
        rk4_error = np.abs(ends["rk4"] - ends["fine"]).max()
        assert euler_error > 1e-6 and rk4_error < 1e-3 * euler_error, (euler_error, rk4_error)


def test_the_integrator_is_part_of_a_runs_spec_and_command_line() -> None:
    assert RunSpec().integrator == "rk4"  # studies default to the integrator whose error the ledger cannot see
    spec = RunSpec(scenario="reachable", duration=0.5, integrator="euler")
    assert "--integrator" in spec.argv() and spec.key() != RunSpec(scenario="reachable", duration=0.5).key()
    assert "--integrator" not in RunSpec().argv()  # the default adds nothing to a command line
    assert RunSpec.from_dict(spec.to_dict()) == spec
    rk4 = Session(get_scenario("reachable"), integrator="rk4")
    assert rk4.sim.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    with pytest.raises(ValueError, match="integrator"):
        Session(get_scenario("reachable"), integrator="rk45")


def test_a_bad_integrator_exits_2_naming_the_option(capsys: pytest.CaptureFixture) -> None:
    assert "--integrator" in usage_error(capsys, "run", "--duration", "0.01", "--integrator", "implicit")


def test_the_page_keeps_euler_steps_unless_asked() -> None:
    """`serve` steps the plant with Euler by default (four arms at 1 kHz in compare mode need the cheaper step) and
    with RK4 under `serve --integrator rk4`; headless runs default to RK4 (the test above)."""
    from app.cli import build_parser
    from app.web.server import App, ServeOptions

    for argv, expected in ((["serve"], "euler"), (["serve", "--integrator", "rk4"], "rk4")):
        app = App(ServeOptions.from_args(build_parser().parse_args([*argv, "--no-rerun"])))
        assert app.loop.session.integrator == expected
        assert app.loop.session.sim.model.opt.integrator == getattr(mujoco.mjtIntegrator, f"mjINT_{expected.upper()}")
    assert build_parser().parse_args(["run"]).integrator == RunSpec.integrator == "rk4"
