"""passivity-cbf controllers: pure math (numpy, pinocchio, piqp), no simulator, UI or logging.

Public API: `RobotModel`/`Terms` (the model), `ReferenceState`/`Goal`/`nominal_input` (the reference
system), `Params` (validated parameters), `make_controller(name, posture)` and the `Command` it returns.
"""

from __future__ import annotations

import numpy as np

from .base import Command, Controller
from .damped_ls import DampedLeastSquares
from .params import CONTROLLER_NAMES, ParamError, Params, check_controller
from .passivity import task_error
from .proposed import Proposed
from .observer import MomentumObserver
from .qp import QpSolver
from .reference import Goal, ReferenceState, nominal_input, pose_error, reference_input
from .robot import ModelError, NonFiniteState, RobotModel, Terms
from .standard_qp import StandardQP
from .unconstrained import Unconstrained


def make_controller(name: str, posture: np.ndarray, *, joint_limits: tuple[np.ndarray, np.ndarray] | None = None,
                    recovery_posture: np.ndarray | None = None, control_period: float = 1e-3,
                    actuator_limits: np.ndarray | None = None, torque_rows: bool = False) -> Controller:  # fmt: skip
    """The controller called `name`. `posture` is q₀ for the damped-LS null-space term; the QP controllers take
    the joint ranges for their barriers (lower, upper, rad, ±inf where unlimited; None: no range rows), a
    well-conditioned posture to recover toward from a degenerate singularity (None: `posture`), the control
    period (s) their damping is sampled at (sampling.py), the motors' torque limits (N·m, None: unlimited) that
    cap the barriers' demands, and whether those limits are also QP rows (`torque_rows`)."""
    check_controller(name)
    if name == "unconstrained":
        return Unconstrained()
    if name == "damped_ls":
        return DampedLeastSquares(posture)
    n = len(posture)
    lower, upper = joint_limits if joint_limits is not None else (np.full(n, -np.inf), np.full(n, np.inf))
    recovery = posture if recovery_posture is None else recovery_posture
    return (StandardQP if name == "standard_qp" else Proposed)(lower, upper, recovery, control_period, actuator_limits,
                                                                torque_rows)  # fmt: skip


__all__ = [
    "CONTROLLER_NAMES", "Command", "Controller", "Goal", "ModelError", "MomentumObserver", "NonFiniteState", "ParamError", "Params", "QpSolver",
    "ReferenceState", "RobotModel", "Terms", "check_controller", "make_controller", "nominal_input",
    "pose_error", "reference_input", "task_error",
]  # fmt: skip
