"""Robots as data (app/world/robots.py): every shipped arm, a user's own, and what is refused."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from app.studies.runspec import RunSpec, SpecError, execute
from app.world.robots import ASSETS, RobotError, load_robot, robot_names
from app.world.sim import Sim
from controllers import RobotModel
from tests.test_cli import usage_error

ROOT = Path(__file__).resolve().parents[1]
WHEEL_CACHE = Path.home() / ".cache" / "passivity-cbf"  # robosuite's wheel, fetched from PyPI once


def test_the_gen3_and_the_panda_ship() -> None:
    assert {"gen3", "panda"} <= set(robot_names())
    panda = load_robot("panda")
    assert panda.joint_names == tuple(f"joint{i}" for i in range(1, 8))
    limits = mujoco.MjModel.from_xml_path(str(panda.mjcf)).actuator_forcerange[:, 1]
    assert limits.tolist() == [87.0] * 4 + [12.0] * 3  # Franka's datasheet
    assert "MIT License" in (panda.mjcf.parent / "meshes" / "LICENSE").read_text()


@pytest.mark.parametrize("name", robot_names())
def test_pinocchio_and_mujoco_read_each_robot_alike(name: str) -> None:
    """The one MJCF, two implementations: M, C v + g and the tool's Jacobian agree at random states."""
    robot = load_robot(name)
    model = RobotModel.from_mjcf(robot.mjcf, robot.tool_site)
    sim = Sim(list(model.joint_names), robot.scene, tool_site=robot.tool_site)
    m, d, dof = sim.model, sim.data, sim.map.dof
    rng = np.random.default_rng(17)
    low = np.maximum(model.model.lowerPositionLimit, -np.pi)  # continuous joints: one turn
    high = np.minimum(model.model.upperPositionLimit, np.pi)
    for _ in range(10):
        q, v = rng.uniform(low, high), rng.normal(size=model.nv)
        sim.reset(q, v)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jacp, jacr, m.site(robot.tool_site).id)
        t = model.terms(q, v)
        assert np.allclose(t.M, M[np.ix_(dof, dof)], rtol=1e-8, atol=1e-10)
        assert np.allclose(t.nle, d.qfrc_bias[dof], rtol=1e-8, atol=1e-9)
        assert np.allclose(t.J, np.vstack([jacp, jacr])[:, dof], atol=1e-10)


@pytest.mark.slow
def test_on_the_panda_only_proposed_keeps_both_promises() -> None:
    """The paper's experiment on the Panda (its `paper` goal 1.6 reaches out): eq. 9 and damped least squares
    are driven into the outstretched singularity and diverge, the standard QP holds μ but not V̇ ≤ 0, the
    proposed QP holds both (3 s: the divergences come before 1 s)."""
    runs = {c: execute(RunSpec(controller=c, robot="panda", scenario="paper", duration=3.0))
            for c in ("unconstrained", "damped_ls", "standard_qp", "proposed")}  # fmt: skip
    assert runs["unconstrained"]["diverged"] and runs["damped_ls"]["diverged"]
    assert not runs["standard_qp"]["diverged"] and runs["standard_qp"]["steps_vdot_positive"] > 100
    p = runs["proposed"]
    assert p["robot"] == "panda" and not p["diverged"] and p["qp_failures"] == 0
    assert p["steps_vdot_positive"] == 0 and p["min_mu"] >= 0.98 * p["epsilon"] and p["joint_limit_steps"] == 0


@pytest.fixture(scope="module")
def iiwa(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """KUKA's iiwa, which no code here knows, converted from robosuite's wheel into a robot folder."""
    WHEEL_CACHE.mkdir(parents=True, exist_ok=True)
    out = tmp_path_factory.mktemp("robots") / "iiwa"
    subprocess.run([sys.executable, str(ROOT / "scripts" / "import_robosuite.py"), "iiwa", "--out", str(out),
                    "--wheel", str(WHEEL_CACHE), "--motor-limits", "320", "320", "176", "176", "110", "40", "40"],
                   check=True, capture_output=True)  # fmt: skip
    return out


@pytest.mark.slow
def test_a_third_arm_no_code_knows_keeps_the_guarantees(iiwa: Path) -> None:
    """`--robot path/to/folder`: the iiwa on its own paper-style scenario, with no edit to the code."""
    s = execute(RunSpec(controller="proposed", robot=str(iiwa), scenario="paper", duration=3.0))
    assert s["robot"] == str(iiwa) and not s["diverged"] and s["qp_failures"] == 0
    assert s["steps_vdot_positive"] == 0 and s["min_mu"] >= 0.98 * s["epsilon"] and s["joint_limit_steps"] == 0
    assert execute(RunSpec(controller="unconstrained", robot=str(iiwa), scenario="paper", duration=3.0))["diverged"]


HINGE_A = '<joint name="a" axis="0 0 1" range="-2 2"/>'


def write_robot(folder: Path, body: str, actuators: str, tool: bool = True, extra: str = "", first: str = HINGE_A) -> Path:
    """A two-link arm's folder with `first` and `body` as its links' joint lines (and robot.toml beside)."""
    folder.mkdir(parents=True)
    site = '<site name="tool" pos="0 0 0.3"/>' if tool else ""
    (folder / "arm.xml").write_text(f"""<mujoco model="two">
  <worldbody>
    <body name="l1">{first}<geom size="0.05" mass="1"/>
      <body name="l2" pos="0 0 0.3">{body}<geom size="0.05" mass="1"/>{site}</body>
    </body>
  </worldbody>
  <actuator>{actuators}</actuator>{extra}
</mujoco>""")
    toml = (ASSETS / "gen3" / "robot.toml").read_text().replace('mjcf = "gen3.xml"', 'mjcf = "arm.xml"')
    toml = toml.replace('scene = "scene.xml"', "")
    (folder / "robot.toml").write_text(toml.replace(toml.split("q0 = ")[1].split("\n")[0], "[0.1, 0.2]").replace(
        toml.split("recovery_posture = ")[1].split("\n")[0], "[0.1, 0.2]"))  # fmt: skip
    return folder


MOTORS = '<motor joint="a"/><motor joint="b"/>'


@pytest.mark.parametrize("body, actuators, tool, extra, says", [
    ('<joint name="b" type="ball"/>', '<motor joint="a"/>', True, "", "joint 'b' is a ball joint"),
    ('<joint name="b" axis="0 1 0"/>', '<motor joint="b"/>', True, "", "joint 'a' is a free joint"),
    ('<joint name="b" axis="0 1 0"/>', MOTORS, False, "", "no site named 'tool'"),
    ('<joint name="b" axis="0 1 0"/>', MOTORS + '<motor joint="b"/>', True, "", "joint 'b' has 2 actuators"),
    ('<joint name="b" axis="0 1 0"/>', '<motor joint="a"/>', True, "", "joint 'b' has 0 actuators"),
    ('<joint name="b" axis="0 1 0"/>', MOTORS, True, '<equality><connect body1="l1" body2="l2" anchor="0 0 0"/></equality>',
     "a closed chain"),
])  # fmt: skip
def test_what_the_code_cannot_drive_is_refused_in_one_line(tmp_path: Path, body: str, actuators: str, tool: bool,
                                                           extra: str, says: str) -> None:  # fmt: skip
    first = '<freejoint name="a"/>' if "free" in says else HINGE_A
    folder = write_robot(tmp_path / "arm", body, actuators, tool, extra, first)
    with pytest.raises(RobotError, match=says) as caught:
        load_robot(str(folder))
    assert str(folder / "arm.xml") in str(caught.value) and "\n" not in str(caught.value)


def test_a_two_link_arm_loads_and_bad_names_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    folder = write_robot(tmp_path / "arm", '<joint name="b" axis="0 1 0"/>', MOTORS)
    assert load_robot(str(folder)).joint_names == ("a", "b")
    assert load_robot(str(folder / "arm.xml")).mjcf == folder / "arm.xml"  # an MJCF file with robot.toml beside
    with pytest.raises(SpecError, match="unknown robot 'nosuch'"):
        RunSpec(robot="nosuch")
    line = usage_error(capsys, "run", "--robot", "nosuch", "--duration", "0.01")
    assert "--robot" in line and "gen3, panda" in line
    assert "another robot's motors" in usage_error(capsys, "run", "--robot", "panda", "--torque-limits", "gen3",
                                                   "--duration", "0.01")  # fmt: skip


@pytest.mark.slow
def test_the_panda_leaves_a_singular_start() -> None:
    """From the lowest-μ posture of a seeded search (μ ~ 1e-4, ∇μ too small to climb), `proposed` leaves on the
    recovery posture law and, once μ ≥ ε, holds it, with V̇ ≤ 0 on every step (the recovery's u_r keeps it too)."""
    from dataclasses import replace

    from app.studies import experiment
    from app.world.robots import get_scenario
    from app.world.session import Session

    robot = load_robot("panda")
    model = RobotModel.from_mjcf(robot.mjcf, robot.tool_site)
    low, high = model.model.lowerPositionLimit + 0.06, model.model.upperPositionLimit - 0.06
    postures = np.random.default_rng(5).uniform(low, high, size=(5000, 7))
    q0 = min(postures, key=lambda q: model.terms(q, np.zeros(7)).mu)
    ticks = []
    s = experiment.run(Session(replace(get_scenario("reachable", "panda"), q0=q0), controller_name="proposed"), 2.0,
                       on_tick=lambda t: ticks.append((t.command.mu, t.command.Vdot, t.command.relaxed)))  # fmt: skip
    assert not s["diverged"] and s["qp_failures"] == 0 and s["min_mu"] < 1e-3 and s["relaxed_steps"] > 0
    first_safe = next(k for k, (mu, _, _) in enumerate(ticks) if mu >= s["epsilon"])
    assert first_safe < 1500 and min(mu for mu, _, _ in ticks[first_safe:]) >= 0.98 * s["epsilon"]  # 1.5 s, as the Gen3
    assert all(vdot <= 1e-6 for _, vdot, _ in ticks) and s["steps_vdot_positive"] == 0


def test_piqp_solves_the_pandas_qp_where_a_joint_rests() -> None:
    """On the Panda's paper goal joints 1, 3 and 5 stay at rest by symmetry (v ~ 1e-17): their joint-speed rows
    whitened to bounds of ~1e18 and piqp reached max_iter on 59 of 60 states; `whiten` caps such bounds."""
    from app.studies.bench import _floor_problems, collect_states
    from app.world.robots import get_scenario
    from app.world.session import Session
    from controllers import Params
    from controllers.qp import QpSolver

    states = collect_states(12, robot="panda")
    for P, c, G, low, high in _floor_problems(Session(get_scenario("paper", "panda")), states, Params()):
        solver = QpSolver().configured_piqp()
        solver.setup(P, c, None, None, G, low, high)
        assert str(solver.solve()).endswith("SOLVED") and solver.result.info.iter < 50
        assert np.abs(high).max() < 1e7 * (1 + np.abs(c).max())
