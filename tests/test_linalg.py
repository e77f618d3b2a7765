"""The kernels' small dense algebra against numpy, at the sizes the controllers use."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.linalg import a_bt, cho_solve, cholesky, mat_mat, mat_vec, spd_inverse
from controllers.sampling import largest_eigenvalue


@pytest.mark.parametrize("n", [6, 7, 13])
def test_cholesky_solve_and_inverse_match_numpy(n: int) -> None:
    rng = np.random.default_rng(n)
    for condition in (10.0, 1e6):
        Q = np.linalg.qr(rng.normal(size=(n, n)))[0]
        A = Q @ np.diag(np.geomspace(1.0, condition, n)) @ Q.T
        A = 0.5 * (A + A.T)
        L, ok = cholesky(A)
        assert ok and np.allclose(L, np.linalg.cholesky(A), rtol=1e-10, atol=1e-12)
        B = rng.normal(size=(n, 7))
        assert np.allclose(cho_solve(L, B), np.linalg.solve(A, B), rtol=1e-7, atol=1e-9)
        inv, singular = spd_inverse(A)
        assert not singular and np.allclose(inv @ A, np.eye(n), atol=1e-9 * condition)
    C, D = rng.normal(size=(n, 5)), rng.normal(size=(4, 5))
    assert np.allclose(a_bt(C, D), C @ D.T, rtol=1e-13, atol=1e-13)
    assert np.allclose(mat_mat(C, D.T), C @ D.T, rtol=1e-13, atol=1e-13)
    assert np.allclose(mat_vec(C, D[0]), C @ D[0], rtol=1e-13, atol=1e-13)


def test_largest_eigenvalue_matches_lapack() -> None:
    """Jacobi's λmax against numpy's eigvalsh on symmetric 6 × 6 matrices whose scales span 4 decades each way, as
    Λ⁻¹'s linear and angular blocks do (definite and indefinite), and on a diagonal one (no rotation at all)."""
    rng = np.random.default_rng(6)
    for k in range(300):
        B = rng.normal(size=(6, 6)) * np.geomspace(1e-4, 1e4, 6)[rng.permutation(6)]
        S = B @ B.T if k % 2 else B + B.T
        eig = np.linalg.eigvalsh(S)
        assert abs(largest_eigenvalue(S) - eig[-1]) <= 1e-13 * np.abs(eig).max()
    assert largest_eigenvalue(np.diag([3.0, -1.0, 7.0, 0.5, 2.0, 6.9])) == 7.0


def test_spd_inverse_flags_what_it_cannot_invert() -> None:
    """Indefinite: the pseudo-inverse, flagged. Not finite anywhere, even in the triangle the factorisation
    does not read: all NaN, flagged (the QP layer then refuses it)."""
    indefinite = np.diag([1.0, 2.0, 0.0, 3.0, 4.0, 5.0])
    inv, singular = spd_inverse(indefinite)
    assert singular and np.allclose(inv, np.linalg.pinv(indefinite))
    for bad in (np.diag([np.inf, 2, 2, 2, 2, 2.0]), np.where(np.eye(6, k=1) > 0, np.nan, np.eye(6))):
        inv, singular = spd_inverse(bad)
        assert singular and np.isnan(inv).all()


def test_spd_inverse_is_rank_aware() -> None:
    """J M⁻¹ Jᵀ next to a singularity: an eigenvalue of 1e-12 next to 1e3. A plain factorisation accepts the tiny
    pivot and returns entries of ~1e12; with a relative pivot tolerance the matrix is flagged and inverted on its
    numerical range, as numpy's pseudo-inverse with the same cut-off does."""
    rng = np.random.default_rng(4)
    Q = np.linalg.qr(rng.normal(size=(6, 6)))[0]
    A = Q @ np.diag([1e3, 1e2, 5.0, 1.0, 0.3, 1e-12]) @ Q.T
    A = 0.5 * (A + A.T)
    plain, singular = spd_inverse(A)
    assert not singular and np.abs(plain).max() > 1e11
    inv, singular = spd_inverse(A, 1e-9)
    assert singular and np.allclose(inv, np.linalg.pinv(A, rcond=1e-9, hermitian=True), rtol=1e-9, atol=1e-12)
    well, singular = spd_inverse(A + 1e-3 * np.eye(6), 1e-9)
    assert not singular and np.allclose(well @ (A + 1e-3 * np.eye(6)), np.eye(6), atol=1e-8)
