"""Frictional packings made by LAMMPS (a real DEM), imported with the DEM's own contact forces.

The input scripts shipped in ``fneopt/scenes/lammps_inputs/`` (``in.jam2d``, ``in.jam3d``) make
a periodic bidisperse packing (diameters 1 and 1.4, half of each; density 1) with LAMMPS'
``pair_style granular`` (Hooke normal force ``k_n = 1000``, normal damping 5, linear-history
tangential force ``k_t = 500``, Coulomb coefficient ``mu``): random start at packing fraction
``phi0``, then cycles of isotropic compression (until the virial pressure exceeds
``pressure``; expansion instead while it is above) and relaxation with viscous damping (until the
kinetic energy per grain is below ``ke``), until a relaxed state has a pressure between ``accept *
pressure`` and ``upper * pressure``. With ``start_pressure`` the packing first comes to rest at that higher pressure,
then at a tenth of it, and so on down to ``pressure``: each stage is reached from the jammed side
by expansion, where compression from below creeps (near jamming a compression step either leaves
the packing unjammed at P ~ 0 after relaxation or jumps past the window). The final state's
contacts and forces are read by :func:`fneopt.io.lammps.read_lammps`.

Units are LAMMPS ``lj``: lengths in small-grain diameters, forces in ``k_n`` x diameter / 1000,
pressure in force / length^(d-1). The run is deterministic for a given ``seed`` (LAMMPS'
``create_atoms random`` gets seeds ``2 (seed + 1)`` and ``2 (seed + 1) + 1``) on one core.

LAMMPS comes from the ``lammps`` PyPI package (with ``mpich``; the optional extra
``fneopt[lammps]``); its ``lmp`` executable is looked for next to the Python executable, then on
``PATH``.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from fneopt.errors import FneoptError, ModelError
from fneopt.io.lammps import read_lammps, with_source
from fneopt.network import Network

#: Default LAMMPS run time limit, seconds.
DEFAULT_TIMEOUT = 900.0


class LammpsError(FneoptError):
    """LAMMPS is missing, failed, timed out, or made no usable packing."""


@dataclass(frozen=True)
class LammpsRun:
    """What a LAMMPS run reported.

    Attributes
    ----------
    converged
        Whether a relaxed state reached ``accept * pressure`` within the allowed cycles.
    phi, pressure, kinetic_energy
        Final packing fraction, virial pressure and kinetic energy per grain.
    cycles
        Compress/relax cycles run.
    seconds
        Wall time of the LAMMPS process.
    version
        The LAMMPS version line.
    """

    converged: bool
    phi: float
    pressure: float
    kinetic_energy: float
    cycles: int
    seconds: float
    version: str


def find_lmp() -> str:
    """Path of the ``lmp`` executable: next to ``sys.executable``, else on ``PATH``.

    Raises
    ------
    LammpsError
        If LAMMPS is not installed (with the install command).
    """
    here = Path(sys.executable).parent / "lmp"
    if here.exists():
        return str(here)
    found = shutil.which("lmp")
    if found:
        return found
    raise LammpsError("LAMMPS is not installed: no 'lmp' next to the Python executable or on PATH; "
                      "install it with: pip install 'fneopt[lammps]' (the lammps and mpich wheels)")


def input_script(dim: int) -> str:
    """Text of the shipped input script for ``dim`` = 2 or 3."""
    if dim not in (2, 3):
        raise ModelError(f"LAMMPS packings are 2D or 3D, got dim = {dim}")
    return resources.files("fneopt.scenes").joinpath("lammps_inputs", f"in.jam{dim}d").read_text(encoding="utf-8")


def lammps_packing(
    n: int,
    dim: int = 2,
    *,
    mu: float = 0.5,
    pressure: float = 0.1,
    seed: int = 0,
    phi0: float | None = None,
    erate: float = 2e-4,
    ke: float = 1e-16,
    accept: float = 0.2,
    upper: float = 1.5,
    cycles: int = 50,
    timeout: float = DEFAULT_TIMEOUT,
    workdir: str | os.PathLike[str] | None = None,
    start_pressure: float | None = None,
) -> Network:
    """Make a periodic frictional packing with LAMMPS and import it with its contact forces.

    Parameters
    ----------
    n
        Number of grains (at least 8; half are small).
    dim
        2 (disks) or 3 (spheres).
    mu
        Coulomb friction coefficient of the DEM (>= 0).
    pressure
        Target virial pressure (``lj`` units, see the module documentation). The final relaxed
        pressure lies between ``accept * pressure`` and about ``pressure``.
    seed
        Random seed (>= 0) of the initial positions.
    phi0
        Initial packing fraction (default 0.70 in 2D, 0.55 in 3D).
    erate
        Compression strain rate per time unit.
    ke
        Kinetic energy per grain below which a state counts as at rest: it bounds the force
        imbalance left in the packing (1e-16 leaves about 1e-6 of the mean contact force).
    accept, upper, cycles
        Stop once a relaxed state has a pressure between ``accept * pressure`` and ``upper *
        pressure``; at most ``cycles`` cycles (each compresses until the pressure exceeds
        ``pressure``, or expands until it falls below, then relaxes).
    timeout
        Seconds before the LAMMPS process is killed.
    workdir
        Folder to run in and keep the files (``grains.dump``, ``contacts.dump``, ``log.lammps``);
        default a temporary folder, removed afterwards.
    start_pressure
        Decompression protocol (for low pressures): come to rest at this pressure first (above
        ``pressure``), then at a tenth of it, ..., down to ``pressure``, each stage within the
        same ``accept`` / ``upper`` window; ``cycles`` counts the cycles of all stages. None:
        compress to ``pressure`` directly.

    Returns
    -------
    Network
        With ``recorded_force`` (the force that i exerts on j), lever arms ``R - delta/2``, and
        ``metadata`` holding the parameters and :class:`LammpsRun` figures.

    Raises
    ------
    ModelError
        For bad parameters.
    LammpsError
        If LAMMPS is missing, fails, times out or does not converge.
    """
    _check_args(n, dim, mu, pressure, seed, phi0, erate, ke, accept, upper, cycles)
    if start_pressure is not None and not float(start_pressure) > float(pressure):
        raise ModelError(f"start_pressure ({start_pressure!r}) must be above pressure ({pressure!r}); "
                         "None compresses to pressure directly")
    lmp = find_lmp()
    args = (n, dim, mu, pressure, seed, phi0, erate, ke, accept, upper, cycles, timeout, start_pressure)
    if workdir is not None:
        folder = Path(workdir)
        folder.mkdir(parents=True, exist_ok=True)
        return _run(lmp, folder, *args)
    with tempfile.TemporaryDirectory(prefix="fneopt-lammps-") as tmp:
        return _run(lmp, Path(tmp), *args)


def _check_args(n, dim, mu, pressure, seed, phi0, erate, ke, accept, upper, cycles) -> None:
    if dim not in (2, 3):
        raise ModelError(f"LAMMPS packings are 2D or 3D, got dim = {dim}")
    if int(n) != n or n < 8:
        raise ModelError(f"a LAMMPS packing needs an integer n >= 8, got {n}")
    if int(seed) != seed or seed < 0:
        raise ModelError(f"seed must be an integer >= 0, got {seed}")
    if int(cycles) != cycles or cycles < 1:
        raise ModelError(f"cycles must be an integer >= 1, got {cycles}")
    if not float(accept) < float(upper):
        raise ModelError(f"accept ({accept!r}) must be below upper ({upper!r})")
    for name, value in (("mu", mu), ("pressure", pressure), ("erate", erate), ("ke", ke), ("accept", accept),
                        ("upper", upper)):
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ModelError(f"{name} must be a number, got {value!r}") from None
        if not (v == v and abs(v) != float("inf")) or v < 0 or (v == 0 and name != "mu"):
            raise ModelError(f"{name} must be finite and {'>= 0' if name == 'mu' else '> 0'}, got {value!r}")
    if phi0 is not None and not 0 < float(phi0) < 1:
        raise ModelError(f"phi0 must lie in (0, 1), got {phi0!r}")


def _run(lmp: str, folder: Path, n, dim, mu, pressure, seed, phi0, erate, ke, accept, upper, cycles, timeout,
         start_pressure) -> Network:
    script = folder / f"in.jam{dim}d"
    script.write_text(input_script(dim), encoding="utf-8")
    variables = {"seed": int(seed) + 1, "mu": float(mu), "N": int(n), "ptarget": float(pressure),
                 "phi0": float(phi0) if phi0 is not None else (0.70 if dim == 2 else 0.55),
                 "erate": float(erate), "ke": float(ke), "accept": float(accept), "upper": float(upper),
                 "cycles": int(cycles), "pstart": float(start_pressure or 0.0)}
    cmd = [lmp, "-in", script.name, "-log", "log.lammps", "-screen", "none", "-nocite"]
    for key, value in variables.items():
        cmd += ["-var", key, repr(value) if isinstance(value, float) else str(value)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    start = time.perf_counter()
    proc = _run_process(cmd, folder, env, timeout, f"n = {n}, dim = {dim}, mu = {mu}")
    seconds = time.perf_counter() - start
    log = (folder / "log.lammps").read_text(encoding="utf-8", errors="replace") if (folder / "log.lammps").exists() else ""
    if proc.returncode != 0:
        errors = [line for line in (log + proc.stdout + proc.stderr).splitlines() if "ERROR" in line]
        detail = errors[-1] if errors else (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise LammpsError(f"LAMMPS failed (exit {proc.returncode}): {detail}")
    run = _parse_log(log, seconds)
    if not run.converged:
        raise LammpsError(f"LAMMPS made no packing at rest with pressure in [{accept:g}, {upper:g}] x {pressure:g} in {cycles} "
                          f"cycles (last: phi {run.phi:.4f}, P {run.pressure:.3g}, KE {run.kinetic_energy:.2g}); "
                          f"raise pressure or cycles")
    net = read_lammps(folder / "grains.dump", folder / "contacts.dump", dim=dim)
    if net.n_grains != n:
        raise LammpsError(f"LAMMPS placed {net.n_grains} grains, not {n} (create_atoms random could not fit them: "
                          f"lower phi0)")
    label = f"lammps {dim}D n={n} mu={mu:g} p={pressure:g} seed={seed}"
    meta = {"scene": "lammps", "n": int(n), "dim": int(dim), "mu": float(mu), "pressure_target": float(pressure),
            "seed": int(seed), **({"start_pressure": float(start_pressure)} if start_pressure is not None else {}),
            **{k: v for k, v in variables.items() if k in ("phi0", "erate", "ke", "accept", "upper", "cycles")},
            "phi": run.phi, "pressure": run.pressure, "kinetic_energy": run.kinetic_energy, "cycles_run": run.cycles,
            "lammps_seconds": run.seconds, "lammps_version": run.version}
    return with_source(net, label, meta)


def _run_process(cmd: list[str], folder: Path, env: dict[str, str], timeout: float,
                 what: str) -> subprocess.CompletedProcess:
    """Run LAMMPS in its own process group, and kill the whole group on a timeout or interrupt.

    The PyPI ``lmp`` is a Python script that starts the real binary as a child: killing only the
    script would leave LAMMPS running.
    """
    try:
        proc = subprocess.Popen(cmd, cwd=folder, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                                start_new_session=True)
    except OSError as exc:
        raise LammpsError(f"cannot run {cmd[0]}: {exc.strerror or exc}") from None
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        _kill_group(proc)
        raise LammpsError(f"LAMMPS did not finish within {timeout:g} s ({what}); raise the timeout or lower n") from None
    except BaseException:
        _kill_group(proc)
        raise
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.communicate()


_RESULT = re.compile(r"^FNEOPT_RESULT converged (\w+) phi (\S+) P (\S+) KE (\S+)", re.MULTILINE)
_CYCLE = re.compile(r"^FNEOPT_CYCLE (\d+) ", re.MULTILINE)


def _parse_log(log: str, seconds: float) -> LammpsRun:
    found = list(_RESULT.finditer(log))
    if not found:
        raise LammpsError("LAMMPS ended without its FNEOPT_RESULT line (see log.lammps)")
    match = found[-1]
    cycles = [int(c) for c in _CYCLE.findall(log)]
    first = log.splitlines()[0] if log else ""
    return LammpsRun(converged=match.group(1) == "yes", phi=float(match.group(2)), pressure=float(match.group(3)),
                     kinetic_energy=float(match.group(4)), cycles=max(cycles, default=0), seconds=seconds,
                     version=first.strip())
