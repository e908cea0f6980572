"""HiGHS (highspy): one model, many objectives, each re-solve hot-started from the last basis.

After a cost change the previous basis stays primal feasible, so primal simplex can continue
from it (measured 7x on FVA-like LPs); here dual was faster on LPs with many
inequality rows, so the re-solve strategy is an option (``SolverOptions.simplex``).
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from fneopt.errors import ModelError, UnsupportedProblemError
from fneopt.model import ForceModel
from fneopt.solve.base import Backend, Outcome, Session, SolverOptions
from fneopt.solve.status import Status, translate

#: HighsModelStatus name -> Status
STATUS_TABLE: dict[str, Status] = {
    "kOptimal": Status.OPTIMAL,
    "kInfeasible": Status.INFEASIBLE,
    "kUnbounded": Status.UNBOUNDED,
    "kUnboundedOrInfeasible": Status.UNKNOWN,
    "kIterationLimit": Status.ITERATION_LIMIT,
    "kTimeLimit": Status.TIME_LIMIT,
    "kSolveError": Status.NUMERICAL_ERROR,
    "kPostsolveError": Status.NUMERICAL_ERROR,
    "kPresolveError": Status.NUMERICAL_ERROR,
    "kModelError": Status.NUMERICAL_ERROR,
    "kLoadError": Status.NUMERICAL_ERROR,
    "kMemoryLimit": Status.NUMERICAL_ERROR,
    "kModelEmpty": Status.OPTIMAL,
    "kNotset": Status.UNKNOWN,
    "kUnknown": Status.UNKNOWN,
    "kInterrupt": Status.UNKNOWN,
    "kHighsInterrupt": Status.UNKNOWN,
    "kObjectiveBound": Status.UNKNOWN,
    "kObjectiveTarget": Status.UNKNOWN,
    "kSolutionLimit": Status.UNKNOWN,
}

PRIMAL_SIMPLEX = 4
DUAL_SIMPLEX = 1
#: HiGHS's own multipliers are recomputed from the basis when its wrong-signed reduced costs sum beyond this
#: (scaled): they are dual feasible only to its tolerance (1e-10), which the certificate pays times the
#: force bound of every such contact (2e-6 <f> at 22420 contacts; the basis's own: ~1e-12 where it is optimal)
BASIS_DUALS_FROM = 1e-13
#: at most this many floating-point simplex pivots on that basis when some reduced cost is still of the wrong sign
#: (HiGHS stops at its 1e-10 tolerance: 3-14 pivots took a 22420-contact vertex from 2e-6 to 2e-11 <f>, but a
#: vertex with 58 wrong signs after its basis solve needed 100-400, ~45 ms each at that size)
MAX_EXACT_PIVOTS = 1000
#: smallest entry of the entering column (in the basis) that may leave the basis
PIVOT_TOLERANCE = 1e-7


def _new_quiet_highs():
    """A Highs object with logging off; the banner HiGHS prints on first construction goes to /dev/null.

    The banner is written straight to file descriptor 1, which would corrupt ``--json`` output.
    """
    import highspy

    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        h = highspy.Highs()
        h.setOptionValue("output_flag", False)
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)
    return h


class HighsSession(Session):
    backend = "highs"
    #: hot-started simplex: an 'optimal' whose multipliers are not dual feasible (1e-6) or whose dual
    #: objective differs from the primal one by more than this (relative) is refused, for the caller to
    #: re-solve cold (HiGHS issues 3194, 3294). The certified gap itself is reported, not enforced: for
    #: correct vertices it grows with size (~1e-11 relative at 672 variables, 1e-9 at 5581, 4e-5 at
    #: 22420), the box times the solver's own dual tolerance. Cold solves (lp_method="ipm") report only.
    gap_tolerance = 1e-8

    def __init__(self, model: ForceModel, options: SolverOptions):
        super().__init__(model, options)
        if options.simplex not in ("auto", "dual", "primal"):
            raise ModelError(f"simplex must be 'auto', 'dual' or 'primal', got {options.simplex!r}")
        if options.lp_method not in ("simplex", "ipm"):
            raise ModelError(f"lp_method must be 'simplex' or 'ipm', got {options.lp_method!r}")
        primal = options.simplex == "primal" or (options.simplex == "auto" and model.G.shape[0] == 0)
        self._resolve_strategy = PRIMAL_SIMPLEX if primal else DUAL_SIMPLEX
        import highspy

        h = _new_quiet_highs()
        h.setOptionValue("threads", 1)
        if options.lp_method == "ipm":
            self.gap_tolerance = float("inf")
            # IPX from scratch on every run, then crossover: a vertex and a basis, as exact as simplex
            h.setOptionValue("solver", "ipm")
            h.setOptionValue("run_crossover", "on")
        if np.isfinite(options.time_limit):
            h.setOptionValue("time_limit", float(options.time_limit))
        A = sp.vstack([model.A_eq, model.G], format="csc")
        lp = highspy.HighsLp()
        lp.num_col_ = model.n_vars
        lp.num_row_ = A.shape[0]
        lp.col_cost_ = np.zeros(model.n_vars)
        inf = highspy.kHighsInf
        lp.col_lower_ = np.where(np.isfinite(model.lb), model.lb, -inf)
        lp.col_upper_ = np.where(np.isfinite(model.ub), model.ub, inf)
        lp.row_lower_ = np.concatenate([model.b_eq, np.full(model.G.shape[0], -inf)])
        lp.row_upper_ = np.concatenate([model.b_eq, model.h])
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = A.indptr.astype(np.int32)
        lp.a_matrix_.index_ = A.indices.astype(np.int32)
        lp.a_matrix_.value_ = A.data.astype(float)
        h.passModel(lp)
        self._h = h
        self._highspy = highspy
        self._solved_once = False
        self._n_eq = model.A_eq.shape[0]

    def minimize(self, c: np.ndarray) -> Outcome:
        h = self._h
        n = self.model.n_vars
        h.changeColsCost(n, np.arange(n, dtype=np.int32), np.asarray(c, dtype=float))
        start = time.perf_counter()
        h.run()
        if not self._solved_once and self.options.lp_method == "simplex":
            h.setOptionValue("simplex_strategy", self._resolve_strategy)
            self._solved_once = True
        raw = h.getModelStatus().name
        status = translate(STATUS_TABLE, raw)
        seconds = time.perf_counter() - start
        info = h.getInfo()
        iters = int(info.simplex_iteration_count) + int(info.ipm_iteration_count) + int(info.crossover_iteration_count)
        if status is Status.OPTIMAL:
            solution = h.getSolution()
            x = np.array(solution.col_value)
            # HiGHS row duals price the rows of min c @ x; the certificate of max (-c) @ x uses their negatives
            duals = -np.asarray(solution.row_dual, dtype=float) if solution.dual_valid else None
            if duals is not None and self.model.G.shape[0] == 0:
                duals = self._basis_duals(np.asarray(c, dtype=float), duals)
            return Outcome(status, raw, x, float(h.getInfo().objective_function_value), iters, seconds,
                           dual_eq=None if duals is None else duals[: self._n_eq],
                           dual_ineq=None if duals is None else duals[self._n_eq:])
        farkas = None
        if status is Status.INFEASIBLE:
            try:
                _, has_ray, ray = h.getDualRay()
                if has_ray:
                    farkas = np.asarray(ray)[: self._n_eq]
            except Exception:  # noqa: BLE001 - the certificate is a courtesy for the message
                farkas = None
        return Outcome(status, raw, None, float("nan"), iters, seconds, farkas)

    def _basis_duals(self, c: np.ndarray, duals: np.ndarray) -> np.ndarray:
        """Multipliers ``y`` of ``max -c x`` solved from the basis, ``B^T y = -c_B`` (one sparse LU, refined),
        when they are more nearly dual feasible than HiGHS's ``duals`` (equality rows only; basic rows
        enter as their slack columns, so a dependent row keeps a zero multiplier)."""

        def wrong_sign(y: np.ndarray) -> float:
            """The sum of wrong-signed reduced costs: the certificate pays each times its column's bound."""
            reduced = np.asarray(self.model.A_eq.T @ y).ravel() + c  # >= 0 on columns at a finite lower bound
            free = ~np.isfinite(self.model.lb)
            return float(np.sum(np.maximum(-reduced[~free], 0.0)) + np.sum(np.abs(reduced[free])))

        before = wrong_sign(duals)
        found = self.basis_matrix() if before > BASIS_DUALS_FROM else None
        if found is None:
            return duals
        cols, rows, B = found
        A = self.model.A_eq.tocsc()
        rhs = -np.concatenate([c[cols], np.zeros(rows.size)])
        try:
            lu = spla.splu(B)
        except RuntimeError:  # a singular basis matrix (HiGHS's would not be): keep its multipliers
            return duals
        y = lu.solve(rhs, trans="T")
        for _ in range(2):
            y = y + lu.solve(rhs - B.T @ y, trans="T")
        if not np.all(np.isfinite(y)):
            return duals
        after = wrong_sign(y)
        plain = np.all(self.model.lb == 0) and np.all(np.isinf(self.model.ub))
        if plain and after > BASIS_DUALS_FROM:
            pivoted = _exact_pivots(A, self.model.b_eq, c, np.concatenate([cols, A.shape[1] + rows]), rhs, lu)
            pivoted_sign = wrong_sign(pivoted)
            y, after = (pivoted, pivoted_sign) if pivoted_sign < after else (y, after)
        return y if after < before else duals

    def basis_matrix(self) -> tuple[np.ndarray, np.ndarray, sp.csc_matrix] | None:
        """The last solve's basis over the equality rows: basic columns, basic rows (as their slack columns)
        and the square matrix ``[A_eq[:, cols], I[:, rows]]``; None without a valid square basis."""
        basis = self._h.getBasis()
        if not basis.valid:
            return None
        basic = int(self._highspy.HighsBasisStatus.kBasic)
        cols = np.flatnonzero(np.array([int(v) for v in basis.col_status]) == basic)
        rows = np.flatnonzero(np.array([int(v) for v in basis.row_status][: self._n_eq]) == basic)
        A = self.model.A_eq.tocsc()
        B = sp.hstack([A[:, cols], sp.identity(A.shape[0], format="csc")[:, rows]], format="csc")
        return (cols, rows, B) if B.shape[0] == B.shape[1] else None

    def face(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The optimal face of the last solve, from its basis: rows of ``G`` and columns at their bound.

        Nonbasic rows of ``G`` hold with equality at the vertex, nonbasic columns sit at a bound;
        with the equality rows they fix the vertex. None without a valid basis.
        """
        basis = self._h.getBasis()
        if not basis.valid:
            return None
        rows = np.array([int(v) for v in basis.row_status[self._n_eq:]], dtype=np.int64)
        cols = np.array([int(v) for v in basis.col_status], dtype=np.int64)
        basic = int(self._highspy.HighsBasisStatus.kBasic)
        return np.flatnonzero(rows != basic), np.flatnonzero((cols != basic) & np.isfinite(self.model.lb))

    def change_bounds(self, cols: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> None:
        """Change the bounds of columns in place (``inf`` where unbounded); the basis is kept for the next hot start."""
        cols = np.atleast_1d(np.asarray(cols, dtype=np.int32))
        inf = self._highspy.kHighsInf
        lo = np.broadcast_to(np.asarray(lower, dtype=float), cols.shape)
        hi = np.broadcast_to(np.asarray(upper, dtype=float), cols.shape)
        self._h.changeColsBounds(cols.size, cols, np.where(np.isfinite(lo), lo, -inf), np.where(np.isfinite(hi), hi, inf))

    def change_coefficients(self, rows: np.ndarray, col: int, values: np.ndarray) -> None:
        """Change matrix entries of one column in place; the basis is kept for the next hot start."""
        for r, v in zip(rows, values):
            self._h.changeCoeff(int(r), int(col), float(v))

    def reset(self) -> None:
        """Forget the basis: the next solve is cold (used to re-check a doubtful hot start)."""
        self._h.clearSolver()
        self._h.setOptionValue("simplex_strategy", 0)
        self._solved_once = False


def _exact_pivots(A: sp.csc_matrix, b: np.ndarray, c: np.ndarray, basis: np.ndarray, cost: np.ndarray, lu
                  ) -> np.ndarray:
    """Primal simplex pivots of ``min c x, A x = b, x >= 0`` from an optimal-to-tolerance basis, until every
    reduced cost is >= -BASIS_DUALS_FROM or :data:`MAX_EXACT_PIVOTS`; returns the multipliers ``y`` of
    ``max -c x`` (``B^T y = -c_B``). ``basis`` lists the basic columns (``>= n``: the slack of row ``k - n``, fixed
    at 0), ``lu`` factorises their matrix; each pivot is a product-form update (one eta vector), not a new LU.
    """
    n = A.shape[1]
    basis, cost, etas = basis.copy(), cost.copy(), []

    def ftran(v: np.ndarray) -> np.ndarray:  # B^-1 v
        u = lu.solve(v)
        for p, w in etas:
            u_p = u[p] / w[p]
            u -= u_p * w
            u[p] = u_p
        return u

    def btran(g: np.ndarray) -> np.ndarray:  # B^-T g
        g = g.copy()
        for p, w in reversed(etas):
            g[p] = (g[p] - w @ g + w[p] * g[p]) / w[p]
        return lu.solve(g, trans="T")

    x = np.maximum(ftran(np.asarray(b, dtype=float)), 0.0)
    y = btran(cost)
    for _ in range(MAX_EXACT_PIVOTS):
        reduced = np.asarray(A.T @ y).ravel() + c
        j = int(np.argmin(reduced))
        if reduced[j] >= -BASIS_DUALS_FROM:
            break
        w = ftran(A[:, j].toarray().ravel())
        slack = basis >= n
        can = np.where(slack, np.abs(w) > PIVOT_TOLERANCE, w > PIVOT_TOLERANCE)
        if not can.any():  # an unbounded direction cannot occur at an optimum to tolerance: stop
            break
        step = np.full(basis.size, np.inf)
        step[can] = np.where(slack[can], 0.0, x[can] / np.where(slack[can], 1.0, w[can]))
        p = int(np.argmin(step))
        x = np.maximum(x - step[p] * w, 0.0)
        x[p], basis[p], cost[p] = step[p], j, -c[j]
        etas.append((p, w))
        y = btran(cost)
    return y


class HighsBackend(Backend):
    name = "highs"
    supports_cones = False

    def open(self, model: ForceModel, options: SolverOptions | None = None) -> HighsSession:
        if model.has_cones:
            raise UnsupportedProblemError(
                "HiGHS solves LPs only; this 3D frictional model has second-order cones: use clarabel, cvxpy, "
                "or a pyramid approximation of the cone")
        return HighsSession(model, options or SolverOptions())
