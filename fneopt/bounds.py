"""Per-contact force bounds (min and max of every force component) and the indeterminacy eta.

The sweep (a force-variability analysis, as COBRApy's ``flux_variability_analysis``):

1. every max LP is solved (warm-started in one session per thread);
2. every verified solution is a feasible force network, so it *attains* its values: it bounds
   each component's max from below and min from above;
3. a normal force that is ~0 at any feasible point has min 0, proven by ``fn >= 0`` (no LP);
4. the remaining min LPs are solved.

Every reported bound is therefore attained by a verified force network (the one from its own
LP, or for skipped mins a network whose value is within ``zero_tol`` of 0), and optimal by the
solver's optimality certificate. The result carries the worst residuals over all those networks.
"""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from fneopt.errors import SolverError, VerificationError
from fneopt.model import ForceModel, Residuals
from fneopt.solve import SolverOptions, Status, VerifyTolerance, get_backend, minimize
from fneopt.solve.verified import verify_outcome

#: scaled value below which a normal force counts as zero for proving min fn = 0
ZERO_TOL = 1e-9

#: HiGHS LPs with at least this many variables are solved cold by interior point + crossover instead
#: of hot-started simplex (per-LP break-even measured near 2200 variables on 2D jammed packings)
IPM_MIN_VARS = 3000


@dataclass(frozen=True)
class BoundsResult:
    """Bounds of every force component.

    Attributes
    ----------
    table
        DataFrame indexed by (contact, component) with columns ``i``, ``j`` (grain ids), ``min``,
        ``max`` (force units), ``eta`` and ``status`` (``optimal``, ``unbounded`` or ``rattler``:
        pruned contacts, which carry zero force in every balanced network).
    eta_mean
        Mean eta over all components with a defined eta.
    eta_mean_by_component
        The same per component (``n``, ``t``, ``t1``, ``t2``).
    residuals
        Componentwise worst residuals over every force network behind a bound.
    lps_solved, lps_skipped
        How many optimisations ran, and how many mins were proven without one.
    fallbacks
        Optimisations the chosen backend left inaccurate, re-solved by another (HiGHS for LPs).
    seconds
        Wall time of the sweep.
    backend
        Solver used.
    normalisation
        How eta was normalised (``midrange``, ``mean-normal`` or ``scale=<value>``).
    undefined_eta
        Number of components whose eta is undefined (midrange ~0, or unbounded).
    zero_tol
        Absolute error bound (force units) of mins proven by a point at ~0.
    duality_gap
        Largest gap (force units) between a bound and what the solver's multipliers prove about it
        by weak duality (:func:`fneopt.certificates.upper_bound`): every solved bound is within it
        of the exact one. HiGHS: ~1e-10 (a larger gap triggers a cold re-solve); Clarabel: its
        accuracy; NaN for backends without multipliers (OSQP, cvxpy).
    """

    table: pd.DataFrame
    eta_mean: float
    eta_mean_by_component: dict[str, float]
    residuals: Residuals
    lps_solved: int
    lps_skipped: int
    fallbacks: int
    seconds: float
    backend: str
    normalisation: str
    undefined_eta: int
    zero_tol: float
    model_summary: dict[str, Any]
    duality_gap: float = float("nan")

    def for_component(self, component: str = "n") -> pd.DataFrame:
        """Rows of one component, indexed by contact id."""
        return self.table.xs(component, level="component")

    @property
    def n_solves(self) -> int:
        """Optimisations run (the vocabulary of every other result)."""
        return self.lps_solved

    def summary(self) -> dict[str, Any]:
        """Alias of :meth:`as_dict`."""
        return self.as_dict()

    def as_dict(self) -> dict[str, Any]:
        """The figures (everything but the table), JSON-ready."""
        return {
            "n_solves": self.lps_solved,
            "eta_mean": self.eta_mean,
            "eta_mean_by_component": self.eta_mean_by_component,
            "undefined_eta": self.undefined_eta,
            "lps_solved": self.lps_solved,
            "lps_skipped": self.lps_skipped,
            "fallbacks": self.fallbacks,
            "seconds": self.seconds,
            "backend": self.backend,
            "normalisation": self.normalisation,
            "residuals": self.residuals.as_dict(),
            "max_residual": self.residuals.max,
            "zero_tol": self.zero_tol,
            "duality_gap": self.duality_gap,
        }


class _Estimates:
    """Best known values per column: attained max (lower estimate) and attained min (upper estimate)."""

    def __init__(self, n: int):
        self.attained_max = np.full(n, -np.inf)
        self.attained_min = np.full(n, np.inf)
        self.worst = np.zeros(6)
        self.worst_gap = float("nan")
        self.lock = threading.Lock()

    def absorb(self, x: np.ndarray, res: Residuals, gap: float) -> None:
        with self.lock:
            np.maximum(self.attained_max, x, out=self.attained_max)
            np.minimum(self.attained_min, x, out=self.attained_min)
            self.worst = np.maximum(self.worst, list(res.as_dict().values()))
            if np.isfinite(gap):
                self.worst_gap = max(gap, self.worst_gap) if np.isfinite(self.worst_gap) else gap


def contact_bounds(
    model: ForceModel,
    *,
    solver: str = "auto",
    options: SolverOptions | None = None,
    tolerance: VerifyTolerance | None = None,
    components: tuple[str, ...] | None = None,
    contacts: np.ndarray | None = None,
    normalisation: str | float = "auto",
    threads: int = 1,
    progress: bool = False,
) -> BoundsResult:
    """Min and max of every force component over the force polytope of ``model``.

    Parameters
    ----------
    model
        From :func:`fneopt.model.build_model`.
    solver
        Backend name (``auto``, ``highs``, ``clarabel``, ``osqp``, ``cvxpy``, ``cvxpy-highs``).
    options, tolerance
        Solver options and the verification tolerances every force network must pass (default:
        the backend's, 1e-6 relative; OSQP 1e-3, its figures reported in ``residuals``). Without
        ``options``, HiGHS models of at least ``IPM_MIN_VARS`` variables use ``lp_method="ipm"``
        (cold interior point + crossover per LP: still vertex-exact, 2.4x faster per LP than the
        hot-started simplex at 5581 variables).
    components
        Subset of the model's components (``n``, ``t``, ``t1``, ``t2``); default all.
    contacts
        Input contact ids to bound (default all); the others are left out of the table.
    normalisation
        ``midrange`` (eta = (max - min) / ((max + min) / 2)), ``mean-normal`` (divide by the mean
        normal-force midrange), ``auto`` (midrange for normal forces, mean-normal for tangential
        ones, whose midrange is ~0 by symmetry), or a positive number (divide by it, force units). Midranges
        smaller than 1e-9 of the mean normal force give an undefined (NaN) eta, counted in
        ``undefined_eta``, never a silent division by ~0.
    threads
        Parallel sessions (HiGHS releases the GIL, so 2 threads use both cores).
    progress
        Show a progress bar (tqdm) on stderr.

    Raises
    ------
    InfeasibleError, SolverError, VerificationError
        From the first failing solve.
    """
    start = time.perf_counter()
    names = components or model.component_names
    unknown = [c for c in names if c not in model.component_names]
    if unknown:
        from fneopt.errors import ModelError

        raise ModelError(f"unknown components {unknown}; this model has {list(model.component_names)}")
    backend = get_backend(solver, model)
    if tolerance is None:
        tolerance = VerifyTolerance(backend.default_verify, backend.default_verify)
    rows, asked = contact_rows(model, contacts)
    cols = np.concatenate([model.columns(c)[rows] for c in names]) if len(rows) else np.zeros(0, dtype=int)

    est = _Estimates(model.n_vars)
    lower = np.full(model.n_vars, np.nan)
    upper = np.full(model.n_vars, np.nan)
    counter = {"solved": 0, "fallbacks": 0}
    bar = _progress_bar(2 * len(cols), progress)

    fallbacks: list = []

    def run(session, col: int, sense: float) -> None:
        c = np.zeros(model.n_vars)
        c[col] = sense
        try:
            sol = minimize(session, c, tolerance)
        except (SolverError, VerificationError) as exc:
            if isinstance(exc, SolverError) and exc.status != Status.INACCURATE.value:
                raise
            if isinstance(exc, VerificationError) and backend.name == "highs":
                # a hot-started 'optimal' that its own duals do not prove: the same LP, cold; its
                # answer stands, with the gap its duals leave reported
                cold = backend.open(model, options)
                sol = verify_outcome(model, cold.minimize(c), c, cold.backend, tolerance)
            else:
                # interior point stalled short of its tolerance: re-solve this one elsewhere
                sol = minimize(_fallback_session(model, backend.name, options, fallbacks), c, tolerance)
            with est.lock:
                counter["fallbacks"] += 1
        with est.lock:
            counter["solved"] += 1
        if sol.status is Status.UNBOUNDED:
            (upper if sense < 0 else lower)[col] = np.inf if sense < 0 else -np.inf
        else:
            est.absorb(sol.x, sol.residuals, sol.gap)
            value = sol.x[col]
            if sense < 0:
                upper[col] = value
            else:
                lower[col] = value
        if bar is not None:
            bar.update(1)

    n_threads = max(1, int(threads))
    options = _lp_options(model, backend.name, options)
    sessions = [backend.open(model, options) for _ in range(n_threads)]

    def sweep(tasks: list[tuple[int, float]], skip_min: bool) -> None:
        chunks = [tasks[k::n_threads] for k in range(n_threads)]

        def worker(k: int) -> None:
            for col, sense in chunks[k]:
                if skip_min and _min_proven(model, est, col):
                    continue
                run(sessions[k], col, sense)

        if n_threads == 1:
            worker(0)
        else:
            with ThreadPoolExecutor(n_threads) as pool:
                list(pool.map(worker, range(n_threads)))

    sweep([(int(col), -1.0) for col in cols], skip_min=False)
    sweep([(int(col), 1.0) for col in cols], skip_min=True)
    normal_cols = set(model.columns("n").tolist())
    skipped = 0
    for col in cols:
        if np.isnan(lower[col]) and int(col) in normal_cols:
            lower[col] = 0.0
            skipped += 1
    if bar is not None:
        bar.update(skipped)
        bar.close()

    table = bounds_table(model, names, rows, lower, upper, asked)
    table, eta_by, undefined, norm_name = add_eta(table, normalisation)
    finite = table.loc[table["status"] != "rattler", "eta"]
    eta_mean = float(finite.mean()) if finite.notna().any() else float("nan")
    return BoundsResult(
        table=table,
        eta_mean=eta_mean,
        eta_mean_by_component=eta_by,
        residuals=Residuals(*est.worst.tolist()),
        lps_solved=counter["solved"],
        lps_skipped=skipped,
        fallbacks=counter["fallbacks"],
        seconds=time.perf_counter() - start,
        backend=backend.name,
        normalisation=norm_name,
        undefined_eta=undefined,
        zero_tol=ZERO_TOL * model.force_scale,
        model_summary=model.summary(),
        duality_gap=est.worst_gap * model.force_scale,
    )


def _lp_options(model: ForceModel, backend: str, options: SolverOptions | None) -> SolverOptions | None:
    """Large LPs on HiGHS go to interior point + crossover unless the caller chose otherwise."""
    if backend != "highs" or options is not None or model.n_vars < IPM_MIN_VARS:
        return options
    return SolverOptions(lp_method="ipm")


def _fallback_session(model: ForceModel, failed: str, options: SolverOptions | None, cache: list):
    """A cold session of another backend for objectives the first one could not finish (one per sweep).

    The choice is the sampler's (:func:`fneopt.polytope.fallback_backend`): LPs go to HiGHS
    (with the caller's options), cones, or LPs HiGHS itself failed, to a fresh Clarabel at 1e-7.
    Threads share it under a lock.
    """
    if not cache:
        from fneopt.polytope import fallback_backend

        name, fallback_options = fallback_backend(model, failed)
        session = get_backend(name).open(model, fallback_options if fallback_options is not None else options)
        cache.append(_LockedSession(session))
    return cache[0]


class _LockedSession:
    """Serialises access to a session shared between threads."""

    def __init__(self, session):
        self._session = session
        self._lock = threading.Lock()
        self.model = session.model
        self.backend = session.backend
        self.gap_tolerance = session.gap_tolerance

    def minimize(self, c):
        with self._lock:
            return self._session.minimize(c)


def _min_proven(model: ForceModel, est: _Estimates, col: int) -> bool:
    """min fn = 0 is proven by fn >= 0 once a verified network has fn ~ 0."""
    return col < model.n_contacts and est.attained_min[col] <= ZERO_TOL


def _progress_bar(total: int, show: bool):
    if not show or total == 0:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="bounds", unit="LP", leave=False)


def contact_rows(model: ForceModel, contacts) -> tuple[np.ndarray, np.ndarray | None]:
    """Model rows of the asked-for input contact ids (every row when ``contacts`` is None), and those ids.

    Raises
    ------
    ModelError
        Ids that are neither load-bearing contacts nor pruned ones (rattlers), named.
    """
    if contacts is None:
        return np.arange(model.n_contacts), None
    try:
        asked = np.unique(np.asarray(contacts, dtype=np.int64).ravel())
    except (TypeError, ValueError):
        from fneopt.errors import ModelError

        raise ModelError(f"contacts must be integer contact ids, got {contacts!r}") from None
    known = np.concatenate([model.network.contact_id, np.asarray(model.prune_report.contacts, dtype=np.int64)])
    missing = np.setdiff1d(asked, known)
    if missing.size:
        from fneopt.errors import ModelError

        raise ModelError(f"unknown contact ids {missing[:10].tolist()}: the network has ids 0..{model.input_contacts - 1}")
    return np.flatnonzero(np.isin(model.network.contact_id, asked)), asked


def bounds_table(model: ForceModel, names, rows, lower, upper, asked: np.ndarray | None = None) -> pd.DataFrame:
    """The bounds table of model ``rows`` (columns ``lower``/``upper`` per variable, scaled), with rattler rows.

    ``asked``: input ids the caller asked for; rattlers among them get rows (all rattlers when None).
    """
    net = model.network
    records = []
    for comp in names:
        cols = model.columns(comp)[rows]
        records.append(pd.DataFrame({
            "contact": net.contact_id[rows],
            "component": comp,
            "i": net.grain_id[net.i[rows]],
            "j": net.grain_id[net.j[rows]],
            "min": lower[cols] * model.force_scale,
            "max": upper[cols] * model.force_scale,
            "status": np.where(np.isinf(upper[cols]) | np.isinf(lower[cols]), "unbounded", "optimal"),
        }))
    return with_rattlers(model, names, pd.concat(records, ignore_index=True), asked)


def with_rattlers(model: ForceModel, names, table: pd.DataFrame, asked: np.ndarray | None = None,
                  extra: dict | None = None) -> pd.DataFrame:
    """``table`` with a zero row per pruned contact (status ``rattler``) that was asked for, indexed and sorted.

    ``extra``: more columns of the rattler rows (all zero, e.g. the certified interval columns).
    """
    pruned = np.asarray(model.prune_report.contacts, dtype=np.int64)
    ij = np.asarray(model.prune_report.contact_grains, dtype=np.int64).reshape(-1, 2)
    if asked is not None and pruned.size:
        keep = np.isin(pruned, asked)
        pruned, ij = pruned[keep], ij[keep]
    if pruned.size:
        rat = [pd.DataFrame({"contact": pruned, "component": comp, "i": ij[:, 0], "j": ij[:, 1],
                             "min": 0.0, "max": 0.0, "status": "rattler", **(extra or {})}) for comp in names]
        table = pd.concat([table] + rat, ignore_index=True)
    order = {c: k for k, c in enumerate(model.component_names)}
    table = table.assign(_o=table["component"].map(order)).sort_values(["contact", "_o"]).drop(columns="_o")
    return table.set_index(["contact", "component"])


def eta(minimum: np.ndarray, maximum: np.ndarray, scale: np.ndarray | float | None = None,
        floor: float = 0.0) -> np.ndarray:
    """Indeterminacy (max - min) / scale, scale = midrange (max + min) / 2 unless given.

    Entries whose scale is at most ``floor`` (or infinite bounds) are NaN.
    """
    minimum = np.asarray(minimum, dtype=float)
    maximum = np.asarray(maximum, dtype=float)
    denom = 0.5 * (maximum + minimum) if scale is None else np.broadcast_to(np.asarray(scale, dtype=float),
                                                                            minimum.shape)
    out = np.full(minimum.shape, np.nan)
    ok = np.isfinite(minimum) & np.isfinite(maximum) & (np.abs(denom) > floor)
    out[ok] = (maximum[ok] - minimum[ok]) / np.abs(denom[ok])
    return out


def add_eta(table: pd.DataFrame, normalisation: str | float):
    live = table["status"] != "rattler"
    normal = table.index.get_level_values("component") == "n"
    mid_normal = 0.5 * (table.loc[live & normal, "min"] + table.loc[live & normal, "max"])
    mean_normal = float(mid_normal[np.isfinite(mid_normal)].mean()) if len(mid_normal) else float("nan")
    floor = 1e-9 * mean_normal if np.isfinite(mean_normal) and mean_normal > 0 else 0.0
    lo, hi = table["min"].to_numpy(), table["max"].to_numpy()
    if normalisation == "midrange":
        values = eta(lo, hi, None, floor)
        name = "midrange"
    elif normalisation == "auto":
        values = np.where(normal, eta(lo, hi, None, floor), eta(lo, hi, mean_normal, floor))
        name = "auto (normal: midrange, tangential: mean-normal)"
    elif normalisation == "mean-normal":
        values = eta(lo, hi, mean_normal, floor)
        name = "mean-normal"
    else:
        try:
            scale = float(normalisation)
        except (TypeError, ValueError):
            from fneopt.errors import ModelError

            raise ModelError(f"normalisation must be 'auto', 'midrange', 'mean-normal' or a positive number, "
                             f"got {normalisation!r}") from None
        if not scale > 0:
            from fneopt.errors import ModelError

            raise ModelError(f"an eta scale must be positive, got {scale}")
        values = eta(lo, hi, scale, 0.0)
        name = f"scale={scale:g}"
    values[~live.to_numpy()] = np.nan
    table = table.assign(eta=values)
    by = {}
    for comp in dict.fromkeys(table.index.get_level_values("component")):
        sel = (table.index.get_level_values("component") == comp) & live.to_numpy()
        vals = table.loc[sel, "eta"]
        by[comp] = float(vals.mean()) if vals.notna().any() else float("nan")
    undefined = int((table.loc[live, "eta"].isna()).sum())
    return table, by, undefined, name
