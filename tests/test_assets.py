"""The MJCF in assets/ is the one robot model: what it must say for plant and controller to agree."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin

from app.sim import ROBOT_XML, SCENE_XML


def test_plant_has_no_hidden_forces_or_torque_limits() -> None:
    m = mujoco.MjModel.from_xml_path(str(SCENE_XML))
    assert m.nq == m.nv == m.nu == 7
    assert np.all(m.dof_damping == 0) and np.all(m.dof_armature == 0) and np.all(m.dof_frictionloss == 0)
    assert not m.actuator_ctrllimited.any() and not m.actuator_forcelimited.any()  # paper's Assumption 1
    assert np.all(m.actuator_gear[:, 0] == 1.0)
    arm_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]
    assert all(m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0 for g in arm_geoms)
    assert abs(m.body_mass.sum() - (1.697 + 1.3773 + 2 * 1.1636 + 0.9302 + 2 * 0.6781 + 0.5)) < 1e-9


def test_joint_ranges_follow_kinova() -> None:
    m = mujoco.MjModel.from_xml_path(str(ROBOT_XML))
    limited = {m.joint(j).name: tuple(m.jnt_range[j]) for j in range(m.njnt) if m.jnt_limited[j]}
    assert limited == {"joint_2": (-2.24, 2.24), "joint_4": (-2.57, 2.57), "joint_6": (-2.09, 2.09)}
    model = pin.buildModelFromMJCF(str(ROBOT_XML))
    assert np.allclose(model.upperPositionLimit[[1, 3, 5]], [2.24, 2.57, 2.09])


def test_tool_site_is_013_m_beyond_the_flange() -> None:
    """The flange sits at (0, 0, −0.061525) in bracelet_link with its z axis out of the arm (−z)."""
    m = mujoco.MjModel.from_xml_path(str(ROBOT_XML))
    d = mujoco.MjData(m)
    d.qpos[:] = np.random.default_rng(0).uniform(-1, 1, 7)
    mujoco.mj_forward(m, d)
    bracelet = m.body("bracelet_link").id
    R_b, p_b = d.xmat[bracelet].reshape(3, 3), d.xpos[bracelet]
    flange = p_b + R_b @ [0, 0, -0.061525]
    flange_z = R_b @ [0, 0, -1.0]
    tool = d.site("tool").xpos
    assert np.allclose(tool, flange + 0.13 * flange_z, atol=1e-12)
    assert np.allclose(d.site("tool").xmat.reshape(3, 3)[:, 2], flange_z, atol=1e-12)
