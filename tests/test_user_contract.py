"""What users script against (issue 17): strict JSON with shared keys, one-line option errors,
the README's Python block, the public names of ``fneopt`` and docs that live in the repository."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import fneopt
from fneopt.cli import build_parser, main
from fneopt.commands.common import SHARED_KEYS

ROOT = Path(__file__).resolve().parents[1]


def strict_loads(text: str):
    """json.loads that rejects NaN / Infinity (as most JSON parsers do)."""
    def reject(token):
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=reject)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """A small periodic lattice, a jammed packing with recorded (balanced) forces, a 3D lattice."""
    from fneopt.io import save_network

    d = tmp_path_factory.mktemp("nets")
    tri = fneopt.scenes.triangular(4)
    save_network(tri, d / "tri.json")
    save_network(fneopt.scenes.fcc(2), d / "fcc.json")
    return {"tri": str(d / "tri.json"), "fcc": str(d / "fcc.json"), "dir": d}


# ---------------------------------------------------------------------------- strict JSON, shared keys
JSON_COMMANDS = {
    "info": ["info", "{tri}", "--json"],
    "bounds": ["bounds", "{tri}", "--solver", "highs", "--json"],
    "bounds-osqp": ["bounds", "{tri}", "--solver", "osqp", "--json"],  # no multipliers: NaN gap -> null
    "yield": ["yield", "{tri}", "--json"],
    "yield-scan": ["yield", "{tri}", "--scan", "3", "--json"],
    "center": ["center", "{tri}", "--json"],
    "sample": ["sample", "{tri}", "--n", "40", "--seed", "1", "--chains", "2", "--out", "{dir}/s.npz", "--json"],
    "export": ["export", "{tri}", "--out", "{dir}/p.npz", "--json"],
    "check": ["check", "{tri}", "--json"],
    "response": ["response", "--F", "1", "--seed", "1", "--width", "4", "--height", "3", "--n", "200",
                 "--chains", "2", "--json"],
}


def _argv(args, files):
    return [a.format(**{k: str(v) for k, v in files.items()}) for a in args]


def _with_forces(files):
    """tri.json with recorded forces (a balanced network: the centre), for check."""
    from fneopt.io import load_network, save_network

    path = files["dir"] / "tri_forces.json"
    if not path.exists():
        net = load_network(files["tri"])
        c = fneopt.chebyshev_center(fneopt.build_model(net))
        force = c.fn[:, None] * net.normal
        save_network(net.with_recorded_forces(force) if hasattr(net, "with_recorded_forces")
                     else _replace_forces(net, force), path)
    return str(path)


def _replace_forces(net, force):
    from dataclasses import replace

    return replace(net, recorded_force=np.asarray(force, dtype=float))


@pytest.mark.parametrize("name", sorted(JSON_COMMANDS))
def test_every_json_output_is_strict_with_the_shared_keys(name, files, capsys):
    args = _argv(JSON_COMMANDS[name], files)
    if name == "check":
        args[1] = _with_forces(files)
    capsys.readouterr()
    assert main(args) == 0
    out = strict_loads(capsys.readouterr().out)
    assert set(SHARED_KEYS) <= set(out), set(SHARED_KEYS) - set(out)
    assert isinstance(out["status"], str) and out["status"]
    assert isinstance(out["message"], str)
    for key in ("seconds", "n_solves", "residuals"):
        assert out[key] is not None or key in out["null_reasons"], key
    assert isinstance(out["residuals"], (dict, type(None)))
    for path in out["null_reasons"]:
        node = out
        for part in path.replace("[]", "").split("."):
            node = node[part]
        assert node is None or isinstance(node, list), path


def test_every_json_command_is_covered():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    with_json = {name for name, p in sub.choices.items()
                 if any("--json" in a.option_strings for a in p._actions)}
    covered = {v[0] for v in JSON_COMMANDS.values()}
    assert with_json - covered <= {"infer"}, with_json - covered  # infer: tests/test_inference.py


def test_non_finite_numbers_become_null_with_a_reason(capsys):
    from fneopt.commands.common import print_json

    print_json({"status": "unbounded", "max": float("inf"), "eta": [1.0, float("nan")], "n": np.int64(3)})
    out = strict_loads(capsys.readouterr().out)
    assert out["max"] is None and out["eta"] == [1.0, None] and out["n"] == 3
    assert out["null_reasons"]["max"].startswith("infinite") and out["null_reasons"]["eta[]"].startswith("undefined")
    assert out["seconds"] is None and "seconds" in out["null_reasons"]


def test_status_comes_from_the_result_not_a_constant(tmp_path, capsys):
    """The groove at mu >= tan(opening / 2) locks itself: forces are unbounded."""
    from fneopt.io import save_network

    save_network(fneopt.scenes.groove(60.0, 1.0), tmp_path / "g.json")
    capsys.readouterr()
    assert main(["bounds", str(tmp_path / "g.json"), "--mu", "1", "--solver", "highs", "--json"]) == 0
    out = strict_loads(capsys.readouterr().out)
    assert out["status"] == "unbounded"


# ---------------------------------------------------------------------------- option errors: one line, exit 2
FUZZ = [
    ("scene", ["scene", "triangular", "--out", "{dir}/x.json", "--L", "x"]),
    ("scene", ["scene", "triangular", "--out", "{dir}/x.json", "--L", "0"]),
    ("scene", ["scene", "nope", "--out", "{dir}/x.json"]),
    ("scene", ["scene", "jammed", "--out", "{dir}/x.json", "--dim", "7"]),
    ("scene", ["scene", "jammed", "--out", "{dir}/x.json", "--pressure", "-1"]),
    ("scene", ["scene", "jammed", "--out", "{dir}/x.json", "--seed", "-3"]),
    ("scene", ["scene", "groove", "--out", "{dir}/x.json", "--opening", "nan"]),
    ("demo", ["demo", "--n", "many"]),
    ("info", ["info", "{tri}", "--mu", "abc"]),
    ("info", ["info", "{tri}", "--mu", "-0.1"]),
    ("info", ["info", "{tri}", "--mu", "inf"]),
    ("info", ["info", "{tri}", "--pressure", "0"]),
    ("info", ["info", "{tri}", "--stress", "1,x,0"]),
    ("info", ["info", "{tri}", "--stress", "1,nan,0"]),
    ("info", ["info", "{tri}", "--solver", "nope"]),
    ("info", ["info", "{tri}", "--cone", "inscribed-abc"]),
    ("info", ["info", "{tri}", "--cone", "inscribed-2"]),
    ("info", ["info", "{tri}", "--mu", "0.5", "--cone", "exact"]),  # 2D: rejected
    ("info", ["info", "{fcc}", "--cone", "inscribed-8"]),  # frictionless: rejected
    ("info", ["info", "{dir}/missing.json"]),
    ("bounds", ["bounds", "{tri}", "--mu", "x"]),
    ("bounds", ["bounds", "{tri}", "--cone", "pyramid"]),
    ("bounds", ["bounds", "{tri}", "--solver", "gurobi"]),
    ("bounds", ["bounds", "{tri}", "--normalisation", "median"]),
    ("bounds", ["bounds", "{tri}", "--normalisation", "-2"]),
    ("bounds", ["bounds", "{tri}", "--threads", "0"]),
    ("bounds", ["bounds", "{tri}", "--threads", "two"]),
    ("bounds", ["bounds", "{tri}", "--time-limit", "soon"]),
    ("yield", ["yield", "{tri}", "--angle", "north"]),
    ("yield", ["yield", "{tri}", "--scan", "0"]),
    ("yield", ["yield", "{tri}", "--frame", "1,0"]),
    ("yield", ["yield", "{tri}", "--method", "lukewarm"]),
    ("yield", ["yield", "{tri}", "--stress", "1,1,0"]),
    ("yield", ["yield", "{tri}", "--mu", "0.3", "--cone", "exact"]),
    ("center", ["center", "{tri}", "--mu", "1e999"]),
    ("center", ["center", "{tri}", "--cone", "circumscribed-"]),
    ("sample", ["sample", "{tri}", "--n", "-5", "--seed", "1", "--out", "{dir}/s.npz"]),
    ("sample", ["sample", "{tri}", "--n", "10", "--seed", "x", "--out", "{dir}/s.npz"]),
    ("sample", ["sample", "{tri}", "--n", "10", "--seed", "1", "--chains", "0", "--out", "{dir}/s.npz"]),
    ("sample", ["sample", "{tri}", "--n", "10", "--seed", "1", "--out", "{dir}/s.txt"]),
    ("sample", ["sample", "{tri}", "--n", "10", "--seed", "1", "--direction", "sideways", "--out", "{dir}/s.npz"]),
    ("export", ["export", "{tri}", "--format", "xlsx", "--out", "{dir}/p.npz"]),
    ("check", ["check", "{tri}", "--stress", "measured"]),
    ("check", ["check", "{tri}", "--stress", "balanced"]),
    ("response", ["response", "--F", "big", "--seed", "1"]),
    ("response", ["response", "--F", "1", "--seed", "1", "--width", "0"]),
    ("response", ["response", "--F", "1", "--seed", "1", "--lattice", "hex"]),
    ("import", ["import", "lammps", "--grains", "{dir}/g.dump", "--contacts", "{dir}/c.dump", "--out", "{dir}/n.json",
                "--timestep", "-1"]),
    ("import", ["import", "mercury", "{dir}/missing.fstat", "--out", "{dir}/n.json", "--dim", "5"]),
    ("scene-lammps", ["scene-lammps", "--n", "0", "--out", "{dir}/n.json"]),
]


def test_fuzz_table_covers_every_subcommand():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    missing = set(sub.choices) - {name for name, _ in FUZZ} - {"study", "infer"}  # study: its scripts' own parsers
    assert not missing, missing


@pytest.mark.parametrize("name, args", FUZZ, ids=[f"{n}-{i}" for i, (n, _) in enumerate(FUZZ)])
def test_a_malformed_option_exits_2_with_one_line(name, args, files, capsys):
    argv = _argv(args, files)
    capsys.readouterr()
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, (argv, err)
    assert "Traceback" not in err and err.startswith("fneopt: error:"), err
    assert len(err.strip().splitlines()) == 1, err


def test_option_errors_in_a_real_process_have_no_traceback(files):
    proc = subprocess.run([sys.executable, "-m", "fneopt", "bounds", files["tri"], "--cone", "inscribed-abc"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and "--cone" in proc.stderr


# ---------------------------------------------------------------------------- check --stress balanced with mu
def test_check_balanced_stress_uses_mu(tmp_path, capsys):
    """An exactly balanced frictional network: --stress balanced at its mu leaves no stress violation."""
    from dataclasses import replace

    from fneopt.io import save_network

    net = fneopt.scenes.triangular(4)
    model = fneopt.build_model(net, mu=0.5, stress=[1.0, 1.2, 0.1])
    c = fneopt.chebyshev_center(model)
    fn, ft = c.fn, c.ft.reshape(len(c.fn), -1)
    tangent = np.stack([-net.normal[:, 1], net.normal[:, 0]], axis=1)
    force = fn[:, None] * net.normal + ft[:, :1] * tangent
    save_network(replace(net, recorded_force=force), tmp_path / "b.json")
    capsys.readouterr()
    assert main(["check", str(tmp_path / "b.json"), "--mu", "0.5", "--stress", "balanced", "--no-distance",
                 "--json"]) == 0
    out = strict_loads(capsys.readouterr().out)
    assert out["residuals"]["stress"] < 1e-9, out["residuals"]


# ---------------------------------------------------------------------------- the Python API
def test_public_names_and_typed_errors():
    for name in ("build_model", "bounds", "chebyshev_center", "max_shear", "shear_scan", "sample",
                 "load_network", "scenes", "force_space"):
        assert name in fneopt.__all__ and getattr(fneopt, name) is not None
    assert callable(fneopt.scenes.jammed)
    from fneopt.scenes.jammed import jammed

    assert jammed is fneopt.scenes.jammed
    net = fneopt.scenes.triangular(3)
    for call in (lambda: fneopt.bounds(net), lambda: fneopt.chebyshev_center(net),
                 lambda: fneopt.force_space(net), lambda: fneopt.sample(net, 10, seed=1)):
        with pytest.raises(fneopt.errors.NotAModelError, match="build_model"):
            call()
    assert not hasattr(net, "A_eq")


def test_import_fneopt_stays_light():
    code = "import sys, fneopt; print(int(any(m in sys.modules for m in ('scipy.optimize', 'cvxpy', 'highspy'))))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.strip() == "0", out.stderr


def test_readme_python_blocks_run(tmp_path, monkeypatch):
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks
    monkeypatch.chdir(tmp_path)
    for block in blocks:
        imports = re.findall(r"^\s*(?:from|import)\s+(\S+)", block, flags=re.M)
        assert all(m == "fneopt" for m in imports), imports  # only names of `import fneopt`
        exec(compile(block, "README.md", "exec"), {"__name__": "readme"})


# ---------------------------------------------------------------------------- docs inside the project
def test_no_file_points_outside_the_repository():
    files = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.split()
    pattern = re.compile("|".join(["shared" + "/design", r"\.\./" + "shared", "design" + r"\.md"]))
    bad = []
    for name in files:
        path = ROOT / name
        if path.suffix not in {".py", ".md", ".toml", ".txt", ".cfg", ".yml", ".yaml", ""} or not path.is_file():
            continue
        try:
            if pattern.search(path.read_text(encoding="utf-8")):
                bad.append(name)
        except UnicodeDecodeError:
            continue
    assert not bad, bad
    for doc in ("conventions.md", "file-format.md", "cli.md"):
        assert (ROOT / "docs" / doc).is_file()
