"""All-contact bounds: the certified sweep against the loops a user would write, in one run.

Baselines, each timed on a random sample of the case's 2 x (variables) LPs and extrapolated to
all of them (the output says by how much):

- (a) naive: a new cvxpy Problem per LP, solved with Clarabel;
- (b) cvxpy with a Parameter objective (no re-canonicalisation), Clarabel;
- (c) a warm-started HiGHS loop: one model, change the cost, re-solve (LPs only);
- (d) COBRApy-style: the warm loop (c) in one process per core, each on its share of the LPs.

fneopt: :func:`fneopt.bounds` at ``error=1e-6`` (every bound certified to 1e-6 <f>) and
``exact=True`` (vertex-exact), on every core; with ``--engine-sample K`` on K random contacts
(``bounds(sample=K, seed=1)``) and extrapolated by M / K (conservative: K max solutions prove
fewer minima than M). Its LP count is every solver call (``BoundsResult.total_solves``: every
path and the aggregate minima). The per-solve limit is (LPs fneopt solved) x (the fastest cold
single solve of the case, Clarabel or HiGHS interior point) / cores: no sweep that solves those
LPs one by one can be faster.

Errors: the largest difference between fneopt's bounds and vertex (HiGHS) solutions of sampled
objectives of the contacts it bounded, in <f>, beside its certified width.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/bounds.py --cases jam1500 --sample 8``; cases
``jamN`` (2D frictionless jammed), ``jamfN`` (2D, mu = 0.5), ``triL``, ``lmp3d500`` (the 3D
frictional LAMMPS packing in data/, mu = 0.5, its measured stress), ``lmp2d1000`` (the eta-vs-mu
study's 2D LAMMPS packing, N = 1000, mu = 0.3). ``--formulations auto,standard``: the sweep with
each Clarabel formulation of 2D friction (split p, q >= 0 or fn, ft with Coulomb rows), same run. ``--dask-scaling K``: the
sweep of K contacts on a LocalCluster with 1 and with 2 workers. Machines here are noisy: compare
ratios from the same run only.
"""

from __future__ import annotations

import argparse
import multiprocessing
import time
from pathlib import Path

import numpy as np

from fneopt.io import load_network
from fneopt.model import ForceModel, build_model
from fneopt.scenes import triangular
from fneopt.scenes.jammed import jammed
from fneopt.solve import SolverOptions, get_backend, minimize
from fneopt.sweep import bounds, default_workers

DATA = Path(__file__).resolve().parent.parent / "data"
#: table rows with bounds (not pruned rattlers, not unbounded)
BOUNDED = ("certified", "uncertified")


def make_case(name: str) -> ForceModel:
    """jamN, jamfN (mu = 0.5), triL, lmp3d500 (3D LAMMPS packing, mu = 0.5, measured stress),
    lmp2d1000 (2D LAMMPS packing, N = 1000, mu = 0.3, balanced stress; from studies/results/eta_vs_mu)."""
    if name == "lmp3d500":
        net = load_network(DATA / "lammps_3d_n500_mu0.5.json")
        f, r = net.recorded_force, net.branch
        sigma = np.einsum("ma,mb->ab", f, r) / net.volume
        return build_model(net, mu=0.5, stress=0.5 * (sigma + sigma.T))
    if name == "lmp2d1000":  # the eta-vs-mu study's LAMMPS packing at mu = 0.3, under its balanced stress
        from fneopt.check import balanced_stress

        net = load_network(Path(__file__).resolve().parent.parent / "studies" / "results" / "eta_vs_mu" / "packings"
                           / "d2-n1000-p0.04-mu0.3-s1.json")
        return build_model(net, mu=0.3, stress=balanced_stress(net, mu=0.3))
    if name.startswith("tri"):
        return build_model(triangular(int(name[3:])))
    if name.startswith("jamf"):
        return build_model(jammed(int(name[4:]), 2, pressure=1e-2, seed=1), mu=0.5)
    if name.startswith("jam"):
        return build_model(jammed(int(name[3:]), 2, pressure=1e-2, seed=1))
    raise SystemExit(f"unknown case {name!r}: use triL, jamN, jamfN, lmp3d500 or lmp2d1000")


def naive_cvxpy(model: ForceModel, tasks) -> float:
    import cvxpy as cp

    from fneopt.solve.cvxpy_backend import formulate

    start = time.perf_counter()
    for col, sense in tasks:
        x, cons = formulate(model)
        cp.Problem(cp.Minimize(sense * x[col]), cons).solve(solver="CLARABEL")
    return time.perf_counter() - start


def session_loop(model: ForceModel, tasks, backend: str, options: SolverOptions | None = None):
    session = get_backend(backend, model).open(model, options)
    values = []
    start = time.perf_counter()
    for col, sense in tasks:
        c = np.zeros(model.n_vars)
        c[col] = sense
        sol = minimize(session, c)
        values.append(sense * sol.objective)
    return time.perf_counter() - start, np.array(values)


def _warm_share(args) -> float:
    model, tasks = args
    return session_loop(model, tasks, "highs")[0]


def cobrapy_style(model: ForceModel, tasks, cores: int) -> float:
    """The warm HiGHS loop in one process per core (model sent once per process)."""
    shares = [(model, tasks[k::cores]) for k in range(cores)]
    start = time.perf_counter()
    with multiprocessing.get_context("fork").Pool(cores) as pool:
        pool.map(_warm_share, shares)
    return time.perf_counter() - start


def fastest_cold(model: ForceModel, tasks) -> tuple[float, str]:
    """Median seconds of one cold solve per backend; the faster one."""
    best = (np.inf, "")
    backends = [("clarabel", SolverOptions())] + ([] if model.has_cones else [("highs", SolverOptions(lp_method="ipm"))])
    for name, options in backends:
        times = []
        for col, sense in tasks:
            c = np.zeros(model.n_vars)
            c[col] = sense
            start = time.perf_counter()
            minimize(get_backend(name).open(model, options), c)
            times.append(time.perf_counter() - start)
        best = min(best, (float(np.median(times)), name))
    return best


def run_engine(model, exact: bool, k: int, seed: int, components, formulation: str = "auto"):
    """fneopt.bounds (certified to 1e-6 <f>, or vertex-exact) on every contact or k random ones; extrapolated."""
    sample = dict(sample=k, seed=seed) if k else {}
    result = bounds(model, error=1e-6, exact=exact, components=components,
                    options=SolverOptions(formulation=formulation), **sample)
    factor = model.n_contacts / k if k else 1.0
    return result, result.seconds * factor, result.total_solves * factor


def vertex_error(model, result, rng, n: int) -> float:
    """Largest |fneopt bound - vertex value| over n sampled objectives of the bounded contacts, <f>."""
    table = result.table[result.table["status"].isin(BOUNDED)]
    if model.has_cones or not len(table):
        return float("nan")
    picks = table.index[rng.choice(len(table), size=min(n, len(table)), replace=False)]
    tasks, mine = [], []
    row_of = {int(c): k for k, c in enumerate(model.network.contact_id)}
    for cid, comp in picks:
        col = int(model.columns(comp)[row_of[int(cid)]])
        tasks += [(col, -1.0), (col, 1.0)]
        mine += [table.loc[(cid, comp), "max"] / model.force_scale, table.loc[(cid, comp), "min"] / model.force_scale]
    _, vertex = session_loop(model, tasks, "highs", SolverOptions(lp_method="ipm"))
    return float(np.max(np.abs(np.array(mine) - vertex)) * model.force_scale / result.mean_force)


def run_case(name: str, sample: int, engine_sample: int, exact_sample: int, rng, cores: int, components,
             skip_exact: bool, formulations: tuple[str, ...] = ("auto",)) -> None:
    model = make_case(name)
    cols = np.concatenate([model.columns(c) for c in (components or model.component_names)])
    n_lps = 2 * len(cols)
    tasks = [(int(c), s) for c in rng.choice(cols, size=min(sample, len(cols)), replace=False) for s in (-1.0, 1.0)]
    factor = n_lps / len(tasks)
    print(f"\n== {name}: {model.n_contacts} contacts, {model.n_vars} variables, {n_lps} LPs "
          f"(baselines on {len(tasks)}, x{factor:.0f}; {cores} cores)", flush=True)
    t_a = naive_cvxpy(model, tasks[: max(2, len(tasks) // 2)]) * n_lps / max(2, len(tasks) // 2)
    t_b = session_loop(model, tasks, "cvxpy")[0] * factor
    t_c = t_d = np.nan
    if not model.has_cones:
        t_c = session_loop(model, tasks, "highs")[0] * factor
        t_d = cobrapy_style(model, tasks, cores) * factor
    t_cold, cold_name = fastest_cold(model, tasks[:3])
    print(f"   fastest cold single solve: {t_cold:.3f} s ({cold_name})", flush=True)

    for formulation in formulations[1:]:  # the others first: the table below is the first one's
        other, t_o, lps_o = run_engine(model, False, engine_sample, 1, components, formulation)
        print(f"   fneopt --error 1e-6, {formulation} formulation: {t_o:9.1f} s  [{lps_o:.0f} LPs; status "
              f"{other.status}, certified width <= {other.worst_width / other.mean_force:.1e} <f>]", flush=True)
    engine, t_e, lps_e = run_engine(model, False, engine_sample, 1, components, formulations[0])
    if len(formulations) > 1:
        print(f"   fneopt --error 1e-6, {formulations[0]} formulation: {t_e:9.1f} s", flush=True)
    limit = lps_e * t_cold / cores
    note = f" (on {engine_sample} contacts, x{model.n_contacts / engine_sample:.1f})" if engine_sample else ""
    err = vertex_error(model, engine, rng, 6)
    by_path = {path: n for path, n in engine.n_solves.items() if n}
    print(f"   fneopt --error 1e-6{note}: {t_e:9.1f} s  [{lps_e:.0f} LPs: {by_path}; "
          f"{engine.mins_proven} mins proven; setup {engine.setup_seconds:.1f} s]", flush=True)
    print(f"      certified width <= {engine.worst_width / engine.mean_force:.1e} <f>, error vs vertex "
          f"{err:.1e} <f>, status {engine.status}")
    print(f"      per-solve limit {limit:9.1f} s  -> sweep / limit = {t_e / limit:.2f}")
    best = np.nanmin([t_b, t_c, t_d])
    print(f"   (a) naive cvxpy + Clarabel:     {t_a:9.1f} s   (a) / fneopt = {t_a / t_e:5.2f}x")
    print(f"   (b) cvxpy Parameter + Clarabel: {t_b:9.1f} s   (b) / fneopt = {t_b / t_e:5.2f}x")
    if not model.has_cones:
        print(f"   (c) warm HiGHS loop:            {t_c:9.1f} s   (c) / fneopt = {t_c / t_e:5.2f}x")
        print(f"   (d) COBRApy-style, {cores} processes: {t_d:9.1f} s   (d) / fneopt = {t_d / t_e:5.2f}x")
    print(f"   best of (b), (c), (d) / fneopt = {best / t_e:5.2f}x", flush=True)
    if not skip_exact and not model.has_cones:
        k = exact_sample if exact_sample else engine_sample
        exact, t_x, lps_x = run_engine(model, True, k, 1, components)
        note = f" (on {k} contacts, x{model.n_contacts / k:.1f})" if k else ""
        print(f"   fneopt --exact{note}: {t_x:9.1f} s  [{lps_x:.0f} LPs]   (a) / exact = {t_a / t_x:5.2f}x", flush=True)


def dask_scaling(name: str, k: int) -> None:
    model = make_case(name)
    times = {}
    for workers in (1, 2):
        start = time.perf_counter()
        bounds(model, sample=k, seed=2, workers=workers, dask=True)
        times[workers] = time.perf_counter() - start
    print(f"\n== dask LocalCluster on {name}, {k} contacts (cluster start-up included): 1 worker {times[1]:.1f} s, "
          f"2 workers {times[2]:.1f} s, speed-up {times[1] / times[2]:.2f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", default="tri10,jam300,jamf80",
                        help="comma-separated: triL, jamN, jamfN, lmp3d500, lmp2d1000")
    parser.add_argument("--sample", type=int, default=8, help="contacts whose two LPs each baseline times")
    parser.add_argument("--engine-sample", type=int, default=0, help="fneopt on K random contacts (0: all)")
    parser.add_argument("--exact-sample", type=int, default=0, help="--exact on K random contacts (0: as --engine-sample)")
    parser.add_argument("--components", default=None, help="only these components (e.g. n)")
    parser.add_argument("--cores", type=int, default=default_workers())
    parser.add_argument("--skip-exact", action="store_true")
    parser.add_argument("--dask-scaling", type=int, default=0, help="also time a LocalCluster with 1 and 2 workers")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--formulations", default="auto",
                        help="Clarabel formulations of 2D friction to time, the first in the table: auto, standard, split")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    components = tuple(args.components.split(",")) if args.components else None
    for name in args.cases.split(","):
        run_case(name.strip(), args.sample, args.engine_sample, args.exact_sample, rng, args.cores, components,
                 args.skip_exact, tuple(args.formulations.split(",")))
        if args.dask_scaling:
            dask_scaling(name.strip(), args.dask_scaling)


if __name__ == "__main__":
    main()
