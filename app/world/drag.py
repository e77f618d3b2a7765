"""The mouse spring: MuJoCo's perturbation model, applied to the plant by the control thread.

A grab holds a point of one body (fixed in the body's frame) and a target in the world. Each plant step
the spring pulls the point toward the target as MuJoCo's own viewer does (`mjv_applyPerturbForce`):

    F = −k m (p_grab − p_target) − √k m v_grab

with k = `model.vis.map.stiffness` (1/s²) and m = 1 / `body_invweight0[body, 0]` (the body's effective
translational mass at the reference posture, kg), so the spring feels alike on heavy and light links;
v_grab is the grab point's exact velocity, J_p(q) v. With `rotational` (shift held) a rotational spring
also holds the body at the orientation it had when grabbed:

    τ = −k_r I (log(R R_grabᵀ)) − √k_r I ω,   k_r = `vis.map.stiffnessrot`, I = 1 / `body_invweight0[body, 1]`.

The force is capped at the spring's `max_force` (at most `MAX_FORCE_N` from the page; the torque at
`MAX_TORQUE_NM`) and applied at the grab point with
`mujoco.mj_applyFT` into `qfrc_applied`. No viser here: the page side is in `app/web/interaction_ui.py`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

MAX_FORCE_N = 150.0
MAX_TORQUE_NM = 15.0


@dataclass(frozen=True, slots=True)
class Spring:
    """One grab. `grab_id` tells successive target updates of one grab from a new grab."""

    grab_id: int
    body: int  # MuJoCo body id
    local_point: np.ndarray  # (3,) grab point in the body's frame, m
    target: np.ndarray  # (3,) cursor in the world, m
    rotational: bool = False  # also hold the body's orientation (shift)
    max_force: float = MAX_FORCE_N  # cap on the spring's force, N


class SpringWrench(NamedTuple):
    """What the spring applied on one plant step (world frame)."""

    point: np.ndarray  # grab point, m
    target: np.ndarray  # cursor, m
    force: np.ndarray  # N, after the cap
    torque: np.ndarray  # N·m (rotational spring only), after the cap
    uncapped_force_N: float  # |F| before the cap


class ActiveDrag:
    """A spring acting on the plant: keeps the body's orientation at the grab for the rotational spring."""

    def __init__(self, model: mujoco.MjModel, spring: Spring) -> None:
        self.spring = spring
        self.R_grab: np.ndarray | None = None  # set on the first step, from the plant's own pose
        inv_trn, inv_rot = model.body_invweight0[spring.body]
        self.mass = 1.0 / max(float(inv_trn), 1e-10)
        self.inertia = 1.0 / max(float(inv_rot), 1e-10)
        self.k = float(model.vis.map.stiffness)
        self.k_rot = float(model.vis.map.stiffnessrot)
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    def retarget(self, spring: Spring) -> None:
        """A new cursor position (or shift pressed/released) for the same grab."""
        self.spring = spring

    def wrench(self, model: mujoco.MjModel, data: mujoco.MjData) -> SpringWrench:
        """The spring's wrench at `data`'s current state; its kinematics must be up to date (after
        `mj_step1` or `mj_forward`)."""
        s, body = self.spring, self.spring.body
        R = data.xmat[body].reshape(3, 3)
        point = data.xpos[body] + R @ s.local_point
        mujoco.mj_jac(model, data, self._jacp, self._jacr, point, body)
        velocity, omega = self._jacp @ data.qvel, self._jacr @ data.qvel
        force = -self.k * self.mass * (point - s.target) - math.sqrt(self.k) * self.mass * velocity
        uncapped = float(np.linalg.norm(force))
        if uncapped > s.max_force:
            force *= s.max_force / uncapped
        torque = np.zeros(3)
        if self.R_grab is None:
            self.R_grab = R.copy()
        if s.rotational:
            torque = -self.k_rot * self.inertia * _log3(R @ self.R_grab.T) - math.sqrt(self.k_rot) * self.inertia * omega
            size = float(np.linalg.norm(torque))
            if size > MAX_TORQUE_NM:
                torque *= MAX_TORQUE_NM / size
        return SpringWrench(point, s.target.copy(), force, torque, uncapped)

    def apply(self, model: mujoco.MjModel, data: mujoco.MjData) -> SpringWrench:
        """Write the spring's generalised force into `data.qfrc_applied` (replacing what was there)."""
        w = self.wrench(model, data)
        data.qfrc_applied[:] = 0.0
        mujoco.mj_applyFT(model, data, w.force, w.torque, w.point, self.spring.body, data.qfrc_applied)
        return w


def _log3(R: np.ndarray) -> np.ndarray:
    """Rotation vector of R (so3 log), via MuJoCo's quaternion conversions."""
    quat, vel = np.empty(4), np.empty(3)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(R).reshape(9))
    mujoco.mju_quat2Vel(vel, quat, 1.0)
    return vel
