"""Validated controller parameters: one frozen dataclass, defaults from the paper's code (DESIGN §4–5).

The CLI flags and the UI sliders are validated by the same `Params.__post_init__`, so an invalid value
raises `ParamError` naming the field, wherever it comes from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

CONTROLLER_NAMES = ("unconstrained", "damped_ls", "standard_qp", "proposed")


class ParamError(ValueError):
    """A parameter is out of its domain; `field` names it."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field


@dataclass(frozen=True, slots=True)
class Params:
    """Gains, barrier and QP weights. Units: task stiffness N/m (linear), N·m (k_R), damping N·s/m."""

    epsilon: float = 0.03  # manipulability bound μ ≥ ε (unitless)
    w1: float = 1.0  # weight of ‖u_r − u_nom‖² (proposed)
    w2: float = 10.0  # weight of the task-force residual ‖r‖²
    task_floor: float = 0.03  # σ: Δu_r also costs σ w2 ‖Δu_r‖²_Λ̃ (proposed; 0: the paper's; task_qp, the task floor)
    metric_armature: float = 0.0  # added to M's diagonal in the QP's metric, kg·m²; 0: Gauss's, M (task_qp)
    kp_lin: float = 50.0  # K_p = kp_lin I₃, N/m
    k_R: float = 0.5  # rotational storage gain, N·m (small-angle stiffness 2 k_R)
    kd_lin: float = 20.0  # K_D linear, N·s/m
    kd_ang: float = 0.5  # K_D angular, N·m·s/rad
    kp_ref: float = 2.0  # reference PD stiffness K_P^ref, 1/s²
    kd_ref: float = 2.0  # reference PD damping K_D^ref, 1/s
    alpha1: float = 100.0  # ECBF gain on h, 1/s²
    alpha2: float = 20.0  # ECBF gain on ḣ, 1/s
    delta: float = 1e-3  # damping of the damped least-squares inverse
    d_null: float = 1.0  # null-space joint damping, N·m·s/rad
    k_posture: float = 5.0  # damped_ls null-space posture stiffness toward q₀, N·m/rad (paper's code)
    d_fallback: float = 20.0  # fallback joint damping rate: q̈ = −d v, 1/s (needs d·dt < 2)
    barrier_torque_share: float = 0.9  # a barrier may demand what this share of the motors' torque range delivers (barrier.py)
    joint_margin: float = 0.05  # joint-range barriers sit this far inside the MJCF ranges, rad
    observer_gain: float = 400.0  # K_O of the external-torque observer, 1/s (observer.py; 0: off)
    payload_window: float = 2.0  # forgetting time of the payload estimate, s (payload.py; 0: off, the model as the MJCF)
    max_joint_speed: float = 10.0  # every joint's speed limit |v_i| ≤ this, rad/s (barrier.py)
    joint_speed_gain: float = 20.0  # its first-order CBF gain γ, 1/s
    ref_max_speed: float = 1.5  # the reference's linear speed limit, m/s (reference.py)
    ref_max_rate: float = 3.0  # its angular speed limit, rad/s
    ref_speed_gain: float = 10.0  # the speed limits' CBF gain γ, 1/s
    recovery_kp: float = 25.0  # posture law out of a degenerate singularity, 1/s² (task_qp.recovery_step)
    recovery_kd: float = 10.0  # its damping, 1/s
    vdot_row_min_speed: float = 1e-9  # below this ‖x̃̇‖ the V̇ ≤ 0 row is dropped (it is 0 ≤ 0)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParamError(f.name, f"must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ParamError(f.name, f"must be finite, got {value!r}")
            if f.name in _POSITIVE and value <= 0:
                raise ParamError(f.name, f"must be positive, got {value!r}")
            if value < 0:
                raise ParamError(f.name, f"must be non-negative, got {value!r}")
        if self.barrier_torque_share > 1.0:
            raise ParamError("barrier_torque_share", f"must be at most 1, got {self.barrier_torque_share!r}")

    def with_(self, **changes: float) -> Params:
        """A validated copy with some fields changed."""
        return replace(self, **changes)


_POSITIVE = frozenset({"epsilon", "w1", "w2", "kp_lin", "k_R", "kd_lin", "kd_ang", "delta",
                       "barrier_torque_share", "max_joint_speed", "joint_speed_gain", "ref_max_speed", "ref_max_rate",
                       "ref_speed_gain"})


def check_controller(name: str) -> str:
    """`name` if it is a known controller, else ParamError."""
    if name not in CONTROLLER_NAMES:
        raise ParamError("controller", f"unknown controller {name!r}; choose one of {', '.join(CONTROLLER_NAMES)}")
    return name
