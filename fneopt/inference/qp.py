"""The weighted least-squares problem of force inference and its solvers.

``min sum_k w_k (x_k - t_k)^2`` subject to ``A x = b``, ``G x <= h``, ``lb <= x <= ub`` and, in 3D
with friction, the model's Coulomb cones. ``x`` holds the scaled contact forces of a
:class:`~fneopt.model.ForceModel` (``f / force_scale``), followed by one residual per balance row
when balance is soft (:func:`fit_problem`). OSQP solves it as a QP (fast path, its own polish),
Clarabel as a QP or SOCP (accurate path); :func:`polish` solves the KKT system of the constraints
active at an approximate optimum exactly.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from fneopt.model import ForceModel
from fneopt.solve.status import Status, translate

#: Inequalities within this (scaled) distance of active at the solver's point start the polish.
ACTIVE_TOL = 1e-6


@dataclass(frozen=True)
class FitProblem:
    """``min sum w (x - target)^2`` over the model's forces (and the balance residuals when soft).

    Attributes
    ----------
    model
        The force model; its variables are the first ``model.n_vars`` entries of ``x``.
    weights, target
        Diagonal weights and target of every variable (scaled units; residual targets are 0).
    A, b
        Equality rows: the model's balance rows (with ``-I`` on the residual columns when soft),
        then the open-network stress rows.
    soft_rows
        Indices of the model's equality rows whose residual is a variable (empty: exact balance).
    """

    model: ForceModel
    weights: np.ndarray
    target: np.ndarray
    A: sp.csr_matrix
    b: np.ndarray
    soft_rows: np.ndarray

    @property
    def n(self) -> int:
        return self.weights.size

    @property
    def n_extra(self) -> int:
        return self.n - self.model.n_vars

    def padded(self, M: sp.spmatrix) -> sp.csr_matrix:
        """``M`` (rows over the model's variables) with zero columns for the residuals."""
        return sp.hstack([M, sp.csr_matrix((M.shape[0], self.n_extra))], format="csr")

    @property
    def G(self) -> sp.csr_matrix:
        return self.padded(self.model.G)

    @property
    def lb(self) -> np.ndarray:
        return np.concatenate([self.model.lb, np.full(self.n_extra, -np.inf)])

    @property
    def ub(self) -> np.ndarray:
        return np.concatenate([self.model.ub, np.full(self.n_extra, np.inf)])

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """The balance residuals (scaled force units; zero length when balance is exact)."""
        return np.asarray(x[self.model.n_vars:])

    def violation(self, x: np.ndarray) -> float:
        """Largest violation of a constraint at ``x``, relative to the force scale.

        Exact balance is recomputed from the network (:meth:`ForceModel.verify`); soft balance
        checks that the residual variables are the network's imbalance (``A x = b``).
        """
        res = self.model.verify(np.asarray(x[:self.model.n_vars]))
        parts = [res.nonnegativity, res.coulomb, res.cone,
                 float(np.max(np.abs(self.A @ x - self.b), initial=0.0))]
        if not self.soft_rows.size:
            parts += [res.force_balance, res.torque_balance, res.stress]
        return max(parts)


def fit_problem(model: ForceModel, weights: np.ndarray, target: np.ndarray, S: sp.csr_matrix, s: np.ndarray,
                soft_weight: np.ndarray | None = None) -> FitProblem:
    """The fit over ``model`` with extra equality rows ``S x = s``.

    ``soft_weight`` (one per force or torque balance row of the model, scaled units) makes those
    rows soft: ``A_row x - r_row = b_row`` with ``soft_weight * r_row^2`` in the objective.
    """
    A, b = model.A_eq, model.b_eq
    soft = np.zeros(0, dtype=np.int64)
    if soft_weight is not None:
        soft = np.array([k for k, lab in enumerate(model.eq_labels) if lab.startswith(("force", "torque"))],
                        dtype=np.int64)
        if soft_weight.shape != soft.shape:
            raise ValueError(f"soft_weight has {soft_weight.size} entries for {soft.size} balance rows")
        E = sp.csr_matrix((-np.ones(soft.size), (soft, np.arange(soft.size))), shape=(A.shape[0], soft.size))
        A = sp.hstack([A, E], format="csr")
        S = sp.hstack([S, sp.csr_matrix((S.shape[0], soft.size))], format="csr")
        weights = np.concatenate([weights, soft_weight])
        target = np.concatenate([target, np.zeros(soft.size)])
    return FitProblem(model, np.asarray(weights, float), np.asarray(target, float),
                      sp.vstack([A, S], format="csr"), np.concatenate([b, s]), soft)


@dataclass(frozen=True)
class Fit:
    """A solver's answer: point, backend, translated and raw status, iterations, seconds, polish."""

    x: np.ndarray
    backend: str
    status: Status
    raw: str
    iterations: int
    seconds: float
    polished: str


def solve_osqp(problem: FitProblem, tol: float, max_iter: int = 200000) -> Fit:
    """OSQP with its own polish (the fast path; linear constraints only)."""
    import osqp

    from fneopt.solve.osqp_backend import STATUS_TABLE

    n = problem.n
    P = sp.diags(problem.weights, format="csc")
    q = -problem.weights * problem.target
    G = problem.G
    A = sp.vstack([problem.A, G, sp.identity(n, format="csr")], format="csc")
    lo = np.concatenate([problem.b, np.full(G.shape[0], -np.inf), problem.lb])
    hi = np.concatenate([problem.b, problem.model.h, problem.ub])
    solver = osqp.OSQP()
    solver.setup(P, q, A, lo, hi, verbose=False, eps_abs=tol, eps_rel=tol, polishing=True, polish_refine_iter=10,
                 max_iter=max_iter, eps_prim_inf=1e-12, eps_dual_inf=1e-12)
    start = time.perf_counter()
    res = solver.solve(raise_error=False)
    seconds = time.perf_counter() - start
    raw = str(res.info.status)
    x = np.array(res.x) if res.x is not None else np.zeros(0)
    polished = "osqp" if int(res.info.status_polish) == 1 else "none"
    return Fit(x, "osqp", translate(STATUS_TABLE, raw), raw, int(res.info.iter), seconds, polished)


def solve_clarabel(problem: FitProblem, tol: float) -> Fit:
    """Clarabel on the model's conic form (cones included), equality rows replaced by the problem's."""
    import clarabel

    from fneopt.solve.clarabel_backend import STATUS_TABLE, conic_form

    model = problem.model
    A_model, b_model, cone_list = conic_form(model)
    n_eq = model.A_eq.shape[0]
    rest = problem.padded(A_model[n_eq:])  # inequalities and cones over the forces only
    A = sp.vstack([problem.A, rest], format="csc")
    b = np.concatenate([problem.b, b_model[n_eq:]])
    kinds = {"zero": clarabel.ZeroConeT, "nonneg": clarabel.NonnegativeConeT, "soc": clarabel.SecondOrderConeT}
    cones = [clarabel.ZeroConeT(problem.A.shape[0])] + [kinds[kind](dim) for kind, dim in cone_list[1:]]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tol
    P = sp.diags(problem.weights, format="csc")
    start = time.perf_counter()
    sol = clarabel.DefaultSolver(P, -problem.weights * problem.target, A, b, cones, settings).solve()
    seconds = time.perf_counter() - start
    raw = str(sol.status)
    return Fit(np.array(sol.x), "clarabel", translate(STATUS_TABLE, raw), raw, int(sol.iterations), seconds, "none")


def polish(problem: FitProblem, x: np.ndarray, rounds: int = 30) -> np.ndarray | None:
    """Active-set polish of an approximate optimum (linear constraints only).

    Starting from the inequalities active at ``x`` (fn within :data:`ACTIVE_TOL` of 0, Coulomb
    rows within it of their limit), the KKT system of the objective with the equality rows and the
    active rows as equalities is solved by a regularised sparse LU with iterative refinement;
    violated rows are added and rows whose multipliers have the wrong sign dropped, for up to
    ``rounds`` rounds. Returns the point once it satisfies every inequality and every active
    multiplier has the sign of optimality (it is then the optimum), else ``None``.
    """
    model = problem.model
    if model.has_cones:
        return None
    n, m = problem.n, model.n_contacts
    # every inequality as a row of R x <= r: the Coulomb rows, then -fn <= 0
    R = sp.vstack([problem.G, -sp.identity(n, format="csr")[:m]], format="csr")
    r = np.concatenate([model.h, np.zeros(m)])
    active = R @ x - r >= -ACTIVE_TOL
    for _ in range(rounds):
        solved = _kkt(problem, R[active], r[active])
        if solved is None:
            return None
        xp, lam = solved
        slack = R @ xp - r
        violated = ~active & (slack > 1e-12)
        scale = max(1.0, float(np.max(np.abs(lam), initial=0.0)))
        wrong = np.zeros_like(active)
        wrong[np.flatnonzero(active)] = lam < -1e-9 * scale
        if not violated.any() and not wrong.any():
            return xp
        active = (active & ~wrong) | violated
    return None


def _kkt(problem: FitProblem, R: sp.csr_matrix, r: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Solve min sum w (x - t)^2 s.t. A x = b, R x = r; the multipliers of the R rows (>= 0 at an optimum)."""
    from scipy.sparse.linalg import splu

    n = problem.n
    C = sp.vstack([problem.A, R], format="csc")
    d = np.concatenate([problem.b, r])
    k = C.shape[0]
    w = problem.weights / float(np.max(problem.weights))  # the optimum does not depend on the objective's scale
    K = sp.bmat([[sp.diags(w), C.T], [C, None]], format="csc")
    K_reg = (K - sp.block_diag([sp.csc_matrix((n, n)), 1e-11 * sp.identity(k)], format="csc")).tocsc()
    rhs = np.concatenate([w * problem.target, d])
    try:
        lu = splu(K_reg)
    except RuntimeError:
        return None
    sol = lu.solve(rhs)
    for _ in range(50):
        res = rhs - K @ sol
        if np.max(np.abs(res)) <= 1e-14 * max(1.0, float(np.max(np.abs(rhs)))):
            break
        sol = sol + lu.solve(res)
    # stationarity W (x - t) + C^T lam = 0 with lam >= 0 on rows R x <= r
    return sol[:n], sol[n + problem.A.shape[0]:]
