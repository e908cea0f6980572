"""``fneopt study NAME [options]``: run one of the reproducible studies under ``studies/``.

The studies are scripts (``studies/NAME.py``, each with its own ``--help``, ``--quick`` and
``--out``); this command finds them beside the package (a source checkout or an editable install)
or in ``./studies`` and runs one with the remaining arguments, as ``python studies/NAME.py ...`` would.
"""

from __future__ import annotations

import argparse
import runpy
import sys
from pathlib import Path

import fneopt
from fneopt.errors import ModelError


def study_dirs() -> list[Path]:
    """Where studies are looked for, in order: beside the package, then the working directory."""
    here = Path(fneopt.__file__).resolve().parents[1] / "studies"
    cwd = Path.cwd() / "studies"
    return [d for d in dict.fromkeys([here, cwd]) if d.is_dir()]


def available_studies() -> dict[str, Path]:
    found: dict[str, Path] = {}
    for d in study_dirs():
        for path in sorted(d.glob("*.py")):
            if not path.name.startswith("_"):
                found.setdefault(path.stem, path)
    return found


def cmd_study(args: argparse.Namespace) -> int:
    studies = available_studies()
    known = ", ".join(studies) or "none found (looked in a studies/ folder beside the package and in ./studies)"
    if args.list:
        if not studies:
            print(f"no studies {known[len('none '):]}")
        for name, path in studies.items():
            doc = (path.read_text(encoding="utf-8").split('"""')[1].strip().splitlines() or [""])[0]
            print(f"{name:20s} {doc}")
        return 0
    # one line on stderr, exit 2, as every other refusal (the list went to stdout with exit 2 before)
    if args.name is None:
        raise ModelError(f"study needs a NAME: {known} (fneopt study --list says what each does)")
    if args.name not in studies:
        raise ModelError(f"unknown study {args.name!r}; available: {known}")
    path = studies[args.name]
    saved = sys.argv
    sys.argv = [str(path), *args.study_args]
    try:
        runpy.run_path(str(path), run_name="__main__")
    except SystemExit as exc:
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    finally:
        sys.argv = saved
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("study", help="run a study script from studies/ (fneopt study --list)")
    p.add_argument("name", nargs="?", help="study name, e.g. yield_vs_z (the file studies/NAME.py)")
    p.add_argument("study_args", nargs=argparse.REMAINDER, help="arguments passed to the study (see its --help)")
    p.add_argument("--list", action="store_true", help="list the studies found and what each does")
    p.set_defaults(func=cmd_study)
