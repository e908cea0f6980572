"""The resumable Dask task runner: a real LocalCluster on loopback, results as they finish, resume."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import cloudpickle
import numpy as np
import pandas as pd
import pytest

from fneopt.scan import ScanError, finished, load_records, run_scan, task_path, to_json_value

# the worker processes cannot import this test module: send its functions by value
cloudpickle.register_pickle_by_value(sys.modules[__name__])


def square_task(task):
    """Record the call in a side-effect file (one line per call), then return a few result types."""
    with open(task["calls"], "a", encoding="utf-8") as fh:
        fh.write(task["key"] + "\n")
    if task.get("fail"):
        raise RuntimeError(f"task {task['key']} fails on purpose")
    x = task["x"]
    return {"y": x * x, "root": np.sqrt(np.float64(x)), "pair": np.array([x, -x]), "nothing": float("nan"),
            "pid": os.getpid()}


def calls(path) -> list[str]:
    return path.read_text().split() if path.exists() else []


def strict_json(path):
    def refuse(name):
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(path.read_text(), parse_constant=refuse)


@pytest.fixture(scope="module")
def cluster():
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=":0") as c:
        yield c


def test_scan_writes_each_result_and_resumes_only_missing_tasks(tmp_path, cluster):
    side = tmp_path / "calls.txt"
    tasks = [{"key": f"x={x}", "x": x, "calls": str(side)} for x in range(5)]
    out = tmp_path / "scan"

    df = run_scan(tasks, square_task, out, n_workers=2)  # its own LocalCluster on 127.0.0.1
    assert sorted(calls(side)) == sorted(t["key"] for t in tasks)
    assert list(df["key"]) == [t["key"] for t in tasks]
    assert list(df["y"]) == [x * x for x in range(5)]
    assert np.allclose(df["root"], np.sqrt(np.arange(5)))
    assert df["nothing"].isna().all() and df["nothing"].dtype == float
    assert df["pair"].iloc[3] == [3, -3]
    assert len(set(df["pid"])) >= 1 and os.getpid() not in set(df["pid"])  # computed in worker processes
    for t in tasks:
        record = strict_json(task_path(out, t["key"]))
        assert record["format"] == "fneopt-scan-task/1" and record["task"] == t and record["result"]["y"] == t["x"] ** 2
    assert not [p for p in (out / "tasks").iterdir() if p.suffix != ".json"]  # no temporary files left

    # resume on an existing scheduler: only the deleted result is recomputed
    task_path(out, "x=2").unlink()
    df2 = run_scan(tasks, square_task, out, scheduler=cluster.scheduler_address)
    assert calls(side).count("x=2") == 2 and len(calls(side)) == 6
    pd.testing.assert_frame_equal(df.drop(columns="pid"), df2.drop(columns="pid"))

    # what is stored, without running: the same rows; a changed or new task is missing
    changed = [*tasks[:4], {**tasks[4], "x": 9}, {"key": "x=5", "x": 5, "calls": str(side)}]
    stored, missing = finished(changed, out)
    assert missing == ["x=4", "x=5"] and len(calls(side)) == 6
    pd.testing.assert_frame_equal(stored.drop(columns="pid"), df.iloc[:4].drop(columns="pid"))

    # nothing missing: nothing runs, no cluster is started
    run_scan(tasks, square_task, out, scheduler="tcp://127.0.0.1:1")
    assert len(calls(side)) == 6
    assert set(load_records(out)) == {t["key"] for t in tasks}


def test_failed_tasks_are_reported_after_the_others_are_stored(tmp_path, cluster):
    side = tmp_path / "calls.txt"
    tasks = [{"key": f"t{k}", "x": k, "calls": str(side), "fail": k == 1} for k in range(3)]
    with pytest.raises(ScanError, match=r"1 of 3 tasks failed \(t1\).*fails on purpose"):
        run_scan(tasks, square_task, tmp_path, scheduler=cluster.scheduler_address)
    assert task_path(tmp_path, "t0").exists() and task_path(tmp_path, "t2").exists()
    assert not task_path(tmp_path, "t1").exists()
    tasks[1]["fail"] = False  # a changed task under a stored key is refused; a fixed missing one runs
    df = run_scan(tasks, square_task, tmp_path, scheduler=cluster.scheduler_address)
    assert list(df["y"]) == [0, 1, 4] and sorted(calls(side)) == ["t0", "t1", "t1", "t2"]
    tasks[0]["x"] = 7
    with pytest.raises(ScanError, match="holds the result of another task"):
        run_scan(tasks, square_task, tmp_path, scheduler=cluster.scheduler_address)


@pytest.mark.parametrize("keys, message", [
    (["a", "a"], "duplicate key"),
    (["a/b"], "must be a string"),
    ([".hidden"], "must be a string"),
    ([3], "must be a string"),
])
def test_bad_keys_are_refused_before_anything_runs(tmp_path, keys, message):
    with pytest.raises(ScanError, match=message):
        run_scan([{"key": k} for k in keys], square_task, tmp_path, scheduler="tcp://127.0.0.1:1")
    assert not (tmp_path / "tasks").exists()


def test_json_values():
    assert to_json_value({"a": (np.int64(2), np.float32(0.5)), "b": np.array([[1.0, np.inf]])}) == \
        {"a": [2, 0.5], "b": [[1.0, None]]}
    with pytest.raises(TypeError):
        to_json_value({"a": object()})


# ---------------------------------------------------------------------------------- the yield study
STUDY = Path(__file__).resolve().parents[1] / "studies" / "yield_vs_z.py"


def _study_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("yield_vs_z_study", STUDY)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_study_analysis_states_the_claims():
    study = _study_module()
    rows = []
    for p, z in ((1e-2, 4.5), (1e-1, 5.5)):
        for seed in (1, 2):
            for mu in (0.0, 0.5, 1.0):
                ref = study.prediction(z) if mu == 0 else study.mean_field_bound(mu)
                tau = ref * (0.95 if mu == 0 else 0.98)
                rows.append({"key": f"{p}-{seed}-{mu}", "pressure": p, "seed": seed, "mu": mu, "z": z + 0.01 * seed,
                             "tau_mean": tau, "tau_min": 0.8 * tau, "tau_max": 1.05 * tau, "isotropic": True, "error": ""})
    rows.append({"key": "bad", "pressure": 1e-2, "seed": 3, "mu": 0.0, "isotropic": False, "error": "infeasible: ..."})
    runs = pd.DataFrame(rows)
    summary = study.summarise(runs)
    assert len(summary) == 6 and summary["networks"].tolist() == [2] * 6
    assert summary.loc[(summary["pressure"] == 1e-2) & (summary["mu"] == 0), "excluded"].item() == 1
    text = "\n".join(study.claims(summary, runs))
    assert "angle-averaged tau_m: HOLDS within 10%" in text
    assert "minimum over angles tau_m: DOES NOT HOLD within 10%" in text
    assert "claim 2 at z = 5.51 for mu = 0.5 and 1: HOLDS" in text
    assert "1 task(s) whose network cannot carry isotropic pressure" in text


def test_study_quick_run_and_resume(tmp_path):
    """The study's --quick version end to end (about 10 s on an idle machine, 50 s on a busy one)."""
    import subprocess

    out = tmp_path / "study"
    cmd = [sys.executable, str(STUDY), "--quick", "--out", str(out)]
    first = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr[-2000:]
    for name in ("yield_vs_z.csv", "yield_vs_z_runs.csv", "yield_vs_z.png", "claims.txt"):
        assert (out / name).stat().st_size > 0
    assert "Claim 1" in first.stdout and "Claim 2" in first.stdout
    runs = pd.read_csv(out / "yield_vs_z_runs.csv")
    assert len(runs) == 18 and (runs["tau_max"] <= 1 + 1e-9)[runs["mu"] == 0].all()
    assert (runs["tau_min"] <= runs["tau_mean"]).all() and runs["error"].isna().all()
    second = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert second.returncode == 0 and "(0 computed now)" in second.stdout
