"""The three indeterminacy measures of one packing's force network ensemble, with their accuracy.

- ``eta_3`` (bounds): the mean over contacts of ``(max - min) / <f_n>`` for every force component,
  from certified bounds (each end within ``error`` <f> of the exact optimum;
  :func:`fneopt.bounds`) of a random sample of ``K`` load-bearing contacts; the mean has a 95% t
  interval with the finite-population correction (:func:`mean_interval`, the interval of
  :mod:`fneopt.sweep.sampled` for a fixed sample); ``<f_n>`` is the mean normal force of the
  DEM's balanced network (a constant of the packing, so the interval is exact for the sample
  mean). Given by component: ``n``, ``t`` (the tangential components: one in 2D, two in 3D,
  averaged per contact) and ``all`` (every component of a contact, averaged per contact).
- ``eta3_*_midrange``: the force-network literature's normalisation, the mean over contact components of
  ``(max - min) / ((max + min) / 2)`` (components whose midrange is below 1e-9 <f_n> are left out:
  a tangential component with symmetric bounds has midrange ~0).
- ``eta_1``, ``eta_2`` (uniform samples, :mod:`fneopt.sampling.statistics`):
  ``eta_1 = sqrt(sum_k Var f_k) / ||<F>||`` and ``eta_2 = <||F_a - F_b||> / ||<F>||`` over every
  component of the load-bearing contacts, from chains (:func:`fneopt.sampling.sampler.sample` with
  its defaults: the walk ``method='auto'`` picks, rounded while it samples) run until every
  variable has a bulk and a folded ESS of at least ``ess`` and a rank R-hat below ``rhat`` (each
  run extended by the draws its measured ESS rate says are missing), or until ``time_limit``
  seconds are spent: the row says which criterion failed and what was reached (smallest ESS, largest R-hat),
  and ``eta_1_se`` is the standard error of eta_1 from the ESS of its own trace (the sum of
  squared deviations), which mixes faster than the slowest single force.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

#: confidence level of the sampled eta_3 interval (that of :mod:`fneopt.sweep.sampled`)
LEVEL = 0.95
#: the chains' targets: bulk and folded ESS at least TARGET_ESS and rank R-hat below TARGET_RHAT in every force variable
TARGET_ESS, TARGET_RHAT = 200.0, 1.01
#: table rows with bounds (not pruned rattlers, not unbounded)
BOUNDED = ("certified", "uncertified")


def mean_interval(values: np.ndarray, population: int) -> tuple[float, float]:
    """Mean and 95% t half-width of a sample drawn without replacement from ``population`` values.

    The finite-population correction ``sqrt((M - K) / (M - 1))`` makes the half-width 0 when every
    value is drawn; one value gives an infinite half-width (0 if it is the whole population).
    """
    import scipy.stats

    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    k = v.size
    if k == 0:
        return float("nan"), float("nan")
    if k == 1:
        return float(v[0]), float("inf") if population > 1 else 0.0
    fpc = np.sqrt(max(population - k, 0) / max(population - 1, 1))
    half = scipy.stats.t.ppf(0.5 + LEVEL / 2, k - 1) * v.std(ddof=1) / np.sqrt(k) * fpc
    return float(v.mean()), float(half)


def eta3_from_bounds(model: Any, sample: int, seed: int, mean_fn: float, *, error: float = 1e-6
                     ) -> tuple[dict[str, Any], Any]:
    """Certified bounds of ``sample`` random load-bearing contacts and the eta_3 they give.

    ``mean_fn`` is the normalisation <f_n> (force units). The draw is that of
    ``fneopt.bounds(model, sample=K, seed=seed)`` (a prefix of one random permutation of the
    contacts, from ``seed``), so the same seed bounds the same contacts.
    """
    from fneopt.sweep import bounds

    population = model.n_contacts
    k = min(int(sample), population)
    result = bounds(model, error=error, sample=k, seed=seed, workers=1, normalisation="mean-normal")
    table = result.table[result.table["status"].isin(BOUNDED)]
    # max - min of a one-network (isostatic) contact is rounding noise of either sign: clip at 0
    spread = ((table["max"] - table["min"]) / mean_fn).clip(lower=0.0)
    comp = table.index.get_level_values("component")
    out: dict[str, Any] = {}
    for name, rows in (("n", comp == "n"), ("t", comp != "n"), ("all", np.ones(len(table), bool))):
        per_contact = spread[rows].groupby(level="contact").mean().to_numpy()
        estimate, half = mean_interval(per_contact, population) if len(per_contact) else (np.nan, np.nan)
        out[f"eta3_{name}"], out[f"eta3_{name}_ci"] = estimate, half
    out["eta3_n_midrange"] = _midrange_eta(table[comp == "n"], mean_fn)
    out["eta3_all_midrange"] = _midrange_eta(table, mean_fn)
    out.update({
        "eta3_sampled_contacts": int(result.sampled.sampled), "eta3_population": int(population),
        "eta3_status": result.status, "eta3_error": result.error,
        "eta3_worst_width": result.worst_width / result.mean_force,
        "eta3_residual": result.residuals.max, "eta3_solves": int(result.total_solves),
        "eta3_seconds": result.seconds,
    })
    return out, result.table


def _midrange_eta(rows: Any, mean_fn: float) -> float:
    """Mean of (max - min) / |(max + min) / 2| over the rows whose midrange exceeds 1e-9 <f_n> (NaN if none)."""
    mid = (0.5 * (rows["min"] + rows["max"])).abs()
    live = mid > 1e-9 * mean_fn
    return float(((rows["max"] - rows["min"])[live] / mid[live]).mean()) if live.any() else np.nan


#: how the ``sampler`` column of a packing whose chains have not run at the current targets begins
NOT_RUN_YET = "not run yet"
#: the fields :func:`sampler_measures` gives, as they stand before any chain has run
NOT_SAMPLED: dict[str, Any] = {
    "eta_1": np.nan, "eta_1_se": np.nan, "eta_2": np.nan, "sampler_min_ess": np.nan, "sampler_max_rhat": np.nan,
    "eta_1_trace_ess": np.nan, "eta_1_trace_rhat": np.nan, "sampler_draws": 0, "sampler_steps": 0, "sampler_dim": 0,
    "sampler_seconds": 0.0, "sampler_ok": False, "sampler_method": "", "sampler_ess_per_second": np.nan, "sampler": "",
}


def sampler_measures(model: Any, seed: int, *, ess: float, rhat: float, time_limit: float,
                     chains: int = 4) -> dict[str, Any]:
    """eta_1 and eta_2 from chains run to ``ess`` / ``rhat`` within ``time_limit`` seconds of sampling.

    A chain that mixes stops at the target; one that does not stops at the time limit, so its
    draws (not its seed) depend on the machine's speed: the row records the steps taken. Returns
    the measures, the smallest bulk ESS and largest R-hat over every force variable, the ESS /
    R-hat of the eta_1 statistic's own trace and the standard error of eta_1 it gives, and
    ``sampler_ok``.
    """
    from fneopt.errors import FneoptError
    from fneopt.polytope import reduce
    from fneopt.sampling import statistics
    from fneopt.sampling.diagnostics import ess_bulk_and_rhat
    from fneopt.sampling.sampler import sample

    out: dict[str, Any] = dict(NOT_SAMPLED)
    first_error = ""
    for solver in ("auto", "clarabel"):  # HiGHS can fail on the thin slabs of mu ~ 1e-3: then Clarabel
        try:
            poly = reduce(model, solver)
            if poly.dim == 0:
                out.update(eta_1=0.0, eta_2=0.0, sampler_ok=True, sampler="single point: the ensemble is one network")
                return out
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = sample(model, seed=seed, chains=chains, ess=ess, rhat_limit=rhat, time_limit=time_limit,
                             reduced=poly, warn=False, threads=1, solver=solver)
            break
        except FneoptError as exc:
            error = f"{type(exc).__name__}: {str(exc).splitlines()[0][:200]}"
            if solver == "clarabel":
                out["sampler"] = f"failed: {first_error}; with clarabel: {error}"
                return out
            first_error = error
    fn, ft = res.fn(), res.ft()
    diag = res.diagnostics
    comps = fn if ft is None else np.concatenate([fn, ft.reshape(ft.shape[0], -1)], axis=1)
    trace = np.sum((comps - comps.mean(axis=0)) ** 2, axis=1)
    per_chain = np.stack([trace[res.chain == c][:np.min(np.bincount(res.chain))] for c in range(res.n_chains)])
    t_ess, t_rhat = ess_bulk_and_rhat(per_chain[:, :, None])
    eta_1 = statistics.eta_1(fn, ft)
    # eta_1 ~ sqrt(mean trace): its relative error is half the trace mean's, sd / mean / sqrt(ESS)
    spread = float(np.std(trace) / np.mean(trace)) if np.mean(trace) > 0 else 0.0
    eta_1_se = 0.5 * eta_1 * spread / np.sqrt(t_ess[0]) if t_ess[0] > 0 else np.inf
    failed = [f"min ESS {diag.min_ess:.0f} < {ess:g}"] if not diag.min_ess >= ess else []
    failed += [f"max R-hat {diag.max_rhat:.3f} >= {rhat:g}"] if not diag.max_rhat < rhat else []
    out.update({
        "eta_1": eta_1, "eta_1_se": float(eta_1_se), "eta_2": statistics.eta_2(fn, ft, rng=np.random.default_rng(seed)),
        "sampler_min_ess": diag.min_ess, "sampler_max_rhat": diag.max_rhat,
        "eta_1_trace_ess": float(t_ess[0]), "eta_1_trace_rhat": float(t_rhat[0]), "sampler_draws": int(len(fn)),
        "sampler_steps": int(res.steps) * res.n_chains, "sampler_dim": int(poly.dim), "sampler_seconds": res.seconds,
        "sampler_method": res.method, "sampler_ess_per_second": diag.min_ess / res.seconds if res.seconds > 0 else np.nan,
        "sampler_ok": not failed,
        "sampler": ("ok" if not failed else f"time limit {time_limit:g} s spent: " + "; ".join(failed))
                   + (f" (hull and centre by clarabel after: {first_error})" if first_error else ""),
    })
    return out
