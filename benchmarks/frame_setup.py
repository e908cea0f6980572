"""What the frame benchmarks share: the real-like frame written to a folder, and ``fneopt`` commands run one per process.

:func:`write_frame` writes ``particles.csv`` and ``contacts.csv`` of ``tests/photoelastic_files.py``'s
real-like frame (``n`` jammed bidisperse disks in a square box, laid out as a real square-box frame:
one wall id for all four walls, boundary flags -2..2, each contact listed from both disks with
disagreeing values, fitted positions and radii, weak contacts missed). :func:`run_commands` runs
``fneopt ARGV`` for each ARGV in that folder as its own process (start-up, reading and writing
included) and prints its wall seconds, exit status and the last line of its output.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from photoelastic_files import jammed_box, write_real_like_frame  # noqa: E402

#: the keys of a ``--json`` answer that :func:`run_commands` prints in place of its last line
SUMMARY_KEYS = ("status", "smallest_imbalance", "error", "worst_width", "mean_force", "n_solves", "seconds")


def write_frame(folder: Path, n: int, seed: int) -> None:
    """The real-like frame of ``n`` disks (seed ``seed``) as ``folder/particles.csv`` and ``folder/contacts.csv``."""
    pos, rad, pairs, forces, _ = jammed_box(n, seed=seed)
    write_real_like_frame(folder, pos, rad, pairs, forces, seed=seed)


def fneopt_executable() -> str:
    """The ``fneopt`` beside this Python (a venv's), else the one on PATH."""
    beside = Path(sys.executable).with_name("fneopt")
    return str(beside) if beside.exists() else (shutil.which("fneopt") or str(beside))


def load_average() -> str:
    """The 1-minute load average (timings on a shared machine need it beside them)."""
    try:
        return f"{os.getloadavg()[0]:.2f}"
    except OSError:
        return "n/a"


def run_commands(folder: Path, commands: list[list[str]]) -> list[dict]:
    """Run ``fneopt ARGV`` for each of ``commands`` in ``folder``, one process each; print and return a row per
    command (command, seconds, exit, load before it, and the ``--json`` answer's summary or the last line)."""
    fneopt = fneopt_executable()
    rows = []
    print(f"{'seconds':>8}  {'exit':>4}  {'load':>5}  command / last line of its output")
    for argv in commands:
        load = load_average()
        t0 = time.perf_counter()
        run = subprocess.run([fneopt, *argv], cwd=folder, capture_output=True, text=True)
        seconds = time.perf_counter() - t0
        text = (run.stdout + run.stderr).strip()
        last: object = text.splitlines()[-1] if text else ""
        doc = None
        if "--json" in argv and run.returncode == 0:
            doc = json.loads(run.stdout)
            last = {k: doc.get(k) for k in SUMMARY_KEYS if k in doc}
        print(f"{seconds:8.2f}  {run.returncode:4d}  {load:>5}  fneopt {' '.join(argv)}\n{'':23}{last}")
        rows.append({"command": "fneopt " + " ".join(argv), "seconds": seconds, "exit": run.returncode,
                     "load": load, "result": doc if doc is not None else last})
    return rows
