"""The LAMMPS packings of the eta-vs-mu study: one per (dim, n, pressure, mu, seed), made once.

A packing is the slow part of a study task (minutes for a frictionless packing of 1000 disks: its
relaxation slows down near jamming), so it is stored as ``PACKINGS/<key>.json`` (the
``fneopt-network/1`` file with the DEM's forces and the LAMMPS figures in its metadata) and read
back by every later run: the analysis can change without remaking packings, and a killed run
loses at most the packings in flight.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

#: LAMMPS settings of the study's packings (see :func:`fneopt.scenes.lammps_packing.lammps_packing`):
#: frictionless packings creep towards jamming in many compress/relax cycles, so allow many
CYCLES = 300
TIMEOUT = 3600.0
#: start closer to jamming than the library default (the gas phase is not what we study)
PHI0 = {2: 0.75, 3: 0.55}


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
    from fneopt.scenes.lammps_packing import lammps_packing

    path = packing_path(folder, task)
    if path.exists():
        return load_network(path), True
    dim = int(task["dim"])
    # a few dozen grains jump across a narrow pressure window: quick packings accept a wide one
    extra: dict[str, Any] = ({"phi0": 0.80 if dim == 2 else 0.58, "erate": 1e-3, "accept": 0.05, "upper": 5.0}
                             if task.get("quick") else {"phi0": PHI0[dim]})
    net = lammps_packing(int(task["n"]), dim, mu=float(task["mu"]), pressure=float(task["pressure"]),
                         seed=int(task["seed"]), cycles=CYCLES, timeout=TIMEOUT, **extra)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".part")
    write_json(net, tmp)
    tmp.replace(path)  # a killed run never leaves a half-written packing behind
    return net, False


def make_packing(task: Mapping[str, Any], folder: str | Path) -> dict[str, Any]:
    """The packing stage's task: make (or find) the packing in ``folder``; its LAMMPS figures."""
    net, stored = load_or_make(task, folder)
    meta = net.metadata
    return {"stored": stored, "phi": meta.get("phi"), "pressure": meta.get("pressure"),
            "cycles_run": meta.get("cycles_run"), "lammps_seconds": meta.get("lammps_seconds"),
            "z_all": net.coordination(), "contacts": net.n_contacts}
