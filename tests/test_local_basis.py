"""The local (sparse) basis of the affine hull and the coordinate walk along it."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from scipy import stats

from fneopt.errors import ModelError
from fneopt.model import build_model
from fneopt.polytope import affine_hull, find_implicit_equalities, hull_equalities, linear_form
from fneopt.sampling.diagnostics import MixingWarning
from fneopt.sampling.local_basis import LOCAL_RESIDUAL, local_null_basis, reduce_local
from fneopt.sampling.sampler import sample
from fneopt.scenes.jammed import jammed
from fneopt.solve import ConicProblem

#: every draw satisfies the constraints to this (scaled variables, absolute)
SAMPLE_TOL = 1e-9
#: KS tests: family-wise significance, split over the marginals tested (Bonferroni)
KS_ALPHA = 0.01
#: two samplers of the same set agree on a per-contact mean / standard deviation within this many standard errors
AGREE_SE = 5.0


def _quiet(target, n=None, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MixingWarning)
        return sample(target, n, **options)



def _projector_gap(B1: np.ndarray, B2: np.ndarray) -> float:
    """Largest principal-angle sine between the column spaces of two bases."""
    Q1 = np.linalg.qr(B1)[0]
    Q2 = np.linalg.qr(B2)[0]
    return float(np.linalg.norm(Q1 - Q2 @ (Q2.T @ Q1), 2))


@pytest.mark.parametrize("mu", [None, 0.5])
def test_local_basis_spans_the_hull_null_space(mu):
    model = build_model(jammed(300, 2, pressure=1e-2, seed=3), mu=mu)
    form = linear_form(model)
    eqs = hull_equalities(form, find_implicit_equalities(form))
    lb = local_null_basis(eqs.A_hull)
    _, dense = affine_hull(eqs.A_hull, eqs.b_hull, np.zeros(form.n_vars), method="dense")
    assert lb.dim == dense.shape[1]
    assert lb.residual <= LOCAL_RESIDUAL
    assert _projector_gap(lb.basis.toarray(), dense) < 1e-8
    assert np.isfinite(lb.condition) and lb.condition < 1e4
    # local states are supported in one window: far fewer entries than a dense column
    if lb.local:
        assert np.median(lb.support[:lb.local]) < 0.5 * form.n_vars


def test_local_basis_of_a_hyperstatic_packing_is_mostly_local():
    model = build_model(jammed(300, 2, pressure=1e-2, seed=3), mu=0.5)
    poly = reduce_local(model)
    info = poly.local.as_dict()
    assert info["local"] >= 0.7 * info["dimension"]
    sup = poly.local.support[:poly.local.local]
    assert np.median(sup) <= 200, np.median(sup)


def test_dependent_and_zero_rows_are_allowed():
    rng = np.random.default_rng(0)
    A = sp.random(30, 80, density=0.08, random_state=1, format="csr")
    A = sp.vstack([A, A[:5] * 2.0, sp.csr_matrix((3, 80))], format="csr")
    lb = local_null_basis(A)
    _, dense = affine_hull(A, np.zeros(A.shape[0]), rng.standard_normal(80), method="dense")
    assert lb.dim == dense.shape[1] == 80 - np.linalg.matrix_rank(A.toarray())
    assert _projector_gap(lb.basis.toarray(), dense) < 1e-8


def test_more_rows_than_variables():
    """A tall system (rows > variables, many dependent) gets the null dimension ``n - rank``."""
    rng = np.random.default_rng(2)
    A = sp.random(20, 40, density=0.15, random_state=3, format="csr")
    A = sp.vstack([A, sp.csr_matrix(rng.standard_normal((30, 20)) @ A.toarray())], format="csr")   # 50 x 40
    assert A.shape[0] > A.shape[1]
    lb = local_null_basis(A)
    assert lb.dim == 40 - np.linalg.matrix_rank(A.toarray())
    _, dense = affine_hull(A, np.zeros(A.shape[0]), rng.standard_normal(40), method="dense")
    assert _projector_gap(lb.basis.toarray(), dense) < 1e-8


def test_columns_off_the_null_space_by_more_than_the_check_are_polished():
    """A state left ~1e-9 off null(A) (a nearly singular window) is projected back, not refused."""
    from fneopt.polytope import RowSpace
    from fneopt.sampling.local_basis import _polish, _unit_columns

    model = build_model(jammed(100, 2, pressure=1e-2, seed=3), mu=0.5)
    form = linear_form(model)
    eqs = hull_equalities(form, find_implicit_equalities(form))
    rows = RowSpace(eqs.A_hull, eqs.b_hull)
    lb = local_null_basis(eqs.A_hull, rows=rows)
    B = lb.basis.tolil()
    B[0, 3] = B[0, 3] + 1e-8                     # column 3 now leaves ~1e-8 of some unit row
    B = _unit_columns(B.tocsc())
    assert np.abs((rows.As @ B).toarray()).max() > LOCAL_RESIDUAL
    polished = _polish(B, rows.As, rows)
    assert np.abs((rows.As @ polished).toarray()).max() <= LOCAL_RESIDUAL
    assert (polished[:, :3] != lb.basis[:, :3]).nnz == 0            # the others are untouched
    _, dense = affine_hull(eqs.A_hull, eqs.b_hull, np.zeros(form.n_vars), method="dense")
    assert _projector_gap(polished.toarray(), dense) < 1e-8


def test_local_walk_on_a_lattice_with_more_hull_rows_than_variables():
    """triangular(4) under a uniaxial stress: 48 variables, 51 hull rows; the local walk samples it."""
    from fneopt.scenes.lattices import triangular

    model = build_model(triangular(4), mu=None, stress=np.array([[1.0, 0.0], [0.0, 0.0]]))
    local = reduce_local(model)
    form = linear_form(model)
    eqs = hull_equalities(form, find_implicit_equalities(form))
    assert eqs.A_hull.shape[0] > eqs.A_hull.shape[1]
    _, dense = affine_hull(eqs.A_hull, eqs.b_hull, np.zeros(form.n_vars), method="dense")
    assert local.dim == dense.shape[1] == 3
    run = _quiet(model, 400, seed=1, method="local")
    assert run.max_violation()["equality"] < SAMPLE_TOL


def _moments_agree(a, b) -> None:
    """Per-variable means and standard deviations of two runs within AGREE_SE standard errors (ESS-based)."""
    xa, xb = a.x, b.x
    ea, eb = a.diagnostics.ess, b.diagnostics.ess
    sa, sb = xa.std(axis=0), xb.std(axis=0)
    live = (sa > 1e-9) & (sb > 1e-9) & np.isfinite(ea) & np.isfinite(eb)
    se_mean = np.sqrt(sa ** 2 / ea + sb ** 2 / eb)
    z_mean = np.abs(xa.mean(axis=0) - xb.mean(axis=0))[live] / se_mean[live]
    # the standard deviation's standard error, about sd / sqrt(2 ESS) for near-normal marginals
    se_sd = np.sqrt(sa ** 2 / (2 * ea) + sb ** 2 / (2 * eb))
    z_sd = np.abs(sa - sb)[live] / se_sd[live]
    assert z_mean.max() < AGREE_SE, f"means differ by {z_mean.max():.1f} standard errors"
    assert z_sd.max() < AGREE_SE, f"standard deviations differ by {z_sd.max():.1f} standard errors"


@pytest.mark.parametrize("mu", [None, 0.5], ids=["frictionless", "mu=0.5"])
def test_local_and_dense_walks_agree_on_a_100_disk_packing(mu):
    model = build_model(jammed(100, 2, pressure=1e-2, seed=3), mu=mu)
    local = _quiet(model, seed=1, ess=100, method="local")
    dense = _quiet(model, seed=2, ess=100, method="dense")
    assert local.summary()["method"] == "local" and dense.summary()["method"] == "dense"
    assert local.diagnostics.min_ess >= 100 and dense.diagnostics.min_ess >= 100
    _moments_agree(local, dense)


@pytest.mark.slow
@pytest.mark.parametrize("mu", [None, 0.5], ids=["frictionless", "mu=0.5"])
def test_local_and_dense_walks_agree_on_a_300_disk_packing(mu):
    model = build_model(jammed(300, 2, pressure=1e-2, seed=3), mu=mu)
    local = _quiet(model, seed=1, ess=200, method="local")
    dense = _quiet(model, seed=2, ess=200, method="dense")
    assert local.diagnostics.min_ess >= 200 and dense.diagnostics.min_ess >= 200
    _moments_agree(local, dense)


def test_local_draws_balance_and_lie_inside_certified_bounds():
    from fneopt.sweep import bounds as certified

    model = build_model(jammed(300, 2, pressure=1e-2, seed=3), mu=0.5)
    res = _quiet(model, 2000, seed=4, method="local")
    viol = res.max_violation()
    assert max(viol.values()) <= SAMPLE_TOL
    fn, ft = res.fn(), res.ft()
    ids = np.random.default_rng(5).choice(model.network.contact_id, 50, replace=False)
    result = certified(model, contacts=ids)
    assert result.status == "certified"
    bounds = result.table
    slack = 1e-6 * float(np.mean(fn[:, model.network.contact_id]))
    for cid in ids:
        lo, hi = bounds.loc[(int(cid), "n"), ["min", "max"]]
        assert fn[:, cid].min() >= lo - slack and fn[:, cid].max() <= hi + slack
        lo, hi = bounds.loc[(int(cid), "t"), ["min", "max"]]
        assert ft[:, cid, 0].min() >= lo - slack and ft[:, cid, 0].max() <= hi + slack


@pytest.mark.parametrize("overrelax", [0, 16])
def test_simplex_marginals_are_beta_with_the_local_basis(overrelax):
    n = 8
    simplex = ConicProblem.from_arrays(A_eq=np.ones((1, n)), b_eq=[1.0], lb=np.zeros(n))
    # thinned past an overrelaxation cycle (16 sweeps of 7 axes): draws about independent (the ESS is checked)
    res = sample(simplex, 2000, seed=20250, chains=4, thin=480, method="local", overrelax=overrelax)
    assert res.summary()["method"] == "local" and res.overrelax == overrelax
    assert res.diagnostics.min_ess > 0.5 * 2000
    assert res.poly.local.local == n - 1      # differences of two coordinates, all local
    for k in range(n):
        p = stats.kstest(res.x[:, k], stats.beta(1, n - 1).cdf).pvalue
        assert p > KS_ALPHA / n, f"marginal {k}: KS p = {p:.2e}"


def test_local_walk_on_cones_agrees_with_the_dense_walk():
    model = build_model(jammed(12, 3, pressure=1e-2, seed=2), mu=0.5)
    local = _quiet(model, seed=1, ess=100, method="local")
    dense = _quiet(model, seed=2, ess=100, method="dense")
    assert local.max_violation()["cone"] <= SAMPLE_TOL
    _moments_agree(local, dense)


def test_cone_marginals_are_exact_with_the_local_walk():
    # uniform in the solid cone ||x_t|| <= mu x0 <= mu: x0 ~ Beta(3, 1), (|x_t| / (mu x0))^2 ~ U(0, 1)
    mu = 0.7
    cone = ConicProblem(A_eq=sp.csr_matrix((0, 3)), b_eq=np.zeros(0), G=sp.csr_matrix((0, 3)), h=np.zeros(0),
                        lb=np.full(3, -np.inf), ub=np.array([1.0, np.inf, np.inf]),
                        soc_normal=np.array([0]), soc_tangent=np.array([[1, 2]]), mu=mu)
    res = sample(cone, 2000, seed=5, chains=4, thin=48, method="local")
    assert res.summary()["method"] == "local"
    assert stats.kstest(res.x[:, 0], stats.beta(3, 1).cdf).pvalue > KS_ALPHA / 2
    radial = (np.linalg.norm(res.x[:, 1:], axis=1) / (mu * res.x[:, 0])) ** 2
    assert stats.kstest(radial, stats.uniform.cdf).pvalue > KS_ALPHA / 2
    assert res.max_violation()["cone"] <= SAMPLE_TOL


def test_local_method_refuses_dense_only_options():
    simplex = ConicProblem.from_arrays(A_eq=np.ones((1, 4)), b_eq=[1.0], lb=np.zeros(4))
    with pytest.raises(ModelError, match="method 'local'"):
        sample(simplex, 10, seed=1, method="local", rounding="dikin")
    with pytest.raises(ModelError, match="method 'local'"):
        sample(simplex, 10, seed=1, method="local", direction="random")
    with pytest.raises(ModelError, match="method must be"):
        sample(simplex, 10, seed=1, method="sparse")


def test_auto_method_rule(monkeypatch):
    from fneopt.sampling import sampler
    from fneopt.sampling.sampler import LOCAL_FROM_VARIABLES, choose_method, predicted_gram_bytes

    big2d = build_model(jammed(300, 2, pressure=1e-2, seed=3), mu=0.5)
    small = build_model(jammed(100, 2, pressure=1e-2, seed=3))
    cones = build_model(jammed(200, 3, pressure=1e-2, seed=2), mu=0.5)
    assert big2d.n_vars >= LOCAL_FROM_VARIABLES > small.n_vars and cones.n_vars >= LOCAL_FROM_VARIABLES
    # the billiard walk (rounding while sampling) whenever its Gram matrix fits, cones included
    for target in (big2d, small, cones):
        assert choose_method(target, "auto", "auto", "coordinate") == "billiard"
    assert choose_method(big2d, "auto", "dikin", "coordinate") == "dense"     # a rounding asked for
    assert choose_method(big2d, "auto", "auto", "random") == "dense"
    assert choose_method(cones, "local", "auto", "coordinate") == "local"
    with pytest.raises(ModelError, match="billiard"):
        choose_method(big2d, "billiard", "dikin", "coordinate")
    # beyond the Gram limit: the local basis from LOCAL_FROM_VARIABLES variables on (no cones), else dense
    monkeypatch.setattr(sampler, "GRAM_LIMIT_BYTES", 0.5 * predicted_gram_bytes(small))
    assert choose_method(big2d, "auto", "auto", "coordinate") == "local"
    assert choose_method(small, "auto", "auto", "coordinate") == "dense"
    assert choose_method(cones, "auto", "auto", "coordinate") == "dense"
