"""A feasible set reduced to its affine hull: ``x = x0 + B w`` with an orthonormal basis ``B``.

Works on a :class:`fneopt.model.ForceModel` (scaled variables ``x = f / force_scale``) and on a
plain :class:`fneopt.solve.ConicProblem`. Steps:

1. :func:`linear_form`: every linear inequality as a row of ``G x <= h`` (the model's ``G`` rows
   and its finite variable bounds, e.g. ``-fn <= 0``), plus the equalities ``A_eq x = b_eq`` and
   the second-order cones ``||x[t_k]|| <= mu x[n_k]``.
2. :func:`find_implicit_equalities`: rows that hold with equality at every feasible point
   (e.g. ``fn >= 0`` of a contact that can only carry zero force). One optimisation over the
   homogenised set finds them all: maximise ``sum_i s_i`` subject to ``A x = lam b``,
   ``G x + s <= lam h``, ``mu x_n,k - ||x_t,k|| >= sigma_k``, ``0 <= s, sigma <= 1``, ``lam >= 1``.
   A relative-interior point, scaled up, makes every row that is not implicit slack by 1; an
   implicit row can never be slack, so at any optimum ``s_i`` is 1 or 0 (threshold 1/2). A cone
   with ``sigma_k = 0`` is either at its apex everywhere (``x_n = x_t = 0``) or the whole set lies
   on one ray of its surface (``x_t = mu u x_n`` for a fixed unit vector ``u``). Rows slack only
   within ~1e-5 need ``lam`` ~ 1e5, past what solvers resolve, so the candidates are confirmed
   on the set itself (:func:`confirm_implicit`).
3. :func:`reduce`: the implicit equalities join ``A_eq``; the affine hull of the restricted
   equalities is parametrised by ``B``, an orthonormal basis of their null space, and ``x0``, the
   relative-interior point projected onto the hull. Inequalities become dense rows in ``w``.
   Up to :data:`SPARSE_HULL_ABOVE` variables ``B`` comes from a dense QR with column pivoting of
   ``A^T`` (an n x n ``Q``); above, from :func:`sparse_affine_hull`, which never forms an n x n or
   m x n dense array: a sparse factorisation of ``A A^T`` gives the projector onto ``null(A)``,
   applied to a random n x (k + p) block and orthonormalised thinly (memory O(n k), a 2D
   N = 5000 packing's n ~ 11000, k ~ 1700 in ~150 MB).

Because ``B`` is orthonormal, Euclidean lengths (Chebyshev radii) and volumes (the flat measure)
in ``w`` equal those in ``x`` within the hull, whichever way it was computed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.linalg

from fneopt.errors import InfeasibleError, ModelError, SolverError, VerificationError
from fneopt.model import ForceModel
from fneopt.solve import ConicProblem, Solution, SolverOptions, Status, VerifyTolerance, get_backend, minimize
from fneopt.solve.linear_form import LinearForm, Target, friction_scaled, linear_form
from fneopt.solve.rescale import proven_empty

# LinearForm, linear_form, friction_scaled and Target live in fneopt.solve.linear_form; imported here
# for the callers of fneopt.polytope

#: largest number of variables for the dense QR basis of the affine hull (Q is n x n float64)
DENSE_HULL_LIMIT = 8000
#: ``hull="auto"`` uses the sparse null-space basis above this many variables (the dense one up to it)
SPARSE_HULL_ABOVE = DENSE_HULL_LIMIT
#: sparse hull: ``delta`` of the factorised ``A A^T + delta I`` (rows scaled to unit norm); rows
#: within ~sqrt(delta) (relative) of the others' span count as dependent
HULL_REGULARISATION = 1e-13
#: sparse hull: extra random columns beyond the expected null-space dimension (the rank gap shows)
HULL_OVERSAMPLE = 16
#: sparse hull: singular values of the projected random block below this times sqrt(n) (the scale
#: of the block's own) are row-space residue; those of the null-space part are >= ~p / (2 sqrt(k))
HULL_GAP_RTOL = 1e-8
#: sparse hull: largest ``|A_i B| / ||A_i||`` accepted (else the projection is applied again)
HULL_RESIDUAL = 1e-11
#: sparse hull: columns per block when the projector is applied (bounds the m x block work array)
HULL_BLOCK = 256
#: implicit-equality test: a row is implicit when its slack variable is below this at the optimum
IMPLICIT_THRESHOLD = 0.5
#: implicit-equality check: a candidate row or cone whose slack reaches this (times the point's
#: largest |x|, at least 1) on the feasible set itself is not implicit
CONFIRM_SLACK = 1e-7
#: backend of the implicit-equality search (and its confirmation) for ``solver="auto"``
SEARCH_SOLVER = "clarabel"
#: relative tolerance (times the largest |R_ii|, times max(shape)) of the rank decision in the QR
RANK_RTOL = 1.0


@dataclass(frozen=True)
class ImplicitEqualities:
    """Inequalities that hold with equality on the whole feasible set.

    Attributes
    ----------
    rows
        Indices into :attr:`LinearForm.G` of implicit linear rows.
    apex_cones
        Cone indices whose apex (``x_n = 0``, ``x_t = 0``) holds everywhere.
    ray_cones, ray_directions
        Cones on one ray of whose surface the set lies (``x_t = mu u x_n``, ``u`` a unit 2-vector,
        one row of ``ray_directions`` per cone).
    labels
        Readable description of each implicit equality.
    relative_interior
        A point of the relative interior (scaled variables), from the same optimisation.
    """

    rows: np.ndarray
    apex_cones: np.ndarray
    ray_cones: np.ndarray
    ray_directions: np.ndarray
    labels: tuple[str, ...]
    relative_interior: np.ndarray

    @property
    def count(self) -> int:
        return int(len(self.rows) + len(self.apex_cones) + len(self.ray_cones))


def find_implicit_equalities(form: LinearForm, solver: str = "auto", options: SolverOptions | None = None
                             ) -> ImplicitEqualities:
    """Find every implicit equality with one LP (SOCP with cones), then confirm it; see the module docstring.

    Returns
    -------
    ImplicitEqualities
        The rows that hold with equality everywhere and a relative-interior point.

    Raises
    ------
    InfeasibleError
        The set is empty.
    SolverError, VerificationError
        The optimisation failed.
    """
    original = form
    form, D = friction_scaled(original, original.friction)
    n, m, K = form.n_vars, form.G.shape[0], form.n_cones
    problem = homogenised_problem(form)
    cost = np.zeros(problem.lb.size)
    cost[n:n + m + K] = -1.0
    try:
        # ``auto`` searches with Clarabel (HiGHS takes what it leaves inaccurate): the slacks only need telling
        # from 0 and 1, and candidates are confirmed below. HiGHS's cold simplex stalled on the homogenised LP of
        # soft ensembles (1249-contact frame at --max-imbalance 10%: 9432 columns, 6937 rows, dual simplex past
        # 300 s, primal 8.4 s CPU, Clarabel 0.3 s)
        sol, _ = solve_with_fallback(problem, cost, SEARCH_SOLVER if solver.lower() == "auto" else solver, options)
    except InfeasibleError as exc:
        if not exc.rows:  # Clarabel proves emptiness without naming rows: a HiGHS Farkas ray names them
            _raise_if_empty(original)
        raise InfeasibleError(original.imposed, exc.rows) from None
    except (SolverError, VerificationError):
        # an empty set can stall the homogenised search (kSolveError, iteration limits) instead of
        # being proven empty: a plain feasibility solve of the set itself decides
        _raise_if_empty(original)
        raise
    if sol.status is not Status.OPTIMAL:
        raise ModelError("the implicit-equality search came back unbounded; the constraints are inconsistent")
    z = sol.x
    x = z[:n] / float(z[-1])
    rows = np.flatnonzero(z[n:n + m] < IMPLICIT_THRESHOLD)
    tight = np.flatnonzero(z[n + m:n + m + K] < IMPLICIT_THRESHOLD)
    rows, tight, x = confirm_implicit(problem, form, rows, tight, x, solver, options)
    apex, ray, dirs = [], [], []
    typical = max(1.0, float(np.max(np.abs(x), initial=0.0)))
    for k in tight:  # y_n within the confirmation's resolution of 0 (Clarabel leaves ~1e-8): the apex
        xt = x[form.cone_tangent[k]]
        if x[form.cone_normal[k]] <= CONFIRM_SLACK * typical:
            apex.append(k)
        else:
            ray.append(k)
            dirs.append(xt / max(np.linalg.norm(xt), 1e-300))  # D scales both tangents alike: same u
    form = original
    x = _on_implicit_faces(form, x * D, rows, np.asarray(apex, dtype=np.int64))
    labels = [form.labels[r] + " (implicit equality)" for r in rows]
    labels += [f"cone {k} at its apex" for k in apex] + [f"cone {k} on one surface ray" for k in ray]
    return ImplicitEqualities(rows.astype(np.int64), np.asarray(apex, dtype=np.int64), np.asarray(ray, dtype=np.int64),
                              np.asarray(dirs, dtype=float).reshape(-1, 2), tuple(labels), x)


def _raise_if_empty(form: LinearForm) -> None:
    """Raise :class:`InfeasibleError` in the form's own words when a feasibility solve proves it empty."""
    rows = proven_empty(ConicProblem(
        A_eq=form.A_eq, b_eq=form.b_eq, G=form.G, h=form.h, lb=np.full(form.n_vars, -np.inf),
        ub=np.full(form.n_vars, np.inf), soc_normal=form.cone_normal, soc_tangent=form.cone_tangent, mu=form.mu,
        eq_labels=form.eq_labels, ineq_labels=form.labels))
    if rows is not None:
        raise InfeasibleError(form.imposed, rows)


def _on_implicit_faces(form: LinearForm, x: np.ndarray, rows: np.ndarray, apex: np.ndarray) -> np.ndarray:
    """``x`` with every implicit bound row and apex cone made exact (a zero force exactly 0).

    Solvers leave such variables at ~1e-8 rather than 0, and users of the point (the sweep's
    interior point) tell zero-force contacts by their value.
    """
    x = np.array(x, dtype=float)
    bound = rows[form.bound_variable[rows] >= 0]
    if len(bound):
        var = form.bound_variable[bound]
        x[var] = form.h[bound] / np.asarray(form.G[bound, var]).ravel()
    if len(apex):
        x[form.cone_normal[apex]] = 0.0
        x[form.cone_tangent[apex].ravel()] = 0.0
    return x


def homogenised_problem(form: LinearForm) -> ConicProblem:
    """The implicit-equality search's feasible set: variables ``(x, s, sigma, q, lam)``.

    ``A x = lam b``, ``G x + s <= lam h``, ``q_k = x_n,k - sigma_k / mu`` with ``||x_t,k|| <= mu q_k``,
    ``0 <= s, sigma <= 1``, ``lam >= 1`` (the module docstring).
    """
    n, m, K = form.n_vars, form.G.shape[0], form.n_cones
    A_rows = [sp.hstack([form.A_eq, sp.csr_matrix((form.A_eq.shape[0], m + 2 * K)), -form.b_eq[:, None]])]
    if K:
        pick_n = sp.csr_matrix((np.ones(K), (np.arange(K), form.cone_normal)), shape=(K, n))
        A_rows.append(sp.hstack([-pick_n, sp.csr_matrix((K, m)), sp.identity(K) / form.mu, sp.identity(K),
                                 sp.csr_matrix((K, 1))]))
    A = sp.vstack(A_rows, format="csr")
    G = sp.hstack([form.G, sp.identity(m), sp.csr_matrix((m, 2 * K)), -form.h[:, None]], format="csr")
    lb = np.concatenate([np.full(n, -np.inf), np.zeros(m + K), np.full(K, -np.inf), [1.0]])
    ub = np.concatenate([np.full(n, np.inf), np.ones(m + K), np.full(K, np.inf), [np.inf]])
    return ConicProblem(
        A_eq=A, b_eq=np.zeros(A.shape[0]), G=G, h=np.zeros(m), lb=lb, ub=ub,
        soc_normal=np.arange(K) + n + m + K, soc_tangent=form.cone_tangent.copy(), mu=form.mu,
        eq_labels=_homogenised_labels(form, A.shape[0]), ineq_labels=tuple(form.labels),
    )


def confirm_implicit(problem: ConicProblem, form: LinearForm, rows: np.ndarray, tight: np.ndarray, x: np.ndarray,
                     solver: str, options: SolverOptions | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The candidates of the homogenised search that are implicit, and a more central point.

    A row whose slack ranges only up to ~1e-5 <f> (a Coulomb row of a contact at mu ~ 1e-3) needs
    ``lam`` ~ 1e5 in the homogenised problem, beyond what the solvers resolve: they leave its slack
    variable at 0, and taking such a row (often both Coulomb rows of one contact) for an equality
    can leave the hull with no feasible point (the Chebyshev centre of a 2D N = 1000 LAMMPS packing
    at mu = 1e-3 came back infeasible). ``problem`` (:func:`homogenised_problem`) with ``lam = 1``
    and only the candidates' slack variables free (capped at 1) maximises their total slack over
    the feasible set itself: a candidate slack by more than :data:`CONFIRM_SLACK` (times the
    point's scale) is not implicit, and its optimum joins the relative-interior point ``x``
    (the mean of the points found). Repeated until no candidate is freed; an optimum of 0 proves
    the rest implicit (every slack is >= 0). ``auto`` confirms with Clarabel: the slacks only need
    to be told from 0, and there HiGHS's cold simplex took 13 s per check against Clarabel's ~1 s.

    Parameters
    ----------
    problem, form
        The homogenised problem and the form it was made from.
    rows, tight
        Candidate rows of ``form.G`` and candidate cones.
    x
        The search's relative-interior point (scaled variables).
    solver, options
        As for :func:`find_implicit_equalities`.
    """
    n, m, K = form.n_vars, form.G.shape[0], form.n_cones
    lam = problem.lb.size - 1
    points = [np.asarray(x, dtype=float)]
    for _ in range(len(rows) + len(tight)):
        if not (len(rows) or len(tight)):
            break
        lb, ub = problem.lb.copy(), problem.ub.copy()
        lb[lam] = ub[lam] = 1.0
        ub[n:n + m + K] = 0.0
        ub[n + rows] = 1.0
        ub[n + m + tight] = 1.0
        cost = np.zeros(lam + 1)
        cost[n + rows] = -1.0
        cost[n + m + tight] = -1.0
        sol, _ = solve_with_fallback(dataclasses.replace(problem, lb=lb, ub=ub), cost,
                                     SEARCH_SOLVER if solver.lower() == "auto" else solver, options)
        if sol.status is not Status.OPTIMAL:
            break
        limit = CONFIRM_SLACK * max(1.0, float(np.max(np.abs(sol.x[:n]), initial=0.0)))
        slack_rows = sol.x[n + rows] > limit
        slack_cones = sol.x[n + m + tight] > limit
        if not (slack_rows.any() or slack_cones.any()):
            break
        points.append(sol.x[:n])
        rows, tight = rows[~slack_rows], tight[~slack_cones]
    return rows, tight, np.mean(points, axis=0)


def _homogenised_labels(form: LinearForm, n_rows: int) -> tuple[str, ...]:
    """Row labels of the implicit-equality LP: the form's equalities, then one per cone's slack row."""
    labels = form.eq_labels if len(form.eq_labels) == form.A_eq.shape[0] else tuple(
        f"equality {k}" for k in range(form.A_eq.shape[0]))
    return labels + tuple(f"cone {k} margin" for k in range(n_rows - len(labels)))


def zero_force_contacts(model: ForceModel, form: LinearForm, implicit: ImplicitEqualities) -> tuple[int, ...]:
    """Input ids of the contacts whose ``fn >= 0`` row (or cone apex) is an implicit equality of ``model``."""
    m = model.n_contacts
    var = form.bound_variable[implicit.rows]
    cols = {int(v) for v in var if 0 <= v < m}
    cols |= {int(form.cone_normal[k]) for k in implicit.apex_cones}
    return tuple(sorted(int(model.network.contact_id[c]) for c in cols))


def pick_backend(solver: str, problem: ConicProblem):
    """``auto``: HiGHS (exact simplex vertices) without cones, Clarabel with them; otherwise by name."""
    if solver.lower() == "auto":
        return get_backend("clarabel" if problem.has_cones else "highs")
    return get_backend(solver, problem)  # type: ignore[arg-type]


#: tolerance of the fallback Clarabel re-solve after an inaccurate first solve (as fneopt.bounds)
FALLBACK_TOLERANCE = 1e-7


def fallback_backend(problem: ConicProblem, failed: str) -> tuple[str, SolverOptions | None]:
    """Backend and options to re-solve with after ``failed`` stopped short of its tolerance.

    LPs go to HiGHS (a simplex vertex, exact to rounding); cones, or an LP that HiGHS itself could
    not finish, to a fresh Clarabel at :data:`FALLBACK_TOLERANCE`.
    """
    if problem.has_cones or failed == "highs":
        return "clarabel", SolverOptions(tolerance=FALLBACK_TOLERANCE)
    return "highs", None


def solve_with_fallback(problem: ConicProblem, cost: np.ndarray, solver: str = "auto",
                        options: SolverOptions | None = None) -> tuple[Solution, str]:
    """Verified minimum of ``cost @ x`` over ``problem`` and the name of the backend that found it.

    The backend is :func:`pick_backend`'s. A stop short of its tolerance (status INACCURATE, e.g.
    Clarabel's AlmostSolved on a thin polytope, or its iteration cap on an empty one), or an
    'optimal' point that fails verification
    (HiGHS on the homogenised implicit-equality LP of a polytope ~1e-6 from empty: the scale
    ``lam`` ~ 1e6 turns its relative feasibility tolerance into absolute residuals ~1e-6), is
    re-solved once by :func:`fallback_backend`; any other failure is raised.

    Raises
    ------
    InfeasibleError
        The set is empty.
    SolverError, VerificationError
        Both solves failed (or the first failed otherwise than INACCURATE or verification: a
        numerical error is raised as it is; :func:`find_implicit_equalities` then asks a
        feasibility LP whether the set is empty, HiGHS's kSolveError on an empty walled frame).
    """
    backend = pick_backend(solver, problem)
    session = backend.open(problem, options)  # type: ignore[arg-type]
    tol = VerifyTolerance(backend.default_verify, backend.default_verify)
    try:
        return minimize(session, cost, tol), backend.name
    except (SolverError, VerificationError) as exc:
        if isinstance(exc, SolverError) and exc.status not in (Status.INACCURATE.value, Status.ITERATION_LIMIT.value):
            raise  # an empty set behind it is told by the caller (find_implicit_equalities: a feasibility LP)
        name, fb_options = fallback_backend(problem, backend.name)
        fb = get_backend(name, problem)  # type: ignore[arg-type]
        fb_tol = VerifyTolerance(fb.default_verify, fb.default_verify)
        return minimize(fb.open(problem, fb_options), cost, fb_tol), fb.name  # type: ignore[arg-type]


@dataclass(frozen=True, eq=False)
class ReducedPolytope:
    """The feasible set in hull coordinates: ``x = x0 + basis @ w``.

    Constraints in ``w`` (dimension ``dim``): ``G w <= h`` (dense) and, per active cone k,
    ``||xt0[k] + Bt[k] w|| <= mu (xn0[k] + Bn[k] w)``.

    Attributes
    ----------
    form, implicit
        The full-space form and its implicit equalities.
    A_hull, b_hull
        The full-space equalities including the implicit ones (sparse).
    x0, basis
        Point of the hull (relative interior) and orthonormal basis, shapes (n,), (n, dim).
    G, h, rows
        Reduced inequalities and, per row, its index in ``form.G``. Rows that are implicit
        equalities, or constant on the hull (zero projected normal), are left out.
    row_norm
        ``||B^T g_i||``: the length of the projection of each full-space row onto the hull.
    cones
        Indices of the cones still active (not at the apex or on a ray).
    Bn, xn0, Bt, xt0, mu
        Cone data: ``x_n = xn0 + Bn w`` (K,), (K, dim); ``x_t = xt0 + Bt w`` (K, 2), (K, 2, dim).
    hull_method
        ``"dense"`` (QR of ``A^T``) or ``"sparse"`` (:func:`sparse_affine_hull`).
    orthonormal
        Whether ``basis`` has orthonormal columns (as :func:`reduce` returns it; a sampler may walk
        the same set in other coordinates ``w' = M^-1 w``, with ``basis M``).
    """

    form: LinearForm
    implicit: ImplicitEqualities
    A_hull: sp.csr_matrix
    b_hull: np.ndarray
    x0: np.ndarray
    basis: np.ndarray
    G: np.ndarray
    h: np.ndarray
    rows: np.ndarray
    row_norm: np.ndarray
    cones: np.ndarray
    Bn: np.ndarray
    xn0: np.ndarray
    Bt: np.ndarray
    xt0: np.ndarray
    mu: float
    hull_method: str = "dense"
    orthonormal: bool = True

    @property
    def dim(self) -> int:
        return int(self.basis.shape[1])

    @property
    def n_vars(self) -> int:
        return int(self.basis.shape[0])

    def to_full(self, w: np.ndarray) -> np.ndarray:
        """Full-space scaled variables of reduced points ``w`` (shape (..., dim) -> (..., n))."""
        return self.x0 + np.asarray(w) @ self.basis.T

    def full_columns(self, w: np.ndarray, index: np.ndarray | slice) -> np.ndarray:
        """Full-space variables ``index`` of reduced points ``w`` (..., dim) -> (..., len(index))."""
        return self.x0[index] + np.asarray(w) @ self.basis[index].T

    def to_reduced(self, x: np.ndarray) -> np.ndarray:
        """Hull coordinates of full-space points: the orthogonal projection (least squares for a basis
        that is not orthonormal)."""
        d = np.asarray(x) - self.x0
        if self.orthonormal:
            return d @ self.basis
        flat = d.reshape(-1, self.n_vars)
        w = np.linalg.lstsq(self.basis, flat.T, rcond=None)[0].T
        return w.reshape(*d.shape[:-1], self.dim)

    def linear_slack(self, w: np.ndarray) -> np.ndarray:
        """``h - G w`` for points ``w`` (..., dim)."""
        return self.h - np.asarray(w) @ self.G.T

    def cone_slack(self, w: np.ndarray) -> np.ndarray:
        """``mu x_n - ||x_t||`` of every active cone at points ``w`` (..., dim) -> (..., K)."""
        w = np.asarray(w)
        xn = self.xn0 + w @ self.Bn.T
        xt = self.xt0 + np.einsum("...d,kad->...ka", w, self.Bt)
        return self.mu * xn - np.linalg.norm(xt, axis=-1)


def reduce(target: Target | LinearForm, solver: str = "auto", options: SolverOptions | None = None,
           implicit: ImplicitEqualities | None = None, hull: str = "auto") -> ReducedPolytope:
    """Reduce a force model or conic problem to its affine hull (module docstring).

    Parameters
    ----------
    target
        A force model, a conic problem or its :class:`LinearForm`.
    solver, options
        Backend and options of the implicit-equality search.
    implicit
        Precomputed :func:`find_implicit_equalities` of the form.
    hull
        ``"auto"`` (dense up to :data:`SPARSE_HULL_ABOVE` variables, sparse above), ``"dense"``
        or ``"sparse"``; see :func:`affine_hull`.

    Returns
    -------
    ReducedPolytope
        ``x = x0 + B w`` with the inequalities and cones in hull coordinates ``w``.

    Raises
    ------
    ModelError
        ``hull="dense"`` with more than :data:`DENSE_HULL_LIMIT` variables, an unknown ``hull``,
        or a sparse basis that does not reach :data:`HULL_RESIDUAL`.
    InfeasibleError
        The set is empty.
    """
    form = target if isinstance(target, LinearForm) else linear_form(target)
    method = _hull_method(hull, form.n_vars)
    imp = implicit or find_implicit_equalities(form, solver, options)
    eqs = hull_equalities(form, imp)
    x0, basis = affine_hull(eqs.A_hull, eqs.b_hull, imp.relative_interior, method=method)
    G_full, h_full, row_ids, keep = eqs.G, eqs.h, eqs.row_ids, eqs.keep.copy()
    G_red = np.asarray(G_full @ basis)
    h_red = h_full - G_full @ x0
    norms = np.linalg.norm(G_red, axis=1)
    full_norms = np.sqrt(np.asarray(G_full.multiply(G_full).sum(axis=1)).ravel())
    constant = norms <= 1e-12 * np.maximum(full_norms, 1e-300)
    keep &= ~constant
    cones = eqs.cones
    cn = form.cone_normal[cones]
    ct = form.cone_tangent[cones]
    return ReducedPolytope(
        form=form, implicit=imp, A_hull=eqs.A_hull, b_hull=eqs.b_hull, x0=x0, basis=basis,
        G=np.ascontiguousarray(G_red[keep]), h=h_red[keep], rows=row_ids[keep], row_norm=norms[keep],
        cones=cones, Bn=basis[cn], xn0=x0[cn], Bt=basis[ct], xt0=x0[ct], mu=form.mu, hull_method=method,
    )


@dataclass(frozen=True, eq=False)
class HullEqualities:
    """The equalities of the affine hull and the inequality rows that may still constrain on it.

    Attributes
    ----------
    A_hull, b_hull
        The form's equalities and every implicit one (rows of ``G``, apex and surface-ray cones).
    G, h, row_ids
        Full-space inequality rows: the form's, then ``-x_n <= 0`` of each surface-ray cone; ``row_ids``
        gives each row's index in ``form.G`` (``-1 - r`` for the r-th ray-cone row).
    keep
        Rows that are not implicit equalities (constant rows on the hull are found after the basis).
    cones
        Cones still active (not at the apex, not on one surface ray).
    """

    A_hull: sp.csr_matrix
    b_hull: np.ndarray
    G: sp.csr_matrix
    h: np.ndarray
    row_ids: np.ndarray
    keep: np.ndarray
    cones: np.ndarray


def hull_equalities(form: LinearForm, imp: ImplicitEqualities) -> HullEqualities:
    """The hull's equalities and the remaining inequality rows of ``form`` given its implicit equalities."""
    n = form.n_vars
    extra_rows = [form.G[imp.rows]]
    extra_rhs = [form.h[imp.rows]]
    for k in imp.apex_cones:
        idx = np.concatenate([[form.cone_normal[k]], form.cone_tangent[k]])
        extra_rows.append(sp.csr_matrix((np.ones(3), (np.arange(3), idx)), shape=(3, n)))
        extra_rhs.append(np.zeros(3))
    for k, u in zip(imp.ray_cones, imp.ray_directions):
        # x_t,a - mu u_a x_n = 0 for a = 1, 2
        r = np.array([0, 0, 1, 1])
        c = np.array([form.cone_tangent[k][0], form.cone_normal[k], form.cone_tangent[k][1], form.cone_normal[k]])
        v = np.array([1.0, -form.mu * u[0], 1.0, -form.mu * u[1]])
        extra_rows.append(sp.csr_matrix((v, (r, c)), shape=(2, n)))
        extra_rhs.append(np.zeros(2))
    A_hull = sp.vstack([form.A_eq] + extra_rows, format="csr")
    b_hull = np.concatenate([form.b_eq] + extra_rhs)
    # a surface-ray cone leaves x_n >= 0 behind as a linear row
    keep = np.ones(form.G.shape[0], dtype=bool)
    keep[imp.rows] = False
    G_full, h_full = form.G, form.h
    row_ids = np.arange(form.G.shape[0])
    n_ray = len(imp.ray_cones)
    if n_ray:
        G_full = sp.vstack([G_full, sp.csr_matrix((-np.ones(n_ray), (np.arange(n_ray), form.cone_normal[imp.ray_cones])),
                                                  shape=(n_ray, n))], format="csr")
        h_full = np.concatenate([h_full, np.zeros(n_ray)])
        keep = np.concatenate([keep, np.ones(n_ray, dtype=bool)])
        row_ids = np.concatenate([row_ids, -1 - np.arange(n_ray)])
    cones = np.setdiff1d(np.arange(form.n_cones), np.concatenate([imp.apex_cones, imp.ray_cones]))
    return HullEqualities(A_hull, b_hull, sp.csr_matrix(G_full), np.asarray(h_full, dtype=float), row_ids, keep,
                          cones.astype(np.int64))


def _hull_method(hull: str, n: int) -> str:
    """``"dense"`` or ``"sparse"`` for ``hull`` (auto, dense, sparse) at ``n`` variables."""
    if hull == "auto":
        return "sparse" if n > SPARSE_HULL_ABOVE else "dense"
    if hull == "dense":
        if n > DENSE_HULL_LIMIT:
            raise ModelError(f"{n} variables exceed the dense affine-hull limit {DENSE_HULL_LIMIT}; "
                             "use hull='sparse' (or 'auto')")
        return hull
    if hull == "sparse":
        return hull
    raise ModelError(f"hull must be auto, dense or sparse, got {hull!r}")


def affine_hull(A: sp.spmatrix, b: np.ndarray, point: np.ndarray, method: str = "auto"
                ) -> tuple[np.ndarray, np.ndarray]:
    """``(x0, B)``: ``point`` projected onto ``{A x = b}`` and an orthonormal basis of ``null(A)``.

    ``method="dense"``: QR with column pivoting of ``A^T`` (an n x n ``Q``); rows found dependent
    (rank tolerance ``max(shape) eps |R_00|``) are dropped, ``x0 = point - A^+ (A point - b)``.
    ``"sparse"``: :func:`sparse_affine_hull`. ``"auto"``: sparse above :data:`SPARSE_HULL_ABOVE`
    variables. Both give the same null space (the projectors ``B B^T`` agree to rounding); the
    bases themselves differ by an orthogonal k x k rotation.
    """
    method = _hull_method(method, A.shape[1])
    if method == "sparse":
        return sparse_affine_hull(A, b, point)
    n = A.shape[1]
    point = np.asarray(point, dtype=float)
    if A.shape[0] == 0:
        return point.copy(), np.eye(n)
    At = A.T.toarray() if sp.issparse(A) else np.asarray(A, dtype=float).T
    Q, R, piv = scipy.linalg.qr(At, mode="full", pivoting=True, check_finite=False)
    diag = np.abs(np.diag(R))
    if diag.size == 0 or diag[0] == 0:
        return point.copy(), np.eye(n)
    tol = RANK_RTOL * max(At.shape) * np.finfo(float).eps * diag[0]
    rank = int(np.sum(diag > tol))
    Q1 = Q[:, :rank]
    residual = (A @ point - b)[piv[:rank]]
    y = scipy.linalg.solve_triangular(R[:rank, :rank], residual, trans="T", check_finite=False)
    x0 = point - Q1 @ y
    return x0, np.ascontiguousarray(Q[:, rank:])


class RowSpace:
    """Rows of ``A x = b`` scaled to unit norm, with a sparse factorisation of ``A_s A_s^T + delta I``.

    The factor gives the projection onto ``{A x = b}`` and, from its pivots ~ ``delta``, the number of
    dependent rows, hence the null-space dimension, without any dense array (:func:`sparse_affine_hull`).
    """

    def __init__(self, A: sp.spmatrix, b: np.ndarray):
        A = sp.csr_matrix(A, dtype=float)
        self.n = int(A.shape[1])
        norms = np.sqrt(np.asarray(A.multiply(A).sum(axis=1)).ravel())
        live = norms > 0
        self.As = (sp.diags(1.0 / norms[live]) @ A[live]).tocsr()
        self.bs = np.asarray(b, dtype=float)[live] / norms[live]
        self.AsT = self.As.T.tocsr()
        self.m = int(self.As.shape[0])
        self.lu = None
        self.n_dependent = 0
        if self.m:
            K = (self.As @ self.AsT).tocsc() + HULL_REGULARISATION * sp.identity(self.m, format="csc")
            self.lu = scipy.sparse.linalg.splu(K, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                               options={"SymmetricMode": True})
            self.n_dependent = int(np.sum(np.abs(self.lu.U.diagonal()) < 1e4 * HULL_REGULARISATION))

    @property
    def null_dimension(self) -> int:
        """Dimension of ``null(A)``: ``n - rank(A) = n - m + (dependent rows)``, for any shape of ``A``.

        ``n_dependent`` counts the pivots of ``A_s A_s^T + delta I`` near ``delta``, which is
        ``m - rank(A)`` whether ``A`` has more rows than columns or fewer.
        """
        return min(max(self.n - self.m + self.n_dependent, 0), self.n)

    def project_null(self, X: np.ndarray) -> np.ndarray:
        """``X`` (n x r) projected onto ``null(A)`` in place, ``X - A_s^T K^-1 A_s X`` (blocks of columns)."""
        if self.m:
            for j in range(0, X.shape[1], HULL_BLOCK):
                block = X[:, j:j + HULL_BLOCK]
                block -= self.AsT @ self.lu.solve(np.asarray(self.As @ block))
        return X

    def project_point(self, point: np.ndarray, sweeps: int = 3) -> np.ndarray:
        """``point`` moved onto ``{A x = b}`` (orthogonally, to rounding after a few sweeps)."""
        point = np.array(point, dtype=float)
        if self.m:
            for _ in range(sweeps):
                point -= self.AsT @ self.lu.solve(self.As @ point - self.bs)
        return point


def sparse_affine_hull(A: sp.spmatrix, b: np.ndarray, point: np.ndarray, seed: int = 0
                       ) -> tuple[np.ndarray, np.ndarray]:
    """``(x0, B)`` as :func:`affine_hull`, without any n x n or m x n dense array.

    Parameters
    ----------
    A, b
        Equalities ``A x = b`` (sparse, m x n; dependent and zero rows allowed).
    point
        Point to project onto ``{A x = b}``.
    seed
        Seed of the random block (fixed: the basis is reproducible).

    Returns
    -------
    x0, B
        ``point`` projected onto the hull (shape (n,)) and an orthonormal basis of ``null(A)``
        (n x k, C-contiguous).

    Raises
    ------
    ModelError
        The basis does not reach :data:`HULL_RESIDUAL` (rows dependent to about
        ``sqrt(HULL_REGULARISATION)``: use the dense method).

    Notes
    -----
    Rows are scaled to unit norm (``A_s``) and ``K = A_s A_s^T + delta I`` is factorised once by
    SuperLU in symmetric mode (minimum-degree ordering, diagonal pivots: ``K`` is positive
    definite). ``P X = X - A_s^T K^{-1} A_s X`` is then the orthogonal projector onto
    ``null(A)`` up to a factor ``delta / (delta + s^2)`` on each row-space direction of singular
    value ``s``; an exactly dependent row only adds an ``A_s^T``-invisible direction to ``K``,
    so dependent rows need no detection. Pivots ~ ``delta`` count them, which gives the expected
    dimension ``k = n - m + n_dependent``. ``Y = P P Omega`` with a Gaussian n x (k + p) block
    ``Omega`` spans ``null(A)``; a thin QR of ``Y`` and the SVD of its ``R`` find the rank gap
    (singular values below :data:`HULL_GAP_RTOL` ``sqrt(n)`` are row-space residue) and the
    k leading directions (a projection and thin QR follow while ``|A_s B|`` exceeds
    :data:`HULL_RESIDUAL`). A block without a gap (more dependent rows than counted) is drawn
    again with 4x the oversampling.
    Memory: the factor of ``K`` (sparse) and a few n x (k + p) arrays; time: O(n k^2) dense
    work plus ``k + p`` sparse solves.
    """
    A = sp.csr_matrix(A, dtype=float)
    n = A.shape[1]
    rows = RowSpace(A, b)
    if rows.m == 0:
        return np.array(point, dtype=float), np.eye(n)
    As = rows.As
    project = rows.project_null

    point = rows.project_point(point)
    k_expected = rows.null_dimension
    rng = np.random.default_rng(seed)
    oversample = HULL_OVERSAMPLE
    while True:
        r = min(k_expected + oversample, n)
        Y = project(project(rng.standard_normal((n, r))))
        Q, R = scipy.linalg.qr(Y, mode="economic", overwrite_a=True, check_finite=False)
        del Y
        U, s, _ = scipy.linalg.svd(R, check_finite=False)
        k = int(np.sum(s > HULL_GAP_RTOL * np.sqrt(n)))
        if k < r or r == n:
            break
        oversample *= 4
    if k == 0:
        return point, np.zeros((n, 0))
    B = Q @ U[:, :k]
    del Q
    for _ in range(3):
        residual = float(np.max(np.abs(As @ B), initial=0.0))
        if residual <= HULL_RESIDUAL:
            return point, np.ascontiguousarray(B)
        B = scipy.linalg.qr(project(B), mode="economic", overwrite_a=True, check_finite=False)[0]
    raise ModelError(f"the sparse affine-hull basis leaves |A B| = {residual:.1e} (rows nearly dependent); "
                     "use hull='dense'")
