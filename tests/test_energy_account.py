"""The proposed controller's energy account (controllers/energy_account.py): the draw's geometry against V itself,
the estimated supply against an independent J̄, and the closed loop's ledger where the zero-order hold used to
create energy."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from app.studies.runspec import RunSpec, execute
from controllers import Goal, Params, ReferenceState, RobotModel
from controllers.energy_account import RESIDUAL_FLOOR, EnergyAccount
from controllers.passivity import task_error
from tests.conftest import random_states

DT = 1e-3


def _reference(terms, rng: np.random.Generator, turn: float) -> ReferenceState:
    """A reference off the tool in position and twist, and by ~`turn` rad in orientation."""
    R = terms.R @ Goal.from_rpy(turn * rng.normal(size=3), [0, 0, 0]).R
    return ReferenceState(R=R, p=terms.p + 0.05 * rng.normal(size=3), xi=terms.xi + 0.3 * rng.normal(size=6))


def _copy(ref: ReferenceState) -> ReferenceState:
    return ReferenceState(ref.R.copy(), ref.p.copy(), ref.xi.copy())


@pytest.mark.parametrize("turn", [0.0, 0.5])
def test_the_draw_takes_the_excess_out_of_v(robot: RobotModel, turn: float) -> None:
    """Drawn in place (the following reference = this tick's), V falls by L̂ exactly without a turn, and with one by
    at most L̂ (the rotation's part scales by at least c²) and at least half of it."""
    params = Params()
    rng = np.random.default_rng(3)
    for q, v in random_states(8, seed=11):
        terms = robot.terms(q, v)
        ref = _reference(terms, rng, turn)
        V = task_error(terms, ref, params).V
        for share in (0.1, 0.6, 1.0):
            account = EnergyAccount()
            account.state[:3] = (V, -share * V, 1.0)  # V₀ = V and Ŝ = −share·V: L̂ = share·V
            account.state[3:] = terms.xi - ref.xi
            drawn = _copy(ref)
            assert account.settle(terms, ref, V, np.zeros(7), DT, drawn) == pytest.approx(share * V)
            assert np.allclose(drawn.R @ drawn.R.T, np.eye(3), atol=1e-12)
            V_drawn = task_error(terms, drawn, params).V
            if turn == 0.0:
                assert V_drawn == pytest.approx((1.0 - share) * V, rel=1e-9, abs=1e-12)
            else:
                assert (1.0 - share) * V - 1e-12 <= V_drawn <= (1.0 - 0.5 * share) * V


def test_no_draw_while_the_account_is_in_credit(robot: RobotModel) -> None:
    params = Params()
    rng = np.random.default_rng(5)
    q, v = random_states(1, seed=2)[0]
    terms = robot.terms(q, v)
    ref = _reference(terms, rng, 0.3)
    V = task_error(terms, ref, params).V
    account = EnergyAccount()
    drawn = _copy(ref)
    assert account.settle(terms, ref, V, np.zeros(7), DT, drawn) == 0.0  # the first tick sets V₀
    assert account.state[0] == V
    assert account.settle(terms, ref, 0.5 * V, np.zeros(7), DT, drawn) == 0.0  # V fell: nothing to give back
    for a, b in zip(drawn, ref):
        assert np.array_equal(a, b)


def test_the_estimated_supply_is_the_residuals_work_beyond_its_floor(robot: RobotModel) -> None:
    """Over the period between two ticks Ŝ grows by dt (1 − floor/‖e‖) eᵀ J̄ x̃̇_mid, e the observer's residual,
    J̄ = M⁻¹Jᵀ(J M⁻¹ Jᵀ)⁻¹ from the model's M and J (not the kernel's J̄) and x̃̇_mid the mean of the two ticks' x̃̇;
    not at all for a residual within the floor, nor on the first tick (which only records)."""
    params = Params()
    rng = np.random.default_rng(9)
    for (q0, v0), (q, v) in zip(random_states(5, seed=4), random_states(5, seed=5)):
        first, terms = robot.terms(q0, v0), robot.terms(q, v)
        ref0, ref = _reference(first, rng, 0.2), _reference(terms, rng, 0.2)
        Minv_JT = np.linalg.solve(terms.M, terms.J.T)
        Jbar = Minv_JT @ np.linalg.inv(terms.J @ Minv_JT)
        xdot_mid = 0.5 * ((first.xi - ref0.xi) + (terms.xi - ref.xi))
        for size in (0.5 * RESIDUAL_FLOOR, 20.0):
            residual = rng.normal(size=7)
            residual *= size / np.linalg.norm(residual)
            account = EnergyAccount()
            account.settle(first, ref0, task_error(first, ref0, params).V, residual, DT, _copy(ref0))
            assert account.state[1] == 0.0
            account.settle(terms, ref, task_error(terms, ref, params).V, residual, DT, _copy(ref))
            expected = DT * max(0.0, 1.0 - RESIDUAL_FLOOR / size) * residual @ Jbar @ xdot_mid
            assert account.state[1] == pytest.approx(expected, rel=1e-8, abs=1e-15)


# Seed 2412's slider corner that created the most with the page's default weights (4.3e-4 J in 3 s before the
# account): ε at the singular set's edge and the fastest, least damped reference the page allows.
CORNER = RunSpec(controller="proposed", scenario="reachable", duration=1.5, epsilon=0.005, kp_ref=20.0, kd_ref=0.5,
                 goal_position=(-1.140466560026486, -0.40344833433578414, 0.9935717259487096),
                 goal_rpy=(np.pi, 0.0, 1.5382395877849238))  # fmt: skip


@pytest.mark.parametrize("integrator", ["rk4", "euler"])
def test_a_fast_reference_at_the_singular_set_creates_no_energy(integrator: str) -> None:
    """Undisturbed from V = 0: the zero-order hold created 3.4e-4 J in these 1.5 s (34 × the criterion's 10 µJ), with
    V̇ ≤ 0 at every sample; with the account the loop's ledger stays within one period's creation, on the studies'
    RK4 plant steps and the page's Euler steps alike (whose own error the account gives back too). The observer's
    residual, reading the hold as an external torque, stays under the floor that keeps it from crediting that energy
    back."""
    spec = replace(CORNER, integrator=integrator)
    session = spec.session()
    residuals = []
    s = execute(spec, session=session, on_tick=lambda _: residuals.append(np.linalg.norm(session.observer.residual)))
    assert not s["diverged"] and s["steps_vdot_positive"] == 0 and s["max_abs_supplied_energy"] == 0.0
    assert s["min_mu"] >= 0.99 * CORNER.epsilon
    assert s["max_passivity_margin"] <= 1e-6
    assert 0.0 < max(residuals) < RESIDUAL_FLOOR
