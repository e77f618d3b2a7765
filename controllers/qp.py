"""A thin dense-QP layer over piqp: objectives and constraints as data, one checked solve.

    minimise ½ xᵀ P x + cᵀ x   subject to   G x ≤ h

The controllers' QPs are least-squares problems, min ‖A x + b‖² s.t. G x ≤ h, and reach piqp whitened
(`whiten`): with AᵀA = L Lᵀ and y = Lᵀ x the objective becomes ½‖y‖² + ĉᵀ y and each row of G L⁻ᵀ is scaled
to unit norm. The solver then sees an identity Hessian whatever the units and the conditioning of the task
inertia Λ (whose linear and angular parts differ by ~4 orders of magnitude): on the raw data piqp's Ruiz
equilibration stalled well-posed problems at max_iter (DEPENDENCY_NOTES). When the unconstrained minimiser
x₀ = −(AᵀA)⁻¹Aᵀb already satisfies every row it is the solution, and no solve is needed.

In whitened form the QP is the projection of y₀ = −ĉ onto the rows, and with a handful binding (the usual
barrier tick) `project` solves it exactly in a few µs by an active set on its dual; piqp (~45 µs a call here)
takes the rest: dependent or conflicting rows, the soft fallback, and any problem given as P, c, G, h.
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
from .linalg import a_bt, back_solve, cholesky, forward_solve, mat_vec


class Objective(NamedTuple):
    """½ xᵀ P x + cᵀ x."""

    P: np.ndarray
    c: np.ndarray


class Constraint(NamedTuple):
    """G x ≤ h, one or more rows."""

    G: np.ndarray
    h: np.ndarray


class Whitened(NamedTuple):
    """A least-squares QP in whitened form (see the module docstring); x = L⁻ᵀ y."""

    L: np.ndarray  # (n, n) lower Cholesky factor of AᵀA
    x0: np.ndarray  # (n,) unconstrained minimiser
    violated: np.ndarray  # (m,) bool: the rows x₀ violates (none: x₀ is the solution)
    working: np.ndarray  # (m,) bool: the rows piqp sees first: those violated and those the caller always wants
    G: np.ndarray  # (m, n) G L⁻ᵀ, unit rows, column-major (as piqp reads it)
    h: np.ndarray  # (m,) h scaled alike
    c: np.ndarray  # (n,) L⁻¹ Aᵀ b
    finite: bool  # all of it is finite and AᵀA is positive definite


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
        # The controllers hand piqp whitened problems (identity Hessian, unit rows): already equilibrated, so its
        # Ruiz iterations would only cost time (~4 µs).
        solver.settings.preconditioner_iter = 0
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

    def solve_least_squares(self, w: Whitened, projection: bool = True) -> QpSolution:
        """min ‖A x + b‖² s.t. G x ≤ h from its whitened form; `x` is in the original variables.

        First the projection's own active set (`project`, compiled, a few µs: the most violated row joins until
        none is), whose answer it certifies by the KKT conditions. Where it cannot (dependent or conflicting
        rows), piqp, also active-set style and exact: piqp first sees only the working rows (those x₀ violates,
        and those the builder marked as likely to bind); if its solution breaks another row, that row joins and
        it solves again (a solution of fewer rows that satisfies them all is optimal). Most rows (the joint
        ranges far from their limits) never reach a solver. With every row slack, x₀ is returned with zero
        multipliers and no solver call (status "solved"). `projection=False` goes to piqp at once (`warm_up`)."""
        start = time.perf_counter()
        if not w.finite:
            return self.solve_stacked(_IDENTITY[w.c.shape[0]], w.c, w.G, w.h, finite=False)._replace(started_at=start)
        if projection:
            ok, x, duals = projected(w.L, w.x0, w.violated, w.G, w.h, w.c, PROJECTION_TOL)
            if ok:
                return QpSolution(x, "solved", True, time.perf_counter() - start, duals, start)
        n = w.c.shape[0]
        working = w.working
        while True:
            G, h = _rows(w.G, w.h, working)
            solver, no_lower_bound = self._solvers.get((n, h.shape[0])) or self._new_solver(n, h.shape[0])
            solver.setup(_IDENTITY[n], w.c, None, None, G, no_lower_bound, h)  # positional: see solve_stacked
            status = solver.solve()
            if status != piqp.PIQP_SOLVED:
                return QpSolution(None, _status_name(status), False, time.perf_counter() - start, None, start)
            result = solver.result
            x, duals, working, broken = _finish(w.L, w.G, w.h, working, result.x, result.z_u)
            if not broken:
                return QpSolution(x, "solved", True, time.perf_counter() - start, duals, start)

    def solve_soft(self, w: Whitened, penalties: np.ndarray) -> QpSolution:
        """The same problem with each row j of penalties_j > 0 softened: G_j x ≤ h_j + s_j, s_j ≥ 0, at the cost
        penalties_j s_j + ½ s_j² (whitened units). Exact where it can be: a row whose multiplier in the hard problem
        is below its penalty is kept exactly, so with every row satisfiable this is the hard problem's solution.
        Where the rows conflict it finds the least costly violation, and it is feasible whenever the hard rows
        (penalty 0) are. `duals` are those of the original rows."""
        start = time.perf_counter()
        if not w.finite:
            return self.solve_stacked(_IDENTITY[w.c.shape[0]], w.c, w.G, w.h, finite=False)._replace(started_at=start)
        n = w.c.shape[0]
        P, c, G, h = _softened(w.G, w.h, w.c, penalties)
        sol = self.solve_stacked(P, c, G, h, finite=True)
        if not sol.solved:
            return sol._replace(started_at=start)
        return sol._replace(x=unwhiten(w.L, sol.x[:n]), duals=sol.duals[: w.h.shape[0]], started_at=start,
                            solve_time_s=time.perf_counter() - start)  # fmt: skip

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
            return QpSolution(None, _status_name(status), False, time.perf_counter() - start, None, start)
        result = solver.result  # x and z_u are views into the solver's memory, overwritten by the next solve
        x, duals = result.x.copy(), result.z_u.copy() if m else None
        return QpSolution(x, "solved", True, time.perf_counter() - start, duals, start)


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernels of piqp's path, which a tick reaches only where the
    projection declines: piqp on the working rows, the soft fallback on rows that conflict, and a problem given
    as P, c, G, h."""
    solver, b, none = QpSolver(), np.array([1.0, 1.0]), np.zeros(2, dtype=np.bool_)
    rows = np.eye(2)
    solver.solve_least_squares(whiten(np.eye(2), b, rows, np.array([-2.0, 0.0]), none), projection=False)
    conflicting = np.array([[1.0, 0.0], [-1.0, 0.0]])  # x₀ ≤ −2 and x₀ ≥ 2
    solver.solve_soft(whiten(np.eye(2), b, conflicting, np.array([-2.0, -2.0]), none), np.ones(2))
    solver.solve_stacked(np.eye(2), b, rows, np.zeros(2))


_IDENTITY = {n: np.eye(n) for n in range(1, 32)}
PROJECTION_TOL = 1e-10  # `project`'s feasibility tolerance per unit row (whitened units; piqp's eps_abs is 1e-9)
WHITENED_BOUND_CAP = 1e6  # a unit row's bound, in units of 1 + the unconstrained solution's size, is capped there (`whiten`)


def _status_name(status: piqp.Status) -> str:
    """piqp's status as the QpSolution reports it: "max_iter_reached", "primal_infeasible", "numerics", ..."""
    return status.name.removeprefix("PIQP_").lower()


@kernel
def whiten(A, b, G, h, always):  # noqa: ANN001, ANN201
    """The `Whitened` form of min ‖A x + b‖² s.t. G x ≤ h (A (k, n) of full column rank, G (m, n)); `always` (m,)
    marks the rows to put in the solver's first working set even when x₀ satisfies them."""
    n, m = A.shape[1], G.shape[0]
    At = np.ascontiguousarray(A.T)
    L, ok = cholesky(a_bt(At, At))
    Atb = np.empty((n, 1))
    Atb[:, 0] = mat_vec(At, b)
    c = forward_solve(L, Atb)
    x0 = -back_solve(L, c)[:, 0]
    Gt = forward_solve(L, np.ascontiguousarray(G.T))  # (G L⁻ᵀ)ᵀ = L⁻¹ Gᵀ
    h_out = h.copy()
    violated = np.zeros(m, dtype=np.bool_)
    # A unit row whose bound lies this far out binds only at a decision of that size (torques of ~1e6 times the
    # nominal): the bound is capped there. A joint-speed row of a joint at rest (v_i ~ 1e-17 by symmetry, as on
    # the Panda's paper goal) whitens to a bound of ~1e18, and piqp then stalled at max_iter on such problems.
    cap = 0.0
    for i in range(n):
        cap = max(cap, abs(c[i, 0]))
    cap = WHITENED_BOUND_CAP * (1.0 + cap)
    for j in range(m):
        g = 0.0
        for i in range(n):
            g += G[j, i] * x0[i]
        violated[j] = g > h[j] + 1e-12 * (1.0 + abs(h[j]))
        norm = 0.0
        for i in range(n):
            norm += Gt[i, j] * Gt[i, j]
        if norm > 0.0:
            inv = 1.0 / np.sqrt(norm)
            for i in range(n):
                Gt[i, j] *= inv
            h_out[j] *= inv
        h_out[j] = min(h_out[j], cap)
    finite = ok and np.isfinite(Gt).all() and np.isfinite(h_out).all() and np.isfinite(c).all()
    return Whitened(L, x0, violated, violated | always, Gt.T, h_out, c[:, 0], finite)


@kernel
def _softened(G, h, c, penalties):  # noqa: ANN001, ANN201
    """The whitened problem in (y, s): P = I, c = (c, penalties of the soft rows), rows G y − s ≤ h and −s ≤ 0."""
    m, n = G.shape
    soft = np.flatnonzero(penalties > 0.0)
    k = soft.shape[0]
    P = np.eye(n + k)
    c_out = np.empty(n + k)
    c_out[:n] = c
    G_out = np.zeros((m + k, n + k))
    h_out = np.zeros(m + k)
    G_out[:m, :n] = G
    h_out[:m] = h
    for r, j in enumerate(soft):
        c_out[n + r] = penalties[j]
        G_out[j, n + r] = -1.0
        G_out[m + r, n + r] = -1.0
    return P, c_out, np.asfortranarray(G_out), h_out


@kernel
def priced_out(duals, penalties):  # noqa: ANN001, ANN201
    """Whether the hard solution with these multipliers is not the soft problem's (`QpSolver.solve_soft`): a
    row j of penalties_j > 0 whose multiplier exceeds penalties_j is cheaper to violate than to keep."""
    for j in range(duals.shape[0]):
        if penalties[j] > 0.0 and duals[j] > penalties[j]:
            return True
    return False


@kernel
def _rows(G, h, working):  # noqa: ANN001, ANN201
    """The working rows of G (column-major, as piqp reads them) and of h."""
    idx = np.flatnonzero(working)
    Gw = np.empty((G.shape[1], idx.shape[0])).T  # column-major (k, n)
    hw = np.empty(idx.shape[0])
    for r, j in enumerate(idx):
        Gw[r] = G[j]
        hw[r] = h[j]
    return Gw, hw


@kernel
def _finish(L, G, h, working, y, z):  # noqa: ANN001, ANN201
    """From piqp's y (whitened) and multipliers z of the working rows: x = L⁻ᵀ y, the multipliers of all rows,
    the working set grown by the rows y breaks, and whether there were any (then solve again)."""
    m, n = G.shape
    grown = working.copy()
    duals = np.zeros(m)
    broken = False
    r = 0
    for j in range(m):
        if working[j]:
            duals[j] = z[r]
            r += 1
        else:
            g = 0.0
            for i in range(n):
                g += G[j, i] * y[i]
            if g > h[j] + 1e-9:
                grown[j] = True
                broken = True
    return unwhiten(L, y), duals, grown, broken


@kernel
def projected(L, x0, violated, G, h, c, tol):  # noqa: ANN001, ANN201
    """`solve_least_squares`' compiled part in one call: x₀ with zero multipliers when it violates no row, else
    `project`'s answer unwhitened; ok False where `project` cannot certify it (then piqp)."""
    m, n = G.shape
    if not violated.any():
        return True, x0, np.zeros(m)
    ok, y, duals = project(G, h, c, tol, n)
    return ok, unwhiten(L, y) if ok else y, duals


@kernel
def unwhiten(L, y):  # noqa: ANN001, ANN201
    """x = L⁻ᵀ y."""
    Y = np.empty((y.shape[0], 1))
    Y[:, 0] = y
    return back_solve(L, Y)[:, 0]


@kernel
def _all_finite(P: np.ndarray, c: np.ndarray, G: np.ndarray, h: np.ndarray) -> bool:
    return bool(np.isfinite(P).all() and np.isfinite(c).all() and np.isfinite(G).all() and np.isfinite(h).all())


@kernel
def project(G, h, c, tol, max_rows):  # noqa: ANN001, ANN201
    """The whitened QP min ½‖y‖² + cᵀy s.t. G y ≤ h (unit rows) as the projection of y₀ = −c onto the rows,
    by Lawson and Hanson's active set on its dual, min ½‖Gᵀλ + c‖² + hᵀλ over λ ≥ 0 (whose negative gradient
    is G y − h, each row's violation at y = −c − Gᵀλ): the most violated row joins, the rows that bind are
    solved exactly, a multiplier that would turn negative leaves. Returns (ok, y, λ for every row). ok is
    False, and the caller solves with piqp, where this cannot certify the optimum: a singular set of binding
    rows (dependent rows, or rows that conflict: the dual is then unbounded), or more than `max_rows` binding.
    When ok, y satisfies every row within `tol`, λ ≥ 0 and λ_j > 0 only on rows that hold with equality (within
    100 `tol`: checked, not assumed, since near-dependent binding rows make the equality solve inaccurate):
    the KKT conditions of the convex QP, so y is its solution."""
    m, n = G.shape
    lam = np.zeros(m)
    y = -c.copy()
    active = np.empty(max_rows, dtype=np.int64)
    k = 0
    for _ in range(3 * m + 3):
        worst, t = tol, -1  # the most violated row outside the active set
        for j in range(m):
            g = -h[j]
            for i in range(n):
                g += G[j, i] * y[i]
            if lam[j] > 0.0:
                if abs(g) > 100.0 * tol:  # a binding row the equality solve did not meet: ill-conditioned
                    return False, y, lam
            elif g > worst:
                worst, t = g, j
        if t < 0:
            return True, y, lam
        if k == max_rows:
            return False, y, lam
        active[k] = t
        k += 1
        entering = True
        while True:  # solve the active rows with equality; step back where a multiplier would go negative
            H = np.empty((k, k))
            b = np.empty((k, 1))
            for r in range(k):
                jr = active[r]
                b[r, 0] = -h[jr]
                for i in range(n):
                    b[r, 0] -= G[jr, i] * c[i]
                for s in range(r + 1):
                    js = active[s]
                    d = 0.0
                    for i in range(n):
                        d += G[jr, i] * G[js, i]
                    H[r, s] = d
                    H[s, r] = d
            L, ok = cholesky(H, 1e-10)
            if not ok:
                return False, y, lam
            z = back_solve(L, forward_solve(L, b))[:, 0]
            if entering and not z[k - 1] > 0.0:  # in exact arithmetic the entering row's multiplier is positive
                return False, y, lam
            entering = False
            alpha = 1.0
            for r in range(k):
                if z[r] <= 0.0:
                    old = lam[active[r]]
                    alpha = min(alpha, old / (old - z[r]))
            for r in range(k):
                lam[active[r]] += alpha * (z[r] - lam[active[r]])
            if alpha >= 1.0:
                break
            kept = 0  # rows whose multiplier reached zero leave the active set
            for r in range(k):
                if lam[active[r]] > 1e-14:
                    active[kept] = active[r]
                    kept += 1
                else:
                    lam[active[r]] = 0.0
            k = kept
            if k == 0:
                break
        for i in range(n):  # y = −c − Gᵀλ over the active rows
            y[i] = -c[i]
        for r in range(k):
            jr = active[r]
            for i in range(n):
                y[i] -= G[jr, i] * lam[jr]
    return False, y, lam
