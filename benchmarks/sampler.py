"""Effective samples per second of fneopt's sampler against hopsy's coordinate hit-and-run.

ESS/s = (minimum over all force components of the bulk ESS) / (wall time of the whole process:
hull reduction, start point, rounding, sampling, diagnostics). Both samplers get the same reduced
polytope ``G w <= h`` (fneopt's hull reduction, timed once and added to both), the same number of
draws and the same thinning (one sweep, ``dim`` steps, per draw); the same ESS estimator
(:func:`fneopt.sampling.diagnostics.ess_bulk`) is applied to both, on the full-space variables
(fneopt's time also includes its split R-hat, which hopsy's row does not compute).

Compilation is not counted for either: hopsy's C++ is compiled at install time and its import is
outside the timer; fneopt's numba kernel is compiled on first use and cached on disk
(``cache=True``), so it is warmed once before the timers start, and the seconds that took
(compile on a fresh install, or loading the cache) are printed.

    .venv/bin/python benchmarks/sampler.py [--quick] [--no-hopsy-rounding] [--hopsy-round-max-dim D] [--draws N]

Every row is run with ``--seeds`` seeds (default 3; ESS of one run scatters by ~15 %) and the
median ESS, seconds and ESS/s are printed. The last line per case is the ratio of the median
ESS/s of fneopt's default call (``sample(model, n, seed=...)``:
4 chains, Dikin rounding, coordinate directions, compiled kernel) to hopsy's best row.
hopsy is optional (``pip install -e .[hopsy]``); without it only fneopt's figures are printed.
Set OPENBLAS_NUM_THREADS=1 on a shared machine: oversubscribed BLAS threads slow the dense
factorisations by orders of magnitude.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from fneopt.model import build_model
from fneopt.polytope import reduce
from fneopt.sampling.diagnostics import MixingWarning, ess_bulk
from fneopt.sampling.kernels import warm_up
from fneopt.sampling.sampler import sample
from fneopt.scenes import triangular
from fneopt.scenes.jammed import jammed

#: fneopt rows: (label, chains, rounding, engine); the first is the default call
FNEOPT_ROWS = (
    ("fneopt default (4 chains, dikin)", 4, "dikin", "numba"),
    ("fneopt 4 chains, none", 4, "none", "numba"),
    ("fneopt 16 chains, dikin", 16, "dikin", "numba"),
    ("fneopt 64 chains, dikin", 64, "dikin", "numba"),
    ("fneopt 4 chains, dikin, numpy engine", 4, "dikin", "numpy"),
)


def cases(quick: bool):
    yield "triangular L=6, frictionless", build_model(triangular(6))
    net = jammed(60 if quick else 100, 2, pressure=1e-2, seed=3)
    yield f"jammed 2D N={net.n_grains}, frictionless", build_model(net)
    yield f"jammed 2D N={net.n_grains}, mu=0.5", build_model(net, mu=0.5)


def median_of(runs: list[dict]) -> dict:
    return {key: float(np.median([r[key] for r in runs])) for key in runs[0]}


def run_fneopt(model, poly, t_reduce: float, draws: int, chains: int, rounding: str, engine: str, seed: int) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MixingWarning)
        res = sample(model, draws, seed=seed, chains=chains, rounding=rounding, reduced=poly, engine=engine)
    seconds = res.seconds + t_reduce
    return {"ess": res.diagnostics.min_ess, "seconds": seconds, "ess_per_s": res.diagnostics.min_ess / seconds}


def run_hopsy(poly, t_reduce: float, draws: int, chains: int, rounding: bool, seed: int) -> dict:
    import hopsy

    start = time.perf_counter()
    problem = hopsy.Problem(poly.G, poly.h)
    if rounding:
        problem = hopsy.round(problem)
    mcs, rngs = hopsy.setup(problem, seed, n_chains=chains)
    _, w = hopsy.sample(mcs, rngs, n_samples=draws // chains, thinning=poly.dim)
    ess = float(np.nanmin(ess_bulk(poly.to_full(w))))
    seconds = time.perf_counter() - start + t_reduce
    return {"ess": ess, "seconds": seconds, "ess_per_s": ess / seconds}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller packing and fewer draws")
    ap.add_argument("--draws", type=int, default=None, help="draws per sampler and case (default 8000; quick 4000)")
    ap.add_argument("--no-hopsy-rounding", action="store_true", help="skip hopsy.round (PolyRound; slow)")
    ap.add_argument("--hopsy-round-max-dim", type=int, default=100,
                    help="skip hopsy.round above this dimension (PolyRound took 486 s at 147 here)")
    ap.add_argument("--no-numpy-engine", action="store_true", help="skip the numpy-engine row (slow)")
    ap.add_argument("--seed", type=int, default=1, help="first seed")
    ap.add_argument("--seeds", type=int, default=3, help="seeds per row (medians are printed)")
    args = ap.parse_args()
    draws = args.draws or (4000 if args.quick else 8000)
    seeds = range(args.seed, args.seed + max(1, args.seeds))
    try:
        import hopsy  # noqa: F401
        have_hopsy = True
    except ImportError:
        have_hopsy = False
        print("hopsy not installed: fneopt only (pip install -e .[hopsy])")
    print(f"numba kernel warmed before timing (not counted, like hopsy's import): {warm_up():.2f} s")
    print(f"medians over {len(seeds)} seed(s), {draws} draws per run, thinning = dim")
    print(f"{'case':34s} {'dim':>4s} {'sampler':38s} {'min ESS':>8s} {'seconds':>8s} {'ESS/s':>8s}")
    for name, model in cases(args.quick):
        t0 = time.perf_counter()
        poly = reduce(model)
        t_reduce = time.perf_counter() - t0
        rows = []
        for label, chains, rounding, engine in FNEOPT_ROWS:
            if engine == "numpy" and args.no_numpy_engine:
                continue
            rows.append((label, median_of([run_fneopt(model, poly, t_reduce, draws, chains, rounding, engine, s)
                                           for s in seeds])))
        hopsy_rows = []
        if have_hopsy:
            hopsy_rows.append(("hopsy 4 chains, none",
                               median_of([run_hopsy(poly, t_reduce, draws, 4, False, s) for s in seeds])))
            if not args.no_hopsy_rounding and poly.dim <= args.hopsy_round_max_dim:
                hopsy_rows.append(("hopsy 4 chains, round",
                                   median_of([run_hopsy(poly, t_reduce, draws, 4, True, s) for s in seeds])))
        for label, r in rows + hopsy_rows:
            print(f"{name:34s} {poly.dim:4d} {label:38s} {r['ess']:8.1f} {r['seconds']:8.2f} {r['ess_per_s']:8.1f}",
                  flush=True)
        if hopsy_rows:
            best = max(hopsy_rows, key=lambda lr: lr[1]["ess_per_s"])
            print(f"{name:34s} {poly.dim:4d} fneopt default / {best[0]}: {rows[0][1]['ess_per_s'] / best[1]['ess_per_s']:.1f}x",
                  flush=True)


if __name__ == "__main__":
    main()
