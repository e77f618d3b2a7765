"""Unconstrained passivity-based task-space control (paper eq. 9).

    τ = Jᵀ (f_des − J̄ᵀ g) + g + (I − Jᵀ J̄ᵀ) τ₀,   τ₀ = −D_null v,
    f_des − J̄ᵀ g = Λ u_r + Λ Q (v − J̄ x̃̇) − e − K_D x̃̇,   u_r = u_nom.

It makes the residual r zero, so V̇ = −x̃̇ᵀ K_D x̃̇ ≤ 0 exactly; near a singularity Λ and τ blow up.
"""

from __future__ import annotations

import numpy as np

from .base import Controller, Decision, decided, forward_dynamics
from .params import Params
from .passivity import kd_vector, task_error
from .reference import ReferenceState
from .robot import Terms


class Unconstrained(Controller):
    name = "unconstrained"

    def _control(self, terms: Terms, reference: ReferenceState, u_nom: np.ndarray, params: Params,
                 tau_ext: np.ndarray) -> Decision:  # fmt: skip
        """Closed form: the external-torque estimate is not used."""
        err = task_error(terms, reference, params)
        L, Jbar = terms.Lambda, terms.Jbar
        f = L @ u_nom + L @ (terms.Q @ (terms.v - Jbar @ err.xdot)) - err.e - kd_vector(params) * err.xdot
        tau0 = -params.d_null * terms.v
        tau = terms.J.T @ f + terms.g + tau0 - terms.J.T @ (Jbar.T @ tau0)
        return decided(err, tau, forward_dynamics(terms, tau), u_nom)
