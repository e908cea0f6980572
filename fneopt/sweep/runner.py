"""Chunks of objectives on a pool of workers: threads (HiGHS and Clarabel release the GIL) or dask.

A chunk is a few objectives (column, +1 max / -1 min) solved by one worker's
:class:`~fneopt.sweep.paths.ObjectiveSolver`; its summary (:func:`solve_chunk`) is what the sweep
absorbs and what the checkpoint stores. Workers take the next chunk when they finish one (dynamic
load balancing: LPs differ ~10x in cost).
"""

from __future__ import annotations

import threading
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from fneopt.sweep.checkpoint import chunk_key
from fneopt.sweep.paths import PATHS, ObjectiveSolver, PathSettings
from fneopt.sweep.repair import Certifier

RESIDUAL_NAMES = ("force_balance", "torque_balance", "stress", "nonnegativity", "coulomb", "cone")


@dataclass(frozen=True)
class Stage:
    """How one batch of objectives is solved: its name (part of the chunk keys), the first routed
    path, whether wide answers are deferred, and the proven normal-force maxima for the certificates."""

    name: str
    start: int = 0
    defer: bool = False
    fn_max: np.ndarray | None = None


def solve_chunk(solver: ObjectiveSolver, cols: np.ndarray, senses: np.ndarray, stage: Stage) -> dict[str, np.ndarray]:
    """Solve one chunk of objectives (column, +1 max / -1 min) and summarise it for the sweep."""
    model = solver.model
    solver.fn_max = stage.fn_max
    k = len(cols)
    out = {"cols": np.asarray(cols, dtype=np.int64), "senses": np.asarray(senses, dtype=np.int8),
           "lower": np.empty(k), "upper": np.empty(k), "path": np.empty(k, dtype=np.int8),
           "solves": np.zeros(len(PATHS), dtype=np.int64),
           "attained_min": np.full(model.n_contacts, np.inf), "worst_residuals": np.zeros(len(RESIDUAL_NAMES))}
    deferred, ys, zs = [], [], []
    for n, (col, sense) in enumerate(zip(cols, senses)):
        c = np.zeros(model.n_vars)
        c[int(col)] = 1.0
        answer = solver.solve(c, "max" if sense > 0 else "min", start=stage.start, defer=stage.defer)
        out["lower"][n], out["upper"][n], out["path"][n] = answer.lower, answer.upper, answer.path
        out["solves"] += answer.solves
        if answer.x is not None:
            np.minimum(out["attained_min"], answer.x[:model.n_contacts], out=out["attained_min"])
        if answer.residuals is not None:
            np.maximum(out["worst_residuals"], list(answer.residuals.as_dict().values()), out=out["worst_residuals"])
        if answer.duals is not None:  # only a deferred answer carries its multipliers
            deferred.append(n)
            ys.append(answer.duals[0])
            zs.append(answer.duals[1] if answer.duals[1] is not None else np.zeros(model.G.shape[0]))
    out["deferred"] = np.asarray(deferred, dtype=np.int64)
    out["deferred_y"] = np.asarray(ys, dtype=float).reshape(len(deferred), model.A_eq.shape[0])
    out["deferred_z"] = np.asarray(zs, dtype=float).reshape(len(deferred), model.G.shape[0])
    return out


@contextmanager
def chunk_runner(model, cert: Certifier, settings: PathSettings, n_workers: int, scheduler: str | None,
                 use_dask: bool, store, bar, chunk_size: int):
    """A function ``run(objectives, stage, skip=None)`` that yields finished chunks (from the checkpoint or solved).

    ``skip(col, sense)``: asked (thread pools only) for every objective of a chunk just before it is handed to a
    worker; objectives it answers True for are left out (a chunk left empty is not solved, nor yielded). It sees
    what the chunks finished so far proved, which a list fixed before the run cannot (a network of one minimum
    that shows another at ~0).
    """

    def todo_and_done(objectives, stage):
        """Chunks already in the checkpoint, and (key, cols, senses) of those still to solve."""
        done, todo = [], []
        for s in range(0, len(objectives), int(chunk_size)):
            part = objectives[s:s + int(chunk_size)]
            cols = np.array([o[0] for o in part], dtype=np.int64)
            senses = np.array([o[1] for o in part], dtype=np.int8)
            key = chunk_key(cols, senses, stage.name)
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

    # one BLAS thread per worker: the workers take the cores (oversubscribed, a 3D sweep spent 10.8 of 63
    # CPU-minutes in the kernel); process-wide while the sweep runs, restored after
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        yield from _runners(model, cert, settings, n_workers, scheduler, use_dask, todo_and_done, finished, bar)


def _runners(model, cert, settings, n_workers, scheduler, use_dask, todo_and_done, finished, bar=None):
    """The dask or the thread-pool ``run`` of :func:`chunk_runner` (a generator yielding it once)."""
    if scheduler is not None or use_dask:
        from fneopt.scan import dask_client

        with dask_client(scheduler, n_workers, 1) as client:
            [model_f] = client.scatter([model], broadcast=True)
            [interior_f] = client.scatter([cert.interior], broadcast=True)

            def run(objectives, stage, skip=None):  # skip: every chunk is submitted at once here
                from dask.distributed import as_completed

                done, todo = todo_and_done(objectives, stage)
                yield from done
                futures = {client.submit(_dask_chunk, model_f, interior_f, settings, cols, senses, stage, pure=False): key
                           for key, cols, senses in todo}
                for future in as_completed(futures):
                    yield finished(futures[future], future.result())

            yield run
        return

    local = threading.local()

    def solver() -> ObjectiveSolver:
        if not hasattr(local, "solver"):
            local.solver = ObjectiveSolver(model, cert, settings)
        return local.solver

    with ThreadPoolExecutor(n_workers) as pool:

        def submit(cols, senses, stage):
            return pool.submit(lambda: solve_chunk(solver(), cols, senses, stage))

        def run(objectives, stage, skip=None):
            done, todo = todo_and_done(objectives, stage)
            yield from done
            queue = iter(todo)
            futures = {}

            def submit_next() -> bool:
                """Hand the next chunk with something left to solve to a worker; False when none is left."""
                for key, cols, senses in queue:
                    if skip is not None:
                        keep = np.array([not skip(int(c), int(s)) for c, s in zip(cols, senses)], dtype=bool)
                        if bar is not None and not keep.all():
                            bar.update(int(np.sum(~keep)))
                        if not keep.any():
                            continue
                        cols, senses = cols[keep], senses[keep]  # stored under the full chunk's key: a resumed
                        # run finds other columns there and solves it again (never a wrong answer)
                    futures[submit(cols, senses, stage)] = key
                    return True
                return False

            # keep two chunks per worker in flight: dynamic balancing without a long queue
            while len(futures) < 2 * n_workers and submit_next():
                pass
            while futures:
                ready, _ = wait(futures, return_when=FIRST_COMPLETED)
                for future in ready:
                    key = futures.pop(future)
                    yield finished(key, future.result())
                    submit_next()

        yield run


#: per worker thread: the last (model, settings) key and its solver (threads of one dask worker never share one)
_WORKER_SOLVERS = threading.local()


def _dask_chunk(model, interior, settings: PathSettings, cols, senses, stage):
    """Worker side of a dask chunk: one certifier and solver per worker thread, reused across chunks."""
    from threadpoolctl import threadpool_limits

    key = (id(model), id(interior), settings.error, settings.paths, settings.refine)
    if getattr(_WORKER_SOLVERS, "key", None) != key:
        _WORKER_SOLVERS.solver = ObjectiveSolver(model, Certifier(model, interior=interior), settings)
        _WORKER_SOLVERS.key = key
    with threadpool_limits(1):  # one BLAS thread per worker process
        return solve_chunk(_WORKER_SOLVERS.solver, cols, senses, stage)
