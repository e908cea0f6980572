"""Box packings with imposed wall loads: the model rows, their validation, bounds and the CLI's --wall-load."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from photoelastic_files import box_packing, write_multiframe

from fneopt.cli import EXIT_INPUT, main
from fneopt.errors import InfeasibleError, ModelError
from fneopt.io import save_network
from fneopt.io.photoelastic import read_photoelastic
from fneopt.model import build_model
from fneopt.network import Network
from fneopt.sweep import bounds
from fneopt.walls import WallLoad, check_wall_loads, measured_wall_loads, wall_groups

NX, NY = 4, 3
#: chain forces of the synthetic truth: horizontal rows (bottom to top) and vertical columns (left to right)
ROW_FORCE = np.array([1.0, 2.5, 1.5])
COLUMN_FORCE = np.array([0.5, 1.0, 2.0, 1.25])


def _chains():
    """The grid box packing with a different chain force in every row and column (balanced, frictionless)."""
    pos, rad, pairs, forces = box_packing(NX, NY)
    out = forces.copy()
    for k, (a, _) in enumerate(pairs):
        col, row = int(pos[a][0] // 2), int(pos[a][1] // 2)
        horizontal = abs(forces[k][0]) > 0
        out[k] = forces[k] / np.abs(forces[k]).max() * (ROW_FORCE[row] if horizontal else COLUMN_FORCE[col])
    return pos, rad, pairs, out


@pytest.fixture
def box(tmp_path):
    """The imported photoelastic box packing of :func:`_chains` (walls kept as fixed grains)."""
    pos, rad, pairs, forces = _chains()
    particles, contacts = write_multiframe(tmp_path / "files", pos, rad, pairs, forces, frames=(1,))
    return read_photoelastic(particles, contacts)


def _fn(net: Network) -> np.ndarray:
    return np.einsum("md,md->m", net.recorded_force, net.normal)


def _jittered_box(seed: int = 4, nx: int = 5, ny: int = 4) -> Network:
    """A disordered box packing: jittered grid disks with diagonal contacts, one fixed wall grain per wall contact."""
    rng = np.random.default_rng(seed)
    pos = [[2.0 * a + 1 + 0.25 * rng.standard_normal(), 2.0 * b + 1 + 0.25 * rng.standard_normal()]
           for b in range(ny) for a in range(nx)]
    i, j = [], []
    for b in range(ny):
        for a in range(nx):
            k = b * nx + a
            for da, db in ((1, 0), (0, 1), (1, 1)):
                if a + da < nx and b + db < ny:
                    i.append(k)
                    j.append((b + db) * nx + a + da)
    walls = []
    for b in range(ny):
        for a in range(nx):
            k = b * nx + a
            x, y = pos[k]
            for at, w in ((a == 0, [-0.1, y]), (a == nx - 1, [2.0 * nx + 0.1, y]), (b == 0, [x, -0.1]),
                          (b == ny - 1, [x, 2.0 * ny + 0.1])):
                if at:
                    i.append(k)
                    j.append(nx * ny + len(walls))
                    walls.append(w)
    n_free = nx * ny
    return Network.from_arrays(np.array(pos + walls), np.concatenate([np.ones(n_free), np.full(len(walls), 0.1)]), i, j,
                               fixed=np.arange(n_free + len(walls)) >= n_free)


# ------------------------------------------------------------------------------------ photoelastic metadata
def test_photoelastic_import_records_the_side_of_every_wall_grain(box, tmp_path):
    meta = box.metadata["photoelastic"]
    sides = meta["wall_side"]
    assert len(sides) == box.n_grains - meta["disks"] == 14
    outward = {"left": [-1, 0], "right": [1, 0], "bottom": [0, -1], "top": [0, 1]}
    for c in np.flatnonzero(box.fixed[box.j]):
        np.testing.assert_allclose(box.normal[c], outward[sides[box.j[c] - meta["disks"]]], atol=1e-12)
    assert sorted(sides.count(s) for s in outward) == [3, 3, 4, 4]
    pos, rad, pairs, forces = _chains()
    particles, contacts = write_multiframe(tmp_path / "drop", pos, rad, pairs, forces, frames=(1,))
    assert read_photoelastic(particles, contacts, walls="drop").metadata["photoelastic"]["wall_side"] == []


# ------------------------------------------------------------------------------------ measured wall loads
def test_measured_wall_loads_per_side_and_per_contact(box):
    per_side = measured_wall_loads(box)
    assert list(per_side) == ["left", "bottom", "right", "top"]  # by the first wall grain of each side
    totals = {name: w.total for name, w in per_side.items()}
    assert totals == pytest.approx({"left": ROW_FORCE.sum(), "right": ROW_FORCE.sum(), "bottom": COLUMN_FORCE.sum(),
                                    "top": COLUMN_FORCE.sum()}, rel=1e-12)
    assert sum(len(w.grains) for w in per_side.values()) == 14
    per_contact = measured_wall_loads(box, per="contact")
    assert len(per_contact) == 14
    fn = _fn(box)
    for name, w in per_contact.items():
        (c,) = w.contacts
        assert name == f"{name.split()[0]} contact {c}" and name.split()[0] in per_side
        assert w.grains == (int(box.j[c]),) and w.total == pytest.approx(fn[c], rel=1e-12)
    with pytest.raises(ModelError, match="per must be one of side, contact"):
        measured_wall_loads(box, per="wall")


def test_without_side_metadata_fixed_grains_group_by_connected_bodies():
    # a floor of three fixed grains touching each other, two single fixed grains at the sides, one
    # fixed grain touching nothing; two free disks on the floor between the side grains
    pos = [[1.0, 1.0], [3.0, 1.0], [0.0, 0.0], [2.0, -0.5], [4.0, 0.0], [-1.0, 1.0], [5.0, 1.0], [9.0, 9.0]]
    rad = [1.0, 1.0, 0.6, 0.6, 0.6, 0.1, 0.1, 0.5]
    i = [0, 0, 1, 1, 2, 3, 0, 1]
    j = [1, 2, 3, 4, 3, 4, 5, 6]
    fixed = [False, False, True, True, True, True, True, True]
    net = Network.from_arrays(pos, rad, i, j, fixed=fixed, recorded_force=np.ones((8, 2)))
    assert wall_groups(net) == {"body 0": (2, 3, 4), "body 1": (5,), "body 2": (6,)}
    loads = measured_wall_loads(net)
    fn = _fn(net)
    assert loads["body 0"].contacts == (1, 2, 3) and loads["body 0"].total == pytest.approx(fn[[1, 2, 3]].sum())
    assert set(measured_wall_loads(net, per="contact")) == {"body 0 contact 1", "body 0 contact 2", "body 0 contact 3",
                                                            "body 1 contact 6", "body 2 contact 7"}


# ------------------------------------------------------------------------------------ the model rows
def test_wall_load_rows_sum_the_normal_forces_of_each_wall(box):
    loads = measured_wall_loads(box)
    model = build_model(box, wall_loads=loads)
    total = 2 * (ROW_FORCE.sum() + COLUMN_FORCE.sum())
    assert model.force_scale == pytest.approx(total / 14)  # the mean wall load per wall contact
    assert model.imposed["wall_loads"] == pytest.approx({name: w.total for name, w in loads.items()})
    assert model.summary()["wall_loads"] == model.imposed["wall_loads"]
    for name, w in loads.items():
        row = model.eq_labels.index(f"wall load {name}")
        coeffs = model.A_eq[row].toarray().ravel()
        expected = np.isin(model.network.contact_id, w.contacts).astype(float)
        np.testing.assert_array_equal(coeffs, expected)
        assert model.b_eq[row] == pytest.approx(w.total / model.force_scale)
    x = model.scaled(_fn(model.network))
    np.testing.assert_allclose(model.A_eq @ x, model.b_eq, atol=1e-12)
    assert model.verify(x).max < 1e-12
    # scaling every force balances every grain but not the walls: verify sees it
    res = model.verify(1.1 * x)
    assert res.force_balance == pytest.approx(0.1 * max(w.total for w in loads.values()) / model.force_scale)


def test_a_walled_packing_without_wall_loads_has_nothing_imposed(box):
    with pytest.raises(ModelError, match="nothing is imposed.*wall loads"):
        build_model(box)


@pytest.mark.parametrize("loads, message", [
    ({"left": ([3], 1.0)}, "wall load 'left': grain 3 is not fixed"),
    ({"left": ([99], 1.0)}, "wall load 'left': grain 99 is not in the network"),
    ({"left": ([12], -1.0)}, "wall load 'left': the total normal force must be finite and >= 0"),
    ({"left": ([12], float("nan"))}, "wall load 'left': the total normal force must be finite"),
    ({"left": ([12], "much")}, "wall load 'left': the total normal force must be a number"),
    ({"left": ([], 1.0)}, "wall load 'left': grains must be a non-empty list"),
    ({"left": ([12.5], 1.0)}, "wall load 'left': grains must be integer ids"),
    ({"left": 3.0}, "wall load 'left': expected a WallLoad"),
    ({"left": ([12], 1.0, [0])}, "wall load 'left': contact 0 does not join grains \\[12\\] to a free grain"),
    ({"left": ([12], 1.0), "again": ([12], 1.0)}, "wall load 'again': contact .* is already in wall 'left'"),
    ({"left": ([12], 0.0), "right": ([13], 0.0)}, "the wall loads \\(left, right\\) are all zero"),
    ({}, "wall_loads is empty"),
])
def test_wall_load_validation_names_the_wall_and_grain(box, loads, message):
    with pytest.raises(ModelError, match=message):
        build_model(box, wall_loads=loads)


def test_a_wall_grain_without_contacts_is_refused():
    net = Network.from_arrays([[0.0, 0.0], [2.0, 0.0], [9.0, 9.0]], [1.0, 1.0, 0.1], [0], [1],
                              fixed=[True, False, True])
    with pytest.raises(ModelError, match=r"wall load 'lid': grains \[2\] have no contacts with free grains"):
        check_wall_loads(net, {"lid": WallLoad((2,), 1.0)})


def test_a_wall_load_on_pruned_contacts_only_is_infeasible():
    # a free disk held by one wall contact is a rattler: its wall cannot carry a load
    net = Network.from_arrays([[0.0, 0.0], [2.0, 0.0]], [1.0, 1.0], [0], [1], fixed=[True, False])
    # the one message of an empty set, the load in the input's units (it said "must be 1 (scaled)")
    with pytest.raises(InfeasibleError, match=r"no force network balances wall loads \{'floor': 1.0\}, frictionless; "
                       r"most implicated constraints: wall load floor \(1 in the input's force units, but no "
                       r"load-bearing contact reaches it\)"):
        build_model(net, wall_loads={"floor": ([0], 1.0)})


# ------------------------------------------------------------------------------------ bounds
def _assert_contains(result, fn: np.ndarray, ft: np.ndarray | None, tol: float) -> None:
    table = result.table
    assert (table["min"] <= table["max"] + tol).all(), (table["min"] - table["max"]).max()
    n = table.xs("n", level="component")
    assert (n["min"].to_numpy() <= fn + tol).all() and (n["max"].to_numpy() >= fn - tol).all()
    if ft is not None:
        t = table.xs("t", level="component")
        assert (t["min"].to_numpy() <= ft + tol).all() and (t["max"].to_numpy() >= ft - tol).all()


def test_bounds_of_a_frictional_box_contain_a_balanced_truth():
    from fneopt.center import chebyshev_center

    net = _jittered_box()
    walls = np.flatnonzero(net.fixed)
    mu = 0.5
    # a balanced frictional truth: the centre of the ensemble with a total wall load of 20
    centre = chebyshev_center(build_model(net, mu=mu, wall_loads={"all": (walls, 20.0)}))
    fn, ft = centre.fn, centre.ft.reshape(-1)
    assert np.abs(ft).max() > 0.05 * fn.mean()  # a truth with tangential forces
    f = fn[:, None] * net.normal + ft[:, None] * net.tangent_basis()[:, 0, :]
    truth = Network.from_arrays(net.position, net.radius, net.i, net.j, fixed=net.fixed, recorded_force=f)
    loads = measured_wall_loads(truth)
    assert set(loads) == {f"body {k}" for k in range(len(walls))}  # each wall grain alone: no side metadata
    model = build_model(truth, mu=mu, wall_loads=loads)
    assert model.n_contacts == net.n_contacts and model.verify(model.scaled(fn, ft[:, None])).max < 1e-9
    result = bounds(model, workers=1)
    assert result.status in ("certified", "exact") and result.residuals.max < 1e-8
    assert np.isfinite(result.table["max"]).all()
    _assert_contains(result, fn, ft, 1e-7 * result.mean_force)
    assert (result.table["max"] - result.table["min"]).max() > 0.1 * result.mean_force  # not a single point


def test_bounds_per_side_contain_the_file_forces_and_per_contact_pin_them(box):
    fn = _fn(box)
    result = bounds(build_model(box, wall_loads=measured_wall_loads(box)), workers=1)
    assert result.status in ("certified", "exact")
    _assert_contains(result, fn, None, 1e-9)
    n = result.table.xs("n", level="component")
    # a row's chain can carry anything from 0 to the side's total (the other rows carry the rest)
    horizontal = np.abs(box.normal[:, 0]) > 0.5
    np.testing.assert_allclose(n["max"].to_numpy()[horizontal], ROW_FORCE.sum(), rtol=1e-9)
    np.testing.assert_allclose(n["max"].to_numpy()[~horizontal], COLUMN_FORCE.sum(), rtol=1e-9)
    # each wall contact fixed: every chain is fixed, the polytope is the file's network
    pinned = bounds(build_model(box, wall_loads=measured_wall_loads(box, per="contact")), workers=1)
    assert pinned.status in ("certified", "exact")
    n = pinned.table.xs("n", level="component")
    np.testing.assert_allclose(n["min"].to_numpy(), fn, atol=1e-9)
    np.testing.assert_allclose(n["max"].to_numpy(), fn, atol=1e-9)


def test_loads_on_two_walls_only_leave_the_other_chains_unbounded(box):
    loads = measured_wall_loads(box)
    result = bounds(build_model(box, wall_loads={k: loads[k] for k in ("left", "right")}), workers=1)
    assert result.status == "unbounded"
    n = result.table.xs("n", level="component")
    vertical = np.abs(box.normal[:, 1]) > 0.5
    assert np.isinf(n["max"].to_numpy()[vertical]).all() and np.isfinite(n["max"].to_numpy()[~vertical]).all()


# ------------------------------------------------------------------------------------ the command line
@pytest.fixture
def box_file(box, tmp_path):
    path = tmp_path / "box.json"
    save_network(box, path)
    return path


@pytest.mark.parametrize("command, statuses", [
    (["info"], ("ok",)),
    (["bounds"], ("certified", "exact")),
    (["bounds", "--mu", "0.4"], ("certified", "exact")),
    (["center"], ("optimal",)),
    (["sample", "--n", "400", "--seed", "1", "--out", "{tmp}/s.npz"], ("ok", "not_mixed")),
])
def test_commands_run_on_a_walled_packing(box_file, tmp_path, capsys, command, statuses):
    capsys.readouterr()
    argv = [command[0], str(box_file), *[a.format(tmp=tmp_path) for a in command[1:]], "--wall-load", "measured", "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] in statuses
    if command[0] == "info":
        assert out["model"]["wall_loads"] == pytest.approx({"left": ROW_FORCE.sum(), "bottom": COLUMN_FORCE.sum(),
                                                            "right": ROW_FORCE.sum(), "top": COLUMN_FORCE.sum()})


def test_bounds_csv_of_wall_contacts_holds_the_recorded_forces(box, box_file, tmp_path, capsys):
    out = tmp_path / "bounds.csv"
    assert main(["bounds", str(box_file), "--wall-load", "contacts", "--out", str(out)]) == 0
    table = pd.read_csv(out)
    np.testing.assert_allclose(table["min"], _fn(box), atol=1e-9)
    np.testing.assert_allclose(table["max"], _fn(box), atol=1e-9)
    assert "certified" in capsys.readouterr().out


def _refusal(capsys, argv) -> str:
    capsys.readouterr()
    assert main(argv) == EXIT_INPUT
    err = capsys.readouterr().err
    assert err.startswith("fneopt: error:") and len(err.strip().splitlines()) == 1
    return err


def test_wall_load_refusals_are_one_line_exit_2(box, box_file, tmp_path, capsys):
    tri = tmp_path / "tri.json"
    assert main(["scene", "triangular", "--L", "4", "--out", str(tri)]) == 0
    assert "this network is periodic" in _refusal(capsys, ["bounds", str(tri), "--wall-load", "measured"])
    bare = tmp_path / "bare.json"
    save_network(Network.from_arrays(box.position, box.radius, box.i, box.j, fixed=box.fixed), bare)
    assert "needs recorded contact forces" in _refusal(capsys, ["info", str(bare), "--wall-load", "contacts"])
    loose = tmp_path / "loose.json"
    save_network(Network.from_arrays(box.position, box.radius, box.i, box.j, recorded_force=box.recorded_force), loose)
    assert "needs fixed grains (walls) in contact" in _refusal(capsys, ["center", str(loose), "--wall-load", "measured"])
    assert "give --wall-load measured" in _refusal(capsys, ["bounds", str(box_file)])
    assert "--wall-load measured" in _refusal(capsys, ["bounds", str(box_file), "--stress", "measured"])


@pytest.mark.parametrize("argv", [["check", "{net}", "--wall-load", "sides"],
                                  ["bounds", "{net}", "--wall-load", "sides"]])
def test_wall_load_is_parsed_strictly(box_file, capsys, argv):
    with pytest.raises(SystemExit) as exc:
        main([a.format(net=box_file) for a in argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("fneopt: error:") and len(err.strip().splitlines()) == 1


def test_wall_virial_row_bounds_every_contact_of_a_loaded_box():
    """With every wall loaded, the force rows weighted by position plus the wall rows give a row whose
    terms are all >= a~_c fn_c with a~_c > 0: a finite box U_c = W / a~_c, which must hold the exact maxima."""
    from fneopt.center import chebyshev_center
    from fneopt.solve.duality import variable_box

    net = _jittered_box()
    walls = np.flatnonzero(net.fixed)
    mu = 0.5
    centre = chebyshev_center(build_model(net, mu=mu, wall_loads={"all": (walls, 20.0)}))
    f = centre.fn[:, None] * net.normal + centre.ft.reshape(-1)[:, None] * net.tangent_basis()[:, 0, :]
    truth = Network.from_arrays(net.position, net.radius, net.i, net.j, fixed=net.fixed, recorded_force=f)
    model = build_model(truth, mu=mu, wall_loads=measured_wall_loads(truth))
    box = variable_box(model)
    assert box.source == "wall virial row" and box.finite and (box.effective > 0).all()
    exact = bounds(model, exact=True, workers=1)
    n_max = exact.table.xs("n", level="component")["max"].to_numpy() / model.force_scale
    assert (box.fn_max >= n_max * (1 - 1e-9)).all()
    # the terms of the combined row at the truth add up to its right-hand side (it is a combination of equalities)
    x = model.scaled(centre.fn, centre.ft.reshape(-1)[:, None])
    assert box.trace_row @ x == pytest.approx(box.trace_rhs, rel=1e-9)


def test_a_box_with_an_unloaded_wall_gets_no_virial_box(box):
    from fneopt.solve.duality import variable_box

    loads = measured_wall_loads(box)
    model = build_model(box, wall_loads={k: loads[k] for k in ("left", "right")})
    assert not variable_box(model).finite and "a support without an imposed load" in variable_box(model).source
