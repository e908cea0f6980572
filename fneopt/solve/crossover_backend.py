"""Interior point, then crossover to a vertex: Clarabel's solution handed to HiGHS as a start.

For each objective, Clarabel (tolerance 1e-8) solves the LP (or a point is given: the bounds sweep passes
the interior point of its ``ipm`` path when that did not certify); its primal point and multipliers
become a ``HighsSolution`` (``col_value = x``, ``row_dual = -(y, z)``, ``col_dual`` the reduced
costs of the minimisation, ``dual_valid``) for ``Highs.crossover``, and a following ``run()``
(primal simplex from the crossover basis) proves the vertex optimal, usually in 0-1 iterations.
The answer is HiGHS's: a vertex, exact to the simplex tolerances, with its basis multipliers.

Measured on a 2D frictionless jammed packing (N = 1500, 3337 variables, this machine, 6 LPs):
Clarabel 0.16 s, crossover 0.02-0.04 s, the closing run 0.011-0.014 s (0-1 simplex iterations),
every vertex equal to HiGHS's own interior point + crossover (0.4-0.6 s per LP) to 1e-10.
The crossover is faster from a closer point: on a jammed packing of 10^4 disks (22420 variables, machine
loaded) 60 s from the 1e-8 start, 36 s from a 1e-10 one (the same vertex to 2e-11).
HiGHS needs one ``run()`` on a passed model before ``crossover`` (it crashed without, design
note of this project): the session runs once with an iteration limit of 0.
"""

from __future__ import annotations

import time

import numpy as np

from fneopt.errors import UnsupportedProblemError
from fneopt.model import ForceModel
from fneopt.solve.base import Backend, Outcome, Session, SolverOptions
from fneopt.solve.clarabel_backend import ClarabelSession
from fneopt.solve.highs_backend import PRIMAL_SIMPLEX, HighsSession
from fneopt.solve.status import Status

#: Clarabel's tolerance for the starting point (the crossover needs a good point, not a certified one)
START_TOLERANCE = 1e-8
#: dual feasibility tolerance of the closing simplex run (HiGHS's default is 1e-7)
DUAL_TOLERANCE = 1e-10
#: HiGHS's default iteration limit, restored after the warm-up run
ITERATION_LIMIT = 2**31 - 1


class CrossoverSession(Session):
    """Clarabel then HiGHS crossover per objective; falls back to a HiGHS simplex solve when the
    interior point fails (the simplex then starts from the last basis)."""

    backend = "crossover"

    def __init__(self, model: ForceModel, options: SolverOptions):
        super().__init__(model, options)
        import highspy

        self._highspy = highspy
        self._ipm = ClarabelSession(model, SolverOptions(tolerance=START_TOLERANCE, time_limit=options.time_limit,
                                                         max_iter=options.max_iter,
                                                         formulation=options.formulation))
        self._highs = HighsSession(model, SolverOptions(simplex="primal", time_limit=options.time_limit))
        h = self._highs._h
        h.setOptionValue("simplex_strategy", PRIMAL_SIMPLEX)
        # multipliers feasible to 1e-10, not HiGHS's 1e-7: the weak-duality certificate of the vertex pays
        # (bound of each force) x (wrong-sign reduced cost) per contact
        h.setOptionValue("dual_feasibility_tolerance", DUAL_TOLERANCE)
        h.setOptionValue("simplex_iteration_limit", 0)
        h.run()
        h.setOptionValue("simplex_iteration_limit", ITERATION_LIMIT)

    def minimize(self, c: np.ndarray, start: Outcome | None = None) -> Outcome:
        """The optimal vertex of ``min c @ x``; crossover from ``start`` (an interior-point outcome of
        the same objective, e.g. a tighter one that did not certify) instead of a new Clarabel solve."""
        model = self.model
        q = np.asarray(c, dtype=float)
        began = time.perf_counter()
        usable = start is not None and start.x is not None and start.dual_eq is not None and start.status in (
            Status.OPTIMAL, Status.INACCURATE)
        first = start if usable else self._ipm.minimize(q)
        h = self._highs._h
        n = model.n_vars
        h.changeColsCost(n, np.arange(n, dtype=np.int32), q)
        iterations = first.iterations
        if first.status in (Status.OPTIMAL, Status.INACCURATE) and first.x is not None and first.dual_eq is not None:
            x = np.clip(first.x, model.lb, model.ub)
            z = first.dual_ineq if first.dual_ineq is not None else np.zeros(model.G.shape[0])
            lam = -np.concatenate([first.dual_eq, np.maximum(z, 0.0)])
            A = self._stacked()
            sol = self._highspy.HighsSolution()
            sol.col_value = x.tolist()
            sol.col_dual = (q - A.T @ lam).tolist()
            sol.row_value = (A @ x).tolist()
            sol.row_dual = lam.tolist()
            sol.value_valid = True
            sol.dual_valid = True
            h.crossover(sol)
        out = self._highs.minimize(q)  # simplex from the crossover basis (or the last one)
        return Outcome(out.status, out.raw_status, out.x, out.objective, iterations + out.iterations,
                       time.perf_counter() - began, out.farkas_eq, out.dual_eq, out.dual_ineq)

    def face(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The optimal face of the last vertex (:meth:`HighsSession.face`)."""
        return self._highs.face()

    def _stacked(self):
        if not hasattr(self, "_A_all"):
            import scipy.sparse as sp

            self._A_all = sp.vstack([self.model.A_eq, self.model.G], format="csr")
        return self._A_all


class CrossoverBackend(Backend):
    """``crossover``: Clarabel + HiGHS crossover per LP (vertex-exact, LPs only)."""

    name = "crossover"
    supports_cones = False

    def open(self, model: ForceModel, options: SolverOptions | None = None) -> CrossoverSession:
        if model.has_cones:
            raise UnsupportedProblemError("crossover to a vertex needs an LP; this model has second-order cones")
        return CrossoverSession(model, options or SolverOptions())


__all__ = ["CrossoverBackend", "CrossoverSession"]
