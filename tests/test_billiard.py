"""The billiard walk with rounding while sampling (the default walk): exact marginals, agreement with
hit-and-run, balance of every draw, units, and a stopping rule that overrelaxation cannot fool."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from scipy import stats
from test_local_basis import AGREE_SE, _moments_agree

from fneopt.model import build_model
from fneopt.network import Network
from fneopt.polytope import reduce
from fneopt.sampling.billiard import BilliardWalk
from fneopt.sampling.diagnostics import MixingWarning
from fneopt.sampling.sampler import sample
from fneopt.scenes.jammed import jammed
from fneopt.solve import ConicProblem

#: every draw satisfies the constraints to this (scaled variables, absolute)
SAMPLE_TOL = 1e-9
#: KS tests: family-wise significance, split over the marginals tested (Bonferroni)
KS_ALPHA = 0.01
#: variance of a Uniform(0, 1) marginal and the variance of its squared deviation, E(x - 1/2)^4 - (1/12)^2
CUBE_VAR = 1.0 / 12.0
CUBE_VAR_OF_SQ = 1.0 / 80.0 - 1.0 / 144.0


def _quiet(target, n=None, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MixingWarning)
        return sample(target, n, **options)


def simplex(n: int) -> ConicProblem:
    return ConicProblem.from_arrays(A_eq=np.ones((1, n)), b_eq=[1.0], lb=np.zeros(n))


def cube(n: int) -> ConicProblem:
    return ConicProblem.from_arrays(A_eq=np.zeros((0, n)), b_eq=np.zeros(0), lb=np.zeros(n), ub=np.ones(n))


def single_cone(mu: float) -> ConicProblem:
    return ConicProblem(A_eq=sp.csr_matrix((0, 3)), b_eq=np.zeros(0), G=sp.csr_matrix((0, 3)), h=np.zeros(0),
                        lb=np.full(3, -np.inf), ub=np.array([1.0, np.inf, np.inf]),
                        soc_normal=np.array([0]), soc_tangent=np.array([[1, 2]]), mu=mu)


@pytest.mark.parametrize("n", [3, 8])
def test_simplex_marginals_are_beta(n):
    res = sample(simplex(n), 2000, seed=40 + n, chains=4, thin=3, method="billiard")
    assert res.summary()["method"] == "billiard"
    assert res.diagnostics.min_ess > 0.5 * 2000
    for k in range(n):
        p = stats.kstest(res.x[:, k], stats.beta(1, n - 1).cdf).pvalue
        assert p > KS_ALPHA / n, f"marginal {k}: KS p = {p:.2e}"


def test_cone_marginals_are_exact():
    # uniform in ||x_t|| <= mu x0 <= mu: x0 ~ Beta(3, 1) and (|x_t| / (mu x0))^2 ~ Uniform(0, 1); every
    # reflection off the curved surface is a cone reflection of the kernel
    mu = 0.7
    res = sample(single_cone(mu), 3000, seed=5, chains=4, thin=3, method="billiard")
    assert res.walk["reflections_per_trajectory"] > 1
    assert stats.kstest(res.x[:, 0], stats.beta(3, 1).cdf).pvalue > KS_ALPHA / 2
    radial = (np.linalg.norm(res.x[:, 1:], axis=1) / (mu * res.x[:, 0])) ** 2
    assert stats.kstest(radial, "uniform").pvalue > KS_ALPHA / 2
    assert np.all(np.linalg.norm(res.x[:, 1:], axis=1) <= mu * res.x[:, 0] * (1 + 1e-12))


def test_a_trajectory_keeps_every_point_inside_and_rejects_past_its_reflection_cap():
    poly = reduce(simplex(6))
    walk = BilliardWalk(poly, length=50.0, max_reflections=3)    # long runs: most meet more than 3 facets
    state = walk.start(np.zeros((2, poly.dim)))
    draws = walk.run(state, 200, 1, np.random.default_rng(1))
    assert state.counts[:, 2].sum() > 0                          # rejected trajectories stay put
    x = poly.to_full(draws.reshape(-1, poly.dim))
    assert x.min() >= -SAMPLE_TOL and np.abs(x.sum(axis=1) - 1).max() < SAMPLE_TOL


@pytest.mark.parametrize("mu", [None, 0.5], ids=["frictionless", "mu=0.5"])
def test_billiard_agrees_with_hit_and_run_on_a_100_disk_packing(mu):
    model = build_model(jammed(100, 2, pressure=1e-2, seed=3), mu=mu)
    billiard = _quiet(model, seed=1, ess=200)
    dense = _quiet(model, seed=2, ess=200, method="dense")
    assert billiard.summary()["method"] == "billiard"
    assert billiard.diagnostics.min_ess >= 200 and dense.diagnostics.min_ess >= 200
    _moments_agree(billiard, dense)
    assert max(billiard.max_violation().values()) < SAMPLE_TOL


@pytest.mark.slow
@pytest.mark.parametrize("mu", [None, 0.5], ids=["frictionless", "mu=0.5"])
def test_billiard_agrees_with_the_local_walk_on_a_300_disk_packing(mu):
    model = build_model(jammed(300, 2, pressure=1e-2, seed=3), mu=mu)
    billiard = _quiet(model, seed=1, ess=200)
    local = _quiet(model, seed=2, ess=200, method="local")
    _moments_agree(billiard, local)


def test_billiard_on_a_near_isostatic_packing_agrees_with_hit_and_run():
    """A packing compressed only just past jamming (pressure 1e-3) with little friction: a thin polytope
    (Coulomb slabs ~mu fn wide) where the unrounded walks crawl; billiard against Dikin-rounded hit-and-run."""
    model = build_model(jammed(100, 2, pressure=1e-3, seed=5), mu=0.01)    # D = 110, Chebyshev radius 8e-4 <f>
    billiard = _quiet(model, seed=3, ess=200)
    dense = _quiet(model, seed=4, ess=200, method="dense", rounding="dikin")
    assert billiard.diagnostics.max_rhat < 1.01
    _moments_agree(billiard, dense)


def test_3d_cones_agree_with_hit_and_run():
    model = build_model(jammed(40, 3, pressure=1e-2, seed=2), mu=0.5)
    billiard = _quiet(model, seed=5, ess=200)
    dense = _quiet(model, seed=6, ess=200, method="dense")
    assert billiard.summary()["method"] == "billiard" and len(billiard.poly.cones) > 0
    _moments_agree(billiard, dense)
    assert max(billiard.max_violation().values()) < SAMPLE_TOL


def test_statistics_do_not_depend_on_units():
    """Lengths x 1e-3 and forces x 1e-2: the same polytope in scaled variables, statistics scaled by 1e-2."""
    net = jammed(100, 2, pressure=1e-2, seed=3)
    small = Network.from_arrays(net.position * 1e-3, net.radius * 1e-3, net.i, net.j, box=net.box * 1e-3,
                                branch=net.branch * 1e-3, normal=net.normal)
    # pressure is force / length^(d-1) in 2D: forces x 1e-2 with lengths x 1e-3 is pressure x 10
    ma, mb = build_model(net, mu=0.5, pressure=1e-2), build_model(small, mu=0.5, pressure=1e-2 * 1e-2 / 1e-3)
    a, b = _quiet(ma, seed=9, ess=200), _quiet(mb, seed=10, ess=200)
    assert mb.force_scale == pytest.approx(1e-2 * ma.force_scale, rel=1e-12)
    assert a.poly.dim == b.poly.dim and a.diagnostics.min_ess >= 200 and b.diagnostics.min_ess >= 200
    _moments_agree(a, b)                     # scaled variables x = f / force_scale
    fa, fb = a.load_bearing_forces(np.float64)[0], b.load_bearing_forces(np.float64)[0]
    se = np.sqrt(fa.var(axis=0) / a.diagnostics.ess[:fa.shape[1]])
    live = se > 0
    assert np.max(np.abs(fb.mean(axis=0) / 1e-2 - fa.mean(axis=0))[live] / (np.sqrt(2) * se[live])) < AGREE_SE


@pytest.mark.parametrize("method", ["local", "billiard"])
def test_the_stopping_rule_on_the_cube_matches_the_variance_errors(method):
    """On the unit cube the overrelaxed local walk's bulk ESS can exceed the draws while the variance is
    off; the stopping rule takes the smaller of the bulk and folded ESS, so the ESS it claims bounds the
    error of every variance: rms z-score of the variances about 1 (ESS-based standard errors)."""
    n = 10
    options = {"overrelax": 16} if method == "local" else {}
    res = _quiet(cube(n), seed=3, ess=400, method=method, **options)
    d = res.diagnostics
    assert d.min_ess >= 400 and d.max_rhat < 1.01
    claimed = np.minimum(d.ess, d.ess_folded)
    z = (res.x.var(axis=0) - CUBE_VAR) / np.sqrt(CUBE_VAR_OF_SQ / claimed)
    assert np.sqrt(np.mean(z ** 2)) < 2.5, z


@pytest.mark.parametrize("mu", [1e-7, 1e-3])
def test_tiny_friction_is_walked_in_friction_scaled_coordinates(mu):
    """Coulomb slabs ~mu fn wide (condition ~1/mu^2 in hull coordinates): the walk runs in coordinates of
    ft / mu, mixes, and every draw keeps |ft| <= mu fn relative to mu fn itself."""
    model = build_model(jammed(60, 2, pressure=1e-2, seed=2), mu=mu)
    res = _quiet(model, seed=1, ess=100)
    assert res.rounding_choice["coordinates"].startswith("friction-scaled")
    assert res.diagnostics.min_ess >= 100 and res.diagnostics.max_rhat < 1.01
    fn, ft = res.load_bearing_forces(np.float64)
    ratio = np.abs(ft[..., 0]) / (mu * fn)
    assert np.nanmax(ratio) <= 1 + 1e-6
    assert np.nanmean(ratio) > 0.1               # the slabs are explored, not collapsed onto ft = 0
    assert res.max_violation()["equality"] < SAMPLE_TOL


def test_the_local_walk_overrelaxes_only_where_the_folded_ess_gains():
    """On the cube two reflecting sweeps undo each other (antithetic draws): the default pilot sees the
    folded ESS drop and walks plainly."""
    res = _quiet(cube(10), seed=3, ess=200, method="local")
    pilot = res.rounding_choice["overrelax_pilot"]
    assert res.overrelax == 0 == pilot["chosen"]
    assert pilot["median_folded_ess_overrelax_16"] < pilot["median_folded_ess_overrelax_0"]


def test_a_time_limit_spent_in_the_phases_adds_no_round():
    """Where adapting used the time limit, the run returns the frozen walk's own draws (the last phase's)
    instead of starting a round past the limit; the phases never start one that would end after it."""
    model = build_model(jammed(60, 2, pressure=1e-2, seed=2), mu=0.3)
    res = _quiet(model, seed=1, ess=1e6, time_limit=1e-3)
    phases = res.rounding_choice["phases"]
    assert len(phases) == 1 and res.rounding_choice["stop"] == "time"
    assert res.steps == phases[0]["trajectories"]
    assert res.w.shape[0] == res.n_chains * phases[0]["trajectories"]


def test_the_phases_start_at_the_analytic_centre():
    """The first phase's Dikin map is taken where the barrier is smallest: its gradient vanishes there and
    the cones are far wider open than at the Chebyshev centre (which sits at the inradius from many)."""
    from fneopt.center import chebyshev_center
    from fneopt.sampling.phases import analytic_start, friction_coordinates
    from fneopt.sampling.rounding import _barrier

    model = build_model(jammed(40, 3, pressure=1e-2, seed=3), mu=1e-3)
    poly = reduce(model)
    w_cheb = chebyshev_center(model, reduced=poly).w
    poly, M = friction_coordinates(poly)
    w_cheb = np.linalg.solve(M, w_cheb)
    w_ac, hess_ac = analytic_start(poly, w_cheb)
    _, grad, hess = _barrier(poly, w_ac)
    assert np.allclose(hess_ac, hess, rtol=1e-12, atol=0)              # the Hessian handed on is the centre's
    assert float(grad @ np.linalg.solve(hess, grad)) < 1e-6            # Newton decrement at the centre

    def margins(w):
        xn = poly.xn0 + poly.Bn @ w
        return (poly.mu * xn - np.linalg.norm(poly.xt0 + poly.Bt @ w, axis=1)) / (poly.mu * xn)

    assert np.median(margins(w_ac)) > 5 * np.median(margins(w_cheb))
    res = _quiet(model, seed=2, ess=50)
    assert res.rounding_choice["start"] == "analytic centre"
    given = _quiet(model, seed=2, ess=50, start=res.x[:4])
    assert given.rounding_choice["start"] == "the given start points"
