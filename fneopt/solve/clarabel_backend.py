"""Clarabel: interior point for LPs and second-order cones. No warm start; the objective is
updated in place (``solver.update(q=...)``) so the KKT structure is analysed once."""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from fneopt.errors import ModelError
from fneopt.model import ForceModel, coulomb_row_scale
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


def conic_form(model: ForceModel, drop_implied: bool = False) -> tuple[sp.csc_matrix, np.ndarray, list[tuple[str, int]]]:
    """Stack the model as ``A x + s = b`` with ``s`` in (zero, nonnegative, SOC, ...) cones.

    With ``drop_implied``, the rows ``x_n >= 0`` of cone axes (``||x_t|| <= mu x_n`` with mu > 0
    implies them) are left out: a smaller KKT system, the same set. Returns the matrix, right-hand
    side and the cone list as (kind, dimension) pairs, kind in ``zero``, ``nonneg``, ``soc``.
    """
    n = model.n_vars
    blocks = [model.A_eq, model.G]
    rhs = [model.b_eq, model.h]
    cones: list[tuple[str, int]] = [("zero", model.A_eq.shape[0])]
    lb = np.asarray(model.lb, dtype=float)
    if drop_implied and model.has_cones and model.mu > 0:
        axes = np.asarray(model.soc_normal)
        lb = lb.copy()
        lb[axes[lb[axes] == 0]] = -np.inf
    finite_lb = np.flatnonzero(np.isfinite(lb))
    finite_ub = np.flatnonzero(np.isfinite(model.ub))
    eye = sp.identity(n, format="csr")
    blocks += [-eye[finite_lb], eye[finite_ub]]
    rhs += [-lb[finite_lb], model.ub[finite_ub]]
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


#: ``auto`` splits 2D friction for mu in this range: outside it the split's duals, mapped back
#: through ``1 / mu``, or its ``fn = (p + q) / mu`` lose the digits a certificate needs (mu = 1e-8:
#: fn off by 1e-2 <f>; mu = 1e6: uncertified); the hard cases test both ends
SPLIT_MU = (1e-4, 1e2)


def split_map(model: ForceModel) -> sp.csr_matrix | None:
    """``T`` with ``x = T y`` from the split variables ``y = (p, q) >= 0`` of 2D friction, or None.

    ``fn = a (p + q)``, ``ft = a mu (p - q)`` with ``a = 1 / max(1, mu)`` (so that ``p, q`` are of
    the order of the forces whatever mu): ``p, q >= 0`` is ``fn >= 0`` with both Coulomb rows
    ``|ft| <= mu fn``. None when the model is not a 2D linear-friction LP in that form.
    """
    if not isinstance(model, ForceModel):  # a ConicProblem (fneopt.polytope) has no contacts to split
        return None
    m = model.n_contacts
    if model.has_cones or model.n_tangential != 1 or not model.mu > 0 or model.G.shape[0] != 2 * m:
        return None
    if not (np.all(model.lb[:m] == 0) and np.all(np.isneginf(model.lb[m:])) and np.all(np.isposinf(model.ub))):
        return None
    a = 1.0 / max(1.0, model.mu)
    eye = sp.identity(m, format="csr")
    return sp.bmat([[a * eye, a * eye], [a * model.mu * eye, -a * model.mu * eye]], format="csr")


def _split_form(model: ForceModel, T: sp.csr_matrix) -> tuple[sp.csc_matrix, np.ndarray, list[tuple[str, int]]]:
    """The conic form of the model in the split variables: ``A_eq T y = b``, ``y >= 0``."""
    n = T.shape[1]
    A = sp.vstack([model.A_eq @ T, -sp.identity(n, format="csr")], format="csc")
    return A, np.concatenate([model.b_eq, np.zeros(n)]), [("zero", model.A_eq.shape[0]), ("nonneg", n)]


#: static KKT regularisation of the retry after a NumericalError / AlmostSolved (Clarabel's default is 1e-8).
#: 2D friction at mu = 1e6 on the triangular lattice: 46 of 192 bound LPs failed with the default, none with this.
RETRY_REGULARIZATION = 1e-7
#: static KKT regularisation of cone programs from the first solve: at Clarabel's default (1e-8) the 3D LAMMPS
#: packing (500 spheres, mu = 0.5) ended AlmostSolved at tolerance 2e-10 on 5 of 6 objectives and every one was
#: solved again by the retry (1.7-2.0 s per objective); at 1e-7 from the start, Solved in one solve with the same
#: certified widths (1.1-1.2 s, same run, loaded machine: benchmarks/cone_bounds.py). Passed by the bounds sweep
#: (``SolverOptions.regularization``, fneopt.sweep.paths.CONE_REGULARIZATION_FROM_MU) where it was measured to certify
CONE_REGULARIZATION = RETRY_REGULARIZATION
#: leave out the cone axes' rows ``fn >= 0`` (implied by the cones: :func:`conic_form`; 944 of 6359 rows on that
#: packing). Off: without them the yield SOCP of the simple-cubic lattice at mu = 0.4 ended 1.03e-8 from its exact
#: tau_m = mu (6.6e-9 with them), and the study's 3D mu = 1e-3 bounds were no better for it
DROP_IMPLIED = False
#: statuses that trigger the retry
_RETRY = (Status.NUMERICAL_ERROR, Status.INACCURATE)


class ClarabelSession(Session):
    """One Clarabel solver per session; an objective it cannot finish is retried once by a second
    solver with stronger static regularisation (:data:`RETRY_REGULARIZATION`)."""

    backend = "clarabel"

    def __init__(self, model: ForceModel, options: SolverOptions):
        super().__init__(model, options)
        import clarabel

        self._split = split_map(model) if options.formulation != "standard" else None
        if options.formulation == "auto" and self._split is not None and not SPLIT_MU[0] <= model.mu <= SPLIT_MU[1]:
            self._split = None
        if options.formulation == "split" and self._split is None:
            raise ModelError("formulation 'split' needs a 2D model with friction (mu > 0) and its Coulomb rows")
        A, b, cone_list = conic_form(model, drop_implied=DROP_IMPLIED) if self._split is None else _split_form(model, self._split)
        cones = []
        for kind, dim in cone_list:
            if kind == "zero":
                cones.append(clarabel.ZeroConeT(dim))
            elif kind == "nonneg":
                cones.append(clarabel.NonnegativeConeT(dim))
            else:
                cones.append(clarabel.SecondOrderConeT(dim))
        n = A.shape[1]
        self._args = (sp.csc_matrix((n, n)), A, b, cones)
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
        if self.options.regularization is not None:  # the bounds sweep sets CONE_REGULARIZATION where it certifies
            settings.static_regularization_constant = float(self.options.regularization)
        if not self.options.refinement and not robust:
            settings.iterative_refinement_enable = False
        if robust:  # a first solve at a raised regularisation: the retry goes 10x beyond it
            first = self.options.regularization or 0.0
            settings.static_regularization_constant = max(RETRY_REGULARIZATION, 10 * first)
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
        if self._split is not None:
            q = np.asarray(self._split.T @ q).ravel()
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
        if self._split is not None:
            x, dual_ineq = self._from_split(np.asarray(sol.x, dtype=float), z[n_eq:])
            return Outcome(status, raw, x, float(sol.obj_val), int(sol.iterations), seconds,
                           dual_eq=z[:n_eq], dual_ineq=dual_ineq)
        return Outcome(status, raw, np.array(sol.x), float(sol.obj_val), int(sol.iterations), seconds,
                       dual_eq=z[:n_eq], dual_ineq=z[n_eq:n_eq + n_g])

    def _from_split(self, y: np.ndarray, z_pq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The point in ``fn, ft`` and the Coulomb rows' multipliers from the split solve.

        With ``w = c + A_eq^T z_eq``, the split dual is ``T^T w = (z_p, z_q) >= 0``; the Coulomb rows
        ``(+-ft - mu fn) / s <= 0`` (s their row scale) then take ``z_+ = s z_q / (2 a mu)`` and
        ``z_- = s z_p / (2 a mu)``, which with ``fn >= 0`` inactive reproduce ``w``'s reduced cost
        exactly: the same certificate as a standard solve that ended there.
        """
        model = self.model
        m = model.n_contacts
        a = 1.0 / max(1.0, model.mu)
        factor = coulomb_row_scale(model.mu) / (2.0 * a * model.mu)
        dual = np.empty(2 * m)
        dual[0::2] = factor * z_pq[m:]
        dual[1::2] = factor * z_pq[:m]
        return np.asarray(self._split @ y).ravel(), dual


class ClarabelBackend(Backend):
    name = "clarabel"
    supports_cones = True

    def open(self, model: ForceModel, options: SolverOptions | None = None) -> ClarabelSession:
        return ClarabelSession(model, options or SolverOptions())
