"""Status translation tables (one per backend) and backend behaviour on small problems."""

from __future__ import annotations

import clarabel
import highspy
import numpy as np
import osqp
import pytest

from fneopt.errors import InfeasibleError, ModelError, UnsupportedProblemError
from fneopt.model import build_model
from fneopt.scenes import fcc, groove, triangular
from fneopt.solve import Status, clarabel_backend, cvxpy_backend, get_backend, highs_backend, minimize, osqp_backend


def test_highs_table_covers_every_model_status():
    names = {s.name for s in highspy.HighsModelStatus.__members__.values()}
    assert names <= set(highs_backend.STATUS_TABLE)
    assert highs_backend.STATUS_TABLE["kOptimal"] is Status.OPTIMAL
    assert highs_backend.STATUS_TABLE["kInfeasible"] is Status.INFEASIBLE
    assert highs_backend.STATUS_TABLE["kUnbounded"] is Status.UNBOUNDED
    assert highs_backend.STATUS_TABLE["kIterationLimit"] is Status.ITERATION_LIMIT
    assert highs_backend.STATUS_TABLE["kTimeLimit"] is Status.TIME_LIMIT


def test_clarabel_table_covers_every_solver_status():
    names = {a for a in dir(clarabel.SolverStatus) if a[0].isupper()}
    assert names <= set(clarabel_backend.STATUS_TABLE)
    assert clarabel_backend.STATUS_TABLE["Solved"] is Status.OPTIMAL
    assert clarabel_backend.STATUS_TABLE["AlmostSolved"] is Status.INACCURATE
    assert clarabel_backend.STATUS_TABLE["PrimalInfeasible"] is Status.INFEASIBLE
    assert clarabel_backend.STATUS_TABLE["DualInfeasible"] is Status.UNBOUNDED
    assert clarabel_backend.STATUS_TABLE["MaxIterations"] is Status.ITERATION_LIMIT


def test_osqp_table_covers_every_solver_status():
    # OSQP reports lower-case status strings; the enum names are OSQP_<STRING>
    strings = {name.removeprefix("OSQP_").replace("_", " ").lower() for name in osqp.SolverStatus.__members__}
    strings = {s.replace("max iter reached", "maximum iterations reached").replace("time limit reached",
               "run time limit reached").replace("non cvx", "problem non convex").replace("sigint", "interrupted")
               for s in strings}
    assert strings <= set(osqp_backend.STATUS_TABLE)
    assert osqp_backend.STATUS_TABLE["solved"] is Status.OPTIMAL
    assert osqp_backend.STATUS_TABLE["solved inaccurate"] is Status.INACCURATE
    assert osqp_backend.STATUS_TABLE["primal infeasible"] is Status.INFEASIBLE
    assert osqp_backend.STATUS_TABLE["dual infeasible"] is Status.UNBOUNDED


def test_cvxpy_table_covers_cvxpy_statuses():
    import cvxpy as cp

    statuses = {getattr(cp.settings, k) for k in dir(cp.settings) if k.isupper() and isinstance(
        getattr(cp.settings, k), str) and getattr(cp.settings, k) in {
            "optimal", "optimal_inaccurate", "infeasible", "infeasible_inaccurate", "unbounded",
            "unbounded_inaccurate", "user_limit", "solver_error", "infeasible_or_unbounded"}}
    assert statuses <= set(cvxpy_backend.STATUS_TABLE)
    assert cvxpy_backend.STATUS_TABLE["optimal_inaccurate"] is Status.INACCURATE


def test_unknown_raw_status_is_unknown():
    from fneopt.solve.status import translate

    assert translate(highs_backend.STATUS_TABLE, "kSomethingNew") is Status.UNKNOWN


@pytest.mark.parametrize("name", ["highs", "clarabel", "osqp", "cvxpy", "cvxpy-highs"])
def test_every_backend_reports_infeasible(name):
    model = build_model(triangular(4), stress=[1.0, 1.0, 1.5])
    with pytest.raises(InfeasibleError, match="infeasible"):
        minimize(get_backend(name).open(model), np.zeros(model.n_vars))


@pytest.mark.parametrize("name", ["highs", "clarabel", "osqp", "cvxpy"])
def test_every_backend_reports_unbounded(name):
    model = build_model(groove(60.0), mu=0.8)
    c = np.zeros(model.n_vars)
    c[0] = -1.0
    sol = minimize(get_backend(name).open(model), c)
    assert sol.status is Status.UNBOUNDED


@pytest.mark.parametrize("name", ["highs", "osqp"])
def test_lp_only_backends_refuse_cones(name):
    with pytest.raises(UnsupportedProblemError):
        get_backend(name).open(build_model(fcc(2), mu=0.5))


def test_auto_picks_a_conic_solver_for_cones():
    assert get_backend("auto", build_model(fcc(2), mu=0.5)).name == "clarabel"
    assert get_backend("auto", build_model(fcc(2))).name == "highs"


def test_unknown_backend_name():
    with pytest.raises(ModelError, match="unknown solver"):
        get_backend("gurobi")


# ------------------------------------------------------------------ dual certificates of every solve
def test_simplex_optima_are_proven_by_their_own_duals():
    from fneopt.scenes.jammed import jammed
    from fneopt.sweep import bounds

    model = build_model(jammed(40, 2, pressure=1e-2, seed=2))
    session = get_backend("highs", model).open(model)
    for k in (0, 7, model.n_contacts - 1):
        for sense in (-1.0, 1.0):
            c = np.zeros(model.n_vars)
            c[k] = sense
            # multipliers from the basis prove the vertex to rounding: the gap is ~1e-13 either side of 0
            assert -1e-12 <= minimize(session, c).gap <= 1e-9
    result = bounds(model, exact=True, backend="highs")
    # every bound's interval (repaired vertex to its weak-duality certificate) closes to ~1e-8 <f>
    # (1.1e-8 measured on one run, the repair's shift included: two threads meet the vertices in any order)
    assert result.status == "exact" and 0.0 <= result.worst_width <= 5e-8 * result.mean_force


def test_interior_point_gap_brackets_the_exact_optimum():
    from fneopt.scenes.jammed import jammed

    model = build_model(jammed(40, 2, pressure=1e-2, seed=2), mu=0.5)
    exact = get_backend("highs", model).open(model)
    ipm = get_backend("clarabel", model).open(model)
    for k in (0, 5):
        c = np.zeros(model.n_vars)
        c[k] = -1.0
        ref = minimize(exact, c).objective
        sol = minimize(ipm, c)
        assert np.isfinite(sol.gap) and sol.gap >= 0
        assert sol.objective - sol.gap - 1e-12 <= ref <= sol.objective + 1e-9 * abs(ref)


def test_an_optimal_point_its_duals_do_not_prove_is_refused():
    """What a wrong hot start looks like: the vertex and duals of one objective reported for another."""
    from fneopt.errors import VerificationError
    from fneopt.scenes.jammed import jammed
    from fneopt.solve.verified import verify_outcome

    model = build_model(jammed(40, 2, pressure=1e-2, seed=2))
    session = get_backend("highs", model).open(model)
    c1, c2 = np.zeros(model.n_vars), np.zeros(model.n_vars)
    c1[0], c2[1] = -1.0, -1.0
    outcome = session.minimize(c1)
    assert verify_outcome(model, outcome, c1, "highs", gap_tolerance=1e-8).gap <= 1e-9
    with pytest.raises(VerificationError, match="multipliers do not prove it"):
        verify_outcome(model, outcome, c2, "highs", gap_tolerance=1e-8)


@pytest.mark.parametrize("mu", [1e-3, 0.5, 5.0])
def test_clarabel_split_formulation_gives_the_standard_optimum_and_certificate(mu):
    """2D friction solved in p, q = (fn +- ft / mu) / 2 >= 0: the same optimum as in fn, ft with the Coulomb
    rows, a point that verifies, and multipliers (mapped back) whose weak-duality bound is as tight."""
    from fneopt.scenes.jammed import jammed
    from fneopt.solve import SolverOptions
    from fneopt.solve.duality import upper_bound

    model = build_model(jammed(80, 2, pressure=1e-2, seed=3), mu=mu)
    for component in (5, model.n_contacts + 7):  # a normal and a tangential force
        c = np.zeros(model.n_vars)
        c[component] = -1.0
        best = -get_backend("highs").open(model).minimize(c).objective
        for form in ("standard", "split"):
            out = get_backend("clarabel").open(model, SolverOptions(tolerance=1e-10, formulation=form)).minimize(c)
            res = model.verify(out.x)
            # the Coulomb residual is relative to mu <f> (the slab's width): the solver's feasibility tolerance
            # on those rows reads tolerance / mu there (mu = 1e-3, standard: 4.7e-8)
            assert out.status is Status.OPTIMAL and res.max < max(1e-8, 1e-10 / min(mu, 1.0))
            assert -out.objective == pytest.approx(best, abs=1e-7 * max(1.0, abs(best)))
            bound = upper_bound(model, -c, out.dual_eq, out.dual_ineq)
            assert best - 1e-12 <= bound <= best + 1e-6
    assert clarabel_backend.split_map(model) is not None


def test_split_formulation_is_refused_where_it_does_not_apply():
    from fneopt.solve import SolverOptions

    frictionless = build_model(triangular(4))
    assert clarabel_backend.split_map(frictionless) is None
    with pytest.raises(ModelError, match="formulation 'split' needs a 2D model with friction"):
        get_backend("clarabel").open(frictionless, SolverOptions(formulation="split"))
    with pytest.raises(ModelError, match="formulation must be"):
        get_backend("clarabel").open(frictionless, SolverOptions(formulation="pq"))
    assert clarabel_backend.split_map(build_model(fcc(2), mu=0.5)) is None  # 3D cones


def test_highs_multipliers_are_recomputed_from_the_basis_when_they_are_not_dual_feasible():
    """HiGHS's multipliers are dual feasible to its tolerance; the basis gives them to rounding."""
    from fneopt.scenes.jammed import jammed

    model = build_model(jammed(40, 2, pressure=1e-2, seed=2))
    session = get_backend("highs", model).open(model)
    c = np.zeros(model.n_vars)
    c[3] = -1.0
    outcome = session.minimize(c)
    noisy = outcome.dual_eq + 1e-7 * np.random.default_rng(0).standard_normal(outcome.dual_eq.size)
    y = session._basis_duals(c, noisy)
    reduced = model.A_eq.T @ y + c  # the reduced cost of max -c x: >= 0 for a proof
    assert reduced.min() >= -1e-12 and np.min(model.A_eq.T @ noisy + c) < -1e-9
    assert float(model.b_eq @ y) == pytest.approx(-outcome.objective, abs=1e-10)  # it proves the optimum


def _vertex_of_max_f3(n: int):
    """A jammed packing of ``n`` disks, its model and the optimal basis of ``max f_3``: the start of the
    floating-point pivots for another objective (the basis is primal feasible for any)."""
    from fneopt.scenes.jammed import jammed

    model = build_model(jammed(n, 2, pressure=1e-2, seed=2))
    c1 = np.zeros(model.n_vars)
    c1[3] = -1.0
    session = get_backend("highs", model).open(model)
    session.minimize(c1)
    cols, rows, B = session.basis_matrix()
    return model, np.concatenate([cols, model.n_vars + rows]), B


def _basis_cost(model, basis: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``-c`` on the basic columns, 0 on the basic slacks (entries ``>= n_vars``)."""
    return -np.concatenate([c, np.zeros(1)])[np.minimum(basis, model.n_vars)]


def _pivots(model, basis: np.ndarray, B, c: np.ndarray) -> np.ndarray:
    """The multipliers the pivots reach for ``min c x`` from ``basis``."""
    import scipy.sparse.linalg as spla

    return highs_backend._exact_pivots(model.A_eq.tocsc(), model.b_eq, c, basis, _basis_cost(model, basis, c),
                                       spla.splu(B))


def test_exact_pivots_reach_the_optimum_of_another_objective_from_a_feasible_basis():
    """The floating-point pivots are a primal simplex: from the optimal basis of one objective (primal
    feasible for any other) they reach the optimum of a second one, proven by its multipliers."""
    import scipy.sparse.linalg as spla

    model, basis, B = _vertex_of_max_f3(40)
    c2 = np.zeros(model.n_vars)
    c2[11] = -1.0
    start = spla.splu(B).solve(_basis_cost(model, basis, c2), trans="T")
    assert np.min(model.A_eq.T @ start + c2) < -1e-6  # not optimal for c2
    y = _pivots(model, basis, B, c2)
    assert np.min(model.A_eq.T @ y + c2) >= -1e-12
    optimum = get_backend("highs", model).open(model).minimize(c2).objective
    assert float(model.b_eq @ y) == pytest.approx(-optimum, abs=1e-9)  # weak duality closes: y proves the optimum


def test_exact_pivots_go_on_past_a_hundred_when_the_optimum_needs_them(monkeypatch):
    """A vertex far from the start (a random objective on a 200-disk packing) needs more than 100 pivots: the
    cap lets them run to the optimum, proven by weak duality (at 22420 contacts 100 pivots left 58 wrong signs)."""
    model, basis, B = _vertex_of_max_f3(200)
    c2 = -np.random.default_rng(0).random(model.n_vars)
    y = _pivots(model, basis, B, c2)
    assert np.min(model.A_eq.T @ y + c2) >= -1e-12
    optimum = get_backend("highs", model).open(model).minimize(c2).objective
    assert float(model.b_eq @ y) == pytest.approx(-optimum, rel=1e-10)
    monkeypatch.setattr(highs_backend, "MAX_EXACT_PIVOTS", 100)
    short = _pivots(model, basis, B, c2)
    assert np.min(model.A_eq.T @ short + c2) < -1e-6  # 100 pivots were not enough here
