"""3D cone bounds (issue 36): the smaller Clarabel form solves the same set, and minima skipped because another
network proved them equal the minima solved one by one.

Tolerances relative to the mean normal force <f>: SAME_SET_TOL for two interior-point optima of one objective
(Clarabel's own tolerance 1e-9 on objectives of size ~<f>), and each bound's certified error ERROR.
"""

from __future__ import annotations

import numpy as np
import pytest

from fneopt.model import build_model
from fneopt.scenes.jammed import jammed
from fneopt.solve import SolverOptions
from fneopt.solve.clarabel_backend import ClarabelSession, conic_form
from fneopt.sweep import bounds
from fneopt.sweep.paths import ObjectiveSolver, PathSettings, route
from fneopt.sweep.repair import Certifier

#: two Clarabel optima of the same objective at tolerance 1e-9, relative to <f>
SAME_SET_TOL = 1e-6
#: certified error of the sweep (units of <f>)
ERROR = 1e-6


@pytest.fixture(scope="module")
def cone_model():
    return build_model(jammed(80, 3, pressure=2e-2, seed=4), mu=0.5)


def test_conic_form_leaves_out_only_the_rows_the_cones_imply(cone_model, monkeypatch):
    A_full, _, cones_full = conic_form(cone_model)
    A_small, _, cones_small = conic_form(cone_model, drop_implied=True)
    m = cone_model.n_contacts
    assert A_full.shape[0] - A_small.shape[0] == m
    assert dict(cones_full)["nonneg"] - dict(cones_small)["nonneg"] == m
    # a frictionless model has no cones: nothing is implied, nothing left out
    plain = build_model(jammed(80, 3, pressure=2e-2, seed=4))
    assert conic_form(plain, drop_implied=True)[0].shape == conic_form(plain)[0].shape
    # the same set: equal optima of maxima and minima of normal forces
    import fneopt.solve.clarabel_backend as cb

    mean = None
    rng = np.random.default_rng(0)
    for k in rng.choice(m, 4, replace=False):
        values = []
        for drop in (False, True):
            monkeypatch.setattr(cb, "DROP_IMPLIED", drop)
            session = ClarabelSession(cone_model, SolverOptions(tolerance=1e-9))
            c = np.zeros(cone_model.n_vars)
            c[k] = 1.0
            out_max, out_min = session.minimize(-c), session.minimize(c)
            assert out_max.status.value == "optimal" and out_min.status.value == "optimal"
            values.append((-out_max.objective, out_min.objective))
            mean = float(np.mean(out_max.x[:m]))
        assert np.allclose(values[0], values[1], rtol=0, atol=SAME_SET_TOL * mean)


def test_the_runner_leaves_out_what_skip_proves(cone_model):
    from fneopt.sweep.runner import Stage, chunk_runner

    cert = Certifier(cone_model, method="relative-interior", solver="clarabel")
    settings = PathSettings(1e-6, route(cone_model, None, False))
    objectives = [(k, -1) for k in range(12)]
    asked = []

    def skip(col, sense):
        asked.append((col, sense))
        return col % 3 != 0  # keeps 0, 3, 6, 9

    with chunk_runner(cone_model, cert, settings, 2, None, False, None, None, 4) as run:
        chunks = list(run(objectives, Stage("minima"), skip=skip))
    solved = sorted(int(c) for chunk in chunks for c in chunk["cols"])
    assert solved == [0, 3, 6, 9]
    assert sorted(asked) == objectives
    assert all(int(chunk["solves"].sum()) == len(chunk["cols"]) for chunk in chunks)


@pytest.mark.slow
def test_minima_skipped_by_other_networks_equal_the_solved_ones(cone_model):
    result = bounds(cone_model, components=("n",), workers=1, error=ERROR)
    assert result.status == "certified"
    table = result.for_component("n")
    live = table[table["status"] != "rattler"]
    # the independent reference: every minimum solved on its own
    cert = Certifier(cone_model, method="relative-interior", solver="clarabel")
    error = ERROR * result.mean_force / cone_model.force_scale
    solver = ObjectiveSolver(cone_model, cert, PathSettings(error, route(cone_model, None, False)))
    ids = cone_model.network.contact_id
    for cid, row in live.iterrows():
        k = int(np.flatnonzero(ids == cid)[0])
        c = np.zeros(cone_model.n_vars)
        c[k] = 1.0
        ans = solver.solve(c, "min")
        lo, hi = ans.lower * cone_model.force_scale, ans.upper * cone_model.force_scale
        # both intervals contain the exact minimum: they overlap
        assert row["min_lower"] <= hi + 1e-12 and lo <= row["min"] + 1e-12, (cid, row["min_lower"], row["min"], lo, hi)
        assert row["min"] - lo <= 2 * ERROR * result.mean_force
    assert result.mins_proven >= result.mins_skipped
