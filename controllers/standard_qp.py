"""The standard constrained QP (paper eq. 11): the reference input is fixed to u_nom.

    min_q̈  w₂ ‖q̈ − q̈₉(u_nom)‖²_M   s.t.  the barrier rows (manipulability, joint ranges, joint speeds)

μ ≥ ε is enforced, but with u_r fixed the residual cannot be zero once the barrier binds, so V̇ > 0. With every
row slack it returns the unconstrained law (eq. 9) exactly. The construction is in `task_qp`.
"""

from __future__ import annotations

from .task_qp import TaskQP


class StandardQP(TaskQP):
    name = "standard_qp"
    reference_input = False
