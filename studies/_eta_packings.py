"""The LAMMPS packings of the eta-vs-mu study: one per (dim, n, pressure, mu, seed), made once.

A packing is the slow part of a study task (minutes for a frictionless packing of 1000 disks: its
relaxation slows down near jamming), so it is stored as ``PACKINGS/<key>.json`` (the
``fneopt-network/1`` file with the DEM's forces and the LAMMPS figures in its metadata) and read
back by every later run: the analysis can change without remaking packings, and a killed run
loses at most the packings in flight.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

#: LAMMPS settings of the study's packings (see :func:`fneopt.scenes.lammps_packing.lammps_packing`):
#: frictionless packings creep towards jamming in many compress/relax cycles, so allow many
CYCLES = 150
TIMEOUT = 3600.0
#: the pressure window of the second try when the first one's compress/relax cycles kept jumping
#: across [0.2, 1.5] x pressure (the library default)
RETRY_WINDOW = {"accept": 0.1, "upper": 2.5}
#: start closer to jamming than the library default (the gas phase is not what we study)
PHI0 = {2: 0.75, 3: 0.55}
#: packings below this pressure are made by decompression from it (``start_pressure`` of
#: :func:`fneopt.scenes.lammps_packing.lammps_packing`): compressing to them from below creeps. Measured
#: here, 2D N = 1000, mu = 0, p = 0.004 by compression: 150 cycles, 214 s, and no packing at rest in the
#: window (every relaxed state at P ~ 1e-10 or past it). Full and quick (the grid pressures of the study)
DECOMPRESS_FROM = {False: 0.04, True: 0.1}


def packing_key(dim: int, n: int, pressure: float, mu: float, seed: int) -> str:
    """The file name (without ``.json``) of one packing; every parameter that changes it is in it."""
    return f"d{dim}-n{n}-p{pressure:g}-mu{mu:g}-s{seed}"


def packing_path(folder: str | Path, task: Mapping[str, Any]) -> Path:
    return Path(folder) / (packing_key(int(task["dim"]), int(task["n"]), float(task["pressure"]), float(task["mu"]),
                                       int(task["seed"])) + ".json")


def load_or_make(task: Mapping[str, Any], folder: str | Path):
    """The packing of ``task`` (keys ``dim``, ``n``, ``pressure``, ``mu``, ``seed``, optional ``quick``):
    read from ``folder`` when made before, else made by LAMMPS and stored there.

    Returns the network and whether it was read from the store.
    """
    from fneopt.io import load_network
    from fneopt.io.json_format import write_json
    from fneopt.scenes.lammps_packing import LammpsError, lammps_packing

    path = packing_path(folder, task)
    failed = path.with_name(path.stem + ".failed.json")
    if path.exists():
        return load_network(path), True
    if failed.exists():  # LAMMPS runs are deterministic: a failed packing would only fail again
        raise LammpsError(json.loads(failed.read_text(encoding="utf-8"))["error"] + f" (stored in {failed.name})")
    dim = int(task["dim"])
    # a few dozen grains jump across a narrow pressure window: quick packings accept a wide one
    extra: dict[str, Any] = ({"phi0": 0.80 if dim == 2 else 0.58, "erate": 1e-3, "accept": 0.05, "upper": 5.0}
                             if task.get("quick") else {"phi0": PHI0[dim]})
    args = dict(mu=float(task["mu"]), pressure=float(task["pressure"]), seed=int(task["seed"]), timeout=TIMEOUT)
    start = DECOMPRESS_FROM[bool(task.get("quick"))]
    if float(task["pressure"]) < start:
        args["start_pressure"] = start
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        try:
            net = lammps_packing(int(task["n"]), dim, cycles=CYCLES, **args, **extra)
        except LammpsError as exc:
            if "made no packing at rest" not in str(exc):
                raise
            # near jamming one compress/relax step can jump across the window: once more, wider
            net = lammps_packing(int(task["n"]), dim, cycles=CYCLES, **args, **{**extra, **RETRY_WINDOW})
    except LammpsError as exc:
        # only a converged-nowhere run is deterministic; a timeout or a killed process depends on the machine
        if "made no packing at rest" in str(exc) or "could not fit them" in str(exc):
            failed.write_text(json.dumps({"error": str(exc)}) + "\n", encoding="utf-8")
        raise
    tmp = path.with_name(path.name + ".part")
    write_json(net, tmp)
    tmp.replace(path)  # a killed run never leaves a half-written packing behind
    return net, False
