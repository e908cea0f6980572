"""HiGHS, Clarabel, OSQP and cvxpy agree on bounds of jammed packings; every network verifies.

Tolerances are relative to the mean normal force: interior point at 1e-9 and simplex agree to
CROSS_SOLVER_TOL; OSQP (ADMM with polishing) to OSQP_TOL.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CROSS_SOLVER_TOL, OSQP_TOL

from fneopt.model import ConeApproximation, build_model
from fneopt.scenes.jammed import jammed
from fneopt.sweep import bounds


@pytest.fixture(scope="module")
def packing_2d():
    return jammed(120, 2, pressure=2e-2, seed=3)


@pytest.fixture(scope="module")
def packing_3d():
    return jammed(80, 3, pressure=2e-2, seed=4)


def sample_contacts(model, k, seed):
    rng = np.random.default_rng(seed)
    return rng.choice(model.network.contact_id, size=min(k, model.n_contacts), replace=False)


def _bounds(model, backend, contacts):
    """Vertices from HiGHS; Clarabel certified to 1e-8 <f>; OSQP at the fast mode's 1e-3; cvxpy as returned."""
    if backend == "highs":
        return bounds(model, exact=True, backend="highs", contacts=contacts)
    error = {"osqp": 1e-3, "clarabel": 1e-8}.get(backend, 1e-6)
    return bounds(model, error=error, backend=backend, contacts=contacts)


def compare(model, contacts, solvers, reference, tol):
    ref = _bounds(model, reference, contacts)
    scale = float(np.mean(0.5 * (ref.for_component("n")["min"] + ref.for_component("n")["max"])))
    assert ref.residuals.max < 1e-6
    for name in solvers:
        other = _bounds(model, name, contacts)
        # every network behind a bound is repaired to feasibility, whatever the solver returned
        assert other.residuals.max < 1e-9, name
        assert other.status == ("uncertified" if name == "cvxpy" else "certified"), name
        for col in ("min", "max"):
            diff = np.abs(other.table[col].to_numpy() - ref.table[col].to_numpy())
            assert np.max(diff) <= tol * scale, (name, col, np.max(diff) / scale)


@pytest.mark.parametrize("mu", [None, 0.4])
def test_2d_backends_agree(packing_2d, mu):
    model = build_model(packing_2d, mu=mu)
    contacts = sample_contacts(model, 12, 0)
    compare(model, contacts, ["clarabel", "cvxpy"], "highs", CROSS_SOLVER_TOL)
    compare(model, contacts, ["osqp"], "highs", OSQP_TOL)


def test_3d_frictionless_backends_agree(packing_3d):
    model = build_model(packing_3d)
    contacts = sample_contacts(model, 10, 1)
    compare(model, contacts, ["clarabel", "cvxpy"], "highs", CROSS_SOLVER_TOL)
    compare(model, contacts, ["osqp"], "highs", OSQP_TOL)


def test_3d_frictional_cone_backends_agree(packing_3d):
    model = build_model(packing_3d, mu=0.5)
    contacts = sample_contacts(model, 6, 2)
    compare(model, contacts, ["cvxpy"], "clarabel", CROSS_SOLVER_TOL)


def test_3d_pyramids_bracket_the_cone(packing_3d):
    mu = 0.5
    contacts = sample_contacts(build_model(packing_3d, mu=mu), 6, 3)
    cone = bounds(build_model(packing_3d, mu=mu), contacts=contacts).table
    inner = bounds(build_model(packing_3d, mu=mu, cone=ConeApproximation("inscribed", 8)), contacts=contacts).table
    outer = bounds(build_model(packing_3d, mu=mu, cone=ConeApproximation("circumscribed", 8)), contacts=contacts).table
    slack = 1e-7 * float(np.abs(cone["max"]).max())
    # the inscribed pyramid is a subset of the cone, which is a subset of the circumscribed one
    assert np.all(inner["max"] <= cone["max"] + slack) and np.all(cone["max"] <= outer["max"] + slack)
    assert np.all(inner["min"] >= cone["min"] - slack) and np.all(cone["min"] >= outer["min"] - slack)


def test_recorded_forces_lie_inside_their_bounds(packing_2d):
    # the packing's own (harmonic) forces are one member of its frictionless ensemble
    stress = np.einsum("ma,mb->ab", packing_2d.recorded_force, packing_2d.branch) / packing_2d.volume
    model = build_model(packing_2d, stress=0.5 * (stress + stress.T))
    fn = np.einsum("md,md->m", packing_2d.recorded_force, packing_2d.normal)
    b = bounds(model).for_component("n")
    rec = fn[b.index.to_numpy()]
    tol = 1e-6 * float(np.mean(fn))
    assert np.all(rec >= b["min"] - tol) and np.all(rec <= b["max"] + tol)
