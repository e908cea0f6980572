"""Force inference: the nearest balanced network to synthetic measurements (photoelastic files and jammed packings)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from photoelastic_files import box_packing, write_multiframe, write_perframe

from fneopt.cli import main
from fneopt.errors import ModelError
from fneopt.inference import BALANCE_TOL, infer_forces, love_weber_stress
from fneopt.io import load_network
from fneopt.io.photoelastic import read_photoelastic


@pytest.fixture(scope="module")
def jammed_truth():
    """A periodic 2D packing whose 'truth' is a balanced frictional network (mu = 0.5) with every kind of contact."""
    from fneopt.scenes.jammed import jammed

    net = jammed(80, 2, pressure=1e-2, seed=3)
    rng = np.random.default_rng(7)
    # project a random positive guess onto the ensemble: a member with contacts at zero and at the Coulomb limit
    guess = net.normal * rng.uniform(0.2, 2.0, net.n_contacts)[:, None] + 0.3 * rng.standard_normal((net.n_contacts, 2))
    seeded = dataclasses.replace(net, recorded_force=guess)
    truth = infer_forces(seeded, sigma_n=1.0, sigma_t=1.0, mu=0.5, solver="clarabel").forces
    return dataclasses.replace(net, recorded_force=truth)


def _rms(a, b, scale):
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1)))) / scale


@pytest.mark.parametrize("kind", ["gaussian", "multiplicative"])
def test_inferred_network_is_balanced_and_closer_to_the_truth(jammed_truth, kind):
    truth = jammed_truth.recorded_force
    fn = np.einsum("md,md->m", truth, jammed_truth.normal)
    mean = float(fn.mean())
    rng = np.random.default_rng(11)
    level = 0.1
    if kind == "gaussian":
        noisy = truth + level * mean * rng.standard_normal(truth.shape)
    else:
        noisy = truth * (1 + level * rng.standard_normal(truth.shape))
    measured = dataclasses.replace(jammed_truth, recorded_force=noisy)
    results = {s: infer_forces(measured, sigma_n=level * mean, sigma_t=level * mean, mu=0.5, solver=s)
               for s in ("osqp", "clarabel")}
    for res in results.values():
        after = res.residuals_after
        assert after["force_balance"] <= BALANCE_TOL and after["torque_balance"] <= BALANCE_TOL
        assert after["negative_fn"] == 0 and after["coulomb"] <= BALANCE_TOL
        assert res.residuals_before["force_balance"] > 0.1
        assert _rms(res.forces, truth, mean) < 0.8 * _rms(noisy, truth, mean)
        assert res.table.index.name == "contact" and len(res.table) == jammed_truth.n_contacts
    a, b = results["osqp"], results["clarabel"]
    assert np.max(np.abs(a.forces - b.forces)) <= 1e-4 * mean
    assert a.chi2 == pytest.approx(b.chi2, rel=1e-4)
    if kind == "gaussian":
        assert 0.6 < a.chi2_per_dof < 1.4


def test_photoelastic_box_infers_the_balanced_truth(tmp_path):
    pos, rad, pairs, forces = box_packing()
    particles, contacts = write_multiframe(tmp_path, pos, rad, pairs, forces, frames=(1,), noise=0.1, seed=5)
    net = read_photoelastic(particles, contacts, mu=0.5)
    clean = read_photoelastic(*write_perframe(tmp_path, pos, rad, pairs, forces), layout="perframe")
    res = infer_forces(net, sigma_n=0.1, sigma_t=0.1)  # mu from the metadata
    assert res.mu == 0.5 and res.pair_dof > 0
    assert res.residuals_after["force_balance"] <= BALANCE_TOL
    assert res.residuals_after["torque_balance"] <= BALANCE_TOL
    assert _rms(res.forces, clean.recorded_force, 1.5) < _rms(net.recorded_force, clean.recorded_force, 1.5)
    # the table's inferred components rebuild the forces
    t = res.table
    rebuilt = t["fn"].to_numpy()[:, None] * net.normal + t["ft"].to_numpy()[:, None] * net.tangent_basis()[:, 0]
    np.testing.assert_allclose(rebuilt, res.forces, atol=1e-12)


def test_measured_stress_is_kept_and_frictionless_fit(tmp_path):
    pos, rad, pairs, forces = box_packing()
    particles, contacts = write_multiframe(tmp_path, pos, rad, pairs, forces, frames=(1,), noise=0.1, seed=2)
    net = read_photoelastic(particles, contacts)
    target = love_weber_stress(net, net.recorded_force)
    res = infer_forces(net, sigma_n=0.1, sigma_t=0.1, mu=0.3, stress="measured")
    np.testing.assert_allclose(love_weber_stress(net, res.forces), target, atol=1e-9 * np.abs(target).max())
    assert res.residuals_after["stress"] <= 1e-9
    free = infer_forces(net, sigma_n=0.1, sigma_t=0.1, stress="free")  # frictionless: tangential parts go
    fn = np.einsum("md,md->m", free.forces, net.normal)
    np.testing.assert_allclose(free.forces, fn[:, None] * net.normal, atol=1e-12)
    assert free.mu == 0 and free.residuals_after["force_balance"] <= BALANCE_TOL


def test_periodic_measured_stress(jammed_truth):
    rng = np.random.default_rng(1)
    truth = jammed_truth.recorded_force
    noisy = dataclasses.replace(jammed_truth, recorded_force=truth + 0.01 * rng.standard_normal(truth.shape))
    res = infer_forces(noisy, sigma_n=0.01, sigma_t=0.01, mu=0.5, stress="measured")
    assert res.residuals_before["stress"] == 0 and res.residuals_after["stress"] <= 1e-9


def test_bad_options_are_one_line_errors(jammed_truth):
    with pytest.raises(ModelError, match="sigma_n must be finite and > 0"):
        infer_forces(jammed_truth, sigma_n=0.0, sigma_t=1.0)
    with pytest.raises(ModelError, match="no recorded"):
        infer_forces(dataclasses.replace(jammed_truth, recorded_force=None), sigma_n=1.0, sigma_t=1.0)
    with pytest.raises(ModelError, match="stress must be"):
        infer_forces(jammed_truth, sigma_n=1.0, sigma_t=1.0, stress="fixed")
    with pytest.raises(ModelError, match="solver must be"):
        infer_forces(jammed_truth, sigma_n=1.0, sigma_t=1.0, solver="highs")


def test_active_set_polish_of_a_loose_solve(jammed_truth):
    from fneopt.inference import fit_problem, inference_model, polish
    from fneopt.inference.qp import solve_clarabel

    rng = np.random.default_rng(4)
    truth = jammed_truth.recorded_force
    noisy = dataclasses.replace(jammed_truth, recorded_force=truth + 0.02 * rng.standard_normal(truth.shape))
    exact = infer_forces(noisy, sigma_n=0.02, sigma_t=0.02, mu=0.5, solver="clarabel")
    fn = np.einsum("md,md->m", noisy.recorded_force, noisy.normal)
    model, S, s = inference_model(noisy, mu=0.5, force_scale=float(fn.mean()))
    kept = np.isin(noisy.contact_id, model.network.contact_id)
    ft = np.einsum("md,md->m", noisy.recorded_force, noisy.tangent_basis()[:, 0])
    target = model.scaled(fn[kept], ft[kept])
    weights = np.full(model.n_vars, (model.force_scale / 0.02) ** 2)
    problem = fit_problem(model, weights, target, S, s)
    loose = solve_clarabel(problem, 1e-4)
    x = polish(problem, loose.x)
    assert x is not None and model.verify(x).max <= 1e-12
    off = np.max(np.abs(model.force_vectors(loose.x) - exact.forces[kept]))
    assert exact.polished == "active-set" and off > 1e-6
    assert np.max(np.abs(model.force_vectors(x) - exact.forces[kept])) <= 1e-12
    assert polish(problem, loose.x + 0.1) is not None  # a wrong start is repaired by the active-set rounds


def test_cli_infer(tmp_path, capsys):
    pos, rad, pairs, forces = box_packing()
    particles, contacts = write_multiframe(tmp_path, pos, rad, pairs, forces, frames=(1,), noise=0.1)
    net_path, out = tmp_path / "net.json", tmp_path / "inferred.json"
    assert main(["import", "photoelastic", "--particles", str(particles), "--contacts", str(contacts), "--mu", "0.5",
                 "--out", str(net_path)]) == 0
    capsys.readouterr()
    assert main(["infer", str(net_path), "--sigma-n", "10%", "--out", str(out), "--changes",
                 str(tmp_path / "changes.csv")]) == 0
    text = capsys.readouterr().out
    assert "chi2/dof" in text and "force_balance" in text and "Coulomb limit" in text
    inferred = load_network(out)
    assert inferred.metadata["inferred"]["backend"] == "osqp"
    assert main(["infer", str(net_path), "--sigma-n", "0.1", "--solver", "clarabel", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["residuals_after"]["force_balance"] <= BALANCE_TOL and doc["status"] == "optimal"
    assert main(["infer", str(net_path), "--sigma-n", "ten"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--sigma-n" in err


def test_osqp_without_its_polish_is_rescued_by_the_active_set_polish(jammed_truth, monkeypatch):
    import fneopt.inference.fit as inference

    original = inference.solve_osqp

    def loose(problem, tol, max_iter):  # a loose solve whose own polish failed
        fit = original(problem, 1e-3, max_iter)
        return dataclasses.replace(fit, polished="none")

    monkeypatch.setattr(inference, "solve_osqp", loose)
    rng = np.random.default_rng(9)
    truth = jammed_truth.recorded_force
    noisy = dataclasses.replace(jammed_truth, recorded_force=truth + 0.05 * rng.standard_normal(truth.shape))
    res = infer_forces(noisy, sigma_n=0.05, sigma_t=0.05, mu=0.5)
    ref = infer_forces(noisy, sigma_n=0.05, sigma_t=0.05, mu=0.5, solver="clarabel")
    assert res.polished == "active-set" and res.residuals_after["force_balance"] <= BALANCE_TOL
    assert np.max(np.abs(res.forces - ref.forces)) <= 1e-12


def test_dof_counts_independent_constraints_not_rows(jammed_truth):
    """A 2D contact at fn = 0 holds three rows (fn = 0, ft <= mu fn, -ft <= mu fn) but pins two numbers:
    dof is the rank of the balance rows and the active ones, here rebuilt from the table and ranked densely."""
    from fneopt.inference import inference_model

    fn = np.einsum("md,md->m", jammed_truth.recorded_force, jammed_truth.normal)
    noisy = jammed_truth.recorded_force.copy()
    pulled = np.random.default_rng(2).choice(len(fn), 12, replace=False)
    noisy[pulled] = -2.0 * fn.mean() * jammed_truth.normal[pulled]  # measured as pulling: the fit sets them to 0
    measured = dataclasses.replace(jammed_truth, recorded_force=noisy)
    res = infer_forces(measured, sigma_n=0.1 * fn.mean(), sigma_t=0.1 * fn.mean(), mu=0.5, solver="clarabel")
    model, S, _ = inference_model(jammed_truth, mu=0.5, stress="free", force_scale=float(fn.mean()))
    t = res.table.loc[model.network.contact_id]
    m, n = model.n_contacts, model.n_vars
    rows = [model.A_eq.toarray(), S.toarray()]
    for k in np.flatnonzero(t["at_zero"].to_numpy()):
        rows += [np.eye(n)[[k]], np.eye(n)[[m + k]]]  # fn = 0, and then ft = 0
    for k in np.flatnonzero(t["at_coulomb"].to_numpy()):
        row = np.zeros((1, n))
        row[0, k], row[0, m + k] = model.mu, -np.sign(t["ft"].iloc[k])  # |ft| = mu fn on its side
        rows.append(row)
    assert int(t["at_zero"].sum()) > 0 and int(t["at_coulomb"].sum()) > 0
    assert res.dof == np.linalg.matrix_rank(np.vstack(rows))
    counted = model.A_eq.shape[0] + S.shape[0] + 3 * int(t["at_zero"].sum()) + int(t["at_coulomb"].sum())
    assert res.dof < counted  # what counting rows gave


def test_an_unbalanceable_network_is_said_so_and_not_fitted(tmp_path, capsys):
    """Disks against the left and bottom walls only: no non-cohesive network balances them but zero.
    check reports it with the certificate's grains; infer refuses (exit 3) instead of returning zeros."""
    from fneopt.check import balanceability, check_forces
    from fneopt.errors import InfeasibleError

    pos, rad, pairs, forces = box_packing()
    keep = [k for k, (a, b) in enumerate(pairs) if b not in (-2, -4)]  # no right or top wall
    particles, contacts = write_multiframe(tmp_path, pos, rad, [pairs[k] for k in keep], forces[keep], frames=(1,))
    net = read_photoelastic(particles, contacts, mu=0.3)
    verdict = balanceability(net, mu=0.3)
    assert not verdict.balanceable and verdict.max_mean_fn <= 1e-9 and len(verdict.heaviest_grains) > 0
    check = check_forces(net, mu=0.3)
    assert check.ensemble.startswith("empty: no non-zero balanced network") and check.ensemble_distance is None
    with pytest.raises(InfeasibleError, match="no non-zero balanced network exists on these contacts"):
        infer_forces(net, sigma_n=0.1, sigma_t=0.1)
    path = tmp_path / "net.json"
    from fneopt.io import save_network

    save_network(net, path)
    assert main(["infer", str(path), "--sigma-n", "10%", "--sigma-t", "10%"]) == 3
    err = capsys.readouterr().err
    assert "no non-zero balanced network" in err and len(err.strip().splitlines()) == 1
    assert main(["check", str(path), "--mu", "0.3", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["balanceable"]["balanceable"] is False and out["balanceable"]["heaviest_grains"]
    # the whole box balances (compressed between opposite walls)
    whole = read_photoelastic(*write_multiframe(tmp_path / "whole", pos, rad, pairs, forces, frames=(1,)), mu=0.3)
    assert balanceability(whole, mu=0.3).balanceable and check_forces(whole, mu=0.3).balance.balanceable
