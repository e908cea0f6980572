"""Shared fixtures and named tolerances."""

from __future__ import annotations

import numpy as np
import pytest
from photoelastic_files import jammed_box, write_real_like_frame

#: friction of the real-like photoelastic frame (its import and every model of it)
FRAME_MU = "0.3"

#: exact lattice results: simplex vertices are exact to rounding, interior point to its tolerance
EXACT_TOL = 1e-7
#: agreement between backends on bounds, relative to the mean normal force
CROSS_SOLVER_TOL = 1e-6
#: OSQP (ADMM, tolerance 1e-6) against simplex, relative to the mean normal force
OSQP_TOL = 1e-3


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(scope="module")
def real_like_frame(tmp_path_factory):
    """The real-like photoelastic frame (tests/photoelastic_files.py): 535 jammed disks in a square box, written
    as real square-box frames are, and imported at mu = FRAME_MU; (folder, path of the imported network)."""
    from fneopt.cli import main

    folder = tmp_path_factory.mktemp("frame")
    pos, rad, pairs, forces, _ = jammed_box(535, seed=0)
    particles, contacts = write_real_like_frame(folder, pos, rad, pairs, forces, seed=0)
    net = folder / "net.json"
    assert main(["import", "photoelastic", "--particles", str(particles), "--contacts", str(contacts), "--mu", FRAME_MU,
                 "--out", str(net)]) == 0
    return folder, net
