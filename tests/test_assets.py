"""The MJCF in assets/ is the one robot model: what it must say for plant and controller to agree."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
from tests.gen3 import ROBOT_XML, SCENE_XML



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


def body_frame_vertices(m: mujoco.MjModel, geom: int) -> np.ndarray:
    """A mesh geom's vertices in its body's frame (MuJoCo stores them about the mesh's own centre)."""
    mesh = m.geom_dataid[geom]
    vertices = m.mesh_vert[m.mesh_vertadr[mesh]: m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]]
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, m.geom_quat[geom])
    return vertices @ R.reshape(3, 3).T + m.geom_pos[geom]


def test_each_link_mesh_spans_its_body_from_joint_to_child_joint() -> None:
    """Kinova's meshes sit on the right bodies with no offset: each one's bounding box (in the body frame)
    holds the body's own joint and the next body's joint (the bracelet's: the flange), within 3 mm."""
    m = mujoco.MjModel.from_xml_path(str(ROBOT_XML))
    meshes = [g for g in range(m.ngeom) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH]
    assert len(meshes) == 8 and all(m.geom_group[g] == 2 and m.geom_contype[g] == 0 for g in meshes)
    flange = np.array([0.0, 0.0, -0.061525])
    for g in meshes:
        body = m.geom_bodyid[g]
        children = [b for b in range(m.nbody) if m.body_parentid[b] == body and b != body]
        ends = [np.zeros(3)] + ([m.body_pos[children[0]]] if children else [flange])
        vertices = body_frame_vertices(m, g)
        low, high = vertices.min(axis=0) - 0.003, vertices.max(axis=0) + 0.003
        for end in ends:
            assert np.all((low <= end) & (end <= high)), (m.body(body).name, end, low, high)
        assert np.all(high - low < 0.3), m.body(body).name  # one link, not the whole arm


def test_meshes_fit_the_budget() -> None:
    meshes = list((ROBOT_XML.parent / "meshes").glob("*.obj"))
    assert len(meshes) == 8 and sum(p.stat().st_size for p in meshes) < 2e6
    assert (ROBOT_XML.parent / "meshes" / "LICENSE").read_text().count("Kinova") >= 1


def test_the_collision_pass_is_skipped_only_where_no_contact_can_arise(sim) -> None:  # noqa: ANN001
    """The arm's geoms cannot collide (contype/conaffinity 0), so `Sim` turns MuJoCo's collision pass off; a floor
    with a ball on it can, and would keep it."""
    from app.world.sim import _can_collide

    assert sim.model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert not _can_collide(mujoco.MjModel.from_xml_path(str(SCENE_XML)))
    ball = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom type="plane" size="1 1 .1"/>'
                                          '<body pos="0 0 .3"><freejoint/><geom size=".1"/></body></worldbody></mujoco>')
    assert _can_collide(ball)
