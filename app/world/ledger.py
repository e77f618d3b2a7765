"""The passivity ledger: energy supplied from outside against the storage function V.

With an external joint torque τ_ext (pushes, the mouse spring, joint-limit forces, and the plant's joint damping
and dry friction, which the controller's model lacks), the storage function
obeys V̇ = V̇_model + x̃̇ᵀ J̄ᵀ τ_ext (DESIGN §5), where V̇_model ≤ 0 for a passive closed loop. The ledger
integrates the supplied energy and the margin

    S(t) = ∫ x̃̇ᵀ J̄ᵀ τ_ext dt,        L(t) = V(t) − V(t₀) − S(t),

so a passive loop keeps L ≤ 0 up to discretisation, and L > 0 is energy the controller (or a plant that
differs from its model) created. For a force F at the tool point J̄ᵀJᵀF = F, so there the integrand is
the familiar x̃̇ · F.

Quadrature, chosen to match how V changes over one plant step: on step i (length h) the plant applied
τ_ext,i while its velocity went from v_i to v_{i+1}; the ledger adds h (J̄ᵀτ_ext,i) · x̃̇_mid with
x̃̇_mid = J v̄ − ξ̄_r, the mean of the step's end points (the reference's twist interpolated linearly over
the control period). For the kinetic part ½x̃̇ᵀΛx̃̇ this is the exact work of the impulse hJ̄ᵀτ_ext
(ΔKE = x̃̇_midᵀ Λ Δx̃̇), so a strong short push does not leave an O(h) error per step behind. J, J̄ are
those of the control tick (the plant moves ~|v| h within it). With RK4 plant steps (`Sim`'s `integrator`)
τ_ext is the one at the step's start; the four stages map the push and the limit rows at their own states.

Joint damping and dry friction are joint torques MuJoCo names, so they count as supplied, as the joint-limit
forces do: the controller is passive toward every torque its model lacks, and its observer and energy account
treat them so (left out of S, a 2 N·m friction read as 0.19–0.26 of the energy in play created on 4 s runs: the
reference walking on toward the goal while friction held the arm). A payload changes the plant's own inertia and
weight, not a torque MuJoCo names, so its work still shows as L > 0.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np

from controllers import Terms

from .sim import ExternalStep

ENERGY_FLOOR_J = 1e-3  # the relative margin divides by at least this much energy


class LedgerReading(NamedTuple):
    """The ledger at the start of a control tick, J."""

    supplied: float  # S(t)
    margin: float  # L(t) = V(t) − V(t₀) − S(t)


class PassivityLedger:
    """S(t) and L(t) since the last `restart`, with their extremes. Used by the control thread only."""

    def __init__(self) -> None:
        self.restart()

    def restart(self) -> None:
        """Start again at the next observed state: V(t₀) := that V, S := 0."""
        self.V0 = math.nan
        self.supplied = 0.0
        self.max_margin = -math.inf
        self.max_abs_supplied = 0.0

    @property
    def energy_in_play(self) -> float:
        """max(V(t₀), max_t |S(t)|, 1e-3 J): what `max_margin` is measured against."""
        V0 = self.V0 if math.isfinite(self.V0) else 0.0
        return max(V0, self.max_abs_supplied, ENERGY_FLOOR_J)

    @property
    def max_margin_rel(self) -> float:
        return self.max_margin / self.energy_in_play

    def observe(self, V: float) -> LedgerReading:
        """The reading at a tick whose storage is V (the first tick after a restart sets V(t₀))."""
        if math.isnan(self.V0):
            self.V0 = V
        margin = V - self.V0 - self.supplied
        if margin > self.max_margin:  # NaN (a diverged tick) never becomes the maximum
            self.max_margin = margin
        return LedgerReading(self.supplied, margin)

    def supply(self, terms: Terms, xi_r_start: np.ndarray, xi_r_end: np.ndarray, steps: Sequence[ExternalStep],
               h: float) -> float:  # fmt: skip
        """Add the energy the external torques of one control tick's plant steps supplied; returns it.

        `terms` are the model at the tick's start, `xi_r_start` / `xi_r_end` the reference twist at the
        start and end of the tick, `h` the plant step (s)."""
        if not steps:
            return 0.0
        J, Jbar = terms.J, terms.Jbar
        n = len(steps)
        added = 0.0
        for i, step in enumerate(steps):
            w = (i + 0.5) / n
            xi_r = (1.0 - w) * xi_r_start + w * xi_r_end
            xdot_mid = J @ (0.5 * (step.v_before + step.v_after)) - xi_r
            added += h * float((Jbar.T @ step.tau) @ xdot_mid)
        self.supplied += added
        self.max_abs_supplied = max(self.max_abs_supplied, abs(self.supplied))
        return added
