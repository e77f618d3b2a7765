"""RobotModel against MuJoCo (an independent implementation of the same MJCF) and finite differences."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from app.world.sim import Sim, joint_mapping
from controllers import RobotModel, Terms
from tests.gen3 import ROBOT_XML

from .conftest import random_states

STATES = random_states(20, seed=1)


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-12))


def mujoco_quantities(sim: Sim, q: np.ndarray, v: np.ndarray):
    """M, C v + g, J (6×7, [jacp; jacr]) and the tool pose from MuJoCo, in the model's joint order."""
    m, d, mp = sim.model, sim.data, sim.map
    sim.reset(q, v)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, jacr, m.site("tool").id)
    J = np.vstack([jacp, jacr])[:, mp.dof]
    return M[np.ix_(mp.dof, mp.dof)], d.qfrc_bias[mp.dof].copy(), J, sim.tool_position(), sim.tool_rotation()


@pytest.mark.parametrize("q, v", STATES)
def test_terms_match_mujoco(robot: RobotModel, sim: Sim, q: np.ndarray, v: np.ndarray) -> None:
    t = robot.terms(q, v)
    M, bias, J, p, R = mujoco_quantities(sim, q, v)
    assert rel_err(t.M, M) <= 1e-8
    assert rel_err(t.C @ v + t.g, bias) <= 1e-8
    assert rel_err(t.nle, bias) <= 1e-8
    assert rel_err(t.g, mujoco_quantities(sim, q, np.zeros(7))[1]) <= 1e-8  # bias at rest is gravity
    assert np.allclose(t.Minv @ t.M, np.eye(7), atol=1e-9)
    assert rel_err(t.J, J) <= 1e-8
    assert np.allclose(t.p, p, atol=1e-12) and np.allclose(t.R, R, atol=1e-12)


def test_joint_mapping_is_by_name(robot: RobotModel, sim: Sim) -> None:
    mp = joint_mapping(sim.model, robot.joint_names)
    names = [sim.model.joint(int(np.flatnonzero(sim.model.jnt_qposadr == a)[0])).name for a in mp.qpos]
    assert names == robot.joint_names
    with pytest.raises(ValueError, match="no joint"):
        joint_mapping(sim.model, ["joint_1", "elbow"])


def test_coriolis_is_christoffel(robot: RobotModel) -> None:
    """Ṁ − 2C is skew-symmetric, with Ṁ by a central difference along v."""
    for q, v in STATES[:5]:
        h = 1e-6
        Mdot = (robot.terms(q + h * v, v).M - robot.terms(q - h * v, v).M) / (2 * h)
        S = Mdot - 2 * robot.terms(q, v).C
        assert np.abs(S + S.T).max() <= 1e-6 * np.abs(Mdot).max()


def test_jacobian_rate_and_manipulability_derivatives(robot: RobotModel) -> None:
    """J̇ v, J_μ and J̇_μ against finite differences of J, μ and J_μ."""
    h = 1e-6
    for q, v in STATES[:8]:
        t = robot.terms(q, v)
        J_fd = (robot.terms(q + h * v, v).J - robot.terms(q - h * v, v).J) / (2 * h)
        assert rel_err(t.Jdot_v, J_fd @ v) <= 1e-6
        assert rel_err(t.Jdot, J_fd) <= 1e-6
        grad_fd = np.array([(robot.manipulability(q + h * e) - robot.manipulability(q - h * e)) / (2 * h)
                            for e in np.eye(7)])  # fmt: skip
        assert rel_err(t.J_mu, grad_fd) <= 1e-6
        assert t.mu == pytest.approx(robot.manipulability(q), rel=1e-12)
        Jmu_fd = (robot.terms(q + h * v, v).J_mu - robot.terms(q - h * v, v).J_mu) / (2 * h)
        assert rel_err(t.Jdot_mu, Jmu_fd) <= 1e-6


def test_task_space_inertia_identities(robot: RobotModel) -> None:
    q, v = STATES[0]
    t = robot.terms(q, v)
    assert np.allclose(t.Lambda @ t.Lambda_inv, np.eye(6), atol=1e-8)
    assert np.allclose(t.J @ t.Jbar, np.eye(6), atol=1e-8)
    assert np.allclose(t.Q, t.J @ np.linalg.solve(t.M, t.C) - t.Jdot, atol=1e-8)


def test_model_errors(tmp_path) -> None:
    from controllers import ModelError

    with pytest.raises(ModelError, match="no MJCF"):
        RobotModel.from_mjcf(tmp_path / "missing.xml")
    arm = tmp_path / "ball.xml"  # a ball joint: three dofs in one joint, which the kernel does not handle
    arm.write_text('<mujoco><worldbody><body name="a"><joint name="j" type="ball"/><geom size="0.1" mass="1"/>'
                   '<site name="tool" pos="0 0 0.2"/></body></worldbody></mujoco>')  # fmt: skip
    with pytest.raises(ModelError, match="one-dof"):
        RobotModel.from_mjcf(arm)
    with pytest.raises(ModelError, match="no frame named"):
        RobotModel(RobotModel.from_mjcf(ROBOT_XML).model, tool_frame="gripper")


def test_barrier_rate_matches_second_difference_of_mu(robot: RobotModel) -> None:
    """ḧ = J_μ q̈ + J̇_μ v (what the ECBF row constrains) against the second central difference of μ along
    q(s) = q + v s + ½ q̈ s², independent of the row's own formula."""
    rng = np.random.default_rng(4)
    for q, v in STATES[:6]:
        qdd = rng.normal(0.0, 2.0, 7)
        t = robot.terms(q, v)
        h = 1e-4
        mu = [robot.manipulability(q + v * s + 0.5 * qdd * s * s) for s in (-h, 0.0, h)]
        hddot_fd = (mu[0] - 2 * mu[1] + mu[2]) / h**2
        assert t.J_mu @ qdd + t.Jdot_mu_v == pytest.approx(hddot_fd, rel=1e-4, abs=1e-8)
        assert t.mu_dot == pytest.approx((mu[2] - mu[0]) / (2 * h), rel=1e-6, abs=1e-10)


def test_singular_and_non_finite_states(robot: RobotModel) -> None:
    """Arm stretched straight up: J M⁻¹ Jᵀ is singular, flagged, and Λ stays finite (pseudo-inverse).
    A non-finite state is refused with a named error, not a numba exception."""
    from controllers import NonFiniteState

    t = robot.terms(np.zeros(7), np.zeros(7))
    assert t.mu < 1e-6 and t.singular and np.all(np.isfinite(t.Lambda))
    assert not robot.terms(*STATES[0]).singular
    with pytest.raises(NonFiniteState):
        robot.terms(np.full(7, np.nan), np.zeros(7))


@pytest.mark.parametrize("frame", ["tool", "forearm_link"])
def test_tool_kinematics_match_pinocchio(robot: RobotModel, frame: str) -> None:
    """J and J̇, which the kernel builds from the joints' motion subspaces, against pinocchio's own frame
    Jacobian and its time variation; on a frame that only joints 1–4 move, too (its other columns are 0)."""
    model = robot if frame == "tool" else RobotModel(robot.model, tool_frame=frame)
    fid, data = model.model.getFrameId(frame), model.model.createData()
    lwa = pin.LOCAL_WORLD_ALIGNED
    for q, v in STATES[:5]:
        t = model.terms(q, v)
        pin.computeJointJacobiansTimeVariation(model.model, data, q, v)
        pin.updateFramePlacements(model.model, data)
        assert np.allclose(t.J, pin.getFrameJacobian(model.model, data, fid, lwa), atol=1e-12)
        assert np.allclose(t.Jdot, pin.getFrameJacobianTimeVariation(model.model, data, fid, lwa), atol=1e-11)
    if frame != "tool":
        assert np.all(t.J[:, 4:] == 0.0) and t.mu < 1e-12  # four joints cannot span six task directions


def test_terms_attributes_are_views_of_one_buffer(robot: RobotModel) -> None:
    """What a kernel reads (`packed`) and what Python reads (the attributes) are the same memory; a copy
    of the buffer is a separate snapshot."""
    q, v = STATES[0]
    t = robot.terms(q, v)
    for name, (start, stop, _) in t.layout.slices.items():  # every field of the layout is an attribute
        assert np.array_equal(np.ravel(getattr(t, name)), t.packed[start:stop])
    for name in ("M", "J", "Lambda", "J_mu", "p"):
        assert np.shares_memory(getattr(t, name), t.packed)
    copy = Terms(t.packed.copy(), t.layout)
    copy.J_mu[:] = 0.0
    assert np.any(t.J_mu != 0.0) and not np.shares_memory(copy.M, t.packed)
    assert t.layout.size == t.packed.size and t.singular is False and isinstance(t.mu, float)
