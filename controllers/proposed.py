"""The proposed QP (paper eq. 13): the reference input u_r is a decision variable.

    min_{q̈, u_r}  w₁ ‖u_r − u_nom‖² + w₂ ‖r(q̈, u_r)‖² + w_q ‖q̈ + K_q v‖²
    s.t.          J_μ q̈ ≥ −J̇_μ v − α₁ h − α₂ ḣ                 (manipulability ECBF)
                  V̇(q̈, u_r) ≤ 0                                (passivity)

Always feasible (paper Prop. 2): u_r alone can make V̇ ≤ 0 while q̈ satisfies the barrier. The V̇ row is
proportional to x̃̇, so it is divided by ‖x̃̇‖ (V̇ ≤ 0 is invariant to positive scaling) and dropped below
a tiny ‖x̃̇‖, where it reads 0 ≤ 0 and would only feed round-off to the solver (DESIGN §6).
"""

from __future__ import annotations

import numpy as np

from .barrier import ecbf_kernel
from .base import Controller, Decision, unsolved
from .jit import kernel
from .linalg import a_bt
from .params import Params
from .passivity import task_error_kernel
from .qp import QpSolver
from .reference import ReferenceState
from .robot import Terms

ACTIVE_MULTIPLIER = 1e-8  # a row whose multiplier exceeds this binds at the solution
_GAINS = ("kp_lin", "k_R", "kd_lin", "kd_ang", "w1", "w2", "w_q", "K_q", "epsilon", "alpha1", "alpha2",
          "vdot_row_min_speed")  # the Params fields `_problem` reads, in its order  # fmt: skip


class Proposed(Controller):
    """The whole step is two compiled calls around one piqp solve: `_problem` (task error, ECBF row, QP
    data) before, `_unpack` after; both read the tick's `Terms` buffer whole."""

    name = "proposed"

    def __init__(self, solver: QpSolver | None = None) -> None:
        self.solver = solver or QpSolver()
        self._params: Params | None = None
        self._gains = np.empty(len(_GAINS))

    def problem(self, terms: Terms, reference: ReferenceState, u_nom: np.ndarray, params: Params) -> tuple:
        """The QP as data over x = (q̈, u_r): P (13, 13), c (13,), G (m, 13), h (m,) with G x ≤ h; row 0 is the
        ECBF, row 1 (present when ‖x̃̇‖ is not tiny) the scaled V̇ ≤ 0; whether all of it is finite; V; and
        V̇ as an affine function of x, (14,): its coefficients, then its constant."""
        if params is not self._params:  # the gains as one array, rebuilt only when the parameters change
            self._params, self._gains = params, np.array([getattr(params, name) for name in _GAINS])
        ref = reference
        return _problem(terms.packed, terms.layout.dtype, ref.R, ref.p, ref.xi, u_nom, self._gains)

    def _control(self, terms: Terms, reference: ReferenceState, u_nom: np.ndarray, params: Params) -> Decision:
        P, c, G, h, finite, V, vdot = self.problem(terms, reference, u_nom, params)
        qp = self.solver.solve_stacked(P, c, G, h, finite=finite)
        if not qp.solved:
            return unsolved(terms, qp)
        qdd, u_r, tau, Vdot, tau_finite, cbf_active, passivity_active = _unpack(
            qp.x, qp.duals, terms.packed, terms.layout.dtype, vdot, ACTIVE_MULTIPLIER
        )
        return Decision(tau, qdd, u_r, qp, V, Vdot, tau_finite, cbf_active, passivity_active)


@kernel
def _problem(packed, layout, ref_R, ref_p, ref_xi, u_nom, gains):  # noqa: ANN001, ANN202
    """`Proposed.problem` from the `Terms` buffer, the reference and the parameters named in `_GAINS`."""
    kp, k_R, kd_lin, kd_ang, w1, w2, w_q, K_q, epsilon, alpha1, alpha2, min_speed = gains
    t = packed.view(layout)[0]
    xdot, _, V, a_qdd, a_ur, b_vdot, A_qdd, r0 = task_error_kernel(
        packed, layout, ref_R, ref_p, ref_xi, kp, k_R, kd_lin, kd_ang
    )
    b_cbf = ecbf_kernel(packed, layout, epsilon, alpha1, alpha2)[1]
    speed = np.sqrt(xdot @ xdot)
    P, c, G, h, finite = _qp_data(A_qdd, -t.Lambda, r0, t.v, u_nom, w1, w2, w_q, K_q, t.J_mu, b_cbf, a_qdd, a_ur,
                                  b_vdot, speed if speed > min_speed else 0.0)  # fmt: skip
    nv = a_qdd.shape[0]
    vdot = np.empty(nv + 7)
    vdot[:nv] = a_qdd
    vdot[nv : nv + 6] = a_ur
    vdot[nv + 6] = b_vdot
    return P, c, G, h, finite, V, vdot


@kernel
def _unpack(x, duals, packed, layout, vdot, active):  # noqa: ANN001, ANN202
    """q̈, u_r, τ = M q̈ + C v + g, V̇ at the solution, whether τ is finite, and which rows bind (multiplier
    above `active`)."""
    t = packed.view(layout)[0]
    nv = t.v.shape[0]
    qdd = x[:nv].copy()
    u_r = x[nv:].copy()
    tau = t.M @ qdd + t.nle
    return (qdd, u_r, tau, vdot[:-1] @ x + vdot[-1], np.isfinite(tau).all(), duals[0] > active,
            duals.shape[0] > 1 and duals[1] > active)  # fmt: skip


@kernel
def _qp_data(A_qdd, A_ur, r0, v, u_nom, w1, w2, w_q, K_q, a_cbf, b_cbf, a_qdd, a_ur, b_vdot, speed):  # noqa: ANN001, ANN202
    """P, c, G, h over x = (q̈, u_r); the V̇ row (divided by ‖x̃̇‖ = speed) only when speed > 0."""
    nv = v.shape[0]
    n = nv + 6
    At = np.empty((n, 6))  # r = A x + r0; Aᵀ, so that AᵀA is a product of contiguous rows
    At[:nv] = A_qdd.T
    At[nv:] = A_ur.T
    P = 2.0 * w2 * a_bt(At, At)
    c = 2.0 * w2 * (At @ r0)
    for i in range(nv):  # w_q ‖q̈ + K_q v‖²
        P[i, i] += 2.0 * w_q
        c[i] += 2.0 * w_q * K_q * v[i]
    for i in range(6):  # w₁ ‖u_r − u_nom‖²
        P[nv + i, nv + i] += 2.0 * w1
        c[nv + i] -= 2.0 * w1 * u_nom[i]
    m = 2 if speed > 0.0 else 1
    Gt = np.zeros((n, m))  # built transposed so that G = Gt.T is column-major, as piqp reads it
    h = np.empty(m)
    Gt[:nv, 0] = -a_cbf  # J_μ q̈ ≥ b  ⇔  −J_μ q̈ ≤ −b
    h[0] = -b_cbf
    if speed > 0.0:
        Gt[:nv, 1] = a_qdd / speed
        Gt[nv:, 1] = a_ur / speed
        h[1] = -b_vdot / speed
    finite = np.isfinite(P).all() and np.isfinite(c).all() and np.isfinite(Gt).all() and np.isfinite(h).all()
    return P, c, Gt.T, h, finite
