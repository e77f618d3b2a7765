"""Damped least-squares task-space control (the paper's eq. 12 baseline).

The unconstrained law's task acceleration, with the dynamically consistent inverse damped
(J̄_δ = M⁻¹ Jᵀ (J M⁻¹ Jᵀ + δI)⁻¹), resolved to joints by the kinematic damped pseudo-inverse
J_δ† = Jᵀ (J Jᵀ + δI)⁻¹ with a null-space posture term toward q₀:

    a_des = u_r − Q J̄_δ x̃̇ − J M⁻¹ Jᵀ (e + K_D x̃̇)
    q̈ = J_δ† (a_des − J̇ v) + (I − J_δ† J)(−k_post (q − q₀) − D_null v),   τ = M q̈ + C v + g.

Away from singularities (δ → 0) this is the unconstrained law; near one it stays finite but the task
residual is no longer zero, so V̇ > 0 happens and nothing keeps μ ≥ ε.
"""

from __future__ import annotations

import numpy as np

from .barrier import BarrierRow
from .base import Controller, Decision, inverse_dynamics
from .params import Params
from .passivity import TaskError, kd_vector
from .robot import Terms


class DampedLeastSquares(Controller):
    name = "damped_ls"

    def __init__(self, posture: np.ndarray) -> None:
        self.posture = np.array(posture, dtype=float)

    def _control(self, terms: Terms, err: TaskError, barrier: BarrierRow, u_nom: np.ndarray,
                 params: Params) -> Decision:  # fmt: skip
        J, delta, eye6 = terms.J, params.delta, np.eye(6)
        Jbar_delta = terms.solve_M(J.T) @ np.linalg.inv(terms.Lambda_inv + delta * eye6)
        a_des = u_nom - terms.Q @ (Jbar_delta @ err.xdot) - terms.Lambda_inv @ (err.e + kd_vector(params) * err.xdot)
        J_pinv = J.T @ np.linalg.inv(J @ J.T + delta * eye6)
        qdd0 = -params.k_posture * (terms.q - self.posture) - params.d_null * terms.v
        qdd = J_pinv @ (a_des - terms.Jdot_v) + qdd0 - J_pinv @ (J @ qdd0)
        return Decision(tau=inverse_dynamics(terms, qdd), qdd=qdd, u_r=u_nom, qp=None)
