"""The whole photoelastic workflow on a frame laid out as real ones are (535 disks in a square box).

The frame (tests/photoelastic_files.py ``write_real_like_frame``): one wall id for all four walls,
boundary flags -2..2, every contact listed from both disks with disagreeing values, fitted
positions and radii, weak contacts missed. As on the real experiments, exact balance on the listed
contacts admits only the zero network; the remedies must then give a balanced (candidates) or
nearly balanced (soft) network that carries force, with fn >= 0 and Coulomb to 1e-9.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import FRAME_MU

from fneopt.cli import main
from fneopt.io import load_network

MU = FRAME_MU


@pytest.fixture(scope="module")
def frame(real_like_frame):
    return real_like_frame


def _json(capsys, argv):
    code = main(argv + ["--json"])
    return code, json.loads(capsys.readouterr().out)


def test_walls_get_the_four_sides_of_the_box(frame):
    _, path = frame
    net = load_network(path)
    found = net.metadata["photoelastic"]["walls_found"]
    assert sorted(w["side"] for w in found) == ["bottom", "left", "right", "top"]
    assert {w["wall_id"] for w in found} == {-1}
    wall = net.fixed[net.j]
    normals = {tuple(np.round(n, 12)) for n in net.normal[wall]}
    assert normals == {(-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0)}
    # each wall contact's normal points at a side its disk touches (edge within 0.2 radii of the box side)
    disks = ~net.fixed
    pos, rad = net.position[disks], net.radius[disks]
    lo, hi = (pos - rad[:, None]).min(axis=0), (pos + rad[:, None]).max(axis=0)
    x, y = net.position[net.i[wall]].T
    r = net.radius[net.i[wall]]
    gap = {(-1.0, 0.0): x - r - lo[0], (1.0, 0.0): hi[0] - x - r, (0.0, -1.0): y - r - lo[1], (0.0, 1.0): hi[1] - y - r}
    assert all(gap[tuple(n)][k] < 0.2 * r[k] for k, n in enumerate(net.normal[wall]))


def test_default_inference_says_the_frame_is_unbalanceable(frame, capsys):
    _, path = frame
    assert main(["infer", str(path), "--sigma-n", "20%"]) == 3
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "no non-zero balanced network exists" in err
    code, doc = _json(capsys, ["check", str(path), "--mu", MU])
    assert code == 0 and doc["balanceable"]["balanceable"] is False


@pytest.mark.parametrize("remedy", [["--sigma-balance", "20%"], ["--candidates", "0.3"]])
def test_remedies_give_a_network_that_carries_force(frame, capsys, remedy):
    folder, path = frame
    out = folder / f"inferred{remedy[0]}.json"
    changes = folder / f"changes{remedy[0]}.csv"
    code, doc = _json(capsys, ["infer", str(path), "--sigma-n", "20%", *remedy, "--out", str(out), "--changes",
                               str(changes)])
    assert code == 0
    after = doc["residuals_after"]
    assert after["min_fn"] >= -1e-9 and after["coulomb"] <= 1e-9 and after["negative_fn"] == 0
    assert doc["relative_change"] < 0.8
    import pandas as pd

    table = pd.read_csv(changes, index_col="contact")
    measured = table[~table["candidate"]]
    assert (measured["fn"] > 1e-3 * doc["mean_normal_force"]).mean() > 0.8
    if remedy[0] == "--candidates":
        assert after["force_balance"] <= 1e-9 and doc["candidates_used"] > 0
        inferred = load_network(out)
        assert inferred.n_contacts == len(measured) + doc["candidates_used"]


def test_bounds_of_the_inferred_box_with_its_wall_loads(frame, capsys):
    """The candidates' network balances exactly: its ensemble with the inferred wall loads is bounded,
    certified, and every sampled interval holds the inferred network (a member of it)."""
    folder, path = frame
    out = folder / "balanced.json"
    assert main(["infer", str(path), "--sigma-n", "20%", "--candidates", "0.3", "--out", str(out)]) == 0
    capsys.readouterr()
    table_path = folder / "bounds.csv"
    code, doc = _json(capsys, ["bounds", str(out), "--mu", MU, "--wall-load", "measured", "--sample", "4", "--seed",
                               "1", "--out", str(table_path)])
    # every wall carries a load: the box's virial row bounds every contact, and the bounds are certified
    assert code == 0 and doc["status"] == "certified" and doc["box"] == "wall virial row"
    import pandas as pd

    net = load_network(out)
    fn = dict(zip(net.contact_id, np.einsum("md,md->m", net.recorded_force, net.normal)))
    table = pd.read_csv(table_path)
    rows = table[table["component"] == "n"]
    assert len(rows) == 4
    scale = doc["mean_force"]
    for r in rows.itertuples():
        assert r.min - 1e-7 * scale <= fn[r.contact] <= r.max + 1e-7 * scale
    # soft balance leaves residual forces: no exactly balanced network carries its wall loads, and bounds says so
    soft = folder / "soft.json"
    assert main(["infer", str(path), "--sigma-n", "20%", "--sigma-balance", "20%", "--out", str(soft)]) == 0
    capsys.readouterr()
    assert main(["bounds", str(soft), "--mu", MU, "--wall-load", "measured", "--sample", "4", "--seed", "1"]) == 3
    assert "wall loads" in capsys.readouterr().err
