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
from .qp import QpSolver
from .reference import Goal, ReferenceState, nominal_input, pose_error
from .robot import ModelError, NonFiniteState, RobotModel, Terms
from .standard_qp import StandardQP
from .unconstrained import Unconstrained


def make_controller(name: str, posture: np.ndarray) -> Controller:
    """The controller called `name`; `posture` is q₀ for the damped-LS null-space term."""
    check_controller(name)
    if name == "unconstrained":
        return Unconstrained()
    if name == "damped_ls":
        return DampedLeastSquares(posture)
    if name == "standard_qp":
        return StandardQP()
    return Proposed()


__all__ = [
    "CONTROLLER_NAMES", "Command", "Controller", "Goal", "ModelError", "NonFiniteState", "ParamError", "Params", "QpSolver",
    "ReferenceState", "RobotModel", "Terms", "check_controller", "make_controller", "nominal_input",
    "pose_error", "task_error",
]  # fmt: skip
