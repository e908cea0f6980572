"""3D cone bounds: the sweep on the LAMMPS 500-sphere packing (mu = 0.5) against the path it replaced, in one run.

Two parts, one process:

- **per objective** (A/B, interleaved so that the machine's load drifts over both alike): the same K maxima and
  K // 2 minima of normal forces (random contacts, seed 0) through one worker's
  :class:`fneopt.sweep.paths.ObjectiveSolver`, certified to 1e-6 <f>, on the old Clarabel settings (static
  regularisation 1e-8, the cone axes' ``fn >= 0`` rows kept: an objective that ends AlmostSolved is solved a
  second time by the retry; iterative refinement on) and on the current ones
  (:data:`fneopt.solve.clarabel_backend.CONE_REGULARIZATION`, :data:`~fneopt.solve.clarabel_backend.DROP_IMPLIED`,
  :data:`fneopt.sweep.paths.CONE_REFINEMENT`). Printed: seconds per objective, Clarabel solves behind
  them (the retry included: ``solves``), the widest certified interval.
- **the sweep**: ``fneopt.bounds(model, components=..., workers=W)`` as ``fneopt bounds
  data/lammps_3d_n500_mu0.5.json --mu 0.5 --stress measured --components n`` runs it: status, worst width,
  solves by path, seconds (whole call, set-up included). The old path's sweep time is estimated as this time times
  the measured per-objective ratio (the same objectives in the same run).

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/cone_bounds.py --sample 6 --components n``;
``--components all`` for every component; ``--skip-sweep`` for the A/B alone. Prints ``uptime`` before and after
(the machine is shared: compare only figures from the same run).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bounds import make_case  # noqa: E402

import fneopt.solve.clarabel_backend as cb  # noqa: E402
import fneopt.sweep.paths as paths_mod  # noqa: E402
from fneopt.sweep import bounds  # noqa: E402
from fneopt.sweep.paths import ObjectiveSolver, PathSettings, route  # noqa: E402
from fneopt.sweep.repair import Certifier  # noqa: E402

#: the Clarabel settings of cone programs before issue 36 (regularisation, drop the implied rows, refinement)
OLD = (1e-8, False, True)
NEW = (cb.CONE_REGULARIZATION, cb.DROP_IMPLIED, paths_mod.CONE_REFINEMENT)


def use(settings) -> None:
    cb.CONE_REGULARIZATION, cb.DROP_IMPLIED, paths_mod.CONE_REFINEMENT = settings


def load() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


class CountingSolves:
    """Counts Clarabel's solve calls (the retry's included) while active."""

    def __init__(self):
        self.calls = 0
        self._orig = cb.ClarabelSession._solve

    def __enter__(self):
        orig, counter = self._orig, self

        def counted(session, q, robust):
            counter.calls += 1
            return orig(session, q, robust)

        cb.ClarabelSession._solve = counted
        return self

    def __exit__(self, *exc):
        cb.ClarabelSession._solve = self._orig


def per_objective(model, cert, objectives, settings_pair, error) -> tuple[float, int, float]:
    """Seconds per objective, Clarabel solves and the widest certified interval (<f>) on these settings."""
    use(settings_pair)
    try:
        m = model.n_contacts
        mean = float(np.mean(cert.interior.x[:m]))
        solver = ObjectiveSolver(model, cert, PathSettings(error * mean, route(model, None, False)))
        widths = []
        with CountingSolves() as count:
            start = time.perf_counter()
            for col, sense in objectives:
                c = np.zeros(model.n_vars)
                c[col] = 1.0
                widths.append(solver.solve(c, sense).width / mean)
            seconds = time.perf_counter() - start
        return seconds / len(objectives), count.calls, float(max(widths))
    finally:
        use(NEW)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sample", type=int, default=6, help="maxima in the A/B (and half as many minima)")
    parser.add_argument("--components", default="n", help="n, or all")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=2, help="A/B rounds (old, new alternating)")
    parser.add_argument("--skip-sweep", action="store_true")
    args = parser.parse_args()
    print("load at start:", load(), flush=True)
    model = make_case("lmp3d500")
    start = time.perf_counter()
    cert = Certifier(model, method="relative-interior", solver="clarabel")
    print(f"lmp3d500: {model.n_contacts} contacts, {model.n_vars} variables, certifier {time.perf_counter() - start:.1f} s",
          flush=True)
    rng = np.random.default_rng(0)
    m = model.n_contacts
    objectives = [(int(k), "max") for k in rng.choice(m, args.sample, replace=False)]
    objectives += [(int(k), "min") for k in rng.choice(m, max(1, args.sample // 2), replace=False)]
    totals = {"old": [], "new": []}
    for r in range(args.rounds):
        for name, pair in (("old", OLD), ("new", NEW)):
            sec, solves, width = per_objective(model, cert, objectives, pair, 1e-6)
            totals[name].append(sec)
            print(f"round {r + 1} {name}: {sec:.3f} s per objective, {solves} Clarabel solves for {len(objectives)} "
                  f"objectives, widest {width:.2e} <f>", flush=True)
    old, new = float(np.mean(totals["old"])), float(np.mean(totals["new"]))
    print(f"per objective: old {old:.3f} s, new {new:.3f} s: {old / new:.2f}x", flush=True)
    if not args.skip_sweep:
        comps = None if args.components == "all" else tuple(args.components.split(","))
        start = time.perf_counter()
        result = bounds(model, components=comps, workers=args.workers)
        seconds = time.perf_counter() - start
        d = result.as_dict()
        print(f"sweep --components {args.components} --workers {args.workers}: {result.status}, worst "
              f"{d['worst_width_over_f']:.2e} <f>, {result.total_solves} solves {d['n_solves_by_path']}, "
              f"{result.mins_proven} minima proven ({result.mins_skipped} skipped from the queue), "
              f"{seconds:.1f} s ({seconds / max(result.total_solves, 1):.3f} s "
              f"per solve per worker-share); old path estimated {seconds * old / new:.0f} s", flush=True)
    print("load at end:", load(), flush=True)


if __name__ == "__main__":
    main()
