"""Task errors, the exact SE(3) storage function V, and V̇ as an affine function of (q̈, u_r).

    x̃̇ = ξ − ξ_r,  p̃ = p − p_r,  R̃ = R R_rᵀ,  e_R = vee(R̃ − R̃ᵀ),  e = [K_p p̃; k_R e_R]
    V  = ½ x̃̇ᵀ Λ x̃̇ + ½ p̃ᵀ K_p p̃ + k_R (3 − tr R̃)
    V̇  = x̃̇ᵀ (Λ Q J̄ x̃̇ + Λ (J q̈ + J̇ v − u_r) + e)          (uses Λ̇ = ΛQJ̄ + (ΛQJ̄)ᵀ, Ṁ = C + Cᵀ)

and the task-force residual r = J̄ᵀτ − f_des with τ = M q̈ + C v + g eliminated:

    r(q̈, u_r) = Λ (J q̈ + J̇ v − u_r) + Λ Q J̄ x̃̇ + e + K_D x̃̇,   so r = 0 ⇒ V̇ = −x̃̇ᵀ K_D x̃̇.

All of it is computed in one compiled kernel per tick (`task_error_kernel`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .jit import kernel
from .linalg import a_bt, dot, mat_mat, mat_vec
from .params import Params
from .reference import ReferenceState
from .robot import Terms


class VdotRow(NamedTuple):
    """V̇ = a_qdd · q̈ + a_ur · u_r + b, in W."""

    a_qdd: np.ndarray  # (nv,) x̃̇ᵀ Λ J
    a_ur: np.ndarray  # (6,) −x̃̇ᵀ Λ
    b: float  # x̃̇ᵀ (Λ J̇ v + Λ Q J̄ x̃̇ + e)

    def __call__(self, qdd: np.ndarray, u_r: np.ndarray) -> float:
        return self.a_qdd.dot(qdd) + self.a_ur.dot(u_r) + self.b


class Residual(NamedTuple):
    """r = A_qdd q̈ + A_ur u_r + r0, the task-force residual in N / N·m; A_ur = −Λ."""

    A_qdd: np.ndarray  # (6, nv) Λ J
    A_ur: np.ndarray  # (6, 6) −Λ
    r0: np.ndarray  # (6,) Λ J̇ v + Λ Q J̄ x̃̇ + e + K_D x̃̇


class TaskError(NamedTuple):
    """Errors of the tool relative to the reference, V, and the affine forms of V̇ and r."""

    xdot: np.ndarray  # (6,) x̃̇ = ξ − ξ_r
    e: np.ndarray  # (6,) [K_p p̃; k_R e_R], N and N·m
    V: float  # storage, J
    vdot: VdotRow
    residual: Residual


def task_error(terms: Terms, ref: ReferenceState, params: Params) -> TaskError:
    """x̃̇, e, V and the affine V̇ and r at this tick."""
    xdot, e, V, a_qdd, a_ur, b, A_qdd, r0 = task_error_kernel(
        terms.packed, terms.layout.dtype, ref.R, ref.p, ref.xi, params.kp_lin, params.k_R, params.kd_lin, params.kd_ang
    )
    return TaskError(xdot=xdot, e=e, V=V, vdot=VdotRow(a_qdd, a_ur, b),
                     residual=Residual(A_qdd, -terms.Lambda, r0))  # fmt: skip


@kernel
def task_error_kernel(packed, layout, ref_R, ref_p, ref_xi, kp, k_R, kd_lin, kd_ang):  # noqa: ANN001, ANN202
    """The fields of TaskError from the `Terms` buffer; compiled code (the proposed QP) calls it directly."""
    t = packed.view(layout)[0]
    Lambda = t.Lambda
    xdot = t.xi - ref_xi
    p_err = t.p - ref_p
    R_err = a_bt(t.R, ref_R)  # R R_rᵀ
    e = np.empty(6)
    e[:3] = kp * p_err
    e[3] = k_R * (R_err[2, 1] - R_err[1, 2])  # k_R vee(R̃ − R̃ᵀ)
    e[4] = k_R * (R_err[0, 2] - R_err[2, 0])
    e[5] = k_R * (R_err[1, 0] - R_err[0, 1])
    Lambda_xdot = mat_vec(Lambda, xdot)
    V = 0.5 * dot(xdot, Lambda_xdot) + 0.5 * kp * dot(p_err, p_err) + k_R * (3.0 - np.trace(R_err))
    drift = mat_vec(Lambda, t.Jdot_v + mat_vec(t.Q, mat_vec(t.Jbar, xdot)))  # Λ (J̇ v + Q J̄ x̃̇)
    kd_xdot = xdot.copy()
    kd_xdot[:3] *= kd_lin
    kd_xdot[3:] *= kd_ang
    return (xdot, e, V, mat_vec(t.J.T, Lambda_xdot), -Lambda_xdot, dot(xdot, drift + e), mat_mat(Lambda, t.J),
            drift + e + kd_xdot)  # fmt: skip


@kernel
def passivity_row(xdot, a_qdd, a_ur, b_vdot, min_speed):  # noqa: ANN001, ANN201
    """V̇ ≤ 0 as a row G x ≤ h over x = (q̈, u_r), divided by ‖x̃̇‖ (V̇ ≤ 0 is invariant to positive scaling, and
    its coefficients are proportional to x̃̇); no row below `min_speed`, where it reads 0 ≤ 0 up to round-off."""
    nv = a_qdd.shape[0]
    speed = np.sqrt(dot(xdot, xdot))
    if not speed > min_speed:
        return np.zeros((0, nv + 6)), np.zeros(0)
    G = np.empty((1, nv + 6))
    G[0, :nv] = a_qdd / speed
    G[0, nv:] = a_ur / speed
    h = np.empty(1)
    h[0] = -b_vdot / speed
    return G, h

