"""The four controllers at single states: constraints hold at the QP solution, identities hold exactly,
failures fall back instead of raising."""

from __future__ import annotations

import numpy as np
import pytest

from app.scenarios import Q0_PAPER
from controllers import CONTROLLER_NAMES, Goal, Params, ReferenceState, RobotModel, make_controller, nominal_input
from controllers.barrier import manipulability_row
from controllers.passivity import kd_vector, task_error
from controllers.qp import Constraint, Objective, QpSolver

from .conftest import random_states

PARAMS = Params()
# The solver's tolerance: piqp eps_abs = 1e-9 on rows scaled to O(1) (the V̇ row is divided by ‖x̃̇‖).
TOL = 1e-6


def scenario_state(robot: RobotModel, q: np.ndarray, v: np.ndarray, rng: np.random.Generator):
    """Terms, a reference near the tool (moving), and u_nom toward a goal 0.3 m away."""
    t = robot.terms(q, v)
    ref = ReferenceState(R=t.R, p=t.p + rng.normal(0, 0.02, 3), xi=rng.normal(0, 0.2, 6))
    goal = Goal(R=t.R, p=t.p + np.array([0.0, 0.3, 0.0]))
    return t, ref, nominal_input(ref, goal, PARAMS.kp_ref, PARAMS.kd_ref)


NONSINGULAR = [(q, v) for q, v in random_states(40, seed=7, spread=0.8)][:20]


@pytest.mark.parametrize("q, v", NONSINGULAR)
def test_proposed_satisfies_passivity_and_barrier(robot: RobotModel, q: np.ndarray, v: np.ndarray) -> None:
    rng = np.random.default_rng(int(abs(q[0]) * 1e6))
    t, ref, u_nom = scenario_state(robot, q, v, rng)
    eps = min(0.03, 0.9 * t.mu)  # non-singular: start inside the safe set
    params = PARAMS.with_(epsilon=eps)
    cmd = make_controller("proposed", Q0_PAPER).step(t, ref, u_nom, params)
    assert cmd.qp_status == "solved" and not cmd.fallback
    assert cmd.Vdot <= TOL
    row = manipulability_row(t, params)
    assert row.a @ cmd.qdd - row.b >= -TOL
    assert np.allclose(cmd.tau, t.M @ cmd.qdd + t.C @ v + t.g)


def test_proposed_at_rest_on_the_goal(robot: RobotModel) -> None:
    """x̃̇ ≈ 0: the V̇ row vanishes (DESIGN §6) and must not make the QP report infeasible."""
    t = robot.terms(Q0_PAPER, np.zeros(7))
    ref = ReferenceState.at_rest(t.R, t.p)
    goal = Goal(R=t.R, p=t.p)
    ctrl = make_controller("proposed", Q0_PAPER)
    for v in (np.zeros(7), np.full(7, 1e-12), np.full(7, 1e-7)):
        tv = robot.terms(Q0_PAPER, v)
        cmd = ctrl.step(tv, ref, nominal_input(ref, goal, 2.0, 2.0), PARAMS)
        assert cmd.qp_status == "solved" and not cmd.fallback
        assert cmd.Vdot <= TOL
        assert np.abs(cmd.u_r).max() < 1e-3


@pytest.mark.parametrize("q, v", NONSINGULAR[:8])
def test_unconstrained_vdot_is_minus_damping(robot: RobotModel, q: np.ndarray, v: np.ndarray) -> None:
    rng = np.random.default_rng(11)
    t, ref, u_nom = scenario_state(robot, q, v, rng)
    cmd = make_controller("unconstrained", Q0_PAPER).step(t, ref, u_nom, PARAMS)
    xdot = task_error(t, ref, PARAMS).xdot
    assert cmd.Vdot == pytest.approx(-xdot @ (kd_vector(PARAMS) * xdot), rel=1e-7, abs=1e-9)
    assert np.allclose(cmd.u_r, u_nom)


@pytest.mark.parametrize("q, v", NONSINGULAR[:8])
def test_standard_qp_keeps_the_barrier_row(robot: RobotModel, q: np.ndarray, v: np.ndarray) -> None:
    rng = np.random.default_rng(5)
    t, ref, u_nom = scenario_state(robot, q, v, rng)
    params = PARAMS.with_(epsilon=min(0.03, 0.9 * t.mu))
    cmd = make_controller("standard_qp", Q0_PAPER).step(t, ref, u_nom, params)
    assert cmd.qp_status == "solved"
    row = manipulability_row(t, params)
    assert row.a @ cmd.qdd - row.b >= -TOL
    assert np.allclose(cmd.u_r, u_nom)


def test_damped_ls_matches_unconstrained_away_from_singularities(robot: RobotModel) -> None:
    rng = np.random.default_rng(2)
    q, v = NONSINGULAR[0]
    t, ref, u_nom = scenario_state(robot, q, v, rng)
    exact = make_controller("unconstrained", Q0_PAPER).step(t, ref, u_nom, PARAMS)
    damped = make_controller("damped_ls", Q0_PAPER).step(t, ref, u_nom, PARAMS.with_(delta=1e-9))
    # Same task acceleration (they differ only in the null space), hence the same V̇.
    assert np.allclose(t.J @ damped.qdd, t.J @ exact.qdd, atol=1e-5)
    assert damped.Vdot == pytest.approx(exact.Vdot, rel=1e-4, abs=1e-7)


def test_every_controller_survives_a_singular_state(robot: RobotModel) -> None:
    """Arm stretched straight up (μ ≈ 0): every controller returns a finite command, none raises."""
    q = np.zeros(7)
    t = robot.terms(q, np.full(7, 0.1))
    assert t.mu < 1e-6
    ref = ReferenceState.at_rest(t.R, t.p + 0.01)
    u_nom = nominal_input(ref, Goal(R=t.R, p=t.p + 0.2), 2.0, 2.0)
    for name in CONTROLLER_NAMES:
        cmd = make_controller(name, Q0_PAPER).step(t, ref, u_nom, PARAMS)
        assert cmd.controller == name
        assert np.all(np.isfinite(cmd.tau)) or cmd.fallback


def test_failed_qp_falls_back(robot: RobotModel) -> None:
    """A NaN in the model never reaches piqp: the controller reports it and returns τ = g − d v."""
    q, v = NONSINGULAR[1]
    t = robot.terms(q, v)
    broken = t._replace(J_mu=np.full(7, np.nan))
    ref = ReferenceState.at_rest(t.R, t.p)
    for name in ("standard_qp", "proposed"):
        cmd = make_controller(name, Q0_PAPER).step(broken, ref, np.zeros(6), PARAMS)
        assert cmd.fallback and cmd.qp_status == "invalid_input"
        assert np.allclose(cmd.tau, t.g - PARAMS.d_fallback * v)


def test_qp_solver_refuses_non_finite_bounds() -> None:
    """piqp would silently drop a row with a NaN bound and report success; the wrapper refuses it."""
    solver = QpSolver()
    objective = Objective(P=np.eye(2), c=np.zeros(2))
    ok = solver.solve(objective, [Constraint(G=np.array([[1.0, 0.0]]), h=np.array([-1.0]))])
    assert ok.solved and ok.x[0] == pytest.approx(-1.0, abs=1e-7) and ok.duals[0] > 0.5
    bad = solver.solve(objective, [Constraint(G=np.array([[1.0, 0.0]]), h=np.array([np.nan]))])
    assert not bad.solved and bad.status == "invalid_input" and bad.x is None
    infeasible = solver.solve(objective, [Constraint(G=np.array([[1.0, 0.0], [-1.0, 0.0]]), h=np.array([-1.0, -1.0]))])
    assert not infeasible.solved and infeasible.status == "primal_infeasible"


def test_params_are_validated() -> None:
    from controllers import ParamError

    for field, value in (("epsilon", 0.0), ("w1", -1.0), ("w2", float("nan")), ("kp_ref", float("inf"))):
        with pytest.raises(ParamError) as info:
            PARAMS.with_(**{field: value})
        assert info.value.field == field
