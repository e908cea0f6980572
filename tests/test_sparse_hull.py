"""The sparse null-space basis of the affine hull (issue 13: sampling past the dense QR's limit)."""

from __future__ import annotations

import resource
import sys
import warnings

import numpy as np
import pytest
import scipy.sparse as sp

from fneopt import polytope
from fneopt.errors import ModelError
from fneopt.model import build_model
from fneopt.polytope import affine_hull, find_implicit_equalities, linear_form, reduce, sparse_affine_hull
from fneopt.sampling.diagnostics import MixingWarning
from fneopt.sampling.sampler import sample
from fneopt.scenes import triangular
from fneopt.scenes.jammed import jammed
from fneopt.solve import ConicProblem

#: both bases span the same null space: projectors, x0 and reduced row norms agree to this
SAME_TOL = 1e-12
#: every draw satisfies the constraints to this (scaled variables, absolute)
SAMPLE_TOL = 1e-9


def _check_against_dense(A: sp.spmatrix, b: np.ndarray, point: np.ndarray) -> np.ndarray:
    x0, B = sparse_affine_hull(A, b, point)
    x0_d, B_d = affine_hull(A, b, point, method="dense")
    k = B.shape[1]
    assert B.shape == B_d.shape and B.flags.c_contiguous
    assert np.max(np.abs(B.T @ B - np.eye(k)), initial=0.0) <= SAME_TOL
    assert np.max(np.abs(A @ B), initial=0.0) <= SAME_TOL * max(1.0, abs(A).max())
    assert np.max(np.abs(B @ B.T - B_d @ B_d.T), initial=0.0) <= SAME_TOL
    assert np.max(np.abs(x0 - x0_d)) <= SAME_TOL * max(1.0, np.max(np.abs(x0_d)))
    return B


@pytest.fixture(scope="module")
def packing():
    return jammed(200, pressure=1e-2, seed=3)


@pytest.mark.parametrize("mu", [None, 0.5])
def test_sparse_basis_spans_the_dense_null_space_of_a_packing(packing, mu):
    model = build_model(packing, mu=mu, pressure=1e-2)
    form = linear_form(model)
    imp = find_implicit_equalities(form)
    dense = reduce(form, implicit=imp, hull="dense")
    sparse = reduce(form, implicit=imp, hull="sparse")
    assert sparse.hull_method == "sparse" and dense.hull_method == "dense"
    _check_against_dense(sparse.A_hull, sparse.b_hull, imp.relative_interior)
    assert sparse.dim == dense.dim and np.array_equal(sparse.rows, dense.rows)
    assert np.allclose(sparse.row_norm, dense.row_norm, rtol=0, atol=SAME_TOL)
    assert np.allclose(sparse.h, dense.h, rtol=0, atol=SAME_TOL)


def test_dependent_and_zero_rows_are_allowed(rng):
    # a sparse banded system plus duplicated, scaled, summed and empty rows (rank 290 of 297 rows)
    n, m = 400, 290
    A = sp.random(m, n, density=0.01, random_state=1, format="csr") + sp.eye(m, n, format="csr")
    extra = sp.vstack([A[:3], 1e3 * A[5:6], sp.csr_matrix(np.ones((1, m))) @ A, sp.csr_matrix((2, n))])
    A_dep = sp.vstack([A, extra], format="csr")
    x = rng.random(n)
    B = _check_against_dense(A_dep, A_dep @ x, x + rng.standard_normal(n))
    assert B.shape[1] == n - m


def test_implicit_equalities_and_cone_apexes(rng):
    # the triangular lattice at sigma = diag(p, 0): 2 L^2 implicit zeros join the equalities
    net = triangular(4)
    model = build_model(net, stress=[build_model(net).stress[0, 0], 0.0, 0.0])
    dense, sparse = reduce(model, hull="dense"), reduce(model, hull="sparse")
    assert sparse.dim == dense.dim == 3
    assert np.max(np.abs(sparse.basis @ sparse.basis.T - dense.basis @ dense.basis.T)) <= SAME_TOL
    # a cone pinned to its apex by x_n <= 0 and one free cone
    cones = ConicProblem(A_eq=sp.csr_matrix(np.array([[0.0, 0, 0, 1, 1, 1]])), b_eq=np.array([1.0]),
                         G=sp.csr_matrix((0, 6)), h=np.zeros(0), lb=np.full(6, -np.inf),
                         ub=np.array([0.0, np.inf, np.inf, np.inf, np.inf, np.inf]),
                         soc_normal=np.array([0, 3]), soc_tangent=np.array([[1, 2], [4, 5]]), mu=0.5)
    dense, sparse = reduce(cones, hull="dense"), reduce(cones, hull="sparse")
    assert len(sparse.implicit.apex_cones) == 1 and sparse.dim == dense.dim == 2
    assert np.max(np.abs(sparse.basis @ sparse.basis.T - dense.basis @ dense.basis.T)) <= SAME_TOL


def test_fully_determined_and_unconstrained_sets():
    A = sp.identity(5, format="csr")
    x0, B = sparse_affine_hull(A, np.arange(5.0), np.zeros(5))
    assert B.shape == (5, 0) and np.allclose(x0, np.arange(5.0))
    x0, B = sparse_affine_hull(sp.csr_matrix((2, 4)), np.zeros(2), np.ones(4))
    assert np.array_equal(B, np.eye(4)) and np.array_equal(x0, np.ones(4))


def test_hull_option_is_checked():
    with pytest.raises(ModelError, match="hull must be"):
        reduce(ConicProblem.from_arrays(A_eq=np.ones((1, 3)), b_eq=[1.0], lb=np.zeros(3)), hull="qr")


def _chain_polytope(n: int) -> ConicProblem:
    """``0 <= x <= 1`` with ``x_i + x_{i+1} + x_{i+2} = 1`` for ``i < n - 10`` (dimension 10)."""
    rows = n - 10
    i = np.repeat(np.arange(rows), 3)
    j = (np.arange(rows)[:, None] + np.arange(3)).ravel()
    A = sp.csr_matrix((np.ones(3 * rows), (i, j)), shape=(rows, n))
    return ConicProblem(A_eq=A, b_eq=np.ones(rows), G=sp.csr_matrix((0, n)), h=np.zeros(0),
                        lb=np.zeros(n), ub=np.ones(n))


def test_sampling_above_the_old_dense_limit():
    n = polytope.DENSE_HULL_LIMIT + 1000
    problem = _chain_polytope(n)
    with pytest.raises(ModelError, match="dense affine-hull limit"):
        reduce(problem, hull="dense")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MixingWarning)
        res = sample(problem, 200, seed=5, chains=2, thin=20, method="dense")
    assert res.poly.hull_method == "sparse" and res.poly.dim == 10
    x = res.x
    assert np.max(np.abs(problem.A_eq @ x.T - 1.0)) <= SAMPLE_TOL
    assert np.min(x) >= -SAMPLE_TOL and np.max(x) <= 1 + SAMPLE_TOL


@pytest.mark.slow
@pytest.mark.parametrize(("n_grains", "mu"), [(5000, None), (2000, 0.5)])
def test_large_packings_sample_in_bounded_memory(n_grains, mu):
    # issue 13: 10^4 samples of a 2D N = 5000 frictionless / N = 2000 frictional packing, peak RSS <= 4 GB
    net = jammed(n_grains, pressure=1e-2, seed=1)
    model = build_model(net, mu=mu, pressure=1e-2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MixingWarning)
        res = sample(model, 10_000, seed=1, chains=4)
    assert res.poly.hull_method == "sparse"
    assert max(res.max_violation().values()) <= SAMPLE_TOL
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * (1 if sys.platform == "darwin" else 1024)
    assert peak <= 4 * 2**30, f"peak RSS {peak / 2**30:.2f} GiB"
