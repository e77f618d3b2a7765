"""The reference system: a double integrator on SE(3), and its PD controller toward the goal.

State X_r = (R_r, p_r) with world-aligned twist ξ_r = (v_r, ω_r); input u_r = ξ̇_r (m/s², rad/s²).

A speed limit on the reference's own drive. The arm follows the reference (V bounds only their difference), so
the speed the PD gives the reference is the arm's: with the reference sliders at their ends (K_P^ref = 20,
K_D^ref = 0.5, a damping ratio of 0.06) it swung the reference at ~4 m/s and ~14 rad/s and the joints past
50 rad/s. The nominal input is therefore projected (`reference_input`, closed form: the two conditions act on
separate parts of u) onto first-order CBFs that keep the linear and angular speeds below s_v and s_ω,
h = ½ (s² − |v|²), ḣ = −v·u ≥ −γ h, i.e.

    v_r · u_lin ≤ γ ½ (s_v² − |v_r|²),    ω_r · u_ang ≤ γ ½ (s_ω² − |ω_r|²),

for every controller alike: the standard QP's reference runs on this u_nom, and the proposed QP, whose u_r
departs from it as V̇ ≤ 0 and its cost ask, keeps the same two conditions as rows (task_qp.py). With the
defaults the limits do not bind toward any goal within 1 m (the PD's peak speed there is ~0.7 m/s).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from .jit import kernel
from .linalg import a_bt, dot, mat_mat
from .params import Params
from .so3 import exp3, log3


MAX_GOAL_M = 100.0  # a goal farther from the base than this is a mistake, not an experiment


class ReferenceState(NamedTuple):
    """Pose and twist of the reference. Shapes: R (3, 3), p (3,), xi (6,) = [v_r; ω_r]."""

    R: np.ndarray
    p: np.ndarray
    xi: np.ndarray

    @classmethod
    def at_rest(cls, R: np.ndarray, p: np.ndarray) -> ReferenceState:
        """At (R, p) with zero twist; R is copied in C order (pinocchio's poses are column-major), the layout the
        kernels were compiled for: another layout is another specialisation, a 40 s compile at the first tick."""
        return cls(R=np.array(R, dtype=float, order="C"), p=np.array(p, dtype=float), xi=np.zeros(6))

    def integrate(self, u_r: np.ndarray, dt: float) -> ReferenceState:
        """One period of u_r held constant (the controller's zero-order hold): ξ += u dt, and the pose moves with
        the period's mean twist ξ̄ = ξ + ½ u dt, p += v̄ dt (exact for the double integrator), R ← Exp(ω̄ dt) R
        (exact to second order). The arm moves with its own mean velocity over the period; a semi-implicit step
        (p += v_next dt) put the reference ½ u dt² ahead of that every period: with the arm and the reference moving
        together at ~1 m/s that is power of the damping's size (docs/guarantees.md, the undisturbed ledger)."""
        return ReferenceState(*integrate_kernel(self.R, self.p, self.xi, np.asarray(u_r, dtype=float), dt))


@dataclass(frozen=True, slots=True)
class Goal:
    """Goal pose of the reference: orientation R (3, 3) and position p (3,), world frame, m."""

    R: np.ndarray
    p: np.ndarray

    def __post_init__(self) -> None:
        """ValueError for a non-finite or absurd goal: R must be a rotation, p finite and within MAX_GOAL_M. Keeps
        copies, R in C order (as `ReferenceState.at_rest`)."""
        R, p = np.array(self.R, dtype=float, order="C"), np.array(self.p, dtype=float)
        if R.shape != (3, 3) or p.shape != (3,):
            raise ValueError(f"goal needs R of shape (3, 3) and p of shape (3,), got {R.shape} and {p.shape}")
        if not (np.isfinite(R).all() and np.isfinite(p).all()):
            raise ValueError("goal must be finite")
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
            raise ValueError("goal orientation must be a rotation matrix")
        if np.linalg.norm(p) > MAX_GOAL_M:
            raise ValueError(f"goal position must be within {MAX_GOAL_M:g} m of the base, got {np.linalg.norm(p):.4g} m")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "p", p)

    @classmethod
    def from_rpy(cls, rpy: np.ndarray, p: np.ndarray) -> Goal:
        return cls(R=pin.rpy.rpyToMatrix(np.asarray(rpy, dtype=float)), p=np.array(p, dtype=float))


def pose_error(R: np.ndarray, p: np.ndarray, goal: Goal) -> np.ndarray:
    """X ⊖ X_goal = (p − p_goal, log(R R_goalᵀ)), world-aligned, (6,)."""
    return _pose_error(R, p, goal.R, goal.p)


def nominal_input(ref: ReferenceState, goal: Goal, kp: float, kd: float) -> np.ndarray:
    """u_nom = −K_P^ref (X_r ⊖ X_goal) − K_D^ref ξ_r."""
    return _nominal_input(ref.R, ref.p, ref.xi, goal.R, goal.p, kp, kd)


def reference_input(ref: ReferenceState, goal: Goal, params: Params) -> np.ndarray:
    """The reference's nominal input as the loop uses it: the PD toward the goal within the speed limits."""
    return reference_input_kernel(ref.R, ref.p, ref.xi, goal.R, goal.p, params.kp_ref, params.kd_ref, params.ref_max_speed,
                            params.ref_max_rate, params.ref_speed_gain)  # fmt: skip


@kernel
def reference_input_kernel(R, p, xi, goal_R, goal_p, kp, kd, max_speed, max_rate, gain):  # noqa: ANN001, ANN202
    """`reference_input` in one call (it runs every tick)."""
    return _limited_input(xi, _nominal_input(R, p, xi, goal_R, goal_p, kp, kd), max_speed, max_rate, gain)


@kernel
def _limited_input(xi, u, max_speed, max_rate, gain):  # noqa: ANN001, ANN202
    out = u.copy()
    for start, limit in ((0, max_speed), (3, max_rate)):
        w = xi[start : start + 3]
        excess = dot(w, u[start : start + 3]) - 0.5 * gain * (limit * limit - dot(w, w))
        norm2 = dot(w, w)
        if excess > 0.0 and norm2 > 0.0:
            out[start : start + 3] -= (excess / norm2) * w
    return out


@kernel
def integrate_kernel(R, p, xi, u_r, dt):  # noqa: ANN001, ANN202
    xi_next = xi + u_r * dt
    mean = 0.5 * (xi + xi_next)
    return mat_mat(exp3(mean[3:] * dt), R), p + mean[:3] * dt, xi_next


@kernel
def _pose_error(R, p, goal_R, goal_p):  # noqa: ANN001, ANN202
    err = np.empty(6)
    err[:3] = p - goal_p
    err[3:] = log3(a_bt(R, goal_R))
    return err


@kernel
def _nominal_input(R, p, xi, goal_R, goal_p, kp, kd):  # noqa: ANN001, ANN202
    return -kp * _pose_error(R, p, goal_R, goal_p) - kd * xi
