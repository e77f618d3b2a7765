"""The exact SE(3) storage function: V̇ from the affine form against the change of V along a trajectory."""

from __future__ import annotations

import numpy as np

from app.world.sim import Sim
from controllers import Goal, Params, ReferenceState, RobotModel
from controllers.passivity import task_error
from controllers.reference import pose_error
from tests.gen3 import Q0_PAPER, SCENE_XML


def _vdot_mismatch(robot: RobotModel, dt: float, duration: float = 0.3) -> tuple[float, float]:
    """Drive the plant with an arbitrary torque and the reference with an arbitrary input, both stepped at
    dt; return (max |central difference of V − affine V̇|, max |V̇|) along the trajectory."""
    sim = Sim(robot.joint_names, SCENE_XML, timestep=dt)
    sim.reset(Q0_PAPER, np.array([0.3, -0.2, 0.4, 0.1, -0.5, 0.2, 0.3]))
    params = Params()
    pose = robot.tool_pose(Q0_PAPER)
    ref = ReferenceState(R=pose.rotation @ Goal.from_rpy([0.1, -0.2, 0.15], [0, 0, 0]).R,
                         p=pose.translation + [0.03, -0.02, 0.05], xi=np.array([0.1, 0, -0.1, 0.2, 0.1, 0]))  # fmt: skip
    V, Vdot = [], []
    for k in range(round(duration / dt)):
        q, v = sim.state()
        t = robot.terms(q, v)
        tau = t.g + 2.0 * np.sin(3.0 * k * dt + np.arange(7)) - 1.0 * v
        u_r = np.array([0.5, -0.3, 0.2, 1.0, -0.5, 0.8]) * np.cos(5.0 * k * dt)
        err = task_error(t, ref, params)
        V.append(err.V)
        Vdot.append(err.vdot(t.Minv @ (tau - t.C @ v - t.g), u_r))
        sim.set_torque(tau)
        sim.step()
        ref = ref.integrate(u_r, dt)
    V, Vdot = np.array(V), np.array(Vdot)
    fd = (V[2:] - V[:-2]) / (2 * dt)
    return float(np.abs(fd - Vdot[1:-1]).max()), float(np.abs(Vdot).max())


def test_vdot_matches_finite_difference_of_v(robot: RobotModel) -> None:
    """The affine V̇ equals dV/dt along a simulated trajectory up to the integrators' first-order error:
    the mismatch is small and halves when the step halves (a wrong formula would leave a floor)."""
    coarse, _ = _vdot_mismatch(robot, 2e-4)
    fine, scale = _vdot_mismatch(robot, 1e-4)
    assert scale > 1.0  # the trajectory is not trivial
    assert fine <= 3e-3 * scale
    assert 1.6 <= coarse / fine <= 2.4


def test_residual_zero_means_vdot_is_damping(robot: RobotModel) -> None:
    """If r(q̈, u_r) = 0 then V̇ = −x̃̇ᵀ K_D x̃̇ (the identity the unconstrained law relies on)."""
    rng = np.random.default_rng(3)
    params = Params()
    q, v = Q0_PAPER + 0.3 * rng.standard_normal(7), rng.standard_normal(7)
    t = robot.terms(q, v)
    ref = ReferenceState(R=t.R, p=t.p + 0.05, xi=rng.standard_normal(6))
    err = task_error(t, ref, params)
    res = err.residual
    u_r = rng.standard_normal(6)
    qdd = np.linalg.lstsq(res.A_qdd, -(res.A_ur @ u_r + res.r0), rcond=None)[0]
    assert np.allclose(res.A_qdd @ qdd + res.A_ur @ u_r + res.r0, 0.0, atol=1e-8)
    kd = np.array([params.kd_lin] * 3 + [params.kd_ang] * 3)
    assert np.isclose(err.vdot(qdd, u_r), -err.xdot @ (kd * err.xdot), rtol=1e-8, atol=1e-10)


def test_pose_error_is_zero_on_the_goal() -> None:
    goal = Goal.from_rpy([np.pi, 0, np.pi / 2], [0.2, 1.4, 0.5])
    assert np.allclose(pose_error(goal.R, goal.p, goal), 0.0)
    R = goal.R @ Goal.from_rpy([0, 0, 0.3], [0, 0, 0]).R
    assert np.isclose(np.linalg.norm(pose_error(R, goal.p, goal)[3:]), 0.3)
