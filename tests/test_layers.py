"""The layering contract (pyproject.toml, [tool.importlinter]) holds and catches an upward import.

The deliberate violation runs on a temporary copy of the package, never the real tree.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT = Path(sys.executable).with_name("lint-imports")

pytestmark = pytest.mark.skipif(not LINT.exists(), reason="import-linter is not installed (pip install -e '.[test]')")


def _lint(cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(cwd)}
    return subprocess.run([str(LINT), "--config", str(cwd / "pyproject.toml"), "--no-cache"], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)


def _copy(tmp_path: Path) -> Path:
    shutil.copytree(ROOT / "fneopt", tmp_path / "fneopt", ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


def test_the_real_tree_keeps_the_layers():
    out = _lint(ROOT)
    assert out.returncode == 0, out.stdout + out.stderr


def test_an_upward_import_breaks_the_contract(tmp_path):
    tree = _copy(tmp_path)
    kept = _lint(tree)
    assert kept.returncode == 0, kept.stdout + kept.stderr  # the copy is what gets analysed
    model = tree / "fneopt" / "model.py"
    model.write_text(model.read_text() + "\n\ndef _upward():\n    from fneopt.cli import main\n\n    return main\n")
    broken = _lint(tree)
    assert broken.returncode != 0
    assert "BROKEN" in broken.stdout and "fneopt.model -> fneopt.cli" in broken.stdout, broken.stdout


def test_a_module_outside_every_layer_breaks_the_contract(tmp_path):
    tree = _copy(tmp_path)
    (tree / "fneopt" / "unplaced.py").write_text('"""A new module that no layer names."""\n')
    out = _lint(tree)
    assert out.returncode != 0 and "fneopt.unplaced" in out.stdout, out.stdout
