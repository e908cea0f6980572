"""Real frames to their ensemble: balanced wall loads, gravity on every command, the soft ensemble.

References are exact: a frictionless grid box carries each row's chain from the left wall to the
right one, so the loads a balanced network carries have left = right and bottom = top, and the
nearest ones (equal spreads) are the averages; a vertical box under gravity carries bottom - top =
its weight; the soft ensemble at S = 0 is the exact ensemble (HiGHS vertices); its certified
bounds contain the HiGHS vertex answers.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from photoelastic_files import box_packing, write_multiframe

from fneopt.cli import main
from fneopt.errors import InfeasibleError
from fneopt.frames import balanced_wall_loads, smallest_imbalance
from fneopt.io import save_network
from fneopt.io.photoelastic import read_photoelastic
from fneopt.model import build_model
from fneopt.solve.duality import variable_box
from fneopt.sweep import bounds
from fneopt.walls import measured_wall_loads

NX, NY = 4, 3
#: agreement of two bounds computations of the same polytope, in units of <f>
SAME_BOUNDS = 1e-9
#: the certified error asked of bounds in these tests, in units of <f>
CERTIFIED = 1e-6


def _grid(tmp_path, *, top: float = 1.0, weight: float = 0.0, row=(1.0, 2.5, 1.5), mu=None, drop=()):
    """The NX x NY grid box: row chains ``row`` (left to right), columns carrying ``top`` plus the weight above.

    ``drop``: wall ids (-1 left, -2 right, -3 bottom, -4 top) whose contacts are left out."""
    pos, rad, pairs, _ = box_packing(NX, NY)
    pairs = [p for p in pairs if p[1] not in drop]
    forces = []
    for a, b in pairs:
        r = int(pos[a][1] // 2)
        if b >= 0 and b == a + 1:
            forces.append([row[r], 0.0])
        elif b >= 0:  # a below b: a pushes b up with what the column above a carries
            forces.append([0.0, top + weight * (NY - 1 - r)])
        else:
            n = {-1: (-1.0, 0.0), -2: (1.0, 0.0), -3: (0.0, -1.0), -4: (0.0, 1.0)}[b]
            size = row[r] if n[0] else (top + weight * NY if b == -3 else top)
            forces.append([size * n[0], size * n[1]])
    return read_photoelastic(*write_multiframe(tmp_path, pos, rad, pairs, np.array(forces), frames=(1,)), mu=mu)


def _scaled_wall(net, side: str, factor: float):
    """``net`` with the recorded forces of one wall's contacts scaled by ``factor``."""
    contacts = set(measured_wall_loads(net)[side].contacts)
    f = net.recorded_force.copy()
    rows = [k for k, c in enumerate(net.contact_id) if int(c) in contacts]
    f[rows] *= factor
    return dataclasses.replace(net, recorded_force=f)


def _json(capsys, argv):
    code = main(argv + ["--json"])
    captured = capsys.readouterr()
    return code, (json.loads(captured.out) if code == 0 else captured.err)


# ------------------------------------------------------------------------------------ balanced wall loads
def test_balanced_loads_equal_measured_ones_that_already_balance(tmp_path):
    net = _grid(tmp_path)
    measured = measured_wall_loads(net)
    used, fit = balanced_wall_loads(net, measured)
    assert fit.exact and {k: w.total for k, w in used.items()} == {k: w.total for k, w in measured.items()}
    assert all(v == 0.0 for v in fit.imbalance.values()) and fit.residual <= 1e-9


def test_balanced_loads_of_a_frictionless_box_are_the_opposite_walls_averages(tmp_path):
    """Left scaled by 1.2: no balanced network carries it; the nearest (left and right have three contacts
    each: equal spreads) carries their average on both, the bottom and top untouched."""
    net = _scaled_wall(_grid(tmp_path), "left", 1.2)
    measured = {k: w.total for k, w in measured_wall_loads(net).items()}
    with pytest.raises(InfeasibleError):
        from fneopt.space import force_space

        force_space(build_model(net, wall_loads=measured_wall_loads(net)))
    used, fit = balanced_wall_loads(net, measured_wall_loads(net))
    mean = 0.5 * (measured["left"] + measured["right"])
    assert not fit.exact
    assert used["left"].total == pytest.approx(mean, rel=1e-7) and used["right"].total == pytest.approx(mean, rel=1e-7)
    assert used["bottom"].total == pytest.approx(measured["bottom"], rel=1e-7)
    assert used["top"].total == pytest.approx(measured["top"], rel=1e-7)
    assert fit.imbalance["left"] == pytest.approx(measured["left"] - mean, rel=1e-6)
    assert fit.imbalance_percent["left"] == pytest.approx(100 * (measured["left"] - mean) / measured["left"], rel=1e-6)
    # the loads used give a non-empty, bounded ensemble
    res = bounds(build_model(net, wall_loads=used), error=CERTIFIED)
    assert res.status in ("certified", "exact")


def test_cli_balanced_loads_reported_on_every_command(tmp_path, capsys):
    net = _scaled_wall(_grid(tmp_path / "files", mu=0.5), "left", 3.0)  # beyond what wall friction carries
    path = tmp_path / "box.json"
    save_network(net, path)
    assert main(["bounds", str(path), "--mu", "0.5", "--wall-load", "measured"]) == 3
    capsys.readouterr()
    for command in (["info"], ["center"], ["bounds"], ["check"],
                    ["sample", "--n", "40", "--seed", "1", "--out", str(tmp_path / "s.npz")]):
        code, doc = _json(capsys, command[:1] + [str(path), "--mu", "0.5", "--wall-load", "balanced"] + command[1:])
        assert code == 0, (command, doc)
        walls = doc["wall_loads"]
        assert set(walls["used"]) == {"left", "right", "bottom", "top"} and walls["exact"] is False
        assert walls["imbalance"]["left"] > 0 and walls["imbalance_percent"]["left"] > 0
    assert main(["bounds", str(path), "--mu", "0.5", "--wall-load", "balanced"]) == 0
    out = capsys.readouterr().out
    assert "nearest totals a balanced network carries" in out and "% of the measured load" in out


def test_balanced_loads_of_an_unbalanceable_network_are_refused_with_exit_3(tmp_path, capsys):
    """Without its right and top walls a frictionless box balances only zero: no load is carried."""
    net = _grid(tmp_path / "files", drop=(-2, -4))
    with pytest.raises(InfeasibleError, match="no non-zero balanced network"):
        balanced_wall_loads(net, measured_wall_loads(net))
    path = tmp_path / "open.json"
    save_network(net, path)
    for command in ("info", "center", "bounds", "check"):
        assert main([command, str(path), "--wall-load", "balanced"]) == 3, command
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "--max-imbalance" in err, command


# ------------------------------------------------------------------------------------ gravity
def test_a_vertical_box_whose_bottom_carries_its_weight_is_feasible_without_correction(tmp_path, capsys):
    g = 1 / np.pi  # disks of radius 1, density 1, thickness 1: weight 1 each
    net = _grid(tmp_path / "files", weight=1.0)
    m = measured_wall_loads(net)
    assert m["bottom"].total - m["top"].total == pytest.approx(NX * NY, rel=1e-12)
    path = tmp_path / "vertical.json"
    save_network(net, path)
    grav = ["--gravity", str(g), "--density", "1", "--thickness", "1"]
    assert main(["bounds", str(path), "--wall-load", "measured"]) == 3  # without gravity: no balanced network
    capsys.readouterr()
    code, doc = _json(capsys, ["info", str(path), "--wall-load", "balanced", *grav])
    assert code == 0 and doc["wall_loads"]["exact"] is True
    assert doc["model"]["total_load"] == pytest.approx([0.0, -NX * NY], abs=1e-12)
    for command in (["info"], ["center"], ["bounds"], ["sample", "--n", "40", "--seed", "1", "--out",
                                                        str(tmp_path / "s.npz")]):
        code, doc = _json(capsys, command[:1] + [str(path), "--wall-load", "measured", *grav] + command[1:])
        assert code == 0, (command, doc)
    code, doc = _json(capsys, ["bounds", str(path), "--wall-load", "measured", *grav])
    assert doc["status"] in ("certified", "exact")
    # the recorded network is a member: check finds it balanced with its weight
    code, doc = _json(capsys, ["check", str(path), "--wall-load", "measured", *grav])
    assert code == 0 and doc["residuals"]["force_balance"] <= 1e-12


def test_gravity_options_are_refused_where_they_cannot_reach(tmp_path, capsys):
    from fneopt.scenes import triangular

    lattice = tmp_path / "tri.json"
    save_network(triangular(4), lattice)
    for argv in (["bounds", str(lattice), "--gravity", "1", "--density", "1", "--thickness", "1"],
                 ["yield", str(lattice), "--gravity", "1"],
                 ["info", str(lattice), "--density", "1"]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


# ------------------------------------------------------------------------------------ the soft ensemble
@pytest.fixture(scope="module")
def frictional(tmp_path_factory):
    net = _grid(tmp_path_factory.mktemp("soft"), mu=0.5)
    rng = np.random.default_rng(2)
    noisy = net.recorded_force * rng.uniform(0.8, 1.2, (net.n_contacts, 1))
    inner = np.flatnonzero(~net.fixed[net.i] & ~net.fixed[net.j])[0]
    noisy[inner] *= 20.0  # one fit far off: beyond what any exactly balanced network carries there
    return dataclasses.replace(net, recorded_force=noisy)


def _table(res):
    t = res.table
    return t[t["status"] != "rattler"][["min", "max"]]


def test_soft_ensemble_at_zero_is_the_exact_ensemble(tmp_path):
    net = _grid(tmp_path, mu=0.5)
    walls = measured_wall_loads(net)
    exact = bounds(build_model(net, mu=0.5, wall_loads=walls), exact=True, backend="highs")
    soft = bounds(build_model(net, mu=0.5, wall_loads=walls, max_imbalance=0.0), exact=True, backend="highs")
    a, b = _table(exact), _table(soft)
    assert a.index.equals(b.index)
    assert np.max(np.abs(a.to_numpy() - b.to_numpy())) <= SAME_BOUNDS * exact.mean_force


@pytest.mark.parametrize("fraction", [0.1, 0.5])
def test_soft_certificates_contain_the_highs_vertex_answers(frictional, fraction):
    walls = measured_wall_loads(frictional)
    mean_fn = float(np.mean(np.abs(np.einsum("md,md->m", frictional.recorded_force, frictional.normal))))
    model = build_model(frictional, mu=0.5, wall_loads=walls, max_imbalance=fraction * mean_fn)
    box = variable_box(model)
    assert box.finite and "allowance" in box.source
    vertex = bounds(model, exact=True, backend="highs")
    for backend in (None, "clarabel"):
        cert = bounds(model, error=CERTIFIED, backend=backend)
        assert cert.status in ("certified", "exact")
        v, c = _table(vertex).to_numpy(), _table(cert).to_numpy()
        f = vertex.mean_force
        # each certified interval is within the certified error of the vertex one (outward rounding allowed)
        assert np.all(np.abs(c - v) <= CERTIFIED * f * (1 + 1e-9) + 1e-12 * f)
        normal = cert.table.xs("n", level="component")
        assert np.all(normal["min"] >= -CERTIFIED * f)  # fn >= 0 on every bound, to the certified error
    # a larger allowance, a larger ensemble: the exact one (S = 0) lies inside
    exact = _table(bounds(build_model(frictional, mu=0.5, wall_loads=walls, max_imbalance=0.0), exact=True,
                          backend="highs")).to_numpy()
    inner = _table(vertex).to_numpy()
    assert np.all(inner[:, 0] <= exact[:, 0] + SAME_BOUNDS * f) and np.all(inner[:, 1] >= exact[:, 1] - SAME_BOUNDS * f)


def test_smallest_allowance_puts_the_recorded_forces_on_their_intervals(frictional):
    walls = measured_wall_loads(frictional)
    s = smallest_imbalance(frictional, mu=0.5, wall_loads=walls)
    assert s.interval > 0 and s.interval <= s.member * (1 + 1e-9) and s.worst
    fn = np.einsum("md,md->m", frictional.recorded_force, frictional.normal)
    ft = np.einsum("md,mkd->mk", frictional.recorded_force, frictional.tangent_basis())[:, 0]
    recorded = {("n", int(c)): v for c, v in zip(frictional.contact_id, fn)}
    recorded.update({("t", int(c)): v for c, v in zip(frictional.contact_id, ft)})
    above = bounds(build_model(frictional, mu=0.5, wall_loads=walls, max_imbalance=s.interval * (1 + 1e-6)),
                   exact=True, backend="highs").table
    f = above_tol = 1e-9 * float(np.mean(np.abs(fn)))
    for (contact, comp), row in above.iterrows():
        name = f"contact {contact} {comp}"
        if name in s.outside:
            continue
        v = recorded[(comp, int(contact))]
        assert row["min"] - above_tol <= v <= row["max"] + above_tol, name
    below = bounds(build_model(frictional, mu=0.5, wall_loads=walls, max_imbalance=s.interval * (1 - 1e-3)),
                   exact=True, backend="highs").table
    contact, comp = int(s.worst.split()[1]), s.worst.split()[2]
    row = below.loc[(contact, comp)]
    v = recorded[(comp, contact)]
    assert v < row["min"] - f or v > row["max"] + f


def test_cli_soft_ensemble_and_auto(frictional, tmp_path, capsys):
    path = tmp_path / "noisy.json"
    save_network(frictional, path)
    code, doc = _json(capsys, ["bounds", str(path), "--mu", "0.5", "--wall-load", "measured", "--max-imbalance", "10%"])
    assert code == 0 and doc["status"] in ("certified", "exact") and doc["max_imbalance"] > 0
    code, doc = _json(capsys, ["check", str(path), "--mu", "0.5", "--wall-load", "measured", "--max-imbalance",
                               "auto"])
    assert code == 0 and doc["smallest_imbalance"]["interval"] > 0
    for bad in ("-1", "ten", "base:x"):
        assert main(["bounds", str(path), "--mu", "0.5", "--wall-load", "measured", "--max-imbalance", bad]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "--max-imbalance" in err
    assert main(["bounds", str(path), "--mu", "0.5", "--wall-load", "measured", "--max-imbalance", "auto"]) == 2
    assert "fneopt check" in capsys.readouterr().err


def test_interval_plot_marks_measured_forces_outside_their_intervals(tmp_path):
    pytest.importorskip("matplotlib")
    import pandas as pd

    from fneopt.plot import plot_intervals, save_figure

    table = pd.DataFrame({"contact": [0, 1, 2, 0], "component": ["n", "n", "n", "t"], "min": [0.0, 1.0, 0.5, -1.0],
                          "max": [2.0, 3.0, 0.6, 1.0]})
    fig = plot_intervals(table, {0: 1.0, 1: 4.0, 2: 0.55})
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels == ["ensemble interval", "measured, inside (2)", "measured, outside (1)"]
    save_figure(fig, tmp_path / "intervals.png")
    assert (tmp_path / "intervals.png").stat().st_size > 0
