"""The speed-vs-error study in its quick form: columns, methods, and errors that fall as they should."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

#: the quick study takes 20-30 s on this shared 2-core machine
pytestmark = pytest.mark.slow

SCRIPT = Path(__file__).resolve().parents[1] / "studies" / "speed_vs_error.py"


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    spec = importlib.util.spec_from_file_location("speed_vs_error", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path_factory.mktemp("speed_vs_error")
    assert mod.main(["--quick", "--samples", "4,8", "--out", str(out)]) == 0
    return mod, out, pd.read_csv(out / "speed_vs_error.csv")


def test_files_and_columns(quick):
    mod, out, df = quick
    assert (out / "speed_vs_error.png").stat().st_size > 0
    assert list(df.columns) == mod.COLUMNS
    assert set(df["case"]) == {"2d-frictionless", "2d-frictional", "3d-frictional"}


def test_every_method_present(quick):
    mod, _, df = quick
    for case in ("2d-frictionless", "2d-frictional"):
        sub = df[df["case"] == case]
        assert (sub["method"] == "highs").sum() == 1
        assert sorted(sub.loc[sub["method"] == "clarabel", "tolerance"]) == sorted(mod.CLARABEL_TOLS)
        assert sorted(sub.loc[sub["method"] == "osqp", "tolerance"]) == sorted(mod.OSQP_TOLS)
        assert (sub["method"] == "fast").sum() == 1
    sub = df[df["case"] == "3d-frictional"]
    assert sorted(sub.loc[sub["method"] == "pyramid-clarabel", "facets"]) == list(mod.FACETS)
    assert 1e-10 in set(sub.loc[sub["method"] == "clarabel", "tolerance"])
    assert (sub["method"] == "fast").sum() == 1
    assert not (sub["method"] == "osqp").any()  # OSQP takes no cones


def test_every_lp_counted(quick):
    _, _, df = quick
    assert np.all(df["n_lps"] > 0)
    # the loose solvers are measured alone: at error 1.0 no answer goes on to a tighter path
    alone = df[df["method"].isin(["clarabel", "osqp"]) & (df["error"] == 1.0)]
    assert len(alone) > 0 and np.all(alone["escalated"] == 0)


def test_errors_fall_with_tolerance_and_facets(quick):
    _, _, df = quick
    for case, sub in df.groupby("case"):
        cl = sub[(sub["method"] == "clarabel") & (sub["tolerance"] >= 1e-8)].sort_values("tolerance")
        err = cl["max_bound_error_over_f"].to_numpy()
        assert err[0] < err[-1], case  # 1e-8 beats 1e-4
        assert np.all(np.diff(err) > 0), case
    pyr = df[df["method"] == "pyramid-clarabel"].sort_values("facets")
    assert np.all(np.diff(pyr["max_bound_error_over_f"].to_numpy()) < 0)
    assert np.all(np.diff(pyr["max_eta_error"].to_numpy()) < 0)


def test_certified_bounds_hold(quick):
    mod, _, df = quick
    certified = df[df["method"] != "pyramid-clarabel"]
    assert len(certified) > 0 and np.all(np.isfinite(certified["certified_bound"]))
    # every measured error lies within its certified width (the 3D reference is itself certified to 1e-8 <f>)
    assert np.all(certified["certified_bound"] >= certified["max_bound_error_over_f"] - 1e-8)
    fast = df[df["method"] == "fast"]
    assert np.all(fast["certified_bound"] <= mod.FAST_ERROR * (1 + 1e-9))


def test_sampled_eta_against_the_full_sweep(quick):
    mod, out, _ = quick
    sampled = pd.read_csv(out / "sampled_eta.csv")
    assert list(sampled.columns) == mod.SAMPLED_COLUMNS and list(sampled["sample"]) == [4, 8]
    assert (out / "sampled_eta.png").stat().st_size > 0
    assert np.all(sampled["half_width"] > 0) and np.all(sampled["seconds"] > 0)
    assert sampled["population_eta"].nunique() == 1  # one full sweep, the population value
    hit = np.abs(sampled["estimate"] - sampled["population_eta"]) <= sampled["half_width"]
    assert list(hit) == list(sampled["covered"])


def test_bad_case_names_are_refused(capsys):
    spec = importlib.util.spec_from_file_location("speed_vs_error", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    with pytest.raises(SystemExit):
        mod.main(["--cases", "2d-frictionles"])
    assert "--cases: unknown ['2d-frictionles']" in capsys.readouterr().err
