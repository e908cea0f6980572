"""OSQP: first-order ADMM with solution polishing. LPs only (P = 0).

OSQP can call an infeasible point 'solved' on LPs at loose tolerances (measured on jammed packings, see OsqpBackend);
every result is verified by the caller, and fast modes report the measured error.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from fneopt.errors import UnsupportedProblemError
from fneopt.model import ForceModel
from fneopt.solve.base import Backend, Outcome, Session, SolverOptions
from fneopt.solve.status import Status, translate

#: OSQP status string (res.info.status) -> Status
STATUS_TABLE: dict[str, Status] = {
    "solved": Status.OPTIMAL,
    "solved inaccurate": Status.INACCURATE,
    "primal infeasible": Status.INFEASIBLE,
    "primal infeasible inaccurate": Status.INFEASIBLE,
    "dual infeasible": Status.UNBOUNDED,
    "dual infeasible inaccurate": Status.UNBOUNDED,
    "maximum iterations reached": Status.ITERATION_LIMIT,
    "run time limit reached": Status.TIME_LIMIT,
    "problem non convex": Status.NUMERICAL_ERROR,
    "interrupted": Status.UNKNOWN,
    "unsolved": Status.UNKNOWN,
}


class OsqpSession(Session):
    backend = "osqp"
    default_tolerance = 1e-5

    def __init__(self, model: ForceModel, options: SolverOptions):
        super().__init__(model, options)
        import osqp

        n = model.n_vars
        A = sp.vstack([model.A_eq, model.G, sp.identity(n, format="csr")], format="csc")
        lower = np.concatenate([model.b_eq, np.full(model.G.shape[0], -np.inf), model.lb])
        upper = np.concatenate([model.b_eq, model.h, model.ub])
        self._solver = osqp.OSQP()
        kwargs = dict(verbose=False, eps_abs=self.tolerance, eps_rel=self.tolerance, polishing=True,
                      eps_prim_inf=1e-9, eps_dual_inf=1e-9, max_iter=options.max_iter or 100000)
        if np.isfinite(options.time_limit):
            kwargs["time_limit"] = float(options.time_limit)
        self._solver.setup(sp.csc_matrix((n, n)), np.zeros(n), A, lower, upper, **kwargs)

    def minimize(self, c: np.ndarray) -> Outcome:
        self._solver.update(q=np.asarray(c, dtype=float))
        start = time.perf_counter()
        res = self._solver.solve(raise_error=False)
        seconds = time.perf_counter() - start
        raw = str(res.info.status)
        status = translate(STATUS_TABLE, raw)
        # the point and multipliers of any run that produced them: a certified caller needs no status
        x = np.array(res.x, dtype=float)
        y = np.array(res.y, dtype=float)
        usable = status not in (Status.INFEASIBLE, Status.UNBOUNDED) and bool(np.all(np.isfinite(x)))
        n_eq, n_g = self.model.A_eq.shape[0], self.model.G.shape[0]
        return Outcome(status, raw, x if usable else None, float(res.info.obj_val), int(res.info.iter), seconds,
                       dual_eq=y[:n_eq] if usable else None, dual_ineq=y[n_eq:n_eq + n_g] if usable else None)


class OsqpBackend(Backend):
    name = "osqp"
    supports_cones = False
    default_tolerance = 1e-5
    # measured on jammed packings at eps 1e-5: residuals ~1e-3, bounds off by ~3e-4 <f>
    default_verify = 1e-2

    def open(self, model: ForceModel, options: SolverOptions | None = None) -> OsqpSession:
        if model.has_cones:
            raise UnsupportedProblemError("OSQP takes linear constraints only; use clarabel or cvxpy for cones")
        return OsqpSession(model, options or SolverOptions())
