"""``fneopt sample`` as a user runs it: a failed write keeps the old output, options that cannot reach the
run are refused in one line, the default walk is the billiard walk and says so."""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys

from fneopt.cli import main


def _run_with_file_limit(argv, limit_bytes: int) -> subprocess.CompletedProcess:
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return subprocess.run([sys.executable, "-m", "fneopt", *argv], capture_output=True, text=True, preexec_fn=limit,
                          env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})


def _scene(tmp_path):
    net = tmp_path / "net.json"
    assert main(["scene", "jammed", "--n", "60", "--pressure", "1e-2", "--seed", "2", "--out", str(net)]) == 0
    return net


def test_a_failed_sample_write_keeps_the_old_file(tmp_path):
    net = _scene(tmp_path)
    out = tmp_path / "out" / "s.npz"
    out.parent.mkdir()
    assert main(["sample", str(net), "--n", "40", "--seed", "1", "--out", str(out)]) == 0
    before = out.read_bytes()
    done = _run_with_file_limit(["sample", str(net), "--n", "4000", "--seed", "2", "--out", str(out)], 16 * 1024)
    assert done.returncode == 2, done.stderr
    assert "File too large" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert out.read_bytes() == before
    assert [p.name for p in out.parent.iterdir()] == ["s.npz"]                 # no temporary left


def test_options_bound_to_an_ess_target_are_refused_without_one(tmp_path, capsys):
    net = _scene(tmp_path)
    for extra in (["--max-samples", "100"], ["--time-limit", "5"]):
        assert main(["sample", str(net), "--n", "40", "--seed", "1", *extra, "--out", str(tmp_path / "s.npz")]) == 2
        err = capsys.readouterr().err
        assert "give --ess" in err and len(err.strip().splitlines()) == 1


def test_the_default_walk_reports_itself(tmp_path, capsys):
    net = _scene(tmp_path)
    capsys.readouterr()
    assert main(["sample", str(net), "--mu", "0.5", "--ess", "100", "--seed", "1", "--stats-only", "--json",
                 "--out", str(tmp_path / "s.npz")]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["status"] == "ok" and info["method"] == "billiard"
    assert info["min_ess"] == min(info["min_ess_bulk"], info["min_ess_folded"]) >= 100
    assert info["walk"]["trajectories"] > 0 and info["rounding_choice"]["stop"]
