"""Where the vertex path's crossover should start: time of Clarabel + HiGHS crossover by start tolerance.

The bounds sweep's ``exact`` path (:mod:`fneopt.solve.crossover_backend`) turns an interior point
into an optimal vertex. Before, it always solved again with Clarabel at ``START_TOLERANCE`` (1e-8)
and crossed over from that point; now, after an ``ipm`` answer that did not certify, it starts from
that answer's point (tolerance ``error / 5000``, 2e-10 at the default 1e-6 <f>). This script
measures, on one jammed frictionless packing, per objective (``max fn_k``, scaled):

- ``own start``: ``CrossoverSession.minimize(q)`` as before (its own Clarabel at 1e-8 + crossover);
- for each start tolerance T: Clarabel at T, then ``CrossoverSession.minimize(q, start=...)``;

and prints each time against ``own start`` (the baseline, same run, same process) and against the
sweep's old cost of an objective that went on to a vertex, ``ipm(T) + own start``. Every vertex
value is compared with the baseline's (they should agree to ~1e-10 <f>).

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/vertex_start.py --n 10000 --objectives 2``
(the scene takes ~35 s to make; at N = 10^4 each objective takes 1-2 min over all starts).
Single-threaded.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=10000, help="grains of the jammed 2D scene (default 10000)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--objectives", type=int, default=2, help="maxima of the first K normal forces (default 2)")
    p.add_argument("--tolerances", default="1e-8,2e-10", help="start tolerances to compare (comma-separated)")
    args = p.parse_args()

    from fneopt.model import build_model
    from fneopt.scenes.jammed import jammed
    from fneopt.solve import SolverOptions
    from fneopt.solve.clarabel_backend import ClarabelSession
    from fneopt.solve.crossover_backend import CrossoverSession

    t0 = time.perf_counter()
    model = build_model(jammed(args.n, 2, pressure=1e-2, seed=args.seed))
    print(f"scene: jammed 2D N = {args.n}, {model.n_vars} variables, {model.A_eq.shape[0]} rows "
          f"({time.perf_counter() - t0:.1f} s)", flush=True)
    tolerances = [float(t) for t in args.tolerances.split(",")]
    crossover = CrossoverSession(model, SolverOptions())
    ipm = {t: ClarabelSession(model, SolverOptions(tolerance=t, refinement=True)) for t in tolerances}
    rows = []
    for k in range(args.objectives):
        q = np.zeros(model.n_vars)
        q[k] = -1.0  # min -fn_k: the maximum of contact k's normal force
        start = time.perf_counter()
        own = crossover.minimize(q)
        base = time.perf_counter() - start
        print(f"objective {k}: own start {base:.1f} s, vertex {-own.objective:.12f}", flush=True)
        for t in tolerances:
            start = time.perf_counter()
            point = ipm[t].minimize(q)
            t_ipm = time.perf_counter() - start
            start = time.perf_counter()
            vertex = crossover.minimize(q, start=point)
            t_cross = time.perf_counter() - start
            rows.append((k, t, base, t_ipm, t_cross, abs(vertex.objective - own.objective)))
            print(f"  start at {t:g}: ipm {t_ipm:.1f} s ({point.iterations} it) + crossover {t_cross:.1f} s; "
                  f"crossover / own start {t_cross / base:.2f}, (ipm + crossover) / (ipm + own start) "
                  f"{(t_ipm + t_cross) / (t_ipm + base):.2f}; vertex differs by {rows[-1][-1]:.1e}", flush=True)
    print("\nsummary (means over objectives; ratios against the own-start baseline of the same run)")
    for t in tolerances:
        sel = [r for r in rows if r[1] == t]
        base, t_ipm, t_cross = (float(np.mean([r[i] for r in sel])) for i in (2, 3, 4))
        print(f"  start {t:g}: own start {base:.1f} s, ipm {t_ipm:.1f} s, crossover from it {t_cross:.1f} s; "
              f"sweep per vertex objective: before {t_ipm + base:.1f} s, now {t_ipm + t_cross:.1f} s "
              f"({(t_ipm + base) / (t_ipm + t_cross):.2f}x); worst vertex difference {max(r[5] for r in sel):.1e}")


if __name__ == "__main__":
    main()
