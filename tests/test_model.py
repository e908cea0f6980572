"""The model holds only what a scene needs; options and infeasible loads give typed errors."""

from __future__ import annotations

import numpy as np
import pytest

from fneopt.errors import InfeasibleError, ModelError
from fneopt.model import ConeApproximation, build_model, stress_from_components
from fneopt.network import Network
from fneopt.scenes import fcc, groove, square, triangular
from fneopt.solve import get_backend, minimize


def test_frictionless_has_only_normal_forces_and_no_torque_rows():
    m = build_model(triangular(4))
    assert m.component_names == ("n",)
    assert m.n_vars == m.n_contacts
    assert not any("torque" in lab for lab in m.eq_labels)
    assert m.G.shape[0] == 0 and not m.has_cones
    # the two translation rows of the periodic cell are dropped, the stress rows are there
    assert len([lab for lab in m.dropped_rows if "redundant" in lab]) == 2
    assert sum(lab.startswith("stress") for lab in m.eq_labels) == 3


def test_frictional_2d_is_an_lp_with_torque_rows():
    m = build_model(triangular(4), mu=0.5)
    assert m.component_names == ("n", "t")
    assert not m.has_cones
    assert m.G.shape[0] == 2 * m.n_contacts
    assert sum("torque" in lab for lab in m.eq_labels) == 16


def test_frictional_3d_has_cones_or_pyramids():
    m = build_model(fcc(2), mu=0.3)
    assert m.component_names == ("n", "t1", "t2")
    assert len(m.soc_normal) == m.n_contacts and m.G.shape[0] == 0
    assert sum("torque" in lab for lab in m.eq_labels) == 3 * 32
    p = build_model(fcc(2), mu=0.3, cone=ConeApproximation("inscribed", 8))
    assert not p.has_cones and p.G.shape[0] == 8 * p.n_contacts
    assert p.cone.relative_error == pytest.approx(1 - np.cos(np.pi / 8))


def test_mu_zero_is_frictionless():
    assert build_model(triangular(4), mu=0.0).n_tangential == 0


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"mu": -0.1}, "mu must be finite and >= 0"),
        ({"mu": float("nan")}, "mu must be finite"),
        ({"mu": "abc"}, "mu must be a number"),
        ({"pressure": -1.0}, "pressure must be finite and > 0"),
        ({"pressure": 1.0, "stress": [1, 1, 0]}, "either pressure or stress"),
        ({"stress": [1, 1]}, "stress needs 3 components"),
        ({"stress": [[1, 0.5], [0, 1]]}, "symmetric"),
    ],
)
def test_bad_model_options(kwargs, message):
    with pytest.raises(ModelError, match=message):
        build_model(triangular(4), **kwargs)


def test_stress_needs_a_periodic_box():
    with pytest.raises(ModelError, match="periodic box"):
        build_model(groove(90), pressure=1.0)


def test_friction_beyond_3d_is_refused():
    pos = np.array([[0, 0, 0, 0], [1.0, 0, 0, 0]])
    net = Network.from_arrays(pos, [0.5, 0.5], [0], [1], box=[3.0] * 4)
    with pytest.raises(ModelError, match="2D and 3D only"):
        build_model(net, mu=0.5)


def test_nothing_imposed():
    net = groove(90)
    unloaded = net.with_load(np.zeros_like(net.load))
    with pytest.raises(ModelError, match="nothing is imposed"):
        build_model(unloaded)


def test_loaded_grain_without_contacts_is_infeasible_and_named():
    pos = [[0.0, 0.0], [1.0, 0.0], [5.0, 5.0]]
    net = Network.from_arrays(pos, [0.5] * 3, [0], [1], fixed=[True, False, False],
                              load=[[0, 0], [-1.0, 0], [0, -1.0]])
    with pytest.raises(InfeasibleError, match="grain 2 carries load"):
        build_model(net)


def test_floating_cluster_with_net_load_is_infeasible():
    lattice = triangular(4)
    load = np.zeros((16, 2))
    load[3] = [0.0, -1.0]
    net = lattice.with_load(load)
    with pytest.raises(InfeasibleError, match="net external load"):
        build_model(net)


def test_shear_no_contact_carries_is_infeasible():
    # square lattice: no contact contributes to sigma_xy
    with pytest.raises(InfeasibleError, match="stress xy"):
        build_model(square(4), stress=[1.0, 1.0, 0.1])


def test_infeasible_load_from_the_solver_names_the_rows():
    # frictionless networks cannot carry tau > 1 (README, "Exact checks the tests hold")
    p = 1.0
    model = build_model(triangular(4), stress=[p, p, 1.05 * p])
    with pytest.raises(InfeasibleError) as info:
        minimize(get_backend("highs").open(model), np.zeros(model.n_vars))
    assert "infeasible" in str(info.value) and "stress" in str(info.value)


def test_verify_detects_broken_balance():
    model = build_model(triangular(4))
    x = minimize(get_backend("highs").open(model), np.ones(model.n_vars)).x
    assert model.verify(x).max < 1e-10
    bad = x.copy()
    bad[0] += 0.1
    res = model.verify(bad)
    assert res.force_balance == pytest.approx(0.1, rel=1e-6)
    assert res.stress > 0


def test_stress_components_order():
    s = stress_from_components([1, 2, 3, 4, 5, 6], 3)
    assert s[0, 0] == 1 and s[2, 2] == 3 and s[0, 1] == 4 and s[0, 2] == 5 and s[1, 2] == 6
    assert np.allclose(s, s.T)


def test_caller_network_is_not_mutated():
    net = triangular(4)
    before = net.position.copy()
    build_model(net, mu=0.3)
    assert np.array_equal(net.position, before)
