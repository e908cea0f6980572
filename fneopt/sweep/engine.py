"""Per-contact force bounds, each to a certified error, on every core: :func:`bounds`.

Phases (a force-variability analysis, as COBRApy's ``flux_variability_analysis``, but certified):

1. every maximum of a normal force, and both ends of every tangential component, one objective
   each (:class:`fneopt.sweep.paths.ObjectiveSolver`), in chunks on a pool of workers
   (:mod:`fneopt.sweep.runner`: threads, or dask.distributed); answers wider than the error are
   certified again once every normal-force maximum is known, then sent down the next path;
2. a minimum ``min fn_c`` is proven to the error ``E`` without its own solve as soon as any
   verified network has ``fn_c <= E`` (``fn >= 0`` gives the other end). A few aggregate solves,
   ``min sum fn_c`` over the still unproven contacts, prove many more at once;
3. the remaining minima, as in phase 1.

Each finished chunk can be written to a checkpoint folder (:mod:`fneopt.sweep.checkpoint`), so a
killed sweep resumes without redoing it. Signs: an objective is (column, +1) for a max, (column,
-1) for a min, everywhere.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from fneopt.errors import InfeasibleError, ModelError, NotAModelError, SolverError, require_model
from fneopt.model import ForceModel, Residuals
from fneopt.solve import SolverOptions
from fneopt.solve.base import available_cores as default_workers
from fneopt.solve.clarabel_backend import split_map
from fneopt.sweep import sampled as sampled_mod
from fneopt.sweep.checkpoint import ChunkStore, model_fingerprint
from fneopt.sweep.paths import PATHS, VERTEX_PATHS, PathSettings, route
from fneopt.sweep.repair import Certifier
from fneopt.sweep.runner import RESIDUAL_NAMES, Stage, chunk_runner
from fneopt.sweep.selection import Selection
from fneopt.sweep.table import add_eta, bounds_table, check_normalisation

#: default certified error per bound, in units of the mean normal force <f>
DEFAULT_ERROR = 1e-6
#: objectives per chunk (the unit of load balancing and of checkpointing)
CHUNK_SIZE = 8
#: in exact mode a vertex's normal force below this (scaled) proves min fn = 0 (to this error)
EXACT_ZERO_TOL = 1e-9
#: aggregate solves stop once one proves fewer minima than this many per worker
AGGREGATE_MIN_GAIN = 2
#: at most this many aggregate solves
AGGREGATE_MAX_ROUNDS = 12
#: sweeps over fewer than this fraction of the contacts keep Clarabel's iterative refinement
SUBSET_REFINE_FRACTION = 0.5
#: rounds of re-certifying deferred answers as the proven maxima tighten
RECERTIFY_ROUNDS = 2


@dataclass(frozen=True)
class BoundsResult:
    """Certified bounds of the asked-for force components.

    Attributes
    ----------
    table
        DataFrame indexed by (contact, component), contacts in input order: ``i``, ``j`` (grain
        ids), ``min``, ``max`` (force units; each attained by a verified force network), ``eta``,
        ``min_lower``, ``max_upper`` (the exact min lies in ``[min_lower, min]``, the exact max in
        ``[max, max_upper]``), ``width`` (the wider interval), ``eta_lower``, ``eta_upper`` (an
        interval that contains the eta of the exact bounds), ``status`` (``certified``:
        width <= error, ``uncertified``, ``unbounded`` or ``rattler``: a pruned contact, zero in
        every balanced network) and ``path_min``, ``path_max`` (the path behind each bound:
        :data:`fneopt.sweep.paths.PATHS`, ``proven``: a min shown by a network at ~0, ``rattler``).
    status
        ``exact`` (every bound certified to ``error`` and every optimised one a vertex, in exact
        mode), ``certified`` (every width finite and <= ``error``), ``uncertified`` (``uncertified``
        rows: count and worst width below) or ``unbounded``.
    error, exact
        Requested certified error per bound in units of ``mean_force``, and the mode.
    mean_force
        <f>: mean normal force of the model's interior point (force units), the unit of ``error``.
    worst_width, uncertified
        Largest interval of any bound (force units; inf when some interval is open), and the rows
        wider than the error.
    eta_mean, eta_mean_by_component, normalisation, undefined_eta
        Mean eta (all components with a defined eta, per component), how it was normalised, and
        how many components have none (midrange ~0, or unbounded).
    n_solves
        Solver calls per path and ``aggregate``: every call made counts.
    mins_proven
        Minima proven by a network at ~0, without their own optimisation.
    residuals
        Componentwise worst relative residuals of every network behind a bound.
    seconds, setup_seconds
        Wall time, and the part before the first objective (interior point, box, factorisation).
    backend, paths, box
        The backend asked for, the paths routed (in order), where the variable box came from.
    workers, scheduler, chunks_loaded, chunks_written
        Parallel workers, ``threads``/``dask-local``/the scheduler address, checkpointed chunks read and written.
    selection
        What was asked (contacts, region, components, sample) and how many contacts it selected.
    sampled
        <eta> with its confidence interval when a random sample of contacts was asked.
    mins_skipped
        Of ``mins_proven``, the minima queued for their own solve and left out because a network solved
        meanwhile (another minimum's) showed them at ~0 (thread pools; dask submits every chunk at once).
    """

    table: pd.DataFrame
    status: str
    error: float
    exact: bool
    mean_force: float
    worst_width: float
    uncertified: int
    eta_mean: float
    eta_mean_by_component: dict[str, float]
    normalisation: str
    undefined_eta: int
    n_solves: dict[str, int]
    mins_proven: int
    residuals: Residuals
    seconds: float
    setup_seconds: float
    backend: str
    paths: tuple[str, ...]
    box: str
    workers: int
    scheduler: str
    chunks_loaded: int
    chunks_written: int
    selection: dict[str, Any]
    sampled: sampled_mod.SampledEta | None = None
    mins_skipped: int = 0

    def for_component(self, component: str = "n") -> pd.DataFrame:
        """Rows of one component, indexed by contact id."""
        return self.table.xs(component, level="component")

    @property
    def total_solves(self) -> int:
        """Every solver call of the sweep."""
        return int(sum(self.n_solves.values()))

    def as_dict(self) -> dict[str, Any]:
        """The figures (everything but the table), JSON-ready."""
        return {
            "status": self.status, "error": self.error, "exact": self.exact, "mean_force": self.mean_force,
            "worst_width": self.worst_width,
            "worst_width_over_f": self.worst_width / self.mean_force if self.mean_force > 0 else None,
            "uncertified": self.uncertified,
            "eta_mean": self.eta_mean, "eta_mean_by_component": self.eta_mean_by_component,
            "normalisation": self.normalisation, "undefined_eta": self.undefined_eta,
            "n_solves": self.total_solves, "n_solves_by_path": dict(self.n_solves), "mins_proven": self.mins_proven,
            "mins_skipped": self.mins_skipped,
            "residuals": self.residuals.as_dict(), "max_residual": self.residuals.max,
            "seconds": self.seconds, "setup_seconds": self.setup_seconds,
            "backend": self.backend, "paths": list(self.paths), "box": self.box,
            "workers": self.workers, "scheduler": self.scheduler,
            "chunks_loaded": self.chunks_loaded, "chunks_written": self.chunks_written,
            "selection": self.selection, "sampled_eta": self.sampled.as_dict() if self.sampled else None,
        }


def bounds(
    model: ForceModel,
    *,
    error: float = DEFAULT_ERROR,
    exact: bool = False,
    backend: str | None = None,
    contacts: tuple[int, ...] | np.ndarray | None = None,
    region: tuple[tuple[float, float], ...] | None = None,
    components: tuple[str, ...] | None = None,
    sample: int | None = None,
    seed: int | np.random.Generator | None = None,
    eta_error: float | None = None,
    normalisation: str | float = "auto",
    options: SolverOptions | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    dask: bool = False,
    checkpoint: str | os.PathLike | None = None,
    chunk_size: int = CHUNK_SIZE,
    progress: bool = False,
    certifier: Certifier | None = None,
) -> BoundsResult:
    """Min and max of the selected force components, each certified to ``error`` <f>.

    Parameters
    ----------
    model
        From :func:`fneopt.build_model`.
    error
        Certified error per bound, in units of <f> (:attr:`BoundsResult.mean_force`). A loose error
        (1e-3, with ``backend="osqp"``) is the fast mode.
    exact
        Vertex-exact bounds (LPs only): every optimised bound an optimal vertex (HiGHS crossover,
        or the simplex with ``backend="highs"``), certified to ``error``.
    backend
        ``clarabel`` (default: interior point, then crossover for what it leaves wide), ``highs``
        (hot-started simplex), ``crossover``, ``osqp`` (ADMM, for loose errors), ``cvxpy`` or
        ``cvxpy-highs`` (the reference; no multipliers, so uncertified).
    contacts, region, components
        Only these input contact ids, contacts whose contact point lies in this box (cell
        coordinates in a periodic cell, length units otherwise), these components.
    sample, seed, eta_error
        Bounds of ``sample`` random contacts (after the other filters) and <eta> with a 95%
        interval (:attr:`BoundsResult.sampled`); with ``eta_error``, Stein's two-stage sample
        whose half-width is about this fraction of <eta> (:mod:`fneopt.sweep.sampled`).
    normalisation
        eta normalisation: ``auto`` (midrange for normal forces, mean normal midrange for
        tangential ones), ``midrange``, ``mean-normal`` or a positive number (force units).
    options
        Solver options: ``tolerance`` replaces the first path's tolerance, ``max_iter`` and
        ``time_limit`` apply to every solve.
    workers, scheduler, dask
        Parallel workers (default: every core); threads unless ``dask`` (a LocalCluster of
        ``workers`` processes on loopback) or ``scheduler`` (that dask.distributed address).
    checkpoint, chunk_size
        Folder for finished chunks (a rerun resumes from it; another sweep's is refused); objectives per chunk.
    progress
        A progress bar with ETA on stderr.
    certifier
        A prebuilt :class:`fneopt.sweep.repair.Certifier` of ``model`` (reused across calls).

    Raises
    ------
    ModelError
        Bad arguments (unknown contacts, components or backend, a non-positive error, exact mode
        on cones or without a vertex backend, a sample without a seed).
    InfeasibleError
        The polytope is empty.
    SolverError
        A bound no path returned a point for (the message names the paths and their statuses).
    """
    start = time.perf_counter()
    error, paths, options, n_workers = _checked(model, error, exact, backend, normalisation, options, chunk_size,
                                                workers, sample, eta_error, dask or scheduler is not None)
    selection = Selection(contacts=None if contacts is None else tuple(int(c) for c in np.ravel(contacts)),
                          region=region, components=components, sample=sample, seed=seed)
    rows, names = selection.resolve(model)  # validates before the set-up
    cert = certifier or _certifier(model)
    m = model.n_contacts
    mean_force = float(np.mean(cert.interior.x[:m])) * model.force_scale if m else model.force_scale
    error_force = float(error) * mean_force
    store = None
    if checkpoint is not None:
        store = ChunkStore(checkpoint, {"model": model_fingerprint(model), "error": float(error),
                                        "paths": [PATHS[p] for p in paths], "tolerance": options.tolerance,
                                        "max_iter": options.max_iter, "chunk_size": int(chunk_size)})
    sweep = _Sweep(model, cert, error_force / model.force_scale, exact, paths, options, n_workers, scheduler, dask,
                   store, int(chunk_size), progress)
    setup = time.perf_counter() - start
    pilot_table = None
    if sample is not None and eta_error is not None:
        order = selection.draw_order(Selection(contacts=selection.contacts, region=region).resolve(model)[0])
        first = np.sort(order[:int(sample)])
        pilot_table = add_eta(sweep.table(first, names, error_force, np.zeros(0, np.int64)), normalisation)[0]
        total = sampled_mod.second_stage_size(pilot_table, m, float(eta_error))
        rows = np.sort(order[:total])
    table = sweep.table(rows, names, error_force, selection.asked_rattlers())
    table, eta_by, undefined, norm_name = add_eta(table, normalisation)
    live = (table["status"] != "rattler").to_numpy()
    widths = table["width"].to_numpy(float)[live]
    status, wide = _status(table, exact)
    eta_live = table["eta"].to_numpy(float)[live]
    return BoundsResult(
        table=table, status=status, error=float(error), exact=bool(exact), mean_force=mean_force,
        worst_width=float(np.max(np.where(np.isnan(widths), np.inf, widths), initial=0.0)), uncertified=wide,
        eta_mean=float(np.nanmean(eta_live)) if np.isfinite(eta_live).any() else float("nan"),
        eta_mean_by_component=eta_by, normalisation=norm_name, undefined_eta=undefined,
        n_solves=sweep.counts, mins_proven=sweep.mins_proven, residuals=Residuals(*sweep.worst_residuals.tolist()),
        seconds=time.perf_counter() - start, setup_seconds=setup, backend=backend or "clarabel",
        paths=tuple(PATHS[p] for p in paths), box=cert.box.source, workers=n_workers,
        scheduler=scheduler or ("dask-local" if dask else "threads"),
        chunks_loaded=store.loaded if store else 0, chunks_written=store.written if store else 0,
        selection=selection.describe(model, rows, names),
        sampled=sampled_mod.estimate(table, m, pilot_table, eta_error) if sample is not None else None,
        mins_skipped=sweep.mins_skipped,
    )


def _checked(model, error, exact, backend, normalisation, options, chunk_size, workers, sample, eta_error,
             on_dask: bool) -> tuple[float, tuple[int, ...], SolverOptions, int]:
    """The arguments of :func:`bounds` checked before any work: error, routed paths, options, workers."""
    require_model(model, "bounds")
    if not isinstance(model, ForceModel):
        raise NotAModelError(f"bounds takes a ForceModel of a network, got a {type(model).__name__}")
    try:
        error = float(error)
    except (TypeError, ValueError):
        raise ModelError(f"error must be a positive number (units of <f>), got {error!r}") from None
    if not (np.isfinite(error) and error > 0):
        raise ModelError(f"error must be a positive number (units of <f>), got {error!r}")
    paths = route(model, backend, exact)
    check_normalisation(normalisation)
    options = options or SolverOptions()
    if options.formulation != "auto" and not any(PATHS[p] in ("ipm", "ipm-tight") for p in paths):
        raise ModelError(f"formulation {options.formulation!r} is Clarabel's; backend {backend} does not use it")
    if options.formulation == "split" and split_map(model) is None:
        raise ModelError("formulation 'split' needs a 2D model with friction (mu > 0) and its Coulomb rows")
    if int(chunk_size) < 1:
        raise ModelError(f"chunk_size must be at least 1, got {chunk_size}")
    n_workers = default_workers() if workers is None else int(workers)
    if n_workers < 1:
        raise ModelError(f"workers must be at least 1, got {workers}")
    if eta_error is not None and (sample is None or not (np.isfinite(eta_error) and eta_error > 0)):
        raise ModelError(f"eta_error needs a sample and must be a positive fraction, got {eta_error!r}")
    if sample is not None and int(sample) < 2:
        raise ModelError(f"a sample needs at least 2 contacts for an interval, got {sample}")
    if on_dask:
        from fneopt.scan import require_dask

        require_dask()
    return error, paths, options, n_workers


def _status(table: pd.DataFrame, exact: bool) -> tuple[str, int]:
    """The run's status and how many live rows are not certified (the rows' own verdict, :func:`bounds_table`:
    wider than the error, NaN or unbounded)."""
    live = table[table["status"] != "rattler"]
    wide = int(np.sum(live["status"] != "certified"))
    if (live["status"] == "unbounded").any():
        return "unbounded", wide
    if wide:
        return "uncertified", wide
    vertices = set(live["path_min"]) | set(live["path_max"]) <= set(VERTEX_PATHS) | {"proven"}
    return ("exact" if exact and vertices else "certified"), 0


def _certifier(model: ForceModel) -> Certifier:
    """The sweep's certifier; an empty polytope is reported in the model's words (what is imposed).

    The relative-interior search runs on a homogenised LP, where an empty polytope can stall the
    solver instead of being proven empty: then a plain feasibility LP (HiGHS) decides.
    """
    from fneopt.solve import Status, get_backend
    from fneopt.solve.verified import describe_imposed, infeasible_error

    try:
        # the relative-interior point by Clarabel: 64 s against 306 s by HiGHS at N = 10^4 (1.4 s / 3.6 s at 1500)
        return Certifier(model, method="relative-interior", solver="clarabel")
    except InfeasibleError as exc:
        raise InfeasibleError(describe_imposed(model), exc.rows) from None
    except SolverError:
        if model.has_cones:
            raise
        outcome = get_backend("highs").open(model).minimize(np.zeros(model.n_vars))
        if outcome.status is Status.INFEASIBLE:
            raise infeasible_error(model, outcome) from None
        raise


@dataclass
class _Sweep:
    """The state of one sweep over a model: every bound found so far, per variable (scaled)."""

    model: ForceModel
    cert: Certifier
    error: float
    exact: bool
    paths: tuple[int, ...]
    options: SolverOptions
    n_workers: int
    scheduler: str | None
    dask: bool
    store: ChunkStore | None
    chunk_size: int
    progress: bool

    def __post_init__(self):
        n, m = self.model.n_vars, self.model.n_contacts
        self.ends = {key: np.full(n, np.nan) for key in ("min_lower", "min", "max", "max_upper")}
        self.path_of = {key: np.full(n, "", dtype=object) for key in ("min", "max")}
        self.attained_fn_min = np.full(m, np.inf)
        self.worst_residuals = np.zeros(len(RESIDUAL_NAMES))
        self.counts = {name: 0 for name in PATHS} | {"aggregate": 0}
        self.deferred: list[tuple[int, int, np.ndarray, np.ndarray]] = []
        self.zero_tol = min(EXACT_ZERO_TOL, self.error) if self.exact else self.error
        self.mins_proven = 0
        self.mins_skipped = 0

    def table(self, rows: np.ndarray, names: tuple[str, ...], error_force: float,
              rattlers: np.ndarray | None) -> pd.DataFrame:
        """Solve the bounds of ``rows`` (those not solved yet) and return their table (no eta yet)."""
        model = self.model
        cols = np.concatenate([model.columns(c)[rows] for c in names]).astype(np.int64) if len(rows) else np.zeros(0, int)
        todo = cols[self.path_of["max"][cols] == ""]
        if todo.size:
            self._run(todo)
        return bounds_table(model, names, rows, self.ends, self.path_of, error_force, rattlers)

    def _absorb(self, chunk: dict[str, np.ndarray]) -> None:
        for col, sense, lo, hi, path in zip(chunk["cols"], chunk["senses"], chunk["lower"], chunk["upper"],
                                            chunk["path"]):
            if sense > 0:
                self.ends["max"][col], self.ends["max_upper"][col], self.path_of["max"][col] = lo, hi, PATHS[path]
            else:
                self.ends["min_lower"][col], self.ends["min"][col], self.path_of["min"][col] = lo, hi, PATHS[path]
        for k, name in enumerate(PATHS):
            self.counts[name] += int(chunk["solves"][k])
        np.maximum(self.worst_residuals, chunk["worst_residuals"], out=self.worst_residuals)
        np.minimum(self.attained_fn_min, chunk["attained_min"], out=self.attained_fn_min)
        for n, y, z in zip(chunk["deferred"], chunk["deferred_y"], chunk["deferred_z"]):
            self.deferred.append((int(chunk["cols"][n]), int(chunk["senses"][n]), y, z))

    def _proven_maxima(self) -> np.ndarray:
        """The box's fn bounds, tightened by every certified max of a normal force (valid, wide or not)."""
        m = self.model.n_contacts
        fn_max = self.cert.box.fn_max.copy()
        known = np.isfinite(self.ends["max_upper"][:m])
        fn_max[known] = np.minimum(fn_max[known], self.ends["max_upper"][:m][known])
        return fn_max

    def _recertify(self, solver, fn_max: np.ndarray) -> list[tuple[int, int]]:
        """Certify the deferred answers again with ``fn_max``; return those still wider than the error."""
        wide = []
        for col, sense, y, z in self.deferred:
            c = np.zeros(self.model.n_vars)
            c[col] = 1.0
            if sense > 0:
                hi = solver.recertify(c, "max", (y, z), self.ends["max"][col], fn_max)[1]
                self.ends["max_upper"][col] = min(self.ends["max_upper"][col], hi)
                width = self.ends["max_upper"][col] - self.ends["max"][col]
            else:
                lo = solver.recertify(c, "min", (y, z), self.ends["min"][col], fn_max)[0]
                self.ends["min_lower"][col] = max(self.ends["min_lower"][col], lo)
                width = self.ends["min"][col] - self.ends["min_lower"][col]
            if not width <= self.error:
                wide.append((col, sense))
        return wide

    def _run(self, cols: np.ndarray) -> None:
        from fneopt.sweep.paths import ObjectiveSolver

        model, m = self.model, self.model.n_contacts
        normal = cols < m
        # the proven maxima tighten every certificate only when most contacts' maxima are computed
        refine = int(normal.sum()) < SUBSET_REFINE_FRACTION * m
        settings = PathSettings(self.error, self.paths, self.options, refine)
        first = [(int(c), 1) for c in cols] + [(int(c), -1) for c in cols[~normal]]
        bar = _bar(len(first) + int(normal.sum()), self.progress)
        solver = ObjectiveSolver(model, self.cert, settings)
        self.deferred = []
        with chunk_runner(model, self.cert, settings, self.n_workers, self.scheduler, self.dask, self.store, bar,
                          self.chunk_size) as run:
            # 1. maxima (and tangential minima); answers wider than the error wait for the maxima (a subset's
            # few maxima cannot narrow them: it escalates at once)
            for chunk in run(first, Stage("first", defer=len(self.paths) > 1 and not refine)):
                self._absorb(chunk)
            fn_max = self._proven_maxima()
            wide: list[tuple[int, int]] = []
            for _ in range(RECERTIFY_ROUNDS if self.deferred else 0):
                wide = self._recertify(solver, fn_max)
                fn_max = self._proven_maxima()
            # those still too wide: the later paths, with every proven maximum in their certificates
            self.deferred = []
            for chunk in run(wide, Stage("escalate", start=1, fn_max=fn_max)):
                self._absorb(chunk)
            fn_max = self._proven_maxima()
            solver.fn_max = fn_max
            pending = [int(c) for c in cols[normal] if self.attained_fn_min[c] > self.zero_tol]
            if bar is not None:
                bar.update(int(normal.sum()) - len(pending))
            pending = self._aggregate(solver, pending, bar)
            # 3. the remaining minima; one whose contact a network solved meanwhile shows at ~0 is proven by it
            # and skipped (the FVA trick, as in phase 2)
            for chunk in run([(k, -1) for k in pending], Stage("minima", fn_max=fn_max), skip=self._proven_min):
                self._absorb(chunk)
        for c in cols[normal]:
            if self.path_of["min"][c] == "":
                self.ends["min_lower"][c], self.ends["min"][c], self.path_of["min"][c] = 0.0, self.attained_fn_min[c], "proven"
                self.mins_proven += 1
        if bar is not None:
            bar.close()

    def _proven_min(self, col: int, sense: int) -> bool:
        """Whether a queued minimum is already proven by a network at ~0 (counted in ``mins_skipped``)."""
        proven = sense < 0 and bool(self.attained_fn_min[col] <= self.zero_tol)
        self.mins_skipped += int(proven)
        return proven

    def _aggregate(self, solver, pending: list[int], bar) -> list[int]:
        """2. Aggregate minima: one solve that drives every still-unproven normal force down at once."""
        m = self.model.n_contacts
        for _ in range(AGGREGATE_MAX_ROUNDS if len(pending) > AGGREGATE_MIN_GAIN * self.n_workers else 0):
            c = np.zeros(self.model.n_vars)
            c[pending] = 1.0
            answer = solver.solve(c, "min")
            self.counts["aggregate"] += int(answer.solves.sum())
            if answer.x is not None:
                np.minimum(self.attained_fn_min, answer.x[:m], out=self.attained_fn_min)
                np.maximum(self.worst_residuals, list(answer.residuals.as_dict().values()), out=self.worst_residuals)
            still = [k for k in pending if self.attained_fn_min[k] > self.zero_tol]
            gained, pending = len(pending) - len(still), still
            if bar is not None:
                bar.update(gained)
            if gained < AGGREGATE_MIN_GAIN * self.n_workers or not pending:
                break
        return pending


def _bar(total: int, show: bool):
    if not show or total == 0:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="bounds", unit="bound", leave=False, smoothing=0.05)
