"""The photoelastic reader on synthetic files of both layouts, and its one-line errors."""

from __future__ import annotations

import numpy as np
import pytest
from photoelastic_files import WALLS, box_packing, write_multiframe, write_perframe

from fneopt.cli import main
from fneopt.errors import NetworkError
from fneopt.io import load_network
from fneopt.io.photoelastic import convention_check, read_photoelastic


def _truth_force(net, pos, pairs, forces):
    """The synthetic truth in the network's contact order (force i on j)."""
    n_disks = len(pos)
    out = np.zeros((net.n_contacts, 2))
    lookup = {}
    for (a, b), f in zip(pairs, forces):
        lookup[(a, b)] = f
    for c in range(net.n_contacts):
        i, j = int(net.i[c]), int(net.j[c])
        if j >= n_disks:  # a wall grain: the wall contact of disk i with this normal
            out[c] = next(f for (a, b), f in lookup.items() if a == i and b < 0 and np.allclose(WALLS[b], net.normal[c]))
        else:
            out[c] = lookup[(i, j)] if (i, j) in lookup else -lookup[(j, i)]
    return out


def test_multiframe_layout_reads_balanced_forces(tmp_path):
    pos, rad, pairs, forces = box_packing()
    particles, contacts = write_multiframe(tmp_path, pos, rad, pairs, forces)
    net = read_photoelastic(particles, contacts, frame=2, mu=0.5)
    meta = net.metadata["photoelastic"]
    assert meta["disks"] == 12 and meta["wall_contacts"] == 14 and net.metadata["mu"] == 0.5
    assert net.n_contacts == len(pairs) and net.fixed.sum() == 14
    internal = [k for k, (a, b) in enumerate(pairs) if b >= 0]
    assert sorted(meta["measurements"]) == [1] * 14 + [2] * len(internal)
    np.testing.assert_allclose(net.recorded_force, 2 * _truth_force(net, pos, pairs, forces), atol=1e-12)
    check = convention_check(net)
    assert check["force"] < 1e-12 and check["torque"] < 1e-12
    # the wall grains sit beyond the contact point, along the wall normal
    wall = np.flatnonzero(net.fixed[net.j])
    np.testing.assert_allclose(np.abs(net.normal[wall]).sum(axis=1), 1.0)


def test_perframe_layout_and_tangential_conventions(tmp_path):
    pos, rad, pairs, forces = box_packing()
    rng = np.random.default_rng(3)
    forces = forces + 0.1 * rng.standard_normal(forces.shape)  # tangential parts, not balanced
    particles, contacts = write_perframe(tmp_path, pos, rad, pairs, forces)
    net = read_photoelastic(particles, contacts, layout="perframe")
    np.testing.assert_allclose(net.recorded_force, _truth_force(net, pos, pairs, forces), atol=1e-12)
    flipped = read_photoelastic(particles, contacts, layout="perframe", tangent_sign=-1)
    other = read_photoelastic(particles, contacts, layout="perframe", force_on="j")
    fn = np.einsum("md,md->m", net.recorded_force, net.normal)
    ft = net.recorded_force - fn[:, None] * net.normal
    np.testing.assert_allclose(flipped.recorded_force, fn[:, None] * net.normal - ft, atol=1e-12)
    np.testing.assert_allclose(other.recorded_force, flipped.recorded_force, atol=1e-12)


def test_convention_check_exposes_a_wrong_tangential_sign(tmp_path):
    # disk 2 sits up and right of disk 1 (n = (0.8, 0.6)); a horizontal chain force between the side walls
    # has normal and tangential parts: only the right tangential sign balances the forces
    pos = np.array([[1.0, 1.0], [2.6, 2.2]])
    rad = np.ones(2)
    pairs = [(0, 1), (0, -1), (1, -2)]
    f = np.array([[1.0, 0.0], [-1.0, 0.0], [1.0, 0.0]])
    particles, contacts = write_perframe(tmp_path, pos, rad, pairs, f)
    right = convention_check(read_photoelastic(particles, contacts, layout="perframe"))
    wrong = convention_check(read_photoelastic(particles, contacts, layout="perframe", tangent_sign=-1))
    assert right["force"] < 1e-12 and right["force_flipped"] > 0.5
    assert wrong["force"] == pytest.approx(right["force_flipped"]) and wrong["torque"] == pytest.approx(right["torque"])


def test_walls_dropped_release_the_boundary_disks(tmp_path):
    pos, rad, pairs, forces = box_packing()
    particles, contacts = write_multiframe(tmp_path, pos, rad, pairs, forces, frames=(1,))
    net = read_photoelastic(particles, contacts, walls="drop", pixel_size=0.5)
    assert net.n_grains == 12 and net.n_contacts == sum(b >= 0 for _, b in pairs)
    assert net.fixed.sum() == 10  # every disk but the two inner ones
    np.testing.assert_allclose(net.radius, 0.5)


def test_column_mapping_reads_another_layout(tmp_path):
    (tmp_path / "p.txt").write_text("# r x y\n1 1 1\n1 3 1\n")
    (tmp_path / "c.txt").write_text("FN FT A B\n2.0 0.0 1 2\n")
    net = read_photoelastic(tmp_path / "p.txt", tmp_path / "c.txt", layout="perframe",
                            particle_columns={"radius": "0", "x": "1", "y": "2"},
                            contact_columns={"fn": "FN", "ft": "FT", "i": "A", "j": "B"})
    np.testing.assert_allclose(net.recorded_force, [[2.0, 0.0]])


def _malformed(tmp_path):
    pos, rad, pairs, forces = box_packing()
    return write_multiframe(tmp_path, pos, rad, pairs, forces)


@pytest.mark.parametrize("edit, match", [
    (None, r"frame 7 is not in the particles table \(frames 1, 2\)"),
    ("unknown", r"contacts.csv: j\[3\]: unknown particle id 99 .*line 5"),
    ("radius", r"particles.csv: radius\[2\]: radius must be positive, got -1 .*line 4"),
    ("duplicate", r"duplicate contact that disagrees: particle 1 and particle 2 listed twice in the same direction"),
    ("number", r"fn\[0\]: expected a number, got 'abc'"),
    ("walls", r"both ends are walls"),
])
def test_malformed_files_give_one_line_errors(tmp_path, edit, match):
    particles, contacts = _malformed(tmp_path)
    frame = 7 if edit is None else 1
    lines = contacts.read_text().splitlines()
    plines = particles.read_text().splitlines()
    if edit == "unknown":
        lines[4] = "1,2,99,0.0,1.0"
    elif edit == "radius":
        plines[3] = "1,3,5.0,1.0,-1.0,1"
    elif edit == "duplicate":
        lines.insert(2, "1,1,2,0.0,5.0")
    elif edit == "number":
        lines[1] = "1,1,2,0.0,abc"
    elif edit == "walls":
        lines[1] = "1,-1,-2,0.0,1.0"
    contacts.write_text("\n".join(lines) + "\n")
    particles.write_text("\n".join(plines) + "\n")
    with pytest.raises(NetworkError, match=match) as err:
        read_photoelastic(particles, contacts, frame=frame)
    assert "\n" not in str(err.value)


def test_perframe_duplicate_that_disagrees_and_several_frames(tmp_path, capsys):
    pos, rad, pairs, forces = box_packing()
    particles, contacts = write_perframe(tmp_path, pos, rad, pairs, forces)
    text = contacts.read_text()
    contacts.write_text(text + "2 1 0 0.0 7.0\n")
    with pytest.raises(NetworkError, match=r"duplicate contact that disagrees: particle 1 and particle 2 listed twice"):
        read_photoelastic(particles, contacts, layout="perframe")
    contacts.write_text(text + text.splitlines()[0] + "\n")  # an identical repeat counts once
    assert read_photoelastic(particles, contacts, layout="perframe").n_contacts == len(pairs)
    mp, mc = write_multiframe(tmp_path, pos, rad, pairs, forces)
    with pytest.raises(NetworkError, match=r"holds 2 frames \(1, 2\): choose one"):
        read_photoelastic(mp, mc)
    assert main(["import", "photoelastic", "--particles", str(mp), "--contacts", str(mc), "--out",
                 str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "choose one" in err


def test_cli_import_writes_a_network_with_measured_forces(tmp_path, capsys):
    pos, rad, pairs, forces = box_packing()
    particles, contacts = write_multiframe(tmp_path, pos, rad, pairs, forces, noise=0.05)
    out = tmp_path / "net.json"
    assert main(["import", "photoelastic", "--particles", str(particles), "--contacts", str(contacts),
                 "--frame", "1", "--mu", "0.4", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "12 disks" in text and "14 with walls" in text and "measured twice" in text
    net = load_network(out)
    assert net.recorded_force is not None and net.metadata["mu"] == 0.4
    assert len(net.metadata["photoelastic"]["measurements"]) == net.n_contacts


def test_check_on_a_photoelastic_frame(tmp_path, capsys):
    pos, rad, pairs, forces = box_packing()
    particles, contacts = write_multiframe(tmp_path, pos, rad, pairs, forces, frames=(1,), noise=0.2, seed=1)
    net_path = tmp_path / "net.json"
    assert main(["import", "photoelastic", "--particles", str(particles), "--contacts", str(contacts),
                 "--out", str(net_path)]) == 0
    capsys.readouterr()
    csv, png = tmp_path / "grains.csv", tmp_path / "imbalance.png"
    assert main(["check", str(net_path), "--mu", "0.1", "--per-grain", str(csv), "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "per grain / <fn>" in text and "outside the Coulomb cone" in text and "distance to the nearest" in text
    assert png.stat().st_size > 1000
    import pandas as pd

    table = pd.read_csv(csv, index_col="grain")
    assert len(table) == 12 + 14 and table["force"].notna().sum() == 12


def test_layout_is_detected_by_content_and_a_wrong_one_says_so(tmp_path, capsys):
    """A one-frame whitespace table needs no --layout; forcing the comma layout on it names the fix."""
    from fneopt.cli import main
    from fneopt.errors import NetworkError
    from fneopt.io.photoelastic import detect_layout

    pos, rad, pairs, forces = box_packing()
    per = tmp_path / "per"
    multi = tmp_path / "multi"
    per.mkdir()
    multi.mkdir()
    particles, contacts = write_perframe(per, pos, rad, pairs, forces)
    mparticles, mcontacts = write_multiframe(multi, pos, rad, pairs, forces, frames=(1,))
    assert detect_layout(particles) == "perframe" and detect_layout(mparticles) == "multiframe"
    auto = read_photoelastic(particles, contacts)
    assert auto.metadata["photoelastic"]["layout"] == "perframe"
    np.testing.assert_array_equal(auto.recorded_force, read_photoelastic(particles, contacts, layout="perframe").recorded_force)
    assert read_photoelastic(mparticles, mcontacts).metadata["photoelastic"]["layout"] == "multiframe"
    with pytest.raises(NetworkError, match="separated by whitespace, not commas: try layout perframe"):
        read_photoelastic(particles, contacts, layout="multiframe")
    with pytest.raises(NetworkError, match="separated by commas: try layout multiframe"):
        read_photoelastic(mparticles, mcontacts, layout="perframe")
    out = tmp_path / "net.json"
    assert main(["import", "photoelastic", "--particles", str(particles), "--contacts", str(contacts),
                 "--out", str(out)]) == 0
    assert "layout perframe (detected)" in capsys.readouterr().out


def test_one_wall_id_for_every_wall_gets_each_contact_its_side(tmp_path, capsys):
    """Real files often write -1 for all four walls: each wall contact takes the side nearest to its disk
    (a corner disk: its nearest, then the next), so the box balances and four walls are reported."""
    from fneopt.cli import main

    pos, rad, pairs, forces = box_packing()
    particles, contacts = write_multiframe(tmp_path, pos, rad, pairs, forces, frames=(1,))
    # the same measurements, every wall written as -1
    lines = contacts.read_text().splitlines()
    rows = [lines[0]] + [",".join(c if k != 2 or int(c) >= 0 else "-1" for k, c in enumerate(line.split(",")))
                         for line in lines[1:]]
    contacts.write_text("\n".join(rows) + "\n")
    net = read_photoelastic(particles, contacts)
    wall = np.flatnonzero(net.fixed[net.j])
    sides = {tuple(np.round(v, 12)) for v in net.normal[wall]}
    assert sides == {(-1.0, 0.0), (1.0, 0.0), (0.0, -1.0), (0.0, 1.0)}
    expected = np.array([WALLS[b] for a, b in pairs if b < 0])
    np.testing.assert_allclose(net.normal[wall], expected, atol=1e-12)
    check = convention_check(net)
    assert check["force"] < 1e-12 and check["torque"] < 1e-12
    found = net.metadata["photoelastic"]["walls_found"]
    assert sorted(w["side"] for w in found) == ["bottom", "left", "right", "top"]
    assert sum(w["contacts"] for w in found) == len(wall) and all(w["wall_id"] == -1 for w in found)
    # the distinct-id file gives the same network
    distinct = read_photoelastic(*write_multiframe(tmp_path / "d", pos, rad, pairs, forces, frames=(1,)))
    np.testing.assert_allclose(distinct.normal, net.normal, atol=1e-12)
    out = tmp_path / "net.json"
    assert main(["import", "photoelastic", "--particles", str(particles), "--contacts", str(contacts),
                 "--out", str(out)]) == 0
    assert "wall -1, top side:" in capsys.readouterr().out
