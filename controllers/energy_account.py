"""The proposed controller's own passivity ledger, and the draw of the reference that gives back what the periods
created.

V̇ ≤ 0 holds at every sample, and the hold row keeps V's change over a period ≤ 0 to second order, but the torque
is held while Λ, J̄, J̇ v and C v change under it, and what that leaves creates energy of O(dt²) a period, positive
along fast paths and at the singular set (docs/guarantees.md, the undisturbed ledger): summed over seconds, up to
2e-3 J from a start at V = 0, where the continuous loop keeps V = 0. No row at the sample can take it back (V̇ is
linear in x̃̇, and the plateau it leaves has x̃̇ ≈ 0). So the controller keeps the ledger the loop keeps
(app/world/ledger.py), with what it knows,

    L̂_k = V_k − V₀ − Ŝ_k,    Ŝ_k = Σ dt eᵀ J̄ x̃̇_mid,

e the observer's residual over each period (the mean external torque, unfiltered: `MomentumObserver.residual`)
and x̃̇_mid the mean of the period's two ticks' x̃̇, and where L̂ > 0 it takes L̂ out of V at once by moving the next
reference toward the tool: every error shrinks by the factor c, s = 1 − c,

    p_r += s p̃,    R_r ← Exp(s Log R̃) R_r,    ξ_r += s x̃̇,    c² = 1 − L̂ / V,

which scales V's quadratic parts by c² exactly and its rotation part by less (1 − cos θ over θ² falls with θ), so V
drops by L̂ or a little less, the rest the next period. The errors are this tick's and the reference the next one:
V falls by the share up to the errors' change over one period. The reference is the controller's own state: moving
it is no force on the arm, only a shorter spring. What the loop creates in one period still shows in the loop's
ledger; it no longer adds up.

Why the residual and not τ̂: the filtered estimate lags the push's first periods (its poles at e^(−K_O dt)), so at
a push's onset V rose by work that Ŝ had not yet counted, and the draw snapped the reference onto the pushed tool:
|τ| 73 → 489 N·m on a 60 N push at 250 Hz. The residual prices each period when it ends.

Its floor: the residual reads the hold's own mismatch as an external torque too (it compares the momentum's change
with the model's forces at the period's start), ≤ 0.14 N·m on undisturbed runs from 250 Hz to 2 kHz and at the 32
slider corners, and its work would credit back the very energy the hold created. So its first `RESIDUAL_FLOOR` N·m
count as no supply (‖e‖ shrunk by it); a push, a drag or a payload is tens of N·m at the joints.
"""

from __future__ import annotations

import numpy as np

from .jit import kernel
from .linalg import a_bt, dot, mat_mat, mat_vec
from .reference import ReferenceState
from .robot import Terms
from .so3 import exp3, log3

RESIDUAL_FLOOR = 0.5  # N·m: the observer's residual below it is not supply (see above)


class EnergyAccount:
    """L̂'s state since the last `restart`: V₀, Ŝ, whether V₀ is set, and the last tick's x̃̇; `settle` keeps it."""

    def __init__(self) -> None:
        self.state = np.zeros(3 + 6)  # V₀ (J), Ŝ (J), started (0/1), x̃̇ at the last tick

    def restart(self) -> None:
        """Start again at the next tick's V (the arm was reset or this controller takes over)."""
        self.state[:] = 0.0

    def rebase(self, payload_change: float) -> None:
        """The model took on `payload_change` kg at the tool (payload.py): V's kinetic part grew by ½ Δm |x̃̇_lin|² at
        the same state (Λ gains Δm on its linear block), which is no energy the loop created."""
        if self.state[2]:
            self.state[0] += 0.5 * payload_change * float(self.state[3:6] @ self.state[3:6])

    def settle(self, terms: Terms, reference: ReferenceState, V: float, residual: np.ndarray, dt: float,
               following: ReferenceState) -> float:  # fmt: skip
        """`settle` on this account: `reference` is this tick's, `following` the one integrated from it (moved in
        place), `residual` the observer's (`MomentumObserver.residual`). Returns L̂ where it drew, else 0 (J)."""
        r, n = reference, following
        return settle(terms.packed, terms.layout.dtype, r.R, r.p, r.xi, V, residual, dt, self.state, n.R, n.p, n.xi)


@kernel
def settle(packed, layout, ref_R, ref_p, ref_xi, V, residual, dt, state, next_R, next_p, next_xi):  # noqa: ANN001, ANN201
    """One tick of the account: the supply of the period just ended added to Ŝ (the residual, beyond its floor, on
    the period's mean x̃̇), L̂ at this tick's V (the first tick sets V₀ and only records), and, where L̂ > 0, the next
    reference (`next_*`, in place) drawn toward the tool by the share that takes L̂ out of V (module docstring).
    Returns L̂ where it drew, else 0."""
    if not np.isfinite(V):
        return 0.0
    t = packed.view(layout)[0]
    xdot = t.xi - ref_xi
    if state[2] == 0.0:
        state[0], state[2] = V, 1.0
    else:
        size = np.sqrt(dot(residual, residual))
        if size > RESIDUAL_FLOOR:
            state[1] += dt * (1.0 - RESIDUAL_FLOOR / size) * dot(residual, mat_vec(t.Jbar, 0.5 * (state[3:] + xdot)))
    state[3:] = xdot
    excess = V - state[0] - state[1]
    if not (excess > 0.0 and V > 0.0):
        return 0.0
    s = 1.0 - np.sqrt(max(0.0, 1.0 - excess / V))
    turn = exp3(s * log3(a_bt(t.R, ref_R)))
    next_R[:, :] = mat_mat(turn, next_R)
    next_p += s * (t.p - ref_p)
    next_xi += s * xdot
    return excess
