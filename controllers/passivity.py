"""Task errors, the exact SE(3) storage function V, and V̇ as an affine function of (q̈, u_r).

    x̃̇ = ξ − ξ_r,  p̃ = p − p_r,  R̃ = R R_rᵀ,  e_R = vee(R̃ − R̃ᵀ),  e = [K_p p̃; k_R e_R]
    V  = ½ x̃̇ᵀ Λ x̃̇ + ½ p̃ᵀ K_p p̃ + k_R (3 − tr R̃)
    V̇  = x̃̇ᵀ (Λ Q J̄ x̃̇ + Λ (J q̈ + J̇ v − u_r) + e)          (uses Λ̇ = ΛQJ̄ + (ΛQJ̄)ᵀ, Ṁ = C + Cᵀ)

and the task-force residual r = J̄ᵀτ − f_des with τ = M q̈ + C v + g eliminated:

    r(q̈, u_r) = Λ (J q̈ + J̇ v − u_r) + Λ Q J̄ x̃̇ + e + K_D x̃̇,   so r = 0 ⇒ V̇ = −x̃̇ᵀ K_D x̃̇.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import Params
from .reference import ReferenceState
from .robot import Terms


@dataclass(frozen=True, slots=True)
class TaskError:
    """Errors of the tool relative to the reference, and the affine pieces V̇ and r are built from."""

    xdot: np.ndarray  # (6,) x̃̇ = ξ − ξ_r
    p: np.ndarray  # (3,) p̃, m
    R: np.ndarray  # (3, 3) R̃ = R R_rᵀ
    e: np.ndarray  # (6,) [K_p p̃; k_R e_R], N and N·m
    V: float  # storage, J
    Lambda_xdot: np.ndarray  # (6,) Λ x̃̇
    drift: np.ndarray  # (6,) Λ (J̇ v + Q J̄ x̃̇): the part of Λ x̃̈ + ΛQJ̄x̃̇ that does not depend on q̈, u_r


def vee_skew(A: np.ndarray) -> np.ndarray:
    """vee(A − Aᵀ) for a 3×3 matrix."""
    return np.array([A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]])


def task_error(terms: Terms, ref: ReferenceState, params: Params) -> TaskError:
    """x̃̇, p̃, R̃, e and V at this tick."""
    xdot = terms.xi - ref.xi
    p_err = terms.p - ref.p
    R_err = terms.R @ ref.R.T
    e = np.concatenate([params.kp_lin * p_err, params.k_R * vee_skew(R_err)])
    Lambda_xdot = terms.Lambda @ xdot
    V = 0.5 * xdot @ Lambda_xdot + 0.5 * params.kp_lin * p_err @ p_err + params.k_R * (3.0 - np.trace(R_err))
    drift = terms.Lambda @ (terms.Jdot_v + terms.Q @ (terms.Jbar @ xdot))
    return TaskError(xdot=xdot, p=p_err, R=R_err, e=e, V=float(V), Lambda_xdot=Lambda_xdot, drift=drift)


def storage(terms: Terms, ref: ReferenceState, params: Params) -> float:
    """V at this tick."""
    return task_error(terms, ref, params).V


def kd_vector(params: Params) -> np.ndarray:
    """Diagonal of K_D, (6,)."""
    return np.array([params.kd_lin] * 3 + [params.kd_ang] * 3)


@dataclass(frozen=True, slots=True)
class VdotRow:
    """V̇ = a_qdd · q̈ + a_ur · u_r + b."""

    a_qdd: np.ndarray  # (nv,) x̃̇ᵀ Λ J
    a_ur: np.ndarray  # (6,) −x̃̇ᵀ Λ
    b: float  # x̃̇ᵀ (Λ J̇ v + Λ Q J̄ x̃̇ + e)

    def __call__(self, qdd: np.ndarray, u_r: np.ndarray) -> float:
        return float(self.a_qdd @ qdd + self.a_ur @ u_r + self.b)


def vdot_row(terms: Terms, err: TaskError) -> VdotRow:
    """V̇ as an affine function of (q̈, u_r)."""
    return VdotRow(
        a_qdd=err.Lambda_xdot @ terms.J,
        a_ur=-err.Lambda_xdot,
        b=float(err.xdot @ (err.drift + err.e)),
    )


@dataclass(frozen=True, slots=True)
class Residual:
    """r = A_qdd q̈ + A_ur u_r + r0, the task-force residual in N / N·m."""

    A_qdd: np.ndarray  # (6, nv) Λ J
    A_ur: np.ndarray  # (6, 6) −Λ
    r0: np.ndarray  # (6,) Λ J̇ v + Λ Q J̄ x̃̇ + e + K_D x̃̇


def residual(terms: Terms, err: TaskError, params: Params) -> Residual:
    """The task-force residual as an affine function of (q̈, u_r)."""
    return Residual(
        A_qdd=terms.Lambda @ terms.J,
        A_ur=-terms.Lambda,
        r0=err.drift + err.e + kd_vector(params) * err.xdot,
    )
