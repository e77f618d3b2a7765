"""The standard constrained QP (paper eq. 11): the reference input is fixed to u_nom.

    min_q̈  w₂ ‖r(q̈, u_nom)‖² + w_q ‖q̈ + K_q v‖²   s.t.  J_μ q̈ ≥ −J̇_μ v − α₁ h − α₂ ḣ

μ ≥ ε is enforced, but with u_r fixed the residual cannot be zero once the barrier binds, so V̇ > 0.
"""

from __future__ import annotations

import numpy as np

from .barrier import manipulability_row
from .base import Controller, Decision, decided, inverse_dynamics, unsolved
from .params import Params
from .passivity import task_error
from .proposed import ACTIVE_MULTIPLIER
from .qp import Constraint, Objective, QpSolver, least_squares
from .reference import ReferenceState
from .robot import Terms


class StandardQP(Controller):
    name = "standard_qp"

    def __init__(self, solver: QpSolver | None = None) -> None:
        self.solver = solver or QpSolver()

    def _control(self, terms: Terms, reference: ReferenceState, u_nom: np.ndarray, params: Params) -> Decision:
        err = task_error(terms, reference, params)
        barrier = manipulability_row(terms, params)
        res = err.residual
        task = least_squares(res.A_qdd, res.A_ur @ u_nom + res.r0, params.w2)
        joint = least_squares(np.eye(terms.J.shape[1]), params.K_q * terms.v, params.w_q)
        cbf = Constraint(G=-barrier.a[None, :], h=np.array([-barrier.b]))
        qp = self.solver.solve(Objective(task.P + joint.P, task.c + joint.c), [cbf])
        if not qp.solved:
            return unsolved(terms, qp)
        return decided(
            err, inverse_dynamics(terms, qp.x), qp.x, u_nom, qp, cbf_active=bool(qp.duals[0] > ACTIVE_MULTIPLIER)
        )
