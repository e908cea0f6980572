"""Scaling and conditioning: eta and tau_m do not change when all lengths or all forces are rescaled.

The model scales variables by the force scale and rows by the length scale internally, so a
packing measured in metres or micrometres, or loaded at 1e6 times the pressure, must give the
same dimensionless figures: to SCALE_RTOL (relative) with HiGHS (vertices: ``fneopt.bounds`` in
exact mode, status ``exact``), to CROSS_SOLVER_TOL with Clarabel (certified to the default error, status
``certified``).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CROSS_SOLVER_TOL

from fneopt.model import build_model
from fneopt.network import Network
from fneopt.scenes.jammed import jammed
from fneopt.shear import max_shear
from fneopt.sweep import bounds

#: relative change of eta / tau_m allowed under a rescaling, HiGHS
SCALE_RTOL = 1e-7
FACTORS = [1e6, 1e-6]


def rescaled(net: Network, s: float) -> Network:
    """The same packing with every length multiplied by ``s`` (forces unchanged)."""
    return Network.from_arrays(net.position * s, net.radius * s, net.i, net.j, box=net.box * s, branch=net.branch * s,
                               arm_i=net.arm_i * s, arm_j=net.arm_j * s, source=f"{net.source} x {s:g}")


@pytest.fixture(scope="module")
def packing() -> Network:
    return jammed(60, 2, pressure=1e-2, seed=1)


#: input contact ids bounded (a sample keeps the frictional sweeps short)
CONTACTS = np.arange(0, 120, 10)


#: per solver: how the engine runs, and the status it must prove (a periodic packing: every bound certified)
ENGINE = {"highs": (dict(exact=True, backend="highs"), "exact"), "clarabel": (dict(backend="clarabel"), "certified")}


def _eta(net: Network, pressure: float, mu: float | None, solver: str) -> np.ndarray:
    kwargs, status = ENGINE[solver]
    res = bounds(build_model(net, mu=mu, pressure=pressure), contacts=CONTACTS, **kwargs)
    assert res.status == status, (net.source, pressure, res.status, res.worst_width)
    return res.table["eta"].to_numpy()


@pytest.mark.parametrize("mu", [None, 0.5])
@pytest.mark.parametrize("solver, rtol", [("highs", SCALE_RTOL), ("clarabel", CROSS_SOLVER_TOL)])
def test_eta_is_invariant_under_rescaling(packing, mu, solver, rtol):
    p = 1e-2
    ref = _eta(packing, p, mu, solver)
    # pressure x 1e6 (all forces x 1e6), then all lengths x 1e6 and x 1e-6 at fixed pressure
    # (the forces scale as p L^(d-1)); then both at once
    for net, pressure in [(packing, p * 1e6), (rescaled(packing, 1e6), p), (rescaled(packing, 1e-6), p),
                          (rescaled(packing, 1e6), p * 1e-6)]:
        got = _eta(net, pressure, mu, solver)
        assert np.array_equal(np.isnan(got), np.isnan(ref))
        ok = ~np.isnan(ref)
        scale = max(1.0, float(np.nanmax(np.abs(ref))))
        assert np.max(np.abs(got[ok] - ref[ok])) <= rtol * scale, (net.source, pressure)


@pytest.mark.parametrize("mu", [None, 0.5])
@pytest.mark.parametrize("factor", FACTORS)
def test_tau_m_is_invariant_under_rescaling(packing, mu, factor):
    p = 1e-2
    ref = max_shear(packing, mu=mu, pressure=p, angle_deg=30.0, solver="highs").tau_m
    by_force = max_shear(packing, mu=mu, pressure=p * factor, angle_deg=30.0, solver="highs").tau_m
    by_length = max_shear(rescaled(packing, factor), mu=mu, pressure=p, angle_deg=30.0, solver="highs").tau_m
    assert abs(by_force - ref) <= SCALE_RTOL * ref and abs(by_length - ref) <= SCALE_RTOL * ref, (ref, by_force, by_length)
    assert 0 < ref <= (1.0 if mu is None else 1.5)
