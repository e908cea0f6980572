"""A frame laid out as real ones are, all the way to its ensemble: the commands a user runs, timed, and two figures.

The frame (``tests/photoelastic_files.py``): ``--n`` jammed bidisperse disks in a square box, written
as a real square-box frame is (one wall id for all four walls, boundary flags -2..2, each contact
listed from both disks with disagreeing values, fitted positions and radii, weak contacts missed).
Every command runs as its own ``fneopt`` process, in this order:

1. import; ``check --wall-load measured --max-imbalance auto``: the smallest allowance S per grain at
   which every measured component lies within its soft-ensemble interval;
2. the soft ensemble of the measured network itself: ``bounds --wall-load measured --max-imbalance
   SOFT`` (each disk's net force and torque / radius within SOFT: base friction's part);
3. ``infer --candidates 0.3`` (an exactly balanced network), then its ensemble with balanced wall loads:
   ``info``, ``center``, ``bounds``, ``sample --n 400``, each ``--wall-load balanced``.

Figures (``--out``): ``frame_soft_intervals.png`` (fn intervals of the soft ensemble against the
measured fn) and ``frame_balanced_intervals.png`` (fn intervals of the inferred network's ensemble
against the measured fn). ``--bounds-sample K`` bounds K random contacts instead of all (quicker).

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/frame_ensemble.py --out OUT [--n 535] [--soft 10%]``.
Times are wall seconds of this run, each with the load average before it; then the exit status.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
from frame_setup import run_commands, write_frame


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=535, help="disks")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--mu", default="0.3")
    parser.add_argument("--soft", default="10%", help="--max-imbalance of the soft ensemble")
    parser.add_argument("--bounds-sample", type=int, default=None, help="bound K random contacts, not all")
    parser.add_argument("--out", type=Path, required=True, help="folder for the figures, tables and timings")
    args = parser.parse_args()
    import pandas as pd

    from fneopt.io import load_network
    from fneopt.plot import plot_intervals, save_figure

    args.out.mkdir(parents=True, exist_ok=True)
    folder = Path(tempfile.mkdtemp(prefix="fneopt-frame-"))
    write_frame(folder, args.n, args.seed)
    mu = ["--mu", args.mu]
    some = [] if args.bounds_sample is None else ["--sample", str(args.bounds_sample), "--seed", "1"]
    commands = [
        ["import", "photoelastic", "--particles", "particles.csv", "--contacts", "contacts.csv", *mu, "--out",
         "net.json"],
        ["check", "net.json", *mu, "--wall-load", "measured", "--max-imbalance", "auto", "--json"],
        ["bounds", "net.json", *mu, "--wall-load", "measured", "--max-imbalance", args.soft, *some, "--out",
         "soft.csv", "--json"],
        ["infer", "net.json", "--sigma-n", "20%", "--candidates", "0.3", "--out", "balanced.json"],
        ["info", "balanced.json", *mu, "--wall-load", "balanced"],
        ["center", "balanced.json", *mu, "--wall-load", "balanced"],
        ["bounds", "balanced.json", *mu, "--wall-load", "balanced", *some, "--out", "balanced.csv", "--json"],
        ["sample", "balanced.json", *mu, "--wall-load", "balanced", "--n", "400", "--seed", "1", "--out",
         "samples.npz", "--no-progress"],
    ]
    timings = run_commands(folder, commands)
    (args.out / "frame_ensemble.json").write_text(json.dumps(timings, indent=1, default=str))

    net = load_network(folder / "net.json")
    measured = dict(zip(net.contact_id.tolist(), np.einsum("md,md->m", net.recorded_force, net.normal).tolist()))
    for table, name, title in (("soft.csv", "frame_soft_intervals.png",
                                f"soft ensemble of the measured frame (--max-imbalance {args.soft}, measured wall loads)"),
                               ("balanced.csv", "frame_balanced_intervals.png",
                                "ensemble of the inferred network (--candidates 0.3, balanced wall loads)")):
        if (folder / table).exists():
            t = pd.read_csv(folder / table)
            t.to_csv(args.out / table, index=False)
            save_figure(plot_intervals(t, measured, title=title), args.out / name)
            print(f"wrote {args.out / name}")
    shutil.rmtree(folder)


if __name__ == "__main__":
    main()
