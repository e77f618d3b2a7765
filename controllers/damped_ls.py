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

from .base import Controller, Decision
from .jit import kernel
from .linalg import a_bt, dot, mat_vec, spd_inverse
from .params import Params
from .passivity import task_error_kernel
from .reference import ReferenceState
from .robot import Terms


class DampedLeastSquares(Controller):
    name = "damped_ls"

    def __init__(self, posture: np.ndarray) -> None:
        self.posture = np.array(posture, dtype=float)

    def _control(self, terms: Terms, reference: ReferenceState, u_nom: np.ndarray, params: Params,
                 tau_ext: np.ndarray) -> Decision:  # fmt: skip
        """Closed form: the external-torque estimate is not used."""
        tau, qdd, V, Vdot, finite = _law(terms.packed, terms.layout.dtype, reference.R, reference.p, reference.xi, u_nom,
                                         params.kp_lin, params.k_R, params.kd_lin, params.kd_ang, params.d_null,
                                         params.delta, params.k_posture, self.posture)  # fmt: skip
        return Decision(tau, qdd, u_nom, None, V, Vdot, finite)


@kernel
def _law(packed, layout, ref_R, ref_p, ref_xi, u_r, kp, k_R, kd_lin, kd_ang, d_null, delta, k_posture, posture):  # noqa: ANN001, ANN202
    """τ of eq. 12 (the module docstring), the q̈ it gives under the model, V, V̇ and whether τ is finite."""
    t = packed.view(layout)[0]
    xdot, e, V, a_qdd, a_ur, b, _, _ = task_error_kernel(packed, layout, ref_R, ref_p, ref_xi, kp, k_R, kd_lin, kd_ang)
    JJt = a_bt(t.J, t.J)
    for i in range(6):
        JJt[i, i] += delta
    J_pinv = a_bt(t.J.T.copy(), spd_inverse(JJt)[0])  # Jᵀ (J Jᵀ + δI)⁻¹, (nv, 6)
    f = mat_vec(t.Lambda, u_r + mat_vec(t.Q, t.v - mat_vec(J_pinv, xdot))) + mat_vec(J_pinv.T, t.g) - e
    f[:3] -= kd_lin * xdot[:3]
    f[3:] -= kd_ang * xdot[3:]
    tau0 = -d_null * t.v - k_posture * (t.q - posture)
    tau = mat_vec(t.J.T, f - mat_vec(J_pinv.T, tau0)) + tau0
    qdd = mat_vec(t.Minv, tau - t.nle)
    return tau, qdd, V, dot(a_qdd, qdd) + dot(a_ur, u_r) + b, np.isfinite(dot(tau, tau))
