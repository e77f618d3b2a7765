"""Sampled-data limits of the task-space damping under a zero-order hold.

With r = 0 the closed loop damps the task error through the modes of Λ⁻¹ K_D: in the coordinates
z = K_D^{1/2} x̃̇ the symmetric matrix S = K_D^{1/2} Λ⁻¹ K_D^{1/2} holds their rates (1/s). Held for a control
period dt, a mode of rate s is stable only while s dt < 2 (explicit Euler), which at q₀ (s_max ≈ 794 1/s) fails
below ~400 Hz. `sampling_margin` reports 2 / (dt s_max) (< 1: the closed-form laws diverge at this state);
`sampled_damping` is the damping the QP controllers use: K_D with every modal rate above 1/dt lowered to
1/dt (dead-beat under the hold), K_D' = K_D^{1/2} U min(S, 1/dt) Uᵀ K_D^{1/2} ⪯ K_D. Where no rate exceeds
1/dt (at 1 kHz on the paper trajectory) K_D' = K_D exactly, so r = 0 still means eq. 9 and V̇ = −x̃̇ᵀ K_D' x̃̇ ≤ 0.

The null-space damping has the same limit. Eq. 9's joint damping −D_null v acts on the self-motion as the
acceleration −P D_null v with P = N_a M⁻¹ = M⁻¹ − J̄ Λ J̄ᵀ (symmetric, positive semi-definite, rank n − 6 away
from singularities), so its modes have the rates of d P (1/s). They are large where the self-motion is a light
joint's: with the Gen3's wrist straight (q₆ ≈ 0, joints 5 and 7 coaxial) the counter-rotation of joints 5 and 7
is self-motion of ~5e-4 kg·m², and d = 1 N·m·s/rad gives it a rate of ~2000 1/s. At 500 Hz that mode grew ×3.3
a tick, alternating in sign (found as a divergence under a drag that held the wrist straight).
`sampled_null_damping` lowers every such rate to 1/dt as above: D' = U min(d w, 1/dt) Uᵀ with P = U w Uᵀ, equal
to d P wherever d λmax(P) dt ≤ 1.
"""

from __future__ import annotations

import numpy as np

from .jit import kernel
from .linalg import cholesky, mat_vec
from .params import Params
from .robot import Terms, TermsLayout


def sampling_margin(terms: Terms, params: Params, dt: float) -> float:
    """2 / (dt s_max) at this state, s_max the fastest rate of the task damping (λmax(Λ⁻¹ K_D)) and of the
    null-space damping (d λmax(P)); below 1 the closed-form laws are unstable at this rate."""
    return 2.0 / (dt * _max_rate(terms.packed, terms.layout.dtype, params.kd_lin, params.kd_ang, params.d_null))


def min_sampling_margin(packed: np.ndarray, layout: TermsLayout, params: Params, dt: float) -> float:
    """The least `sampling_margin` of many states in one call (`packed` (k, layout.size) holds one `Terms` buffer a
    row), exactly: a run's statistics keep only this minimum, and `_fastest_rate` finds it with the eigenvalues of
    a few of the states instead of all."""
    return 2.0 / (dt * _fastest_rate(packed, layout.dtype, params.kd_lin, params.kd_ang, params.d_null))


@kernel
def _fastest_rate(packed, layout, kd_lin, kd_ang, d_null):  # noqa: ANN001, ANN202
    """max over the rows of `_max_rate`, to round-off the same value. The task part first: a few power iterations
    (warm-started from the row before: the states of a run change little from tick to tick) give each row's
    Rayleigh quotient, a lower bound on its λmax; from the largest, L, a Cholesky factorisation of L' I − S with L'
    just under L shows λmax(S) < L on most rows, and only the others get their eigenvalues (Jacobi). Then the
    null-space part (`_max_rate`) on the rows whose trace bound exceeds the fastest rate found."""
    rows = packed.shape[0]
    x = np.ones(6)
    lower = 0.0
    for i in range(rows):
        S = _rates_matrix(packed[i], layout, kd_lin, kd_ang)[0]
        for _ in range(3):
            y = mat_vec(S, x)
            norm = np.sqrt(np.sum(y * y))
            if not norm > 0.0:
                break
            x = y / norm
        quotient = np.sum(x * mat_vec(S, x)) / np.sum(x * x)
        if quotient > lower:  # NaN never is
            lower = quotient
    threshold = lower * (1.0 - 1e-10)  # below every λmax ≥ L by far more than the round-off of either method
    fastest = 0.0
    for i in range(rows):
        S = _rates_matrix(packed[i], layout, kd_lin, kd_ang)[0]
        gap = -S
        for a in range(6):
            gap[a, a] += threshold
        if not cholesky(gap)[1]:  # threshold I − S is not positive definite: λmax(S) may be the fastest
            rate = largest_eigenvalue(S)
            if rate > fastest:
                fastest = rate
    for i in range(rows):
        P = packed[i].view(layout)[0].N_Minv
        trace = 0.0
        for j in range(P.shape[0]):
            trace += P[j, j]
        if d_null * trace > fastest:  # the trace bounds λmax of P ⪰ 0
            rate = d_null * largest_eigenvalue(P)
            if rate > fastest:
                fastest = rate
    return fastest


@kernel
def _rates_matrix(packed, layout, kd_lin, kd_ang):  # noqa: ANN001, ANN201
    """S = K_D^{1/2} Λ⁻¹ K_D^{1/2} and the diagonal of K_D^{1/2}."""
    t = packed.view(layout)[0]
    root = np.empty(6)
    root[:3] = np.sqrt(kd_lin)
    root[3:] = np.sqrt(kd_ang)
    S = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            S[i, j] = root[i] * t.Lambda_inv[i, j] * root[j]
    return S, root


@kernel
def _max_rate(packed, layout, kd_lin, kd_ang, d_null):  # noqa: ANN001, ANN201
    task = largest_eigenvalue(_rates_matrix(packed, layout, kd_lin, kd_ang)[0])
    P = packed.view(layout)[0].N_Minv  # P = N_a M⁻¹, from the terms kernel
    trace = 0.0
    for i in range(P.shape[0]):
        trace += P[i, i]
    if d_null * trace <= task:  # the trace bounds λmax of P ⪰ 0: the self-motion is not the fastest mode
        return task
    return max(task, d_null * largest_eigenvalue(P))


@kernel
def largest_eigenvalue(S):  # noqa: ANN001, ANN201
    """λmax of a small symmetric matrix by cyclic Jacobi rotations, to round-off (a few sweeps at 6 × 6). Every
    tick reports the sampling margin, and at this size LAPACK's call costs several times the arithmetic."""
    A = S.copy()
    n = A.shape[0]
    scale = 0.0
    for i in range(n):
        for j in range(n):
            scale += A[i, j] * A[i, j]
    for _ in range(30):
        off = 0.0
        for i in range(n):
            for j in range(i + 1, n):
                off += A[i, j] * A[i, j]
        if not off > 1e-32 * scale:  # also stops on NaN
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = A[p, q]
                if apq == 0.0:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                for k in range(n):  # A ← A J, then A ← Jᵀ A, with J the rotation in the (p, q) plane
                    akp, akq = A[k, p], A[k, q]
                    A[k, p], A[k, q] = c * akp - s * akq, s * akp + c * akq
                for k in range(n):
                    apk, aqk = A[p, k], A[q, k]
                    A[p, k], A[q, k] = c * apk - s * aqk, s * apk + c * aqk
    largest = A[0, 0]
    for i in range(1, n):
        largest = max(largest, A[i, i])
    return largest


@kernel
def sampled_damping(packed, layout, kd_lin, kd_ang, dt):  # noqa: ANN001, ANN201
    """K_D' (6, 6) for the period dt (see the module docstring), and whether any modal rate was lowered. The
    eigen-decomposition is skipped when a Cholesky factorisation of I/dt − S shows every rate below 1/dt."""
    S, root = _rates_matrix(packed, layout, kd_lin, kd_ang)
    K = np.zeros((6, 6))
    below = -S
    for i in range(6):
        below[i, i] += 1.0 / dt
    if cholesky(below)[1]:  # I/dt − S is positive definite: every rate is below 1/dt
        for i in range(3):
            K[i, i] = kd_lin
            K[3 + i, 3 + i] = kd_ang
        return K, False
    w, U = np.linalg.eigh(S)
    lowered = w[-1] * dt > 1.0
    for k in range(6):
        g = 1.0 if w[k] * dt <= 1.0 else 1.0 / (w[k] * dt)
        for i in range(6):
            for j in range(6):
                K[i, j] += g * U[i, k] * U[j, k] * root[i] * root[j]
    return K, lowered


@kernel
def sampled_null_damping(P, d_null, dt):  # noqa: ANN001, ANN201
    """D' (n, n) with the self-motion's damping acceleration −D' v (see the module docstring), from P = N_a M⁻¹;
    d P exactly when every rate is below 1/dt (checked first on the trace, which bounds λmax of P ⪰ 0)."""
    n = P.shape[0]
    trace = 0.0
    for i in range(n):
        trace += P[i, i]
    if d_null * trace * dt <= 1.0:
        return d_null * P
    w, U = np.linalg.eigh(P)
    D = np.zeros((n, n))
    for k in range(n):
        rate = min(d_null * max(w[k], 0.0), 1.0 / dt)
        for i in range(n):
            for j in range(n):
                D[i, j] += rate * U[i, k] * U[j, k]
    return D
