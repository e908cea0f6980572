"""A status is a claim: what the bounds engine proves, what it reports, and what every option reaches.

- a box that cannot be proven (one contact's trace weight a~_c <= 0) is not used: the rotated-normal
  counterexample, where a box W / a~_c would cap max fn at 27 while the exact max is 318.26;
- open networks and NaN widths are never certified; ``exact`` needs finite vertex certificates;
- every solver call is counted, on every path;
- every ``fneopt bounds`` option reaches :func:`fneopt.bounds` or is refused in one line (exit 2),
  and every mode prints strict JSON.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import fneopt.sweep
from fneopt.cli import main
from fneopt.errors import ModelError
from fneopt.io import save_network
from fneopt.model import build_model
from fneopt.network import Network
from fneopt.scenes import groove, triangular
from fneopt.scenes.jammed import jammed
from fneopt.solve import SolverOptions
from fneopt.solve.duality import variable_box
from fneopt.sweep import bounds
from fneopt.sweep import paths as paths_mod

#: the exact max fn of contacts 18-26 of the rotated-normal network (HiGHS vertex, 2 decimals)
ROTATED_MAX = 318.26
#: how far HiGHS's vertices may sit off the exact optimum (its feasibility tolerance 1e-7; units of <f>)
HIGHS_VERTEX_TOL = 1e-6


def rotated_normals() -> Network:
    """``triangular(3)`` with the first 18 normals rotated by 60 degrees: a~_c < 0 for them at mu = 10."""
    lattice = triangular(3)
    normal = lattice.normal.copy()
    c, s = np.cos(np.pi / 3), np.sin(np.pi / 3)
    normal[:18] = normal[:18] @ np.array([[c, s], [-s, c]])
    return Network.from_arrays(lattice.position, lattice.radius, lattice.i, lattice.j, box=lattice.box,
                               branch=lattice.branch, normal=normal)


def strict_loads(text: str):
    def refuse(token):
        raise ValueError(f"non-strict JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def claims_only_what_it_proved(result) -> None:
    """certified / exact only with every live width finite and within the error."""
    live = result.table[result.table["status"] != "rattler"]
    widths = live["width"].to_numpy(float)
    proven = bool(np.all(widths <= result.error * result.mean_force * (1 + 1e-9)))
    assert (result.status in ("certified", "exact")) == proven, (result.status, widths.max())
    assert result.uncertified == int(np.sum(~(widths <= result.error * result.mean_force * (1 + 1e-9))))
    if result.status == "exact":
        assert set(live["path_max"]) <= {"exact", "simplex"}


# ---------------------------------------------------------------------------- the box


def test_a_contact_with_negative_trace_weight_voids_the_box():
    model = build_model(rotated_normals(), mu=10.0)
    box = variable_box(model)
    assert np.any(box.effective <= 0)
    assert not box.finite and np.all(np.isinf(box.fn_max)) and "a~_c <= 0" in box.source
    # the same lattice without the rotation keeps its trace box
    assert variable_box(build_model(triangular(3), mu=10.0)).finite


@pytest.mark.parametrize("kwargs", [{}, {"exact": True}, {"exact": True, "backend": "highs"},
                                    {"backend": "osqp", "error": 1e-3}, {"backend": "clarabel", "error": 1e-3}])
def test_rotated_normal_counterexample_in_every_mode(kwargs):
    model = build_model(rotated_normals(), mu=10.0)
    result = bounds(model, workers=1, **kwargs)
    claims_only_what_it_proved(result)
    n = result.for_component("n")
    # every interval contains the exact max, and the attained value is the vertex's
    assert np.all(n["max_upper"].iloc[18:27] >= ROTATED_MAX - 0.005)
    np.testing.assert_allclose(n["max"].iloc[18:27], ROTATED_MAX, atol=0.005)
    assert result.box.startswith("none")


# ---------------------------------------------------------------------------- statuses


def test_without_a_finite_certificate_the_status_says_uncertified(tmp_path, capsys):
    """No box (here: rotated normals; likewise open networks): only intervals whose multipliers are dual
    feasible to rounding are finite; the text summary prints the status, never 'certified' for the rest.
    The standard formulation (fn, ft, Coulomb rows) leaves one such interval open here."""
    standard = SolverOptions(formulation="standard")
    result = bounds(build_model(rotated_normals(), mu=10.0), workers=1, options=standard)
    claims_only_what_it_proved(result)
    assert result.status == "uncertified" and result.worst_width == np.inf
    path = tmp_path / "rotated.json"
    save_network(rotated_normals(), path)
    assert main(["bounds", str(path), "--mu", "10", "--formulation", "standard"]) == 0
    text = capsys.readouterr().out
    assert "UNCERTIFIED" in text and "every bound within" not in text
    # vertices whose certificates stay open go on to the tight interior point: whatever that proves, not "exact"
    assert main(["bounds", str(path), "--mu", "10", "--exact", "--json", "--formulation", "standard"]) == 0
    out = strict_loads(capsys.readouterr().out)
    assert out["status"] in ("certified", "uncertified") and out["n_solves_by_path"]["ipm-tight"] > 0


def test_split_multipliers_certify_without_a_box():
    """The split formulation's multipliers are dual feasible by construction: the same rotated network
    is certified, and every interval contains HiGHS's vertex value."""
    model = build_model(rotated_normals(), mu=10.0)
    result = bounds(model, workers=1)
    claims_only_what_it_proved(result)
    assert result.status == "certified"
    vertex = bounds(model, workers=1, exact=True, backend="highs").table
    slack = HIGHS_VERTEX_TOL * result.mean_force
    table = result.table
    assert np.all(vertex["max"] >= table["max"] - slack) and np.all(vertex["max"] <= table["max_upper"] + slack)
    assert np.all(vertex["min"] <= table["min"] + slack) and np.all(vertex["min"] >= table["min_lower"] - slack)
    normal_max = table.xs("n", level="component")["max"].to_numpy()
    assert np.allclose(normal_max[18:27], ROTATED_MAX, rtol=1e-5)


def test_formulation_reaches_clarabel_or_is_refused():
    model = build_model(rotated_normals(), mu=10.0)
    with pytest.raises(ModelError, match="formulation 'split' is Clarabel's"):
        bounds(model, backend="cvxpy", options=SolverOptions(formulation="split"), workers=1)
    with pytest.raises(ModelError, match="formulation 'split' needs a 2D model with friction"):
        bounds(build_model(triangular(3)), options=SolverOptions(formulation="split"), workers=1)
    with pytest.raises(ModelError, match="formulation must be"):
        bounds(model, options=SolverOptions(formulation="pq"), workers=1)


def test_open_network_is_certified_only_by_finite_certificates():
    """The ball in a groove: no box, but its vertex multipliers are dual feasible to rounding."""
    from fneopt.scenes.groove import groove_bounds

    result = bounds(build_model(groove(90.0, 2.0), mu=0.3), workers=1)
    claims_only_what_it_proved(result)
    ref = groove_bounds(90.0, 2.0, 0.3)
    n = result.for_component("n")
    eps = 1e-12 * ref["fn_left"][1]  # the certificates hold up to rounding
    assert n["min_lower"].iloc[0] - eps <= ref["fn_left"][0] <= n["min"].iloc[0] + eps
    assert n["max"].iloc[0] - eps <= ref["fn_left"][1] <= n["max_upper"].iloc[0] + eps


def test_nan_widths_are_never_certified(monkeypatch):
    model = build_model(jammed(40, 2, pressure=1e-2, seed=2))
    real = paths_mod.ObjectiveSolver._attempt
    state = {"done": False}

    def nan_once(self, path, c, sense, start=None):
        answer = real(self, path, c, sense, start)
        if not state["done"] and sense == "max" and not isinstance(answer, str):
            state["done"] = True
            return paths_mod.Answer(answer.lower, float("nan"), answer.x, answer.path, answer.solves, answer.residuals)
        return answer

    monkeypatch.setattr(paths_mod.ObjectiveSolver, "_attempt", nan_once)
    result = bounds(model, workers=1)
    assert state["done"]
    assert result.status == "uncertified" and result.uncertified == 1 and result.worst_width == np.inf
    assert (result.table["status"] == "uncertified").sum() == 1
    claims_only_what_it_proved(result)


def test_the_vertex_path_starts_from_the_interior_point_it_follows(monkeypatch):
    """An ``ipm`` answer wider than the error hands its point to the crossover (no second
    interior-point solve); the vertices are those of a vertex sweep from its own starts."""
    from fneopt.solve.crossover_backend import CrossoverSession

    model = build_model(jammed(40, 2, pressure=1e-2, seed=2))
    starts = []
    real = CrossoverSession.minimize

    def spy(self, c, start=None):
        starts.append(start is not None)
        return real(self, c, start=start)

    monkeypatch.setattr(CrossoverSession, "minimize", spy)
    # a loose first-path tolerance: its intervals stay wider than 1e-6, so every one goes on to a vertex
    # (a subset: its wide answers escalate at once, not after the recertification of a whole sweep)
    some = tuple(int(c) for c in model.network.contact_id[:6])
    result = bounds(model, contacts=some, workers=1, options=SolverOptions(tolerance=1e-3))
    assert len(starts) >= result.n_solves["exact"] > 0 and all(starts)  # (the aggregate minima count apart)
    assert result.status == "certified"
    claims_only_what_it_proved(result)
    cold = bounds(model, contacts=some, workers=1, exact=True)
    scale = result.mean_force
    for end in ("min", "max"):
        np.testing.assert_allclose(result.table[end], cold.table[end], rtol=0, atol=1e-6 * scale)


# ---------------------------------------------------------------------------- solve counts


@pytest.mark.parametrize("kwargs", [{}, {"exact": True}, {"backend": "highs"}, {"backend": "osqp", "error": 1e-3}])
def test_solve_counts_equal_the_solver_calls(monkeypatch, kwargs):
    calls = {"n": 0}
    real_get = paths_mod.get_backend

    class Counting:
        def __init__(self, session):
            self._session = session

        def minimize(self, c, start=None):
            calls["n"] += 1
            return self._session.minimize(c) if start is None else self._session.minimize(c, start=start)

    class Backend:
        def __init__(self, name):
            self._backend = real_get(name)

        def open(self, model, options=None):
            return Counting(self._backend.open(model, options))

    monkeypatch.setattr(paths_mod, "get_backend", Backend)
    model = build_model(jammed(30, 2, pressure=1e-2, seed=2), mu=0.4)
    result = bounds(model, workers=2, **kwargs)
    assert result.total_solves == calls["n"] > 0
    used = {k for k, v in result.n_solves.items() if v and k != "aggregate"}
    assert used <= set(result.paths) | {"ipm-tight"}  # the fallback when no routed path returns a point


# ---------------------------------------------------------------------------- the command line


@pytest.fixture
def jam_file(tmp_path):
    path = tmp_path / "jam.json"
    save_network(jammed(30, 2, pressure=1e-2, seed=2), path)
    return path


PASS_THROUGH = [
    ([], {"error": 1e-6, "exact": False, "backend": None}),
    (["--error", "1e-4"], {"error": 1e-4}),
    (["--exact"], {"exact": True}),
    (["--solver", "highs"], {"backend": "highs"}),
    (["--fast", "osqp"], {"backend": "osqp", "error": 1e-3}),
    (["--fast", "clarabel", "--error", "1e-2"], {"backend": "clarabel", "error": 1e-2}),
    (["--contacts", "1,5"], {"contacts": (1, 5)}),
    (["--region", "0,0.5,0,1"], {"region": ((0.0, 0.5), (0.0, 1.0))}),
    (["--components", "n"], {"components": ("n",)}),
    (["--sample", "5", "--seed", "3"], {"sample": 5, "seed": 3}),
    (["--sample", "5", "--seed", "3", "--eta-error", "0.1"], {"eta_error": 0.1}),
    (["--normalisation", "midrange"], {"normalisation": "midrange"}),
    (["--workers", "1"], {"workers": 1}),
    (["--dask"], {"dask": True}),
    (["--scheduler", "tcp://127.0.0.1:1"], {"scheduler": "tcp://127.0.0.1:1"}),
    (["--checkpoint", "ck"], {"checkpoint": "ck"}),
    (["--progress"], {"progress": True}),
    (["--tolerance", "1e-7", "--max-iter", "50", "--time-limit", "9"], {}),
    (["--formulation", "standard"], {}),
]


@pytest.mark.parametrize("argv, expected", PASS_THROUGH)
def test_every_option_reaches_the_engine(jam_file, monkeypatch, argv, expected):
    seen = {}

    def spy(model, **kwargs):
        seen.update(kwargs)
        raise SystemExit(0)

    monkeypatch.setattr(fneopt.sweep, "bounds", spy)
    with pytest.raises(SystemExit):
        main(["bounds", str(jam_file), *argv])
    for key, value in expected.items():
        assert seen[key] == value, key
    if "--tolerance" in argv:
        assert (seen["options"].tolerance, seen["options"].max_iter, seen["options"].time_limit) == (1e-7, 50, 9.0)
    assert seen["options"].formulation == ("standard" if "--formulation" in argv else "auto")


REFUSED = [
    (["--exact", "--fast", "osqp"], "--exact and --fast"),
    (["--fast", "osqp", "--solver", "highs"], "drop --solver"),
    (["--eta-error", "0.1"], "--eta-error needs --sample"),
    (["--sample", "5"], "--sample needs --seed"),
    (["--seed", "3"], "--seed draws"),
    (["--tolerance", "-1"], "--tolerance"),
    (["--max-iter", "-1"], "--max-iter"),
    (["--exact", "--solver", "osqp"], "exact (vertex) bounds run on"),
    (["--solver", "cvxpy", "--exact"], "exact (vertex) bounds run on"),
    (["--solver", "cvxpy", "--formulation", "split"], "is Clarabel's"),
    (["--formulation", "split"], "needs a 2D model with friction"),
]


@pytest.mark.parametrize("argv, message", REFUSED)
def test_refused_options_are_one_line_and_exit_2(jam_file, capsys, argv, message):
    try:
        code = main(["bounds", str(jam_file), *argv])
    except SystemExit as exc:  # argparse refuses malformed values itself
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_dask_without_the_extra_is_refused_in_one_line(jam_file, capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name in ("dask", "distributed") else real(name, *a))
    assert main(["bounds", str(jam_file), "--dask"]) == 2
    err = capsys.readouterr().err
    assert "fneopt[dask]" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("argv", [[], ["--exact"], ["--solver", "highs"], ["--solver", "cvxpy"], ["--fast", "osqp"],
                                  ["--fast", "clarabel"], ["--sample", "6", "--seed", "1"],
                                  ["--sample", "6", "--seed", "1", "--eta-error", "0.05"], ["--contacts", "0,1"]])
def test_every_mode_prints_strict_json(jam_file, capsys, argv):
    assert main(["bounds", str(jam_file), "--mu", "0.3", "--workers", "1", *argv, "--json"]) == 0
    out = strict_loads(capsys.readouterr().out)
    assert out["status"] in ("exact", "certified", "uncertified", "unbounded")
    assert out["n_solves"] == sum(out["n_solves_by_path"].values())


def test_unproven_json_is_strict(tmp_path, capsys):
    path = tmp_path / "rotated.json"
    save_network(rotated_normals(), path)
    assert main(["bounds", str(path), "--mu", "10", "--json", "--formulation", "standard"]) == 0
    out = strict_loads(capsys.readouterr().out)
    assert out["status"] == "uncertified" and out["worst_width"] is None and out["uncertified"] > 0
