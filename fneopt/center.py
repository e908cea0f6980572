"""The Chebyshev centre of a force polytope within its affine hull (docs/conventions.md).

The largest Euclidean ball, of dimension ``N_w`` minus the implicit equalities, that fits inside
the feasible set. With ``x = x0 + B w`` (:mod:`fneopt.polytope`, ``B`` orthonormal), a
linear row ``g^T x <= h`` keeps the ball ``{x + B u : ||u|| <= r}`` inside iff

    g^T x + r ||B^T g|| <= h,

with the norm of the row *projected onto the hull* (full-space row norms, as PolyRound's finder
uses, give a wrong centre). A second-order cone ``||F x|| <= c^T x`` (here ``F`` picks the two
tangential variables and ``c = mu e_n``) is kept by the sufficient, conservative condition

    ||F x|| <= c^T x - r (||F B||_2 + ||B^T c||),

since moving by ``B u`` changes ``||F x||`` by at most ``r ||F B||_2`` and ``c^T x`` by at most
``r ||B^T c||``. So with cones the radius is a lower bound of the true inscribed radius.

The optimisation is posed in the full space (sparse rows, one extra variable ``r``) and solved
by a backend (HiGHS for small LPs, Clarabel for large ones and cones): only the projected row norms need the hull
basis, which keeps the route open to sparse problems. Implicit equalities (e.g. contacts that can
only carry zero force) are found and imposed first; otherwise the radius would be 0.

Units: ``radius`` is in force units (the scaled radius times ``force_scale``); for a plain
:class:`~fneopt.solve.ConicProblem` both are the same.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from fneopt.errors import ModelError, SolverError, VerificationError, require_model
from fneopt.model import ForceModel, Residuals
from fneopt.polytope import ReducedPolytope, Target, reduce, solve_with_fallback, zero_force_contacts
from fneopt.solve import ConicProblem, SolverOptions, Status
from fneopt.solve.rescale import column_scaled


@dataclass(frozen=True)
class ChebyshevCenter:
    """The centre and radius of the largest ball inside the feasible set, within its hull.

    Attributes
    ----------
    radius
        Ball radius, force units (Euclidean norm over all force components of all contacts).
    radius_scaled
        The same in scaled variables (``radius / force_scale``).
    x
        The centre, scaled variables in the target's layout.
    w
        The centre in hull coordinates (``x = x0 + B w``).
    fn, ft
        Force models only: the centre's normal forces per *input* contact, shape (M_input,), and
        tangential forces, shape (M_input, d - 1) (None when frictionless). Contacts pruned as
        rattlers are 0. Force units.
    dimension
        Dimension of the hull the ball lives in (N_w minus the implicit equalities).
    implicit_equalities
        Labels of the inequalities found to hold with equality everywhere.
    implicit_zero_contacts
        Input ids of contacts whose normal force is 0 in every network (force models).
    residuals
        Verification of ``x`` against the target (force balance, stress, constraints).
    margin
        ``min_i (distance of the centre to constraint i within the hull) - radius``, scaled: >= 0
        up to the solver tolerance; for cones the conservative distance of the module docstring.
    conservative
        True when cones made the radius a lower bound.
    backend, seconds
        Solver used and wall time of the whole computation (hull and LP).
    """

    radius: float
    radius_scaled: float
    x: np.ndarray
    w: np.ndarray
    fn: np.ndarray | None
    ft: np.ndarray | None
    dimension: int
    implicit_equalities: tuple[str, ...]
    implicit_zero_contacts: tuple[int, ...]
    residuals: Residuals
    margin: float
    conservative: bool
    backend: str
    seconds: float

    def as_dict(self, points: bool = True) -> dict[str, Any]:
        out: dict[str, Any] = {
            "radius": self.radius,
            "radius_scaled": self.radius_scaled,
            "dimension": self.dimension,
            "n_implicit_equalities": len(self.implicit_equalities),
            "implicit_zero_contacts": [int(c) for c in self.implicit_zero_contacts],
            "n_implicit_zero_contacts": len(self.implicit_zero_contacts),
            "conservative": self.conservative,
            "margin": self.margin,
            "residuals": self.residuals.as_dict(),
            "max_residual": self.residuals.max,
            "backend": self.backend,
            "seconds": self.seconds,
        }
        if self.fn is not None:
            out["fn_min"] = float(np.min(self.fn)) if self.fn.size else float("nan")
            out["fn_mean"] = float(np.mean(self.fn)) if self.fn.size else float("nan")
            out["fn_max"] = float(np.max(self.fn)) if self.fn.size else float("nan")
        if points:
            if self.fn is not None:
                out["fn"] = self.fn.tolist()
                if self.ft is not None:
                    out["ft"] = self.ft.tolist()
            else:
                out["x"] = self.x.tolist()
        return out


def chebyshev_center(target: Target, *, solver: str = "auto", options: SolverOptions | None = None,
                     reduced: ReducedPolytope | None = None) -> ChebyshevCenter:
    """The Chebyshev centre of a force model or conic problem within its affine hull.

    Parameters
    ----------
    target
        A :class:`~fneopt.model.ForceModel` or a plain :class:`~fneopt.solve.ConicProblem`.
    solver
        Backend for the implicit-equality search and the centre (``auto``: the search by Clarabel,
        :func:`fneopt.polytope.find_implicit_equalities`; the centre by HiGHS for LPs below
        :data:`CLARABEL_CENTRE_FROM` variables, whose vertices are exact to rounding, else by Clarabel).
    options
        Solver options.
    reduced
        A :func:`fneopt.polytope.reduce` of the same target, to skip recomputing it.

    Returns
    -------
    ChebyshevCenter
        The centre (``x`` scaled variables; ``fn``, ``ft`` in force units per input contact), its
        radius in force units, the hull dimension, residuals, backend and seconds.

    Raises
    ------
    InfeasibleError
        The feasible set is empty.
    ModelError
        The set is unbounded within its hull (no largest ball), or too large for the dense hull.
    SolverError, VerificationError
        A solve failed.
    """
    require_model(target, "chebyshev_center")
    start = time.perf_counter()
    poly = reduced if reduced is not None else reduce(target, solver, options)
    form = poly.form
    n, K = poly.n_vars, len(poly.cones)
    if poly.dim == 0:
        x = poly.x0.copy()
        _check_point(poly, x)
        return _result(target, poly, x, 0.0, 0.0, "none", start)

    # variables: x (n), r (1), q (K) with q_k = x_n,k - (kappa_k / mu) r and ||x_t,k|| <= mu q_k
    kappa = cone_kappa(poly)
    r_col = n
    problem = _center_problem(poly, kappa)
    # solved in y = x / D (tangential forces and r over t = min(mu, 1), rows of unit norm): a Coulomb
    # slab ~mu fn wide, and the radius with it, then sit on the normal forces' scale, where the
    # solvers' tolerances resolve them (at mu = 1e-8 HiGHS returned radius 0 and fn < 0 unscaled)
    t = min(form.friction, 1.0) if form.friction > 0 and len(form.tangent) else 1.0
    D = np.ones(n + 1 + K)
    D[form.tangent] = t
    D[r_col] = t
    scaled = column_scaled(problem, D, form.mu / t if K else form.mu)
    cost = np.zeros(n + 1 + K)
    cost[r_col] = -1.0
    solver = centre_solver(solver, n)
    try:
        sol, backend_name = solve_with_fallback(scaled, cost, solver, options)  # INACCURATE: re-solved elsewhere
    except SolverError:
        if t == 1.0:
            raise
        # the scaled LP can be the harder one (Clarabel: InsufficientProgress on a groove opening 1e-3 deg at
        # mu = 1e-6, fn ~ 6e4 W): the unscaled one, whose answer the checks below hold to the same margin
        t = 1.0
        D = np.ones(n + 1 + K)
        sol, backend_name = solve_with_fallback(problem, cost, solver, options)
    if sol.status is Status.UNBOUNDED:
        raise ModelError("the feasible set is unbounded within its affine hull: balls of any radius fit "
                         "(impose a stress or pressure, or bound the forces)")
    z = sol.x * D
    x = z[:n]
    # the centre in hull coordinates, re-projected so the equalities hold to rounding: in the metric of
    # y, so that the solver's equality residual (on the normal forces' scale) does not move the
    # tangential forces by more than their own tolerance
    w = poly.to_reduced(x) if t == 1.0 else _reduced_in_metric(poly, x, D[:n])
    radius_scaled = max(0.0, float(z[r_col]))
    margin = _margin(poly, w, radius_scaled, kappa)
    _check_inside(poly, w, radius_scaled, margin, kappa, backend_name)
    return _result(target, poly, poly.to_full(w), radius_scaled, margin, backend_name, start, w)


def _reduced_in_metric(poly: ReducedPolytope, x: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Hull coordinates ``w`` minimising ``||(x0 + B w - x) / D||`` (least squares by QR, not normal equations)."""
    return scipy.linalg.lstsq(poly.basis / D[:, None], (x - poly.x0) / D, check_finite=False)[0]


#: ``auto`` solves the centre's LP with Clarabel from this many variables (HiGHS below: exact vertices, the thin
#: hard cases tuned on it). The 1249-contact frame (2492 variables), CPU seconds: exact ensemble HiGHS 13.4,
#: Clarabel 5.3; soft ensemble (--max-imbalance 10%, a 2494-dimensional hull) HiGHS 48, Clarabel 6
CLARABEL_CENTRE_FROM = 2000


def centre_solver(solver: str, n_vars: int) -> str:
    """The backend of the centre's LP: ``solver``, or for ``auto`` Clarabel on LPs of :data:`CLARABEL_CENTRE_FROM`
    variables or more (cones go to Clarabel anyway), HiGHS's simplex below."""
    return "clarabel" if solver.lower() == "auto" and n_vars >= CLARABEL_CENTRE_FROM else solver


#: a 0-dimensional hull's point is accepted with every row violated by at most this (times max(1, |x|))
POINT_RTOL = 1e-9


def _check_point(poly: ReducedPolytope, x: np.ndarray) -> None:
    """Raise :class:`VerificationError` unless ``x`` (the only point of a 0-dimensional hull) is feasible.

    Checked on the full-space rows and cones (those constant on the hull are left out of the reduced
    rows, so nothing else checks them); Coulomb rows and cones against their own scale ``mu |x_n|``.
    """
    form = poly.form
    scale = max(1.0, float(np.max(np.abs(x), initial=0.0)))
    eq = float(np.max(np.abs(form.A_eq @ x - form.b_eq), initial=0.0))
    viol = form.G @ x - form.h
    if len(form.tangent) and form.friction > 0:
        # rows touching tangential variables (Coulomb) are judged against mu times the normal forces
        touches = np.asarray(abs(form.G)[:, form.tangent].sum(axis=1)).ravel() > 0
        viol = np.where(touches, viol / max(form.friction, 1e-300), viol)
    worst = max(eq, float(np.max(viol, initial=0.0)))
    if form.n_cones:
        cone = np.linalg.norm(x[form.cone_tangent], axis=1) - form.mu * x[form.cone_normal]
        worst = max(worst, float(np.max(cone, initial=0.0)) / form.mu)
    if worst > POINT_RTOL * scale:
        raise VerificationError(f"the only point of the 0-dimensional hull violates the constraints by {worst:.2e} "
                                f"(scaled; Coulomb rows relative to mu): not a verified point")


#: the centre is accepted when every constraint is at least ``(1 - CENTER_RTOL) r`` away (within the hull)
CENTER_RTOL = 1e-3


def _center_problem(poly: ReducedPolytope, kappa: np.ndarray) -> ConicProblem:
    """The centre's optimisation in the full space: ``(x, r, q)``, maximise ``r`` (module docstring)."""
    form = poly.form
    n, K = poly.n_vars, len(poly.cones)
    lin_rows = poly.rows
    G_parts, h_parts = [], []
    if len(lin_rows):
        general = lin_rows[lin_rows >= 0]
        ray = -1 - lin_rows[lin_rows < 0]
        norms_general = poly.row_norm[lin_rows >= 0]
        G_parts.append(sp.hstack([form.G[general], sp.csr_matrix(norms_general[:, None]),
                                  sp.csr_matrix((len(general), K))]))
        h_parts.append(form.h[general])
        if len(ray):
            cones_ray = poly.implicit.ray_cones[ray]
            pick = sp.csr_matrix((-np.ones(len(ray)), (np.arange(len(ray)), form.cone_normal[cones_ray])), shape=(len(ray), n))
            G_parts.append(sp.hstack([pick, sp.csr_matrix(poly.row_norm[lin_rows < 0][:, None]), sp.csr_matrix((len(ray), K))]))
            h_parts.append(np.zeros(len(ray)))
    G = sp.vstack(G_parts, format="csr") if G_parts else sp.csr_matrix((0, n + 1 + K))
    h = np.concatenate(h_parts) if h_parts else np.zeros(0)
    A_parts = [sp.hstack([poly.A_hull, sp.csr_matrix((poly.A_hull.shape[0], 1 + K))])]
    if K:
        cn = form.cone_normal[poly.cones]
        pick_n = sp.csr_matrix((-np.ones(K), (np.arange(K), cn)), shape=(K, n))
        A_parts.append(sp.hstack([pick_n, sp.csr_matrix((kappa / form.mu)[:, None]), sp.identity(K)]))
    A = sp.vstack(A_parts, format="csr")
    b = np.concatenate([poly.b_hull, np.zeros(K)])
    lb = np.concatenate([np.full(n, -np.inf), [0.0], np.full(K, -np.inf)])
    ub = np.full(n + 1 + K, np.inf)
    return ConicProblem(A_eq=A, b_eq=b, G=G, h=h, lb=lb, ub=ub,
                        soc_normal=np.arange(K) + n + 1, soc_tangent=form.cone_tangent[poly.cones].copy(), mu=form.mu,
                        eq_labels=tuple(f"equality {k}" for k in range(A.shape[0])),
                        ineq_labels=tuple(f"inequality {k}" for k in range(G.shape[0])))


def _check_inside(poly: ReducedPolytope, w: np.ndarray, r: float, margin: float, kappa: np.ndarray,
                  backend: str) -> None:
    """Raise :class:`VerificationError` unless the ball of radius ``r`` at ``w`` lies inside (to ``CENTER_RTOL``).

    The margin is measured on the polytope itself (every row's distance in the hull), not on the
    solver's problem: a centre is never reported with a constraint closer than ``(1 - CENTER_RTOL) r``,
    and never with radius 0 in a hull of dimension > 0 (the implicit equalities were imposed, so
    the relative interior is not empty).
    """
    if r > 0 and margin >= -CENTER_RTOL * r:
        return
    if r <= 0:
        raise VerificationError(f"the Chebyshev centre from {backend} has radius 0 in a {poly.dim}-dimensional hull "
                                f"(distance to the nearest constraint {margin:.2e}, scaled): the polytope is thinner "
                                "than the solver resolves")
    raise VerificationError(f"the Chebyshev centre from {backend} comes within {r + margin:.3e} (scaled) of a constraint "
                            f"for radius {r:.3e}: not a verified centre")


def cone_kappa(poly: ReducedPolytope) -> np.ndarray:
    """Per active cone ``||F B||_2 + ||B^T c||``: spectral norm of its tangential rows of B plus mu |B_n|."""
    if len(poly.cones) == 0:
        return np.zeros(0)
    spec = np.linalg.norm(poly.Bt, ord=2, axis=(1, 2))
    return spec + poly.mu * np.linalg.norm(poly.Bn, axis=1)


def _margin(poly: ReducedPolytope, w: np.ndarray, r: float, kappa: np.ndarray) -> float:
    slack = poly.linear_slack(w)
    dist = slack / poly.row_norm
    if len(poly.cones):
        dist = np.concatenate([dist, poly.cone_slack(w) / kappa])
    return float(np.min(dist, initial=np.inf) - r) if dist.size else float("inf")


def _result(target: Target, poly: ReducedPolytope, x: np.ndarray, radius_scaled: float, margin: float,
            backend: str, start: float, w: np.ndarray | None = None) -> ChebyshevCenter:
    w_out = poly.to_reduced(x) if w is None else w
    fn = ft = None
    zeros: tuple[int, ...] = ()
    scale = 1.0
    if isinstance(target, ForceModel):
        scale = target.force_scale
        fn, ft = forces_in_input_order(target, x[None, :])
        fn, ft = fn[0], (None if ft is None else ft[0])
        zeros = implicit_zero_contacts(target, poly)
    return ChebyshevCenter(
        radius=radius_scaled * scale,
        radius_scaled=radius_scaled,
        x=x,
        w=w_out,
        fn=fn,
        ft=ft,
        dimension=poly.dim,
        implicit_equalities=poly.implicit.labels,
        implicit_zero_contacts=zeros,
        residuals=target.verify(x),
        margin=margin,
        conservative=len(poly.cones) > 0,
        backend=backend,
        seconds=time.perf_counter() - start,
    )


def forces_in_input_order(model: ForceModel, x: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Normal and tangential forces of scaled draws ``x`` (S, n_vars) per input contact, force units.

    Returns ``fn`` (S, M_input) and ``ft`` (S, M_input, d - 1) or None when frictionless; contacts
    pruned as rattlers are 0.
    """
    x = np.atleast_2d(np.asarray(x, dtype=float))
    m = model.n_contacts
    ids = model.network.contact_id
    fn = np.zeros((x.shape[0], model.input_contacts))
    fn[:, ids] = x[:, :m] * model.force_scale
    if not model.n_tangential:
        return fn, None
    ft = np.zeros((x.shape[0], model.input_contacts, model.n_tangential))
    for k in range(model.n_tangential):
        ft[:, ids, k] = x[:, (k + 1) * m:(k + 2) * m] * model.force_scale
    return fn, ft


def implicit_zero_contacts(model: ForceModel, poly: ReducedPolytope) -> tuple[int, ...]:
    """Input ids of model contacts whose ``fn >= 0`` row (or cone apex) is an implicit equality."""
    return zero_force_contacts(model, poly.form, poly.implicit)
