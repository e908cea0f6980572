"""The command line: scenes, info, bounds, and one-line errors with non-zero exits."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from fneopt.cli import EXIT_INFEASIBLE, EXIT_INPUT, main


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fneopt.cli", *args], capture_output=True, text=True, timeout=300)


@pytest.fixture
def tri(tmp_path):
    path = tmp_path / "tri.json"
    assert main(["scene", "triangular", "--L", "6", "--out", str(path)]) == 0
    return path


def test_info_json_keys(tri, capsys):
    capsys.readouterr()
    assert main(["info", str(tri), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    for key in ("grains", "contacts", "z", "rattlers", "n_w", "n_w_counting"):
        assert key in info
    assert info["grains"] == 36 and info["contacts"] == 108 and info["n_w"] == 35 and info["rattlers"] == 0


def test_bounds_csv_columns_and_values(tri, tmp_path, capsys):
    out = tmp_path / "bounds.csv"
    assert main(["bounds", str(tri), "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "certified" and summary["max_residual"] < 1e-9
    assert summary["worst_width_over_f"] <= summary["error"] == 1e-6
    df = pd.read_csv(out)
    assert list(df.columns) == ["contact", "component", "i", "j", "min", "max", "eta", "min_lower", "max_upper",
                                "width", "eta_lower", "eta_upper", "status", "path_min", "path_max"]
    assert len(df) == 108
    assert np.allclose(df["max"], 6.0, atol=1e-6) and np.allclose(df["min"], 0.0, atol=1e-6)
    assert np.all(df["max_upper"] >= 6.0 - 1e-12) and np.all(df["min_lower"] <= 1e-12)


def test_bounds_exact_and_selection_options(tri, tmp_path, capsys):
    out = tmp_path / "bounds.csv"
    assert main(["bounds", str(tri), "--exact", "--contacts", "0,3", "--components", "n", "--out", str(out),
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "exact" and summary["selection"]["selected_contacts"] == 2
    df = pd.read_csv(out)
    assert df["contact"].tolist() == [0, 3] and np.allclose(df["max"], 6.0, atol=1e-9)
    assert main(["bounds", str(tri), "--sample", "10", "--seed", "3", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["sampled_eta"]["sampled"] == 10 and summary["sampled_eta"]["estimate"]["n"] == pytest.approx(2.0)


def test_bounds_frictional_has_tangential_rows(tri, tmp_path):
    out = tmp_path / "b.csv"
    assert main(["bounds", str(tri), "--mu", "0.3", "--out", str(out)]) == 0
    df = pd.read_csv(out)
    assert set(df["component"]) == {"n", "t"}


def test_groove_scene_and_pressure_on_open_network_is_refused(tmp_path, capsys):
    path = tmp_path / "g.json"
    assert main(["scene", "groove", "--opening", "60", "--out", str(path)]) == 0
    capsys.readouterr()
    assert main(["bounds", str(path), "--pressure", "1"]) == EXIT_INPUT
    err = capsys.readouterr().err
    assert err.startswith("fneopt: error:") and "periodic box" in err and len(err.strip().splitlines()) == 1


def test_infeasible_stress_exit_code(tri, capsys):
    assert main(["bounds", str(tri), "--stress", "1,1,1.5"]) == EXIT_INFEASIBLE
    err = capsys.readouterr().err
    assert "infeasible" in err and "stress" in err


@pytest.mark.parametrize("args, text", [
    (["info", "missing.json"], "missing.json"),
    (["bounds", "{net}", "--mu", "-1"], "argument --mu: takes a finite number >= 0"),
    (["bounds", "{net}", "--stress", "1,x,0"], "--stress takes numbers"),
    (["bounds", "{net}", "--stress", "measured"], "recorded contact forces"),
    (["bounds", "{net}", "--solver", "nope"], "unknown solver"),
    (["bounds", "{net}", "--contacts", "0,999"], "unknown contact ids"),
    (["bounds", "{net}", "--contacts", "a,b"], "--contacts takes contact ids"),
    (["bounds", "{net}", "--components", "x"], "--components takes"),
    (["bounds", "{net}", "--region", "0,1,0"], "--region takes 2 numbers per axis"),
    (["bounds", "{net}", "--error", "-1"], "argument --error: takes a finite number > 0"),
    (["bounds", "{net}", "--sample", "5"], "--sample needs --seed"),
    (["bounds", "{net}", "--eta-error", "0.1"], "--eta-error needs --sample"),
    (["bounds", "{net}", "--normalisation", "banana"], "argument --normalisation: takes auto"),
    (["bounds", "{net}", "--workers", "0"], "argument --workers/--threads: takes a whole number >= 1"),
    (["info", "{bad}"], "grains.radius"),
])
def test_errors_are_one_line_without_traceback(tri, tmp_path, args, text):
    bad = tmp_path / "bad.json"
    doc = json.loads(tri.read_text())
    doc["grains"]["radius"][3] = -1.0
    bad.write_text(json.dumps(doc))
    argv = [a.format(net=tri, bad=bad) for a in args]
    proc = run_cli(*argv)
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr
    assert proc.stderr.startswith("fneopt: error:") and text in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_solver_failure_is_a_typed_error_and_exit_4(tri, capsys):
    from fneopt.errors import SolverError

    # a cone model has no simplex to fall back on: one interior-point iteration fails on both paths
    from fneopt.io import load_network, save_network
    from fneopt.model import build_model
    from fneopt.scenes.jammed import jammed
    from fneopt.solve import SolverOptions
    from fneopt.sweep import bounds

    cone = tri.parent / "cone.json"
    save_network(jammed(12, 3, pressure=1e-2, seed=1), cone)
    with pytest.raises(SolverError, match="iteration_limit"):
        bounds(build_model(load_network(cone), mu=0.5), options=SolverOptions(max_iter=1))
    capsys.readouterr()
    assert main(["bounds", str(cone), "--mu", "0.5", "--max-iter", "1"]) == 4
    err = capsys.readouterr().err
    assert err.startswith("fneopt: error: solver ipm/ipm-tight failed") and len(err.strip().splitlines()) == 1


def test_stress_measured_and_balanced_from_recorded_forces(tmp_path, capsys):
    path = tmp_path / "jam.json"
    assert main(["scene", "jammed", "--n", "40", "--pressure", "0.05", "--seed", "2", "--out", str(path)]) == 0
    for option in ("measured", "balanced"):
        capsys.readouterr()
        assert main(["bounds", str(path), "--stress", option, "--json"]) == 0
        summary = json.loads(capsys.readouterr().out)
        assert summary["max_residual"] < 1e-6


def test_bounds_fast_mode_reports_intervals_that_hold_the_exact_bounds(tmp_path, capsys):
    from fneopt.io import save_network
    from fneopt.scenes.jammed import jammed

    net = tmp_path / "jam.json"
    save_network(jammed(40, 2, pressure=1e-2, seed=2), net)
    exact, fast = tmp_path / "exact.csv", tmp_path / "fast.csv"
    assert main(["bounds", str(net), "--solver", "highs", "--out", str(exact)]) == 0
    capsys.readouterr()
    assert main(["bounds", str(net), "--fast", "clarabel", "--tolerance", "1e-6", "--out", str(fast), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "certified" and summary["error"] == 1e-3 and summary["worst_width_over_f"] > 0
    assert summary["paths"] == ["ipm", "exact", "ipm-tight"] and summary["n_solves_by_path"]["ipm"] > 0
    e = pd.read_csv(exact).set_index(["contact", "component"])
    f = pd.read_csv(fast).set_index(["contact", "component"]).loc[e.index]
    slack = 1e-9 * float(e["max"].mean())
    assert (f["max"] <= e["max"] + slack).all() and (e["max"] <= f["max_upper"] + slack).all()
    assert (f["min_lower"] <= e["min"] + slack).all() and (e["min"] <= f["min"] + slack).all()
    assert float((f["max"] - e["max"]).abs().max()) <= summary["worst_width"] + slack
