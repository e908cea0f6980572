"""Loose errors (the fast mode: ADMM or a loose interior point) against HiGHS's exact bounds.

Whatever the solver returns, every interval must contain the vertex value, every row's width must
bound its own error, and the eta interval must contain the eta of the exact bounds.
"""

from __future__ import annotations

import numpy as np
import pytest

from fneopt.errors import ModelError
from fneopt.model import build_model
from fneopt.scenes.jammed import jammed
from fneopt.solve import SolverOptions
from fneopt.sweep import bounds

#: slack for comparing a certified end with HiGHS's (HiGHS's vertices are exact to ~1e-9 here)
VERTEX_TOL = 1e-8


def check_against(fast, exact, model):
    """Both tables' intervals contain the truth, so they must meet; each width bounds the error of its row.

    HiGHS's vertex values are themselves certified only to their own widths (the repaired vertex; up to
    ~5e-8 <f> here, depending on the order the threads hand out the hot-started chains), so a fast end is
    compared with the exact interval, not with its attained end alone.
    """
    T = fast.table
    R = exact.table.loc[T.index]
    tol = VERTEX_TOL * model.force_scale
    for end, lower, upper in (("min", "min_lower", "min"), ("max", "max", "max_upper")):
        apart = np.maximum(T[lower] - R[upper], R[lower] - T[upper])
        assert np.all(apart <= tol), f"{end} intervals do not meet on rows {list(T.index[apart > tol])}"
    err = np.maximum(np.abs(T["max"] - R["max"]), np.abs(T["min"] - R["min"]))
    assert np.all(err <= T["width"] + R["width"] + tol)
    ok = (T["status"] != "rattler") & R["eta"].notna()
    assert np.all(T.loc[ok, "eta_lower"] <= R.loc[ok, "eta_upper"] + 1e-7)
    assert np.all(R.loc[ok, "eta_lower"] <= T.loc[ok, "eta_upper"] + 1e-7)
    return float(err.max())


@pytest.fixture(scope="module")
def packing():
    return jammed(60, 2, pressure=1e-2, seed=1)


@pytest.mark.parametrize("backend, error", [("osqp", 1e-3), pytest.param("osqp", 1e-4, marks=pytest.mark.slow),
                                            ("clarabel", 1e-3)])
def test_loose_errors_contain_highs(packing, backend, error):
    model = build_model(packing)
    exact = bounds(model, exact=True, backend="highs")
    fast = bounds(model, error=error, backend=backend)
    err = check_against(fast, exact, model)
    assert fast.status == "certified" and fast.worst_width <= error * fast.mean_force * (1 + 1e-9)
    # the truth lies in the fast interval (width <= error <f>) and within the exact row's own certified
    # width of its vertex value: that is the most the two can differ. Widths reach 0.997 of the error here
    # depending on the order the threads take the chains, so `err <= error <f>` alone failed once (issue 33)
    assert err <= error * fast.mean_force + float(exact.table["width"].max()) + VERTEX_TOL * model.force_scale
    assert fast.residuals.max <= 1e-9
    first = fast.paths[0]
    assert first == ("admm" if backend == "osqp" else "ipm") and fast.n_solves[first] > 0


def test_tolerance_reaches_the_first_path(packing):
    """A loose solver tolerance leaves wide intervals (escalated); a tight one certifies on the first path."""
    model = build_model(packing)
    loose = bounds(model, error=1e-6, options=SolverOptions(tolerance=1e-3), workers=1)
    tight = bounds(model, error=1e-6, options=SolverOptions(tolerance=1e-11), workers=1)
    assert loose.n_solves["exact"] > tight.n_solves["exact"]
    assert loose.status == tight.status == "certified"


def test_frictional_subset(packing):
    model = build_model(packing, mu=0.5)
    ids = np.sort(np.random.default_rng(7).choice(model.network.contact_id, 8, replace=False))
    exact = bounds(model, exact=True, backend="highs", contacts=ids)
    fast = bounds(model, error=1e-3, backend="osqp", contacts=ids)
    assert set(fast.table.index.get_level_values("contact")) == set(ids.tolist())
    check_against(fast, exact, model)


def test_bad_options(packing):
    model = build_model(packing)
    with pytest.raises(ModelError, match="unknown backend"):
        bounds(model, backend="gurobi")
    with pytest.raises(ModelError, match="unknown components"):
        bounds(model, components=("t",))
    with pytest.raises(ModelError, match="exact"):
        bounds(model, exact=True, backend="osqp")
    with pytest.raises(ModelError, match="tolerance"):
        bounds(model, options=SolverOptions(tolerance=-1.0))
    cone = build_model(jammed(20, 3, pressure=1e-2, seed=1), mu=0.5)
    with pytest.raises(ModelError, match="LPs only"):
        bounds(cone, backend="osqp")


@pytest.mark.slow
def test_cone_model_at_a_loose_error():
    model = build_model(jammed(30, 3, pressure=1e-2, seed=2), mu=0.5)
    ids = model.network.contact_id[:6]
    exact = bounds(model, error=1e-9, contacts=ids)
    fast = bounds(model, error=1e-3, contacts=ids)
    T, R = fast.table, exact.table.loc[fast.table.index]
    tol = 1e-8 * model.force_scale
    assert np.all(T["max"] <= R["max_upper"] + tol) and np.all(R["max"] <= T["max_upper"] + tol)
    assert np.all(T["min_lower"] <= R["min"] + tol) and np.all(R["min_lower"] <= T["min"] + tol)
