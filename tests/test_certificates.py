"""Certified intervals from approximate primal/dual points against exact references.

References: the triangular lattice (max fn = L exactly, <f> = 1) and the ball in a groove
(closed form :func:`fneopt.scenes.groove.groove_bounds`). Exact multipliers come from HiGHS
through scipy's ``linprog`` (its marginals); the noisy ones are those plus seeded Gaussian noise.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog

from fneopt.model import ConeApproximation, build_model
from fneopt.scenes import triangular
from fneopt.scenes.groove import groove, groove_bounds
from fneopt.scenes.jammed import jammed
from fneopt.solve.duality import dual_infeasibility, upper_bound, variable_box
from fneopt.sweep.repair import Certifier, interior_point, repair

#: an exact primal/dual pair must give an interval this tight (scaled units, i.e. relative to <f>)
CERT_TOL = 1e-9


def exact_max(model, c):
    """max c x by HiGHS (linprog): value, vertex x, equality multipliers y and inequality multipliers z >= 0."""
    bounds = [(lo if np.isfinite(lo) else None, hi if np.isfinite(hi) else None) for lo, hi in zip(model.lb, model.ub)]
    kw = dict(A_ub=model.G, b_ub=model.h) if model.G.shape[0] else {}
    res = linprog(-c, A_eq=model.A_eq, b_eq=model.b_eq, bounds=bounds, method="highs", **kw)
    assert res.status == 0
    z = -res.ineqlin.marginals if model.G.shape[0] else None
    return -res.fun, res.x, -res.eqlin.marginals, z


@pytest.fixture(scope="module")
def lattice():
    L = 6
    model = build_model(triangular(L))
    return L, model, Certifier(model)


def test_box_of_the_lattice_is_the_trace_bound(lattice):
    L, model, cert = lattice
    box = variable_box(model)
    assert box.finite and "trace" in box.source
    # sum_c fn_c |r_c| = V tr(sigma) with |r| = 1 and <f> = 1: fn <= M = 3 L^2
    np.testing.assert_allclose(box.fn_max, 3 * L * L, rtol=1e-12)
    assert np.all(box.lower[: model.n_contacts] == 0)


def test_exact_pair_shrinks_to_L(lattice):
    L, model, cert = lattice
    for k in (0, 7, model.n_contacts - 1):
        c = np.zeros(model.n_vars)
        c[k] = 1.0
        value, x, y, _ = exact_max(model, c)
        assert value == pytest.approx(L, abs=1e-9)
        ub = cert.upper_bound(c, y)
        lb = float(c @ cert.repair(x).x)
        assert lb <= L + 1e-12 and ub >= L - 1e-12
        assert ub - lb < CERT_TOL


def test_noisy_inputs_still_contain_L(lattice, rng):
    L, model, cert = lattice
    c = np.zeros(model.n_vars)
    c[3] = 1.0
    _, x, y, _ = exact_max(model, c)
    for noise in (1e-6, 1e-3, 1e-1):
        xn = x + noise * rng.standard_normal(x.shape)
        yn = y + noise * rng.standard_normal(y.shape)
        rep = cert.repair(xn)
        assert rep.residuals.max <= 1e-9
        lb, ub = float(c @ rep.x), cert.upper_bound(c, yn)
        assert lb <= L + 1e-12 and ub >= L - 1e-12
        assert ub - lb > 0


def test_several_objectives_at_once(lattice, rng):
    L, model, cert = lattice
    cols = [0, 5, 9]
    C = sp.csr_matrix((np.ones(3), (np.arange(3), cols)), shape=(3, model.n_vars))
    Y = np.array([exact_max(model, C[k].toarray().ravel())[2] for k in range(3)])
    noisy = Y + 1e-4 * rng.standard_normal(Y.shape)
    both = upper_bound(model, C, noisy, None, cert.box)
    one = [upper_bound(model, C[k].toarray().ravel(), noisy[k], None, cert.box) for k in range(3)]
    np.testing.assert_allclose(both, one, rtol=1e-14)
    assert np.all(both >= L - 1e-12)
    # a batch of points is repaired at once
    reps = cert.repair(np.tile(cert.interior.x, (2, 1)) + 1e-3 * rng.standard_normal((2, model.n_vars)))
    assert len(reps) == 2 and all(r.residuals.max <= 1e-9 for r in reps)


def test_frictional_jammed_exact_and_noisy(rng):
    model = build_model(jammed(40, 2, pressure=1e-2, seed=3), mu=0.5)
    cert = Certifier(model)
    m = model.n_contacts
    for col, sense in ((0, 1.0), (m + 2, 1.0), (m + 2, -1.0)):
        c = np.zeros(model.n_vars)
        c[col] = sense
        value, x, y, z = exact_max(model, c)
        assert cert.upper_bound(c, y, z) - value < CERT_TOL
        assert value - float(c @ cert.repair(x).x) < CERT_TOL
        for noise in (1e-5, 1e-2):
            ub = cert.upper_bound(c, y + noise * rng.standard_normal(y.shape), z + noise * rng.standard_normal(z.shape))
            lb = float(c @ cert.repair(x + noise * rng.standard_normal(x.shape)).x)
            assert lb <= value + 1e-12 and ub >= value - 1e-12


@pytest.mark.parametrize("opening, mu", [(90.0, 0.3), (60.0, 0.2), (120.0, 0.0)])
def test_groove_closed_form(opening, mu, rng):
    net = groove(opening, 2.0)
    model = build_model(net, mu=mu)
    box = variable_box(model)
    assert not box.finite and "open boundaries" in box.source
    exact = groove_bounds(opening, 2.0, mu)
    interior = interior_point(model)
    m = model.n_contacts
    k = list(model.network.contact_id).index(0)  # left wall
    for col, (lo, hi) in ((k, exact["fn_left"]),) + (((m + k, exact["ft_left"]),) if mu else ()):
        for sense, ref in ((1.0, hi), (-1.0, -lo)):
            c = np.zeros(model.n_vars)
            c[col] = sense * model.force_scale  # c x in force units
            value, x, y, z = exact_max(model, c)
            assert value == pytest.approx(ref, abs=1e-9)
            ub = upper_bound(model, c, y, z, box)
            lb = float(c @ repair(model, x, interior).x)
            assert lb <= ref + 1e-12 and ub >= ref - 1e-12 and ub - lb < CERT_TOL
            # noisy multipliers: no box, so a wrong-sign reduced cost cannot be paid for: the bound is finite
            # exactly when no contact has one (then it must hold), infinite otherwise (a finite one would be a guess)
            yn = y + 1e-3 * rng.standard_normal(y.shape)
            zn = None if z is None else z + 1e-3 * rng.standard_normal(z.shape)
            ubn = upper_bound(model, c, yn, zn, box)
            lbn = float(c @ repair(model, x + 1e-3 * rng.standard_normal(x.shape), interior).x)
            wrong_sign = min(dual_infeasibility(model, c, yn), dual_infeasibility(model, c, yn, zn))
            assert lbn <= ref + 1e-12
            assert np.isfinite(ubn) == (wrong_sign <= 1e-12)
            assert not np.isfinite(ubn) or ubn >= ref - 1e-12


def test_cone_and_pyramid_models(rng):
    net = jammed(30, 3, pressure=1e-2, seed=2)
    for cone in (ConeApproximation(), ConeApproximation("inscribed", 8)):
        model = build_model(net, mu=0.5, cone=cone)
        cert = Certifier(model)
        c = np.zeros(model.n_vars)
        c[model.n_contacts + 1] = 1.0  # ft1 of contact 1
        pt = cert.repair(cert.interior.x + 1e-2 * rng.standard_normal(model.n_vars))
        assert pt.residuals.max <= 1e-9 and pt.residuals.cone <= 1e-9
        lb = float(c @ pt.x)
        # any y bounds the max: here y = 0 gives the box bound mu' * U_c
        ub = cert.upper_bound(c, np.zeros(model.A_eq.shape[0]))
        assert lb <= ub <= cert.box.upper[model.n_contacts + 1] * (1 + 1e-12)
