"""LAMMPS packings whose force sets are nearly degenerate: rows slack only within ~1e-5 <f>, cones ~1e-8 from their apex.

Both packings come from ``studies/eta_vs_mu.py`` (``data/``): at mu = 1e-3 the Coulomb rows of some
contacts are slack only up to 2e-6 - 5e-5 <f>, which the homogenised implicit-equality search took
for equalities (both rows of one contact: the hull had no feasible point, the Chebyshev centre came
back infeasible); in the 3D packing five contacts carry at most ~1e-8 <f> and were taken for
sliding along one ray, which the sweep's interior point refused.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fneopt.center import chebyshev_center
from fneopt.check import balanced_stress
from fneopt.io import load_network
from fneopt.model import build_model
from fneopt.polytope import find_implicit_equalities, linear_form
from fneopt.sweep.repair import interior_point

DATA = Path(__file__).resolve().parents[1] / "data"


def lammps_model(name: str, mu: float):
    net = load_network(DATA / name)
    return build_model(net, mu=mu, stress=balanced_stress(net, mu=mu))


@pytest.fixture(scope="module")
def thin_2d():
    return lammps_model("lammps_2d_n1000_mu0.001.json", 1e-3)


def test_thin_coulomb_slabs_are_not_implicit_and_the_centre_exists(thin_2d):
    form = linear_form(thin_2d)
    imp = find_implicit_equalities(form)
    rows = set(imp.rows.tolist())
    # an implicit Coulomb pair of a contact must come with its fn >= 0 row: a contact at zero force
    coulomb = [r for r in rows if form.labels[r].startswith("coulomb")]
    zero_fn = {form.labels[r].split()[2] for r in rows if form.labels[r].startswith("fn")}
    assert coulomb and all(form.labels[r].split()[2] in zero_fn for r in coulomb)
    c = chebyshev_center(thin_2d)
    assert c.radius > 0 and c.residuals.max < 1e-8 and c.margin >= -1e-9
    assert len(c.implicit_zero_contacts) == len(zero_fn)


def test_the_interior_point_of_contacts_at_almost_zero_force():
    model = lammps_model("lammps_3d_n500_mu0.3.json", 0.3)
    point = interior_point(model, method="relative-interior", solver="clarabel")
    assert point.min_slack > 1e-4
    zero = set((point.zero_columns[point.zero_columns < model.n_contacts]).tolist())
    ids = model.network.contact_id
    # the contacts that carry at most ~1e-8 <f> (max fn measured by Clarabel at 1e-10) are zero-force ones
    assert {int(np.flatnonzero(ids == c)[0]) for c in (90, 275, 916, 918)} <= zero
