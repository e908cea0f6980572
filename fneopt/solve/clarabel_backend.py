"""Clarabel: interior point for LPs and second-order cones. No warm start; the objective is
updated in place (``solver.update(q=...)``) so the KKT structure is analysed once."""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from fneopt.model import ForceModel
from fneopt.solve.base import Backend, Outcome, Session, SolverOptions
from fneopt.solve.status import Status, translate

#: clarabel.SolverStatus name -> Status
STATUS_TABLE: dict[str, Status] = {
    "Solved": Status.OPTIMAL,
    "AlmostSolved": Status.INACCURATE,
    "PrimalInfeasible": Status.INFEASIBLE,
    "AlmostPrimalInfeasible": Status.INFEASIBLE,
    "DualInfeasible": Status.UNBOUNDED,
    "AlmostDualInfeasible": Status.UNBOUNDED,
    "MaxIterations": Status.ITERATION_LIMIT,
    "MaxTime": Status.TIME_LIMIT,
    "NumericalError": Status.NUMERICAL_ERROR,
    "InsufficientProgress": Status.NUMERICAL_ERROR,
    "Unsolved": Status.UNKNOWN,
    "CallbackTerminated": Status.UNKNOWN,
}


def conic_form(model: ForceModel) -> tuple[sp.csc_matrix, np.ndarray, list[tuple[str, int]]]:
    """Stack the model as ``A x + s = b`` with ``s`` in (zero, nonnegative, SOC, ...) cones.

    Returns the matrix, right-hand side and the cone list as (kind, dimension) pairs, kind in
    ``zero``, ``nonneg``, ``soc``.
    """
    n = model.n_vars
    blocks = [model.A_eq, model.G]
    rhs = [model.b_eq, model.h]
    cones: list[tuple[str, int]] = [("zero", model.A_eq.shape[0])]
    finite_lb = np.flatnonzero(np.isfinite(model.lb))
    finite_ub = np.flatnonzero(np.isfinite(model.ub))
    eye = sp.identity(n, format="csr")
    blocks += [-eye[finite_lb], eye[finite_ub]]
    rhs += [-model.lb[finite_lb], model.ub[finite_ub]]
    cones.append(("nonneg", model.G.shape[0] + finite_lb.size + finite_ub.size))
    if model.has_cones:
        k = len(model.soc_normal)
        # s = (mu x_n, x_t1, x_t2) = b - A x with b = 0
        rows = np.concatenate([3 * np.arange(k), 3 * np.arange(k) + 1, 3 * np.arange(k) + 2])
        cols = np.concatenate([model.soc_normal, model.soc_tangent[:, 0], model.soc_tangent[:, 1]])
        vals = np.concatenate([np.full(k, -model.mu), -np.ones(k), -np.ones(k)])
        blocks.append(sp.csr_matrix((vals, (rows, cols)), shape=(3 * k, n)))
        rhs.append(np.zeros(3 * k))
        cones += [("soc", 3)] * k
    return sp.vstack(blocks, format="csc"), np.concatenate(rhs), cones


#: static KKT regularisation of the retry after a NumericalError / AlmostSolved (Clarabel's default is 1e-8).
#: 2D friction at mu = 1e6 on the triangular lattice: 46 of 192 bound LPs failed with the default, none with this.
RETRY_REGULARIZATION = 1e-7
#: statuses that trigger the retry
_RETRY = (Status.NUMERICAL_ERROR, Status.INACCURATE)


class ClarabelSession(Session):
    """One Clarabel solver per session; an objective it cannot finish is retried once by a second
    solver with stronger static regularisation (:data:`RETRY_REGULARIZATION`)."""

    backend = "clarabel"

    def __init__(self, model: ForceModel, options: SolverOptions):
        super().__init__(model, options)
        import clarabel

        A, b, cone_list = conic_form(model)
        cones = []
        for kind, dim in cone_list:
            if kind == "zero":
                cones.append(clarabel.ZeroConeT(dim))
            elif kind == "nonneg":
                cones.append(clarabel.NonnegativeConeT(dim))
            else:
                cones.append(clarabel.SecondOrderConeT(dim))
        self._args = (sp.csc_matrix((model.n_vars, model.n_vars)), A, b, cones)
        self._solver = None
        self._robust = None
        self._clarabel = clarabel

    def _settings(self, robust: bool):
        settings = self._clarabel.DefaultSettings()
        settings.verbose = False
        settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = self.tolerance
        settings.presolve_enable = False  # keeps data updates allowed
        if np.isfinite(self.options.time_limit):
            settings.time_limit = float(self.options.time_limit)
        if self.options.max_iter:
            settings.max_iter = int(self.options.max_iter)
        if getattr(self.model, "has_cones", False):
            # 3D networks fill in the KKT factor: faer's supernodal LDL was 1.3-2x faster than QDLDL on a
            # 500-sphere LAMMPS packing (0.85 s against 1.14 s per solve idle, 3.1 s against 6.2 s loaded)
            settings.direct_solve_method = "faer"
            settings.max_threads = 1
        if not self.options.refinement and not robust:
            settings.iterative_refinement_enable = False
        if robust:
            settings.static_regularization_constant = RETRY_REGULARIZATION
        return settings

    def _solve(self, q: np.ndarray, robust: bool):
        P, A, b, cones = self._args
        name = "_robust" if robust else "_solver"
        solver = getattr(self, name)
        if solver is None:
            setattr(self, name, self._clarabel.DefaultSolver(P, q, A, b, cones, self._settings(robust)))
        else:
            solver.update(q=q)
        return getattr(self, name).solve()

    def minimize(self, c: np.ndarray) -> Outcome:
        q = np.asarray(c, dtype=float)
        start = time.perf_counter()
        sol = self._solve(q, robust=False)
        status = translate(STATUS_TABLE, str(sol.status))
        if status in _RETRY:
            sol = self._solve(q, robust=True)
        seconds = time.perf_counter() - start
        raw = str(sol.status)
        status = translate(STATUS_TABLE, raw)
        if status not in (Status.OPTIMAL, Status.INACCURATE):
            return Outcome(status, raw, None, float(sol.obj_val), int(sol.iterations), seconds)
        # AlmostSolved keeps its point and multipliers: a caller that certifies them needs no status
        # Clarabel's z (c + A^T z = 0, z in the dual cones) is already the certificate's (y, z) on the first rows
        z = np.asarray(sol.z, dtype=float)
        n_eq, n_g = self.model.A_eq.shape[0], self.model.G.shape[0]
        return Outcome(status, raw, np.array(sol.x), float(sol.obj_val), int(sol.iterations), seconds,
                       dual_eq=z[:n_eq], dual_ineq=z[n_eq:n_eq + n_g])


class ClarabelBackend(Backend):
    name = "clarabel"
    supports_cones = True

    def open(self, model: ForceModel, options: SolverOptions | None = None) -> ClarabelSession:
        return ClarabelSession(model, options or SolverOptions())
