"""The proposed QP (paper eq. 13): the reference input u_r is a decision variable.

    min_{q̈, u_r}  w₁ ‖u_r − u_nom‖² + w₂ ‖q̈ − q̈₉(u_r)‖²_M                (q̈₉: eq. 9's acceleration)
    s.t.          J_μ q̈_p ≥ −J̇_μ v − α₁ h − α₂ ḣ                      (manipulability ECBF)
                  joint-range ECBFs, joint-speed CBFs (on q̈_p = q̈ + M⁻¹τ̂)
                  V̇(q̈, u_r) ≤ 0                                      (passivity)

Always feasible (paper Prop. 2): u_r alone can make V̇ ≤ 0 while q̈ satisfies the barriers. With every row
slack it returns the unconstrained law (eq. 9) exactly. The construction and the relaxations are in `task_qp`.
"""

from __future__ import annotations

from .task_qp import TaskQP


class Proposed(TaskQP):
    name = "proposed"
    reference_input = True
