"""Why all-contact bounds of the inferred real-like frame take minutes: the cost of one LP, by solver, in one run.

``bounds --wall-load balanced`` on the frame's inferred network (``infer --candidates 0.3``: 1249
contacts, 2492 variables, mu = 0.3) solves one LP per normal-force maximum and per tangential end
(3743 on the 535-disk frame, every one on the ``ipm`` path); its time is that count times the cost
of one. This measures that cost on ``--objectives`` random normal-force maxima, in this process,
the sessions interleaved objective by objective (a loaded machine slows them alike), CPU seconds
per solve (thread time: what the solve itself took, whatever else runs):

- Clarabel as the ``ipm`` path opens it (its tolerance for the certified 1e-6 <f>), with and
  without iterative refinement (the sweep's default for 2D friction in the split variables);
- HiGHS's hot-started simplex (the ``simplex`` path: one model, the cost changed), dual and primal,
  on ``--simplex-objectives`` of them (1-4 s each here);
- the same Clarabel solve on a periodic jammed packing of about the same size (``scene jammed --n
  500``, bounded with ``--pressure 1``; no walls): whether the walls make the frame's LPs dear.

Each Clarabel answer is certified as the sweep certifies it (weak-duality end from its multipliers with
the box, primal end from its repaired point); the widest interval over the error is printed.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/frame_lp_cost.py [--n 535] [--objectives 12]``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from frame_setup import load_average, write_frame


def _models(n: int, seed: int, folder: Path):
    from fneopt.cli import main
    from fneopt.io import load_network
    from fneopt.model import build_model
    from fneopt.scenes import jammed
    from fneopt.walls import measured_wall_loads

    write_frame(folder, n, seed)
    net, inferred = folder / "net.json", folder / "balanced.json"
    assert main(["import", "photoelastic", "--particles", str(folder / "particles.csv"), "--contacts",
                 str(folder / "contacts.csv"), "--mu", "0.3", "--out", str(net)]) == 0
    assert main(["infer", str(net), "--sigma-n", "20%", "--candidates", "0.3", "--out", str(inferred)]) == 0
    frame = load_network(inferred)
    # the inferred network balances exactly, so --wall-load balanced uses the measured totals as they are
    walled = build_model(frame, mu=0.3, wall_loads=measured_wall_loads(frame, per="side"))
    periodic = build_model(jammed(500, 2, seed=seed), mu=0.3, pressure=1.0)  # as `scene jammed --n 500`
    return walled, periodic


class _Clarabel:
    """One Clarabel session as the ``ipm`` path opens it, and the sweep's certificate of each answer."""

    def __init__(self, model, refinement: bool):
        from fneopt.solve import SolverOptions, get_backend
        from fneopt.sweep.paths import ipm_tolerance
        from fneopt.sweep.repair import Certifier

        self.model = model
        self.cert = Certifier(model, method="relative-interior", solver="clarabel")
        m = model.n_contacts
        self.error = 1e-6 * float(np.mean(self.cert.interior.x[:m]))
        self.session = get_backend("clarabel").open(model, SolverOptions(tolerance=ipm_tolerance(self.error),
                                                                           refinement=refinement))
        self.cpu, self.iterations, self.widths = [], [], []

    def solve(self, col: int) -> None:
        q = np.zeros(self.model.n_vars)
        q[col] = -1.0  # max x_col
        t = time.thread_time()
        out = self.session.minimize(q)
        self.cpu.append(time.thread_time() - t)
        if out.x is None:
            raise SystemExit(f"clarabel ended {out.raw_status}")
        self.iterations.append(out.iterations)
        upper = float(self.cert.upper_bound(-q, out.dual_eq, out.dual_ineq))
        lower = float(-q @ self.cert.repair(out.x).x)
        self.widths.append((upper - lower) / self.error)


def _simplex(model, strategy: str, cols: np.ndarray) -> tuple[float, float]:
    from fneopt.solve import SolverOptions, get_backend

    session = get_backend("highs").open(model, SolverOptions(simplex=strategy))
    cpu, iters = [], []
    for col in cols:
        q = np.zeros(model.n_vars)
        q[col] = -1.0
        t = time.thread_time()
        out = session.minimize(q)
        cpu.append(time.thread_time() - t)
        iters.append(out.iterations)
    # the first solve is cold; the hot-started ones follow
    return float(np.median(cpu[1:])), float(np.median(iters[1:]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=535, help="disks of the frame")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--objectives", type=int, default=12, help="Clarabel objectives per session")
    parser.add_argument("--simplex-objectives", type=int, default=4, help="HiGHS objectives per strategy")
    args = parser.parse_args()
    print(f"load average {load_average()}; OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    with tempfile.TemporaryDirectory(prefix="fneopt-frame-") as tmp:
        walled, periodic = _models(args.n, args.seed, Path(tmp))
    rng = np.random.default_rng(args.seed)
    sessions = {"frame, refinement on": _Clarabel(walled, True), "frame, refinement off": _Clarabel(walled, False),
                "periodic jammed 500, refinement on": _Clarabel(periodic, True),
                "periodic jammed 500, refinement off": _Clarabel(periodic, False)}
    frame_cols = rng.choice(walled.n_contacts, args.objectives, replace=False)
    periodic_cols = rng.choice(periodic.n_contacts, args.objectives, replace=False)
    for k in range(args.objectives):
        for name, s in sessions.items():
            s.solve(int(periodic_cols[k] if name.startswith("periodic") else frame_cols[k]))
    print(f"{'LP':38s} {'variables':>9s} {'ms CPU':>8s} {'iters':>6s} {'width/error':>11s}")
    for name, s in sessions.items():
        print(f"{'clarabel, ' + name:38s} {s.model.n_vars:9d} {1e3 * np.median(s.cpu):8.1f} "
              f"{np.median(s.iterations):6.1f} {max(s.widths):11.3f}")
    base = np.median(sessions["frame, refinement on"].cpu)
    print(f"refinement off / on: {np.median(sessions['frame, refinement off'].cpu) / base:.2f} of the CPU per LP")
    for strategy in ("dual", "primal"):
        ms, iters = _simplex(walled, strategy, frame_cols[:max(2, args.simplex_objectives)])
        print(f"{'highs hot-started ' + strategy + ' simplex, frame':38s} {walled.n_vars:9d} {1e3 * ms:8.1f} "
              f"{iters:6.0f} {'(vertex)':>11s}   {ms / base:.1f} x clarabel with refinement")
    print(f"load average {load_average()}")


if __name__ == "__main__":
    main()
