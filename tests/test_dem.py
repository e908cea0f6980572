"""DEM input: LAMMPS / MercuryDPM / LIGGGHTS readers, their sign conventions, ``fneopt check``, and
real LAMMPS packings whose own forces satisfy the model and lie inside fneopt's bounds.

Tolerances (relative to the mean normal force <fn>):

- ``EXACT``: files written here from forces balanced to rounding (simplex vertices, or the
  exact two-grain chain) must check to 1e-9;
- ``DEM_VIOLATION`` = 1e-5: LAMMPS packings are "at rest" once the kinetic energy per grain is
  below ``ke = 1e-16`` (the scene's default). The residual force on a grain is then the viscous
  and inertial force of velocities ~sqrt(2 ke / m) ~ 1e-8: measured 7e-9 .. 6e-7 of <fn>;
- ``ENSEMBLE_DISTANCE`` = 1e-3: how far (max norm over all components) the DEM network may be
  from the nearest member of its ensemble (one LP/SOCP, ``fneopt.check.ensemble_distance``).
  Near-isostatic polytopes are thin and badly conditioned, so an imbalance of 5e-7 can put the
  nearest member 300 times farther: measured 1e-8 .. 3e-5 (fast tests), up to 1.7e-4 (a 3D
  packing of 80 grains);
- ``BOUNDS_SLACK`` = 1e-6: a DEM component may then exceed its exact [min, max] by at most that
  distance (the nearest member lies inside every bound) plus the solvers' error (HiGHS vertices
  ~1e-12; Clarabel at tolerance 1e-8 of the force scale ~ <fn>). The small packings of the fast
  tests are inside outright (by >= 3e-6 of <fn>); larger ones exceed by up to 2.4e-5, never
  more than their distance.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fneopt.check import check_forces, measured_stress, recorded_components
from fneopt.cli import main
from fneopt.errors import NetworkError
from fneopt.io import load_network
from fneopt.io.dem import read_liggghts, read_mercury
from fneopt.io.lammps import read_dump, read_lammps
from fneopt.model import build_model
from fneopt.network import Network

EXACT = 1e-9
DEM_VIOLATION = 1e-5
ENSEMBLE_DISTANCE = 1e-3
BOUNDS_SLACK = 1e-6

HAVE_LMP = (Path(sys.executable).parent / "lmp").exists() or shutil.which("lmp") is not None
# CI installs .[test] (which has lammps and mpich): there a missing LAMMPS fails instead of skipping
needs_lammps = pytest.mark.skipif(not HAVE_LMP and not os.environ.get("CI"), reason="LAMMPS (fneopt[lammps]) not installed")


# ============================================================================ writers of DEM files
def _r(v: float) -> str:
    return repr(float(v))


def _box_item(net: Network) -> str:
    cell = np.zeros((3, 3))
    cell[:net.dim, :net.dim] = net.box
    if net.dim == 2:
        cell[2, 2] = 1.0
    xy, xz, yz = (float(v) for v in (cell[1, 0], cell[2, 0], cell[2, 1]))
    lx, ly, lz = (float(v) for v in (cell[0, 0], cell[1, 1], cell[2, 2]))
    zlo = -0.5 if net.dim == 2 else 0.0
    if xy == xz == yz == 0:
        return f"ITEM: BOX BOUNDS pp pp pp\n0 {lx!r}\n0 {ly!r}\n{zlo} {zlo + lz!r}\n"
    xlo_b, xhi_b = min(0.0, xy, xz, xy + xz), lx + max(0.0, xy, xz, xy + xz)
    ylo_b, yhi_b = min(0.0, yz), ly + max(0.0, yz)
    return (f"ITEM: BOX BOUNDS xy xz yz pp pp pp\n{xlo_b!r} {xhi_b!r} {xy!r}\n{ylo_b!r} {yhi_b!r} {xz!r}\n"
            f"{zlo} {zlo + lz!r} {yz!r}\n")


def write_lammps(net: Network, force: np.ndarray, folder: Path, *, named: bool = False, step: int = 100,
                 reverse: bool = False) -> tuple[Path, Path]:
    """The LAMMPS dump pair of a network whose contact c (i -> j) carries ``force[c]`` (i on j).

    Atom ids are grain rows + 1; ``reverse`` writes each contact from j's side (patom1 = j).
    """
    d = net.dim
    pos3 = np.column_stack([net.position, np.zeros(net.n_grains)]) if d == 2 else net.position
    g = [f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{net.n_grains}\n", _box_item(net),
         "ITEM: ATOMS id type x y z radius\n"]
    g += [f"{k + 1} 1 {_r(p[0])} {_r(p[1])} {_r(p[2])} {_r(r)}\n" for k, (p, r) in enumerate(zip(pos3, net.radius))]
    names = "patom1 patom2 dist force fx fy fz p1 p2 p3 p4 p10 p11 p12" if named else \
        " ".join([f"c_a[{k}]" for k in (1, 2)] + [f"c_b[{k}]" for k in range(1, 13)])
    c = [f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ENTRIES\n{net.n_contacts}\n", _box_item(net),
         f"ITEM: ENTRIES index {names}\n"]
    for k in range(net.n_contacts):
        i, j, b, f = net.i[k], net.j[k], net.branch[k], force[k]
        on_i = -f  # the force on atom i
        if reverse:
            i, j, b, on_i = j, i, -b, f
        n = b / np.linalg.norm(b)
        normal = np.dot(on_i, n) * n
        tang = on_i - normal
        z = lambda v: [*v, 0.0] if d == 2 else list(v)  # noqa: E731
        vals = [np.linalg.norm(b), np.linalg.norm(normal), *z(normal), *z(tang), np.linalg.norm(tang), *z(-b)]
        c.append(f"{k + 1} {i + 1} {j + 1} " + " ".join(repr(float(v)) for v in vals) + "\n")
    gp, cp = folder / "grains.dump", folder / "contacts.dump"
    gp.write_text("".join(g))
    cp.write_text("".join(c))
    return gp, cp


def write_mercury(net: Network, force: np.ndarray, folder: Path, *, both_sides: bool = True) -> Path:
    """MercuryDPM .data + .fstat of an orthorhombic periodic network (particles = grain rows)."""
    d = net.dim
    lo, hi = np.zeros(d), np.diag(net.box)
    data = [f"{net.n_grains} 0.5 " + " ".join(map(_r, lo)) + " " + " ".join(map(_r, hi))]
    for p, r in zip(net.position, net.radius):
        if d == 2:
            data.append(f"{_r(p[0])} {_r(p[1])} 0 0 {_r(r)} 0 0 0")
        else:
            data.append(f"{_r(p[0])} {_r(p[1])} {_r(p[2])} 0 0 0 {_r(r)} 0 0 0 0 0 0 0")
    fstat = ["# 0.5 0 0 0 1 1 1", "# info", "# info"]
    for k in range(net.n_contacts):
        i, j, b, f = int(net.i[k]), int(net.j[k]), net.branch[k], force[k]
        dist = np.linalg.norm(b)
        delta = net.radius[i] + net.radius[j] - dist
        sides = [(i, j, -b / dist, -f)] + ([(j, i, b / dist, f)] if both_sides else [])
        for a, o, n, on_a in sides:  # n points from the partner to a; on_a is the force on a
            fn = float(np.dot(on_a, n))
            ft_vec = on_a - fn * n
            ft = float(np.linalg.norm(ft_vec))
            t = ft_vec / ft if ft > 0 else np.zeros(d)
            cp = net.position[a] - (net.radius[a] - delta / 2) * n
            v3 = lambda v: list(v) + ([0.0] if d == 2 else [])  # noqa: E731
            vals = [0.5, a, o, *v3(cp), delta, 0.0, fn, ft, *v3(n), *v3(t)]
            fstat.append(" ".join(repr(float(v)) if not isinstance(v, int) else str(v) for v in vals))
    (folder / "run.data").write_text("\n".join(data) + "\n")
    path = folder / "run.fstat"
    path.write_text("\n".join(fstat) + "\n")
    return path


def write_liggghts(net: Network, force: np.ndarray, folder: Path) -> tuple[Path, Path]:
    """LIGGGHTS dump custom + pair/gran/local dump (22 unnamed columns) of a 3D network."""
    gp, _ = write_lammps(net, force, folder)
    rows = []
    for k in range(net.n_contacts):
        i, j, b, f = int(net.i[k]), int(net.j[k]), net.branch[k], force[k]
        on_i = -f
        n = b / np.linalg.norm(b)
        fnv = np.dot(on_i, n) * n
        xi = net.position[i]
        xj = np.mod(xi + b, np.diag(net.box))
        delta = net.radius[i] + net.radius[j] - np.linalg.norm(b)
        cp = xi + net.radius[i] / (net.radius[i] + net.radius[j]) * b
        vals = [*xi, *xj, i + 1, j + 1, 1.0, *on_i, *fnv, *(on_i - fnv), delta, *cp]
        rows.append(" ".join(repr(float(v)) for v in vals))
    cp_path = folder / "pairs.dump"
    cp_path.write_text(f"ITEM: TIMESTEP\n100\nITEM: NUMBER OF ENTRIES\n{len(rows)}\n" + _box_item(net)
                       + "ITEM: ENTRIES " + " ".join(f"c_p[{k}]" for k in range(1, 23)) + "\n" + "\n".join(rows) + "\n")
    return gp, cp_path


# ============================================================================ balanced networks
def chain() -> tuple[Network, np.ndarray]:
    """Two disks (r = 0.5) 0.95 apart in a periodic box of side 1.9 along x: two contacts (direct and
    through the boundary) carry fn = 2 each, exactly balanced."""
    net = Network.from_arrays([[0.5, 2.5], [1.45, 2.5]], [0.5, 0.5], [0, 0], [1, 1], box=[1.9, 5.0],
                              branch=[[0.95, 0.0], [-0.95, 0.0]], arm_i=[0.475, 0.475], arm_j=[0.475, 0.475])
    return net, 2.0 * net.normal


def lp_forces(net: Network, mu: float, seed: int = 3) -> np.ndarray:
    """A vertex of the frictional force polytope (random objective): balanced to rounding.

    3D: a vertex of the inscribed 8-facet pyramid model (an LP), inside the exact cone.
    """
    from fneopt.model import ConeApproximation
    from fneopt.solve import get_backend, minimize

    model = build_model(net, mu=mu, cone=ConeApproximation("inscribed", 8) if net.dim == 3 else None)
    session = get_backend("highs", model).open(model)
    c = np.random.default_rng(seed).normal(size=model.n_vars)
    x = minimize(session, c, None).x
    return model.force_vectors(x)


def _lattice(kind: str):
    from fneopt import scenes

    return {"triangular": scenes.triangular(4), "square": scenes.square(4), "fcc": scenes.fcc(2)}[kind]


# ============================================================================ sign conventions with LAMMPS
TWO_GRAIN = """dimension {dim}
units lj
atom_style sphere
boundary p p p
comm_modify vel yes
region box block 0 10 0 10 {zlo} {zhi}
create_box 1 box
create_atoms 1 single 5.0 5.0 {z}
create_atoms 1 single 5.9 5.3 {z2}
set atom 1 diameter 1.0
set atom 2 diameter 1.2
set group all density 1.0
pair_style granular
pair_coeff * * hooke 1000.0 5.0 tangential linear_history 500.0 1.0 0.5 damping mass_velocity
timestep 0.001
fix int all nve/sphere
{e2d}
velocity all set 0 0 0
set atom 2 vx 0.0 vy 1.0 vz {vz}
run 5
compute cpl all property/local patom1 patom2 cutoff radius
compute cpr all pair/local dist force fx fy fz p1 p2 p3 p4 p10 p11 p12 cutoff radius
dump dc all local 1 contacts.dump index c_cpl[1] c_cpl[2] c_cpr[*]
dump_modify dc format float %.15g
dump dg all custom 1 grains.dump id type x y z radius fx fy fz tqx tqy tqz
dump_modify dg format float %.15g sort id
run 0
"""


def _lmp() -> str:
    from fneopt.scenes.lammps_packing import find_lmp

    return find_lmp()


@needs_lammps
@pytest.mark.parametrize("dim", [2, 3])
def test_two_grain_sign_conventions(tmp_path, dim):
    """fx..fz + p1..p3 is the force on patom1, p10..p12 = x_i - x_j, torques act at R - delta/2."""
    script = TWO_GRAIN.format(dim=dim, zlo=-0.5 if dim == 2 else 0, zhi=0.5 if dim == 2 else 10,
                              z=0.0 if dim == 2 else 5.0, z2=0.0 if dim == 2 else 5.2,
                              e2d="fix e2d all enforce2d" if dim == 2 else "", vz=0.0 if dim == 2 else -0.5)
    (tmp_path / "in.two").write_text(script)
    subprocess.run([_lmp(), "-in", "in.two", "-log", "none", "-screen", "none"], cwd=tmp_path, check=True, timeout=60)
    net = read_lammps(tmp_path / "grains.dump", tmp_path / "contacts.dump")
    assert net.dim == dim and net.n_contacts == 1
    dump = read_dump(tmp_path / "grains.dump")
    cols = {c: k for k, c in enumerate(dump.columns)}
    axes = "xyz"[:dim]
    per_atom_force = dump.data[:, [cols["f" + a] for a in axes]]
    per_atom_torque = dump.data[:, [cols["tqz"]]] if dim == 2 else dump.data[:, [cols[c] for c in ("tqx", "tqy", "tqz")]]
    f = net.recorded_force[0]
    i, j = int(net.i[0]), int(net.j[0])
    # grain j receives +f, grain i receives -f (the only contact)
    scale = np.linalg.norm(f)
    assert np.allclose(per_atom_force[j], f, rtol=0, atol=1e-9 * scale)
    assert np.allclose(per_atom_force[i], -f, rtol=0, atol=1e-9 * scale)
    assert np.allclose(net.branch[0], net.position[j] - net.position[i], atol=1e-9)
    fn, ft = recorded_components(net)
    assert fn[0] > 0 and np.linalg.norm(ft[0]) > 0.01 * fn[0]  # repulsive, with a real tangential part
    model = build_model(net, mu=0.5, stress=measured_stress(net), prune=False)
    torque = model.grain_torques(net.recorded_force)
    tq = per_atom_torque.reshape(torque.shape)
    assert np.allclose(torque, tq, rtol=0, atol=1e-8 * scale)
    # with arms = R instead of R - delta/2 the torques would not match
    delta = net.radius.sum() - np.linalg.norm(net.branch[0])
    assert delta > 1e-3
    wrong = build_model(Network.from_arrays(net.position, net.radius, net.i, net.j, box=net.box,
                                            branch=net.branch, recorded_force=net.recorded_force),
                        mu=0.5, stress=measured_stress(net), prune=False).grain_torques(net.recorded_force)
    assert np.max(np.abs(wrong - tq)) > 1e-3 * np.max(np.abs(tq))


# ============================================================================ readers on written files
def test_lammps_chain_positional_header_and_snapshots(tmp_path):
    net, f = chain()
    gp, cp = write_lammps(net, f, tmp_path, reverse=True)
    # an earlier snapshot with other forces: the reader takes the last one, or the one asked for
    early_g = gp.read_text().replace("TIMESTEP\n100", "TIMESTEP\n0")
    early_c = cp.read_text().replace("TIMESTEP\n100", "TIMESTEP\n0")
    early_c = early_c.replace(" -2.0 0.0 0.0 ", " -3.0 0.0 0.0 ")
    gp.write_text(early_g + gp.read_text())
    cp.write_text(early_c + cp.read_text())
    got = read_lammps(gp, cp)
    assert got.dim == 2 and got.metadata["timestep"] == 100 and got.n_contacts == 2
    # written from j's side: the network's contact is then j -> i with the opposite force
    assert np.array_equal(got.i, [1, 1]) and np.array_equal(got.j, [0, 0])
    assert np.allclose(got.recorded_force, -f, atol=1e-15)
    assert np.allclose(got.arm_i, 0.475) and np.allclose(got.arm_j, 0.475)
    res = check_forces(got)
    assert res.max_violation < EXACT and res.residuals["nonnegativity"] == 0
    old = read_lammps(gp, cp, timestep=0)
    assert old.metadata["timestep"] == 0 and check_forces(old).residuals["force_balance"] > 0.1


@pytest.mark.parametrize("kind", ["triangular", "fcc"])
def test_lammps_reader_frictional_lattice(tmp_path, kind):
    """A balanced frictional vertex written as LAMMPS dumps (triclinic box for the triangular cell)."""
    net = _lattice(kind)
    f = lp_forces(net, 0.5)
    gp, cp = write_lammps(net, f, tmp_path, named=True)
    got = read_lammps(gp, cp)
    assert got.dim == net.dim and np.allclose(got.box, net.box, atol=1e-12)
    assert np.allclose(got.branch, net.branch, atol=1e-12) and np.allclose(got.recorded_force, f, atol=1e-12)
    fn, ft = recorded_components(got)
    assert np.max(np.linalg.norm(ft, axis=1)) > 0.01 * fn.mean()
    res = check_forces(got, mu=0.5)
    assert res.max_violation < EXACT and (res.sliding_contacts > 0 or net.dim == 3)


def test_lammps_column_mapping(tmp_path):
    net = _lattice("triangular")
    f = lp_forces(net, 0.5)
    gp, cp = write_lammps(net, f, tmp_path)
    lines = cp.read_text().replace("c_a[1] c_a[2]", "first second").splitlines()
    lines = [line + (" extra" if line.startswith("ITEM: ENTRIES") else " 0" if k > 8 else "") for k, line in enumerate(lines)]
    cp.write_text("\n".join(lines) + "\n")
    with pytest.raises(NetworkError, match="patom1"):
        read_lammps(gp, cp)
    mapping = {"patom1": "first", "patom2": "second", "dist": "c_b[1]", "fx": "c_b[3]", "fy": "c_b[4]", "fz": "c_b[5]",
               "p1": "c_b[6]", "p2": "c_b[7]", "p3": "c_b[8]", "p10": "c_b[10]", "p11": "c_b[11]", "p12": "c_b[12]"}
    got = read_lammps(gp, cp, contact_columns=mapping)
    assert np.allclose(got.recorded_force, f)
    # without p10..p12 the branch comes from the positions (minimum image)
    del mapping["p10"], mapping["p11"], mapping["p12"]
    assert np.allclose(read_lammps(gp, cp, contact_columns=mapping).branch, net.branch)


@pytest.mark.parametrize("ghost", [False, True])
def test_mercury_chain(tmp_path, ghost):
    net, f = chain()
    path = write_mercury(net, f, tmp_path)
    if ghost:  # the contact through the boundary names the periodic ghost (index 2) of particle 1
        lines = path.read_text().splitlines()
        lines[5] = lines[5].replace(" 0 1 ", " 0 2 ", 1)
        path.write_text("\n".join(lines) + "\n")
        with pytest.raises(NetworkError, match="periodic"):
            read_mercury(path)
    got = read_mercury(path, periodic=True)
    assert got.n_contacts == 2 and np.allclose(got.recorded_force, f) and np.allclose(got.branch, net.branch)
    assert check_forces(got).max_violation < EXACT


def test_mercury_frictional_lattice(tmp_path):
    net = _lattice("square")
    f = lp_forces(net, 0.5)
    got = read_mercury(write_mercury(net, f, tmp_path), tmp_path / "run.data", periodic=True)
    assert np.array_equal(got.i, net.i) and np.array_equal(got.j, net.j)
    assert np.allclose(got.recorded_force, f, atol=1e-12)
    assert check_forces(got, mu=0.5).max_violation < EXACT


def test_liggghts_frictional_lattice(tmp_path):
    net = _lattice("fcc")
    f = lp_forces(net, 0.3)
    gp, cp = write_liggghts(net, f, tmp_path)
    got = read_liggghts(gp, cp)
    assert got.dim == 3 and np.allclose(got.branch, net.branch, atol=1e-12)
    assert np.allclose(got.recorded_force, f, atol=1e-12)
    assert check_forces(got, mu=0.3).max_violation < EXACT


# ============================================================================ errors name file, column, row
def test_reader_errors(tmp_path):
    net, f = chain()
    gp, cp = write_lammps(net, f, tmp_path, named=True)
    good_c = cp.read_text()
    cp.write_text(good_c.replace("\n2 1 2 ", "\n2 1 7 "))
    with pytest.raises(NetworkError, match=r"atom id 7 .*data row 1") as err:
        read_lammps(gp, cp)
    assert err.value.field == "patom2" and err.value.row == 1 and err.value.source == str(cp)
    cp.write_text(good_c.replace("\n2 1 2 0.95", "\n2 1 2 nan"))
    with pytest.raises(NetworkError, match="finite") as err:
        read_lammps(gp, cp)
    assert err.value.field == "dist" and err.value.row == 1
    cp.write_text(good_c.replace("\n2 1 2 0.95", "\n2 1 2 x0.95"))
    with pytest.raises(NetworkError, match="expected a number") as err:
        read_lammps(gp, cp)
    assert err.value.field == "dist" and err.value.row == 1
    cp.write_text(good_c.replace(" fy ", " fq "))
    with pytest.raises(NetworkError, match="give all of fx fy fz") as err:
        read_lammps(gp, cp)
    assert err.value.field == "fy"
    cp.write_text(good_c.replace("TIMESTEP\n100", "TIMESTEP\n7"))
    with pytest.raises(NetworkError, match="time step 7"):
        read_lammps(gp, cp)
    cp.write_text(good_c)
    with pytest.raises(NetworkError, match="ENTRIES"):
        read_lammps(gp, gp)
    g_text = gp.read_text()
    gp.write_text(g_text.replace("1.45", "1.25"))
    with pytest.raises(NetworkError, match="branch vector .* disagrees") as err:
        read_lammps(gp, cp)
    assert err.value.row == 0
    gp.write_text(g_text.replace("pp pp pp", "pp ff pp"))
    with pytest.raises(NetworkError, match="mixed periodic"):
        read_lammps(gp, cp)
    with pytest.raises(NetworkError, match="file not found"):
        read_lammps(tmp_path / "missing.dump", cp)


def test_mercury_errors(tmp_path):
    net, f = chain()
    path = write_mercury(net, f, tmp_path)
    good = path.read_text()
    path.write_text(good.replace("\n0.5 0 1 ", "\n0.5 0 -1 ", 1))
    with pytest.raises(NetworkError, match="wall") as err:
        read_mercury(path, periodic=True)
    assert err.value.field == "j" and err.value.row == 0
    lines = good.splitlines()
    lines[4] = lines[4].replace(" 2.0 0.0 ", " 3.0 0.0 ")  # second side of contact 0 disagrees
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(NetworkError, match="not the opposite") as err:
        read_mercury(path, periodic=True)
    assert err.value.field == "fn" and err.value.row == 1
    (tmp_path / "run.data").unlink()
    with pytest.raises(NetworkError, match="file not found"):
        read_mercury(path)


# ============================================================================ command line
def test_import_and_check_cli(tmp_path, capsys):
    net = _lattice("triangular")
    f = lp_forces(net, 0.5)
    gp, cp = write_lammps(net, f, tmp_path)
    out = tmp_path / "net.json"
    assert main(["import", "lammps", "--grains", str(gp), "--contacts", str(cp), "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert "force" in doc["contacts"] and len(doc["contacts"]["arm_i"]) == net.n_contacts
    capsys.readouterr()
    assert main(["check", str(out), "--mu", "0.5", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["max_violation"] < EXACT and report["ensemble_distance"] < 1e-7  # HiGHS feasibility tolerance
    for kind in ("force_balance", "torque_balance", "coulomb", "nonnegativity", "stress", "rattlers"):
        assert kind in report["residuals"]
    # a smaller mu than the forces need: Coulomb is violated, and said where
    assert main(["check", str(out), "--mu", "0.1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["residuals"]["coulomb"] > 0.01 and report["worst"]["coulomb"].startswith("contact ")
    assert main(["bounds", str(out), "--mu", "0.5", "--stress", "measured", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["status"] == "certified"
    mpath = write_mercury(_lattice("square"), lp_forces(_lattice("square"), 0.5), tmp_path)
    assert main(["import", "mercury", str(mpath), "--periodic", "--out", str(tmp_path / "m.json")]) == 0
    assert load_network(tmp_path / "m.json").recorded_force is not None
    assert main(["import", "lammps", "--grains", str(gp), "--contacts", str(cp), "--contact-columns", "bogus",
                 "--out", str(out)]) == 2
    assert "NAME=COLUMN" in capsys.readouterr().err


# ============================================================================ real LAMMPS packings
def _inside_bounds(net: Network, mu: float, balanced: bool = False) -> tuple[float, float]:
    """(worst signed excess of a recorded component over its [min, max] / <fn>, seconds of the bounds).

    The model imposes the measured stress of the recorded forces, or (``balanced``) that of the
    nearest exactly balanced network, which frictionless (isostatic) packings need.
    """
    from fneopt.check import balanced_stress
    from fneopt.sweep import bounds

    model_mu = mu if mu > 0 else None
    stress = balanced_stress(net, mu=model_mu) if balanced else measured_stress(net)
    model = build_model(net, mu=model_mu, stress=stress)
    res = bounds(model, workers=1)
    assert res.status == "certified" and res.table["status"].isin(["certified", "rattler"]).all()
    fn, ft = recorded_components(net)
    mean = float(fn[np.isin(net.contact_id, model.network.contact_id)].mean())
    worst = -np.inf
    for k, comp in enumerate(model.component_names):
        tab = res.for_component(comp)
        live = tab[tab["status"] == "certified"]
        vals = (fn if comp == "n" else ft[:, k - 1])[live.index.to_numpy()]
        worst = max(worst, float(np.max(live["min"].to_numpy() - vals)) / mean,
                    float(np.max(vals - live["max"].to_numpy())) / mean)
    assert len(res.for_component("n")) == net.n_contacts  # every contact has bounds (rattlers: [0, 0])
    return worst, res.seconds


@needs_lammps
@pytest.mark.parametrize("dim, n, phi0", [(2, 48, 0.80), (3, 32, 0.58)])
def test_lammps_packing_is_a_member_of_its_ensemble(dim, n, phi0):
    """Small frictional packings (about a second of LAMMPS each): every component of every contact bounded."""
    from fneopt.scenes.lammps_packing import lammps_packing

    mu = 0.5
    net = lammps_packing(n, dim, mu=mu, pressure=0.1, seed=1, phi0=phi0, erate=1e-3)
    assert net.n_grains == n and net.recorded_force is not None and net.metadata["scene"] == "lammps"
    res = check_forces(net, mu=mu)
    assert res.max_violation < DEM_VIOLATION, res.residuals
    assert res.ensemble_distance is not None and res.ensemble_distance < ENSEMBLE_DISTANCE
    worst, _ = _inside_bounds(net, mu)
    assert worst <= BOUNDS_SLACK  # inside outright; in general: <= res.ensemble_distance + BOUNDS_SLACK


@needs_lammps
def test_lammps_packing_errors(tmp_path):
    from fneopt.errors import ModelError
    from fneopt.scenes.lammps_packing import LammpsError, lammps_packing

    with pytest.raises(ModelError, match="seed"):
        lammps_packing(48, 2, seed=-1)
    with pytest.raises(ModelError, match="start_pressure"):
        lammps_packing(48, 2, seed=1, pressure=0.1, start_pressure=0.1)
    with pytest.raises(LammpsError, match="did not finish"):
        lammps_packing(2000, 2, seed=1, timeout=0.5, workdir=tmp_path)
    # the real binary (a child of the lmp script) is gone too: no process left working in tmp_path
    left = []
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            if os.readlink(proc / "cwd") == str(tmp_path):
                left.append(proc.name)
        except OSError:
            pass
    assert left == []


@pytest.mark.slow
@needs_lammps
@pytest.mark.parametrize("dim, n, mu", [(2, 200, 0.0), (2, 200, 0.1), (2, 200, 1.0), (3, 80, 0.5), (3, 80, 0.0)])
def test_larger_lammps_packings_inside_bounds(dim, n, mu):
    from fneopt.check import balanced_stress
    from fneopt.scenes.lammps_packing import lammps_packing

    net = lammps_packing(n, dim, mu=mu, pressure=0.1, seed=2)
    model_mu = mu if mu > 0 else None
    # frictionless packings are isostatic: their stress is fixed by the geometry, and only the
    # exactly balanced network's stress fits the polytope (a point, or nearly)
    res = check_forces(net, mu=model_mu, stress=balanced_stress(net, mu=model_mu) if mu == 0 else None)
    assert res.max_violation < DEM_VIOLATION
    assert res.ensemble_distance is not None and res.ensemble_distance < ENSEMBLE_DISTANCE
    worst, _ = _inside_bounds(net, mu, balanced=mu == 0)
    assert worst <= res.ensemble_distance + BOUNDS_SLACK


@needs_lammps
def test_isostatic_frictionless_packing_needs_the_balanced_stress(tmp_path, capsys):
    """A frictionless DEM packing is isostatic: its stress is fixed by the geometry, so the measured
    stress (rounded by the rest criterion) fits no balanced network, while the stress of the nearest
    exactly balanced one gives a single point, within the correction of the DEM's forces."""
    from fneopt.check import balanced_forces, balanced_stress
    from fneopt.errors import InfeasibleError
    from fneopt.scenes.lammps_packing import lammps_packing
    from fneopt.sweep import bounds

    net = lammps_packing(48, 2, mu=0.0, pressure=0.1, seed=1, phi0=0.80, erate=1e-3)
    model = build_model(net, stress=measured_stress(net))
    assert model.A_eq.shape[0] > model.n_vars  # more balance + stress rows than forces
    with pytest.raises(InfeasibleError):
        bounds(model)
    assert check_forces(net).ensemble.startswith("empty")
    forces, correction = balanced_forces(net)
    assert correction < 1e-3
    res = bounds(build_model(net, stress=balanced_stress(net)))
    assert res.eta_mean < 1e-6
    check = check_forces(net, stress=balanced_stress(net))
    assert check.ensemble_distance < ENSEMBLE_DISTANCE
    worst, _ = _inside_bounds(net, 0.0, balanced=True)
    assert worst <= check.ensemble_distance + BOUNDS_SLACK
    from fneopt.io import save_network

    save_network(net, tmp_path / "iso.json")
    capsys.readouterr()
    assert main(["check", str(tmp_path / "iso.json"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ensemble"].startswith("empty")
    assert main(["check", str(tmp_path / "iso.json"), "--stress", "balanced", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["ensemble_distance"] < ENSEMBLE_DISTANCE


@needs_lammps
def test_eta_vs_mu_quick_study(tmp_path):
    """The study regenerates its CSVs, figures and claims with one command (2D and 3D, and the pressure
    series at mu = 0 and 10), every eta_3 is backed by certified bounds, every claim holds or does
    not, and a rerun resumes: no task or packing is redone."""
    import pandas as pd

    script = Path(__file__).resolve().parents[1] / "studies" / "eta_vs_mu.py"
    cmd = [sys.executable, str(script), "--quick", "--out", str(tmp_path)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    summary = pd.read_csv(tmp_path / "eta_vs_mu.csv")
    runs = pd.read_csv(tmp_path / "eta_vs_mu_runs.csv")
    assert sorted(zip(summary["dim"], summary["mu"])) == [(d, m) for d in (2, 3) for m in (0.0, 0.1, 1.0)]
    assert (summary["packings"] == 1).all() and runs["error"].isna().all()
    assert (runs["max_violation"] < DEM_VIOLATION).all() and (runs["ensemble_distance"] < ENSEMBLE_DISTANCE).all()
    assert (runs["outside"] <= runs["ensemble_distance"] + BOUNDS_SLACK).all()
    assert (runs["eta3_status"] == "certified").all() and (runs["eta3_worst_width"] <= 1e-6).all()
    assert (runs["eta3_all_ci"] >= 0).all() and (runs["eta3_sampled_contacts"] <= runs["load_bearing_contacts"]).all()
    grid = runs[runs["pressure"] == 0.1]
    for dim in (2, 3):
        rows = grid[grid["dim"] == dim].set_index("mu")
        assert rows.loc[0.0, "eta3_all"] < 1e-6 < rows.loc[0.1, "eta3_all"]
        assert rows.loc[0.1, "z"] < rows.loc[0.0, "z"] and rows.loc[0.0, "z_iso"] == 2 * dim
    # where the ensemble is one network, every measure is 0; elsewhere the chains met the targets
    single = runs["n_w"] == 0
    assert (runs.loc[single, ["eta_1", "eta_2"]] == 0).all().all()
    assert (runs.loc[~single, "sampler_min_ess"] >= 200).all() and (runs.loc[~single, "sampler_max_rhat"] < 1.01).all()
    assert runs["sampler_ok"].all()
    claims = (tmp_path / "claims.txt").read_text()
    assert claims.count("## ") == 3 and "eta3_all (" in claims and "rigid-grain limit" in claims
    verdicts = [line.split(":")[0] for line in claims.splitlines() if line and not line.startswith(("#", "note"))]
    assert verdicts and set(verdicts) <= {"HOLDS", "DOES NOT HOLD"}
    # the series: mu = 0 and 10 at both quick pressures (the decompressed one from 0.1), one seed
    series = pd.read_csv(tmp_path / "eta_vs_pressure.csv")
    assert sorted(zip(series["mu"], series["pressure"])) == [(0.0, 0.01), (0.0, 0.1), (10.0, 0.01), (10.0, 0.1)]
    low = json.loads((tmp_path / "packings" / "d2-n48-p0.01-mu10-s1.json").read_text())["metadata"]
    assert low["start_pressure"] == 0.1 and 0.05 * 0.01 <= low["pressure"] <= 5 * 0.01
    for figure in ("eta_vs_mu.png", "eta_vs_z.png"):
        assert (tmp_path / figure).stat().st_size > 1000
    stamps = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "tasks").glob("*.json")}
    packings = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "packings").glob("*.json")}
    assert len(stamps) == 9 and len(packings) == 9
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-2000:]
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "tasks").glob("*.json")} == stamps
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "packings").glob("*.json")} == packings
    history = json.loads((tmp_path / "run.json").read_text())["runs"]
    assert len(history) == 2 and history[1]["wall_seconds"] < history[0]["wall_seconds"]
    # other chain targets with --chains-only: the packings and every eta_3 are kept, only the chains rerun
    chains = subprocess.run(cmd + ["--chains-only", "--ess", "300"], capture_output=True, text=True, timeout=300)
    assert chains.returncode == 0, chains.stderr[-2000:]
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "packings").glob("*.json")} == packings
    rerun = pd.read_csv(tmp_path / "eta_vs_mu_runs.csv")
    assert len(rerun) == len(runs) and rerun["bounds_from"].notna().all()
    assert set(rerun["bounds_from"]) == {name[:-len(".json")] for name in stamps}
    before = runs.set_index(["dim", "mu", "pressure"]).sort_index()
    after = rerun.set_index(["dim", "mu", "pressure"]).sort_index()
    np.testing.assert_array_equal(before["eta3_all"].to_numpy(), after["eta3_all"].to_numpy())
    assert (after.loc[after["n_w"] > 0, "sampler_min_ess"] >= 300).all() and after["sampler_ok"].all()
