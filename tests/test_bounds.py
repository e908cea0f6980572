"""Bounds table layout, eta normalisations, rattler rows, contact subsets and the vertex paths."""

from __future__ import annotations

import numpy as np
import pytest

from fneopt.errors import ModelError
from fneopt.model import build_model
from fneopt.network import Network
from fneopt.scenes import groove, triangular
from fneopt.sweep import bounds, eta


def test_eta_formula_and_undefined_midrange():
    out = eta(np.array([0.0, 1.0, -1.0, 0.0]), np.array([2.0, 1.0, 1.0, np.inf]), floor=1e-12)
    assert out[0] == pytest.approx(2.0) and out[1] == 0.0
    assert np.isnan(out[2]) and np.isnan(out[3])


def test_tangential_eta_uses_mean_normal_force_by_default():
    # a groove at mu = 0.3: ft ranges are asymmetric but small; auto divides them by the mean normal force
    result = bounds(build_model(groove(90.0), mu=0.3))
    t = result.table
    mean_normal = float(((t.xs("n", level="component")["min"] + t.xs("n", level="component")["max"]) / 2).mean())
    row = t.loc[(0, "t")]
    assert row["eta"] == pytest.approx((row["max"] - row["min"]) / mean_normal)
    mid = bounds(build_model(groove(90.0), mu=0.3), normalisation="midrange").table.loc[(0, "t")]
    assert mid["eta"] == pytest.approx((mid["max"] - mid["min"]) / abs((mid["max"] + mid["min"]) / 2))


def test_bad_normalisation():
    with pytest.raises(ModelError):
        bounds(build_model(triangular(4)), normalisation="banana")
    with pytest.raises(ModelError):
        bounds(build_model(triangular(4)), normalisation=-1.0)


def test_rattler_contacts_are_reported_with_zero_force():
    lattice = triangular(4)
    pos = np.vstack([lattice.position, [[0.3, 0.9]]])
    # one extra grain touching grain 0 only: a rattler with a stable contact id (48)
    net = Network.from_arrays(pos, np.full(17, 0.5), np.append(lattice.i, 0), np.append(lattice.j, 16),
                              box=lattice.box, branch=np.vstack([lattice.branch, [[0.3, 0.9]]]))
    result = bounds(build_model(net), exact=True)
    row = result.table.loc[(48, "n")]
    assert row["status"] == "rattler" and row["min"] == 0 and row["max"] == 0 and np.isnan(row["eta"])
    assert (row["i"], row["j"]) == (0, 16)
    assert result.eta_mean == pytest.approx(2.0, abs=1e-7)
    # only what is asked: a subset without the rattler has no rattler row; asking for it shows it
    model = build_model(net)
    assert list(bounds(model, contacts=[3]).table.index) == [(3, "n")]
    assert list(bounds(model, contacts=[3, 48]).table.index) == [(3, "n"), (48, "n")]
    with pytest.raises(ModelError, match="unknown contact ids \\[999\\]"):
        bounds(model, contacts=[999])


def test_contact_subset_and_components():
    model = build_model(triangular(4), mu=0.2)
    result = bounds(model, contacts=np.array([3, 7]), components=("t",))
    assert list(result.table.index) == [(3, "t"), (7, "t")]
    with pytest.raises(ModelError):
        bounds(model, components=("t1",))


def test_two_threads_give_the_same_bounds():
    model = build_model(triangular(6))
    one = bounds(model, workers=1).table
    two = bounds(model, workers=2).table
    assert np.allclose(one[["min", "max"]], two[["min", "max"]], atol=1e-9)


def test_interior_point_with_crossover_gives_the_simplex_vertices():
    """lp_method='ipm' (used by default on large LPs) must be as exact as the hot-started simplex."""
    from fneopt.scenes.jammed import jammed
    from fneopt.solve import SolverOptions

    model = build_model(jammed(40, 2, pressure=1e-2, seed=2))
    simplex = bounds(model, exact=True, backend="highs").table
    ipm = bounds(model, exact=True, backend="highs", options=SolverOptions(lp_method="ipm")).table
    scale = float(simplex["max"].mean())
    assert np.max(np.abs(ipm["max"] - simplex["max"])) <= 1e-9 * scale
    assert np.max(np.abs(ipm["min"] - simplex["min"])) <= 1e-9 * scale


def test_triangular_lattice_bounds_by_interior_point_are_exact():
    from fneopt.solve import SolverOptions

    L = 4
    table = bounds(build_model(triangular(L)), exact=True, backend="highs", options=SolverOptions(lp_method="ipm")).table
    assert np.allclose(table["max"], L, atol=1e-9)
    assert np.allclose(table["min"], 0.0, atol=1e-9)


def test_unknown_lp_method_is_refused():
    from fneopt.solve import SolverOptions

    with pytest.raises(ModelError, match="lp_method"):
        bounds(build_model(triangular(3)), backend="highs", options=SolverOptions(lp_method="barrier"))


def test_a_wrong_hot_start_is_caught_by_its_certificate_and_resolved_by_crossover(monkeypatch):
    """Simulate HiGHS returning the previous LP's vertex as 'optimal' (HiGHS issues 3194, 3294) once."""
    from fneopt.scenes.jammed import jammed
    from fneopt.solve.highs_backend import HighsSession

    model = build_model(jammed(40, 2, pressure=1e-2, seed=2))
    clean = bounds(model, exact=True, backend="highs").table
    real = HighsSession.minimize
    state = {"previous": None, "faked": 0}

    def stale_once(self, c):
        out = real(self, c)
        previous, state["previous"] = state["previous"], out
        if previous is not None and state["faked"] == 0 and c.min() < 0:
            state["faked"] += 1
            return previous  # 'optimal', feasible, verified residuals: only its duals tell it is wrong
        return out

    monkeypatch.setattr(HighsSession, "minimize", stale_once)
    result = bounds(model, exact=True, backend="highs", workers=1)
    assert state["faked"] == 1
    assert result.n_solves["exact"] >= 1  # the stale vertex's interval was wide: the crossover path redid it
    assert result.total_solves == result.n_solves["simplex"] + result.n_solves["exact"] + result.n_solves["aggregate"]
    assert result.status == "exact"
    assert np.max(np.abs(result.table["max"] - clean["max"])) <= 1e-9


def test_an_inaccurate_interior_point_solve_is_redone_by_highs(monkeypatch):
    from fneopt.scenes.jammed import jammed
    from fneopt.solve import Status
    from fneopt.solve.base import Outcome
    from fneopt.solve.clarabel_backend import ClarabelSession

    model = build_model(jammed(30, 2, pressure=1e-2, seed=2), mu=0.5)
    exact = bounds(model, exact=True, backend="highs").table
    real = ClarabelSession.minimize
    state = {"calls": 0}

    def stall_once(self, c):
        state["calls"] += 1
        if state["calls"] == 3:
            return Outcome(Status.INACCURATE, "AlmostSolved", None, float("nan"))
        return real(self, c)

    monkeypatch.setattr(ClarabelSession, "minimize", stall_once)
    result = bounds(model, backend="clarabel", workers=1)
    assert result.n_solves["exact"] >= 1  # the stalled objective went down the next path
    assert result.status == "certified"
    scale = float(exact["max"].abs().mean())
    assert np.max(np.abs(result.table["max"] - exact["max"])) <= 1e-6 * scale


def test_old_entry_points_warn_and_forward():
    """contact_bounds, fast_contact_bounds, certified_bounds and sampled_eta: one release as aliases."""
    import fneopt
    from fneopt.sweep import legacy

    model = build_model(triangular(4))
    with pytest.warns(DeprecationWarning, match="contact_bounds is deprecated"):
        old = fneopt.contact_bounds(model)
    assert old.status == "exact" and old.paths == ("simplex", "exact", "ipm-tight")
    with pytest.warns(DeprecationWarning, match="fast_contact_bounds"):
        fast = fneopt.fast_contact_bounds(model, solver="clarabel")
    assert fast.error == legacy.FAST_ERROR and fast.status == "certified"
    with pytest.warns(DeprecationWarning, match="certified_bounds"):
        cert = legacy.certified_bounds(model, error=None)
    assert cert.exact and cert.status == "exact"
    with pytest.warns(DeprecationWarning, match="sampled_eta"):
        sampled = legacy.sampled_eta(model, 5, 1)
    assert sampled.sampled.sampled == 5 and sampled.sampled.estimate["n"] == pytest.approx(2.0)
    for new in (old, fast, cert):
        np.testing.assert_allclose(new.table["max"], 4.0, atol=1e-6)
