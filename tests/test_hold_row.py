"""The proposed QP's hold row (controllers/task_qp.py `hold_value`, `hold_cut`): V̇ at the period's mean relative velocity.

Checked against an independent source, MuJoCo: the arm driven over one control period by the decision's torque
(held, in fine plant steps: the arm's own continuous motion) and the reference by its zero-order-hold step, V's
change over the period is dt·g(x) up to O(dt³), where the sample's dt·V̇ misses it by the hold's second-order
term. Then the cut's geometry: a tangent of the convex g, so every decision with g ≤ 0 keeps it.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.world.sim import Sim
from controllers import Goal, Params, ReferenceState, RobotModel, make_controller
from controllers.energy_account import RESIDUAL_FLOOR
from controllers.passivity import task_error
from controllers.task_qp import hold_cut, hold_value, period_share
from tests.conftest import random_states
from tests.gen3 import Q0_PAPER, SCENE_XML

DT = 1e-3


def _setup(robot: RobotModel, q: np.ndarray, v: np.ndarray, rng: np.random.Generator, still: bool):
    """A state, a reference near the tool (moving with it when `still`: x̃̇ = 0), and the proposed QP's data."""
    terms = robot.terms(q, v)
    xi = terms.xi.copy() if still else terms.xi + 0.3 * rng.normal(size=6)
    ref = ReferenceState(R=terms.R @ Goal.from_rpy(0.1 * rng.normal(size=3), [0, 0, 0]).R,
                         p=terms.p + 0.03 * rng.normal(size=3), xi=xi)  # fmt: skip
    controller = make_controller("proposed", Q0_PAPER, joint_limits=(robot.model.lowerPositionLimit,
                                 robot.model.upperPositionLimit), control_period=DT)  # fmt: skip
    params = Params()
    w, _, _, vdot, hold, *_ = controller.problem(terms, ref, np.zeros(6), params, np.zeros(7))
    return terms, ref, params, w, vdot, hold


def _g(terms, w, vdot, hold, x: np.ndarray) -> tuple[float, np.ndarray, float]:
    g, grad = hold_value(terms.packed, terms.layout.dtype, hold, vdot, DT, x)
    row, bound, _ = hold_cut(w.L, w.x0, x, g, grad)
    return g, row, bound


@pytest.mark.parametrize("still", [True, False])
def test_the_hold_row_predicts_vs_change_over_one_period(robot: RobotModel, still: bool) -> None:
    """ΔV over one period (MuJoCo, 100 plant steps; the reference's ZOH step) against dt·g(x) and dt·V̇(x). With
    x̃̇ = 0 the sample's V̇ is 0 whatever the decision, and g carries all of ΔV to O(dt³); moving, it takes most of
    the error away in most states (measured: by 3–50× in 11 of 12)."""
    rng = np.random.default_rng(11)
    sim = Sim(robot.joint_names, SCENE_XML, timestep=DT / 100)
    errors_g, errors_vdot = [], []
    for q, v in random_states(12, seed=5, spread=0.5):
        terms, ref, params, w, vdot, hold = _setup(robot, q, 0.3 * v, rng, still)
        x = np.concatenate([rng.normal(0.0, 3.0, 7), rng.normal(0.0, 3.0, 6)])  # q̈ (rad/s²), u_r (m/s², rad/s²)
        g = _g(terms, w, vdot, hold, x)[0]
        Vdot = float(vdot[:13] @ x + vdot[13])
        sim.reset(q, 0.3 * v)
        sim.set_torque(terms.M @ x[:7] + terms.nle)
        sim.step(100)
        q1, v1 = sim.state()
        V1 = task_error(robot.terms(q1, v1), ref.integrate(x[7:], DT), params).V
        dV = V1 - task_error(terms, ref, params).V
        errors_g.append(abs(dV - DT * g))
        errors_vdot.append(abs(dV - DT * Vdot))
    errors_g, errors_vdot = np.array(errors_g), np.array(errors_vdot)
    assert np.median(errors_vdot) > 1e-9  # the hold's second-order term is there to be predicted
    if still:
        assert np.all(errors_g <= 0.05 * errors_vdot)
    else:  # g leaves out the second-order terms linear in x̃̇ (Λ̈ and the like: large near a singular posture)
        assert np.median(errors_g / errors_vdot) <= 0.4


def test_the_cut_is_a_tangent_of_the_convex_hold_row(robot: RobotModel) -> None:
    """The cut's linear model ℓ(x') = g(x) + ∇g(x)·(x' − x) (from the whitened row and bound) touches g at x to
    second order and lies below it everywhere, so no decision with g ≤ 0 is cut off."""
    rng = np.random.default_rng(12)
    for q, v in random_states(8, seed=6, spread=0.5):
        terms, ref, params, w, vdot, hold = _setup(robot, q, v, rng, still=False)
        x = np.concatenate([rng.normal(0.0, 3.0, 7), rng.normal(0.0, 3.0, 6)])
        g, row, bound = _g(terms, w, vdot, hold, x)
        scale = g / (row @ (w.L.T @ x) - bound)  # ‖L⁻¹∇g‖: ℓ(x) = g(x)

        def linear(x1: np.ndarray) -> float:
            return scale * (row @ (w.L.T @ x1) - bound)

        step = rng.normal(size=13)
        gaps = [(_g(terms, w, vdot, hold, x + s * step)[0] - linear(x + s * step)) / s**2 for s in (1e-2, 5e-3)]
        assert gaps[0] > 0 and gaps[1] == pytest.approx(gaps[0], rel=1e-3)  # quadratic: a tangent, no linear error
        for _ in range(50):
            x1 = x + rng.normal(0.0, 5.0, 13)
            assert _g(terms, w, vdot, hold, x1)[0] >= linear(x1) - 1e-9 * (1 + abs(linear(x1)))


def test_under_an_external_torque_the_share_takes_the_periods_created_energy_out(robot: RobotModel) -> None:
    """With an external joint torque τ_e on the plant (here a 20–40 N·m push, known exactly to the controller as
    τ̂), the arm's velocity over the period follows the plant's acceleration, the model's plus J M⁻¹ τ_e, and the
    energy the period creates, ΔV − ∫ x̃̇ᵀ J̄ᵀ τ_e dt (MuJoCo, 100 plant steps; the supply by the trapezoid), is dt·g
    with g = (x̃̇ + ½ dt (x̃̈ + â))ᵀ(Λ x̃̈ + f), which the model's hold row (â = 0) misses. `period_share` moves u_r so
    that g = 0: the period then creates (almost) nothing, and the sample's V̇ keeps its sign."""
    rng = np.random.default_rng(13)
    sim = Sim(robot.joint_names, SCENE_XML, timestep=DT / 100)

    def created(terms, ref, params, q, v, x, tau_e) -> float:
        sim.reset(q, v)
        sim.set_torque(terms.M @ x[:7] + terms.nle + tau_e)
        sim.step(100)
        q1, v1 = sim.state()
        after = robot.terms(q1, v1)
        ref1 = ref.integrate(x[7:], DT)
        e0, e1 = task_error(terms, ref, params), task_error(after, ref1, params)
        supply = 0.5 * DT * (tau_e @ terms.Jbar @ (terms.xi - ref.xi) + tau_e @ after.Jbar @ (after.xi - ref1.xi))
        return e1.V - e0.V - supply

    ratios_plant, ratios_share = [], []
    for q, v in random_states(10, seed=7, spread=0.5):
        terms, ref, params, _, vdot, hold = _setup(robot, q, 0.3 * v, rng, still=False)
        tau_e = terms.J[:3].T @ (rng.uniform(20.0, 40.0) * rng.normal(size=3) / np.sqrt(3.0))
        tau_hat = tau_e * (1.0 + RESIDUAL_FLOOR / np.linalg.norm(tau_e))  # beyond the floor: exactly τ_e
        x = np.concatenate([rng.normal(0.0, 3.0, 7), rng.normal(0.0, 300.0, 6)])  # a jump of u_r, as under a push
        g_model = hold_value(terms.packed, terms.layout.dtype, hold, vdot, DT, x)[0]
        xdd = terms.J @ x[:7] + terms.Jdot_v - x[7:]
        g_plant = g_model + 0.5 * DT * (terms.J @ terms.Minv @ tau_e) @ (terms.Lambda @ xdd + hold)
        dE = created(terms, ref, params, q, 0.3 * v, x, tau_e)
        ratios_plant.append(abs(dE - DT * g_plant) / abs(dE - DT * g_model))
        shared = x.copy()
        moved = period_share(terms.packed, terms.layout.dtype, ref.xi, hold, vdot, tau_hat, DT, False, shared)
        Vdot, Vdot_shared = (float(vdot[:13] @ y + vdot[13]) for y in (x, shared))
        if g_plant > 0:
            assert moved and np.all(shared[:7] == x[:7])  # q̈ (so τ) untouched: only the reference's input moves
            tol = 1e-9 * (1.0 + abs(Vdot))  # V̇ → (1 − s) V̇: never up, never through zero
            assert Vdot_shared <= max(Vdot, 0.0) + tol and abs(Vdot_shared) <= abs(Vdot) + tol
            ratios_share.append(abs(created(terms, ref, params, q, 0.3 * v, shared, tau_e)) / abs(dE))
        else:
            assert not moved
    assert np.median(ratios_plant) <= 0.3  # measured 0.11 (g leaves out terms linear in x̃̇, as above)
    assert len(ratios_share) >= 3 and max(ratios_share) <= 0.01  # measured ≤ 1e-4
