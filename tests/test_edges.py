"""Answers that stay true at the edges (issue 33): tiny friction, one message for an empty set, failed
writes that leave the input whole, options refused in one line.

References are exact where they can be: the hull dimension from an independent rank of the balance
rows (``numpy.linalg.matrix_rank``, no implicit equality at any mu > 0 on these packings), the
Coulomb condition checked against ``mu fn`` itself, byte-for-byte copies of files a write must not
touch.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from photoelastic_files import write_multiframe
from test_wall_load import _chains

import fneopt.io.files as files
import fneopt.polytope as polytope
from fneopt.center import CENTER_RTOL, chebyshev_center
from fneopt.cli import EXIT_INFEASIBLE, EXIT_INPUT, main
from fneopt.errors import InfeasibleError, SolverError
from fneopt.io import atomic_open, load_network, save_network
from fneopt.io.photoelastic import read_photoelastic
from fneopt.model import build_model
from fneopt.polytope import find_implicit_equalities, linear_form
from fneopt.space import force_space

#: relative slack allowed on |ft| <= mu fn at the centre (the centre is a ball of radius ~mu fn inside)
COULOMB_RTOL = 1e-6
#: contacts whose bounds the slow N = 200 test certifies (the whole sweep takes minutes per mu)
BOUNDS_CONTACTS = 20


# ------------------------------------------------------------------------------------------ tiny friction
@pytest.fixture(scope="module")
def jammed60(tmp_path_factory):
    path = tmp_path_factory.mktemp("j60") / "j60.json"
    assert main(["scene", "jammed", "--n", "60", "--pressure", "1e-2", "--seed", "1", "--out", str(path)]) == 0
    return load_network(path)


def _rank_dimension(model) -> int:
    return model.n_vars - int(np.linalg.matrix_rank(model.A_eq.toarray()))


def _assert_true_centre(model, c, mu: float) -> None:
    """The centre is feasible by the network's own figures: fn > 0 and |ft| <= mu fn relative to mu fn."""
    fn, ft = model.split(c.x)
    assert np.all(fn > 0)
    assert np.all(np.abs(ft).ravel() <= mu * fn * (1 + COULOMB_RTOL))
    assert c.residuals.force_balance < 1e-9 and c.residuals.torque_balance < 1e-9
    assert c.margin >= -CENTER_RTOL * c.radius_scaled


@pytest.mark.parametrize("mu", [1e-7, 1e-4])
def test_tiny_friction_centre_and_info_agree_on_the_dimension(jammed60, mu):
    # issue 33: at mu = 1e-7 the centre ended in a VerificationError; at 1e-8 (N = 200) it was 0-dimensional
    model = build_model(jammed60, mu=mu, pressure=1e-2)
    expected = _rank_dimension(model)
    fs = force_space(model)
    assert fs.n_implicit_equalities == 0 and fs.dimension == fs.n_w == expected
    c = chebyshev_center(model)
    assert c.dimension == expected and not c.implicit_equalities
    assert c.radius_scaled > 0
    _assert_true_centre(model, c, mu)


def test_tiny_friction_radius_is_linear_in_mu(jammed60):
    # the Coulomb slabs, ~mu fn wide, bound the ball: the radius scales with mu as mu -> 0 (1e-7 vs 1e-4:
    # 1005x on this packing); a threshold on the forces' scale gave radius 0 or a VerificationError
    r = {mu: chebyshev_center(build_model(jammed60, mu=mu, pressure=1e-2)).radius_scaled for mu in (1e-7, 1e-5)}
    assert r[1e-5] / r[1e-7] == pytest.approx(100, rel=0.05)


def test_relative_interior_of_a_tiny_friction_model_is_strictly_inside(jammed60):
    mu = 1e-8
    model = build_model(jammed60, mu=mu, pressure=1e-2)
    imp = find_implicit_equalities(linear_form(model))
    assert imp.count == 0
    fn, ft = model.split(imp.relative_interior)
    assert np.all(fn > 0) and np.all(np.abs(ft).ravel() < mu * fn)


@pytest.mark.slow
@pytest.mark.parametrize("mu", [1e-8, 1e-6, 1e-4])
def test_jammed_200_centre_info_dimension_at_tiny_mu(tmp_path, capsys, mu):
    # the packing: center said "optimal" for a 0-dimensional hull with fn down to -0.057 at mu = 1e-8
    path = tmp_path / "j200.json"
    assert main(["scene", "jammed", "--n", "200", "--pressure", "1e-2", "--seed", "1", "--out", str(path)]) == 0
    capsys.readouterr()
    model = build_model(load_network(path), mu=mu, pressure=1e-2)
    expected = _rank_dimension(model)
    assert main(["info", str(path), "--mu", str(mu), "--pressure", "1e-2", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["dimension"] == info["n_w"] == expected
    assert main(["center", str(path), "--mu", str(mu), "--pressure", "1e-2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "optimal" and out["dimension"] == expected and out["radius"] > 0
    assert out["fn_min"] > 0
    fn, ft = np.array(out["fn"]), np.array(out["ft"]).ravel()
    assert np.all(np.abs(ft) <= mu * fn * (1 + COULOMB_RTOL))
    # bounds of the first contacts, certified (at mu = 1e-6 the whole sweep had left 429 bounds up to 0.107 <f>
    # wide), and the centre inside each certified interval
    ids = [int(c) for c in model.network.contact_id[:BOUNDS_CONTACTS]]
    table = tmp_path / "bounds.csv"
    assert main(["bounds", str(path), "--mu", str(mu), "--pressure", "1e-2", "--contacts", ",".join(map(str, ids)),
                 "--workers", "1", "--out", str(table), "--json"]) == 0
    b = json.loads(capsys.readouterr().out)
    assert b["status"] == "certified" and b["uncertified"] == 0 and b["worst_width_over_f"] <= b["error"]
    rows = pd.read_csv(table).set_index(["contact", "component"])
    centre_fn = dict(zip(load_network(path).contact_id.tolist(), fn))  # fn per input contact, input order
    slack = b["error"] * b["mean_force"]
    for cid in ids:
        lo, hi = rows.loc[(cid, "n"), "min_lower"], rows.loc[(cid, "n"), "max_upper"]
        assert lo - slack <= centre_fn[cid] <= hi + slack
    # sample: the same dimension, every draw balanced and inside the Coulomb cone
    samples = tmp_path / "s.npz"
    assert main(["sample", str(path), "--mu", str(mu), "--pressure", "1e-2", "--n", "40", "--seed", "1",
                 "--no-progress", "--out", str(samples), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["dimension"] == expected and s["max_residual"] < 1e-9
    draws = np.load(samples)
    assert np.all(draws["fn"] >= 0) and np.all(np.abs(draws["ft"][..., 0]) <= mu * draws["fn"] * (1 + COULOMB_RTOL))


#: yield at tiny mu: the largest relative residual accepted (Coulomb relative to mu <f>), and the agreement
#: of tau_m between the interior point and the simplex (relative; measured 1e-7 on jammed N = 200)
YIELD_RESIDUAL, YIELD_AGREE = 1e-7, 1e-5


@pytest.mark.parametrize("mu", [1e-8, 1e-3])
def test_yield_at_tiny_friction_keeps_coulomb_and_agrees_across_solvers(jammed60, mu):
    # with the Coulomb residual relative to mu <f>, Clarabel's optimum at mu = 1e-8 broke |ft| <= mu fn by 1.9 mu <f>
    # (exit 4 from `yield`; before, the same point passed as residual 1.9e-8): now solved in ft / mu
    from fneopt.shear import max_shear

    got = {s: max_shear(jammed60, mu=mu, pressure=1e-2, solver=s) for s in ("clarabel", "highs")}
    for r in got.values():
        assert r.residuals.max <= YIELD_RESIDUAL
        # from the forces themselves: the optimum sits on Coulomb faces, broken by at most YIELD_RESIDUAL mu <f>
        assert np.max(np.abs(r.ft).ravel() - mu * r.fn) <= YIELD_RESIDUAL * mu * np.mean(r.fn)
    assert got["clarabel"].tau_m == pytest.approx(got["highs"].tau_m, rel=YIELD_AGREE)


def _rescaled_copy(path: Path, out: Path, length: float) -> Path:
    """The network file of ``path`` with every length (positions, radii, cell, branches, lever arms) times
    ``length``: mm for m."""
    doc = json.loads(path.read_text())
    doc["grains"]["position"] = (np.array(doc["grains"]["position"]) * length).tolist()
    doc["grains"]["radius"] = (np.array(doc["grains"]["radius"]) * length).tolist()
    doc["box"] = (np.array(doc["box"]) * length).tolist()
    for key in ("branch", "arm_i", "arm_j"):
        if key in doc["contacts"]:
            doc["contacts"][key] = (np.array(doc["contacts"][key]) * length).tolist()
    doc["contacts"].pop("force", None)  # recorded forces would need force units too: not used here
    out.write_text(json.dumps(doc))
    return out


@pytest.mark.parametrize("mu", [1e-8, 1e-4, 0.5])
def test_coulomb_residual_is_relative_to_mu_fn_in_any_units(jammed60, tmp_path, mu):
    # issue 33: verify divided a Coulomb violation by <f> alone: at mu = 1e-8 a tangential force 100x past
    # mu fn passed any check. Now a break of EXCESS * mu fn_k reads EXCESS fn_k / <f>, at any mu and in m or mm
    excess = 1e-3
    path = tmp_path / "m.json"
    save_network(jammed60, path)
    mm = _rescaled_copy(path, tmp_path / "mm.json", 1e3)
    # the same pressure in both unit systems: forces 1000x larger in mm (2D: force = pressure x length)
    models = [build_model(load_network(p), mu=mu, pressure=1e-2) for p in (path, mm)]
    x = chebyshev_center(models[0]).x.copy()
    m, k = models[0].n_contacts, 7
    x[m + k] = mu * x[k] * (1 + excess)  # ft_k = (1 + excess) mu fn_k: outside the cone by excess mu fn_k
    res = [model.verify(x) for model in models]
    assert res[0].coulomb == pytest.approx(excess * x[k], rel=1e-6)
    assert res[1].coulomb == pytest.approx(res[0].coulomb, rel=1e-6)
    assert models[1].force_scale == pytest.approx(1e3 * models[0].force_scale, rel=1e-9)
    for key, value in res[0].as_dict().items():  # every figure the same in mm (the moved ft_k unbalances both alike)
        assert res[1].as_dict()[key] == pytest.approx(value, rel=1e-6, abs=1e-12), key


# ----------------------------------------------------------------------------- one empty set, one message
@pytest.fixture
def unbalanced_box(tmp_path):
    """The walled box of test_wall_load with the recorded forces on the left wall 1.5x: left 7.5, right 5."""
    pos, rad, pairs, forces = _chains()
    particles, contacts = write_multiframe(tmp_path / "files", pos, rad, pairs, forces, frames=(1,))
    net = read_photoelastic(particles, contacts)
    path = tmp_path / "box.json"
    save_network(net, path)
    doc = json.loads(path.read_text())
    xs = net.position[:, 0]
    left = net.fixed & (xs < xs[~net.fixed].min())
    touch = left[net.i] | left[net.j]
    force = np.array(doc["contacts"]["force"])
    force[touch] *= 1.5
    doc["contacts"]["force"] = force.tolist()
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("solver", ["auto", "highs", "clarabel"])
def test_unbalanced_wall_loads_one_message_exit_3_from_every_command(unbalanced_box, capsys, solver):
    messages = set()
    for command in ("info", "center", "bounds"):
        capsys.readouterr()
        assert main([command, str(unbalanced_box), "--wall-load", "measured", "--solver", solver]) == EXIT_INFEASIBLE
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1
        messages.add(err)
    assert len(messages) == 1, messages
    (message,) = messages
    assert "no force network balances wall loads {'left': 7.5, 'bottom': 4.75, 'right': 5.0, 'top': 4.75}" in message
    assert "force balance grain" in message  # the certificate's grains


def _wall_of_rattlers(tmp_path: Path) -> Path:
    """A disk (weight 2) on two fixed supports, and a fixed wall whose one contact is with a rattler (one contact).

    The recorded forces put 5 on that wall: after pruning, no load-bearing contact reaches it.
    """
    from fneopt.network import Network

    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    pos = np.array([[0.0, 0.0], [2 * c, -2 * s], [-2 * c, -2 * s], [-6.0, 0.0], [-4.0, 0.0]])
    load = np.array([[0.0, -2.0], [0, 0], [0, 0], [0, 0], [0, 0]])
    net = Network.from_arrays(pos, np.ones(5), [1, 2, 3], [0, 0, 4], load=load, fixed=[False, True, True, True, False])
    path = tmp_path / "wall.json"
    save_network(net, path)
    doc = json.loads(path.read_text())
    doc["contacts"]["force"] = [[-1.0, 1.0], [1.0, 1.0], [5.0, 0.0]]
    path.write_text(json.dumps(doc))
    return path


def test_a_wall_no_contact_reaches_is_one_infeasibility_line_in_user_units(tmp_path, capsys):
    # issue 33: "wall load left must be 21.813 (scaled) but no contact contributes to it", a scaled value and
    # not the reason; now the one message of an empty set (exit 3 from every command), the load as recorded
    path = _wall_of_rattlers(tmp_path)
    with pytest.raises(InfeasibleError) as err:
        build_model(load_network(path), wall_loads={"left": ([3], 5.0)})
    assert str(err.value) == ("infeasible: no force network balances grain loads (net [0.0, -2.0]), wall loads "
                              "{'left': 5.0}, frictionless; most implicated constraints: wall load left (5 in the "
                              "input's force units, but no load-bearing contact reaches it)")
    messages = set()
    for command in ("info", "center", "bounds", "sample"):
        capsys.readouterr()
        extra = ["--n", "10", "--seed", "1", "--out", str(tmp_path / "s.npz")] if command == "sample" else []
        assert main([command, str(path), "--wall-load", "measured", *extra]) == EXIT_INFEASIBLE
        messages.add(capsys.readouterr().err)
    (message,) = messages
    assert "(scaled)" not in message and len(message.strip().splitlines()) == 1
    assert "'body 2': 5.0}" in message and "wall load body 2 (5 in the input's force units" in message


def test_a_stalled_implicit_equality_search_is_decided_by_a_feasibility_solve(unbalanced_box, monkeypatch):
    # HiGHS ended the homogenised search with kSolveError on such a frame (exit 4): a plain LP decides
    model = build_model(load_network(unbalanced_box), wall_loads=_side_loads(unbalanced_box))

    def stalled(*args, **kwargs):
        raise SolverError("highs", "numerical_error", "raw status 'kSolveError'")

    monkeypatch.setattr(polytope, "solve_with_fallback", stalled)
    with pytest.raises(InfeasibleError, match=r"no force network balances wall loads .*'left': 7.5"):
        find_implicit_equalities(linear_form(model))


def _side_loads(path: Path):
    from fneopt.walls import measured_wall_loads

    return measured_wall_loads(load_network(path), per="side")


def test_a_numerical_error_on_a_non_empty_set_stays_a_solver_error(monkeypatch, jammed60):
    # the feasibility LP behind a failed search finds the set non-empty: the failure is reported as it is (exit 4)
    model = build_model(jammed60, mu=0.3, pressure=1e-2)

    def stalled(*args, **kwargs):
        raise SolverError("highs", "numerical_error", "raw status 'kSolveError'")

    monkeypatch.setattr(polytope, "solve_with_fallback", stalled)
    with pytest.raises(SolverError, match="kSolveError"):
        find_implicit_equalities(linear_form(model))


@pytest.fixture
def bottomless_box(tmp_path):
    """The balanced box without its bottom wall contacts: gravity has nothing to rest on."""
    pos, rad, pairs, forces = _chains()
    particles, contacts = write_multiframe(tmp_path / "files", pos, rad, pairs, forces, frames=(1,))
    net = read_photoelastic(particles, contacts)
    path = tmp_path / "bottomless.json"
    save_network(net, path)
    doc = json.loads(path.read_text())
    bottom = net.fixed & (net.position[:, 1] < net.position[~net.fixed, 1].min())
    keep = ~(bottom[net.i] | bottom[net.j])
    doc["contacts"] = {k: [v for v, kk in zip(vals, keep) if kk] for k, vals in doc["contacts"].items()}
    doc.setdefault("metadata", {}).update(density=1.0, thickness=1.0)
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("argv, imposed", [
    (["--gravity", "1"], "balances gravity 1 with fn >= 0 (frictionless)"),
    (["--gravity", "1", "--solver", "clarabel"], "balances gravity 1 with fn >= 0 (frictionless)"),
    # OSQP stalls here and Clarabel proves the set empty: that was exit 4 "solver clarabel failed"
    (["--gravity", "1", "--mu", "0.3"], "balances gravity 1 with fn >= 0 and Coulomb (mu = 0.3)"),
    (["--stress", "measured"], "balances the measured stress with fn >= 0 (frictionless)"),
])
def test_infer_on_a_frame_that_cannot_balance_is_exit_3(bottomless_box, capsys, argv, imposed):
    capsys.readouterr()
    assert main(["infer", str(bottomless_box), "--sigma-n", "10%", *argv]) == EXIT_INFEASIBLE
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and imposed in err
    if "--gravity" not in argv:
        assert "gravity" not in err


def test_balanceability_of_a_fully_pruned_frame_names_no_certificate():
    from fneopt.check import Balanceability

    text = Balanceability(False, 0.0, (), 7).message()
    assert "certificate" not in text and "7 rattler grains" in text


# ------------------------------------------------------------------------------------------ refused options
def _exit_code(argv) -> int:
    """``main``'s exit status, argparse's refusals (SystemExit) included."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


@pytest.mark.parametrize("argv, says", [
    (["--tolerance", "-1"], "--tolerance"),
    (["--tolerance", "nan"], "--tolerance"),
    (["--mu", "-0.5"], "--mu"),
    (["--density", "2"], "--density sets the grains' masses for --gravity"),
    (["--thickness", "2"], "--thickness sets the grains' masses for --gravity"),
])
def test_infer_refuses_bad_or_ignored_options_in_one_line(bottomless_box, capsys, argv, says):
    capsys.readouterr()
    assert _exit_code(["infer", str(bottomless_box), "--sigma-n", "10%", *argv]) == EXIT_INPUT
    err = capsys.readouterr().err
    assert err.startswith("fneopt: error:") and len(err.strip().splitlines()) == 1 and says in err


def test_check_does_not_suggest_an_option_it_rejects(unbalanced_box, capsys):
    capsys.readouterr()
    assert main(["check", str(unbalanced_box), "--stress", "measured"]) == EXIT_INPUT
    err = capsys.readouterr().err
    assert "needs a periodic box" in err and "--wall-load" not in err
    assert main(["bounds", str(unbalanced_box), "--stress", "measured"]) == EXIT_INPUT
    assert "--wall-load measured" in capsys.readouterr().err


def test_info_uses_its_solver_option(tmp_path, capsys):
    # info --solver highs on a 3D frictional packing ran (the solver was never used); center refuses it
    path = tmp_path / "j3.json"
    assert main(["scene", "jammed", "--dim", "3", "--n", "40", "--pressure", "1e-2", "--seed", "1", "--out", str(path)]) == 0
    errors = []
    for command in ("info", "center"):
        capsys.readouterr()
        assert main([command, str(path), "--mu", "0.3", "--pressure", "1e-2", "--solver", "highs"]) == EXIT_INPUT
        errors.append(capsys.readouterr().err)
    assert errors[0] == errors[1] and "LPs only" in errors[0]


# ------------------------------------------------------------------------------------------ atomic writes
def _run_with_file_limit(argv, limit_bytes: int) -> subprocess.CompletedProcess:
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return subprocess.run([sys.executable, "-m", "fneopt", *argv], capture_output=True, text=True, preexec_fn=limit,
                          env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})


def test_a_failed_write_leaves_the_input_whole(bottomless_box, tmp_path):
    # issue 33: (ulimit -f 32; fneopt infer victim.json ... --out victim.json) left a truncated victim.json
    (tmp_path / "out").mkdir()
    victim = tmp_path / "out" / "victim.json"
    src = json.loads(bottomless_box.read_text())
    src["metadata"]["note"] = "x" * 4000  # the input is large enough that a 2 KB limit cuts the rewrite short
    victim.write_text(json.dumps(src))
    before = victim.read_bytes()
    assert main(["infer", str(victim), "--sigma-n", "20%", "--out", str(tmp_path / "probe.json")]) == 0
    done = _run_with_file_limit(["infer", str(victim), "--sigma-n", "20%", "--out", str(victim)], 2048)
    assert done.returncode == EXIT_INPUT, done.stderr
    assert "cannot write" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert victim.read_bytes() == before
    assert sorted(p.name for p in victim.parent.iterdir()) == ["victim.json"]  # no temporary left


def test_a_failed_csv_pair_write_replaces_neither_file(tmp_path, monkeypatch, jammed60):
    folder = tmp_path / "pair"
    save_network(jammed60, folder)
    old = {p.name: p.read_bytes() for p in folder.iterdir()}
    calls = []

    def fsync_fails_second(fd):
        calls.append(fd)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(files.os, "fsync", fsync_fails_second)
    from fneopt.errors import NetworkError

    with pytest.raises(NetworkError, match="cannot write: No space left on device"):
        save_network(jammed60.with_load(np.ones_like(jammed60.load)), folder)
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == old


def test_atomic_open_keeps_the_old_file_when_the_block_fails(tmp_path):
    target = tmp_path / "samples.npz"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with atomic_open(target) as fh:
            np.savez(fh, fn=np.arange(3.0))
            raise RuntimeError("interrupted")
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["samples.npz"]
    with atomic_open(target) as fh:
        np.savez(fh, fn=np.arange(3.0))
    assert np.load(target)["fn"].tolist() == [0.0, 1.0, 2.0]
    assert [p.name for p in tmp_path.iterdir()] == ["samples.npz"]


# ------------------------------------------------------------------------------------------ option fuzz
@pytest.fixture(scope="module")
def fuzz_files(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuzz")
    tri = root / "tri.json"
    assert main(["scene", "triangular", "--L", "4", "--out", str(tri)]) == 0
    pos, rad, pairs, forces = _chains()
    particles, contacts = write_multiframe(root / "files", pos, rad, pairs, forces, frames=(1,))
    box = root / "box.json"
    save_network(read_photoelastic(particles, contacts), box)
    junk = root / "junk.txt"
    junk.write_text("not a table\n")
    return {"tri": str(tri), "box": str(box), "out": str(root), "particles": str(particles), "contacts": str(contacts),
            "junk": str(junk)}


FUZZ_MODEL_OPTIONS = [
    [], ["--mu", "0.3"], ["--mu", "1e-8"], ["--mu", "-1"], ["--mu", "nan"], ["--pressure", "1"], ["--pressure", "-1"],
    ["--stress", "1,1,0"], ["--stress", "1,x"], ["--stress", "measured"], ["--stress", "inf,1,0"],
    ["--solver", "highs"], ["--solver", "clarabel"], ["--solver", "nope"], ["--cone", "exact"],
    ["--wall-load", "measured"], ["--wall-load", "contacts", "--mu", "0.3"],
]


@pytest.mark.parametrize("command", ["info", "center", "check"])
@pytest.mark.parametrize("network", ["tri", "box"])
@pytest.mark.parametrize("options", FUZZ_MODEL_OPTIONS, ids=lambda o: " ".join(o) or "none")
def test_option_fuzz_exits_0_2_or_3_with_one_line(fuzz_files, capsys, command, network, options):
    if command == "check" and "--wall-load" in options:
        options = [o for o in options if o not in ("--wall-load", "measured", "contacts")]
    capsys.readouterr()
    code = _exit_code([command, fuzz_files[network], *options])
    captured = capsys.readouterr()
    assert code in (0, EXIT_INPUT, EXIT_INFEASIBLE), captured.err
    assert "Traceback" not in captured.err
    if code:
        assert captured.err.startswith("fneopt: error:") and len(captured.err.strip().splitlines()) == 1


@pytest.mark.parametrize("options", [
    ["--mu", "0.3"], ["--mu", "1e-8"], ["--formulation", "split", "--mu", "0.3", "--solver", "cvxpy"],
    ["--error", "0"], ["--error", "-1"], ["--tolerance", "nan"], ["--max-iter", "-1"], ["--contacts", "999"],
    ["--sample", "3"], ["--seed", "1"], ["--exact", "--fast", "osqp"], ["--wall-load", "measured"],
], ids=lambda o: " ".join(o))
def test_bounds_option_fuzz_exits_0_2_or_3_with_one_line(fuzz_files, capsys, options):
    capsys.readouterr()
    code = _exit_code(["bounds", fuzz_files["tri"], *options])
    captured = capsys.readouterr()
    assert code in (0, EXIT_INPUT, EXIT_INFEASIBLE), captured.err
    assert "Traceback" not in captured.err
    if code:
        assert captured.err.startswith("fneopt: error:") and len(captured.err.strip().splitlines()) == 1


@pytest.mark.parametrize("options", [
    ["--sigma-n", "10%"], ["--sigma-n", "-1"], ["--sigma-n", "0%"], ["--sigma-n", "abc"], ["--sigma-n", "inf"],
    ["--sigma-n", "10%", "--sigma-balance", "x"], ["--sigma-n", "10%", "--sigma-balance", "5%"],
    ["--sigma-n", "10%", "--candidates", "-1"], ["--sigma-n", "10%", "--gravity", "0"],
    ["--sigma-n", "10%", "--gravity", "1"], ["--sigma-n", "10%", "--stress", "measured"],
    ["--sigma-n", "10%", "--mu", "0.3", "--solver", "clarabel"], ["--sigma-n", "10%", "--tolerance", "0"],
], ids=lambda o: " ".join(o))
def test_infer_option_fuzz_exits_0_2_or_3_with_one_line(fuzz_files, capsys, options):
    capsys.readouterr()
    code = _exit_code(["infer", fuzz_files["box"], *options])
    captured = capsys.readouterr()
    assert code in (0, EXIT_INPUT, EXIT_INFEASIBLE), captured.err
    assert "Traceback" not in captured.err
    if code:
        assert captured.err.startswith("fneopt: error:") and len(captured.err.strip().splitlines()) == 1


def test_a_closed_pipe_ends_quietly_with_141(fuzz_files):
    # issue 33: `fneopt bounds ... | head -1` printed "fneopt: error: : Broken pipe" (exit 2)
    read, write = os.pipe()
    os.close(read)  # the reader left before the first line
    try:
        proc = subprocess.run([sys.executable, "-m", "fneopt", "info", fuzz_files["tri"]], stdout=write,
                              stderr=subprocess.PIPE, env={**os.environ, "OPENBLAS_NUM_THREADS": "1"}, timeout=120)
    finally:
        os.close(write)
    assert proc.returncode == 141 and proc.stderr == b""


# ------------------------------------------------------------------------------------------ 0-dimensional hull
def _grain_on_two_supports(weight: float = 2.0):
    """A free disk resting on two fixed disks at 30 degrees below horizontal: fn = weight on each, exactly."""
    from fneopt.network import Network

    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)
    pos = np.array([[0.0, 0.0], [2 * c, -2 * s], [-2 * c, -2 * s]])
    load = np.array([[0.0, -weight], [0.0, 0.0], [0.0, 0.0]])
    return Network.from_arrays(pos, np.ones(3), [1, 2], [0, 0], load=load, fixed=[False, True, True])


def test_a_0_dimensional_hull_returns_its_verified_point():
    model = build_model(_grain_on_two_supports(2.0))
    c = chebyshev_center(model)
    assert c.dimension == 0 and c.radius == 0.0
    np.testing.assert_allclose(c.fn, [2.0, 2.0], rtol=1e-12)


def test_a_0_dimensional_hull_whose_point_fails_is_not_reported(monkeypatch):
    # the centre of a 0-dimensional hull was returned unchecked ("optimal" with fn = -0.057 at mu = 1e-8)
    from fneopt.errors import VerificationError

    model = build_model(_grain_on_two_supports(2.0))
    poly = polytope.reduce(model)
    bad = dataclasses.replace(poly, x0=poly.x0 - 3.0)  # fn = 2 - 3 force_scale < 0
    with pytest.raises(VerificationError, match="0-dimensional hull violates"):
        chebyshev_center(model, reduced=bad)


@pytest.mark.parametrize("command", [["bounds"], ["yield"]])
def test_a_failed_table_write_keeps_the_old_table(fuzz_files, tmp_path, capsys, monkeypatch, command):
    out = tmp_path / "table.csv"
    out.write_text("old table\n")

    def disk_full(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(files.os, "fsync", disk_full)
    capsys.readouterr()
    assert main([*command, fuzz_files["tri"], "--out", str(out)]) == EXIT_INPUT
    err = capsys.readouterr().err
    assert f"{out}: No space left on device" in err and len(err.strip().splitlines()) == 1
    assert out.read_text() == "old table\n" and [p.name for p in tmp_path.iterdir()] == ["table.csv"]


@pytest.mark.parametrize("argv", [
    ["yield", "{tri}"], ["yield", "{tri}", "--mu", "0.3"], ["yield", "{tri}", "--angle", "nan"],
    ["yield", "{tri}", "--scan", "0"], ["yield", "{tri}", "--scan", "3", "--angle", "10"], ["yield", "{box}"],
    ["scene", "triangular", "--L", "0", "--out", "{out}/s.json"], ["scene", "jammed", "--n", "-3", "--out", "{out}/s.json"],
    ["scene", "jammed", "--n", "20", "--pressure", "-1", "--out", "{out}/s.json"],
    ["scene", "triangular", "--L", "3", "--out", "{out}/no/such/folder/s.json"],
    ["export", "{tri}", "--format", "npz", "--out", "{out}/p.npz"], ["export", "{tri}", "--format", "nope", "--out", "x"],
    ["info", "{out}/missing.json"], ["center", "{out}"],
    # sample: every refusal one line; runs that work exit 0
    ["sample", "{tri}", "--n", "20", "--seed", "1", "--out", "{out}/s.npz"],
    ["sample", "{tri}", "--n", "20", "--seed", "1", "--mu", "1e-8", "--out", "{out}/s.npz"],
    ["sample", "{tri}", "--n", "0", "--seed", "1", "--out", "{out}/s.npz"], ["sample", "{tri}", "--n", "20", "--out", "x"],
    ["sample", "{tri}", "--n", "20", "--seed", "1", "--out", "{out}/no/such/folder/s.npz"],
    ["sample", "{tri}", "--n", "20", "--seed", "1", "--chains", "0", "--out", "{out}/s.npz"],
    ["sample", "{tri}", "--n", "20", "--seed", "1", "--rounding", "dikin", "--method", "local", "--out", "{out}/s.npz"],
    ["sample", "{tri}", "--n", "20", "--seed", "1", "--time-limit", "nan", "--out", "{out}/s.npz"],
    ["sample", "{tri}", "--n", "20", "--seed", "1", "--overrelax", "5", "--out", "{out}/s.npz"],
    ["sample", "{tri}", "--n", "20", "--seed", "1", "--reduced", "--stats-only", "--out", "{out}/s.npz"],
    ["sample", "{tri}", "--n", "20", "--seed", "1", "--max-imbalance", "-1", "--out", "{out}/s.npz"],
    ["sample", "{tri}", "--n", "20", "--seed", "1", "--gravity", "nan", "--out", "{out}/s.npz"],
    ["sample", "{box}", "--n", "20", "--seed", "1", "--out", "{out}/s.npz"],
    ["sample", "{box}", "--n", "20", "--seed", "1", "--wall-load", "measured", "--out", "{out}/s.npz"],
    # import: unreadable tables, bad options, missing files
    ["import", "photoelastic", "--particles", "{particles}", "--contacts", "{contacts}", "--out", "{out}/i.json"],
    ["import", "photoelastic", "--particles", "{particles}", "--contacts", "{contacts}", "--frame", "9", "--out", "x"],
    ["import", "photoelastic", "--particles", "{particles}", "--contacts", "{contacts}", "--mu", "-1", "--out", "x"],
    ["import", "photoelastic", "--particles", "{particles}", "--contacts", "{contacts}", "--pixel-size", "nan",
     "--out", "x"],
    ["import", "photoelastic", "--particles", "{particles}", "--contacts", "{contacts}", "--particle-columns", "x=",
     "--out", "x"],
    ["import", "photoelastic", "--particles", "{junk}", "--contacts", "{junk}", "--out", "x"],
    ["import", "lammps", "--grains", "{junk}", "--contacts", "{junk}", "--out", "x"],
    ["import", "liggghts", "--grains", "{out}/missing", "--contacts", "{junk}", "--out", "x"],
    ["import", "mercury", "{junk}", "--out", "x"], ["import"],
    # scene-lammps refuses before LAMMPS starts
    ["scene-lammps", "--n", "0", "--out", "x"], ["scene-lammps", "--n", "20", "--mu", "-1", "--out", "x"],
    ["scene-lammps", "--n", "20", "--pressure", "nan", "--out", "x"], ["scene-lammps", "--n", "20", "--timeout", "0",
                                                                        "--out", "x"],
    # study: no name, unknown name (was a bare 'error: ...' line / the list on stdout with exit 2)
    ["study"], ["study", "no_such_study"],
    # response and demo refusals
    ["response", "--F", "1", "--seed", "1", "--n", "10", "--width", "0"], ["response", "--F", "nan", "--seed", "1"],
    # exit 4 once the Coulomb residual was relative to mu <f> (a HiGHS vertex 1.5e-5 mu <f> outside); solved in ft / mu
    ["response", "--F", "1", "--seed", "1", "--n", "10", "--mu", "1e-3", "--width", "4", "--height", "3"],
    ["response", "--F", "1", "--seed", "1", "--n", "10", "--mu", "-1"],
    ["response", "--F", "1", "--seed", "1", "--n", "10", "--pressure", "0"],
    ["response", "--F", "1", "--seed", "1", "--n", "10", "--out", "{out}/no/such/folder/r.csv"],
    ["demo", "--L", "0"], ["demo", "--pressure", "-1"],
], ids=lambda a: " ".join(a))
def test_other_commands_fuzz_exits_0_2_or_3_with_one_line(fuzz_files, capsys, argv):
    capsys.readouterr()
    code = _exit_code([a.format(**fuzz_files) for a in argv])
    captured = capsys.readouterr()
    assert code in (0, EXIT_INPUT, EXIT_INFEASIBLE), captured.err
    assert "Traceback" not in captured.err
    if code:
        assert captured.err.startswith("fneopt: error:") and len(captured.err.strip().splitlines()) == 1


def test_the_fuzz_covers_every_command():
    # every subcommand of `fneopt --help` has rows in one of the fuzz tables above
    from fneopt.cli import build_parser

    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    fuzzed = {"info", "center", "check", "bounds", "infer"} | {
        argv[0] for argv in _param_values(test_other_commands_fuzz_exits_0_2_or_3_with_one_line, "argv")}
    assert set(sub.choices) <= fuzzed, set(sub.choices) - fuzzed


def _param_values(test, name: str) -> list:
    """The values of one ``pytest.mark.parametrize`` argument of ``test``."""
    marks = [m for m in getattr(test, "pytestmark", []) if m.name == "parametrize" and m.args[0] == name]
    return list(marks[0].args[1])
