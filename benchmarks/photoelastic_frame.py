"""The photoelastic workflow as a user runs it, on a frame laid out as real ones are: wall time per command.

The frame (``tests/photoelastic_files.py``): ``--n`` jammed bidisperse disks in a square box,
written as a real square-box frame is (one wall id for all four walls, boundary flags -2..2, each
contact listed from both disks with disagreeing values, fitted positions and radii, weak contacts
missed: as in real frames, exact balance on the listed contacts admits only the zero network).
Every command runs as a separate ``fneopt`` process (start-up, reading and writing included),
in this order: import, check, infer (exact: refused, exit 3), infer --sigma-balance, infer
--candidates, info / center / bounds --sample on the candidates' network with its wall loads.

Run: ``OPENBLAS_NUM_THREADS=1 python benchmarks/photoelastic_frame.py [--n 535] [--seed 0] [--sample 8]``;
on a real frame instead: ``--particles P.csv --contacts C.csv [--frame K]`` (the same commands on those files).
Times are wall seconds of this run, each with the load average before it; then the exit status.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from frame_setup import run_commands, write_frame


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=535, help="disks")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--sample", type=int, default=8, help="contacts bounded by the last command")
    parser.add_argument("--mu", default="0.3")
    parser.add_argument("--particles", type=Path, default=None, help="a real frame's particle table")
    parser.add_argument("--contacts", type=Path, default=None, help="a real frame's contact table")
    parser.add_argument("--frame", default=None, help="the frame to read from a multiframe file")
    args = parser.parse_args()
    if (args.particles is None) != (args.contacts is None):
        parser.error("--particles and --contacts go together")
    folder = Path(tempfile.mkdtemp(prefix="fneopt-frame-"))
    start = time.perf_counter()
    if args.particles is not None:
        shutil.copyfile(args.particles, folder / "particles.csv")
        shutil.copyfile(args.contacts, folder / "contacts.csv")
        print(f"frame: {args.particles} and {args.contacts}, copied to {folder}")
    else:
        write_frame(folder, args.n, args.seed)
        print(f"frame: {args.n} disks, written in {time.perf_counter() - start:.1f} s to {folder}")
    frame = ["--frame", args.frame] if args.frame is not None else []
    mu = ["--mu", args.mu]
    commands = [
        ["import", "photoelastic", "--particles", "particles.csv", "--contacts", "contacts.csv", *frame, *mu,
         "--out", "net.json"],
        ["check", "net.json", *mu],
        ["infer", "net.json", "--sigma-n", "20%"],
        ["infer", "net.json", "--sigma-n", "20%", "--sigma-balance", "20%", "--out", "soft.json"],
        ["infer", "net.json", "--sigma-n", "20%", "--candidates", "0.3", "--out", "balanced.json"],
        ["info", "balanced.json", *mu, "--wall-load", "measured"],
        ["center", "balanced.json", *mu, "--wall-load", "measured"],
        ["bounds", "balanced.json", *mu, "--wall-load", "measured", "--sample", str(args.sample), "--seed", "1"],
    ]
    run_commands(folder, commands)
    shutil.rmtree(folder)


if __name__ == "__main__":
    main()
