"""A thin dense-QP layer over piqp: objectives and constraints as data, one checked solve.

    minimise ½ xᵀ P x + cᵀ x   subject to   G x ≤ h

piqp is an interior-point solver without warm start; at 13 variables `setup` + `solve` is as fast as
`update`. Its traps (DEPENDENCY_NOTES.md) are handled here once: every input is checked for shape and
finiteness before piqp sees it (a NaN bound would silently drop a safety row), and only the upper triangle
of P is read by piqp, so P is passed symmetric.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import piqp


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


@dataclass(frozen=True, slots=True)
class QpSolution:
    """Outcome of one solve. `x` is None unless `solved`."""

    x: np.ndarray | None
    status: str  # piqp's status name, or "invalid_input" when the inputs were refused
    solved: bool
    iterations: int
    solve_time_s: float
    duals: np.ndarray | None  # (rows,) multipliers of G x ≤ h, ≥ 0


class QpSolver:
    """Solves small dense QPs with piqp; one solver object per number of rows, reused."""

    def __init__(self, eps_abs: float = 1e-9, eps_rel: float = 1e-10, max_iter: int = 100) -> None:
        self._settings = (eps_abs, eps_rel, max_iter)
        self._solvers: dict[tuple[int, int], piqp.DenseSolver] = {}
        self.eps_abs = eps_abs

    def _solver(self, n: int, m: int) -> piqp.DenseSolver:
        solver = self._solvers.get((n, m))
        if solver is None:
            solver = piqp.DenseSolver()
            eps_abs, eps_rel, max_iter = self._settings
            solver.settings.eps_abs = eps_abs
            solver.settings.eps_rel = eps_rel
            solver.settings.max_iter = max_iter
            self._solvers[(n, m)] = solver
        return solver

    def solve(self, objective: Objective, constraints: list[Constraint]) -> QpSolution:
        """Minimise the objective subject to all constraint rows."""
        start = time.perf_counter()
        P, c = objective
        n = c.shape[0]
        G = np.vstack([con.G.reshape(-1, n) for con in constraints]) if constraints else np.zeros((0, n))
        h = np.concatenate([np.atleast_1d(con.h) for con in constraints]) if constraints else np.zeros(0)
        if not _valid(P, c, G, h, n):
            return QpSolution(None, "invalid_input", False, 0, time.perf_counter() - start, None)
        solver = self._solver(n, G.shape[0])
        if G.shape[0]:
            solver.setup(
                np.asfortranarray(P), c, G=np.asfortranarray(G), h_l=np.full(G.shape[0], -np.inf), h_u=h
            )
        else:
            solver.setup(np.asfortranarray(P), c)
        status = solver.solve()
        solved = status == piqp.PIQP_SOLVED
        result = solver.result
        x = np.array(result.x) if solved and np.all(np.isfinite(result.x)) else None
        return QpSolution(
            x=x,
            status=status.name.removeprefix("PIQP_").lower(),
            solved=x is not None,
            iterations=int(result.info.iter),
            solve_time_s=time.perf_counter() - start,
            duals=np.array(result.z_u) if x is not None and G.shape[0] else None,
        )


def _valid(P: np.ndarray, c: np.ndarray, G: np.ndarray, h: np.ndarray, n: int) -> bool:
    return (
        P.shape == (n, n)
        and c.shape == (n,)
        and G.shape == (h.shape[0], n)
        and bool(np.isfinite(P).all() and np.isfinite(c).all() and np.isfinite(G).all() and np.isfinite(h).all())
    )
