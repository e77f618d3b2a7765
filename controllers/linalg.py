"""Small dense linear algebra for the compiled kernels (matrices of 6 to 13 rows).

Written out rather than numba's np.linalg and BLAS calls: at these sizes the LAPACK wrappers' copies and
checks, and BLAS calls on transposed operands, cost more than the arithmetic (the whole model kernel ran
about twice as fast without them). Loops run along rows, where memory is contiguous, and divide once per
row.
"""

from __future__ import annotations

import numpy as np

from .jit import kernel


@kernel
def symmetric_from_upper(upper: np.ndarray) -> np.ndarray:
    """The symmetric matrix whose upper triangle pinocchio filled (its lower triangle is not defined)."""
    n = upper.shape[0]
    out = np.empty((n, n))
    for i in range(n):
        for j in range(i, n):
            out[i, j] = out[j, i] = upper[i, j]
    return out


@kernel
def cholesky(A: np.ndarray, rcond: float = 0.0) -> tuple[np.ndarray, bool]:
    """Lower Cholesky factor of a symmetric matrix; False if it is not numerically positive definite: a
    pivot at or below `rcond` times the largest diagonal entry (0: any positive pivot is accepted)."""
    n = A.shape[0]
    L = np.zeros((n, n))
    floor = 0.0
    for j in range(n):
        floor = max(floor, rcond * A[j, j])
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > floor:
            return L, False
        L[j, j] = np.sqrt(s)
        inv = 1.0 / L[j, j]  # one division per column: divisions cost ~10× a multiply-add
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t * inv
    return L, True


@kernel
def forward_solve(L: np.ndarray, B: np.ndarray) -> np.ndarray:
    """X with L X = B (L lower triangular, B (n, m)), a whole row of X at a time (the inner loop then runs
    along contiguous memory)."""
    n, m = B.shape
    X = B.copy()
    for i in range(n):
        for k in range(i):
            a = L[i, k]
            for c in range(m):
                X[i, c] -= a * X[k, c]
        inv = 1.0 / L[i, i]
        for c in range(m):
            X[i, c] *= inv
    return X


@kernel
def back_solve(L: np.ndarray, B: np.ndarray) -> np.ndarray:
    """X with Lᵀ X = B (L lower triangular, B (n, m)), row by row as `forward_solve`."""
    n, m = B.shape
    X = B.copy()
    for i in range(n - 1, -1, -1):
        for k in range(i + 1, n):
            a = L[k, i]
            for c in range(m):
                X[i, c] -= a * X[k, c]
        inv = 1.0 / L[i, i]
        for c in range(m):
            X[i, c] *= inv
    return X


@kernel
def cho_solve(L: np.ndarray, B: np.ndarray) -> np.ndarray:
    """X with L Lᵀ X = B: forward, then back substitution."""
    return back_solve(L, forward_solve(L, B))


@kernel
def mat_vec(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A x in a plain loop: at these sizes (≤ 13) a BLAS call costs more than the arithmetic."""
    n, k = A.shape
    out = np.empty(n)
    for i in range(n):
        s = 0.0
        for c in range(k):
            s += A[i, c] * x[c]
        out[i] = s
    return out


@kernel
def dot(x: np.ndarray, y: np.ndarray) -> float:
    """x · y in a plain loop (see `mat_vec`)."""
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i] * y[i]
    return s


@kernel
def mat_mat(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A B in a plain loop (see `mat_vec`)."""
    n, k = A.shape
    m = B.shape[1]
    out = np.zeros((n, m))
    for i in range(n):
        for c in range(k):
            a = A[i, c]
            for j in range(m):
                out[i, j] += a * B[c, j]
    return out


@kernel
def a_bt(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A Bᵀ: every entry is a dot product of two contiguous rows."""
    n, k = A.shape
    m = B.shape[0]
    out = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            s = 0.0
            for c in range(k):
                s += A[i, c] * B[j, c]
            out[i, j] = s
    return out


@kernel
def spd_inverse(A: np.ndarray, rcond: float = 0.0) -> tuple[np.ndarray, bool]:
    """Inverse of a symmetric positive (semi)definite matrix, and whether it was numerically singular.

    Singular means a Cholesky pivot at or below `rcond` times the largest diagonal entry; then the result is
    the rank-aware pseudo-inverse: eigenvalues at or below `rcond` times the largest are treated as zero
    (a plain factorisation would accept pivots of 1e-14 and return entries of 1e13 built from round-off).
    All NaN if A is not finite, which the QP layer's input check catches."""
    if not np.isfinite(A).all():  # before the factorisation, which reads one triangle and lets inf through
        return np.full(A.shape, np.nan), True
    L, ok = cholesky(A, rcond)
    if ok:
        inv = cho_solve(L, np.eye(A.shape[0]))
        return 0.5 * (inv + inv.T), False
    return pseudo_inverse(A, rcond), True


@kernel
def pseudo_inverse(A: np.ndarray, rcond: float) -> np.ndarray:
    """Pseudo-inverse of a symmetric positive semidefinite matrix, eigenvalues at or below `rcond` times the
    largest (or not positive) treated as zero."""
    w, V = np.linalg.eigh(A)
    cutoff = max(rcond * w[-1], 0.0)
    inv = np.zeros(A.shape)
    for k in range(w.shape[0]):
        if w[k] > cutoff:
            inv += np.outer(V[:, k], V[:, k]) / w[k]
    return 0.5 * (inv + inv.T)
