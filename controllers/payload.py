"""A lower estimate of a payload the model lacks, from how the arm answers the controller's own torque changes.

Why the model needs it. The barrier rows predict the plant's acceleration from the model and the observer's
τ̂ (barrier.py). A payload at the tool makes the plant heavier than the model, most of all at the wrist, whose
own inertia is ~1e-3 kg·m² against the ~0.1 kg·m² that 4 kg at the tool add: the plant answers a command change
with a small fraction of the predicted acceleration, and τ̂ catches up only at K_O times that fraction. Within the
Gen3's motors, with 4 kg and joint 2 saturated, that lag let μ slide to 0.85 ε under a binding row (12 of 200 runs
of sweep seed 3132 recovered late); the same 12 with the model told half the payload all hold μ ≥ 0.98 ε
(docs/guarantees.md, the payload the model learns).

Why never more than the payload. A model heavier than the plant is worse than one that is too light: the rows'
prediction error then grows from tick to tick instead of dying out (task_qp.py, the metric). Measured: the model
1 kg heavier than the plant sent 13 of 100 drags into divergence, 4 kg all 100. So the estimate may err low, never
high, and the weight a payload puts on the joints cannot be its evidence: a drag or a push along gravity loads them
the same way.

The evidence: the payload's inertia. With a point mass m at the tool point, which the task frame's linear
Jacobian J_p moves, the momentum residual of a period (observer.py) is e = m J_pᵀ(g − ā) + τ_d, ā the tool point's
mean acceleration over the period ((v_p,k − v_p,k−1)/dt, exact) and τ_d everything else. Its change from one period
to the next is

    Δe = −m J_pᵀ Δā + Δτ_d + O(dt),

so m is the regression of Δe on y = −J_pᵀΔā. The controller's own torque changes move ā without moving τ_d and
give m exactly; a change of the disturbance moves both, through the arm's mobility, and makes y·Δe negative (a
push's onset and end read as −5 kg at 250 Hz, a spring's pull as −0.1 kg). The weight J_pᵀg changes only as slowly
as the posture and drops out of the difference. The residual is the payload-free model's (what the model already
carries is added back), so the estimate does not depend on what the model was told.

    S_yz ← f S_yz + dt (y/dt)·(Δe/dt),   S_yy ← f S_yy + dt |y/dt|²,   m̂ = clip(S_yz / (S_yy + S₀), 0, m_max),

with forgetting f = e^(−dt/T) (T = `payload_window`; 0 switches the estimate off), S₀ = `PRIOR`, which keeps m̂ near
zero where the arm has not moved enough to tell, and m_max the arm's rated payload. A period whose residual is more
than `OTHER_FORCE` at the tool away from every payload's (e less its best fit by a payload of any mass) felt
something else, a push or a drag in any direction but the vertical: it and the period after it stay out of the
sums, so that a push's edges do not wipe out what the arm has learnt (they did: 14 of 200 loaded, pushed runs within
the motors lost μ for it before the gate). The model takes on `SHARE` of m̂ in steps of `QUANTUM` (rising as soon as
a step is reached, falling only a whole step below), so that it changes rarely and stays below the payload where
m̂ overshoots (by 14 % at most on 200 loaded runs).
"""

from __future__ import annotations

import math

import numpy as np

from .jit import kernel
from .linalg import dot
from .observer import tool_force_kernel
from .robot import Terms

PRIOR = 10.0  # S₀, in S_yy's units ((N·m/kg)²/s): below this much evidence m̂ stays near zero
SHARE = 0.75  # the share of m̂ that the model takes on
QUANTUM = 0.25  # kg: the model's payload changes in these steps
OTHER_FORCE = 2.0  # N at the tool: a residual that no payload explains beyond this is another disturbance


class PayloadEstimate:
    """m̂ for one arm since the last `reset`, updated once per control tick after the observer."""

    def __init__(self, nv: int, gravity: np.ndarray) -> None:
        self.nv = nv
        self.gravity = np.array(gravity, dtype=float)  # m/s², world frame: the model's (`RobotModel.model.gravity`)
        # e's and ā's last values, the tool point's last velocity, then S_yz, S_yy, the updates seen (0–2) and whether
        # the last period felt another force.
        self.state = np.zeros(nv + 3 + 3 + 4)
        self.reset()

    def reset(self) -> None:
        """Start again (with the observer: after a reset of the arm)."""
        self.state[:] = 0.0
        self.mass = 0.0  # m̂, kg

    def update(self, terms: Terms, residual: np.ndarray, carried: float, dt: float, window: float,
               limit: float) -> float:  # fmt: skip
        """m̂ (kg) after this tick: `residual` is the observer's (`MomentumObserver.residual`), read with the model
        carrying `carried` kg at the tool; `window` is T (s, 0: off) and `limit` m_max (kg: the arm's rated payload)."""
        if window > 0.0:
            self.mass = _estimate(terms.packed, terms.layout.dtype, residual, carried, self.state, dt,
                                  math.exp(-dt / window), PRIOR, limit, self.gravity, OTHER_FORCE)  # fmt: skip
        return self.mass

    def pause(self) -> None:
        """A tick the estimate does not see (a controller that does not learn runs): the next update records afresh
        (its last velocity, acceleration and residual are stale by then); what it has learnt stays."""
        self.state[self.nv + 8] = 0.0

    def carried_torque(self, terms: Terms, mass: float) -> np.ndarray:
        """The joint torque (N·m) that `mass` kg at the tool puts on the arm at the last period's mean acceleration,
        m J_pᵀ(g − ā): what the observer stops seeing once the model carries it."""
        a = self.state[self.nv : self.nv + 3]
        return mass * _through_tool(terms.J, self.gravity - a)


def carried_payload(estimate: float, carried: float) -> float:
    """The payload (kg) the model should carry, given m̂ and what it carries now: `SHARE` of m̂ in whole
    `QUANTUM` steps, raised at once, lowered only once the share is a whole step below."""
    target = SHARE * max(estimate, 0.0)
    if target >= carried + QUANTUM or target < carried - QUANTUM:
        return QUANTUM * math.floor(target / QUANTUM)
    return carried


@kernel
def _estimate(packed, layout, residual, carried, state, dt, forget, prior, limit, gravity, other):  # noqa: ANN001, ANN202
    """One update of `PayloadEstimate.state` in place (module docstring); returns m̂. The first update records the
    tool point's velocity, the second the payload-free residual and ā, the later ones regress, unless this period or
    the last one felt a force that no payload explains (more than `other` N at the tool, J̄ᵀ of the rest)."""
    t = packed.view(layout)[0]
    nv = residual.shape[0]
    e_last, a_last, v_last = state[:nv], state[nv : nv + 3], state[nv + 3 : nv + 6]
    v_p = t.xi[:3]
    count = state[nv + 8]
    if count >= 1.0:
        a = (v_p - v_last) / dt
        weight = _through_tool(t.J, gravity - a)  # J_pᵀ(g − ā): a unit payload's torque over the period
        e = residual + carried * weight  # the payload-free model's residual: add back what the model carries
        # What no payload explains: e less its best fit by a payload of any mass, as a force at the tool.
        unexplained = e - dot(weight, e) / max(dot(weight, weight), 1e-12) * weight
        force = tool_force_kernel(packed, layout, unexplained)
        disturbed = dot(force, force) > other * other
        if count >= 2.0 and not disturbed and state[nv + 9] == 0.0:
            y = _through_tool(t.J, a_last - a)  # −J_pᵀΔā
            state[nv + 6] = forget * state[nv + 6] + dot(y, e - e_last) / dt
            state[nv + 7] = forget * state[nv + 7] + dot(y, y) / dt
        state[nv + 9] = 1.0 if disturbed else 0.0
        e_last[:] = e
        a_last[:] = a
    v_last[:] = v_p
    state[nv + 8] = min(count + 1.0, 2.0)
    return min(max(state[nv + 6] / (state[nv + 7] + prior), 0.0), limit)


@kernel
def _through_tool(J, f):  # noqa: ANN001, ANN202
    """J_pᵀ f: the joint torque of a force f at the tool point (J's linear rows)."""
    out = np.empty(J.shape[1])
    for j in range(J.shape[1]):
        out[j] = J[0, j] * f[0] + J[1, j] * f[1] + J[2, j] * f[2]
    return out
