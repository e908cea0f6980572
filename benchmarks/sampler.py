"""Effective samples per second of fneopt's sampler, as a whole process, against hopsy's sampling loop.

ESS is the minimum over all force components (every contact's fn, and ft when frictional) of the
bulk ESS (:func:`fneopt.sampling.diagnostics.ess_bulk`, the same estimator for both). Timing:

- fneopt: the whole pipeline a user runs, ``sample(model, ess=E, seed=s)`` (hull reduction,
  Chebyshev centre, rounding choice and rounding, burn-in, sampling until min bulk ESS >= E and
  max R-hat < 1.01, diagnostics) plus writing the draws (fn and ft, float32) to an npz;
- hopsy: its sampling loop only, ``hopsy.sample`` of 4 chains with thinning ``dim`` on fneopt's
  reduced polytope ``G w <= h``. Its setup (``hopsy.setup``) and rounding (``hopsy.round``,
  PolyRound: 110 s at dimension 79 here) are excluded; the rounded problem is built once per case
  and reused for every seed. hopsy samples polytopes only: the 3D case (second-order cones) has no
  hopsy row.

Compilation is not counted for either (numba's cache is loaded once before the timers, as
hopsy's C++ is compiled at install time). Every row is run with ``--seeds`` seeds and the medians
are printed; the ratio line is fneopt's median ESS/s over the better hopsy row's, measured in the
same run (the machine is shared: compare ratios, not absolute figures).

``--large`` adds the scale rows (fneopt only; hopsy's dense setup does not reach them): 2D
N = 5000 frictionless and N = 2000 mu = 0.5 packings, ``fneopt sample --n 10000 --stats-only``
as a separate process (the sparse null-space basis of :func:`fneopt.polytope.sparse_affine_hull`),
with its wall time, peak resident memory (the process's ``ru_maxrss``; issue 13 asks <= 4 GB) and
worst constraint residual.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/sampler.py [--quick] [--ess E] [--hopsy-draws N] [--large]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from fneopt.model import build_model
from fneopt.polytope import reduce
from fneopt.sampling.diagnostics import MixingWarning, ess_bulk
from fneopt.sampling.kernels import warm_up
from fneopt.sampling.sampler import sample
from fneopt.scenes import triangular
from fneopt.scenes.jammed import jammed


def cases(quick: bool):
    """(name, model) of the benchmark cases (issue 13)."""
    yield "jammed 2D N=300, frictionless", build_model(jammed(300, 2, pressure=1e-2, seed=1))
    if not quick:
        yield "jammed 2D N=1000, frictionless", build_model(jammed(1000, 2, pressure=1e-2, seed=1))
    yield "jammed 2D N=300, mu=0.5", build_model(jammed(300, 2, pressure=1e-2, seed=1), mu=0.5)
    yield "jammed 3D N=200, mu=0.5 (cones)", build_model(jammed(200, 3, pressure=1e-2, seed=1), mu=0.5)
    yield "triangular L=10, frictionless", build_model(triangular(10))


#: scale rows of ``--large``: (name, grains, mu)
LARGE = (("jammed 2D N=5000, frictionless", 5000, None), ("jammed 2D N=2000, mu=0.5", 2000, 0.5))


def run_large(n_grains: int, mu: float | None, seed: int, tmp: Path) -> dict:
    """``fneopt sample --n 10000 --stats-only`` of a fresh packing in its own process: seconds, peak RSS."""
    net, out = tmp / f"jam{n_grains}.json", tmp / "large.npz"
    cli = [sys.executable, "-m", "fneopt"]
    subprocess.run(cli + ["scene", "jammed", "--n", str(n_grains), "--pressure", "1e-2", "--seed", str(seed),
                          "--out", str(net)], check=True, capture_output=True)
    cmd = cli + ["sample", str(net), "--pressure", "1e-2", "--n", "10000", "--seed", str(seed), "--stats-only",
                 "--no-progress", "--json", "--out", str(out)] + ([] if mu is None else ["--mu", str(mu)])
    with open(tmp / "large.json", "w+") as log:
        start = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.DEVNULL)
        _, status, usage = os.wait4(proc.pid, 0)
        seconds = time.perf_counter() - start
        log.seek(0)
        stdout = log.read()
    if status:
        raise RuntimeError(f"{' '.join(cmd)} failed ({status}): {stdout[-2000:]}")
    peak_kib = usage.ru_maxrss   # KiB on Linux
    summary = json.loads(stdout)
    return {"dim": summary["dimension"], "hull": summary["hull"], "seconds": seconds, "peak_gib": peak_kib / 2**20,
            "residual": summary["max_residual"], "min_ess": summary["min_ess"]}


def median_of(runs: list[dict]) -> dict:
    return {key: float(np.median([r[key] for r in runs])) for key in runs[0]}


def run_fneopt(model, ess: float, seed: int, out: Path) -> dict:
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MixingWarning)
        res = sample(model, seed=seed, ess=ess)
    fn, ft = res.load_bearing_forces(np.float32)
    np.savez(out, fn=fn, **({} if ft is None else {"ft": ft}), chain=res.chain)
    seconds = time.perf_counter() - start
    t = res.timings
    return {"ess": res.diagnostics.min_ess, "seconds": seconds, "ess_per_s": res.diagnostics.min_ess / seconds,
            "startup": t["reduce"] + t["centre"] + t["rounding"], "rows": float(res.w.shape[0])}


def run_hopsy(problem, poly, draws: int, seed: int) -> dict:
    import hopsy

    mcs, rngs = hopsy.setup(problem, seed, n_chains=4)
    start = time.perf_counter()
    _, w = hopsy.sample(mcs, rngs, n_samples=draws, thinning=poly.dim)
    seconds = time.perf_counter() - start
    ess = float(np.nanmin(ess_bulk(poly.to_full(w))))
    return {"ess": ess, "seconds": seconds, "ess_per_s": ess / seconds, "startup": 0.0, "rows": 4.0 * draws}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the N=1000 case and use one seed")
    ap.add_argument("--ess", type=float, default=400.0, help="fneopt's ESS target (default 400)")
    ap.add_argument("--hopsy-draws", type=int, default=4000, help="hopsy draws per chain (default 4000)")
    ap.add_argument("--hopsy-round-max-dim", type=int, default=100,
                    help="skip hopsy.round above this dimension (PolyRound took 110 s at 79 here)")
    ap.add_argument("--seed", type=int, default=1, help="first seed")
    ap.add_argument("--seeds", type=int, default=3, help="seeds per row (medians are printed)")
    ap.add_argument("--large", action="store_true", help="add the N=5000 / N=2000 scale rows (one seed each)")
    args = ap.parse_args()
    seeds = range(args.seed, args.seed + (1 if args.quick else max(1, args.seeds)))
    try:
        import hopsy
        have_hopsy = True
    except ImportError:
        have_hopsy = False
        print("hopsy not installed: fneopt only (pip install -e .[hopsy])")
    print(f"numba kernel cache loaded before timing (not counted, like hopsy's build): {warm_up():.2f} s")
    print(f"medians over {len(seeds)} seed(s); fneopt: whole process to ESS {args.ess:g} and R-hat < 1.01; "
          f"hopsy: sampling loop, 4 x {args.hopsy_draws} draws, thinning dim")
    print(f"{'case':34s} {'dim':>5s} {'sampler':28s} {'min ESS':>8s} {'seconds':>8s} {'start-up':>8s} {'ESS/s':>8s}")
    with tempfile.TemporaryDirectory() as tmp:
        for name, model in cases(args.quick):
            poly = reduce(model)
            rows = [("fneopt sample(ess=...)", median_of([run_fneopt(model, args.ess, s, Path(tmp) / "o.npz")
                                                         for s in seeds]))]
            hopsy_rows = []
            if have_hopsy and not len(poly.cones):
                problem = hopsy.Problem(poly.G, poly.h)
                hopsy_rows.append(("hopsy, no rounding",
                                   median_of([run_hopsy(problem, poly, args.hopsy_draws, s) for s in seeds])))
                if poly.dim <= args.hopsy_round_max_dim:
                    rounded = hopsy.round(problem)
                    hopsy_rows.append(("hopsy, hopsy.round",
                                       median_of([run_hopsy(rounded, poly, args.hopsy_draws, s) for s in seeds])))
            for label, r in rows + hopsy_rows:
                print(f"{name:34s} {poly.dim:5d} {label:28s} {r['ess']:8.1f} {r['seconds']:8.2f} {r['startup']:8.2f} "
                      f"{r['ess_per_s']:8.1f}", flush=True)
            if hopsy_rows:
                best = max(hopsy_rows, key=lambda lr: lr[1]["ess_per_s"])
                print(f"{name:34s} {poly.dim:5d} ratio fneopt / best hopsy ({best[0]}): "
                      f"{rows[0][1]['ess_per_s'] / best[1]['ess_per_s']:.2f}x", flush=True)
        for name, n_grains, mu in LARGE if args.large else ():
            r = run_large(n_grains, mu, args.seed, Path(tmp))
            print(f"{name:34s} {r['dim']:5d} fneopt sample --n 10000 ({r['hull']} hull): {r['seconds']:.1f} s, "
                  f"peak RSS {r['peak_gib']:.2f} GiB, min ESS {r['min_ess']:.0f}, max residual {r['residual']:.1e}",
                  flush=True)


if __name__ == "__main__":
    main()
