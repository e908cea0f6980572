"""Chebyshev centres within the affine hull: exact shapes, implicit equalities, lattices, cones, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.sparse as sp

from fneopt.center import chebyshev_center
from fneopt.cli import main
from fneopt.errors import InfeasibleError, ModelError
from fneopt.model import build_model
from fneopt.polytope import confirm_implicit, find_implicit_equalities, homogenised_problem, linear_form, reduce
from fneopt.scenes import fcc, groove, triangular
from fneopt.solve import ConicProblem

#: exact LP centres (HiGHS vertices, dense QR basis): agreement to rounding
CENTER_TOL = 1e-9


def simplex(n: int) -> ConicProblem:
    return ConicProblem.from_arrays(A_eq=np.ones((1, n)), b_eq=[1.0], lb=np.zeros(n))


def single_cone(mu: float, height: float = 1.0) -> ConicProblem:
    """{||(x1, x2)|| <= mu x0, x0 <= height}: a solid circular cone."""
    return ConicProblem(A_eq=sp.csr_matrix((0, 3)), b_eq=np.zeros(0), G=sp.csr_matrix((0, 3)), h=np.zeros(0),
                        lb=np.full(3, -np.inf), ub=np.array([height, np.inf, np.inf]),
                        soc_normal=np.array([0]), soc_tangent=np.array([[1, 2]]), mu=mu)


def test_box_centre_and_radius_are_exact():
    lo, hi = np.array([0.0, -1.0, 2.0]), np.array([1.0, 3.0, 2.5])
    c = chebyshev_center(ConicProblem.from_arrays(lb=lo, ub=hi, n_vars=3))
    assert c.radius == pytest.approx(0.25, abs=CENTER_TOL)  # half the thinnest side
    assert c.x[2] == pytest.approx(2.25, abs=CENTER_TOL)
    assert c.dimension == 3 and c.margin >= -CENTER_TOL


@pytest.mark.parametrize("n", [2, 3, 7, 20])
def test_simplex_in_its_hull_has_radius_one_over_sqrt_n_n_minus_1(n):
    # full-space row norms would give 1/n; projected onto the hull the facet normals have length sqrt(1 - 1/n)
    c = chebyshev_center(simplex(n))
    assert c.radius == pytest.approx(1.0 / np.sqrt(n * (n - 1)), abs=CENTER_TOL)
    assert np.allclose(c.x, 1.0 / n, atol=CENTER_TOL)
    assert c.dimension == n - 1
    assert c.residuals.max <= CENTER_TOL


def test_implicit_equality_is_found_and_restricted_first():
    # x_3 <= 0 together with x >= 0 forces x_3 = 0: the set is the 4-simplex of the other coordinates
    n = 5
    G = np.zeros((1, n))
    G[0, 3] = 1.0
    p = ConicProblem.from_arrays(A_eq=np.ones((1, n)), b_eq=[1.0], G=G, h=[0.0], lb=np.zeros(n))
    imp = find_implicit_equalities(linear_form(p))
    assert imp.count == 2  # the row x_3 <= 0 and the bound x_3 >= 0
    c = chebyshev_center(p)
    assert c.dimension == n - 2
    assert c.radius == pytest.approx(1.0 / np.sqrt((n - 1) * (n - 2)), abs=CENTER_TOL)
    assert c.x[3] == pytest.approx(0.0, abs=CENTER_TOL)


def thin_slab(width: float) -> ConicProblem:
    """The 3-simplex with ``x_2 <= width``: the row x_2 <= width is slack only within ``width``."""
    G = np.array([[0.0, 0.0, 1.0]])
    return ConicProblem.from_arrays(A_eq=np.ones((1, 3)), b_eq=[1.0], G=G, h=[width], lb=np.zeros(3))


@pytest.mark.parametrize("width", [1e-3, 1e-5])
def test_a_thin_slab_is_not_an_implicit_equality(width):
    p = thin_slab(width)
    imp = find_implicit_equalities(linear_form(p))
    assert imp.count == 0
    assert 0 < imp.relative_interior[2] < width
    c = chebyshev_center(p)
    # in the plane sum x = 1 the slab is width / sqrt(2/3) wide: the largest ball has half that
    assert c.dimension == 2 and c.radius == pytest.approx(width * np.sqrt(3 / 8), rel=1e-6)


def test_the_confirmation_frees_candidates_that_are_slack_somewhere():
    # what the homogenised search can leave at 0 when its scale lam would have to reach 1 / width
    # (the Coulomb rows of a 2D LAMMPS contact at mu = 1e-3): the slab row, slack up to 1e-5, next to
    # the truly implicit pair x_1 <= 0, x_1 >= 0
    G = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    form = linear_form(ConicProblem.from_arrays(A_eq=np.ones((1, 3)), b_eq=[1.0], G=G, h=[1e-5, 0.0], lb=np.zeros(3)))
    problem = homogenised_problem(form)
    implicit = [1, 3]  # x_1 <= 0 and -x_1 <= 0 (rows of form.G)
    candidates = np.array([0, *implicit])
    x_guess = np.array([1.0, 0.0, 0.0])
    rows, tight, x = confirm_implicit(problem, form, candidates, np.zeros(0, np.int64), x_guess, "auto", None)
    assert rows.tolist() == implicit and tight.size == 0
    assert 0 < x[2] < 1e-5 and abs(x[1]) < CENTER_TOL  # slack on the slab, still on the implicit face


def test_empty_and_unbounded_sets_raise():
    with pytest.raises(InfeasibleError):
        chebyshev_center(ConicProblem.from_arrays(A_eq=np.ones((1, 3)), b_eq=[-1.0], lb=np.zeros(3)))
    with pytest.raises(ModelError, match="unbounded"):
        chebyshev_center(ConicProblem.from_arrays(lb=np.zeros(2), n_vars=2))


@pytest.mark.parametrize("L", [4, 6])
def test_triangular_lattice_centre_is_the_uniform_network(L):
    # with <f> = 1 every contact satisfies fn >= r sqrt(P_cc), P_cc = N_w / M = (N - 1) / (3N) by symmetry,
    # and min fn <= mean fn = 1: r = sqrt(3N / (N - 1)), attained only at fn = 1 everywhere
    N = L * L
    c = chebyshev_center(build_model(triangular(L)))
    assert c.radius == pytest.approx(np.sqrt(3 * N / (N - 1)), abs=1e-9)
    assert np.allclose(c.fn, 1.0, atol=1e-9)
    assert c.dimension == N - 1 and c.implicit_zero_contacts == ()
    assert c.residuals.max < 1e-12 and c.margin >= -1e-9


def test_frictional_triangular_centre_is_well_inside():
    model = build_model(triangular(5), mu=0.3)
    c = chebyshev_center(model)
    assert c.radius > 0.1
    assert c.dimension == model.n_vars - np.linalg.matrix_rank(model.A_eq.toarray())
    slack = model.mu * c.fn - np.abs(c.ft[:, 0])
    assert slack.min() > 0.1 and c.fn.min() > 0.5
    assert c.residuals.max < 1e-9 and c.margin >= -1e-9


def test_groove_centre_is_the_middle_of_its_segment():
    # mu = 0.3, 90 degrees: the set is a segment in F = fn_L = fn_R with ft_R = -ft_L = -(W - 2 F s) / (2 c);
    # its direction (1, 1, -1, 1) has length 2, so r = (F_max - F_min), and the centre is the middle
    a = np.radians(45.0)
    s, co, mu = np.sin(a), np.cos(a), 0.3
    f_min, f_max = 1 / (2 * (s + mu * co)), 1 / (2 * (s - mu * co))
    c = chebyshev_center(build_model(groove(90.0, 1.0), mu=mu))
    assert c.dimension == 1
    assert c.fn == pytest.approx([(f_min + f_max) / 2] * 2, abs=1e-9)
    assert c.radius == pytest.approx(f_max - f_min, abs=1e-9)


def test_single_point_set_has_dimension_and_radius_zero():
    c = chebyshev_center(build_model(groove(90.0, 1.0)))
    assert c.dimension == 0 and c.radius == 0.0
    assert c.fn == pytest.approx([1 / np.sqrt(2)] * 2)


def test_cone_radius_is_the_conservative_bound():
    # x_t = 0 by symmetry: x0 + r <= 1 and mu x0 >= r (1 + mu) give r = mu / (1 + 2 mu),
    # below the exact inscribed radius sin(a) / (1 + sin(a)), tan(a) = mu
    mu = 0.7
    c = chebyshev_center(single_cone(mu))
    assert c.conservative
    assert c.radius == pytest.approx(mu / (1 + 2 * mu), rel=1e-6)
    sin_a = np.sin(np.arctan(mu))
    assert c.radius < sin_a / (1 + sin_a)


def test_fcc_frictional_centre_respects_every_cone():
    model = build_model(fcc(2), mu=0.3)
    c = chebyshev_center(model)
    assert c.conservative and c.radius > 0
    cone_slack = model.mu * c.fn - np.linalg.norm(c.ft, axis=1)
    assert cone_slack.min() > 0
    assert c.residuals.max < 1e-7 and c.margin >= -1e-6


def test_hull_reuse_gives_the_same_centre():
    model = build_model(triangular(4), mu=0.2)
    poly = reduce(model)
    a = chebyshev_center(model, reduced=poly)
    b = chebyshev_center(model)
    assert a.radius == pytest.approx(b.radius, abs=1e-12)


def test_cli_center_json(tmp_path, capsys):
    path = tmp_path / "tri.json"
    assert main(["scene", "triangular", "--L", "4", "--out", str(path)]) == 0
    capsys.readouterr()
    assert main(["center", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["radius"] == pytest.approx(np.sqrt(48 / 15), abs=1e-9)
    assert len(out["fn"]) == 48 and out["status"] == "optimal"
    assert main(["center", str(path), "--mu", "0.3"]) == 0
    assert "Chebyshev radius" in capsys.readouterr().out
