"""The remedies for measured networks that cannot balance exactly: soft balance, candidate contacts, gravity.

The truths are balanced by construction: contact forces that balance a per-disk base friction
(soft balance), the contact forces of a box whose detection missed some contacts (candidates), a
column of disks under its own weight (gravity). Each remedy must bring the fit closer to the truth
than the measurement, with fn >= 0 and Coulomb to BALANCE_TOL.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from photoelastic_files import box_packing, write_multiframe

from fneopt.cli import main
from fneopt.errors import InfeasibleError, ModelError
from fneopt.inference import BALANCE_TOL, candidate_pairs, infer_forces
from fneopt.io import save_network
from fneopt.io.photoelastic import read_photoelastic

MU = 0.5


@pytest.fixture(scope="module")
def box(tmp_path_factory):
    """An 8 x 6 box of disks (48 disks, 110 contacts with the walls) and a balanced frictional truth."""
    pos, rad, pairs, forces = box_packing(8, 6)
    net = read_photoelastic(*write_multiframe(tmp_path_factory.mktemp("box"), pos, rad, pairs, forces, frames=(1,)),
                            mu=MU)
    rng = np.random.default_rng(0)
    guess = net.recorded_force * rng.uniform(0.5, 1.5, (net.n_contacts, 1))
    truth = infer_forces(dataclasses.replace(net, recorded_force=guess), sigma_n=1.0, sigma_t=1.0, mu=MU,
                         solver="clarabel").forces
    return dataclasses.replace(net, recorded_force=truth)


def _error(forces, truth):
    return float(np.linalg.norm(forces - truth) / np.linalg.norm(truth))


def _mean_fn(net):
    return float(np.mean(np.einsum("md,md->m", net.recorded_force, net.normal)))


def _feasible(res):
    after = res.residuals_after
    assert after["min_fn"] >= -BALANCE_TOL and after["coulomb"] <= BALANCE_TOL


def test_soft_balance_recovers_a_truth_that_base_friction_unbalances(box):
    """The truth balances a random base friction of 0.15 <fn> per disk; the experimenter sees contact forces only."""
    rng = np.random.default_rng(0)
    mfn = _mean_fn(box)
    load = np.zeros((box.n_grains, 2))
    free = ~box.fixed
    load[free] = 0.15 * mfn * rng.standard_normal((int(free.sum()), 2))
    guess = box.recorded_force * rng.uniform(0.5, 1.5, (box.n_contacts, 1))
    truth = infer_forces(dataclasses.replace(box.with_load(load), recorded_force=guess), sigma_n=1.0, sigma_t=1.0,
                         mu=MU, solver="clarabel").forces
    noise = 0.1 * mfn
    measured = dataclasses.replace(box, recorded_force=truth + noise * rng.standard_normal(truth.shape))
    exact = infer_forces(measured, sigma_n=noise, sigma_t=noise, mu=MU)
    soft = infer_forces(measured, sigma_n=noise, sigma_t=noise, mu=MU, sigma_balance=0.15 * mfn)
    _feasible(soft)
    assert _error(soft.forces, truth) < 0.85 * _error(measured.recorded_force, truth)
    assert _error(soft.forces, truth) < _error(exact.forces, truth)
    # the misfit by part adds up, and with the right sigmas chi2/dof is about 1 (the exact fit's is not)
    parts = soft.chi2_parts
    assert parts["force_balance"] > 0 and parts["torque_balance"] > 0
    assert soft.chi2 == pytest.approx(parts["data"] + parts["force_balance"] + parts["torque_balance"])
    assert 0.7 < soft.chi2_per_dof < 1.5 and exact.chi2_per_dof > 2.0
    assert soft.residuals_after["force_balance"] > 1e-3  # balance is an allowance, not a constraint
    # the same optimum on the accurate path
    accurate = infer_forces(measured, sigma_n=noise, sigma_t=noise, mu=MU, sigma_balance=0.15 * mfn, solver="clarabel")
    assert np.max(np.abs(accurate.forces - soft.forces)) <= 1e-7 * mfn


def test_candidates_restore_contacts_the_detection_missed(box):
    rng = np.random.default_rng(1)
    mfn = _mean_fn(box)
    disk_pair = ~box.fixed[box.j]
    missed = np.zeros(box.n_contacts, dtype=bool)
    missed[rng.choice(np.flatnonzero(disk_pair), 12, replace=False)] = True
    listed = box.subset(np.ones(box.n_grains, dtype=bool), ~missed)
    truth = box.recorded_force[~missed]
    noise = 0.1 * mfn
    measured = dataclasses.replace(listed, recorded_force=truth + noise * rng.standard_normal(truth.shape))
    # the diagonal neighbours of the square grid are 0.83 radii apart: only the missed contacts are candidates
    assert len(candidate_pairs(measured, 0.05)) == 12 and len(candidate_pairs(measured, 0.9)) > 12
    exact = infer_forces(measured, sigma_n=noise, sigma_t=noise, mu=MU)
    fitted = infer_forces(measured, sigma_n=noise, sigma_t=noise, mu=MU, candidates=0.05)
    _feasible(fitted)
    assert fitted.residuals_after["force_balance"] <= BALANCE_TOL
    assert fitted.candidates_tried == 12 and fitted.candidates_used == 12
    n = listed.n_contacts
    assert _error(fitted.forces[:n], truth) < 0.7 * _error(measured.recorded_force, truth)
    assert _error(exact.forces, truth) > 0.5  # without them the balanced network is nearly zero
    # each restored contact carries about its true force (matched by its pair of disks)
    fn_truth = {(min(a, b), max(a, b)): f for a, b, f in zip(box.i[missed], box.j[missed], np.einsum(
        "md,md->m", box.recorded_force[missed], box.normal[missed]))}
    restored = fitted.table[fitted.table["candidate"]]
    off = [abs(row.fn - fn_truth[(min(row.i, row.j), max(row.i, row.j))]) for row in restored.itertuples()]
    assert max(off) < 0.5 * mfn
    table = fitted.table
    assert table["candidate"].sum() == 12 and table["fn_measured"][table["candidate"]].isna().all()
    out = fitted.network(measured)
    assert out.n_contacts == n + 12 and np.allclose(out.recorded_force, fitted.forces)


def test_candidates_on_a_network_they_cannot_rescue_say_so(tmp_path, capsys):
    pos, rad, pairs, forces = box_packing()
    keep = [k for k, (a, b) in enumerate(pairs) if b not in (-2, -4)]  # no right or top wall
    net = read_photoelastic(*write_multiframe(tmp_path, pos, rad, [pairs[k] for k in keep], forces[keep],
                                              frames=(1,)), mu=0.3)
    with pytest.raises(InfeasibleError, match=r"with 0 candidate contacts closer than 0\.2 radii"):
        infer_forces(net, sigma_n=0.1, sigma_t=0.1, candidates=0.2)
    path = tmp_path / "net.json"
    save_network(net, path)
    assert main(["infer", str(path), "--sigma-n", "10%", "--candidates", "0.2"]) == 3
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "candidate contacts" in err
    # soft balance gives an answer that carries force
    soft = infer_forces(net, sigma_n=0.1, sigma_t=0.1, sigma_balance=0.1)
    _feasible(soft)
    assert int((soft.table["fn"] > 1e-3).sum()) > 0.8 * net.n_contacts


def test_gravity_loads_a_column_of_disks(tmp_path):
    """Three disks of weight 1 stacked on the floor: contact normal forces 3, 2, 1. Two disks without
    contacts (no weight then) widen the box, so the floor is the only side the column's wall contact is near."""
    pos = np.array([[1.0, 1.0], [1.0, 3.0], [1.0, 5.0], [-5.0, 8.0], [7.0, 8.0]])
    rad = np.ones(5)
    pairs = [(0, -3), (0, 1), (1, 2)]
    forces = np.array([[0.0, -3.0], [0.0, 2.0], [0.0, 1.0]])
    noise = 0.05
    net = read_photoelastic(*write_multiframe(tmp_path, pos, rad, pairs, forces, frames=(1,), noise=noise, seed=3),
                            mu=0.5)
    with pytest.raises(InfeasibleError):
        infer_forces(net, sigma_n=noise, sigma_t=noise)  # no gravity: only zero balances
    with pytest.raises(ModelError, match="--density"):
        infer_forces(net, sigma_n=noise, sigma_t=noise, gravity=1.0)
    res = infer_forces(net, sigma_n=noise, sigma_t=noise, gravity=1 / np.pi, density=1.0, thickness=1.0)
    assert np.allclose(np.sort(res.table["fn"].to_numpy()), [1.0, 2.0, 3.0], atol=1e-9)
    assert res.residuals_after["force_balance"] <= BALANCE_TOL and res.gravity == pytest.approx(1 / np.pi)
    meta = dataclasses.replace(net, metadata={**net.metadata, "density": 1.0, "thickness": 1.0})
    assert np.allclose(infer_forces(meta, sigma_n=noise, sigma_t=noise, gravity=1 / np.pi).forces, res.forces)


def test_cli_soft_balance_and_candidates(box, tmp_path, capsys):
    noisy = dataclasses.replace(box, recorded_force=box.recorded_force * 1.05)
    path = tmp_path / "box.json"
    save_network(noisy, path)
    assert main(["infer", str(path), "--sigma-n", "10%", "--sigma-balance", "5%", "--candidates", "0.05"]) == 0
    text = capsys.readouterr().out
    assert "soft balance" in text and "chi2 by part" in text and "candidates: 0 unlisted pairs" in text
    assert main(["infer", str(path), "--sigma-n", "10%", "--sigma-balance", "0.1", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc["chi2_parts"]) == {"data", "force_balance", "torque_balance"} and doc["sigma_balance"] == 0.1
    assert main(["infer", str(path), "--sigma-n", "10%", "--sigma-balance", "-1"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--sigma-balance" in err
