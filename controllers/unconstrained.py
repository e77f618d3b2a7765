"""Unconstrained passivity-based task-space control (paper eq. 9).

    τ = Jᵀ (f_des − J̄ᵀ g) + g + (I − Jᵀ J̄ᵀ) τ₀,   τ₀ = −D_null v,
    f_des − J̄ᵀ g = Λ u_r + Λ Q (v − J̄ x̃̇) − e − K_D x̃̇,   u_r = u_nom.

It makes the residual r zero, so V̇ = −x̃̇ᵀ K_D x̃̇ ≤ 0 exactly; near a singularity Λ and τ blow up.
"""

from __future__ import annotations

import numpy as np

from .base import Controller, Decision
from .jit import kernel
from .linalg import dot, mat_vec
from .params import Params
from .passivity import task_error_kernel
from .reference import ReferenceState
from .robot import Terms


class Unconstrained(Controller):
    name = "unconstrained"

    def _control(self, terms: Terms, reference: ReferenceState, u_nom: np.ndarray, params: Params,
                 tau_ext: np.ndarray) -> Decision:  # fmt: skip
        """Closed form: the external-torque estimate is not used."""
        tau, qdd, V, Vdot, finite = _law(terms.packed, terms.layout.dtype, reference.R, reference.p, reference.xi, u_nom,
                                         params.kp_lin, params.k_R, params.kd_lin, params.kd_ang, params.d_null)  # fmt: skip
        return Decision(tau, qdd, u_nom, None, V, Vdot, finite)


@kernel
def _law(packed, layout, ref_R, ref_p, ref_xi, u_r, kp, k_R, kd_lin, kd_ang, d_null):  # noqa: ANN001, ANN202
    """τ of eq. 9 (the module docstring), the q̈ it gives under the model, V, V̇ and whether τ is finite."""
    t = packed.view(layout)[0]
    xdot, e, V, a_qdd, a_ur, b, _, _ = task_error_kernel(packed, layout, ref_R, ref_p, ref_xi, kp, k_R, kd_lin, kd_ang)
    f = mat_vec(t.Lambda, u_r + mat_vec(t.Q, t.v - mat_vec(t.Jbar, xdot))) - e
    f[:3] -= kd_lin * xdot[:3]
    f[3:] -= kd_ang * xdot[3:]
    tau0 = -d_null * t.v
    tau = mat_vec(t.J.T, f - mat_vec(t.Jbar.T, tau0)) + t.g + tau0
    qdd = mat_vec(t.Minv, tau - t.nle)
    return tau, qdd, V, dot(a_qdd, qdd) + dot(a_ur, u_r) + b, np.isfinite(dot(tau, tau))
