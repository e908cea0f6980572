"""The primal end of a certified interval: a truly feasible force network near an approximate one.

A solver's point ``x`` for ``max c^T x`` may violate the constraints a little. :func:`repair`
projects it onto ``A x = b`` (one sparse LU of ``A A^T`` reused for every point), then mixes it with
a strictly interior point, ``x' = (1 - theta) x_p + theta x_int``, with the smallest ``theta`` that
restores every inequality (for cones, by convexity of ``||ft|| - mu fn`` along the segment).
``c^T x'`` is attained by a force network, so it bounds the max from below; the weak-duality
bound above is :func:`fneopt.solve.duality.upper_bound`. :class:`Certifier` holds both for one
model (box, interior point, factorisation), built once per sweep.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from fneopt.errors import ModelError
from fneopt.model import ForceModel, Residuals
from fneopt.solve.duality import EPS, _as_rows, section_radius, upper_bound, variable_box
from fneopt.solve.rescale import unit_rows
from fneopt.solve.scaled import friction_metric

#: relative regularisation of the normal equations A A^T (the projection is refined to rounding)
REGULARISATION = 1e-13
#: interior slack (scaled force units) below which a row counts as an implicit equality
IMPLICIT_SLACK = 1e-9
#: the face repair holds a row when its slack is below this fraction of the interior point's
FACE_FRACTION = 0.1


@dataclass(frozen=True, eq=False)
class InteriorPoint:
    """A strictly interior point (relative to the implicit equalities) for :func:`repair`.

    Attributes
    ----------
    x
        Scaled variables; satisfies ``A x = b`` to rounding, every inequality that is not an
        implicit equality with slack at least ``min_slack``.
    zero_columns
        Variables that are 0 in every feasible network (normal and tangential forces of contacts
        that can only carry zero force).
    implicit_rows
        Rows of ``G`` that hold with equality everywhere (kept as equalities by the projection).
    min_slack
        The smallest slack of a non-implicit inequality at ``x`` (scaled).
    source
        How it was found.
    """

    x: np.ndarray
    zero_columns: np.ndarray
    implicit_rows: np.ndarray
    min_slack: float
    source: str


class Projector:
    """Projection onto ``{A x = b, x[zero] = 0, G[rows] x = h[rows], x[at_zero] = 0}``, factorised once.

    Orthogonal in the metric ``||(x' - x) / D||`` with ``D`` the variables' natural scale
    (:func:`fneopt.solve.scaled.friction_metric`: ``min(mu, 1)`` on the tangential forces): a
    correction of the balance rows falls on the normal forces, not on tangential forces whose
    Coulomb slab is ~``mu fn`` wide (at mu = 1e-6 the Euclidean projection of a Clarabel point moved
    them past it, and the mix with the interior point then cost 0.05 <f> of a normal-force maximum).
    The normal matrix ``E' E'^T`` (E': the equality rows restricted to the non-zero columns, times
    ``D``, rows of unit norm: the same set) is factorised by a sparse LU with a tiny
    regularisation; a few refinement steps bring the residual to rounding, also for rank-deficient
    ``E`` (consistent right-hand sides).
    """

    def __init__(self, model: ForceModel, zero_columns: np.ndarray | None = None, rows: np.ndarray | None = None,
                 at_zero: np.ndarray | None = None):
        n = model.n_vars
        keep = np.ones(n, dtype=bool)
        if zero_columns is not None and len(zero_columns):
            keep[np.asarray(zero_columns, dtype=np.int64)] = False
        self.keep = keep
        parts, rhs = [model.A_eq], [model.b_eq]
        if rows is not None and len(rows):
            parts.append(model.G[np.asarray(rows, dtype=np.int64)])
            rhs.append(model.h[np.asarray(rows, dtype=np.int64)])
        if at_zero is not None and len(at_zero):  # x[at_zero] = 0 as rows (the mix may lift them again)
            at_zero = np.asarray(at_zero, dtype=np.int64)
            parts.append(sp.csr_matrix((np.ones(at_zero.size), (np.arange(at_zero.size), at_zero)), shape=(at_zero.size, n)))
            rhs.append(np.zeros(at_zero.size))
        full = sp.vstack(parts, format="csr")
        self.D = friction_metric(model)[keep]
        self.E, self.b = unit_rows(full[:, np.flatnonzero(keep)] @ sp.diags(self.D), np.concatenate(rhs))
        N = (self.E @ self.E.T).tocsc()
        scale = float(np.max(np.abs(N.diagonal()), initial=1.0))
        self._delta = REGULARISATION * scale
        self._lu = spla.splu((N + self._delta * sp.identity(N.shape[0], format="csc")).tocsc(),
                             permc_spec="MMD_AT_PLUS_A")

    def __call__(self, x: np.ndarray, rounds: int = 4) -> np.ndarray:
        """Project one point (n,) or a batch (k, n)."""
        X, single = _as_rows(x)
        out = X.copy()
        out[:, ~self.keep] = 0.0
        sub = out[:, self.keep].T / self.D[:, None]  # (n_keep, k), in x / D
        target = np.linalg.norm(self.b) + 1.0
        for _ in range(rounds):
            res = self.b[:, None] - self.E @ sub
            if np.max(np.abs(res), initial=0.0) <= 4 * EPS * target:
                break
            sub = sub + self.E.T @ self._lu.solve(res)
        out[:, self.keep] = (sub * self.D[:, None]).T
        return out[0] if single else out


def interior_point(model: ForceModel, *, method: str = "auto", solver: str = "auto") -> InteriorPoint:
    """A strictly interior point of the force polytope, within the implicit equalities.

    Parameters
    ----------
    method
        ``chebyshev`` (the Chebyshev centre, :mod:`fneopt.center`: deepest, needs a dense hull
        basis), ``relative-interior`` (the point of the implicit-equality search,
        :mod:`fneopt.polytope`: one optimisation, sparse) or ``auto`` (Chebyshev up to the
        dense limit).
    solver
        Backend for the underlying optimisation.

    Returns
    -------
    InteriorPoint
        A strictly interior point (scaled variables) and the implicit zeros and rows.

    Raises
    ------
    ModelError
        An unknown method, or a cone that lies on one surface ray everywhere (not supported here).
    InfeasibleError
        The polytope is empty.
    """
    from fneopt.polytope import DENSE_HULL_LIMIT, find_implicit_equalities, linear_form

    if method == "auto":
        method = "chebyshev" if model.n_vars <= DENSE_HULL_LIMIT else "relative-interior"
    if method == "chebyshev":
        from fneopt.center import chebyshev_center

        x0 = chebyshev_center(model, solver=solver).x
    elif method == "relative-interior":
        x0 = find_implicit_equalities(linear_form(model), solver).relative_interior
    else:
        raise ModelError(f"interior point method must be auto, chebyshev or relative-interior, got {method!r}")
    return _interior_from(model, np.asarray(x0, dtype=float), method)


def _interior_from(model: ForceModel, x0: np.ndarray, source: str) -> InteriorPoint:
    m, n_t = model.n_contacts, model.n_tangential
    typical = max(1.0, float(np.max(np.abs(x0), initial=0.0)))
    zero_contacts = np.flatnonzero(x0[:m] <= IMPLICIT_SLACK * typical)
    zero_cols = np.concatenate([zero_contacts + k * m for k in range(1 + n_t)]).astype(np.int64)
    slack_g = model.h - model.G @ x0
    in_zero = np.zeros(model.n_vars, dtype=bool)
    in_zero[zero_cols] = True
    touches_free = np.asarray(abs(model.G) @ (~in_zero).astype(float)).ravel() > 0
    # Coulomb rows (the model's G rows) and cones are slack by ~mu fn at most: judged on that scale
    # (at mu = 1e-8 every Coulomb row of the Chebyshev centre was taken for an implicit equality)
    friction = min(1.0, float(model.mu)) if model.frictional else 1.0
    implicit = np.flatnonzero((slack_g <= IMPLICIT_SLACK * typical * friction) & touches_free)
    proj = Projector(model, zero_cols, implicit)
    x = proj(x0)
    slack = _slacks(model, x[None, :])[0]
    free_rows = _free_rows(model, zero_cols, implicit)
    min_slack = float(np.min(slack[free_rows], initial=np.inf))
    if model.has_cones:
        cone_slack = -_cone_phi(model, x[None, :])[0]
        live = ~np.isin(model.soc_normal, zero_cols)
        if np.any(cone_slack[live] <= IMPLICIT_SLACK * typical * friction):
            bad = model.network.contact_id[np.flatnonzero(live & (cone_slack <= IMPLICIT_SLACK * typical * friction))]
            raise ModelError(f"contacts {bad[:5].tolist()} slide along one ray in every network; "
                             "repair does not support such implicit cone equalities")
        min_slack = min(min_slack, float(np.min(cone_slack[live], initial=np.inf)))
    if not min_slack > 0:
        raise ModelError(f"the interior point has slack {min_slack:.3g} after projection; it is not strictly interior")
    return InteriorPoint(x, zero_cols, implicit, min_slack, source)


def _slacks(model: ForceModel, X: np.ndarray) -> np.ndarray:
    """Slacks of every linear inequality (G rows, then finite lower and upper bounds), shape (k, rows)."""
    lo = np.flatnonzero(np.isfinite(model.lb))
    hi = np.flatnonzero(np.isfinite(model.ub))
    parts = [model.h[None, :] - np.asarray(model.G @ X.T).T, X[:, lo] - model.lb[lo], model.ub[hi] - X[:, hi]]
    return np.concatenate(parts, axis=1)


def _free_rows(model: ForceModel, zero_cols: np.ndarray, implicit: np.ndarray) -> np.ndarray:
    """Indices (into :func:`_slacks`) of the rows that must stay strictly slack at the interior point."""
    n_g = model.G.shape[0]
    lo = np.flatnonzero(np.isfinite(model.lb))
    hi = np.flatnonzero(np.isfinite(model.ub))
    zero = np.zeros(model.n_vars, dtype=bool)
    zero[zero_cols] = True
    g_free = np.ones(n_g, dtype=bool)
    g_free[implicit] = False
    if n_g:
        only_zero = np.asarray(abs(model.G) @ (~zero).astype(float)).ravel() == 0
        g_free &= ~only_zero
    mask = np.concatenate([g_free, ~zero[lo], ~zero[hi]])
    return np.flatnonzero(mask)


def _cone_phi(model: ForceModel, X: np.ndarray) -> np.ndarray:
    """``||x_t|| - mu x_n`` per cone, shape (k, cones)."""
    t = X[:, model.soc_tangent]
    return np.hypot(t[..., 0], t[..., 1]) - model.mu * X[:, model.soc_normal]


@dataclass(frozen=True, eq=False)
class Repaired:
    """A feasible point near an approximate one.

    Attributes
    ----------
    x
        Scaled variables, feasible to rounding (``residuals`` says how well).
    theta
        The weight of the interior point in the mix (0: the projection was already feasible).
    shift
        ``max |x - x_input|`` (scaled).
    residuals
        :meth:`ForceModel.verify` of ``x``.
    """

    x: np.ndarray
    theta: float
    shift: float
    residuals: Residuals


def repair(model: ForceModel, x: np.ndarray, interior: InteriorPoint, projector: Projector | None = None
           ) -> Repaired | list[Repaired]:
    """Turn an approximate point (or a batch, shape (k, n)) into truly feasible ones.

    ``x_p`` = projection of ``x`` onto the equalities (implicit zeros and implicit rows included);
    then ``x' = (1 - theta) x_p + theta x_int`` with, per inequality of slack ``s_p < 0`` at
    ``x_p`` and ``s_i > 0`` at the interior point, ``theta >= -s_p / (s_i - s_p)`` (exact for linear
    rows, sufficient for cones by convexity). ``theta`` is the largest of these, raised by a
    relative 1e-9 against rounding.

    Returns
    -------
    Repaired or list of Repaired
        One per input point: a feasible point, the mixing weight and its residuals.

    Raises
    ------
    VerificationError
        The repaired point fails :meth:`ForceModel.verify` at 1e-9 (should not happen).
    """
    from fneopt.errors import VerificationError

    proj = projector or Projector(model, interior.zero_columns, interior.implicit_rows)
    X, single = _as_rows(x)
    Xp = proj(X)
    rows = _free_rows(model, interior.zero_columns, interior.implicit_rows)
    s_p = _slacks(model, Xp)[:, rows]
    s_i = _slacks(model, interior.x[None, :])[0, rows]
    with np.errstate(over="ignore"):  # a wild solver point: theta saturates at 1 (the interior point)
        need = np.where(s_p < 0, -s_p / np.maximum(s_i - s_p, 1e-300), 0.0)
    theta = np.max(need, axis=1, initial=0.0)
    if model.has_cones:
        live = ~np.isin(model.soc_normal, interior.zero_columns)
        phi_p = _cone_phi(model, Xp)[:, live]
        phi_i = _cone_phi(model, interior.x[None, :])[0, live]
        need_c = np.where(phi_p > 0, phi_p / np.maximum(phi_p - phi_i, 1e-300), 0.0)
        theta = np.maximum(theta, np.max(need_c, axis=1, initial=0.0))
    theta = np.where(theta > 0, np.minimum(1.0, theta * (1 + 1e-9) + 1e-15), 0.0)
    Xr = (1 - theta)[:, None] * Xp + theta[:, None] * interior.x[None, :]
    Xr[:, interior.zero_columns] = 0.0
    out = []
    for k in range(Xr.shape[0]):
        res = model.verify(Xr[k])
        if res.max > 1e-9:
            raise VerificationError(f"repaired point {k} has residuals {res.as_dict()} above 1e-9")
        out.append(Repaired(Xr[k], float(theta[k]), float(np.max(np.abs(Xr[k] - X[k]), initial=0.0)), res))
    return out[0] if single else out


class Certifier:
    """Box, interior point and projection of one model, built once and reused for many objectives.

    Parameters
    ----------
    model
        The force model.
    interior
        A precomputed :class:`InteriorPoint` (else :func:`interior_point` with ``method``).
    method, solver
        Passed to :func:`interior_point`.
    """

    def __init__(self, model: ForceModel, *, interior: InteriorPoint | None = None, method: str = "auto",
                 solver: str = "auto"):
        self.model = model
        self.box = variable_box(model)
        self.interior = interior or interior_point(model, method=method, solver=solver)
        self.projector = Projector(model, self.interior.zero_columns, self.interior.implicit_rows)
        self._dual_lu = None

    def upper_bound(self, c, y, z=None, fn_max: np.ndarray | None = None) -> np.ndarray | float:
        """:func:`upper_bound` with this model's box (and tighter proven normal-force maxima ``fn_max``)."""
        return upper_bound(self.model, c, y, z, self.box, fn_max)

    def repair(self, x: np.ndarray) -> Repaired | list[Repaired]:
        """:func:`repair` with this model's interior point and factorisation."""
        return repair(self.model, x, self.interior, self.projector)

    def face_of(self, x: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
        """Rows of ``G`` and normal-force columns that ``x`` nearly meets: slack below ``threshold``
        (scaled) and below :data:`FACE_FRACTION` of the interior point's (thin rows: mu fn)."""
        model = self.model
        x = np.asarray(x, dtype=float)
        inner = model.h - model.G @ self.interior.x
        rows = np.flatnonzero(model.h - model.G @ x <= np.minimum(threshold, FACE_FRACTION * inner))
        inner_fn = self.interior.x[:model.n_contacts]
        cols = np.flatnonzero(x[:model.n_contacts] <= np.minimum(threshold, FACE_FRACTION * inner_fn))
        return rows, cols

    def repair_on_face(self, x: np.ndarray, rows: np.ndarray, at_bound: np.ndarray) -> Repaired:
        """:func:`repair` of one LP point, projected onto a face: ``G[rows] x = h[rows]`` and
        ``x[at_bound] = 0`` held as equalities (from the solver's basis, or :meth:`face_of`).

        A vertex of a thin polytope (tiny mu: the Coulomb rows leave a slack mu fn) is moved off
        its face by the plain projection onto ``A x = b`` by more than the interior point's slack,
        and the mix then pulls it far inside; projected onto its face, it stays a vertex. One
        factorisation per call: for the answers the plain repair leaves too wide.

        Raises
        ------
        FneoptError
            The face is not consistent with ``x`` (the repaired point fails verification), or cones.
        """
        model = self.model
        if model.has_cones:
            raise ModelError("the face repair takes LPs (cone faces are not linear)")
        at_zero = np.setdiff1d(np.asarray(at_bound, dtype=np.int64), self.interior.zero_columns)
        at_zero = at_zero[model.lb[at_zero] == 0]
        rows = np.union1d(self.interior.implicit_rows, np.asarray(rows, dtype=np.int64)).astype(np.int64)
        face = Projector(model, self.interior.zero_columns, rows, at_zero)
        return repair(model, np.asarray(x, dtype=float), self.interior, face)

    def polish_primal(self, x: np.ndarray, iterations: int) -> np.ndarray:
        """Alternating projections between the equalities and the per-contact Coulomb sets.

        A heuristic that lowers the violation of an approximate point before :meth:`repair`
        (which alone guarantees feasibility); ``iterations`` rounds of project-then-clip, the
        projection last. Batches (k, n) allowed.
        """
        X = self.projector(x)
        for _ in range(iterations):
            X = self.projector(_project_sections(self.model, X, dual=False))
        return X

    def polish_dual(self, c, y: np.ndarray, iterations: int) -> np.ndarray:
        """Alternating projections of the reduced cost ``A^T y - c`` onto the dual Coulomb cones.

        Each round clips every contact's reduced cost into the dual cone (``r_n >= rho ||r_t||``
        with the outer radius ``rho`` of the section) and refits ``y`` by least squares,
        ``y = (A A^T)^-1 A (c + r)``. Returns the iterate with the smallest :meth:`upper_bound`
        (rows: one objective each).
        """
        C, single = _as_rows(c)
        Y, _ = _as_rows(y)
        if self._dual_lu is None:
            A = self.model.A_eq
            N = (A @ A.T).tocsc()
            delta = REGULARISATION * float(np.max(np.abs(N.diagonal()), initial=1.0))
            self._dual_lu = spla.splu((N + delta * sp.identity(N.shape[0], format="csc")).tocsc(),
                                      permc_spec="MMD_AT_PLUS_A")
        A = self.model.A_eq
        best_y = Y.copy()
        best = np.atleast_1d(self.upper_bound(C, Y))
        for _ in range(iterations):
            R = np.asarray(A.T @ Y.T).T - C
            R = _project_sections(self.model, R, dual=True)
            Y = np.asarray(self._dual_lu.solve(np.asarray(A @ (C + R).T))).T.reshape(C.shape[0], -1)
            val = np.atleast_1d(self.upper_bound(C, Y))
            better = val < best
            best = np.where(better, val, best)
            best_y[better] = Y[better]
        return best_y[0] if single else best_y


def _project_sections(model: ForceModel, X: np.ndarray, dual: bool) -> np.ndarray:
    """Project every contact's variables (rows of X: points) onto ``||t|| <= s n``.

    Primal: ``s`` = the outer radius of the Coulomb section (the circumscribing cone; frictionless:
    ``fn >= 0``). Dual: the dual cone ``r_n >= rho ||r_t||``, i.e. ``s = 1 / rho``.
    """
    m, n_t = model.n_contacts, model.n_tangential
    out = np.array(X, dtype=float, copy=True)
    a = out[:, :m]
    if n_t == 0:
        out[:, :m] = np.maximum(a, 0.0)
        return out
    rho = section_radius(model)
    s = 1.0 / rho if dual else rho
    b = out[:, m:].reshape(out.shape[0], n_t, m)
    nb = np.sqrt(np.sum(b * b, axis=1))
    inside = nb <= s * a
    polar = s * nb <= -a
    lam = (a + s * nb) / (1 + s * s)
    unit = b / np.maximum(nb, 1e-300)[:, None, :]
    new_a = np.where(inside, a, np.where(polar, 0.0, lam))
    new_b = np.where(inside[:, None, :], b, np.where(polar[:, None, :], 0.0, (s * lam)[:, None, :] * unit))
    out[:, :m] = new_a
    out[:, m:] = new_b.reshape(out.shape[0], n_t * m)
    return out
