"""A sparse (localised) basis of the affine hull, for hit-and-run steps that cost O(support).

The force polytope lives in the affine hull ``{x : A x = b}``; its directions are the null space of
``A`` (force and torque balance of every grain, the imposed stress). In a hyperstatic packing that
null space is spanned, up to a few global states, by *local self-stresses*: force patterns on a
small cluster that balance every grain (and, not winding around the cell, carry no stress). A basis
of such states makes the per-axis data ``G B e_j`` of coordinate hit-and-run sparse: a step costs
the rows the state touches instead of every row.

Construction (:func:`local_null_basis`), with the rows of ``A`` scaled to unit norm:

1. Variables are ordered for locality (reverse Cuthill-McKee of the graph that links two variables
   sharing a sparse row; rows with many entries, such as the stress rows, do not link).
2. Passes with growing window sizes (:data:`WINDOW_SIZES` variables): windows are breadth-first
   balls of that graph, centred every quarter window along the ordering. A window's columns and
   every row they touch (dense rows included) form a small dense matrix; each vector of its null
   space (SVD) is an exact state of the whole network with that support. The window's states are
   put in echelon form on pivots from a QR with column pivoting (each state 1 at its own pivot, 0 at
   the window's others), which separates states living on disjoint clusters.
3. The candidates of a pass (each distinct state once) are offered sparsest first to a greedy
   choice that keeps a state when it is independent enough of those kept (:class:`_IndependentSet`:
   a Gaussian projection and Gram-Schmidt; the threshold :data:`SELECT_RTOL` bounds the condition
   number). Passes stop once the null space is spanned.
4. What no window holds (states winding around the cell, or spread wider than the largest window)
   is a dense remainder: random null vectors made orthogonal to the local states
   (:func:`_remainder`), usually few.

Columns are scaled to unit norm. Coordinate hit-and-run along any fixed basis of the hull samples
the uniform measure (a linear map has a constant Jacobian), so the basis changes the cost and the
mixing of the walk, never its answer. The basis is checked (``|A_s B|`` below
:data:`LOCAL_RESIDUAL`, the dimension equal to ``n - rank(A)``) and its condition number reported.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg
from scipy.sparse.csgraph import reverse_cuthill_mckee

from fneopt.errors import ModelError
from fneopt.polytope import (
    ImplicitEqualities,
    LinearForm,
    RowSpace,
    Target,
    find_implicit_equalities,
    hull_equalities,
    linear_form,
)
from fneopt.sampling.rounding import damped_newton
from fneopt.solve import SolverOptions

#: variables per window, one pass per size (the last pass's windows bound the dense SVDs: ~0.05 s each)
WINDOW_SIZES = (12, 36, 108, 324)
#: window centres every this fraction of a window along the locality ordering
WINDOW_STRIDE = 0.25
#: singular values below this times the window's largest count as null (rows scaled to unit norm)
NULL_RTOL = 1e-11
#: entries below this times a state's largest are rounding noise of an exact zero and are dropped
DROP_RTOL = 1e-13
#: rows with more than this many times the median entries (the stress rows) do not link variables
DENSE_ROW_FACTOR = 8.0
#: a state joins the basis when its projection keeps this fraction of its length outside the span of
#: those already kept (the independence test of :class:`_IndependentSet`; bounds the condition number)
SELECT_RTOL = 0.3
#: states tested per block (matrix products against the kept ones)
SELECT_BLOCK = 256
#: random null vectors drawn beyond the missing count for the remainder
REMAINDER_OVERSAMPLE = 8
#: largest ``|A_s B|`` accepted (unit rows, unit columns)
LOCAL_RESIDUAL = 1e-10
#: the condition number of ``B`` is computed exactly (dense ``B^T B``) up to this dimension
CONDITION_DENSE_LIMIT = 4000


@dataclass(frozen=True, eq=False)
class LocalBasis:
    """A sparse basis of ``null(A)``.

    Attributes
    ----------
    basis
        ``B``, n x dim, CSC, unit columns: the local states first (in the order found), then the
        remainder.
    local
        Columns found in windows (each supported within one window).
    passes
        ``(window size, states found)`` per pass.
    condition
        ``sigma_max / sigma_min`` of ``B`` (1 for an orthonormal basis); NaN where not computed.
    residual
        ``max |A_s B|`` (rows of ``A`` scaled to unit norm).
    seconds
        Wall time of the construction.
    """

    basis: sp.csc_matrix
    local: int
    passes: tuple[tuple[int, int], ...]
    condition: float
    residual: float
    seconds: float

    @property
    def dim(self) -> int:
        return int(self.basis.shape[1])

    @property
    def remainder(self) -> int:
        """Columns from the global remainder (dense)."""
        return self.dim - self.local

    @property
    def support(self) -> np.ndarray:
        """Non-zeros per column."""
        return np.diff(self.basis.indptr)

    def as_dict(self) -> dict:
        sup = self.support
        return {"dimension": self.dim, "local": self.local, "remainder": self.remainder,
                "passes": [list(p) for p in self.passes], "condition": self.condition, "residual": self.residual,
                "mean_support": float(sup.mean()) if sup.size else 0.0,
                "max_support": int(sup.max(initial=0)), "seconds": self.seconds}


def local_null_basis(A: sp.spmatrix, sizes: tuple[int, ...] = WINDOW_SIZES, rows: RowSpace | None = None,
                     seed: int = 0) -> LocalBasis:
    """A sparse basis of ``null(A)`` of local states (module docstring).

    Parameters
    ----------
    A
        Equality rows (sparse m x n; zero and dependent rows allowed).
    sizes
        Window sizes (variables) of the passes, increasing.
    rows
        The :class:`~fneopt.polytope.RowSpace` of ``A`` if already factorised (its null dimension is
        the target count).
    seed
        Seed of the random projection of the independence test (fixed: the basis is reproducible).

    Raises
    ------
    ModelError
        The basis does not reach :data:`LOCAL_RESIDUAL` or the expected dimension.
    """
    t0 = time.perf_counter()
    A = sp.csr_matrix(A, dtype=float)
    n = A.shape[1]
    rows = rows if rows is not None else RowSpace(A, np.zeros(A.shape[0]))
    target = rows.null_dimension
    As = rows.As.tocsr()
    Acsc = As.tocsc()
    adjacency = _variable_graph(As)
    order = reverse_cuthill_mckee(adjacency, symmetric_mode=True) if n else np.zeros(0, dtype=np.int32)
    rng = np.random.default_rng(seed)
    chosen = _IndependentSet(n, target, rng)
    passes = []
    for size in sizes:
        if chosen.full:
            break
        stride = max(1, int(size * WINDOW_STRIDE))
        candidates = []
        for centre in order[::stride]:
            candidates.extend(_window_states(Acsc, _ball(adjacency, int(centre), size)))
        candidates = _distinct(candidates)
        candidates.sort(key=lambda state: state[0].size)       # the sparsest first
        passes.append((int(size), chosen.offer(candidates)))
    local = chosen.count
    columns = [_columns(n, chosen.states)]
    if not chosen.full:
        columns.append(_remainder(rows, columns[0], target - local, rng))
    B = _unit_columns(sp.hstack(columns, format="csc"))
    B = _polish(B, As, rows)
    residual = float(np.max(np.abs((As @ B).data), initial=0.0))
    if residual > LOCAL_RESIDUAL:
        raise ModelError(f"the local basis leaves |A B| = {residual:.1e} > {LOCAL_RESIDUAL:g}")
    return LocalBasis(B, local, tuple(passes), basis_condition(B), residual, time.perf_counter() - t0)


def _unit_columns(B: sp.spmatrix) -> sp.csc_matrix:
    norms = np.sqrt(np.asarray(B.multiply(B).sum(axis=0)).ravel())
    B = (B @ sp.diags(1.0 / np.where(norms > 0, norms, 1.0))).tocsc()
    B.sort_indices()
    return B


def _polish(B: sp.csc_matrix, As: sp.csr_matrix, rows: RowSpace) -> sp.csc_matrix:
    """Columns whose ``|A_s b|`` exceeds :data:`LOCAL_RESIDUAL` projected onto ``null(A)`` (twice, by the
    sparse projector of ``rows``) and made unit again.

    A window's null vector of a nearly singular cluster (near-isostatic packings) can leave ~1e-10
    of unit rows and columns, whatever the units of the network; the projection removes it at
    the price of a denser column (usually a handful of columns).
    """
    if As.shape[0] == 0 or B.shape[1] == 0:
        return B
    col_res = np.asarray(abs(As @ B).max(axis=0).todense()).ravel()
    bad = np.flatnonzero(col_res > LOCAL_RESIDUAL)
    if not bad.size:
        return B
    X = B[:, bad].toarray()
    for _ in range(2):
        X = rows.project_null(X)
    X /= np.maximum(np.linalg.norm(X, axis=0), 1e-300)
    B = B.tolil()
    B[:, bad] = X
    return _unit_columns(B.tocsc())


def _distinct(states: list[tuple[np.ndarray, np.ndarray]]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each state once (overlapping windows find the same state of one cluster again): same support and
    the same values up to scale (to 1e-9)."""
    seen: set[bytes] = set()
    out = []
    for idx, vals in states:
        key = idx.tobytes() + np.round(vals / vals[np.argmax(np.abs(vals))], 9).tobytes()
        if key not in seen:
            seen.add(key)
            out.append((idx, vals))
    return out


def _remainder(rows: RowSpace, S: sp.csc_matrix, missing: int, rng: np.random.Generator) -> sp.csc_matrix:
    """``missing`` orthonormal vectors of ``null(A)`` orthogonal to the local states ``S`` (dense columns).

    Random null vectors (the sparse projector of ``rows``, twice) lose their part in ``span(S)`` by
    least squares with the sparse normal matrix ``S^T S`` (twice); the SVD of what is left has
    ``missing`` singular values well above the rest.

    Raises
    ------
    ModelError
        The gap is not there (the local states are not independent, or the dimension is off).
    """
    n = rows.n
    X = rows.project_null(rows.project_null(rng.standard_normal((n, missing + REMAINDER_OVERSAMPLE))))
    if S.shape[1]:
        StS = scipy.sparse.linalg.splu((S.T @ S).tocsc())
        for _ in range(2):
            X -= S @ StS.solve(np.asarray(S.T @ X))
    U, sv, _ = scipy.linalg.svd(X, full_matrices=False, check_finite=False)
    if sv.size < missing or sv[missing - 1] <= 1e3 * (sv[missing] if sv.size > missing else 0.0) + 1e-300:
        raise ModelError(f"the hull's remainder beyond {S.shape[1]} local states is not {missing}-dimensional "
                         f"(singular values {sv[max(missing - 2, 0):missing + 2]})")
    return sp.csc_matrix(U[:, :missing])


def basis_condition(B: sp.spmatrix) -> float:
    """``sigma_max / sigma_min`` of ``B`` from the eigenvalues of ``B^T B`` (NaN above the dense limit)."""
    k = B.shape[1]
    if k == 0:
        return 1.0
    if k > CONDITION_DENSE_LIMIT:
        return float("nan")
    ev = np.linalg.eigvalsh((B.T @ B).toarray())
    return float(np.sqrt(ev[-1] / ev[0])) if ev[0] > 0 else float("inf")


def _variable_graph(As: sp.csr_matrix) -> sp.csr_matrix:
    """Variables linked when they share a row that is not dense (pattern of ``S^T S``)."""
    nnz = np.diff(As.indptr)
    live = nnz[nnz > 0]
    limit = DENSE_ROW_FACTOR * max(float(np.median(live)) if live.size else 1.0, 1.0)
    S = As[np.flatnonzero(nnz <= limit)].copy()
    S.data[:] = 1.0
    G = (S.T @ S).tocsr()
    G.setdiag(0)
    G.eliminate_zeros()
    return G


def _ball(graph: sp.csr_matrix, centre: int, size: int) -> np.ndarray:
    """The ``size`` variables nearest to ``centre``: breadth-first, then in index order where the
    component runs out (variables linked only by a dense row, such as the coordinates of a simplex)."""
    indptr, indices = graph.indptr, graph.indices
    seen = {centre}
    ball = [centre]
    frontier = [centre]
    while frontier and len(ball) < size:
        nxt = []
        for v in frontier:
            for u in indices[indptr[v]:indptr[v + 1]]:
                u = int(u)
                if u not in seen:
                    seen.add(u)
                    nxt.append(u)
        nxt.sort()
        nxt = nxt[:size - len(ball)]
        ball.extend(nxt)
        frontier = nxt
    n = graph.shape[0]
    v = centre
    while len(ball) < min(size, n):
        v = (v + 1) % n
        if v not in seen:
            seen.add(v)
            ball.append(v)
    return np.asarray(sorted(ball), dtype=np.int64)


def _window_states(Acsc: sp.csc_matrix, cols: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """States supported on ``cols``: ``(variable indices, values)`` each, in echelon form."""
    sub = Acsc[:, cols]
    touched = np.unique(sub.indices)
    L = sub[touched].toarray()
    if L.shape[0] == 0:
        Z = np.eye(cols.size)
    else:
        _, sv, Vt = scipy.linalg.svd(L, full_matrices=True, check_finite=False, lapack_driver="gesvd")
        tol = NULL_RTOL * max(float(sv[0]) if sv.size else 0.0, 1.0)
        rank = int(np.sum(sv > tol))
        Z = Vt[rank:].T
    k = Z.shape[1]
    if k == 0:
        return []
    _, _, piv = scipy.linalg.qr(Z.T, mode="economic", pivoting=True, check_finite=False)
    piv = piv[:k]
    E = np.linalg.solve(Z[piv].T, Z.T).T          # Z (Z[piv])^-1: identity on the pivots
    E[piv] = np.eye(k)
    out = []
    for a in range(k):
        v = E[:, a]
        keep = np.abs(v) > DROP_RTOL * np.max(np.abs(v))
        out.append((cols[keep], v[keep]))
    return out


class _IndependentSet:
    """Greedy choice of linearly independent states, in the order offered.

    Independence is tested on a Gaussian projection ``R x`` with ``2 target + 16`` rows: on the
    ``target``-dimensional null space ``R`` is injective and well conditioned (singular values within
    a factor ~6 of each other), so a state is kept when its projection keeps more than
    :data:`SELECT_RTOL` of its length after removing the span of those kept (two passes of classical
    Gram-Schmidt, blocks of :data:`SELECT_BLOCK` states as matrix products).
    """

    def __init__(self, n: int, target: int, rng: np.random.Generator):
        self.target = int(target)
        p = 2 * self.target + 16
        self.RT = rng.standard_normal((n, p)) / np.sqrt(p)     # R^T: a state's rows are contiguous
        self.Q = np.empty((p, self.target))
        self.states: list[tuple[np.ndarray, np.ndarray]] = []

    @property
    def count(self) -> int:
        return len(self.states)

    @property
    def full(self) -> bool:
        return self.count >= self.target

    def offer(self, candidates: list[tuple[np.ndarray, np.ndarray]]) -> int:
        """Keep the candidates independent of those kept so far; returns how many were kept."""
        kept = 0
        for a in range(0, len(candidates), SELECT_BLOCK):
            if self.full:
                break
            block = candidates[a:a + SELECT_BLOCK]
            P = np.asarray((_columns(self.RT.shape[0], block).T @ self.RT).T)
            norms = np.linalg.norm(P, axis=0)
            start = self.count
            Q = self.Q[:, :start]
            for _ in range(2):
                P -= Q @ (Q.T @ P)
            for b, (state, norm) in enumerate(zip(block, norms)):
                if self.full:
                    break
                v = P[:, b]
                Qn = self.Q[:, start:self.count]              # kept from this block
                for _ in range(2):
                    v = v - Qn @ (Qn.T @ v)
                r = float(np.linalg.norm(v))
                if r > SELECT_RTOL * norm:
                    self.Q[:, self.count] = v / r
                    self.states.append(state)
                    kept += 1
        return kept


def _columns(n: int, states: list[tuple[np.ndarray, np.ndarray]]) -> sp.csc_matrix:
    """The states as columns of an n x len(states) CSC matrix."""
    if not states:
        return sp.csc_matrix((n, 0))
    idx = np.concatenate([i for i, _ in states])
    vals = np.concatenate([v for _, v in states])
    col = np.repeat(np.arange(len(states)), [i.size for i, _ in states])
    return sp.csc_matrix((vals, (idx, col)), shape=(n, len(states)))


@dataclass(frozen=True, eq=False)
class LocalPolytope:
    """The feasible set in the coordinates of a local basis: ``x = x0 + basis @ w`` with sparse ``basis``.

    The sparse counterpart of :class:`fneopt.polytope.ReducedPolytope` for the sampler: ``G w <= h``
    (CSR), and per active cone ``k`` the components ``y_k = (x_n, x_t1, x_t2) = y0[3k:3k+3] + C[3k:3k+3] w``.

    Attributes
    ----------
    form, implicit, A_hull, b_hull
        As in :class:`~fneopt.polytope.ReducedPolytope`.
    x0, basis
        A relative-interior point of the hull and the local basis (n x dim, CSC).
    G, h, rows
        Reduced inequalities (CSR) and each row's index in ``form.G`` (``-1 - r``: ray-cone rows).
    cones, mu, C, y0
        Active cone indices, aperture, and the cone components (CSR 3K x dim, (3K,)).
    local
        How the basis was found.
    start
        The analytic centre of the set in ``w`` (a deep start for every chain).
    """

    form: LinearForm
    implicit: ImplicitEqualities
    A_hull: sp.csr_matrix
    b_hull: np.ndarray
    x0: np.ndarray
    basis: sp.csc_matrix
    G: sp.csr_matrix
    h: np.ndarray
    rows: np.ndarray
    cones: np.ndarray
    mu: float
    C: sp.csr_matrix
    y0: np.ndarray
    local: LocalBasis
    start: np.ndarray
    hull_method: str = "local"

    @property
    def dim(self) -> int:
        return int(self.basis.shape[1])

    @property
    def n_vars(self) -> int:
        return int(self.basis.shape[0])

    def to_full(self, w: np.ndarray) -> np.ndarray:
        """Full-space scaled variables of points ``w`` (rows, dim) -> (rows, n)."""
        w = np.atleast_2d(np.asarray(w, dtype=float))
        return self.x0 + (self.basis @ w.T).T

    def full_columns(self, w: np.ndarray, index: np.ndarray | slice) -> np.ndarray:
        """Full-space variables ``index`` of points ``w`` (..., dim) -> (..., len(index))."""
        B = self.basis[index] if not isinstance(index, slice) else self.basis[index, :]
        flat = np.asarray(w).reshape(-1, self.dim)
        return (self.x0[index] + (B @ flat.T).T).reshape(*np.shape(w)[:-1], -1)

    def to_reduced(self, x: np.ndarray) -> np.ndarray:
        """Coordinates of hull points ``x`` (rows, n): the least-squares solution of ``B w = x - x0``."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        BtB = (self.basis.T @ self.basis).tocsc()
        return np.atleast_2d(scipy.sparse.linalg.spsolve(BtB, self.basis.T @ (x - self.x0).T)).reshape(self.dim, -1).T

    def linear_slack(self, w: np.ndarray) -> np.ndarray:
        return self.h - (self.G @ np.atleast_2d(w).T).T

    def cone_slack(self, w: np.ndarray) -> np.ndarray:
        """``mu x_n - ||x_t||`` of every active cone at points ``w`` (rows, dim) -> (rows, K)."""
        y = (self.y0[:, None] + self.C @ np.atleast_2d(w).T).T.reshape(-1, len(self.cones), 3)
        return self.mu * y[..., 0] - np.linalg.norm(y[..., 1:], axis=-1)


def reduce_local(target: Target | LinearForm, solver: str = "auto", options: SolverOptions | None = None,
                 implicit: ImplicitEqualities | None = None) -> LocalPolytope:
    """Reduce a force model or conic problem to its affine hull with a local basis (module docstring).

    The implicit equalities come from :func:`fneopt.polytope.find_implicit_equalities` (one LP or
    SOCP), the hull point is its relative-interior point projected onto the hull, and the chains'
    start is the analytic centre (damped Newton with sparse Hessians).

    Raises
    ------
    InfeasibleError
        The set is empty.
    ModelError
        The local basis failed its checks, or no point strictly inside was found.
    """
    form = target if isinstance(target, LinearForm) else linear_form(target)
    imp = implicit or find_implicit_equalities(form, solver, options)
    eqs = hull_equalities(form, imp)
    rowspace = RowSpace(eqs.A_hull, eqs.b_hull)
    x0 = rowspace.project_point(imp.relative_interior)
    local = local_null_basis(eqs.A_hull, rows=rowspace)
    B = local.basis
    G_red = (eqs.G @ B).tocsr()
    G_red.eliminate_zeros()
    h_red = eqs.h - eqs.G @ x0
    keep = eqs.keep & (np.diff(G_red.indptr) > 0)
    G_red = G_red[np.flatnonzero(keep)]
    cones = eqs.cones
    comp = np.column_stack([form.cone_normal[cones], form.cone_tangent[cones]]).reshape(-1).astype(np.int64)
    Cm = B[comp].tocsr() if comp.size else sp.csr_matrix((0, B.shape[1]))
    poly = LocalPolytope(form=form, implicit=imp, A_hull=eqs.A_hull, b_hull=eqs.b_hull, x0=x0, basis=B,
                         G=G_red, h=h_red[keep], rows=eqs.row_ids[keep], cones=cones, mu=form.mu, C=Cm,
                         y0=x0[comp], local=local, start=np.zeros(B.shape[1]))
    start = analytic_centre_sparse(poly, np.zeros(B.shape[1]))
    return dataclasses.replace(poly, start=start)


def _sparse_barrier(poly: LocalPolytope, w: np.ndarray) -> tuple[float, np.ndarray, sp.spmatrix | None]:
    """Value, gradient and (sparse) Hessian of ``-sum log s_i - sum_k log(mu^2 x_n^2 - |x_t|^2)`` at ``w``."""
    s = poly.h - poly.G @ w
    if np.any(s <= 0):
        return float("inf"), np.empty(0), None
    value = -float(np.sum(np.log(s)))
    grad = poly.G.T @ (1.0 / s)
    hess = (poly.G.T @ sp.diags(1.0 / s ** 2) @ poly.G)
    K = len(poly.cones)
    if K:
        mu2 = poly.mu ** 2
        y = (poly.y0 + poly.C @ w).reshape(K, 3)
        q = mu2 * y[:, 0] ** 2 - y[:, 1] ** 2 - y[:, 2] ** 2
        if np.any(q <= 0) or np.any(y[:, 0] <= 0):
            return float("inf"), np.empty(0), None
        value -= float(np.sum(np.log(q)))
        My = y * np.array([mu2, -1.0, -1.0])
        grad = grad + poly.C.T @ (-2.0 * My / q[:, None]).reshape(-1)
        # Hessian in y per cone: -2 M / q + 4 (M y)(M y)^T / q^2 (3 x 3 blocks)
        blocks = (-2.0 * np.diag([mu2, -1.0, -1.0])[None] / q[:, None, None]
                  + 4.0 * My[:, :, None] * My[:, None, :] / (q ** 2)[:, None, None])
        Hy = sp.bsr_matrix((blocks, np.arange(K), np.arange(K + 1)), shape=(3 * K, 3 * K))
        hess = hess + poly.C.T @ Hy @ poly.C
    return value, grad, hess.tocsc()


def analytic_centre_sparse(poly: LocalPolytope, w_start: np.ndarray, max_iter: int = 60, tol: float = 1e-8
                           ) -> np.ndarray:
    """Minimiser of the logarithmic barrier in the local coordinates, by damped Newton (sparse solves).

    Raises
    ------
    ModelError
        ``w_start`` is not strictly inside.
    """
    eye = sp.identity(len(w_start), format="csc")

    def newton_step(hess: sp.spmatrix, grad: np.ndarray) -> np.ndarray:
        reg = 1e-12 * max(float(hess.diagonal().mean()), 1e-300)
        return -scipy.sparse.linalg.spsolve(hess + reg * eye, grad)

    try:
        return damped_newton(lambda w: _sparse_barrier(poly, w), w_start, newton_step, max_iter, tol)[0]
    except ValueError:
        raise ModelError("the hull point from the implicit-equality search is not strictly inside the set") from None
