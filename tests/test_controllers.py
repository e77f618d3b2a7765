"""The four controllers at single states: constraints hold at the QP solution, identities hold exactly,
failures fall back instead of raising."""

from __future__ import annotations

import numpy as np
import pytest

from app.scenarios import Q0_PAPER
from controllers import (
    CONTROLLER_NAMES,
    Goal,
    Params,
    ReferenceState,
    RobotModel,
    Terms,
    make_controller,
    nominal_input,
)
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


def test_states_exercise_both_rows(robot: RobotModel) -> None:
    """The constraint tests below mean something only if the rows bind on some of their states."""
    rng = np.random.default_rng(0)
    ctrl = make_controller("proposed", Q0_PAPER)
    cmds = []
    for q, v in NONSINGULAR:
        t, ref, u_nom = scenario_state(robot, q, v, rng)
        cmds.append(ctrl.step(t, ref, u_nom, PARAMS.with_(epsilon=min(0.03, 0.9 * t.mu))))
    assert sum(c.cbf_active for c in cmds) >= 5 and sum(c.passivity_active for c in cmds) >= 2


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


def test_damped_ls_posture_acts_in_the_null_space(robot: RobotModel) -> None:
    """The posture torque is projected by I − Jᵀ J_δ†ᵀ: moving q₀ changes τ only by Δτ with J_δ†ᵀ Δτ → 0
    as δ → 0 (the task-space force is untouched), while the posture does change τ."""
    rng = np.random.default_rng(2)
    q, v = NONSINGULAR[0]
    t, ref, u_nom = scenario_state(robot, q, v, rng)
    params = PARAMS.with_(delta=1e-9)
    a = make_controller("damped_ls", Q0_PAPER).step(t, ref, u_nom, params)
    b = make_controller("damped_ls", Q0_PAPER + 0.3).step(t, ref, u_nom, params)
    d_tau = b.tau - a.tau
    assert np.linalg.norm(d_tau) > 0.05  # k_post · 0.3 rad, in the one null-space direction
    assert np.linalg.norm(np.linalg.pinv(t.J).T @ d_tau) < 1e-6 * np.linalg.norm(d_tau)


def test_every_controller_survives_a_singular_state(robot: RobotModel) -> None:
    """Arm stretched straight up (μ ≈ 0): every controller returns a finite command, none raises."""
    q = np.zeros(7)
    t = robot.terms(q, np.full(7, 0.1))
    assert t.mu < 1e-6
    ref = ReferenceState.at_rest(t.R, t.p + 0.01)
    u_nom = nominal_input(ref, Goal(R=t.R, p=t.p + 0.2), 2.0, 2.0)
    assert t.singular is False or np.all(np.isfinite(t.Lambda))
    for name in CONTROLLER_NAMES:
        cmd = make_controller(name, Q0_PAPER).step(t, ref, u_nom, PARAMS)
        assert cmd.controller == name
        assert np.all(np.isfinite(cmd.tau)) and np.all(np.isfinite(cmd.u_r))


def test_failed_qp_falls_back(robot: RobotModel) -> None:
    """A NaN in the model or in u_nom never reaches piqp: the controller reports it and falls back."""
    q, v = NONSINGULAR[1]
    t = robot.terms(q, v)
    broken = Terms(t.packed.copy(), t.layout)
    broken.J_mu[:] = np.nan
    ref = ReferenceState.at_rest(t.R, t.p)
    ref = ref._replace(xi=np.full(6, 0.1))
    for name in ("standard_qp", "proposed"):
        for terms, u_nom in ((broken, np.zeros(6)), (t, np.full(6, np.nan))):  # a NaN in the model, in the input
            cmd = make_controller(name, Q0_PAPER).step(terms, ref, u_nom, PARAMS)
            assert cmd.fallback and cmd.qp_status == "invalid_input"
            assert np.allclose(cmd.qdd, -PARAMS.d_fallback * v)  # inertia-scaled damping ...
            assert np.allclose(cmd.tau, t.M @ cmd.qdd + t.C @ v + t.g)  # ... with gravity and Coriolis compensated
            assert np.allclose(cmd.u_r, -PARAMS.kd_ref * ref.xi)  # the reference brakes, finite even if u_nom is not


def test_fallback_is_stable_in_closed_loop() -> None:
    """Every QP of a 1 s run fails (w2 = 1e308 overflows P to inf, refused before piqp): the fallback alone
    must keep the arm bounded and slow it down, at 1 kHz and at 300 Hz."""
    from app import experiment
    from app.scenarios import get_scenario
    from app.session import Session

    for rate in (1000.0, 300.0):
        session = Session(get_scenario("paper"), params=PARAMS.with_(w2=1e308), control_rate=rate)
        session.sim.reset(Q0_PAPER, np.full(7, 0.5))
        s = experiment.run(session, 1.0)
        assert not s["diverged"] and s["fallback_steps"] == s["steps"] == s["qp_failures"]
        assert np.abs(session.sim.state()[1]).max() < 0.5 * np.exp(-10.0)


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
