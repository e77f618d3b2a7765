"""Plant options (app/world/plant.py): model error and torque limits in the MuJoCo plant only, checked against
MuJoCo itself; and `passivity-cbf run` with them through the real command line."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from app.cli import main
from app.world.plant import PlantError, PlantOptions, merge_point_mass
from app.world.sim import Sim
from tests.conftest import random_states
from tests.gen3 import SCENE_XML
from tests.test_cli import usage_error


def payload_as_a_child_body(mass: float) -> mujoco.MjModel:
    """MuJoCo's own composition of the payload: a child body of the tool's body at the tool site, holding a
    point mass (inertia 1e-12 kg·m²), rigidly attached (no joint)."""
    spec = mujoco.MjSpec.from_file(str(SCENE_XML))
    site = next(s for s in spec.sites if s.name == "tool")
    spec.body("bracelet_link").add_body(name="payload", pos=site.pos, ipos=[0, 0, 0], mass=mass, inertia=[1e-12] * 3,
                                        explicitinertial=True)  # fmt: skip
    return spec.compile()


@pytest.mark.parametrize("payload", [0.5, 1.5])
def test_payload_matches_mujocos_own_composite_body(robot, payload: float) -> None:
    sim = Sim(robot.joint_names, SCENE_XML, plant=PlantOptions(payload_kg=payload))
    ref_model = payload_as_a_child_body(payload)
    ref_data = mujoco.MjData(ref_model)
    M, M_ref = np.zeros((7, 7)), np.zeros((7, 7))
    for q, v in random_states(10, seed=3):
        for m, d, out in ((sim.model, sim.data, M), (ref_model, ref_data, M_ref)):
            d.qpos[:], d.qvel[:] = q, v
            mujoco.mj_forward(m, d)
            mujoco.mj_fullM(m, d, out)
        assert np.allclose(M, M_ref, rtol=0, atol=1e-9)
        assert np.allclose(sim.data.qfrc_bias, ref_data.qfrc_bias, rtol=0, atol=1e-9)  # gravity and Coriolis
    assert sim.model.body_subtreemass[1] == pytest.approx(ref_model.body_subtreemass[1], abs=1e-12)
    # The drag spring's masses (invweight0) follow the payload. (The tool body's own differs by design: it
    # is taken at that body's centre of mass, which in the reference leaves the payload out.)
    assert np.allclose(sim.model.body_invweight0[:8], ref_model.body_invweight0[:8], rtol=1e-6)
    assert sim.model.body_invweight0[8, 0] < Sim(robot.joint_names, SCENE_XML).model.body_invweight0[8, 0]


def test_merge_point_mass_is_the_parallel_axis_theorem_by_hand() -> None:
    """A 1 kg body with principal moments (1, 2, 3) g·m² at the origin, 1 kg added at (0.1, 0, 0)."""
    mass, com, quat, moments = merge_point_mass(1.0, np.zeros(3), np.array([1, 0, 0, 0.0]), np.array([1e-3, 2e-3, 3e-3]),
                                                1.0, np.array([0.1, 0, 0]))  # fmt: skip
    assert mass == 2.0 and np.allclose(com, [0.05, 0, 0])
    # about the new centre: x unchanged; y and z gain 2 · 1 kg · (0.05 m)² = 5e-3
    assert np.allclose(sorted(moments), sorted([1e-3, 2e-3 + 5e-3, 3e-3 + 5e-3]))


def test_default_options_leave_the_model_as_the_mjcf_and_options_can_be_undone(robot) -> None:
    fresh = mujoco.MjModel.from_xml_path(str(SCENE_XML))
    fields = ("body_mass", "body_ipos", "body_iquat", "body_inertia", "body_invweight0", "body_subtreemass",
              "dof_damping", "dof_frictionloss", "actuator_forcelimited", "actuator_forcerange")  # fmt: skip
    sim = Sim(robot.joint_names, SCENE_XML)
    assert all(np.array_equal(getattr(sim.model, f), getattr(fresh, f)) for f in fields)
    sim.set_plant(PlantOptions(payload_kg=1.5, joint_damping=0.5, joint_friction=0.2, torque_limits="gen3"))
    assert sim.model.body_mass[-1] == pytest.approx(2.0) and sim.model.actuator_forcelimited.all()
    sim.set_plant(PlantOptions())
    for f in fields:
        assert np.allclose(getattr(sim.model, f), getattr(fresh, f), rtol=1e-12, atol=1e-15), f


def test_damping_friction_and_torque_limits_act_in_the_plant(robot) -> None:
    sim = Sim(robot.joint_names, SCENE_XML, plant=PlantOptions(joint_damping=0.5, joint_friction=0.2, torque_limits="gen3"))
    q, v = random_states(1, seed=5)[0]
    sim.reset(q, v)
    assert np.allclose(sim.data.qfrc_passive, -0.5 * v)  # viscous damping, N·m·s/rad
    tau = np.array([100.0, -50.0, 10.0, 0.0, 20.0, -5.0, -30.0])
    assert sim.set_torque(tau)  # saturated
    sim.step()
    assert np.allclose(sim.data.qfrc_actuator, [39, -39, 10, 0, 9, -5, -9])  # large 39 N·m, small 9 N·m
    frictional = sim.data.efc_type[: sim.data.nefc] == mujoco.mjtConstraint.mjCNSTR_FRICTION_DOF
    assert frictional.sum() == 7 and np.all(np.abs(sim.data.efc_force[: sim.data.nefc][frictional]) <= 0.2 + 1e-9)
    assert not sim.set_torque(np.clip(tau, -9, 9))
    unlimited = Sim(robot.joint_names, SCENE_XML)
    unlimited.reset(q, v)
    assert not unlimited.set_torque(tau)
    unlimited.step()
    assert np.allclose(unlimited.data.qfrc_actuator, tau)  # the paper's Assumption 1 by default


def test_rk4_plant_steps_take_the_pages_damping_implicitly(robot) -> None:
    """At the page's 2 N·m·s/rad, MuJoCo's own RK4 step at 1 ms diverges (the wrist's damped mode is outside its
    stability region); the `Sim`'s RK4 step, which takes damping implicitly, follows MuJoCo's RK4 at a step 20 ×
    smaller (where explicit damping is stable) to the first-order splitting error, closer than MuJoCo's Euler step
    (implicit in damping) at 1 ms (measured: 0.16 % of the peak speed against Euler's 0.21 %)."""
    damping, duration = 2.0, 0.3
    q, v = random_states(1, seed=11)[0]

    def mujoco_step(timestep: float, integrator: mujoco.mjtIntegrator) -> tuple[np.ndarray, bool]:
        """The joint velocities after `duration`, and whether MuJoCo flagged the run unstable."""
        m = mujoco.MjModel.from_xml_path(str(SCENE_XML))
        m.opt.timestep, m.opt.integrator = timestep, integrator
        m.dof_damping[:] = damping
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:] = q, v
        for _ in range(round(duration / timestep)):
            mujoco.mj_step(m, d)
        return d.qvel.copy(), bool(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number)

    sim = Sim(robot.joint_names, SCENE_XML, timestep=1e-3, plant=PlantOptions(joint_damping=damping), integrator="rk4")
    sim.reset(q, v)
    sim.set_torque(np.zeros(7))
    sim.step(round(duration / 1e-3))
    assert mujoco_step(1e-3, mujoco.mjtIntegrator.mjINT_RK4)[1]  # explicit damping: unstable
    fine, unstable = mujoco_step(5e-5, mujoco.mjtIntegrator.mjINT_RK4)
    euler = mujoco_step(1e-3, mujoco.mjtIntegrator.mjINT_EULER)[0]
    assert not unstable and np.abs(fine).max() > 0.3  # the arm swings under gravity
    error = np.abs(sim.state()[1] - fine).max()
    assert error < 0.005 * np.abs(fine).max() and error < np.abs(euler - fine).max()
    assert not sim.model.dof_damping.any()  # MuJoCo's RK4 stages see none of it
    sim.set_plant(PlantOptions())
    assert sim._damping is None and not sim.model.dof_damping.any()


@pytest.mark.parametrize("field, value", [("payload_kg", -0.1), ("payload_kg", 11.0), ("joint_damping", float("nan")),
                                          ("joint_friction", -1.0), ("torque_limits", "kuka")])  # fmt: skip
def test_bad_options_name_their_field(field: str, value) -> None:
    with pytest.raises(PlantError) as err:
        PlantOptions(**{field: value})
    assert err.value.field == field


@pytest.mark.parametrize("args, option", [(["--payload", "-1"], "--payload"), (["--payload", "nan"], "--payload"),
                                          (["--joint-damping", "-0.5"], "--joint-damping"),
                                          (["--joint-friction", "inf"], "--joint-friction"),
                                          (["--torque-limits", "kuka"], "--torque-limits")])  # fmt: skip
def test_bad_plant_options_exit_2_naming_the_option(args: list[str], option: str,
                                                    capsys: pytest.CaptureFixture) -> None:
    assert option in usage_error(capsys, "run", "--duration", "0.01", *args)


def summary_of(tmp_path: Path, *args: str) -> dict:
    """The summary `passivity-cbf run` writes, through its `main` in this process."""
    path = tmp_path / "summary.json"
    assert main(["run", "--quiet", "--summary", str(path), *args]) == 0
    return json.loads(path.read_text())


def test_run_with_a_payload_reports_the_plant_and_the_model_error(tmp_path: Path) -> None:
    base = ["--controller", "proposed", "--scenario", "reachable", "--duration", "1.5"]
    s = summary_of(tmp_path, *base, "--payload", "1.5")
    assert s["plant"] == {"payload_kg": 1.5, "joint_damping": 0.0, "joint_friction": 0.0, "torque_limits": None}
    ideal = summary_of(tmp_path, *base)
    assert ideal["plant"]["payload_kg"] == 0.0 and ideal["max_passivity_margin"] < 1e-4
    # Nothing pushed (S = 0), yet V rose by a quarter joule: the unmodelled 14.7 N load, less the share the model
    # learnt to carry (controllers/payload.py), which the ledger exposes.
    assert 0.0 < s["max_model_payload_kg"] < 1.5
    assert s["max_abs_supplied_energy"] == 0.0 and s["max_passivity_margin"] > 0.1
    assert s["final_goal_position_error_m"] > ideal["final_goal_position_error_m"] + 0.02  # the weight it does not carry
    assert s["steps_vdot_positive"] == 0  # the controller's model still predicts V̇ ≤ 0


def test_run_with_gen3_torque_limits_counts_saturated_steps(tmp_path: Path) -> None:
    """damped_ls on `paper` asks for ever larger torques near the singularity (it blows up at 1.5 s
    without limits); with the Gen3's limits the plant saturates instead."""
    base = ["--controller", "damped_ls", "--scenario", "paper", "--duration", "2"]
    s = summary_of(tmp_path, *base, "--torque-limits", "gen3")
    assert s["plant"]["torque_limits"] == "gen3" and s["saturated_steps"] > 100
    assert summary_of(tmp_path, *base)["saturated_steps"] == 0
    assert summary_of(tmp_path, "--controller", "proposed", "--scenario", "paper", "--duration", "2",
                      "--torque-limits", "gen3")["saturated_steps"] == 0  # fmt: skip
