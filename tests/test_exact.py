"""Exact references: lattices and the ball in a groove (README, "Exact checks the tests hold")."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import EXACT_TOL

from fneopt.errors import InfeasibleError
from fneopt.model import build_model
from fneopt.scenes import groove, groove_bounds, simple_cubic, square, triangular
from fneopt.space import force_space
from fneopt.sweep import bounds


@pytest.mark.parametrize("L", [4, 7, 10])
def test_triangular_lattice_bounds_are_0_and_L(L):
    model = build_model(triangular(L))
    result = bounds(model, exact=True, backend="highs")
    t = result.table
    assert len(t) == 3 * L * L
    assert np.max(np.abs(t["min"])) <= EXACT_TOL
    assert np.max(np.abs(t["max"] - L)) <= EXACT_TOL
    assert result.eta_mean == pytest.approx(2.0, abs=1e-7)
    assert result.residuals.max < 1e-9 and result.status == "exact"


def test_triangular_lattice_bounds_with_clarabel():
    L = 6
    t = bounds(build_model(triangular(L)), backend="clarabel").table
    assert np.max(np.abs(t["min"])) <= EXACT_TOL
    assert np.max(np.abs(t["max"] - L)) <= EXACT_TOL


@pytest.mark.parametrize("L", [4, 6, 9])
def test_triangular_lattice_force_space_is_N_minus_1(L):
    fs = force_space(build_model(triangular(L)))
    assert fs.n_w == L * L - 1
    assert fs.n_w_counting == pytest.approx(L * L)
    assert fs.implicit_zero_contacts == ()


def test_square_lattice_lines_carry_the_load():
    # force balance makes every bond of a lattice line carry the same force; the line forces of each
    # family are free up to their sum: N_w = 2L - 2, each contact from 0 to L
    L = 5
    model = build_model(square(L))
    assert force_space(model).n_w == 2 * L - 2
    t = bounds(model).table
    assert np.max(np.abs(t["min"])) <= EXACT_TOL
    assert np.max(np.abs(t["max"] - L)) <= EXACT_TOL


def test_simple_cubic_force_space():
    L = 3
    assert force_space(build_model(simple_cubic(L))).n_w == 3 * (L * L - 1)


@pytest.mark.parametrize("tau", [1.001, 1.2])
def test_frictionless_lattice_cannot_carry_tau_above_1(tau):
    model = build_model(triangular(6), stress=[1.0, 1.0, tau])
    with pytest.raises(InfeasibleError):
        bounds(model)


@pytest.mark.parametrize("opening", [40.0, 60.0, 90.0, 120.0, 150.0])
@pytest.mark.parametrize("mu", [0.0, 0.1, 0.3, 0.6])
@pytest.mark.parametrize("exact", [True, False])
def test_groove_matches_closed_form(opening, mu, exact):
    weight = 2.5
    exact = groove_bounds(opening, weight, mu)
    result = bounds(build_model(groove(opening, weight), mu=mu), exact=exact, backend="highs" if exact else None)
    t = result.table
    keys = {(0, "n"): "fn_left", (1, "n"): "fn_right", (0, "t"): "ft_left", (1, "t"): "ft_right"}
    for (contact, comp), name in keys.items():
        if (contact, comp) not in t.index:
            assert mu == 0 and comp == "t"
            continue
        lo, hi = exact[name]
        row = t.loc[(contact, comp)]
        for got, want in ((row["min"], lo), (row["max"], hi)):
            if np.isinf(want):
                assert got == want
            else:
                assert got == pytest.approx(want, abs=1e-7 * weight)


def test_groove_closed_form_independent_derivation():
    # at the extreme F_min the tangential forces sit on the Coulomb limit: check balance by hand
    opening, weight, mu = 70.0, 1.0, 0.25
    a = np.radians(opening) / 2
    f_min, _ = groove_bounds(opening, weight, mu)["fn_left"]
    ft = mu * f_min
    y_balance = 2 * f_min * np.sin(a) + 2 * ft * np.cos(a)
    assert y_balance == pytest.approx(weight)


def test_groove_self_locking_wedge_is_unbounded():
    # mu >= tan(alpha): the ball can be wedged arbitrarily hard
    result = bounds(build_model(groove(60.0), mu=0.8), exact=True, backend="highs")
    t = result.table
    assert np.isinf(t.loc[(0, "n"), "max"]) and t.loc[(0, "n"), "status"] == "unbounded"
    assert np.isnan(t.loc[(0, "n"), "eta"]) and result.status == "unbounded"
