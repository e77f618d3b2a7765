"""The proposed QP (paper eq. 13): the reference input u_r is a decision variable.

    min_{q̈, u_r}  w₁ ‖u_r − u_nom‖² + w₂ ‖r(q̈, u_r)‖² + w_q ‖q̈ + K_q v‖²
    s.t.          V̇(q̈, u_r) ≤ 0                                (passivity)
                  J_μ q̈ ≥ −J̇_μ v − α₁ h − α₂ ḣ                 (manipulability ECBF)

Always feasible (paper Prop. 2): u_r alone can make V̇ ≤ 0 while q̈ satisfies the barrier. The V̇ row is
proportional to x̃̇, so it is divided by ‖x̃̇‖ (V̇ ≤ 0 is invariant to positive scaling) and dropped below
a tiny ‖x̃̇‖, where it reads 0 ≤ 0 and would only feed round-off to the solver (DESIGN §6).
"""

from __future__ import annotations

import numpy as np

from .barrier import BarrierRow
from .base import Controller, Decision, inverse_dynamics
from .params import Params
from .passivity import TaskError, VdotRow, residual
from .qp import Constraint, Objective, QpSolver, least_squares
from .robot import Terms


class Proposed(Controller):
    name = "proposed"

    def __init__(self, solver: QpSolver | None = None) -> None:
        self.solver = solver or QpSolver()

    def _control(
        self, terms: Terms, err: TaskError, vrow: VdotRow, barrier: BarrierRow, u_nom: np.ndarray, params: Params
    ) -> Decision:
        nv = terms.J.shape[1]
        res = residual(terms, err, params)
        task = least_squares(np.hstack([res.A_qdd, res.A_ur]), res.r0, params.w2)
        P = task.P.copy()
        c = task.c.copy()
        P[:nv, :nv] += 2.0 * params.w_q * np.eye(nv)
        c[:nv] += 2.0 * params.w_q * params.K_q * terms.v
        P[nv:, nv:] += 2.0 * params.w1 * np.eye(6)
        c[nv:] -= 2.0 * params.w1 * u_nom
        rows = [Constraint(G=np.concatenate([-barrier.a, np.zeros(6)])[None, :], h=np.array([-barrier.b]))]
        speed = float(np.linalg.norm(err.xdot))
        with_vdot = speed > params.vdot_row_min_speed
        if with_vdot:
            G = np.concatenate([vrow.a_qdd, vrow.a_ur]) / speed
            rows.append(Constraint(G=G[None, :], h=np.array([-vrow.b / speed])))
        qp = self.solver.solve(Objective(P, c), rows)
        if not qp.solved:
            return Decision(tau=terms.g, qdd=np.zeros(nv), u_r=np.array(u_nom, dtype=float), qp=qp)
        qdd, u_r = qp.x[:nv], qp.x[nv:]
        return Decision(
            tau=inverse_dynamics(terms, qdd),
            qdd=qdd,
            u_r=u_r,
            qp=qp,
            cbf_active=bool(qp.duals[0] > _ACTIVE),
            passivity_active=bool(with_vdot and qp.duals[1] > _ACTIVE),
        )


_ACTIVE = 1e-8  # a multiplier above this marks a binding row
