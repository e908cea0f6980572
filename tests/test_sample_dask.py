"""Chains as Dask tasks (LocalCluster on loopback): pooled diagnostics, the same ensemble as one process,
options that do not reach the Dask path refused."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from fneopt.cli import main
from fneopt.model import build_model
from fneopt.sampling.diagnostics import MixingWarning
from fneopt.sampling.distributed import sample_on_dask
from fneopt.sampling.sampler import sample
from fneopt.scenes.jammed import jammed

pytest.importorskip("distributed")

#: per-variable means of two runs agree within this many standard errors (ESS-based)
AGREE_SE = 5.0


def test_chains_on_dask_pool_their_diagnostics_and_agree_with_one_process():
    model = build_model(jammed(60, 2, pressure=1e-2, seed=4), mu=0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MixingWarning)
        dist = sample_on_dask(model, seed=3, chains=4, ess=200, workers=2)
        local = sample(model, seed=4, chains=4, ess=200)
    assert dist.n_chains == 4 and dist.walk["tasks"] == 2 and dist.walk["chains_per_task"] == [2, 2]
    d = dist.diagnostics
    assert d.chains == 4 and d.min_ess >= 200 and d.max_rhat < 1.01           # pooled over every chain
    assert max(dist.max_violation().values()) < 1e-9
    xa, xb = dist.x, local.x
    sa, sb = xa.std(axis=0), xb.std(axis=0)
    live = (sa > 1e-9) & (sb > 1e-9)
    se = np.sqrt(sa ** 2 / d.ess + sb ** 2 / local.diagnostics.ess)
    assert np.max(np.abs(xa.mean(axis=0) - xb.mean(axis=0))[live] / se[live]) < AGREE_SE


def test_cli_sample_on_dask_and_its_refusals(tmp_path, capsys):
    net = tmp_path / "net.json"
    assert main(["scene", "jammed", "--n", "40", "--pressure", "1e-2", "--seed", "2", "--out", str(net)]) == 0
    out = tmp_path / "s.npz"
    capsys.readouterr()
    assert main(["sample", str(net), "--mu", "0.5", "--ess", "100", "--seed", "1", "--dask", "--workers", "2",
                 "--stats-only", "--json", "--out", str(out)]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["status"] == "ok" and info["walk"]["tasks"] == 2 and info["min_ess"] >= 100
    for extra in (["--threads", "2"], ["--thin", "3"], ["--rounding", "dikin"]):
        assert main(["sample", str(net), "--n", "100", "--seed", "1", "--dask", *extra, "--out", str(out)]) == 2
        assert "do not apply to chains on Dask" in capsys.readouterr().err
    assert main(["sample", str(net), "--n", "100", "--seed", "1", "--workers", "2", "--out", str(out)]) == 2
    assert "--workers sets the worker processes of --dask" in capsys.readouterr().err
