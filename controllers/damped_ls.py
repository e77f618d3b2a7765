"""Damped least-squares task-space control (the paper's eq. 12 baseline, as in the authors' code).

The unconstrained law with the dynamically consistent inverse J̄ replaced by the kinematic damped
pseudo-inverse J_δ† = Jᵀ (J Jᵀ + δI)⁻¹ wherever it multiplies the error or gravity, and a null-space
posture torque toward q₀:

    f_des = Λ u_r + Λ Q (v − J_δ† x̃̇) + J_δ†ᵀ g − e − K_D x̃̇
    τ = Jᵀ f_des + (I − Jᵀ J_δ†ᵀ) τ₀,   τ₀ = −D_null v − k_post (q − q₀).

Λ is still the exact task inertia, so τ grows near singularities; the residual is no longer zero, so
V̇ > 0 happens, and nothing keeps μ ≥ ε.
"""

from __future__ import annotations

import numpy as np

from .base import Controller, Decision, decided, forward_dynamics
from .params import Params
from .passivity import kd_vector, task_error
from .reference import ReferenceState
from .robot import Terms


class DampedLeastSquares(Controller):
    name = "damped_ls"

    def __init__(self, posture: np.ndarray) -> None:
        self.posture = np.array(posture, dtype=float)

    def _control(self, terms: Terms, reference: ReferenceState, u_nom: np.ndarray, params: Params,
                 tau_ext: np.ndarray) -> Decision:  # fmt: skip
        """Closed form: the external-torque estimate is not used."""
        err = task_error(terms, reference, params)
        J, L = terms.J, terms.Lambda
        J_pinv = J.T @ np.linalg.inv(J @ J.T + params.delta * np.eye(6))
        f_des = (L @ u_nom + L @ (terms.Q @ (terms.v - J_pinv @ err.xdot)) + J_pinv.T @ terms.g - err.e
                 - kd_vector(params) * err.xdot)  # fmt: skip
        tau0 = -params.d_null * terms.v - params.k_posture * (terms.q - self.posture)
        tau = J.T @ f_des + tau0 - J.T @ (J_pinv.T @ tau0)
        return decided(err, tau, forward_dynamics(terms, tau), u_nom)
