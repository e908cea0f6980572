"""The flat-measure sampler: exact marginals, constraints, diagnostics, statistics and the CLI."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from scipy import stats

from fneopt.center import chebyshev_center
from fneopt.cli import main
from fneopt.errors import ModelError, SolverError
from fneopt.model import build_model
from fneopt.network import Network
from fneopt.sampling import statistics as st
from fneopt.sampling.diagnostics import MixingWarning, diagnose, ess_bulk, ess_mean, rhat
from fneopt.sampling.hit_and_run import cone_chord
from fneopt.sampling.sampler import sample
from fneopt.scenes import fcc, groove, triangular
from fneopt.solve import ConicProblem, Status
from fneopt.space import implicit_zero_contacts

#: every draw satisfies the constraints to this (scaled variables, absolute)
SAMPLE_TOL = 1e-9
#: KS tests: family-wise significance, split over the marginals tested (Bonferroni)
KS_ALPHA = 0.01
#: compiled and numpy walks from the same state and random numbers, over a short run (the walk
#: amplifies rounding differences exponentially, by ~1e2 per 100 steps on the fcc cone set)
ENGINE_TOL = 1e-9


def simplex(n: int) -> ConicProblem:
    return ConicProblem.from_arrays(A_eq=np.ones((1, n)), b_eq=[1.0], lb=np.zeros(n))


def single_cone(mu: float) -> ConicProblem:
    return ConicProblem(A_eq=sp.csr_matrix((0, 3)), b_eq=np.zeros(0), G=sp.csr_matrix((0, 3)), h=np.zeros(0),
                        lb=np.full(3, -np.inf), ub=np.array([1.0, np.inf, np.inf]),
                        soc_normal=np.array([0]), soc_tangent=np.array([[1, 2]]), mu=mu)


def quiet_sample(target, n, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MixingWarning)
        return sample(target, n, **options)


# ---------------------------------------------------------------------------- exact distributions
@pytest.mark.parametrize("direction", ["coordinate", "random"])
@pytest.mark.parametrize("n", [3, 8])
def test_simplex_marginals_are_beta_1_n_minus_1(n, direction):
    # thinned to about one effective sample per draw (the ESS is checked), fixed seed
    res = sample(simplex(n), 2000, seed=20240 + n, chains=4, thin=6 * n, direction=direction)
    assert res.diagnostics.min_ess > 0.5 * 2000
    for k in range(n):
        p = stats.kstest(res.x[:, k], stats.beta(1, n - 1).cdf).pvalue
        assert p > KS_ALPHA / n, f"marginal {k}: KS p = {p:.2e}"
    assert np.mean(res.x, axis=0) == pytest.approx(np.full(n, 1.0 / n), abs=0.02)


def test_cone_marginals_are_exact():
    # uniform in the solid cone ||x_t|| <= mu x0 <= mu: x0 has density 3 x0^2 (Beta(3, 1)) and
    # (|x_t| / (mu x0))^2 is uniform on [0, 1] (area of a disc)
    mu = 0.7
    res = sample(single_cone(mu), 2000, seed=5, chains=4, thin=6)
    assert stats.kstest(res.x[:, 0], stats.beta(3, 1).cdf).pvalue > KS_ALPHA / 2
    radial = (np.linalg.norm(res.x[:, 1:], axis=1) / (mu * res.x[:, 0])) ** 2
    assert stats.kstest(radial, stats.uniform.cdf).pvalue > KS_ALPHA / 2
    assert res.max_violation()["cone"] <= SAMPLE_TOL


@pytest.mark.parametrize("mu", [0.3, 1.0])
def test_cone_chord_end_points_lie_on_the_cone(mu, rng):
    xn = rng.uniform(0.5, 2.0, (3, 5))
    xt = rng.standard_normal((3, 5, 2))
    xt *= (0.9 * mu * xn / np.linalg.norm(xt, axis=2))[:, :, None] * rng.uniform(0, 1, (3, 5, 1))
    e = rng.standard_normal((3, 5))
    b = rng.standard_normal((3, 5, 2))
    lo, hi = cone_chord(xn, xt, e, b, mu)
    assert np.all(lo <= 0) and np.all(hi >= 0)
    for t in (lo, hi):
        ok = np.isfinite(t)
        tt = np.where(ok, t, 0.0)
        yn, yt = xn + tt * e, xt + tt[:, :, None] * b
        gap = mu * yn - np.linalg.norm(yt, axis=2)
        assert np.max(np.abs(gap[ok])) < 1e-9 and np.all(yn[ok] >= -1e-12)
    # beyond a finite end the line is outside, inside just before it
    for t, sign in ((hi, 1.0), (lo, -1.0)):
        ok = np.isfinite(t)
        for step, outside in ((1e-6, True), (-1e-6, False)):
            tt = np.where(ok, t, 0.0) + sign * step
            gap = mu * (xn + tt * e) - np.linalg.norm(xt + tt[:, :, None] * b, axis=2)
            assert np.all((gap[ok] < 0) == outside)


# ---------------------------------------------------------------------------- constraints and API
def test_every_sample_satisfies_the_constraints():
    for model in (build_model(triangular(4)), build_model(triangular(4), mu=0.4), build_model(fcc(2), mu=0.3)):
        res = quiet_sample(model, 120, seed=3, chains=2, thin=5)
        viol = res.max_violation()
        assert viol["equality"] <= SAMPLE_TOL and viol["inequality"] <= SAMPLE_TOL and viol["cone"] <= SAMPLE_TOL
        worst = max(model.verify(x).max for x in res.x)
        assert worst <= SAMPLE_TOL


def test_chains_start_at_the_chebyshev_centre():
    model = build_model(triangular(4))
    res = quiet_sample(model, 4, seed=1, chains=2, thin=1, burn_in=0, rounding="none", method="dense")
    w = res.poly.to_reduced(res.x[res.chain == 0][0])
    moved = np.flatnonzero(np.abs(w - res.center.w) > 1e-12)
    assert moved.tolist() == [0]  # one coordinate step away from the centre
    assert res.center.radius == pytest.approx(chebyshev_center(model).radius)


def test_seed_reproducibility_and_generator():
    p = simplex(4)
    a = quiet_sample(p, 200, seed=11, chains=2)
    b = quiet_sample(p, 200, seed=np.random.default_rng(11), chains=2)
    c = quiet_sample(p, 200, seed=12, chains=2)
    assert np.array_equal(a.x, b.x) and not np.array_equal(a.x, c.x)
    assert a.x.shape == (200, 4) and np.bincount(a.chain).tolist() == [100, 100]
    assert np.all(np.diff(a.chain) >= 0)  # chain-major rows


def test_uneven_chain_lengths_sum_to_n():
    with pytest.warns(MixingWarning, match="too few draws"):
        res = sample(simplex(3), 10, seed=1, chains=3)
    assert res.x.shape[0] == 10 and np.bincount(res.chain).tolist() == [4, 3, 3]


def test_bad_options_and_sets_raise():
    with pytest.raises(ModelError, match="nothing to sample"):
        sample(build_model(groove(90.0, 1.0)), 10, seed=1)
    with pytest.raises(ModelError, match="unbounded"):
        sample(ConicProblem.from_arrays(lb=np.zeros(2), n_vars=2), 10, seed=1)
    with pytest.raises(ModelError, match="direction"):
        sample(simplex(3), 10, seed=1, direction="sideways")
    with pytest.raises(ModelError, match="strictly inside"):
        sample(simplex(3), 10, seed=1, chains=1, start=np.array([1.0, 0.0, 0.0]))


def test_rounding_options_all_sample_the_same_set():
    p = simplex(5)
    for rounding in ("none", "dikin", "covariance"):
        res = quiet_sample(p, 1000, seed=2, rounding=rounding)
        assert res.x.mean(axis=0) == pytest.approx(np.full(5, 0.2), abs=0.03)
        assert res.max_violation()["inequality"] <= SAMPLE_TOL


def test_implicit_zero_contacts_agree_with_force_space():
    # sigma = diag(p, 0): the inclined families carry nothing; each horizontal line carries one force,
    # their sum is fixed: the hull is the (L-1)-simplex of line forces, inradius S / sqrt(L - 1)
    L = 4
    net = triangular(L)
    p = build_model(net).stress[0, 0]
    model = build_model(net, stress=[p, 0.0, 0.0])
    c = chebyshev_center(model)
    zeros = implicit_zero_contacts(model)
    assert len(zeros) == 2 * L * L and c.implicit_zero_contacts == zeros
    assert c.dimension == L - 1
    total = p * net.volume / L  # sum of the line forces (unit branch vectors)
    assert c.radius == pytest.approx(total / np.sqrt(L - 1), rel=1e-9)
    res = quiet_sample(model, 50, seed=1, chains=2)
    assert np.max(np.abs(res.fn()[:, list(zeros)])) <= SAMPLE_TOL


# ---------------------------------------------------------------------------- compiled kernel
@pytest.mark.parametrize("case", ["lp", "cones"])
def test_compiled_and_numpy_engines_walk_the_same_chain(case):
    from fneopt.polytope import reduce
    from fneopt.sampling.hit_and_run import HitAndRun
    from fneopt.sampling.rounding import dikin_rounding

    model = build_model(triangular(4), mu=0.4) if case == "lp" else build_model(fcc(2), mu=0.3)
    poly = reduce(model)
    centre = chebyshev_center(model, reduced=poly)
    T = dikin_rounding(poly, centre.w).transform
    steps = 2 * poly.dim if case == "lp" else poly.dim // 4   # two sweeps / a quarter sweep of 381 axes
    walks = []
    for engine in ("numpy", "numba"):
        walker = HitAndRun(poly, T, engine=engine, refresh=7)  # refreshes inside the run, between blocks
        state = walker.start(np.repeat(centre.w[None], 3, axis=0))
        walks.append((walker.run(state, steps, 1, np.random.default_rng(7)), state))
    (a, sa), (b, sb) = walks
    assert a.shape == b.shape == (3, steps, poly.dim)
    assert np.max(np.abs(a - b)) < ENGINE_TOL
    assert np.max(np.abs(a[:, -1] - centre.w)) > 0.1        # the chains did move
    assert np.max(np.abs(sa.s - sb.s)) < ENGINE_TOL and sa.steps == sb.steps == steps


def test_compiled_engine_samples_the_simplex_exactly():
    # the KS test above runs the compiled default; the same through the numpy engine
    n = 5
    res = sample(simplex(n), 2000, seed=31, chains=4, thin=6 * n, engine="numpy")
    for k in range(n):
        assert stats.kstest(res.x[:, k], stats.beta(1, n - 1).cdf).pvalue > KS_ALPHA / n
    with pytest.raises(ModelError, match="engine"):
        sample(simplex(3), 10, seed=1, engine="fortran")


@pytest.mark.parametrize("S", [7, 8, 1001])
def test_rank_scores_match_scipy(S, rng):
    from scipy.special import ndtri

    from fneopt.sampling.diagnostics import _rank_normalise_pair

    a = rng.standard_normal((1, S, 6))
    a[..., 1] = np.round(a[..., 1])           # many ties
    a[..., 2] = np.abs(a[..., 2])             # folded values tie across the median
    a[..., 3] = 2.0                           # constant
    z, zf = _rank_normalise_pair(a)
    flat = a.reshape(S, 6)
    ref = ndtri((stats.rankdata(flat, axis=0) - 0.375) / (S + 0.25))
    folded = np.abs(flat - np.median(flat, axis=0))
    ref_f = ndtri((stats.rankdata(folded, axis=0) - 0.375) / (S + 0.25))
    assert np.array_equal(z.reshape(S, 6), ref) and np.array_equal(zf.reshape(S, 6), ref_f)


# ---------------------------------------------------------------------------- solver fallback
def _fail_first_solve(monkeypatch, status: str) -> list[str]:
    """Make the first verified solve of the hull reduction fail with ``status``; returns the backends called."""
    import fneopt.polytope as polytope

    real = polytope.minimize
    calls: list[str] = []

    def flaky(session, cost, tolerance):
        calls.append(session.backend)
        if len(calls) == 1:
            raise SolverError(session.backend, status, "forced by the test")
        return real(session, cost, tolerance)

    monkeypatch.setattr(polytope, "minimize", flaky)
    return calls


@pytest.mark.parametrize("mu, first, second", [(None, "clarabel", "highs"), (0.3, "clarabel", "clarabel")])
def test_hull_reduction_re_solves_an_inaccurate_stop(monkeypatch, mu, first, second):
    from fneopt.polytope import reduce

    # LPs are re-solved by HiGHS, cones by a fresh, looser Clarabel
    model = build_model(fcc(2), mu=mu) if mu else build_model(triangular(4))
    reference = reduce(model, solver="clarabel")
    calls = _fail_first_solve(monkeypatch, Status.INACCURATE.value)
    poly = reduce(model, solver="clarabel")
    assert calls == [first, second]
    assert poly.dim == reference.dim and poly.implicit.count == reference.implicit.count
    assert np.allclose(poly.to_full(np.zeros(poly.dim)), reference.to_full(np.zeros(reference.dim)), atol=1e-5)


def test_chebyshev_centre_re_solves_an_inaccurate_stop_with_highs(monkeypatch):
    from fneopt.polytope import reduce

    model = build_model(triangular(4))
    poly = reduce(model)
    calls = _fail_first_solve(monkeypatch, Status.INACCURATE.value)
    c = chebyshev_center(model, solver="clarabel", reduced=poly)
    assert calls == ["clarabel", "highs"] and c.backend == "highs"
    assert c.radius == pytest.approx(np.sqrt(3 * 16 / 15) * model.force_scale, rel=1e-7)  # sqrt(3N/(N-1)) <f>


def test_other_solver_failures_are_not_retried(monkeypatch):
    from fneopt.polytope import reduce

    calls = _fail_first_solve(monkeypatch, Status.NUMERICAL_ERROR.value)
    with pytest.raises(SolverError, match="forced by the test"):
        reduce(build_model(triangular(4)), solver="clarabel")
    assert len(calls) == 1


# ---------------------------------------------------------------------------- diagnostics
def test_diagnostics_on_iid_and_ar1_draws(rng):
    iid = rng.standard_normal((4, 1000, 3))
    assert np.all(rhat(iid) < 1.01)
    assert np.all(np.abs(ess_bulk(iid) / 4000 - 1) < 0.15)
    rho = 0.8
    ar = np.empty((4, 4000))
    ar[:, 0] = rng.standard_normal(4)
    noise = rng.standard_normal((4, 4000)) * np.sqrt(1 - rho**2)
    for t in range(1, 4000):
        ar[:, t] = rho * ar[:, t - 1] + noise[:, t]
    expected = 16000 * (1 - rho) / (1 + rho)
    assert ess_mean(ar)[0] == pytest.approx(expected, rel=0.2)
    const = np.ones((2, 50, 1))
    assert np.isnan(ess_bulk(const)[0]) and np.isnan(rhat(const)[0])


def test_diagnostics_match_arviz_when_installed(rng):
    az = pytest.importorskip("arviz")
    draws = np.cumsum(rng.standard_normal((3, 500, 4)), axis=1) * np.array([0.0, 0.05, 0.3, 1.0]) \
        + rng.standard_normal((3, 500, 4))
    ref_ess = az.ess(az.convert_to_dataset(draws)).to_array().values.ravel()
    ref_rhat = az.rhat(az.convert_to_dataset(draws)).to_array().values.ravel()
    assert ess_bulk(draws) == pytest.approx(ref_ess, rel=1e-8)
    assert rhat(draws) == pytest.approx(ref_rhat, rel=1e-8)


def test_mixed_chains_have_rhat_near_one():
    res = sample(simplex(4), 4000, seed=8, chains=4, thin=8)
    assert res.diagnostics.max_rhat < 1.01 and res.diagnostics.mixed


def test_chains_started_apart_and_stopped_early_warn():
    n = 4
    starts = np.full((4, n), 0.02)
    starts[np.arange(4), np.arange(4)] = 1 - 0.02 * (n - 1)  # near four different vertices
    with pytest.warns(MixingWarning, match="not mixed"):
        res = sample(simplex(n), 40, seed=1, chains=4, thin=1, burn_in=0, rounding="none", start=starts)
    assert res.diagnostics.max_rhat > 1.01 and not res.diagnostics.mixed
    assert diagnose(res.draws()).max_rhat == pytest.approx(res.diagnostics.max_rhat)


# ---------------------------------------------------------------------------- statistics
@pytest.fixture(scope="module")
def tri_samples():
    model = build_model(triangular(6))
    return model, quiet_sample(model, 4000, seed=2024, chains=4)


def test_triangular_force_distribution_shape(tri_samples):
    _, res = tri_samples
    h = st.force_distribution(res.fn(), res.chain, bins=40, f_max=5.0)
    assert h.scale == pytest.approx(1.0, abs=1e-9)  # <f> = 1 is imposed exactly by the stress
    assert h.density[0] > 0.2                      # P(0) > 0: many contacts carry almost nothing
    peak = h.centers[np.argmax(h.density)]
    assert 0.4 < peak < 1.3
    assert np.sum(h.density * np.diff(h.edges)) == pytest.approx(1.0, abs=1e-3)
    # faster than exponential: log P bends down (compare slopes) and the fitted exponent exceeds 1
    with np.errstate(divide="ignore"):
        logp = np.log(h.density)
    slope = lambda a, b: (logp[b] - logp[a]) / (h.centers[b] - h.centers[a])  # noqa: E731
    i = lambda f: int(np.argmin(np.abs(h.centers - f)))  # noqa: E731
    assert slope(i(3.0), i(3.6)) < slope(i(1.8), i(2.4)) < 0
    assert st.fit_tail(h, 1.5).b > 1.3


def test_triangular_pressures_and_eta(tri_samples):
    model, res = tri_samples
    hp = st.pressure_distribution(res.fn(), triangular(6), res.chain)
    assert hp.scale == pytest.approx(6.0, abs=1e-9)  # six contacts of mean force 1 per grain
    e1 = st.eta_1(res.fn())
    e2 = st.eta_2(res.fn()[::4], rng=np.random.default_rng(1))
    assert 0.1 < e1 < 2.0 and 0.1 < e2 < 2.0


def test_eta_measures_on_the_simplex():
    # Beta(1, n-1): sigma / mean = sqrt((n-1)/(n+1)); E||X - Y||^2 = 2 (n-1) / (n (n+1)), ||<X>|| = 1/sqrt(n)
    # eta_1 = sqrt(sum Var) / ||<X>|| = sqrt(n (n-1) / (n^2 (n+1))) / (1 / sqrt(n)): the per-component form agrees
    n = 6
    res = sample(simplex(n), 4000, seed=3, thin=4 * n)
    exact = np.sqrt((n - 1) / (n + 1))
    e1 = st.eta_1(res.x)
    assert e1 == pytest.approx(exact, rel=0.05)
    assert st.eta_1(res.x, per_component=True) == pytest.approx(exact, rel=0.05)
    bound = np.sqrt(2 * (n - 1) / (n + 1))  # Jensen: <||X - Y||> below the root mean square
    e2 = st.eta_2(res.x, max_pairs=50_000, rng=np.random.default_rng(0))
    assert 0.8 * bound < e2 < bound
    assert e2 < np.sqrt(2) * e1 * 1.01  # the same inequality on the samples (random pairs: 1 % slack)


def test_eta_on_two_networks_is_their_distance():
    # two equally likely networks F and G: eta_1 = |F - G| / 2 / |<F>| (ddof = 1: times sqrt(2)), eta_2 = |F - G| / |<F>|
    fn = np.array([[1.0, 3.0], [3.0, 1.0]])
    mean = np.linalg.norm([2.0, 2.0])
    assert st.eta_2(fn) == pytest.approx(np.sqrt(8.0) / mean, rel=1e-12)
    assert st.eta_1(fn) == pytest.approx(np.sqrt(2 * 2.0) / mean, rel=1e-12)  # Var = 2 per component (ddof = 1)
    ft = np.array([[[0.5], [0.0]], [[-0.5], [0.0]]])
    assert st.eta_2(fn, ft) == pytest.approx(np.sqrt(8.0 + 1.0) / mean, rel=1e-12)


def test_eta_vs_mu_study_uses_the_library_measures():
    import importlib.util
    from pathlib import Path

    from fneopt.polytope import reduce

    path = Path(__file__).resolve().parents[1] / "studies" / "_eta_measures.py"
    spec = importlib.util.spec_from_file_location("eta_measures_study", path)
    study = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(study)
    model = build_model(triangular(4), mu=0.3)
    # a target reached well within the time limit: the same draws as the library's sampler
    row = study.sampler_measures(model, 5, ess=100, rhat=1.05, time_limit=120.0)
    poly = reduce(model)
    res = sample(model, seed=5, chains=4, ess=100, rhat_limit=1.05, time_limit=120.0, reduced=poly, warn=False,
                 threads=1)
    assert row["sampler"] == "ok" and row["sampler_ok"]
    assert row["sampler_min_ess"] == pytest.approx(res.diagnostics.min_ess) and row["sampler_min_ess"] >= 100
    assert row["eta_1"] == pytest.approx(st.eta_1(res.fn(), res.ft()), rel=1e-12)
    assert row["eta_2"] == pytest.approx(st.eta_2(res.fn(), res.ft(), rng=np.random.default_rng(5)), rel=1e-12)
    assert 0 < row["eta_1_se"] < 0.1 * row["eta_1"]
    # a time limit too short for the targets: the row keeps the values and says which target failed
    short = study.sampler_measures(model, 5, ess=1e6, rhat=1.0001, time_limit=0.5)
    assert not short["sampler_ok"] and "min ESS" in short["sampler"] and np.isfinite(short["eta_1"])
    assert "time limit" in short["sampler"]


@pytest.mark.parametrize("tau", [0.0, 0.2])
def test_angle_resolved_fourier_coefficients_match_the_imposed_stress(tau):
    # in a triangular lattice the stress fixes the mean force of each bond family, so the fitted
    # tau of f(phi) = a0 + 2 tau sin 2phi - b2 cos 4phi equals sigma_xy / p exactly (and a0 = 1)
    net = triangular(4)
    p = build_model(net).stress[0, 0]
    model = build_model(net, stress=[p, p, tau * p])
    res = quiet_sample(model, 40, seed=1, chains=2)
    ar = st.angle_resolved(res.fn(), net, res.chain)
    assert ar.a0 == pytest.approx(1.0, abs=1e-9)
    assert ar.tau == pytest.approx(tau, abs=1e-9)
    assert int(np.sum(ar.contacts)) == net.n_contacts and len(ar.histograms) == len(ar.centers)


# ---------------------------------------------------------------------------- command line
def _with_rattler(L: int = 4) -> Network:
    """triangular(L) plus a grain touching grain 0 only: a rattler with one contact."""
    base = triangular(L)
    pos = np.vstack([base.position, base.position[0] + [0.0, 0.3]])
    return Network.from_arrays(pos, np.append(base.radius, 0.1), np.append(base.i, 0), np.append(base.j, L * L),
                               box=base.box, source="triangular+rattler")


def test_cli_sample_writes_npz(tmp_path, capsys):
    from fneopt.io import save_network

    path = tmp_path / "net.json"
    save_network(_with_rattler(), str(path))
    out = tmp_path / "samples.npz"
    assert main(["sample", str(path), "--n", "300", "--seed", "4", "--chains", "3", "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    data = np.load(out)
    m = 3 * 16                                      # load-bearing contacts only: the rattler's is left out
    assert data["fn"].shape == (300, m) and data["fn"].dtype == np.float32 and data["chain"].shape == (300,)
    assert sorted(data["contact"]) == list(range(m)) and np.all(np.isfinite(data["ess_fn"]))
    assert "ft" not in data and summary["samples"] == 300 and summary["chains"] == 3
    assert {"reduce", "centre", "rounding", "sampling", "diagnostics", "output"} <= set(summary["timings"])
    out2 = tmp_path / "fric.npz"
    assert main(["sample", str(path), "--n", "60", "--seed", "4", "--mu", "0.3", "--out", str(out2), "--float64"]) == 0
    fric = np.load(out2)
    assert fric["ft"].shape == (60, m, 1) and fric["rhat_ft"].shape == (m, 1) and fric["fn"].dtype == np.float64
    assert "ESS" in capsys.readouterr().out


def test_cli_sample_reduced_stats_only_and_ess(tmp_path, capsys):
    from fneopt.io import save_network

    path = tmp_path / "net.json"
    save_network(triangular(4), str(path))
    red, stats_out, full = (tmp_path / f"{k}.npz" for k in ("red", "stats", "full"))
    args = ["sample", str(path), "--n", "400", "--seed", "2", "--pressure", "1", "--mu", "0.3"]
    assert main(args + ["--out", str(full), "--float64"]) == 0
    assert main(args + ["--out", str(red), "--reduced"]) == 0
    assert main(args + ["--out", str(stats_out), "--stats-only"]) == 0
    f, r, s = np.load(full), np.load(red), np.load(stats_out)
    x = r["x0"] + r["w"].astype(float) @ r["basis"].T
    m = f["fn"].shape[1]
    assert np.max(np.abs(x[:, :m] * r["force_scale"] - f["fn"])) < 1e-5 * np.abs(f["fn"]).max()
    assert "fn" not in s and "w" not in s
    assert np.allclose(s["fn_mean"], f["fn"].mean(axis=0)) and np.allclose(s["ft_std"], f["ft"].std(axis=0, ddof=1))
    assert s["pf_density"].shape == (50,)
    out = tmp_path / "ess.npz"
    capsys.readouterr()
    assert main(["sample", str(path), "--ess", "200", "--seed", "2", "--out", str(out), "--json", "--no-progress"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["min_ess"] >= 200 and summary["max_rhat"] < 1.01 and summary["status"] == "ok"
    assert main(["sample", str(path), "--seed", "2", "--out", str(out)]) != 0
    assert "--n" in capsys.readouterr().err


# ---------------------------------------------------------------------------- references (hopsy)
def test_jammed_packing_moments_agree_with_hopsy():
    hopsy = pytest.importorskip("hopsy")
    from fneopt.polytope import reduce
    from fneopt.scenes.jammed import jammed

    model = build_model(jammed(40, 2, pressure=1e-2, seed=1))
    poly = reduce(model)
    ours = quiet_sample(model, 40000, seed=9, chains=8, reduced=poly)
    problem = hopsy.Problem(poly.G, poly.h)
    chains, rngs = hopsy.setup(problem, 9, n_chains=4)
    _, draws = hopsy.sample(chains, rngs, n_samples=10000, thinning=4 * poly.dim)
    ref = poly.to_full(draws.reshape(-1, poly.dim))
    m = model.n_contacts
    mean_ref, std_ref = ref[:, :m].mean(axis=0), ref[:, :m].std(axis=0)
    assert np.max(np.abs(ours.x[:, :m].mean(axis=0) - mean_ref)) < 0.05
    assert np.max(np.abs(ours.x[:, :m].std(axis=0) / std_ref - 1)) < 0.1


def _se_of_std(x: np.ndarray, ess: np.ndarray) -> np.ndarray:
    """Standard error of the standard deviation per column with ``ess`` effective draws (any kurtosis)."""
    c = x - x.mean(axis=0)
    m2, m4 = np.mean(c ** 2, axis=0), np.mean(c ** 4, axis=0)
    return np.sqrt(np.maximum(m4 - m2 ** 2, 0.0) / (4.0 * m2 * ess))


def test_ess_target_run_agrees_with_a_long_hopsy_run_within_4_standard_errors():
    # issue 13: with ess=400 (stop at min bulk ESS 400 and R-hat < 1.01) every contact's mean and
    # standard deviation agrees with a long hopsy reference within 4 combined standard errors;
    # a frictional 2D packing (not one of benchmarks/sampler.py's cases)
    hopsy = pytest.importorskip("hopsy")
    from fneopt.polytope import reduce
    from fneopt.scenes.jammed import jammed

    model = build_model(jammed(30, 2, pressure=1e-2, seed=4), mu=0.3)
    poly = reduce(model)
    ours = quiet_sample(model, None, seed=13, ess=400, reduced=poly)
    assert ours.diagnostics.min_ess >= 400 and ours.diagnostics.max_rhat < 1.01
    # hopsy's own hit-and-run in Dikin-rounded coordinates z at the analytic centre (w = c + T z,
    # T = chol(H^-1), lower; hopsy.round takes 40 s even here): an independent walk of the same
    # uniform measure, along axes of its own (not the sampler's rounding)
    from fneopt.sampling.rounding import dikin_rounding

    c = ours.center.w
    T = dikin_rounding(poly, c).transform
    chains, rngs = hopsy.setup(hopsy.Problem(poly.G @ T, poly.h - poly.G @ c), 13, n_chains=4)
    _, z = hopsy.sample(chains, rngs, n_samples=10000, thinning=2 * poly.dim)
    ref_draws = poly.to_full(c + z @ T.T)
    ess_ref = ess_bulk(ref_draws)
    assert np.nanmin(ess_ref) > 2000                       # the reference is 5x longer than the run it checks
    ref = ref_draws.reshape(-1, poly.n_vars)
    x = ours.x
    live = np.flatnonzero(np.isfinite(ours.diagnostics.ess) & np.isfinite(ess_ref))
    assert live.size >= 2 * model.n_contacts - 5
    ess_ours = ours.diagnostics.ess[live]
    x, ref, ess_ref = x[:, live], ref[:, live], ess_ref[live]
    se_mean = np.sqrt(x.var(axis=0) / ess_ours + ref.var(axis=0) / ess_ref)
    z_mean = np.abs(x.mean(axis=0) - ref.mean(axis=0)) / se_mean
    se_std = np.sqrt(_se_of_std(x, ess_ours) ** 2 + _se_of_std(ref, ess_ref) ** 2)
    z_std = np.abs(x.std(axis=0) - ref.std(axis=0)) / se_std
    assert z_mean.max() < 4 and z_std.max() < 4, (z_mean.max(), z_std.max())


# ---------------------------------------------------------------------------- export
def test_export_npz_and_mps_round_trip(tmp_path):
    import highspy

    from fneopt.sampling.export import export_polytope

    model = build_model(triangular(4), mu=0.3)
    summary = export_polytope(model, str(tmp_path / "p.npz"), "npz")
    d = np.load(tmp_path / "p.npz")
    x = d["shift"] + d["basis"] @ d["start"]
    assert np.all(d["A"] @ d["start"] < d["b"])  # the start point is strictly inside
    assert model.verify(x).max < 1e-9
    assert d["A"].shape == (summary["rows"], summary["dimension"])
    export_polytope(model, str(tmp_path / "p.mps"), "mps")
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    h.readModel(str(tmp_path / "p.mps"))
    assert h.getNumCol() == summary["dimension"] and h.getNumRow() == summary["rows"]
    with pytest.raises(ModelError, match="linear constraints only"):
        export_polytope(build_model(fcc(2), mu=0.3), str(tmp_path / "c.npz"), "hopsy")


def test_export_hopsy_runs_in_hopsy(tmp_path):
    hopsy = pytest.importorskip("hopsy")
    from fneopt.sampling.export import export_polytope

    model = build_model(triangular(4))
    export_polytope(model, str(tmp_path / "h.npz"), "hopsy")
    d = np.load(tmp_path / "h.npz")
    problem = hopsy.Problem(d["A"], d["b"], starting_point=d["starting_point"])
    chain = hopsy.MarkovChain(problem, proposal=hopsy.UniformCoordinateHitAndRunProposal,
                              starting_point=d["starting_point"])
    _, w = hopsy.sample(chain, hopsy.RandomNumberGenerator(seed=3), n_samples=50, thinning=5)
    x = d["shift"] + w.reshape(-1, w.shape[-1]) @ d["basis"].T
    assert max(model.verify(xi).max for xi in x) < 1e-9


def test_umbrella_reproduces_the_exact_square_lattice_distribution():
    # square lattice: every bond of a line carries the line force, and the L line forces of a family are
    # uniform on a simplex with fixed sum, so f / <f> = L Beta(1, L - 1): P = (L-1)/L (1 - f/L)^(L-2)
    from fneopt.sampling.umbrella import contact_functional, umbrella
    from fneopt.scenes import square

    L = 5
    model = build_model(square(L))
    res = umbrella(model, contact_functional(model, 0), windows=8, draws=1500, seed=0, scale=model.force_scale)
    assert res.y_max == pytest.approx(L * model.force_scale, rel=1e-9)
    exact = np.log((L - 1) / L) + (L - 2) * np.log1p(-res.centers / L)
    ok = np.isfinite(res.log_density) & (res.centers < 4.0)
    assert ok.sum() > 25
    pull = (res.log_density[ok] - exact[ok]) / res.log_error[ok]
    assert np.max(np.abs(pull)) < 3.5
    assert np.nanmin(res.log_density) < -5  # far below what plain sampling of 1500 draws resolves
