"""The four controllers at single states: constraints hold at the QP solution, identities hold exactly,
failures fall back instead of raising."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controllers import (
    CONTROLLER_NAMES,
    Controller,
    Goal,
    MomentumObserver,
    Params,
    ReferenceState,
    RobotModel,
    Terms,
    make_controller,
    nominal_input,
)
from controllers.barrier import manipulability_row
from controllers.energy_account import EnergyAccount
from controllers.passivity import task_error
from controllers.qp import Constraint, Objective, QpSolver
from tests.gen3 import Q0_PAPER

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


@pytest.fixture(scope="module")
def paper_states() -> list:
    """States along the first 4 s of the paper run under the proposed controller (rows bind on most)."""
    from app.studies.bench import collect_states

    return collect_states(40, duration_s=4.0)


def test_states_exercise_both_rows(paper_states: list) -> None:
    """The constraint tests below mean something only if the rows bind on some of their states."""
    assert sum(s.cbf_active for s in paper_states) >= 10 and sum(s.passivity_active for s in paper_states) >= 10


def test_proposed_keeps_its_rows_where_they_bind(robot: RobotModel, paper_states: list) -> None:
    ctrl = make_controller("proposed", Q0_PAPER)
    for s in paper_states:
        t = robot.terms(s.q, s.v)
        cmd = ctrl.step(t, s.reference, nominal_input(s.reference, s.goal, PARAMS.kp_ref, PARAMS.kd_ref), PARAMS)
        assert cmd.qp_status == "solved" and not cmd.fallback and not cmd.relaxed
        assert cmd.Vdot <= TOL
        row = manipulability_row(t, PARAMS)
        assert row.a @ cmd.qdd - row.b >= -TOL


@pytest.mark.parametrize("name", ["standard_qp", "proposed"])
@pytest.mark.parametrize("torque_rows", [False, True])
def test_the_one_call_tick_decides_as_the_step_by_step_path(robot: RobotModel, paper_states: list, name: str,
                                                           torque_rows: bool) -> None:  # fmt: skip
    """`TaskQP._control`'s compiled tick (`_decide`: build, projection, unpacking in one call) returns exactly what
    the step-by-step path returns (`_control_slow`: the same kernels one by one, piqp where the projection
    declines), on states where rows bind, pushed (an external torque estimate) or not, with the motors' box
    as rows or not; and it decides most of them itself."""
    from controllers.qp import PROJECTION_TOL
    from controllers.task_qp import ACTIVE_MULTIPLIER, _decide

    model = robot.model
    limits = np.array([39.0] * 4 + [9.0] * 3)
    ctrl = make_controller(name, Q0_PAPER, joint_limits=(model.lowerPositionLimit, model.upperPositionLimit),
                           actuator_limits=limits, torque_rows=torque_rows)  # fmt: skip
    rng = np.random.default_rng(5)
    decided = 0
    for s in paper_states:
        t = robot.terms(s.q, s.v)
        u_nom = nominal_input(s.reference, s.goal, PARAMS.kp_ref, PARAMS.kd_ref)
        tau_ext = t.J.T @ np.r_[rng.normal(0.0, 30.0, 3), np.zeros(3)]  # a push at the tool, as the observer reads it
        args = ctrl._problem_args(t, s.reference, u_nom, PARAMS, tau_ext)
        decided += _decide(*args, PROJECTION_TOL, ACTIVE_MULTIPLIER, np.empty(2 * t.v.shape[0] + 6 + ctrl._max_rows))[0]
        fast, slow = ctrl._control(t, s.reference, u_nom, PARAMS, tau_ext), ctrl._control_slow(t, s.reference, u_nom,
                                                                                               PARAMS, tau_ext)
        for field in ("tau", "qdd", "u_r"):
            np.testing.assert_array_equal(getattr(fast, field), getattr(slow, field))
        np.testing.assert_array_equal(fast.qp.x, slow.qp.x)
        np.testing.assert_array_equal(fast.qp.duals, slow.qp.duals)
        assert fast[4:] == slow[4:]  # V, V̇ and every flag
    assert decided >= 0.8 * len(paper_states)


@pytest.mark.parametrize("name", ["standard_qp", "proposed"])
@pytest.mark.parametrize("torque_rows", [False, True])
def test_the_fused_tick_is_the_loop_step_by_step(robot: RobotModel, paper_states: list, name: str,
                                                torque_rows: bool) -> None:  # fmt: skip
    """`TaskQP.tick` (the observer's update, the reference input, the step, the reference's integration and, for the
    proposed QP, its energy account's draw in one compiled call) gives exactly what `Controller.tick` and then
    `EnergyAccount.settle` give calling them one by one: the command, τ̂_ext, the next reference, the account's and
    the observer's state, on states where rows bind, with torques applied that the model does not explain (a push,
    as the observer reads it), from an account in debt (V₀ = 0, so that it draws)."""
    model = robot.model
    limits = np.array([39.0] * 4 + [9.0] * 3)
    ctrl = make_controller(name, Q0_PAPER, joint_limits=(model.lowerPositionLimit, model.upperPositionLimit),
                           actuator_limits=limits, torque_rows=torque_rows)  # fmt: skip
    rng = np.random.default_rng(9)
    dt = 1e-3
    for s in paper_states:
        before = robot.terms(s.q - 1e-3 * s.v, s.v + rng.normal(0.0, 0.05, 7))  # the observer's previous tick
        t = robot.terms(s.q, s.v)
        applied = t.nle + t.J.T @ np.r_[rng.normal(0.0, 30.0, 3), np.zeros(3)]
        fused, stepwise = MomentumObserver(7), MomentumObserver(7)
        for observer in (fused, stepwise):
            observer.update(before, applied, dt, PARAMS.observer_gain)
        in_debt = np.r_[0.0, 0.0, 1.0, t.xi - s.reference.xi]  # V₀ = 0, Ŝ = 0, started, last x̃̇
        ctrl.account.state[:] = in_debt
        a, b = ctrl.tick(t, s.reference, s.goal, PARAMS, fused, applied, dt), Controller.tick(
            ctrl, t, s.reference, s.goal, PARAMS, stepwise, applied, dt)  # fmt: skip
        (cmd_a, tau_a, ref_a), (cmd_b, tau_b, ref_b) = a, b
        if ctrl.reference_input:
            account = EnergyAccount()
            account.state[:] = in_debt
            assert account.settle(t, s.reference, cmd_b.V, stepwise.residual, dt, ref_b) > 0.0
            np.testing.assert_array_equal(ctrl.account.state, account.state)
        for field in ("tau", "qdd", "u_r"):
            np.testing.assert_array_equal(getattr(cmd_a, field), getattr(cmd_b, field))
        timing = {"build_time_s", "solve_time_s"}
        assert {k: v for k, v in cmd_a._asdict().items() if k not in timing | {"tau", "qdd", "u_r"}} == {
            k: v for k, v in cmd_b._asdict().items() if k not in timing | {"tau", "qdd", "u_r"}}
        np.testing.assert_array_equal(tau_a, tau_b)
        for x, y in zip(ref_a, ref_b):
            np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(fused.previous, stepwise.previous)
        np.testing.assert_array_equal(fused.filter.state, stepwise.filter.state)
        np.testing.assert_array_equal(fused.estimate, stepwise.estimate)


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


def slack_states(robot: RobotModel, n: int) -> list:
    """n random states (terms, reference, u_nom) at which eq. 9 satisfies every row of both QPs."""
    rng = np.random.default_rng(3)
    unconstrained, out = make_controller("unconstrained", Q0_PAPER), []
    limits = (robot.model.lowerPositionLimit, robot.model.upperPositionLimit)
    for q, v in random_states(200, seed=11, spread=0.8):
        t, ref, u_nom = scenario_state(robot, q, 0.3 * v, rng)
        eq9 = unconstrained.step(t, ref, u_nom, PARAMS)
        mu_row = manipulability_row(t, PARAMS)
        lo, hi = limits[0] + PARAMS.joint_margin, limits[1] - PARAMS.joint_margin
        limited = np.isfinite(lo)
        h_lo, h_hi = q - lo, hi - q
        inside = (h_lo[limited] > 0.2).all() and (h_hi[limited] > 0.2).all()
        lo_ok = eq9.qdd >= -PARAMS.alpha1 * h_lo - PARAMS.alpha2 * v * 0.3 + 1e-3
        hi_ok = -eq9.qdd >= -PARAMS.alpha1 * h_hi + PARAMS.alpha2 * v * 0.3 + 1e-3
        if (t.mu > 1.5 * PARAMS.epsilon and inside and mu_row.a @ eq9.qdd > mu_row.b + 1e-3
                and lo_ok[limited].all() and hi_ok[limited].all()):  # fmt: skip
            out.append((t, ref, u_nom, eq9))
        if len(out) == n:
            return out
    raise AssertionError(f"only {len(out)} slack states found")


def test_qp_controllers_are_eq9_when_the_rows_are_slack(robot: RobotModel) -> None:
    """DESIGN §5: whenever eq. 9 (r = 0, u_r = u_nom) satisfies the rows, both QPs return exactly it, with its
    null-space damping: τ within 1e-6 relative, u_r = u_nom."""
    states = slack_states(robot, 24)
    for name in ("proposed", "standard_qp"):
        ctrl = make_controller(name, Q0_PAPER)
        for t, ref, u_nom, eq9 in states:
            cmd = ctrl.step(t, ref, u_nom, PARAMS)
            assert cmd.qp_status == "solved" and not cmd.cbf_active and not cmd.passivity_active
            assert np.linalg.norm(cmd.tau - eq9.tau) <= 1e-6 * np.linalg.norm(eq9.tau)
            assert np.allclose(cmd.u_r, u_nom, rtol=1e-9, atol=1e-9)
            assert cmd.Vdot == pytest.approx(eq9.Vdot, rel=1e-6, abs=1e-9)


def test_captured_failing_qp_solves() -> None:
    """Regression: a proposed QP captured on the paper run at 500 Hz (t = 0.526 s) where piqp, on the raw data
    (q̈ in rad/s², the residual in N and N·m through an ill-conditioned Λ) with its default Ruiz
    preconditioning, stalled at max_iter. Whitened (`qp.whiten`) it solves, and to the same minimiser as an
    independent solve of the raw data with the preconditioner off."""
    import piqp

    from controllers.qp import whiten

    data = np.load(Path(__file__).parent / "data" / "paper_500hz_qp.npz")
    P, c, G, h = data["P"], data["c"], data["G"], data["h"]
    reference = piqp.DenseSolver()
    reference.settings.preconditioner_iter = 0
    reference.settings.eps_abs, reference.settings.eps_rel = 1e-10, 1e-12
    reference.setup(P, c, None, None, G, np.full(h.shape[0], -np.inf), h)
    assert reference.solve() == piqp.PIQP_SOLVED
    # ½ xᵀ P x + cᵀ x = ½ ‖A x + b‖² + const with A = Lᵀ, b = L⁻¹ c (P = L Lᵀ).
    L = np.linalg.cholesky(P)
    sol = QpSolver().solve_least_squares(whiten(L.T.copy(), np.linalg.solve(L, c), G, h, np.zeros(h.shape[0], bool)))
    assert sol.solved
    assert np.allclose(sol.x, reference.result.x, rtol=1e-6, atol=1e-7)


def test_proposed_solves_at_the_captured_state(robot: RobotModel) -> None:
    data = np.load(Path(__file__).parent / "data" / "paper_500hz_qp.npz")
    t = robot.terms(data["q"], data["v"])
    ref = ReferenceState(R=data["ref_R"], p=data["ref_p"], xi=data["ref_xi"])
    u_nom = nominal_input(ref, Goal(R=data["goal_R"], p=data["goal_p"]), PARAMS.kp_ref, PARAMS.kd_ref)
    cmd = make_controller("proposed", Q0_PAPER, control_period=1 / 500).step(t, ref, u_nom, PARAMS)
    assert cmd.qp_status == "solved" and not cmd.fallback and cmd.Vdot <= TOL
    row = manipulability_row(t, PARAMS)
    assert row.a @ cmd.qdd - row.b >= -TOL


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
    K_D = np.repeat([PARAMS.kd_lin, PARAMS.kd_ang], 3)
    assert cmd.Vdot == pytest.approx(-xdot @ (K_D * xdot), rel=1e-7, abs=1e-9)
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


@pytest.mark.parametrize("q, v", NONSINGULAR[:6])
def test_closed_form_laws_match_the_papers_equations(robot: RobotModel, q: np.ndarray, v: np.ndarray) -> None:
    """τ of eq. 9 and eq. 12 (compiled) against the equations written out in numpy from the Terms' fields, and
    the q̈ each reports against M⁻¹(τ − C v − g)."""
    rng = np.random.default_rng(13)
    t, ref, u_nom = scenario_state(robot, q, v, rng)
    err = task_error(t, ref, PARAMS)
    K_D = np.repeat([PARAMS.kd_lin, PARAMS.kd_ang], 3)
    J, L, Jbar = t.J, t.Lambda, t.Jbar
    f = L @ u_nom + L @ (t.Q @ (t.v - Jbar @ err.xdot)) - err.e - K_D * err.xdot
    tau0 = -PARAMS.d_null * t.v
    eq9 = J.T @ f + t.g + tau0 - J.T @ (Jbar.T @ tau0)
    J_pinv = J.T @ np.linalg.inv(J @ J.T + PARAMS.delta * np.eye(6))
    f = L @ u_nom + L @ (t.Q @ (t.v - J_pinv @ err.xdot)) + J_pinv.T @ t.g - err.e - K_D * err.xdot
    tau0 = -PARAMS.d_null * t.v - PARAMS.k_posture * (t.q - Q0_PAPER)
    eq12 = J.T @ f + tau0 - J.T @ (J_pinv.T @ tau0)
    for name, expected in (("unconstrained", eq9), ("damped_ls", eq12)):
        cmd = make_controller(name, Q0_PAPER).step(t, ref, u_nom, PARAMS)
        assert np.allclose(cmd.tau, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max()), name
        assert np.allclose(cmd.qdd, np.linalg.solve(t.M, cmd.tau - t.nle), rtol=1e-8, atol=1e-8), name
        assert cmd.V == pytest.approx(err.V) and cmd.Vdot == pytest.approx(err.vdot(cmd.qdd, u_nom), abs=1e-9)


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


def test_the_recovery_law_keeps_to_the_motors_with_the_torque_rows(robot: RobotModel, sim) -> None:
    """Out of a degenerate singularity (μ ≈ 0, here at speed, as after a push beyond the motors) the QP
    controllers follow a posture law instead of the QP; with the torque rows on it must keep |τ| ≤ τ_max too,
    with q̈ the model's answer to the clipped τ (a torque-limited 60 N push once made it ask 1.5e3 N·m)."""
    limits = sim.plant_config.torque_limits  # the Gen3's motors, from the MJCF
    t = robot.terms(np.zeros(7), np.full(7, 8.0))
    ref = ReferenceState.at_rest(t.R, t.p + 0.01)
    u_nom = nominal_input(ref, Goal(R=t.R, p=t.p + 0.2), 2.0, 2.0)
    for name in ("standard_qp", "proposed"):
        free = make_controller(name, Q0_PAPER, actuator_limits=limits).step(t, ref, u_nom, PARAMS)
        assert free.relaxed and np.any(np.abs(free.tau) > limits)  # the law alone asks for more
        cmd = make_controller(name, Q0_PAPER, actuator_limits=limits, torque_rows=True).step(t, ref, u_nom, PARAMS)
        assert cmd.relaxed and np.all(np.abs(cmd.tau) <= limits)
        np.testing.assert_allclose(cmd.qdd, t.Minv @ (cmd.tau - t.nle), rtol=1e-9, atol=1e-9)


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
    """Every QP of a 1 s run fails (w1 = w2 = 1e308 overflow AᵀA to inf, refused before piqp): the fallback alone
    must keep the arm bounded and slow it down, at 1 kHz and at 300 Hz."""
    from app.studies import experiment
    from app.world.robots import get_scenario
    from app.world.session import Session

    for rate in (1000.0, 300.0):
        session = Session(get_scenario("paper"), params=PARAMS.with_(w1=1e308, w2=1e308), control_rate=rate)
        session.sim.reset(Q0_PAPER, np.full(7, 0.5))
        s = experiment.run(session, 1.0)
        assert not s["diverged"] and s["fallback_steps"] == s["steps"] == s["qp_failures"]
        assert np.abs(session.sim.state()[1]).max() < 0.5 * np.exp(-10.0)


def test_a_tick_reads_a_state_set_between_ticks() -> None:
    """A tick reuses the state the last tick read at its end, unless the plant was reset or stepped since (here
    `Sim.reset` called directly between two ticks): the next tick starts from the state set."""
    from app.world.robots import get_scenario
    from app.world.session import Session

    session = Session(get_scenario("paper"))
    for _ in range(5):
        session.tick()
    session.sim.reset(Q0_PAPER, np.full(7, 0.25))
    tick = session.tick()
    np.testing.assert_array_equal(tick.q, Q0_PAPER)
    np.testing.assert_array_equal(tick.v, np.full(7, 0.25))
    q_end, v_end = session.sim.state()  # and an undisturbed tick starts where the last one ended
    after = session.tick()
    np.testing.assert_array_equal(after.q, q_end)
    np.testing.assert_array_equal(after.v, v_end)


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


def test_barrier_caps_are_what_the_motor_box_reaches(robot: RobotModel) -> None:
    """`reachable` (the cap on a row's demand) is the largest a·q̈ over the torque box, q̈ = M⁻¹(τ − bias): checked
    against every vertex of the box (a linear function peaks at one), at random states and rows."""
    import itertools

    from controllers.barrier import reachable

    rng = np.random.default_rng(21)
    limits = np.array([39.0] * 4 + [9.0] * 3)
    vertices = np.array(list(itertools.product((-1.0, 1.0), repeat=7))) * limits
    for q, v in random_states(6, seed=4):
        t = robot.terms(q, v)
        a, bias = rng.normal(size=7), t.nle - rng.normal(0, 5, 7)
        brute = max(a @ (t.Minv @ (tau - bias)) for tau in vertices)
        assert reachable(t.Minv, a, bias, limits) == pytest.approx(brute, rel=1e-12)


def test_the_braking_barrier_stops_within_the_distance_left() -> None:
    """`braking_demand` on the double integrator ḧ = demand, from approaches at every fraction of the fastest one a
    deceleration ā can still stop within h (ḣ₀ = −s √(2 ā h₀), s < 1): h stays positive, h_b = ḣ + √(2 ā h) stays
    ≥ 0 (to the integrator's O(dt)), and the demand never exceeds ā. Past that speed (s > 1) it brakes at ā."""
    from controllers.barrier import BRAKE_GAIN, braking_demand

    rng = np.random.default_rng(8)
    dt = 1e-4
    for _ in range(40):
        reach, h, s = rng.uniform(1.0, 100.0), rng.uniform(1e-3, 0.1), rng.uniform(0.0, 0.999)
        h_dot = -s * np.sqrt(2.0 * reach * h)
        least_h, least_hb, most = h, np.inf, -np.inf
        for _ in range(5000):
            demand = braking_demand(h, h_dot, reach, BRAKE_GAIN)
            if demand == -np.inf:  # ḣ ≥ 0: stopped
                break
            most = max(most, demand)
            h_dot += demand * dt
            h += h_dot * dt
            least_h, least_hb = min(least_h, h), min(least_hb, h_dot + np.sqrt(2.0 * reach * max(h, 0.0)))
        assert least_h > 0.0 and least_hb >= -reach * dt and most <= reach
    assert braking_demand(0.01, -1.1 * np.sqrt(2.0 * 30.0 * 0.01), 30.0, BRAKE_GAIN) == 30.0
    assert braking_demand(0.01, 0.0, 30.0, BRAKE_GAIN) == braking_demand(0.01, -0.1, np.inf, BRAKE_GAIN) == -np.inf


@pytest.mark.parametrize("q, v", NONSINGULAR[:6])
def test_barrier_rows_hold_for_the_plant_acceleration(robot: RobotModel, q: np.ndarray, v: np.ndarray) -> None:
    """With an estimated external torque τ̂ the QP's rows constrain the plant's acceleration q̈ + M⁻¹τ̂, not the
    command's: the manipulability row holds for the sum; with the same τ̂ ignored it would not be the same row."""
    rng = np.random.default_rng(int(abs(q[1]) * 1e6))
    t, ref, u_nom = scenario_state(robot, q, v, rng)
    params = PARAMS.with_(epsilon=min(0.03, 0.9 * t.mu))
    tau_ext = rng.normal(0, 3, 7)
    cmd = make_controller("proposed", Q0_PAPER).step(t, ref, u_nom, params, tau_ext)
    assert cmd.qp_status == "solved" and not cmd.fallback
    plant = cmd.qdd + t.Minv @ tau_ext
    shifted, nominal = manipulability_row(t, params, tau_ext), manipulability_row(t, params)
    assert shifted.a @ cmd.qdd - shifted.b >= -TOL and nominal.a @ plant - nominal.b >= -TOL
    assert shifted.b == pytest.approx(nominal.b - nominal.a @ (t.Minv @ tau_ext))


def test_projection_agrees_with_piqp_and_certifies_its_answer() -> None:
    """`project` (the compiled active set the QP controllers solve with first) against piqp on 400 random
    whitened QPs of the controllers' size: wherever it answers, piqp finds the same minimiser and the KKT
    conditions hold; where the rows conflict it declines (and piqp reports them infeasible)."""
    from controllers.qp import PROJECTION_TOL, project

    rng = np.random.default_rng(31)
    solver, answered, declined_infeasible = QpSolver(), 0, 0
    for _ in range(400):
        n, m = 13, int(rng.integers(1, 30))
        G = rng.normal(size=(m, n))
        c, h = 3.0 * rng.normal(size=n), rng.normal(size=m)
        if rng.random() < 0.3:  # near-dependent rows, as the torque box and a joint's speed row can be
            k = int(rng.integers(1, m + 1))
            G = np.vstack([G, G[:k] + 1e-9 * rng.normal(size=(k, n))])
            h = np.concatenate([h, h[:k] + 1e-6 * rng.normal(size=k)])
        G /= np.linalg.norm(G, axis=1)[:, None]
        ok, y, lam = project(G, h, c, PROJECTION_TOL, n)
        ref = solver.solve_stacked(np.eye(n), c, G, h)
        if not ok:
            declined_infeasible += ref.status == "primal_infeasible"
            continue
        answered += 1
        slack = G @ y - h
        assert ref.solved
        objective = lambda x: 0.5 * x @ x + c @ x  # noqa: E731
        # The same minimum (to piqp's accuracy: on near-dependent binding rows, λ ~ 10³, its x is off by ~1e-5).
        assert objective(y) <= objective(ref.x) + 1e-7 * (1.0 + abs(objective(y)))
        assert np.allclose(y, ref.x, atol=1e-4)
        assert slack.max() <= PROJECTION_TOL and lam.min() >= 0.0
        assert np.abs(slack[lam > 0.0]).max(initial=0.0) < 1e-9  # complementarity: only binding rows carry λ
        assert np.allclose(y + c + G.T @ lam, 0.0, atol=1e-9 * (1.0 + lam.sum()))  # stationarity
    assert answered >= 250 and declined_infeasible >= 1


def test_projection_declines_what_it_cannot_certify() -> None:
    """Regression: a QP captured on a torque-limited 60 N push (sweep seed 6363) whose binding rows are nearly
    dependent. The equality solve there gave multipliers of 1e17 and a y that broke a binding torque row by 72
    (whitened), and `project` had only checked the rows outside its active set: the step asked 85 N·m of a 39
    N·m motor. It now checks every row and declines, and piqp answers."""
    from controllers.qp import PROJECTION_TOL, project

    data = np.load(Path(__file__).parent / "data" / "tl_push_ill_conditioned_qp.npz")
    G, h, c = data["G"], data["h"], data["c"]
    ok, y, _ = project(G, h, c, PROJECTION_TOL, c.shape[0])
    assert not ok or (G @ y - h).max() <= PROJECTION_TOL


def test_soft_solve_is_exact_where_the_rows_agree_and_least_violating_where_they_do_not() -> None:
    """`solve_soft` returns the hard QP's solution when every row can hold; two contradictory soft rows are
    violated in proportion to their penalties while a hard row still holds."""
    from controllers.qp import whiten

    solver = QpSolver()
    A, b = np.eye(2), np.array([-1.0, -1.0])  # min ‖x − (1, 1)‖²
    G = np.array([[1.0, 0.0], [0.0, 1.0]])
    w = whiten(A, b, G, np.array([0.5, 2.0]), np.zeros(2, bool))
    hard, soft = solver.solve_least_squares(w), solver.solve_soft(w, np.array([10.0, 10.0]))
    assert np.allclose(hard.x, [0.5, 1.0], atol=1e-7) and np.allclose(soft.x, hard.x, atol=1e-7)
    # x₀ ≥ 1 (soft, cheap), x₀ ≤ 0 (soft, dear), x₁ ≤ 0.2 (hard): the dear row holds, the cheap one gives
    G = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    w = whiten(A, b, G, np.array([-1.0, 0.0, 0.2]), np.zeros(3, bool))
    assert solver.solve_least_squares(w).status == "primal_infeasible"
    soft = solver.solve_soft(w, np.array([1.0, 1e3, 0.0]))
    assert soft.solved and soft.x[1] <= 0.2 + 1e-7 and abs(soft.x[0]) < 1e-3


def test_nearly_parallel_rows_are_priced_out_exactly_where_the_soft_solve_gives_them_up() -> None:
    """Two rows that meet only far away (x₀ ≥ 1 and x₀ ≤ 10⁻³ x₁: x₁ ≥ 10³) are held by the hard QP with
    multipliers of ~10⁶. `priced_out` says so against prices of 10³, and there the soft solve (the exact penalty)
    gives them up and stays near x₀ = 0; against prices of 10⁹ it keeps both and is the hard solution."""
    from controllers.qp import priced_out, whiten

    solver = QpSolver()
    G = np.array([[-1.0, 0.0], [1.0, -1e-3]])
    w = whiten(np.eye(2), np.zeros(2), G, np.array([-1.0, 0.0]), np.zeros(2, bool))
    hard = solver.solve_least_squares(w)
    assert hard.solved and hard.x[1] >= 1e3 - 1e-6 and hard.duals.max() > 1e5
    cheap, dear = np.full(2, 1e3), np.full(2, 1e9)
    assert priced_out(hard.duals, cheap) and not priced_out(hard.duals, dear)
    assert np.linalg.norm(solver.solve_soft(w, cheap).x) < 10.0
    assert np.allclose(solver.solve_soft(w, dear).x, hard.x, rtol=1e-6)
