"""The bounds engine (fneopt.bounds): exact references, certified widths, statuses, selection, resume."""

from __future__ import annotations

import numpy as np
import pytest

from fneopt.errors import ModelError
from fneopt.model import build_model
from fneopt.scenes import groove, triangular
from fneopt.scenes.jammed import jammed
from fneopt.sweep import bounds
from fneopt.sweep.checkpoint import CheckpointError
from fneopt.sweep.paths import ipm_tolerance

#: the sweep's default certified error, <f>
ERROR = 1e-6


@pytest.fixture(scope="module")
def jam_model():
    return build_model(jammed(60, 2, pressure=1e-2, seed=3))


@pytest.fixture(scope="module")
def jam_friction_model():
    return build_model(jammed(50, 2, pressure=1e-2, seed=4), mu=0.5)


def _check_against(result, reference, f_mean):
    """Every certified bound within its own width of the vertex value, and every width within the error."""
    a = result.table
    b = reference.table.loc[a.index]
    live = a["status"] != "rattler"
    err = np.maximum(np.abs(a["min"] - b["min"]), np.abs(a["max"] - b["max"]))[live]
    assert result.status == "certified"
    assert result.worst_width <= ERROR * result.mean_force * (1 + 1e-9)
    # the exact value lies inside the certified interval (vertex values carry ~1e-9 of their own)
    assert np.all(a.loc[live, "min_lower"] <= b.loc[live, "min"] + 1e-9 * f_mean)
    assert np.all(a.loc[live, "max_upper"] >= b.loc[live, "max"] - 1e-9 * f_mean)
    assert float(err.max()) <= ERROR * f_mean


def test_triangular_lattice_min_zero_max_L():
    L = 6
    result = bounds(build_model(triangular(L)), workers=2)
    n = result.for_component("n")
    assert result.status == "certified"
    assert np.all(np.abs(n["min"]) <= ERROR * result.mean_force)
    assert np.all(np.abs(n["max"] - L) <= ERROR * result.mean_force)
    assert np.all(n["max_upper"] >= L - 1e-12) and np.all(n["min_lower"] <= 1e-12)


def test_frictionless_jammed_matches_vertex_bounds(jam_model):
    exact = bounds(jam_model, exact=True, backend="highs")
    result = bounds(jam_model, workers=2)
    _check_against(result, exact, result.mean_force)
    assert result.mins_proven > 0
    assert result.eta_mean == pytest.approx(exact.eta_mean, abs=1e-5)


def test_frictional_jammed_matches_vertex_bounds(jam_friction_model):
    exact = bounds(jam_friction_model, exact=True, backend="highs")
    result = bounds(jam_friction_model, workers=2)
    _check_against(result, exact, result.mean_force)
    assert set(result.table.index.get_level_values("component")) == {"n", "t"}


def test_exact_mode_is_vertex_exact(jam_model):
    exact = bounds(jam_model, exact=True, backend="highs")
    result = bounds(jam_model, exact=True, workers=1)
    assert result.status == "exact" and result.n_solves["exact"] > 0 and result.n_solves["ipm"] == 0
    a, b = result.table, exact.table.loc[result.table.index]
    assert np.max(np.abs(a["max"] - b["max"])) <= 1e-7 * result.mean_force


def test_groove_closed_form_open_boundaries():
    # open network, loaded by gravity: no stress-trace box, so the certificate may not be finite;
    # the values are still those of the closed form and the status says whether they are certified
    from fneopt.scenes.groove import groove_bounds

    result = bounds(build_model(groove(90.0, 2.0), mu=0.3), workers=1)
    ref = groove_bounds(90.0, 2.0, 0.3)
    t = result.table
    assert t.loc[(0, "n"), "min"] == pytest.approx(ref["fn_left"][0], rel=1e-6)
    assert t.loc[(0, "n"), "max"] == pytest.approx(ref["fn_left"][1], rel=1e-6)
    assert t.loc[(0, "t"), "max"] == pytest.approx(ref["ft_left"][1], rel=1e-6)
    # no finite box: certified only where the multipliers are dual feasible to rounding (finite widths)
    assert "open boundaries" in result.box
    widths_ok = bool((t["width"] <= result.error * result.mean_force).all())
    assert (result.status == "certified") == widths_ok
    assert (t.loc[~(t["width"] <= result.error * result.mean_force), "status"] == "uncertified").all()


def test_selection_contacts_components_and_rattlers():
    lattice = triangular(4)
    model = build_model(lattice)
    result = bounds(model, contacts=(0, 5, 7), workers=1)
    assert sorted(set(result.table.index.get_level_values("contact"))) == [0, 5, 7]
    with pytest.raises(ModelError, match="unknown contact ids"):
        bounds(model, contacts=(0, 999))
    with pytest.raises(ModelError, match="unknown components"):
        bounds(model, components=("t",))


def test_selection_region_in_cell_coordinates(jam_friction_model):
    region = ((0.0, 0.5), (0.0, 1.0))
    result = bounds(jam_friction_model, region=region, components=("n",), workers=1)
    net = jam_friction_model.network
    point = net.position[net.i] + 0.5 * net.branch
    frac = np.linalg.solve(np.asarray(net.box).T, point.T).T
    frac -= np.floor(frac)
    expected = set(net.contact_id[frac[:, 0] <= 0.5].tolist())
    assert set(result.table.index.get_level_values("contact")) == expected
    assert set(result.table.index.get_level_values("component")) == {"n"}


def test_bad_arguments(jam_model):
    with pytest.raises(ModelError, match="error"):
        bounds(jam_model, error=-1.0)
    with pytest.raises(ModelError, match="workers"):
        bounds(jam_model, workers=0)
    with pytest.raises(ModelError, match="normalisation"):
        bounds(jam_model, normalisation="banana")
    with pytest.raises(ModelError, match="ForceModel"):
        bounds(jam_model.network)


def test_checkpoint_resume_loads_every_chunk(jam_model, tmp_path):
    first = bounds(jam_model, workers=2, checkpoint=tmp_path / "ck")
    assert first.chunks_written > 0 and first.chunks_loaded == 0
    again = bounds(jam_model, workers=1, checkpoint=tmp_path / "ck")
    assert again.chunks_loaded == first.chunks_written and again.chunks_written == 0
    assert again.n_solves["ipm"] == first.n_solves["ipm"]
    cols = ["min", "max", "min_lower", "max_upper"]
    np.testing.assert_array_equal(again.table[cols].to_numpy(), first.table[cols].to_numpy())
    with pytest.raises(CheckpointError, match="another sweep"):
        bounds(jam_model, error=1e-4, checkpoint=tmp_path / "ck")


def test_ipm_tolerance_follows_the_error():
    assert ipm_tolerance(1e-6) == pytest.approx(2e-10)
    assert ipm_tolerance(1e-20) == 1e-12 and ipm_tolerance(1.0) == 1e-5


def test_upper_bound_with_proven_maxima_is_valid_and_tighter(jam_model, rng):
    from fneopt.solve import SolverOptions, get_backend
    from fneopt.sweep.repair import Certifier

    exact = bounds(jam_model, exact=True, backend="highs").for_component("n")
    fn_max = exact["max"].to_numpy() / jam_model.force_scale * (1 + 1e-12)
    cert = Certifier(jam_model, method="relative-interior")
    session = get_backend("clarabel").open(jam_model, SolverOptions(tolerance=1e-6))
    for k in rng.choice(jam_model.n_contacts, 5, replace=False):
        c = np.zeros(jam_model.n_vars)
        c[k] = 1.0
        out = session.minimize(-c)
        for noise in (0.0, 1e-6, 1e-3):  # any multipliers give a valid bound
            y = out.dual_eq + noise * rng.standard_normal(out.dual_eq.shape)
            loose = cert.upper_bound(c, y)
            tight = cert.upper_bound(c, y, fn_max=fn_max)
            assert exact["max"].iloc[k] / jam_model.force_scale <= tight * (1 + 1e-12) + 1e-12
            assert tight <= loose * (1 + 1e-12) + 1e-12


def test_a_too_loose_ipm_tolerance_is_tightened_for_later_objectives(monkeypatch, jam_model):
    """The ipm width grows with size at a fixed tolerance: a subset run learns the tolerance it needs.

    With the tolerance factor at 1 (tolerance = the error itself) the first answers are wider than the
    error; the worker tightens its tolerance and re-solves instead of escalating to the vertex path. A
    user's tolerance is never changed, and a tightening that does not certify is dropped.
    """
    from fneopt.solve import SolverOptions
    from fneopt.sweep import paths

    ids = jam_model.network.contact_id[:6]
    monkeypatch.setattr(paths, "IPM_TOLERANCE_FACTOR", 1.0)
    learned = bounds(jam_model, contacts=ids, workers=1)
    given = bounds(jam_model, contacts=ids, workers=1, options=SolverOptions(tolerance=ipm_tolerance(ERROR)))
    assert learned.status == given.status == "certified"
    # given: 9 of 9 wide answers went on to the vertex path; learned: 1 (one objective still wide, measured)
    assert 2 * learned.n_solves["exact"] < given.n_solves["exact"]
    monkeypatch.setattr(paths, "IPM_TOLERANCE_RANGE", (1e-7, 1e-5))  # a floor that cannot certify
    in_vain = bounds(jam_model, contacts=ids, workers=1)
    assert in_vain.status == "certified" and in_vain.n_solves["exact"] > 0
    assert in_vain.n_solves["ipm"] == given.n_solves["ipm"] + 1  # one retune, then the worker keeps to its own
