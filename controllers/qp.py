"""A thin dense-QP layer over piqp: objectives and constraints as data, one checked solve.

    minimise ½ xᵀ P x + cᵀ x   subject to   G x ≤ h

piqp is an interior-point solver without warm start; at 13 variables `setup` + `solve` is as fast as
`update`. Its traps (DEPENDENCY_NOTES.md) are handled here once: every input is checked for shape and
finiteness before piqp sees it (a NaN bound would silently drop a safety row), and only the upper triangle
of P is read by piqp, so P is passed symmetric.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np
import piqp

from .jit import kernel


class Objective(NamedTuple):
    """½ xᵀ P x + cᵀ x."""

    P: np.ndarray
    c: np.ndarray


class Constraint(NamedTuple):
    """G x ≤ h, one or more rows."""

    G: np.ndarray
    h: np.ndarray


def least_squares(A: np.ndarray, b: np.ndarray, weight: float) -> Objective:
    """weight · ‖A x + b‖² as an Objective (constant dropped)."""
    return Objective(P=2.0 * weight * (A.T @ A), c=2.0 * weight * (A.T @ b))


class QpSolution(NamedTuple):
    """Outcome of one solve. `x` is None unless `solved`."""

    x: np.ndarray | None
    status: str  # piqp's status name, or "invalid_input" when the inputs were refused
    solved: bool
    solve_time_s: float  # input check + piqp setup + solve
    duals: np.ndarray | None  # (rows,) multipliers of G x ≤ h, ≥ 0
    started_at: float  # time.perf_counter() when the solve began (lets callers time their QP build)


class QpSolver:
    """Solves small dense QPs with piqp; one solver object per number of rows, reused."""

    def __init__(self, eps_abs: float = 1e-9, eps_rel: float = 1e-10, max_iter: int = 100) -> None:
        self._settings = (eps_abs, eps_rel, max_iter)
        self._solvers: dict[tuple[int, int], tuple[piqp.DenseSolver, np.ndarray]] = {}

    def configured_piqp(self) -> piqp.DenseSolver:
        """A bare piqp solver with this wrapper's settings (the benchmark's floor uses it too)."""
        solver = piqp.DenseSolver()
        eps_abs, eps_rel, max_iter = self._settings
        solver.settings.eps_abs = eps_abs
        solver.settings.eps_rel = eps_rel
        solver.settings.max_iter = max_iter
        return solver

    def _new_solver(self, n: int, m: int) -> tuple[piqp.DenseSolver, np.ndarray]:
        """A solver for n variables and m rows, and its lower bounds (−∞: the rows are one-sided)."""
        entry = self._solvers[(n, m)] = (self.configured_piqp(), np.full(m, -np.inf))
        return entry

    def solve(self, objective: Objective, constraints: list[Constraint]) -> QpSolution:
        """Minimise the objective subject to all constraint rows."""
        P, c = objective
        n = c.shape[0]
        G = np.vstack([con.G.reshape(-1, n) for con in constraints]) if constraints else np.zeros((0, n))
        h = np.concatenate([np.atleast_1d(con.h) for con in constraints]) if constraints else np.zeros(0)
        return self.solve_stacked(P, c, G, h)

    def solve_stacked(self, P: np.ndarray, c: np.ndarray, G: np.ndarray, h: np.ndarray,
                      finite: bool | None = None) -> QpSolution:  # fmt: skip
        """The same with the rows already stacked: P (n, n) symmetric, c (n,), G (m, n), h (m,). `finite` is
        the caller's own finiteness check of exactly these arrays (a compiled kernel that built them can
        do it for free); None: checked here."""
        start = time.perf_counter()
        n, m = c.shape[0], h.shape[0]
        if finite is None:
            finite = _all_finite(P, c, G, h)
        if not (finite and P.shape == (n, n) and G.shape == (m, n)):
            return QpSolution(None, "invalid_input", False, time.perf_counter() - start, None, start)
        solver, no_lower_bound = self._solvers.get((n, m)) or self._new_solver(n, m)
        # piqp reads column-major P and G: P is symmetric, so its transpose view is the same matrix.
        # Positional arguments (P, c, A, b, G, h_l, h_u): pybind11 parses keywords ~1 µs slower.
        if m:
            solver.setup(P.T, c, None, None, G if G.flags.f_contiguous else np.asfortranarray(G), no_lower_bound, h)
        else:
            solver.setup(P.T, c)
        status = solver.solve()
        if status != piqp.PIQP_SOLVED:
            name = status.name.removeprefix("PIQP_").lower()  # "max_iter_reached", "numerics", ...
            return QpSolution(None, name, False, time.perf_counter() - start, None, start)
        result = solver.result  # x and z_u are views into the solver's memory, overwritten by the next solve
        x, duals = result.x.copy(), result.z_u.copy() if m else None
        return QpSolution(x, "solved", True, time.perf_counter() - start, duals, start)


@kernel
def _all_finite(P: np.ndarray, c: np.ndarray, G: np.ndarray, h: np.ndarray) -> bool:
    return bool(np.isfinite(P).all() and np.isfinite(c).all() and np.isfinite(G).all() and np.isfinite(h).all())
