"""The yield limit tau_m: exact lattice values, bounds, bisection on feasibility, scans and the CLI.

Notation: the imposed stress is ``sigma = p (I + tau D(phi))``, ``D(phi) = [[cos 2phi, sin 2phi],
[sin 2phi, -cos 2phi]]`` in 2D, major principal axis at angle phi from x.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from fneopt.cli import EXIT_INFEASIBLE, EXIT_INPUT, main
from fneopt.errors import InfeasibleError, ModelError
from fneopt.model import ConeApproximation, build_model, stress_tensor
from fneopt.scenes import simple_cubic, square, triangular
from fneopt.scenes.jammed import jammed
from fneopt.shear import (
    max_shear,
    principal_axes,
    scan_angles,
    shear_scan,
    tau_upper_bound,
    triangular_tau_m,
    unit_shear,
)
from fneopt.solve import SolverOptions, Status, get_backend, minimize

#: lattice values are exact to this (simplex vertices: ~1e-15; interior point: ~1e-9)
LATTICE_TOL = 1e-8
#: LP optimum against a bisection on feasibility (30 halvings: 1e-9; the LP tolerances ~1e-7 relative)
BISECTION_TOL = 1e-6


@pytest.fixture(scope="module")
def packings():
    """2D frictionless packings well above isostaticity (z ~ 4.5, 5.5) and a 3D one."""
    return {"2d-low": jammed(150, 2, pressure=1e-2, seed=2), "2d-high": jammed(150, 2, pressure=1e-1, seed=2),
            "3d": jammed(60, 3, pressure=5e-2, seed=2)}


# ---------------------------------------------------------------------------------- exact lattices
@pytest.mark.parametrize("L", [4, 7])
def test_triangular_lattice_tau_m_formula(L):
    r"""Frictionless triangular lattice: tau_m = 1 / (2 cos(60 deg - 2 alpha)).

    Derivation. Bond families k = 0, 1, 2 have unit branch vectors n_k at theta_k = 0, 60, 120
    degrees, and (the cell spans L a1, L a2) each family has L^2 bonds of length 1. Write
    F_k = sum of the normal forces of family k. The stress depends on the forces only through
    them: V sigma = sum_k F_k n_k n_k^T, and n n^T = (I + D(theta)) / 2. Every balanced network
    with f >= 0 has F_k >= 0; conversely the uniform network f = F_k / L^2 on family k is balanced
    (at every grain opposite bonds cancel), so the carried stresses are exactly
    {sum_k F_k n_k n_k^T / V : F_k >= 0}. Represent D(theta) by e(theta) = (cos 2theta, sin 2theta);
    the e_k = e(theta_k) are three unit vectors 120 degrees apart: sum e_k = 0 and
    sum e_k e_k^T = (3/2) I. Matching V p (I + tau D(phi)) = (1/2) (sum F_k) I + (1/2) sum F_k D(theta_k)
    gives sum F_k = 2 V p and sum F_k e_k = 2 V p tau e(phi), solved uniquely by
    F_k = (2 V p / 3) (1 + 2 tau cos 2(phi - theta_k)). So tau is feasible iff
    1 + 2 tau cos 2(phi - theta_k) >= 0 for all k, and tau_m = 1 / (2 max_k [-cos 2(phi - theta_k)]).
    With alpha in [0, 30] degrees the angle from the major axis to the nearest bond,
    phi - theta_k runs over alpha, alpha + 60, alpha - 60 (mod 180), the most negative cosine is
    cos(2 alpha + 120) = -cos(60 - 2 alpha), and tau_m = 1 / (2 cos(60 deg - 2 alpha)):
    1 with the major axis along a bond (uniaxial: s2 = 0, the other two families unloaded),
    1/2 midway between two bonds (the family along the minor axis unloaded), 1/sqrt(3) at 45 deg,
    independent of L and p.
    """
    net = triangular(L)
    scan = shear_scan(net, 24)
    assert np.max(np.abs(scan.tau_m - triangular_tau_m(scan.angles))) < LATTICE_TOL
    assert scan.tau_min == pytest.approx(0.5, abs=LATTICE_TOL) and scan.tau_max == pytest.approx(1.0, abs=LATTICE_TOL)
    assert scan.min_angle % 60 == pytest.approx(30.0)
    for phi, want in ((0.0, 1.0), (45.0, 1 / np.sqrt(3)), (30.0, 0.5), (7.3, 1 / (2 * np.cos(np.radians(60 - 14.6)))),
                      (-100.0, 1 / (2 * np.cos(np.radians(60 - 40))))):
        result = max_shear(net, angle_deg=phi)
        assert result.tau_m == pytest.approx(want, abs=LATTICE_TOL)
        assert result.residuals.max < 1e-10


def test_triangular_lattice_maximiser_unloads_one_family():
    # at tau_m the family with the most negative cos 2(phi - theta_k) carries nothing; the others carry
    # F_k = (2 V p / 3)(1 + 2 tau_m cos 2(phi - theta_k)) in total
    L, phi = 5, 20.0
    net = triangular(L)
    r = max_shear(net, angle_deg=phi)
    family = np.repeat(np.arange(3), L * L)[r.contact_id]
    theta = np.radians([0.0, 60.0, 120.0])
    want = 2 * net.volume * r.pressure / 3 * (1 + 2 * r.tau_m * np.cos(2 * (np.radians(phi) - theta)))
    got = np.array([r.fn[family == k].sum() for k in range(3)])
    assert np.allclose(got, want, atol=1e-9 * want.max()) and want.min() == pytest.approx(0.0, abs=1e-9)
    # the stress recomputed from the returned forces is the one reported, p (I + tau_m D)
    model = build_model(net)
    sigma = stress_tensor(model.force_vectors(model.scaled(r.fn)), model.network.branch, net.volume)
    assert np.allclose(sigma, r.stress, atol=1e-12 * r.pressure)
    assert np.allclose(r.stress, r.pressure * (np.eye(2) + r.tau_m * unit_shear(r.axes)))


def test_triangular_lattice_angle_average():
    # mean over phi of 1 / (2 cos u), u = 60 deg - 2 alpha uniform on [0, 60 deg]: (3 / 2pi) ln(2 + sqrt 3);
    # the rectangle rule over 180 angles (nodes on the cusps at the bonds) is within 2e-4 of it
    scan = shear_scan(triangular(4), 180)
    assert scan.tau_mean == pytest.approx(np.mean(triangular_tau_m(scan.angles)), abs=LATTICE_TOL)
    assert scan.tau_mean == pytest.approx(3 / (2 * np.pi) * np.log(2 + np.sqrt(3)), abs=2e-4)


@pytest.mark.parametrize("mu", [0.2, 0.5, 1.0, 10.0])
@pytest.mark.parametrize("solver", ["highs", "clarabel"])
def test_square_lattice_tau_m_formula(mu, solver):
    r"""Square lattice: frictionless tau_m = 1 at phi = 0, 90 and 0 otherwise; frictional
    tau_m = mu / (|sin 2phi| + mu |cos 2phi|).

    Derivation. Families x and y (unit bonds, L^2 each) with totals FN_x, FN_y >= 0 and tangential
    totals FT_x, FT_y (t = (-n_y, n_x)). The stress depends only on the totals:
    V sigma = [[FN_x, FT_x], [FT_x, FN_y]] using FT_y = -FT_x, which is torque balance summed over
    all grains (equal arms). Coulomb summed per family gives |FT_x| <= mu min(FN_x, FN_y). The
    uniform network with these totals is balanced, so these are all the conditions. Matching
    p (1 + tau cos 2phi), p (1 - tau cos 2phi), p tau sin 2phi: tau |sin 2phi| <= mu (1 - tau |cos 2phi|),
    i.e. tau <= mu / (|sin 2phi| + mu |cos 2phi|) (which also keeps FN >= 0). Frictionless, the
    xy row has no contact at all (the model drops it) and forces tau sin 2phi = 0. At 45 degrees
    tau_m = mu grows without limit in mu but stays below the bound sqrt(1 + mu^2) of every 2D
    network of spheres (so the minor principal stress p (1 - tau) is tensile for mu > 1).
    """
    net = square(5)
    for phi in (0.0, 20.0, 45.0, 70.0, 90.0):
        s, c = abs(np.sin(np.radians(2 * phi))), abs(np.cos(np.radians(2 * phi)))
        want = mu / (s + mu * c)
        assert max_shear(net, angle_deg=phi, mu=mu, solver=solver).tau_m == pytest.approx(want, abs=LATTICE_TOL * max(1, want))
        assert want <= tau_upper_bound(2, mu)
        frictionless = max_shear(net, angle_deg=phi, solver="highs").tau_m
        assert frictionless == pytest.approx(1.0 if s < 1e-12 else 0.0, abs=LATTICE_TOL)


def test_simple_cubic_lattice_3d():
    # frictionless: the stress is diagonal in the lattice frame, so tau_m = 1 along an axis and 0 at 45 deg;
    # with friction (exact cone, SOCP) sigma_xy = tau p is carried by tangential forces: tau_m(45 deg) = mu
    net = simple_cubic(3)
    assert max_shear(net, angle_deg=0.0).tau_m == pytest.approx(1.0, abs=LATTICE_TOL)
    assert max_shear(net, angle_deg=45.0).tau_m == pytest.approx(0.0, abs=LATTICE_TOL)
    frame = np.eye(3)[:, [0, 2, 1]]  # shear in the xz-plane
    assert max_shear(net, angle_deg=0.0, frame=frame).tau_m == pytest.approx(1.0, abs=LATTICE_TOL)
    r = max_shear(net, angle_deg=45.0, mu=0.4)
    assert r.backend == "clarabel" and r.tau_m == pytest.approx(0.4, abs=LATTICE_TOL)


# ---------------------------------------------------------------------------------- bounds
def test_frictionless_tau_m_at_most_one(packings):
    for name, net in packings.items():
        scan = shear_scan(net, 8)
        assert np.all(scan.tau_m <= 1.0 + 1e-9), name
        assert 0.0 < scan.tau_min <= scan.tau_mean <= scan.tau_max, name
        assert scan.residuals.max < 1e-9
    for L in (4, 6):
        assert np.all(shear_scan(triangular(L), 12).tau_m <= 1.0 + 1e-12)
    assert np.all(shear_scan(square(4), 12).tau_m <= 1.0 + 1e-12)


@pytest.mark.parametrize("mu", [0.3, 1.0])
def test_frictional_bound_and_monotone_in_mu(packings, mu):
    net = packings["2d-low"]
    tau0 = max_shear(net, angle_deg=30.0).tau_m
    tau = max_shear(net, angle_deg=30.0, mu=mu).tau_m
    assert tau0 < tau <= tau_upper_bound(2, mu)
    assert tau_upper_bound(2, mu) == pytest.approx(np.sqrt(1 + mu * mu))


def test_3d_cone_between_inscribed_and_circumscribed_pyramids(packings):
    net, mu = packings["3d"], 0.5
    exact = max_shear(net, mu=mu, angle_deg=30.0)
    inner = max_shear(net, mu=mu, angle_deg=30.0, cone=ConeApproximation("inscribed", 8), solver="highs")
    outer = max_shear(net, mu=mu, angle_deg=30.0, cone=ConeApproximation("circumscribed", 8), solver="highs")
    assert exact.backend == "clarabel" and inner.backend == "highs"
    assert inner.tau_m - 1e-7 <= exact.tau_m <= outer.tau_m + 1e-7
    assert exact.tau_m <= tau_upper_bound(3, mu) and exact.residuals.cone < 1e-7
    assert max_shear(net, angle_deg=30.0).tau_m < inner.tau_m


# ---------------------------------------------------------------------------------- bisection
def _feasible(net, stress, mu=None) -> bool:
    model = build_model(net, mu=mu, stress=stress)
    try:
        minimize(get_backend("highs").open(model), np.zeros(model.n_vars))
    except InfeasibleError:
        return False
    return True


def _bisect(net, pressure, phi, mu=None, steps=30) -> float:
    shear = unit_shear(principal_axes(net.dim, phi))
    lo, hi = 0.0, tau_upper_bound(net.dim, mu or 0.0) + 1e-3
    assert _feasible(net, pressure * np.eye(net.dim), mu) and not _feasible(net, pressure * (np.eye(net.dim) + hi * shear), mu)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _feasible(net, pressure * (np.eye(net.dim) + mid * shear), mu) else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("name, phi, mu", [("2d-low", 0.0, None), ("2d-high", 63.0, None), ("3d", 45.0, None),
                                           ("2d-low", 45.0, 0.5)])
def test_lp_agrees_with_bisection_on_feasibility(packings, name, phi, mu):
    net = packings[name]
    if mu is not None:
        net = jammed(40, 2, pressure=1e-2, seed=5)  # small: frictional simplex feasibility solves are slow
    r = max_shear(net, angle_deg=phi, mu=mu, solver="highs")
    assert abs(r.tau_m - _bisect(net, r.pressure, phi, mu)) < BISECTION_TOL


# ---------------------------------------------------------------------------------- scans and solvers
def test_warm_scan_matches_cold_scan_and_clarabel(packings):
    net = packings["2d-low"]
    model = build_model(net)
    warm = shear_scan(model, 10)
    cold = shear_scan(model, 10, method="cold")
    primal = shear_scan(model, 10, options=SolverOptions(simplex="primal"))
    ipm = shear_scan(model, 10, solver="clarabel")
    assert warm.method == "warm" and warm.warm_cold_gap < 1e-9
    assert np.allclose(warm.tau_m, cold.tau_m, rtol=0, atol=1e-9)
    assert np.allclose(primal.tau_m, cold.tau_m, rtol=0, atol=1e-9)
    assert np.allclose(ipm.tau_m, cold.tau_m, rtol=0, atol=1e-6)
    assert np.array_equal(warm.angles, scan_angles(10))
    assert warm.tau_min == pytest.approx(min(cold.tau_m)) and warm.tau_mean == pytest.approx(np.mean(cold.tau_m))
    # odd K: no angle 90 degrees from the first, so one extra solve proves isotropic feasibility
    assert shear_scan(model, 5).tau_m == pytest.approx(cold.tau_m[::2], abs=1e-9)


def test_result_network_and_table(packings):
    net = packings["2d-high"]
    r = max_shear(net, mu=0.3, angle_deg=10.0)
    df = r.forces()
    assert list(df.columns) == ["contact", "i", "j", "fn", "ft"] and len(df) == r.fn.size
    assert np.all(r.fn >= -1e-7 * r.fn.mean()) and np.all(np.abs(r.ft[:, 0]) <= 0.3 * r.fn + 1e-7 * r.fn.mean())
    assert r.as_dict()["status"] == "optimal" and r.as_dict()["max_residual"] < 1e-6


# ---------------------------------------------------------------------------------- errors
def _two_family_lattice(L=5):
    """The triangular lattice without its 120-degree bonds: carries only F0 x x^T + F60 n n^T."""
    net = triangular(L)
    keep = np.arange(net.n_contacts) < 2 * L * L
    return net.subset(np.ones(net.n_grains, dtype=bool), keep)


def test_network_that_cannot_carry_isotropic_pressure():
    net = _two_family_lattice()
    # phi = 0: tau = 1 (F60 = 0) is the only carried shear, phi = 90 carries none
    with pytest.raises(InfeasibleError, match="cannot carry the isotropic pressure.*at 0 degrees it carries only"):
        max_shear(net, angle_deg=0.0)
    with pytest.raises(InfeasibleError, match="cannot carry the isotropic pressure.*nor any shear of it"):
        max_shear(net, angle_deg=90.0)
    with pytest.raises(InfeasibleError, match="cannot carry the isotropic pressure"):
        shear_scan(net, 4)
    line = square(4)
    only_x = line.subset(np.ones(line.n_grains, dtype=bool), np.abs(line.normal[:, 0]) > 0.5)
    with pytest.raises(InfeasibleError, match="cannot carry the isotropic pressure.*no load-bearing contact reaches it"):
        max_shear(only_x, angle_deg=0.0)


def test_bad_inputs():
    from fneopt.scenes import groove

    with pytest.raises(ModelError, match="periodic"):
        max_shear(groove(60.0))
    with pytest.raises(ModelError, match="isotropic"):
        max_shear(build_model(triangular(4), stress=[1.0, 2.0, 0.0]))
    with pytest.raises(ModelError, match="taken from the model"):
        max_shear(build_model(triangular(4)), mu=0.1)
    with pytest.raises(ModelError, match="orthogonal"):
        max_shear(triangular(4), frame=[[1.0, 1.0], [0.0, 1.0]])
    with pytest.raises(ModelError, match="positive integer"):
        shear_scan(triangular(4), 0)
    with pytest.raises(ModelError, match="method"):
        shear_scan(triangular(4), 4, method="hot")


@pytest.mark.parametrize("status, raw", [(Status.UNBOUNDED, "kUnbounded"), (Status.UNKNOWN, "kUnboundedOrInfeasible")])
def test_unbounded_lp_is_reported(monkeypatch, status, raw):
    # no network of spheres is unbounded (tau_m <= (d/2) sqrt(1 + mu^2)); the path is checked with a stub.
    # 'unbounded or infeasible' is settled by a feasibility solve (here real, and feasible)
    import fneopt.shear as shear
    from fneopt.solve.base import Outcome

    real = shear._ShearLP.solve

    def solve(self, sense):
        if self.solves == 0:  # the maximisation at phi; the others are real
            self.solves += 1
            return Outcome(status, raw, None, -np.inf)
        return real(self, sense)

    monkeypatch.setattr(shear._ShearLP, "solve", solve)
    r = max_shear(triangular(4), angle_deg=45.0)
    assert r.status == "unbounded" and r.tau_m == np.inf and r.residuals is None and np.isnan(r.fn).all()
    assert len(r.forces()) == r.contact_id.size and r.as_dict()["max_residual"] is None


# ---------------------------------------------------------------------------------- command line
def test_cli_yield(tmp_path, capsys):
    tri = tmp_path / "tri.json"
    assert main(["scene", "triangular", "--L", "5", "--out", str(tri)]) == 0
    capsys.readouterr()
    assert main(["yield", str(tri), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["tau_m"] == pytest.approx(1 / np.sqrt(3), abs=LATTICE_TOL) and out["angle"] == 45.0
    assert out["status"] == "optimal" and out["residuals"]["force_balance"] < 1e-9
    assert main(["yield", str(tri), "--scan", "6", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["angles"] == [0.0, 30.0, 60.0, 90.0, 120.0, 150.0]
    assert out["tau_m"] == pytest.approx([1.0, 0.5] * 3, abs=LATTICE_TOL)
    assert out["min"] == pytest.approx(0.5, abs=LATTICE_TOL) and out["mean"] == pytest.approx(0.75, abs=LATTICE_TOL)
    forces = tmp_path / "f.csv"
    assert main(["yield", str(tri), "--angle", "0", "--mu", "0.2", "--out", str(forces)]) == 0
    assert "tau_m = " in capsys.readouterr().out
    assert forces.read_text().splitlines()[0] == "contact,i,j,fn,ft"


def test_cli_yield_errors(tmp_path, capsys):
    from fneopt.io import save_network

    path = tmp_path / "two.json"
    save_network(_two_family_lattice(), path)
    capsys.readouterr()
    assert main(["yield", str(path), "--angle", "90"]) == EXIT_INFEASIBLE
    err = capsys.readouterr().err
    assert err.startswith("fneopt: error: infeasible:") and "isotropic pressure" in err and len(err.splitlines()) == 1
    assert main(["yield", str(path), "--stress", "1,1,0"]) == EXIT_INPUT
    assert "give --pressure" in capsys.readouterr().err
    assert main(["yield", str(path), "--frame", "1,0,0"]) == EXIT_INPUT
