"""Barrier constraints of the QP controllers, each a small compiled term returning its rows (G, h), G q̈ ≤ h,
over the commanded joint acceleration q̈ (τ = M q̈ + C v + g).

Manipulability (paper eq. 15): h = μ − ε, ḣ = J_μ v, ḧ = J_μ q̈ + J̇_μ v. Requiring ḧ ≥ −α₁ h − α₂ ḣ gives

    J_μ q̈ ≥ b_μ = −J̇_μ v − α₁ (μ − ε) − α₂ J_μ v.

Joint ranges: the same second-order ECBF on h = q_i − (q_min + margin) and h = (q_max − margin) − q_i, whose
Hessian in q̈ is ±e_i:  q̈_i ≥ −α₁ h − α₂ q̇_i  (lower side),  −q̈_i ≥ −α₁ h + α₂ q̇_i  (upper side).

Joint speeds: h = ½ (v_max² − v_i²) with a first-order CBF, ḣ = −v_i q̈_i ≥ −γ h, i.e. v_i q̈_i ≤ ½ γ (v_max² − v_i²),
one row per joint. V holds the task error and the task velocity relative to the reference only; the self-motion
of a redundant arm, the reference's own speed and whatever a disturbance does beyond V are outside it, so
nothing else bounds a joint's speed: a barrier bought with self-motion pumped it without bound, and a push
beyond the motors' strength left the joints at 10² rad/s. With every |v_i| ≤ v_max the arm's kinetic energy is
bounded by ½ v_maxᵀ M v_max. Capped like the others, a row the motors cannot meet becomes "brake this joint as
hard as they can".

The plant's acceleration, not the command's. Under an external joint torque τ_ext (a push, the mouse spring,
a payload the model lacks) the plant accelerates at q̈ + M⁻¹ τ_ext. A row written on the commanded q̈ then
predicts the wrong motion: a payload's weight makes the command differ from the motion by M⁻¹ τ_ext for
good, so a joint row binds a radian away from its range and pushes back with a torque the arm feels, while a
push drives the arm through a row that believes it is slack. Each row a·q̈ ≥ b constrains the plant's
acceleration instead, with the observer's estimate τ̂ (`observer.py`): a·q̈ ≥ b − a·M⁻¹τ̂. Where a row is slack
the command is untouched (the arm yields to the push); where it binds, it resists only the part of τ̂ that
drives toward its boundary.

Braking. The ECBF's demand grows with how close and how fast μ approaches ε, not with what the motors can do:
where gravity, a payload or a push leaves them little to spend on μ, an approach that looks slow to the ECBF can
already be too fast to stop, and μ passes ε with the row capped. The row therefore also keeps a braking barrier,
h_b = ḣ + √(2 ā (h + δ)) ≥ 0 (ḣ may only be as negative as a stop within h + δ at deceleration ā allows), with
ā = BRAKE_SHARE times the largest μ̈ the motors' box reaches at this state (`reachable` below, plus J̇_μ v) and
δ = BRAKE_MARGIN ε: the first-order CBF ḣ_b ≥ −γ h_b reads μ̈ ≥ −γ h_b − ā ḣ / √(2 ā (h + δ)), which on h_b = 0
asks exactly ā; it never asks more than ā (`braking_demand`). Both demands bound μ̈ = J_μ q̈ + J̇_μ v from below,
so the row takes the larger; the braking one binds only where μ falls toward ε faster than ā could stop it, and
the paper's row is unchanged elsewhere. δ leaves the last approach to the ECBF: at δ = 0 any downward drift at
μ = ε is a stop with no distance left, and the row asked for ā at once. The other half of the box stays for the
task, the other rows and ā's change along the approach.

Demands the actuators can meet. A large disturbance makes an ECBF's demand arbitrarily large (a push that
sends a joint toward its range at 10 rad/s), and obeying it would take any torque. Each row's demand is capped
at what `share` of the motors' torque range can deliver at this state: the largest a·q̈_plant with
|τ_i| ≤ share·τ_max,i is Σ_i |w_i| share τ_max,i − w·(C v + g − τ̂), w = M⁻¹ a. A capped row is reported
(`capped`) and the tick counts as relaxed: the barrier's invariance is not guaranteed on it, though the row
still pushes back as hard as the actuators allow. Each row alone is then feasible within the motors' box;
rows can conflict only with each other (see `task_qp`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .jit import kernel
from .linalg import dot, mat_vec
from .params import Params
from .robot import Terms

BRAKE_SHARE = 0.5  # the braking barrier's ā: this share of the μ̈ the motors' box reaches (`braking_demand`)
BRAKE_GAIN = 20.0  # its first-order CBF gain γ, 1/s (the ECBF's α₂)
BRAKE_MARGIN = 0.02  # it stops the approach within μ − ε + this · ε (the ECBF's own approach is left alone)


class BarrierRow(NamedTuple):
    """a · q̈ ≥ b on the commanded q̈ (b after the observer's shift and the cap), h = μ − ε, and whether the
    cap lowered b."""

    a: np.ndarray  # (nv,) J_μ
    b: float
    h: float
    capped: bool


def manipulability_row(terms: Terms, params: Params, tau_ext: np.ndarray | None = None,
                       tau_max: np.ndarray | None = None) -> BarrierRow:  # fmt: skip
    """The manipulability ECBF row at this tick, for an estimated external torque (None: zero) and motor limits
    (None: unlimited)."""
    nv = terms.v.shape[0]
    tau_ext = np.zeros(nv) if tau_ext is None else np.asarray(tau_ext, dtype=float)
    tau_max = np.full(nv, np.inf) if tau_max is None else np.asarray(tau_max, dtype=float)
    G, h_row, capped, h = manipulability_barrier(terms.packed, terms.layout.dtype, params.epsilon, params.alpha1,
                                                 params.alpha2, tau_ext, params.barrier_torque_share * tau_max)  # fmt: skip
    return BarrierRow(a=-G[0], b=-h_row[0], h=h, capped=capped)


@kernel
def reachable(Minv, a, bias, tau_max):  # noqa: ANN001, ANN201
    """The largest a·q̈ the plant reaches with |τ_i| ≤ τ_max,i, q̈ = M⁻¹ (τ − bias) (bias = C v + g − τ̂): inf
    without limits."""
    w = mat_vec(Minv, a)
    top = 0.0
    for i in range(w.shape[0]):
        if w[i] != 0.0:
            top += abs(w[i]) * tau_max[i]
    return top - dot(w, bias)


@kernel
def plant_row(t, a, b, qdd_ext, bias, tau_max):  # noqa: ANN001, ANN201
    """a·q̈_plant ≥ b as a row on the command, G q̈ ≤ h with G = −a: b capped at what the motors reach, then
    shifted by the estimated external torque's acceleration qdd_ext = M⁻¹τ̂ (q̈_plant = q̈ + qdd_ext; bias =
    C v + g − τ̂, both computed once per block by `external`). Returns G's row, h and whether it was capped."""
    return capped_row(a, b, qdd_ext, reachable(t.Minv, a, bias, tau_max))


@kernel
def capped_row(a, b, qdd_ext, top):  # noqa: ANN001, ANN201
    """`plant_row` for a row whose reach `top` (`reachable`) is already known."""
    capped = b > top
    if capped:
        b = top
    return -a, -(b - dot(a, qdd_ext)), capped


@kernel
def external(t, tau_ext):  # noqa: ANN001, ANN201
    """M⁻¹τ̂ and C v + g − τ̂: what every plant row of a block needs of the estimated external torque."""
    return mat_vec(t.Minv, tau_ext), t.nle - tau_ext


@kernel
def braking_demand(h, h_dot, reach, gain):  # noqa: ANN001, ANN201
    """The least ḧ that keeps the braking barrier h_b = ḣ + √(2 ā h) ≥ 0 with ā = `reach`: ḣ_b ≥ −γ h_b, i.e.
    ḧ ≥ −γ h_b − ā ḣ / √(2 ā h), and at most ā (where h_b < 0 no stop within h is left: brake at ā). −inf where
    it does not apply: h ≤ 0 (the ECBF's recovery), ḣ ≥ 0, or ā ≤ 0 or unbounded (no box)."""
    if h <= 0.0 or h_dot >= 0.0 or not 0.0 < reach < np.inf:
        return -np.inf
    root = np.sqrt(2.0 * reach * h)
    return min(reach, -gain * (h_dot + root) - reach * h_dot / root)


@kernel
def manipulability_barrier(packed, layout, epsilon, alpha1, alpha2, tau_ext, tau_max):  # noqa: ANN001, ANN201
    """The ECBF on μ with its braking barrier as one row G q̈ ≤ h (observer-shifted, capped at `tau_max`); whether it
    was capped; μ − ε."""
    t = packed.view(layout)[0]
    barrier = t.mu - epsilon
    qdd_ext, bias = external(t, tau_ext)
    b = -t.Jdot_mu_v - alpha1 * barrier - alpha2 * t.mu_dot  # the ECBF's, on J_μ q̈_plant
    top = reachable(t.Minv, t.J_mu, bias, tau_max)  # the braking's reach and the cap, once
    reach = BRAKE_SHARE * (top + t.Jdot_mu_v)
    b = max(b, braking_demand(barrier + BRAKE_MARGIN * epsilon, t.mu_dot, reach, BRAKE_GAIN) - t.Jdot_mu_v)
    g_row, h_row, capped = capped_row(t.J_mu, b, qdd_ext, top)
    G = np.empty((1, t.J_mu.shape[0]))
    G[0] = g_row
    h = np.empty(1)
    h[0] = h_row
    return G, h, capped, barrier


@kernel
def degenerate(packed, layout, epsilon, alpha1, tau_max):  # noqa: ANN001, ANN201
    """Outside the safe set (μ < ε) where even from rest, with the motors' whole box against gravity, the
    manipulability row could not demand its return (α₁ |h| out of reach): ∇μ is too small to climb (it vanishes
    at q = 0). No barrier-based law leaves such a state (task_qp's recovery law does)."""
    t = packed.view(layout)[0]
    barrier = t.mu - epsilon
    return barrier < 0.0 and -alpha1 * barrier > reachable(t.Minv, t.J_mu, t.g, tau_max)


@kernel
def joint_range_barrier(packed, layout, lower, upper, margin, alpha1, alpha2, tau_ext, tau_max):  # noqa: ANN001, ANN201
    """ECBF rows G q̈ ≤ h on both sides of every joint with a finite range (`lower`/`upper`, rad, ±inf for
    none), `margin` rad inside it, observer-shifted and capped at `tau_max`; and whether any was capped."""
    t = packed.view(layout)[0]
    q, v = t.q, t.v
    nv = q.shape[0]
    limited = [i for i in range(nv) if np.isfinite(lower[i]) and np.isfinite(upper[i])]
    G = np.zeros((2 * len(limited), nv))
    h = np.empty(2 * len(limited))
    any_capped = False
    e = np.zeros(nv)
    qdd_ext, bias = external(t, tau_ext)
    for k, i in enumerate(limited):
        e[:] = 0.0
        e[i] = 1.0  # q̈_i ≥ b_lo
        G[2 * k], h[2 * k], c_lo = plant_row(t, e, -alpha1 * (q[i] - lower[i] - margin) - alpha2 * v[i], qdd_ext,
                                             bias, tau_max)  # fmt: skip
        e[i] = -1.0  # −q̈_i ≥ b_hi
        G[2 * k + 1], h[2 * k + 1], c_hi = plant_row(t, e, -alpha1 * (upper[i] - margin - q[i]) + alpha2 * v[i],
                                                     qdd_ext, bias, tau_max)  # fmt: skip
        any_capped = any_capped or c_lo or c_hi
    return G, h, any_capped


@kernel
def joint_speed_barrier(packed, layout, max_speed, gain, tau_ext, tau_max):  # noqa: ANN001, ANN201
    """v_i q̈_i ≤ ½ γ (v_max² − v_i²) for every joint (observer-shifted, capped at `tau_max`) as rows G q̈ ≤ h; and
    whether any was capped."""
    t = packed.view(layout)[0]
    nv = t.v.shape[0]
    G = np.zeros((nv, nv))
    h = np.empty(nv)
    e = np.zeros(nv)
    any_capped = False
    qdd_ext, bias = external(t, tau_ext)
    for i in range(nv):
        v = t.v[i]
        e[:] = 0.0
        e[i] = -v  # −v_i q̈_i ≥ −½ γ (v_max² − v_i²)
        G[i], h[i], capped = plant_row(t, e, -0.5 * gain * (max_speed * max_speed - v * v), qdd_ext, bias, tau_max)
        any_capped = any_capped or capped
    return G, h, any_capped


@kernel
def torque_box(packed, layout, tau_max):  # noqa: ANN001, ANN201
    """|τ_i| ≤ τ_max,i with τ = M q̈ + C v + g, as rows G q̈ ≤ h (2 nv of them): M q̈ ≤ τ_max − (C v + g) and
    −M q̈ ≤ τ_max + (C v + g). Not a barrier: the actuators' box (the paper's Assumption 1 has none). The box is
    1e-9 of τ_max inside the limits: an active-set solution lies on its rows, and the round-off of τ = M q̈ + C v
    + g (~1e-13 N·m) must not carry it past the motors' clamp."""
    t = packed.view(layout)[0]
    nv = t.v.shape[0]
    G = np.empty((2 * nv, nv))
    h = np.empty(2 * nv)
    G[:nv] = t.M
    G[nv:] = -t.M
    inside = tau_max * (1.0 - 1e-9)
    h[:nv] = inside - t.nle
    h[nv:] = inside + t.nle
    return G, h
