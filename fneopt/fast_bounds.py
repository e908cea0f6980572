"""A low-accuracy fast mode for per-contact bounds whose error bound is a proof, not an estimate.

Every LP (or SOCP) of the bounds sweep is solved loosely, by OSQP (ADMM, warm-started: only the
objective ``q`` changes between solves) or by Clarabel at a loose tolerance. Nothing the solver
says is trusted: each answer is turned into a certified interval by :mod:`fneopt.certificates`,

- above: the solver's multipliers, polished by a few alternating projections, give a weak-duality
  bound (with the box and trace shift of :func:`fneopt.certificates.upper_bound`);
- below: every approximate point is polished, then repaired into a truly feasible force network
  (verified to 1e-9); each such network attains its value of *every* component, so the lower
  bound of ``max x_k`` is the largest ``x_k`` over all repaired networks (and the upper bound of
  ``min x_k`` the smallest).

The exact value lies in ``[max_lower, max_upper]`` (``[min_lower, min_upper]``) whatever the
solver did, even when it reports an infeasible point as solved (OSQP at loose tolerances). The
reported ``max`` / ``min`` is the solver's value clipped into its interval (clipping cannot move
it away from the exact value), and ``error_bound`` is the largest distance from a reported value
to the far end of its interval: a certified bound of the error of every reported figure.

Units: ``min``, ``max`` and the interval columns are in force units; ``error_bound_over_f`` divides
by ``force_scale`` (the mean normal force of the model's scaling, <f>).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import scipy.sparse as sp

from fneopt.bounds import add_eta, contact_rows, with_rattlers
from fneopt.certificates import Certifier
from fneopt.errors import InfeasibleError, ModelError, SolverError, UnsupportedProblemError
from fneopt.model import ForceModel, Residuals
from fneopt.solve import SolverOptions, Status
from fneopt.solve.status import translate

#: default solver tolerances of the fast mode
DEFAULT_TOLERANCE = {"osqp": 1e-4, "clarabel": 1e-4}
#: OSQP iteration cap unless SolverOptions.max_iter is given (the certificates do not need convergence)
MAX_ITER = 50000
#: midranges at most this fraction of the mean normal force give an undefined (NaN) eta
ETA_FLOOR = 1e-9
#: objectives certified per batch (bounds the memory of the vectorised certificates)
BATCH = 256


@dataclass(frozen=True)
class FastBoundsResult:
    """Fast, certified bounds of every force component.

    Attributes
    ----------
    table
        DataFrame indexed by (contact, component) with ``i``, ``j`` (grain ids), ``min``, ``max``
        (the solver's values clipped into their certified intervals), ``min_solver``,
        ``max_solver`` (as returned), ``min_lower``, ``min_upper``, ``max_lower``, ``max_upper``
        (certified intervals), ``eta`` (normal: midrange; tangential: mean normal midrange, as
        :func:`fneopt.bounds.contact_bounds` with ``auto``), ``eta_lower``, ``eta_upper``
        (certified) and ``status`` (``certified``, ``unbounded`` or ``rattler``). Force units.
    error_bound
        Largest ``max(value - lower, upper - value)`` over every reported min and max: a
        certified bound of ``|reported - exact|`` (force units; inf if any interval is open).
    error_bound_over_f
        The same divided by ``force_scale`` (<f>).
    half_width_over_f
        Largest certified half-width / <f> (the error bound of interval midpoints).
    eta_error_bound
        Largest ``max(eta - eta_lower, eta_upper - eta)``: certified bound of the eta error.
    eta_mean
        Mean eta over components with a defined eta.
    residuals
        Componentwise worst residuals over the repaired networks behind the lower bounds.
    n_solves, seconds, solve_seconds, certify_seconds
        Optimisations run and wall times (total, solver, certificates).
    lps_skipped
        Minima of normal forces certified without a solve: a repaired network has ``fn <= skip_tol``
        (scaled) there, and ``fn >= 0``, so the interval is ``[0, fn]``.
    backend, tolerance
        Solver and the tolerance it was given.
    box_source
        Where the variable box of the dual certificates came from (:func:`fneopt.certificates.variable_box`).
    solver_status
        Count of the solver's raw statuses (the certificates do not rely on them).
    """

    table: pd.DataFrame
    error_bound: float
    error_bound_over_f: float
    half_width_over_f: float
    eta_error_bound: float
    eta_mean: float
    residuals: Residuals
    n_solves: int
    lps_skipped: int
    seconds: float
    solve_seconds: float
    certify_seconds: float
    backend: str
    tolerance: float
    box_source: str
    solver_status: dict[str, int]

    def summary(self) -> dict[str, Any]:
        """Alias of :meth:`as_dict`."""
        return self.as_dict()

    def as_dict(self) -> dict[str, Any]:
        """The figures (everything but the table), JSON-ready."""
        return {
            "error_bound": self.error_bound,
            "error_bound_over_f": self.error_bound_over_f,
            "half_width_over_f": self.half_width_over_f,
            "eta_error_bound": self.eta_error_bound,
            "eta_mean": self.eta_mean,
            "n_solves": self.n_solves,
            "lps_skipped": self.lps_skipped,
            "seconds": self.seconds,
            "solve_seconds": self.solve_seconds,
            "certify_seconds": self.certify_seconds,
            "backend": self.backend,
            "tolerance": self.tolerance,
            "box_source": self.box_source,
            "solver_status": self.solver_status,
            "residuals": self.residuals.as_dict(),
        }


# ====================================================================== sessions with multipliers


class _OsqpDual:
    """OSQP on the model, returning the primal point and the multipliers of A_eq and G."""

    def __init__(self, model: ForceModel, tolerance: float, options: SolverOptions):
        import osqp

        from fneopt.solve.osqp_backend import STATUS_TABLE

        if model.has_cones:
            raise UnsupportedProblemError("OSQP takes linear constraints only; use solver='clarabel' for cones")
        self.table = STATUS_TABLE
        n = model.n_vars
        self.n_eq, self.n_g = model.A_eq.shape[0], model.G.shape[0]
        A = sp.vstack([model.A_eq, model.G, sp.identity(n, format="csr")], format="csc")
        lower = np.concatenate([model.b_eq, np.full(self.n_g, -np.inf), model.lb])
        upper = np.concatenate([model.b_eq, model.h, model.ub])
        kwargs: dict[str, Any] = dict(verbose=False, eps_abs=tolerance, eps_rel=tolerance, polishing=True,
                                      eps_prim_inf=1e-9, eps_dual_inf=1e-9, max_iter=options.max_iter or MAX_ITER)
        if np.isfinite(options.time_limit):
            kwargs["time_limit"] = float(options.time_limit)
        self.solver = osqp.OSQP()
        self.solver.setup(sp.csc_matrix((n, n)), np.zeros(n), A, lower, upper, **kwargs)

    def maximize(self, w: np.ndarray):
        self.solver.update(q=-w)
        res = self.solver.solve(raise_error=False)
        raw = str(res.info.status)
        y = np.asarray(res.y, dtype=float)
        return (translate(self.table, raw), raw, np.asarray(res.x, dtype=float), y[:self.n_eq],
                y[self.n_eq:self.n_eq + self.n_g])


class _ClarabelDual:
    """Clarabel on the model's conic form, returning the point and the multipliers of A_eq and G."""

    def __init__(self, model: ForceModel, tolerance: float, options: SolverOptions):
        import clarabel

        from fneopt.solve.clarabel_backend import STATUS_TABLE, conic_form

        self.table = STATUS_TABLE
        A, b, cone_list = conic_form(model)
        kinds = {"zero": clarabel.ZeroConeT, "nonneg": clarabel.NonnegativeConeT, "soc": clarabel.SecondOrderConeT}
        cones = [kinds[k](d) for k, d in cone_list]
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tolerance
        settings.presolve_enable = False
        if np.isfinite(options.time_limit):
            settings.time_limit = float(options.time_limit)
        if options.max_iter:
            settings.max_iter = int(options.max_iter)
        self.n_eq, self.n_g = model.A_eq.shape[0], model.G.shape[0]
        self.args = (sp.csc_matrix((model.n_vars, model.n_vars)), A, b, cones, settings)
        self.solver = None
        self.clarabel = clarabel

    def maximize(self, w: np.ndarray):
        P, A, b, cones, settings = self.args
        if self.solver is None:
            self.solver = self.clarabel.DefaultSolver(P, -w, A, b, cones, settings)
        else:
            self.solver.update(q=-w)
        sol = self.solver.solve()
        raw = str(sol.status)
        z = np.asarray(sol.z, dtype=float)
        return (translate(self.table, raw), raw, np.asarray(sol.x, dtype=float), z[:self.n_eq],
                z[self.n_eq:self.n_eq + self.n_g])


def _session(model: ForceModel, solver: str, options: SolverOptions):
    key = solver.lower()
    if key not in DEFAULT_TOLERANCE:
        raise ModelError(f"the fast mode runs on osqp or clarabel, got {solver!r}")
    tol = options.tolerance if options.tolerance is not None else DEFAULT_TOLERANCE[key]
    cls = _OsqpDual if key == "osqp" else _ClarabelDual
    return cls(model, float(tol), options), key, float(tol)


# ====================================================================== the sweep


class _Sweep:
    """Solves objectives ``max s x_col`` and certifies them in batches; keeps every repaired point."""

    def __init__(self, model: ForceModel, session, backend: str, cert: Certifier, polish: int):
        self.model, self.session, self.backend, self.cert, self.polish = model, session, backend, cert, polish
        n = model.n_vars
        self.tasks: list[tuple[int, float]] = []
        self.X = np.zeros((0, n))
        self.unbounded = np.zeros(0, dtype=bool)
        self.upper = np.zeros(0)
        self.points: list[np.ndarray] = []
        self.worst = np.zeros(6)
        self.statuses: dict[str, int] = {}
        self.solve_seconds = self.certify_seconds = 0.0

    def run(self, tasks: list[tuple[int, float]]) -> None:
        model, n = self.model, self.model.n_vars
        X = np.zeros((len(tasks), n))
        Y = np.zeros((len(tasks), model.A_eq.shape[0]))
        Z = np.zeros((len(tasks), model.G.shape[0]))
        unbounded = np.zeros(len(tasks), dtype=bool)
        for k, (col, s) in enumerate(tasks):
            w = np.zeros(n)
            w[col] = s
            t0 = time.perf_counter()
            status, raw, x, y, z = self.session.maximize(w)
            self.solve_seconds += time.perf_counter() - t0
            self.statuses[raw] = self.statuses.get(raw, 0) + 1
            if status is Status.INFEASIBLE:
                raise InfeasibleError(f"{self.backend} found no force network balancing the imposed load")
            if status is Status.UNBOUNDED:
                unbounded[k] = True
                continue
            if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y)) and np.all(np.isfinite(z))):
                raise SolverError(self.backend, status.value, f"raw status {raw!r} with a non-finite point")
            X[k], Y[k], Z[k] = x, y, z
        t1 = time.perf_counter()
        upper = np.full(len(tasks), np.inf)
        ok = np.flatnonzero(~unbounded)
        cert, polish = self.cert, self.polish
        for lo in range(0, ok.size, BATCH):
            idx = ok[lo:lo + BATCH]
            W = np.zeros((idx.size, n))
            W[np.arange(idx.size), [tasks[i][0] for i in idx]] = [tasks[i][1] for i in idx]
            ub = np.atleast_1d(cert.upper_bound(W, Y[idx], Z[idx] if model.G.shape[0] else None))
            if polish:
                ub = np.minimum(ub, np.atleast_1d(cert.upper_bound(W, cert.polish_dual(W, Y[idx], polish))))
            upper[idx] = ub
            Xp = cert.polish_primal(X[idx], polish) if polish else X[idx]
            reps = cert.repair(Xp)
            for rep in reps if isinstance(reps, list) else [reps]:
                self.points.append(rep.x)
                self.worst = np.maximum(self.worst, list(rep.residuals.as_dict().values()))
        self.certify_seconds += time.perf_counter() - t1
        self.tasks += tasks
        self.X = np.vstack([self.X, X])
        self.unbounded = np.concatenate([self.unbounded, unbounded])
        self.upper = np.concatenate([self.upper, upper])



def fast_contact_bounds(
    model: ForceModel,
    *,
    solver: str = "osqp",
    options: SolverOptions | None = None,
    contacts: np.ndarray | None = None,
    components: tuple[str, ...] | None = None,
    polish: int = 10,
    skip_tol: float | None = None,
    certifier: Certifier | None = None,
) -> FastBoundsResult:
    """Loose min and max of every force component, each with a certified interval.

    Parameters
    ----------
    model
        From :func:`fneopt.model.build_model` (LP or, with ``solver="clarabel"``, 3D cones).
    solver
        ``osqp`` (LPs; warm-started ADMM) or ``clarabel`` (interior point at a loose tolerance).
    options
        ``tolerance`` is the solver's eps (default :data:`DEFAULT_TOLERANCE`), also ``max_iter``
        and ``time_limit``.
    contacts
        Input contact ids to bound (default all).
    components
        Subset of the model's components (default all).
    polish
        Rounds of alternating projections applied to the primal points and to the multipliers
        before certification (0: none). They only tighten the intervals, never invalidate them.
    skip_tol
        A normal force's min LP is skipped when a repaired network already has ``fn <= skip_tol``
        (scaled; default the solver tolerance): its certified interval is then ``[0, fn]``.
    certifier
        A prebuilt :class:`~fneopt.certificates.Certifier` (box, interior point, factorisation).

    Raises
    ------
    InfeasibleError
        The solver proved the polytope empty.
    SolverError
        A solve returned no usable point (NaN).
    ModelError, UnsupportedProblemError
        Bad options; OSQP on a cone model.
    """
    start = time.perf_counter()
    options = options or SolverOptions()
    names = components or model.component_names
    unknown = [c for c in names if c not in model.component_names]
    if unknown:
        raise ModelError(f"unknown components {unknown}; this model has {list(model.component_names)}")
    session, backend, tol = _session(model, solver, options)
    cert = certifier or Certifier(model)
    m = model.n_contacts
    rows, asked = contact_rows(model, contacts)
    cols = np.concatenate([model.columns(c)[rows] for c in names]) if rows.size else np.zeros(0, dtype=np.int64)

    ncol = len(cols)
    sweep = _Sweep(model, session, backend, cert, polish)
    # maxima first: their repaired networks may already prove min fn = 0 (fn >= 0), skipping those LPs
    sweep.run([(int(col), 1.0) for col in cols])
    proven = np.zeros(ncol, dtype=bool)
    if sweep.points:
        att = np.array(sweep.points)[:, cols].min(axis=0)
        proven = (cols < m) & (att <= (tol if skip_tol is None else skip_tol))
    sweep.run([(int(col), -1.0) for col, done in zip(cols, proven) if not done])
    P = np.array(sweep.points) if sweep.points else cert.interior.x[None, :]
    X, unbounded, upper = sweep.X, sweep.unbounded, sweep.upper
    neg = np.full(ncol, -1)
    neg[~proven] = ncol + np.arange(int((~proven).sum()))
    solve_seconds, certify_seconds = sweep.solve_seconds, sweep.certify_seconds

    F = model.force_scale
    ncol = len(cols)
    up_max = upper[:ncol]
    up_negmin = np.where(proven, np.inf, upper[np.maximum(neg, 0)] if upper.size else np.inf)
    att_max = P[:, cols].max(axis=0)
    att_min = P[:, cols].min(axis=0)
    box = cert.box
    max_upper = np.minimum(up_max, box.upper[cols])
    min_lower = np.maximum(-up_negmin, box.lower[cols])
    max_lower = np.minimum(att_max, max_upper)
    min_upper = np.maximum(att_min, min_lower)
    own_max = np.where(unbounded[:ncol], np.inf, X[np.arange(ncol), cols] if ncol else np.zeros(0))
    own_min = att_min.copy()
    solved = ~proven
    if solved.any():
        rows_min = neg[solved]
        own_min[solved] = np.where(unbounded[rows_min], -np.inf, X[rows_min, cols[solved]])
    table = _table(model, names, rows, asked, F, own_min, own_max, min_lower, min_upper, max_lower, max_upper)
    table, eta_bound = _eta_columns(table)
    live = (table["status"] != "rattler").to_numpy()
    diffs = (table["max"] - table["max_lower"], table["max_upper"] - table["max"],
             table["min"] - table["min_lower"], table["min_upper"] - table["min"])
    err = np.maximum.reduce([d.to_numpy() for d in diffs])
    half = (np.maximum(table["max_upper"] - table["max_lower"], table["min_upper"] - table["min_lower"]) / 2).to_numpy()
    error_bound = float(np.max(err[live], initial=0.0))
    eta_vals = table.loc[live, "eta"]
    return FastBoundsResult(
        table=table,
        error_bound=error_bound,
        error_bound_over_f=error_bound / F,
        half_width_over_f=float(np.max(half[live], initial=0.0)) / F,
        eta_error_bound=eta_bound,
        eta_mean=float(eta_vals.mean()) if eta_vals.notna().any() else float("nan"),
        residuals=Residuals(*sweep.worst.tolist()),
        n_solves=len(sweep.tasks),
        lps_skipped=int(proven.sum()),
        seconds=time.perf_counter() - start,
        solve_seconds=solve_seconds,
        certify_seconds=certify_seconds,
        backend=backend,
        tolerance=tol,
        box_source=box.source,
        solver_status=sweep.statuses,
    )


def _table(model, names, rows, asked, F, own_min, own_max, min_lower, min_upper, max_lower, max_upper) -> pd.DataFrame:
    net = model.network
    k = rows.size
    frames = []
    for q, comp in enumerate(names):
        sl = slice(q * k, (q + 1) * k)
        lo_i, hi_i = min_lower[sl] * F, max_upper[sl] * F
        frames.append(pd.DataFrame({
            "contact": net.contact_id[rows], "component": comp,
            "i": net.grain_id[net.i[rows]], "j": net.grain_id[net.j[rows]],
            "min": np.clip(own_min[sl] * F, lo_i, min_upper[sl] * F),
            "max": np.clip(own_max[sl] * F, max_lower[sl] * F, hi_i),
            "min_solver": own_min[sl] * F, "max_solver": own_max[sl] * F,
            "min_lower": lo_i, "min_upper": min_upper[sl] * F,
            "max_lower": max_lower[sl] * F, "max_upper": hi_i,
            "status": np.where(np.isfinite(hi_i) & np.isfinite(lo_i), "certified", "unbounded"),
        }))
    zero = dict.fromkeys(("min_solver", "max_solver", "min_lower", "min_upper", "max_lower", "max_upper"), 0.0)
    return with_rattlers(model, names, pd.concat(frames, ignore_index=True), asked, zero)


def _eta_columns(table: pd.DataFrame) -> tuple[pd.DataFrame, float]:
    """eta of the reported values and its certified interval (normal: midrange; tangential: mean normal)."""
    live = (table["status"] != "rattler").to_numpy()
    normal = (table.index.get_level_values("component") == "n")
    lo, hi = table["min"].to_numpy(), table["max"].to_numpy()
    mlo, mhi = table["min_lower"].to_numpy(), table["min_upper"].to_numpy()
    Mlo, Mhi = table["max_lower"].to_numpy(), table["max_upper"].to_numpy()
    sel = live & normal
    mid = 0.5 * (lo + hi)
    mean_normal = float(np.mean(mid[sel])) if sel.any() else float("nan")
    floor = ETA_FLOOR * mean_normal if np.isfinite(mean_normal) and mean_normal > 0 else 0.0
    s_lo = float(np.mean(0.5 * (mlo + Mlo)[sel])) if sel.any() else float("nan")
    s_hi = float(np.mean(0.5 * (mhi + Mhi)[sel])) if sel.any() else float("nan")
    with np.errstate(divide="ignore", invalid="ignore"):
        # eta = 2 (M - m) / (M + m) grows with M and falls with m (m >= 0)
        e_lo_n = np.where(mhi + Mlo > 0, 2 * np.maximum(Mlo - mhi, 0) / (Mlo + mhi), 0.0)
        e_hi_n = np.where(mlo + Mhi > 2 * floor, 2 * (Mhi - mlo) / (Mhi + mlo), np.inf)
        e_lo_t = np.maximum(Mlo - mhi, 0) / s_hi
        e_hi_t = np.where(s_lo > 0, (Mhi - mlo) / s_lo, np.inf)
    # the point estimate is the one every sweep reports (fneopt.bounds.add_eta, auto normalisation)
    eta = add_eta(table, "auto")[0]["eta"].to_numpy().copy()
    e_lo = np.where(normal, e_lo_n, e_lo_t)
    e_hi = np.where(normal, e_hi_n, e_hi_t)
    eta[~live] = np.nan
    e_lo[~live] = np.nan
    e_hi[~live] = np.nan
    table = table.assign(eta=eta, eta_lower=e_lo, eta_upper=e_hi)
    ok = live & np.isfinite(eta)
    bound = float(np.max(np.maximum(eta[ok] - e_lo[ok], e_hi[ok] - eta[ok]), initial=0.0))
    return table, bound
