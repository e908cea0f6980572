"""Too few draws per chain for the ESS / R-hat diagnostics: no traceback, no NaN in JSON, a warning.

``fneopt sample NETWORK --n 4`` (4 chains of 1 draw) used to end in a zero-size reduction in
the split chains, and 2-7 draws per chain gave NaN diagnostics with ``status`` ``ok`` and no
:class:`MixingWarning`. Fewer than :data:`~fneopt.sampling.diagnostics.MIN_DRAWS` draws per chain
are accepted: the draws are kept, the diagnostics are marked unavailable and a warning says why.
"""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from fneopt.cli import main
from fneopt.sampling.diagnostics import MIN_DRAWS, MixingWarning, diagnose, ess_bulk, ess_mean, rhat
from fneopt.sampling.sampler import sample
from fneopt.solve import ConicProblem

#: chains of the CLI's default
CHAINS = 4


def _strict_json(text: str) -> dict:
    """Parse ``text`` as strict JSON: a ``NaN`` / ``Infinity`` token raises."""
    def refuse(token: str) -> float:
        raise ValueError(f"non-strict JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def _simplex(n: int) -> ConicProblem:
    return ConicProblem.from_arrays(A_eq=np.ones((1, n)), b_eq=[1.0], lb=np.zeros(n))


@pytest.fixture(scope="module")
def tri(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from fneopt.io import save_network
    from fneopt.scenes import triangular

    path = tmp_path_factory.mktemp("few") / "tri.json"
    save_network(triangular(3), str(path))
    return path


@pytest.mark.parametrize("n", [1, 4, 8, 12, 4 * (MIN_DRAWS - 1)])
def test_cli_json_marks_diagnostics_unavailable(tri: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                n: int) -> None:
    out = tmp_path / "s.npz"
    assert main(["sample", str(tri), "--n", str(n), "--seed", "1", "--out", str(out), "--json"]) == 0
    captured = capsys.readouterr()
    summary = _strict_json(captured.out)
    assert summary["samples"] == n and summary["draws"] == n // CHAINS and summary["min_draws"] == MIN_DRAWS
    assert summary["status"] == "not_mixed" and summary["mixed"] is False
    assert summary["diagnostics_available"] is False
    assert summary["min_ess"] is None and summary["max_rhat"] is None and summary["ess_per_second"] is None
    reason = summary["null_reasons"]["min_ess"]
    assert "too few draws" in reason and "--n" in reason and str(MIN_DRAWS * CHAINS) in reason
    assert summary["null_reasons"]["max_rhat"] == reason
    assert "too few draws" in summary["message"] and summary["warnings"] == [summary["message"]]
    data = np.load(out)
    assert data["fn"].shape[0] == n and np.isnan(data["min_ess"]) and np.isnan(data["max_rhat"])


def test_cli_enough_draws_has_diagnostics(tri: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    n = MIN_DRAWS * CHAINS
    assert main(["sample", str(tri), "--n", str(n), "--seed", "1", "--out", str(tmp_path / "s.npz"), "--json"]) == 0
    summary = _strict_json(capsys.readouterr().out)
    assert summary["diagnostics_available"] is True and summary["draws"] == MIN_DRAWS
    assert summary["min_ess"] > 0 and summary["max_rhat"] > 0 and "too few draws" not in summary["message"]


@pytest.mark.parametrize("extra", [[], ["--stats-only"], ["--reduced"], ["--mu", "0.3", "--stats-only"]])
def test_cli_text_output_warns(tri: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str]) -> None:
    assert main(["sample", str(tri), "--n", "4", "--seed", "1", "--out", str(tmp_path / "s.npz"), *extra]) == 0
    text = capsys.readouterr().out
    assert "not available" in text and "warning: too few draws" in text and "nan" not in text.lower()


def test_cli_subprocess_has_no_traceback(tri: Path, tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "fneopt", "sample", str(tri), "--n", "4", "--seed", "1",
                           "--out", str(tmp_path / "s.npz"), "--json"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    summary = _strict_json(proc.stdout)
    assert summary["status"] == "not_mixed" and summary["min_ess"] is None


@pytest.mark.parametrize("per_chain", [1, 2, 3, MIN_DRAWS - 1])
def test_api_warns_and_marks_unavailable(per_chain: int) -> None:
    with pytest.warns(MixingWarning, match=rf"too few draws .*at least {MIN_DRAWS} per chain \(n_samples >= "
                                           rf"{MIN_DRAWS * CHAINS}\)"):
        res = sample(_simplex(3), per_chain * CHAINS, seed=1, chains=CHAINS)
    d = res.diagnostics
    assert res.x.shape[0] == per_chain * CHAINS and d.draws == per_chain and d.chains == CHAINS
    assert not d.enough_draws and not d.mixed and np.isnan(d.min_ess) and np.isnan(d.max_rhat)
    summary = res.summary()
    assert summary["diagnostics_available"] is False and summary["min_ess"] is None and summary["max_rhat"] is None
    assert summary["mixed"] is False and res.slowest() == []


def test_api_fewer_draws_than_chains_and_warn_false() -> None:
    with pytest.warns(MixingWarning, match="0 draws per chain"):
        res = sample(_simplex(3), 1, seed=1, chains=CHAINS)
    assert res.x.shape[0] == 1 and res.diagnostics.draws == 0 and not res.diagnostics.enough_draws
    with warnings.catch_warnings():
        warnings.simplefilter("error", MixingWarning)
        quiet = sample(_simplex(3), 4, seed=1, chains=CHAINS, warn=False)
    assert not quiet.diagnostics.enough_draws


@pytest.mark.parametrize("per_chain", [0, 1, 2, 3, MIN_DRAWS - 1])
def test_diagnostics_functions_do_not_raise_on_short_chains(per_chain: int) -> None:
    draws = np.random.default_rng(0).normal(size=(CHAINS, per_chain, 3))
    assert np.all(np.isnan(ess_bulk(draws))) and np.all(np.isnan(ess_mean(draws)))
    assert rhat(draws).shape == (3,)
    d = diagnose(draws)
    assert not d.enough_draws and not d.mixed and np.isnan(d.min_ess) and np.isnan(d.max_rhat)
    assert "too few draws" in d.unavailable_reason()


def test_diagnostics_available_from_min_draws() -> None:
    d = diagnose(np.random.default_rng(0).normal(size=(CHAINS, MIN_DRAWS, 3)))
    assert d.enough_draws and np.isfinite(d.min_ess) and np.isfinite(d.max_rhat) and d.unavailable_reason() == ""
