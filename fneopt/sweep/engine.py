"""The certified bounds sweep: every asked-for min and max, each to a certified error, on every core.

Phases (a force-variability analysis, as COBRApy's ``flux_variability_analysis``, but certified):

1. every maximum of a normal force, and both ends of every tangential component, one objective
   each (:class:`fneopt.sweep.solvers.ObjectiveSolver`), in chunks on a pool of workers (threads
   by default: Clarabel and HiGHS release the GIL; or dask.distributed) with dynamic load
   balancing (a worker takes the next chunk when it is done: LPs differ ~10x in cost);
2. a minimum ``min fn_c`` is proven to the error ``E`` without its own LP as soon as any verified
   network of phase 1 has ``fn_c <= E`` (``fn >= 0`` gives the other end). A few aggregate LPs,
   ``min sum fn_c`` over the still unproven contacts, prove many more at once;
3. the remaining minima, as in phase 1.

Each finished chunk can be written to a checkpoint folder (:mod:`fneopt.sweep.checkpoint`), so a
killed sweep resumes without redoing it.
"""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from fneopt.certificates import Certifier
from fneopt.errors import ModelError
from fneopt.model import ForceModel, Residuals
from fneopt.sweep.checkpoint import ChunkStore, chunk_key, model_fingerprint
from fneopt.sweep.selection import Selection
from fneopt.sweep.solvers import PATHS, Answer, ObjectiveSolver, ipm_tolerance

RESIDUAL_NAMES = ("force_balance", "torque_balance", "stress", "nonnegativity", "coulomb", "cone")
#: default certified error per bound, in units of the mean normal force <f>
DEFAULT_ERROR = 1e-6
#: objectives per chunk (the unit of load balancing and of checkpointing)
CHUNK_SIZE = 8
#: scaled value below which a vertex's normal force proves min fn = 0 in exact mode
EXACT_ZERO_TOL = 1e-9
#: aggregate LPs stop once one proves fewer minima than this many per worker
AGGREGATE_MIN_GAIN = 2
#: at most this many aggregate LPs
AGGREGATE_MAX_ROUNDS = 12
#: sweeps over fewer than this fraction of the contacts keep Clarabel's iterative refinement
SUBSET_REFINE_FRACTION = 0.5
#: rounds of re-certifying deferred answers as the proven maxima tighten
RECERTIFY_ROUNDS = 2


@dataclass(frozen=True)
class SweepResult:
    """Certified bounds of the asked-for force components.

    Attributes
    ----------
    table
        DataFrame indexed by (contact, component), contacts in input order: ``i``, ``j`` (grain
        ids), ``min`` and ``max`` (force units; each attained by a verified force network),
        ``min_lower`` and ``max_upper`` (the certified outer ends: the exact min lies in
        ``[min_lower, min]``, the exact max in ``[max, max_upper]``), ``width`` (the wider of the two
        intervals, force units), ``eta``, ``status`` (``optimal``, ``unbounded`` or ``rattler``)
        and ``path_max`` / ``path_min`` (``ipm``, ``ipm-tight``, ``exact``, ``proven``: a min shown
        by a network at ~0, or ``rattler``).
    eta_mean, eta_mean_by_component, normalisation, undefined_eta
        As :class:`fneopt.bounds.BoundsResult`.
    error
        Requested certified error per bound, in units of ``mean_force`` (``None``: exact mode).
    mean_force
        <f>: mean normal force of the model's interior point (force units), the unit of ``error``.
    worst_width
        Largest certified interval of any bound (force units); ``worst_width / mean_force`` is at
        most ``error`` unless ``status`` says otherwise.
    n_solves
        Optimisations per path (``ipm``, ``ipm-tight``, ``exact``, ``aggregate``).
    mins_proven
        Minima proven by a network at ~0, without their own optimisation.
    residuals
        Componentwise worst relative residuals of every network behind a bound
        (:class:`fneopt.model.Residuals`).
    seconds, setup_seconds
        Wall time of the sweep, and the part spent before the first objective (interior point,
        box, factorisation).
    workers, scheduler
        Parallel workers, and ``threads``, ``dask-local`` or the scheduler address.
    chunks_loaded, chunks_written
        Checkpointed chunks read from an earlier run, and written by this one.
    selection
        What was asked (contacts, region, components, sample).
    status
        ``certified`` (every bound within ``error``), ``uncertified`` (some interval is wider:
        open networks give the certificate no finite box; see ``width``), ``exact`` (vertex-exact
        mode) or ``unbounded`` (some bound is infinite).
    """

    table: pd.DataFrame
    eta_mean: float
    eta_mean_by_component: dict[str, float]
    normalisation: str
    undefined_eta: int
    error: float | None
    mean_force: float
    worst_width: float
    n_solves: dict[str, int]
    mins_proven: int
    residuals: Residuals
    seconds: float
    setup_seconds: float
    workers: int
    scheduler: str
    chunks_loaded: int
    chunks_written: int
    selection: dict[str, Any]
    status: str

    def for_component(self, component: str = "n") -> pd.DataFrame:
        """Rows of one component, indexed by contact id."""
        return self.table.xs(component, level="component")

    def as_dict(self) -> dict[str, Any]:
        """The figures (everything but the table), JSON-ready."""
        return {
            "status": self.status,
            "eta_mean": self.eta_mean,
            "eta_mean_by_component": self.eta_mean_by_component,
            "normalisation": self.normalisation,
            "undefined_eta": self.undefined_eta,
            "error": self.error,
            "mean_force": self.mean_force,
            "worst_width": self.worst_width,
            "worst_width_over_f": self.worst_width / self.mean_force if self.mean_force > 0 else None,
            "n_solves": int(sum(self.n_solves.values())),
            "n_solves_by_path": dict(self.n_solves),
            "mins_proven": self.mins_proven,
            "residuals": self.residuals.as_dict(),
            "max_residual": self.residuals.max,
            "seconds": self.seconds,
            "setup_seconds": self.setup_seconds,
            "workers": self.workers,
            "scheduler": self.scheduler,
            "chunks_loaded": self.chunks_loaded,
            "chunks_written": self.chunks_written,
            "selection": self.selection,
        }


def default_workers() -> int:
    """Every core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def certified_bounds(
    model: ForceModel,
    *,
    error: float | None = DEFAULT_ERROR,
    selection: Selection | None = None,
    normalisation: str | float = "auto",
    workers: int | None = None,
    scheduler: str | None = None,
    dask: bool = False,
    checkpoint: str | os.PathLike | None = None,
    chunk_size: int = CHUNK_SIZE,
    progress: bool = False,
    certifier: Certifier | None = None,
) -> SweepResult:
    """Min and max of the selected force components, each certified to ``error`` <f>.

    Parameters
    ----------
    model
        From :func:`fneopt.model.build_model`.
    error
        Certified error per bound in units of <f> (see :attr:`SweepResult.mean_force`); ``None``:
        vertex-exact (HiGHS interior point + crossover per LP; LPs only).
    selection
        Which contacts and components (:class:`fneopt.sweep.selection.Selection`; default all).
    normalisation
        eta normalisation, as :func:`fneopt.bounds.contact_bounds`.
    workers
        Parallel workers (default: every core). Threads unless ``dask`` or ``scheduler``.
    scheduler, dask
        Run the chunks on dask.distributed: on the scheduler at this address, or (``dask`` True)
        on a LocalCluster of ``workers`` processes on loopback.
    checkpoint
        Folder for finished chunks: a rerun resumes from it (refused if it is another sweep's).
    chunk_size
        Objectives per chunk.
    progress
        A progress bar with ETA on stderr.
    certifier
        A prebuilt :class:`fneopt.certificates.Certifier` of ``model`` (reused across calls).

    Returns
    -------
    SweepResult

    Raises
    ------
    ModelError
        Bad arguments (unknown contacts or components, a non-positive error, exact mode on cones).
    InfeasibleError
        The polytope is empty.
    FneoptError
        A bound no path could certify (the message names the widths reached).
    """
    from fneopt.bounds import add_eta, bounds_table

    start = time.perf_counter()
    if not isinstance(model, ForceModel):
        raise ModelError(f"certified_bounds needs a ForceModel (fneopt.build_model(network)), got {type(model).__name__}")
    exact = error is None
    if not exact and not (np.isfinite(error) and error > 0):
        raise ModelError(f"error must be a positive number (units of <f>), got {error!r}")
    if exact and model.has_cones:
        raise ModelError("exact (vertex) bounds need an LP; with 3D cones give a certified error instead")
    if int(chunk_size) < 1:
        raise ModelError(f"chunk_size must be at least 1, got {chunk_size}")
    selection = selection or Selection()
    rows, names = selection.resolve(model)
    normalisation = _check_normalisation(normalisation)
    n_workers = default_workers() if workers is None else int(workers)
    if n_workers < 1:
        raise ModelError(f"workers must be at least 1, got {workers}")

    # the relative-interior point by Clarabel: 64 s against 306 s by HiGHS at N = 10^4 (1.4 s / 3.6 s at 1500)
    cert = certifier or _certifier(model)
    m = model.n_contacts
    mean_force_scaled = float(np.mean(cert.interior.x[:m])) if m else 1.0
    error_scaled = np.inf if exact else float(error) * mean_force_scaled
    zero_tol = EXACT_ZERO_TOL if exact else error_scaled

    store = None
    if checkpoint is not None:
        store = ChunkStore(checkpoint, {"model": model_fingerprint(model), "error": error,
                                        "chunk_size": int(chunk_size)})
    lower = np.full(model.n_vars, np.nan)  # certified lower end of min / max, per column
    upper = np.full(model.n_vars, np.nan)
    attained_max = np.full(model.n_vars, np.nan)  # value of the verified network behind each max
    attained_min_val = np.full(model.n_vars, np.nan)
    path_max = np.full(model.n_vars, -1)
    path_min = np.full(model.n_vars, -1)
    attained_fn_min = np.full(m, np.inf)
    counts = {name: 0 for name in PATHS} | {"aggregate": 0}
    worst_residuals = np.zeros(len(RESIDUAL_NAMES))

    def absorb(chunk: dict[str, np.ndarray]) -> None:
        for col, sense, lo, hi, path in zip(chunk["cols"], chunk["senses"], chunk["lower"], chunk["upper"],
                                            chunk["path"]):
            if sense > 0:
                lower[col], upper[col] = lo, hi
                attained_max[col] = lo
                path_max[col] = path
            else:
                attained_min_val[col] = hi
                path_min[col] = path
                lower_min[col] = lo
            counts[PATHS[int(path)]] += 1
        np.maximum(worst_residuals, chunk["worst_residuals"], out=worst_residuals)
        np.minimum(attained_fn_min, chunk["attained_min"], out=attained_fn_min)
        for n, y, z in zip(chunk["deferred"], chunk["deferred_y"], chunk["deferred_z"]):
            deferred.append((int(chunk["cols"][n]), int(chunk["senses"][n]), y, z))

    def recertify(fn_max: np.ndarray) -> list[tuple[int, int]]:
        """Certify the deferred answers again with ``fn_max``; return those still wider than the error."""
        wide = []
        for col, sense, y, z in deferred:
            c = np.zeros(model.n_vars)
            c[col] = 1.0
            if sense > 0:
                lo, hi = solver.recertify(c, "max", (y, z), attained_max[col], fn_max)
                upper[col] = min(upper[col], hi)
                width = upper[col] - lo
            else:
                lo, hi = solver.recertify(c, "min", (y, z), attained_min_val[col], fn_max)
                lower_min[col] = max(lower_min[col], lo)
                width = hi - lower_min[col]
            if width > error_scaled:
                wide.append((col, sense))
        return wide

    def proven_maxima() -> np.ndarray:
        """The box's fn bounds, tightened by every certified max of a normal force (a valid bound, wide or not)."""
        fn_max = cert.box.fn_max.copy()
        known = np.isfinite(upper[:m])
        fn_max[known] = np.minimum(fn_max[known], upper[:m][known])
        return fn_max

    lower_min = np.full(model.n_vars, np.nan)
    cols = np.concatenate([model.columns(c)[rows] for c in names]).astype(np.int64) if len(rows) else np.zeros(0, int)
    normal = cols < m
    first = [(int(c), 1) for c in cols] + [(int(c), -1) for c in cols[~normal]]
    bar = _bar(len(first) + int(normal.sum()), progress)
    setup = time.perf_counter() - start

    deferred: list[tuple[int, int, np.ndarray, np.ndarray]] = []
    # the proven maxima tighten every certificate only when most contacts' maxima are computed
    refine = int(normal.sum()) < SUBSET_REFINE_FRACTION * m
    solver = ObjectiveSolver(model, cert, error_scaled, exact, refine)
    with _runner(model, cert, error_scaled, exact, refine, n_workers, scheduler, dask, store, bar,
                 chunk_size) as run:
        # 1. maxima (and tangential minima); answers wider than the error wait for the maxima
        for chunk in run(first, Stage("first", defer=True)):
            absorb(chunk)
        fn_max = proven_maxima()
        wide: list[tuple[int, int]] = []
        for _ in range(RECERTIFY_ROUNDS):
            wide = recertify(fn_max)
            fn_max = proven_maxima()
        # those still too wide: the tighter paths, with every proven maximum in their certificates
        deferred.clear()
        for chunk in run(wide, Stage("escalate", start=1, fn_max=fn_max)):
            absorb(chunk)
        fn_max = proven_maxima()
        solver.fn_max = fn_max
        pending = [int(c) for c in cols[normal] if attained_fn_min[c] > zero_tol]
        if bar is not None:
            bar.update(int(normal.sum()) - len(pending))
        # 2. aggregate minima: one LP that drives every still-unproven normal force down at once
        for _ in range(AGGREGATE_MAX_ROUNDS if len(pending) > AGGREGATE_MIN_GAIN * n_workers else 0):
            c = np.zeros(model.n_vars)
            c[pending] = 1.0
            answer = solver.solve(c, "min")
            counts["aggregate"] += 1
            if answer.x is not None:
                np.minimum(attained_fn_min, answer.x[:m], out=attained_fn_min)
                np.maximum(worst_residuals, list(answer.residuals.as_dict().values()), out=worst_residuals)
            still = [k for k in pending if attained_fn_min[k] > zero_tol]
            gained = len(pending) - len(still)
            pending = still
            if bar is not None:
                bar.update(gained)
            if gained < AGGREGATE_MIN_GAIN * n_workers or not pending:
                break
        # 3. the remaining minima
        for chunk in run([(k, -1) for k in pending], Stage("minima", fn_max=fn_max)):
            absorb(chunk)

    proven = [int(c) for c in cols[normal] if path_min[c] < 0]
    for c in proven:
        lower_min[c] = 0.0
        attained_min_val[c] = attained_fn_min[c]
    if bar is not None:
        bar.close()

    scale = model.force_scale
    table = bounds_table(model, names, rows, attained_min_val, attained_max, selection.asked_rattlers())
    table, eta_by, undefined, norm_name = add_eta(table, normalisation)
    extra = _interval_columns(model, names, rows, lower_min, upper, path_min, path_max)
    table = table.join(extra, how="left")
    table = table.assign(width=np.maximum(table["max_upper"] - table["max"], table["min"] - table["min_lower"]))
    rattler = table["status"] == "rattler"
    table.loc[rattler, ["min_lower", "max_upper", "width"]] = 0.0
    table.loc[rattler, ["path_min", "path_max"]] = "rattler"
    widths = table["width"].to_numpy()
    finite = np.isfinite(widths)
    worst = float(np.max(widths[finite], initial=0.0))
    live = table.loc[~rattler.reindex(table.index, fill_value=False), "eta"] if len(table) else table["eta"]
    eta_mean = float(live.mean()) if live.notna().any() else float("nan")
    status = _status(table, exact, error_scaled * scale)
    return SweepResult(
        table=table, eta_mean=eta_mean, eta_mean_by_component=eta_by, normalisation=norm_name,
        undefined_eta=undefined, error=None if exact else float(error), mean_force=mean_force_scaled * scale,
        worst_width=worst, n_solves=counts, mins_proven=len(proven),
        residuals=Residuals(*worst_residuals.tolist()),
        seconds=time.perf_counter() - start, setup_seconds=setup, workers=n_workers,
        scheduler=scheduler or ("dask-local" if dask else "threads"),
        chunks_loaded=store.loaded if store else 0, chunks_written=store.written if store else 0,
        selection=selection.describe(model, rows, names), status=status,
    )


def _certifier(model: ForceModel) -> Certifier:
    """The sweep's certifier; an empty polytope is reported in the model's words (what is imposed)."""
    from fneopt.errors import InfeasibleError
    from fneopt.solve.verified import describe_imposed

    try:
        return Certifier(model, method="relative-interior", solver="clarabel")
    except InfeasibleError as exc:
        raise InfeasibleError(describe_imposed(model), exc.rows) from None


def _status(table: pd.DataFrame, exact: bool, error: float) -> str:
    """``unbounded``, ``exact``, ``certified`` or ``uncertified`` (some interval wider than the error)."""
    if (table["status"] == "unbounded").any():
        return "unbounded"
    if exact:
        return "exact"
    # rounding slack: a width of exactly the error computed in float64
    wide = table["width"].to_numpy() > error * (1 + 1e-9)
    return "uncertified" if wide.any() else "certified"


def _check_normalisation(normalisation: str | float) -> str | float:
    if isinstance(normalisation, str) and normalisation in ("auto", "midrange", "mean-normal"):
        return normalisation
    try:
        value = float(normalisation)
    except (TypeError, ValueError):
        raise ModelError(f"normalisation must be 'auto', 'midrange', 'mean-normal' or a positive number, "
                         f"got {normalisation!r}") from None
    if not value > 0:
        raise ModelError(f"an eta scale must be positive, got {value}")
    return value


def _interval_columns(model, names, rows, lower_min, upper_max, path_min, path_max) -> pd.DataFrame:
    scale = model.force_scale
    net = model.network
    frames = []
    labels = np.array(PATHS + ("proven",), dtype=object)
    for comp in names:
        cols = model.columns(comp)[rows]
        frames.append(pd.DataFrame({
            "contact": net.contact_id[rows], "component": comp,
            "min_lower": lower_min[cols] * scale, "max_upper": upper_max[cols] * scale,
            "path_min": labels[np.where(path_min[cols] < 0, len(PATHS), path_min[cols])],
            "path_max": labels[np.where(path_max[cols] < 0, len(PATHS), path_max[cols])],
        }))
    out = pd.concat(frames, ignore_index=True).set_index(["contact", "component"]) if frames else pd.DataFrame(
        columns=["min_lower", "max_upper", "path_min", "path_max"])
    return out


def _bar(total: int, show: bool):
    if not show or total == 0:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="bounds", unit="bound", leave=False, smoothing=0.05)


# ---------------------------------------------------------------------------------------- running chunks


def solve_chunk(solver: ObjectiveSolver, cols: np.ndarray, senses: np.ndarray, stage: Stage) -> dict[str, np.ndarray]:
    """Solve one chunk of objectives (column, +1 max / -1 min) and summarise it for the sweep."""
    model = solver.model
    solver.fn_max = stage.fn_max
    k = len(cols)
    out = {"cols": np.asarray(cols, dtype=np.int64), "senses": np.asarray(senses, dtype=np.int8),
           "lower": np.empty(k), "upper": np.empty(k), "path": np.empty(k, dtype=np.int8),
           "iterations": np.empty(k, dtype=np.int64), "seconds": np.empty(k), "residual": np.empty(k),
           "attained_min": np.full(model.n_contacts, np.inf), "worst_residuals": np.zeros(len(RESIDUAL_NAMES))}
    deferred, ys, zs = [], [], []
    for n, (col, sense) in enumerate(zip(cols, senses)):
        c = np.zeros(model.n_vars)
        c[int(col)] = 1.0
        answer: Answer = solver.solve(c, "max" if sense > 0 else "min", start=stage.start, defer=stage.defer)
        out["lower"][n], out["upper"][n] = answer.lower, answer.upper
        out["path"][n], out["iterations"][n] = answer.path, answer.iterations
        out["seconds"][n], out["residual"][n] = answer.seconds, answer.residual
        if answer.x is not None:
            np.minimum(out["attained_min"], answer.x[:model.n_contacts], out=out["attained_min"])
        if answer.residuals is not None:
            np.maximum(out["worst_residuals"], list(answer.residuals.as_dict().values()), out=out["worst_residuals"])
        if answer.duals is not None:
            deferred.append(n)
            ys.append(answer.duals[0])
            zs.append(answer.duals[1] if answer.duals[1] is not None else np.zeros(model.G.shape[0]))
    out["deferred"] = np.asarray(deferred, dtype=np.int64)
    out["deferred_y"] = np.asarray(ys, dtype=float).reshape(len(deferred), model.A_eq.shape[0])
    out["deferred_z"] = np.asarray(zs, dtype=float).reshape(len(deferred), model.G.shape[0])
    return out


@dataclass(frozen=True)
class Stage:
    """How one batch of objectives is solved: its name (part of the chunk keys), the first path,
    whether wide answers are deferred, and the proven normal-force maxima for the certificates."""

    name: str
    start: int = 0
    defer: bool = False
    fn_max: np.ndarray | None = None


@contextmanager
def _runner(model, cert, error_scaled, exact, refine, n_workers, scheduler, use_dask, store, bar, chunk_size):
    """A function ``run(objectives)`` that yields finished chunks (from the checkpoint or solved)."""

    def split(objectives, stage):
        size = int(chunk_size)
        for s in range(0, len(objectives), size):
            part = objectives[s:s + size]
            cols = np.array([o[0] for o in part], dtype=np.int64)
            senses = np.array([o[1] for o in part], dtype=np.int8)
            yield chunk_key(cols, senses, stage.name), cols, senses

    def stored(objectives, stage):
        """Chunks already in the checkpoint, and (key, cols, senses) of those still to solve."""
        done, todo = [], []
        for key, cols, senses in split(objectives, stage):
            chunk = store.load(key) if store is not None else None
            if chunk is not None and np.array_equal(chunk["cols"], cols) and np.array_equal(chunk["senses"], senses):
                if bar is not None:
                    bar.update(len(cols))
                done.append(chunk)
            else:
                todo.append((key, cols, senses))
        return done, todo

    def finished(key, chunk):
        if store is not None:
            store.save(key, chunk)
        if bar is not None:
            bar.update(len(chunk["cols"]))
        return chunk

    if scheduler is not None or use_dask:
        from fneopt.scan import dask_client

        with dask_client(scheduler, n_workers, 1) as client:
            [model_f] = client.scatter([model], broadcast=True)
            [interior_f] = client.scatter([cert.interior], broadcast=True)

            def run(objectives, stage):
                from dask.distributed import as_completed

                done, todo = stored(objectives, stage)
                yield from done
                futures = {client.submit(_dask_chunk, model_f, interior_f, error_scaled, exact, refine, cols, senses,
                                         stage,
                                         pure=False): key for key, cols, senses in todo}
                for future in as_completed(futures):
                    yield finished(futures[future], future.result())

            yield run
        return

    local = threading.local()

    def solver() -> ObjectiveSolver:
        if not hasattr(local, "solver"):
            local.solver = ObjectiveSolver(model, cert, error_scaled, exact, refine)
        return local.solver

    with ThreadPoolExecutor(n_workers) as pool:

        def run(objectives, stage):
            done, todo = stored(objectives, stage)
            yield from done
            queue = iter(todo)
            futures = {}
            # keep two chunks per worker in flight: dynamic balancing without a long queue
            for key, cols, senses in queue:
                futures[pool.submit(lambda c=cols, s=senses: solve_chunk(solver(), c, s, stage))] = key
                if len(futures) >= 2 * n_workers:
                    break
            while futures:
                done, _ = wait(futures, return_when=FIRST_COMPLETED)
                for future in done:
                    key = futures.pop(future)
                    yield finished(key, future.result())
                    nxt = next(queue, None)
                    if nxt is not None:
                        k2, c2, s2 = nxt
                        futures[pool.submit(lambda c=c2, s=s2: solve_chunk(solver(), c, s, stage))] = k2

        yield run


def _dask_chunk(model, interior, error_scaled, exact, refine, cols, senses, stage):
    """Worker side of a dask chunk: one certifier and solver per worker process, reused."""
    from dask.distributed import get_worker

    try:
        worker = get_worker()
        cache = worker.__dict__.setdefault("_fneopt_sweep_solvers", {})
    except ValueError:  # pragma: no cover - not on a worker
        cache = {}
    key = (id(model), error_scaled, exact, refine, threading.get_ident())
    if key not in cache:
        cache.clear()
        cache[key] = ObjectiveSolver(model, Certifier(model, interior=interior), error_scaled, exact, refine)
    return solve_chunk(cache[key], cols, senses, stage)


__all__ = ["DEFAULT_ERROR", "SweepResult", "certified_bounds", "default_workers", "ipm_tolerance", "solve_chunk"]
