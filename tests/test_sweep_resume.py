"""The bounds sweep survives faults and scales out: SIGKILL mid-sweep, resume; dask; sampled <eta>.

(1) ``fneopt bounds --checkpoint`` runs in its own process group and gets SIGKILL once a few
chunks are on disk (one of them is then truncated, as a kill during a write would leave it). The
rerun must load every whole chunk (their files untouched), recompute the truncated one, and give
bounds identical to an uninterrupted run. (2) The sweep on a dask LocalCluster gives the threads'
bounds. (3) Over 20 seeds, the 95% interval of a sampled <eta> covers the exact value 17-20 times, for a fixed
sample and for the two-stage one.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fneopt.cli import main
from fneopt.io import load_network, save_network
from fneopt.model import build_model
from fneopt.scenes.jammed import jammed
from fneopt.sweep import bounds
from fneopt.sweep.engine import _certifier

#: coverage of the 95% interval over 20 seeds that the test accepts (binomial: P(< 17) ~ 1.6%)
MIN_COVERED = 17


def _chunks(folder: Path) -> dict[str, float]:
    return {p.name: p.stat().st_mtime_ns for p in folder.glob("chunk-*.npz")}


def test_sigkill_mid_sweep_then_resume(tmp_path: Path, capsys):
    net = tmp_path / "jam.json"
    save_network(jammed(120, 2, pressure=1e-2, seed=5), net)
    ck = tmp_path / "ck"
    cmd = [sys.executable, "-m", "fneopt.cli", "bounds", str(net), "--checkpoint", str(ck), "--workers", "1",
           "--json"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                            env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    deadline = time.time() + 120
    while time.time() < deadline and len(_chunks(ck) if ck.exists() else {}) < 4 and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None, "the sweep finished before it could be killed: make the case larger"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    before = _chunks(ck)
    assert len(before) >= 4
    truncated = sorted(before)[0]
    data = (ck / truncated).read_bytes()
    (ck / truncated).write_bytes(data[: len(data) // 2])
    before.pop(truncated)
    truncated_stamp = (ck / truncated).stat().st_mtime_ns

    assert main(["bounds", str(net), "--checkpoint", str(ck), "--workers", "2", "--out", str(tmp_path / "a.csv"),
                 "--json"]) == 0
    resumed = json.loads(capsys.readouterr().out)
    after = _chunks(ck)
    assert resumed["chunks_loaded"] >= len(before)
    assert all(after[name] == stamp for name, stamp in before.items()), "a finished chunk was rewritten"
    # the truncated chunk was computed again and written whole
    assert truncated in after and after[truncated] != truncated_stamp
    with np.load(ck / truncated, allow_pickle=False) as chunk:
        assert len(chunk["cols"]) > 0 and np.all(np.isfinite(chunk["upper"]))

    assert main(["bounds", str(net), "--workers", "2", "--out", str(tmp_path / "b.csv"), "--json"]) == 0
    capsys.readouterr()
    a = pd.read_csv(tmp_path / "a.csv")
    b = pd.read_csv(tmp_path / "b.csv")
    for col in ("min", "max", "min_lower", "max_upper", "eta"):
        np.testing.assert_array_equal(a[col].to_numpy(), b[col].to_numpy())


def test_dask_local_cluster_gives_the_threads_bounds():
    model = build_model(jammed(40, 2, pressure=1e-2, seed=6), mu=0.4)
    threads = bounds(model, workers=2)
    dask = bounds(model, workers=2, dask=True)
    assert dask.scheduler == "dask-local" and dask.status == "certified"
    cols = ["min", "max", "min_lower", "max_upper"]
    np.testing.assert_allclose(dask.table[cols].to_numpy(), threads.table[cols].to_numpy(), rtol=0, atol=1e-12)


@pytest.mark.parametrize("eta_error", [None, 0.1])
def test_sampled_eta_interval_covers_the_exact_mean(tmp_path, eta_error):
    model = build_model(load_network(_frictional(tmp_path)), mu=0.3)
    cert = _certifier(model)
    full = bounds(model, workers=2, certifier=cert)
    live = full.table[full.table["status"] != "rattler"]
    exact = float(live["eta"].groupby(level="contact").mean().mean())
    covered = 0
    for seed in range(20):
        s = bounds(model, sample=10, seed=seed, eta_error=eta_error, workers=2, certifier=cert)
        lo, hi = s.sampled.interval("all")
        covered += int(lo <= exact <= hi)
        assert s.status == "certified" and s.sampled.pilot == 10
        if eta_error is None:
            assert s.sampled.sampled == 10 and s.sampled.method == "one-stage"
        else:
            assert s.sampled.sampled >= 10 and s.sampled.method == "two-stage (Stein)"
    assert covered >= MIN_COVERED, f"the 95% interval covered the exact <eta> {covered} times of 20"


def test_two_stage_sample_reaches_about_the_target_and_solves_each_contact_once(tmp_path):
    model = build_model(load_network(_frictional(tmp_path)), mu=0.3)
    s = bounds(model, sample=10, seed=1, eta_error=0.005, workers=2)
    est = s.sampled
    assert est.sampled > est.pilot  # this target needs a second stage
    assert est.half_width["all"] <= 0.005 * est.estimate["all"] * 1.5 or est.sampled == est.population
    # every contact bounded once: 2 components, a max each, a tangential min, a normal min unless proven
    assert s.n_solves["ipm"] <= 4 * est.sampled and len(s.table) == 2 * est.sampled


def _frictional(tmp_path: Path) -> Path:
    path = tmp_path / "jamf.json"
    if not path.exists():
        save_network(jammed(60, 2, pressure=1e-2, seed=7), path)
    return path


@pytest.fixture(autouse=True)
def _one_blas_thread(monkeypatch):
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")
