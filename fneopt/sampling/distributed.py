"""Chains as Dask tasks: the same run as :func:`~fneopt.sampling.sampler.sample`, its chains spread over
the workers of a dask.distributed cluster (a LocalCluster on loopback, or a scheduler's address).

The hull and the Chebyshev centre are computed once, here; each task then runs its share of the
chains with :func:`~fneopt.sampling.sampler.sample` on the scattered reduced set, from the centre,
with its own seed (spawned from the run's :class:`numpy.random.SeedSequence`, so the run is
reproducible given the seed and the number of tasks), to its share of the ESS asked for. A task's
walk adapts on its own chains (each task is an independent sampler of the same uniform measure).
The draws come back and the diagnostics are pooled over every chain (bulk and folded ESS and rank
split R-hat of every variable), so ``mixed`` is decided on the whole run, as in one process.
"""

from __future__ import annotations

import time

import numpy as np

from fneopt.center import chebyshev_center
from fneopt.errors import ModelError
from fneopt.model import ForceModel
from fneopt.polytope import Target, reduce
from fneopt.sampling.diagnostics import RHAT_LIMIT, check_mixing
from fneopt.sampling.local_basis import reduce_local
from fneopt.sampling.sampler import SampleResult, _diagnose, choose_method, sample
from fneopt.solve import SolverOptions


def _chain_task(target: Target, poly, start: np.ndarray, n_samples: int | None, ess: float | None, chains: int,
                seed: np.random.SeedSequence, method: str, time_limit: float | None, rhat_limit: float,
                max_samples: int | None) -> dict:
    """Worker side: one :func:`sample` run of ``chains`` chains; its draws (chains, draws, dim) and figures."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        res = sample(target, n_samples, seed=np.random.default_rng(seed), chains=chains, start=start, reduced=poly,
                     method=method, ess=ess, time_limit=time_limit, rhat_limit=rhat_limit, max_samples=max_samples,
                     warn=False, threads=1)
    per = min(int(np.sum(res.chain == c)) for c in range(res.n_chains))
    w = np.stack([res.w[res.chain == c][:per] for c in range(res.n_chains)])
    return {"w": w, "thin": res.thin, "steps": res.steps, "seconds": res.seconds, "timings": res.timings,
            "walk": res.walk, "rounding_choice": res.rounding_choice, "rounding": res.rounding, "method": res.method,
            "burn_in": res.burn_in, "overrelax": res.overrelax}


def sample_on_dask(target: Target, n_samples: int | None = None, *, seed: int | np.random.SeedSequence, chains: int = 4,
                   ess: float | None = None, scheduler: str | None = None, workers: int = 2, method: str = "auto",
                   solver: str = "auto", options: SolverOptions | None = None, time_limit: float | None = None,
                   rhat_limit: float = RHAT_LIMIT, max_samples: int | None = None, warn: bool = True) -> SampleResult:
    """Uniform samples of ``target`` with the chains as Dask tasks (module docstring).

    Parameters
    ----------
    target
        Force model or bounded conic problem.
    n_samples, ess, time_limit, rhat_limit, max_samples, method, solver, options
        As :func:`~fneopt.sampling.sampler.sample`; ``n_samples`` and ``ess`` are split over the
        tasks in proportion to their chains, ``time_limit`` applies to every task.
    seed
        Integer seed or SeedSequence; one child sequence per task.
    chains
        Chains in all; ``min(workers, chains)`` tasks share them (chain counts differ by at most one).
    scheduler
        Address of a running dask.distributed scheduler; None starts a LocalCluster of ``workers``
        processes (one thread each) on loopback.
    workers
        Worker processes of the LocalCluster, and the number of tasks.
    warn
        Emit a :class:`~fneopt.sampling.diagnostics.MixingWarning` when the pooled chains have not mixed.

    Raises
    ------
    ModelError
        Bad options (as :func:`sample`), or dask.distributed missing.
    """
    from fneopt.scan import dask_client

    t0 = time.perf_counter()
    if int(workers) < 1 or int(chains) < 1:
        raise ModelError(f"need workers >= 1 and chains >= 1, got {workers} and {chains}")
    if ess is None and (n_samples is None or int(n_samples) < 1):
        raise ModelError(f"need n_samples >= 1 (or an ess target), got {n_samples}")
    method = choose_method(target, method, "auto", "coordinate")
    poly = reduce_local(target, solver, options) if method == "local" else reduce(target, solver, options)
    if poly.dim == 0:
        raise ModelError("the feasible set is a single point (dimension 0): there is nothing to sample")
    t_reduce = time.perf_counter() - t0
    center = None
    start = None
    if method != "local":
        center = chebyshev_center(target, solver=solver, options=options, reduced=poly)
        start = poly.to_full(center.w[None, :])[0]
    tasks = min(int(workers), int(chains))
    split = np.diff(np.linspace(0, int(chains), tasks + 1).round().astype(int))
    seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(int(seed))
    children = seq.spawn(tasks)
    t_pool = time.perf_counter()
    with dask_client(scheduler, int(workers), 1) as client:
        target_f, poly_f = client.scatter([target, poly], broadcast=True)
        futures = []
        for c, child in zip(split, children):
            share = c / int(chains)
            futures.append(client.submit(
                _chain_task, target_f, poly_f, start, None if n_samples is None else max(int(np.ceil(n_samples * share)), 1),
                None if ess is None else float(ess) * share, int(c), child, method, time_limit, rhat_limit, max_samples,
                pure=False))
        results = client.gather(futures)
    t_tasks = time.perf_counter() - t_pool
    per = min(r["w"].shape[1] for r in results)
    w = np.concatenate([r["w"][:, :per] for r in results], axis=0)               # (chains, per, dim)
    td = time.perf_counter()
    diag = _diagnose(poly, w, rhat_limit, ess)
    if warn:
        check_mixing(diag, stacklevel=2)
    first = results[0]
    chain = np.repeat(np.arange(w.shape[0]), per)
    timings = {"reduce": t_reduce, "centre": t_pool - t0 - t_reduce, "tasks": t_tasks,
               "diagnostics": time.perf_counter() - td}
    walk = {"tasks": tasks, "chains_per_task": split.tolist(), "per_task": [r["walk"] for r in results],
            "task_seconds": [r["seconds"] for r in results]}
    return SampleResult(w=w.reshape(-1, poly.dim), chain=chain, diagnostics=diag, center=center,
                        rounding=first["rounding"], poly=poly, thin=first["thin"], burn_in=first["burn_in"],
                        direction="coordinate", seconds=time.perf_counter() - t0,
                        model=target if isinstance(target, ForceModel) else None, timings=timings,
                        steps=max(r["steps"] for r in results), ess_target=None if ess is None else float(ess),
                        rounding_choice={"per_task": [r["rounding_choice"] for r in results]},
                        overrelax=first["overrelax"], method=first["method"], walk=walk)
