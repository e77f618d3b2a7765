"""The sampled-data limits of eq. 9's damping (controllers/sampling.py) against numpy written out."""

from __future__ import annotations

import numpy as np

from controllers import Params, RobotModel
from controllers.sampling import min_sampling_margin, sampled_null_damping, sampling_margin

# The wrist held straight (q₆ ≈ 0: joints 5 and 7 coaxial), where a 150 N drag sent the arm to 646 rad/s at
# 500 Hz, and a bent-wrist posture near q₀.
STRAIGHT = np.array([0.31, 1.65, 2.89, -0.77, 0.13, -0.01, 1.23])
BENT = np.array([0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57])


def null_space_inverse(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """N_a M⁻¹ of a 7-DoF arm with a full-rank 6 × 7 J, written as n nᵀ / (nᵀ M n) with n spanning J's null space
    (from the SVD): the self-motion's acceleration per unit torque, an expression the kernel does not use."""
    t = robot.terms(q, np.zeros(7))
    n = np.linalg.svd(t.J)[2][-1]
    return np.outer(n, n) / (n @ t.M @ n)


def test_the_terms_null_projected_inverse_is_the_self_motions_compliance(robot: RobotModel) -> None:
    for q in (STRAIGHT, BENT):
        t = robot.terms(q, np.zeros(7))
        P = t.N_Minv
        assert np.allclose(P, null_space_inverse(robot, q), rtol=1e-8, atol=1e-10 * np.abs(P).max())


def test_a_self_motion_too_fast_for_the_rate_is_lowered_to_dead_beat(robot: RobotModel) -> None:
    d = Params().d_null
    P = null_space_inverse(robot, STRAIGHT)
    rate = d * np.linalg.eigvalsh(P)[-1]
    assert rate > 2.0 * 500.0  # faster than explicit Euler can damp at 500 Hz: eq. 9 itself is unstable here
    dt = 1.0 / 500.0
    t = robot.terms(STRAIGHT, np.zeros(7))
    D = sampled_null_damping(t.N_Minv, d, dt)
    n = np.linalg.svd(t.J)[2][-1]
    assert np.allclose(D, np.outer(n, n) / dt, atol=1e-6 / dt)  # the one mode, at rate 1/dt
    slow = 1.0 / (2.0 * rate)  # a period short enough for the mode
    assert np.allclose(sampled_null_damping(P, d, slow), d * P, rtol=0, atol=1e-12 * d * np.abs(P).max())


def test_the_sampling_margin_is_set_by_the_fastest_mode_task_or_self_motion(robot: RobotModel) -> None:
    params, dt = Params(), 1.0 / 500.0
    for q, self_motion_fastest in ((STRAIGHT, True), (BENT, False)):
        t = robot.terms(q, np.zeros(7))
        task = np.linalg.eigvals(t.Lambda_inv @ np.diag([params.kd_lin] * 3 + [params.kd_ang] * 3)).real.max()
        null = params.d_null * np.linalg.eigvalsh(null_space_inverse(robot, q))[-1]
        assert (null > task) == self_motion_fastest
        assert np.isclose(sampling_margin(t, params, dt), 2.0 / (dt * max(task, null)), rtol=1e-8)


def test_the_least_margin_of_many_states_is_the_least_states_margin(robot: RobotModel) -> None:
    """`min_sampling_margin` (a run's statistics fold a chunk of ticks in one call, with the eigenvalues of a few
    states only) equals the least `sampling_margin` of the states, bit for bit: along a run's slowly changing
    states, on scattered ones, and where the self-motion (the straight wrist) is the fastest mode."""
    params, dt = Params(), 1.0 / 333.0
    rng = np.random.default_rng(4)
    path = [BENT + 0.01 * k * rng.normal(0.0, 1.0, 7) for k in range(40)]
    for qs in (path, rng.uniform(-2.0, 2.0, (40, 7)), [STRAIGHT, BENT, *path[:5]]):
        terms = [robot.terms(q, rng.normal(0.0, 0.5, 7)) for q in qs]
        margins = [sampling_margin(t, params, dt) for t in terms]
        assert min_sampling_margin(np.stack([t.packed for t in terms]), robot.layout, params, dt) == min(margins)
