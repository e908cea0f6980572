"""The real-like photoelastic frame all the way to its ensemble (tests/photoelastic_files.py's writer).

535 jammed disks in a square box, one wall id for every wall, each contact listed twice with
disagreeing values, fitted radii, weak contacts missed. Exact balance on the listed contacts admits
only the zero network, so: the soft ensemble of the measured network (each disk's net force within
S: base friction's share), and the ensemble of the candidates' network with balanced wall loads.
The full bounds and the 400 draws are slow (marked); a sample of contacts runs by default.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from conftest import FRAME_MU

from fneopt.cli import main
from fneopt.io import load_network

MU = FRAME_MU
#: a bound's certified error in these runs, units of <f>
CERTIFIED = 1e-6


@pytest.fixture(scope="module")
def frame(real_like_frame):
    folder, net = real_like_frame
    balanced = folder / "balanced.json"
    assert main(["infer", str(net), "--sigma-n", "20%", "--candidates", "0.3", "--out", str(balanced)]) == 0
    return folder, net, balanced


def _json(capsys, argv):
    capsys.readouterr()
    code = main(argv + ["--json"])
    out = capsys.readouterr()
    return code, (json.loads(out.out) if code == 0 else out.err)


def _fn(path):
    net = load_network(path)
    return dict(zip(net.contact_id.tolist(), np.einsum("md,md->m", net.recorded_force, net.normal).tolist()))


def test_balanced_loads_on_the_raw_frame_say_no_load_is_carried(frame, capsys):
    _, net, _ = frame
    code, err = _json(capsys, ["bounds", str(net), "--mu", MU, "--wall-load", "balanced"])
    assert code == 3 and len(err.strip().splitlines()) == 1 and "--max-imbalance" in err


def test_soft_ensemble_of_the_measured_frame_is_certified_with_fn_nonnegative(frame, capsys):
    folder, net, _ = frame
    table = folder / "soft_sample.csv"
    code, doc = _json(capsys, ["bounds", str(net), "--mu", MU, "--wall-load", "measured", "--max-imbalance", "10%",
                               "--sample", "24", "--seed", "1", "--out", str(table)])
    assert code == 0 and doc["status"] == "certified" and "allowance" in doc["box"]
    t = pd.read_csv(table)
    assert (t[t["component"] == "n"]["min"] >= -CERTIFIED * doc["mean_force"]).all()


def test_center_of_the_inferred_frame_with_balanced_loads(frame, capsys):
    _, _, balanced = frame
    code, doc = _json(capsys, ["center", str(balanced), "--mu", MU, "--wall-load", "balanced"])
    assert code == 0 and doc["radius"] > 0 and doc["wall_loads"]["exact"] is True


def test_center_of_the_inferred_frames_soft_ensemble(frame, capsys):
    """Soft balance leaves only the four wall rows as equalities: the hull has every force variable but four
    dimensions, and its centre (a Clarabel LP at this size; HiGHS's simplex stalled on the implicit-equality
    search) lies within the soft model."""
    _, _, balanced = frame
    code, doc = _json(capsys, ["center", str(balanced), "--mu", MU, "--wall-load", "measured", "--max-imbalance", "10%"])
    assert code == 0, doc
    m = load_network(balanced).n_contacts
    assert doc["dimension"] == 2 * m - 4 and doc["n_implicit_equalities"] == 0
    assert doc["radius"] > 0 and doc["max_residual"] <= 1e-9 and doc["backend"] == "clarabel"


def _gravity(path):
    """The frame stood up: gravity along -y, density 1, thickness 1 in its pixel units (each disk's weight about
    2% of <|fn|>), with the soft ensemble's allowance (its disks were not stable under gravity: it lay on a table)."""
    net = load_network(path)
    g = 5e-7
    free = ~net.fixed & (net.contacts_per_grain() > 0)
    weight = g * float(np.sum(np.pi * net.radius[free] ** 2))
    return ["--gravity", str(g), "--density", "1", "--thickness", "1", "--max-imbalance", "10%"], weight


def test_gravity_reaches_the_frame_commands(frame, capsys):
    _, net, _ = frame
    grav, weight = _gravity(net)
    code, doc = _json(capsys, ["info", str(net), "--mu", MU, "--wall-load", "balanced", *grav])
    assert code == 0, doc
    assert doc["model"]["total_load"] == pytest.approx([0.0, -weight], rel=1e-12, abs=1e-12 * weight)
    used = doc["wall_loads"]["used"]
    assert sum(used.values()) > 0 and doc["wall_loads"]["residual"] <= 1e-6
    for command in (["center"], ["bounds", "--sample", "4", "--seed", "1"]):
        code, doc = _json(capsys, [command[0], str(net), "--mu", MU, "--wall-load", "balanced", *grav, *command[1:]])
        assert code == 0, doc
        assert doc["wall_loads"]["used"] == pytest.approx(used, rel=1e-9)


@pytest.mark.slow
def test_full_ensembles_of_the_frame(frame, capsys):
    """The issue's figures: bounds of every contact (balanced loads; soft ensemble at 10%), 400 draws."""
    folder, net, balanced = frame
    code, doc = _json(capsys, ["bounds", str(balanced), "--mu", MU, "--wall-load", "balanced"])
    assert code == 0 and doc["status"] == "certified"
    code, doc = _json(capsys, ["sample", str(balanced), "--mu", MU, "--wall-load", "balanced", "--n", "400", "--seed",
                               "1", "--out", str(folder / "s.npz")])
    assert code == 0
    table = folder / "soft.csv"
    code, doc = _json(capsys, ["bounds", str(net), "--mu", MU, "--wall-load", "measured", "--max-imbalance", "10%",
                               "--out", str(table)])
    assert code == 0 and doc["status"] == "certified"
    grav, _ = _gravity(net)
    code, doc = _json(capsys, ["sample", str(net), "--mu", MU, "--wall-load", "balanced", *grav, "--n", "16", "--seed",
                               "1", "--out", str(folder / "g.npz")])
    assert code == 0, doc
    t = pd.read_csv(table)
    assert (t[t["component"] == "n"]["min"] >= -CERTIFIED * doc["mean_force"]).all()
