"""The reference system: a double integrator on SE(3), and its PD controller toward the goal.

State X_r = (R_r, p_r) with world-aligned twist ξ_r = (v_r, ω_r); input u_r = ξ̇_r (m/s², rad/s²).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin


class ReferenceState(NamedTuple):
    """Pose and twist of the reference. Shapes: R (3, 3), p (3,), xi (6,) = [v_r; ω_r]."""

    R: np.ndarray
    p: np.ndarray
    xi: np.ndarray

    @classmethod
    def at_rest(cls, R: np.ndarray, p: np.ndarray) -> ReferenceState:
        return cls(R=np.array(R, dtype=float), p=np.array(p, dtype=float), xi=np.zeros(6))

    def integrate(self, u_r: np.ndarray, dt: float) -> ReferenceState:
        """One semi-implicit Euler step: ξ += u dt, p += v dt, R ← Exp(ω dt) R."""
        xi = self.xi + np.asarray(u_r) * dt
        R = pin.exp3(xi[3:] * dt) @ self.R
        return ReferenceState(R=R, p=self.p + xi[:3] * dt, xi=xi)


@dataclass(frozen=True, slots=True)
class Goal:
    """Goal pose of the reference: orientation R (3, 3) and position p (3,), world frame, m."""

    R: np.ndarray
    p: np.ndarray

    @classmethod
    def from_rpy(cls, rpy: np.ndarray, p: np.ndarray) -> Goal:
        return cls(R=pin.rpy.rpyToMatrix(np.asarray(rpy, dtype=float)), p=np.array(p, dtype=float))


def pose_error(R: np.ndarray, p: np.ndarray, goal: Goal) -> np.ndarray:
    """X ⊖ X_goal = (p − p_goal, log(R R_goalᵀ)), world-aligned, (6,)."""
    return np.concatenate([p - goal.p, pin.log3(R @ goal.R.T)])


def nominal_input(ref: ReferenceState, goal: Goal, kp: float, kd: float) -> np.ndarray:
    """u_nom = −K_P^ref (X_r ⊖ X_goal) − K_D^ref ξ_r."""
    return -kp * pose_error(ref.R, ref.p, goal) - kd * ref.xi
