"""Weak-duality certificates for the force polytope: valid bounds from any multipliers.

For ``max c^T x`` over the force polytope of a :class:`~fneopt.model.ForceModel` (scaled variables
``x = f / force_scale``):

- **upper bound** (weak duality). For any ``y`` (one entry per equality row) and ``z >= 0`` (one
  per row of ``G x <= h``), with the reduced cost ``r = A^T y + G^T z - c``,

      c^T x = y^T b + z^T G x - r^T x <= y^T b + z^T h + sum_c max_{x_c in K_c} (-r_c^T x_c)

  for every feasible ``x``, where ``K_c`` is a set known to contain contact ``c``'s variables:
  ``0 <= fn_c <= U_c`` and ``ft_c / fn_c`` in the Coulomb section (the interval ``[-mu, mu]`` in
  2D, the disc of radius ``mu`` for the exact 3D cone, the polygon of a pyramid). The per-contact
  maximum is ``U_c max(0, -r_n + h(-r_t))`` with ``h`` the support function of the section, so
  the bound is finite for every ``y`` once every ``U_c`` is (:func:`variable_box`). Because
  ``K_c`` already implies the Coulomb rows, the bound without ``z`` is never worse than with it;
  both are computed and the smaller is returned.
- **trace shift**. In a periodic cell with imposed stress, the trace of the stress rows is one
  equality ``sum_c (a_n fn + a_t . ft) = W`` with ``a_n = r_c . n_c / length_scale > 0``. Adding
  ``t`` times it to ``y`` lowers every per-contact violation ``-r_n + h(-r_t)`` by at least
  ``t a~_c`` (``a~_c = a_n - h(-a_t)``) at the price ``t W``; the smallest ``t`` that clears all of
  them turns the sum of corrections into ``W max_c(violation_c / a~_c)`` (a max instead of a
  sum: the optimum over ``t``, since ``U_c = W / a~_c``). A box packing whose walls all carry an
  imposed load (``wall load`` rows) has the same kind of row: its virial, the force balance rows
  weighted by grain position plus each wall's load row (:func:`variable_box`).

The other end of an interval, a feasible point, needs an interior point: :mod:`fneopt.sweep.repair`.
Computed in float64, "certified" means up to rounding (about 1e-13 relative here); contacts without a
finite ``U_c`` accept a per-contact violation below a rounding estimate as zero. ``min c^T x = -max
(-c)^T x``; ``c``, ``y``, ``z`` may hold one objective per row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from fneopt.model import ForceModel
from fneopt.walls import virial_rows

EPS = float(np.finfo(float).eps)
#: safety factor on the floating-point error estimate of reduced costs (open boundaries only)
ROUNDING_FACTOR = 64.0


@dataclass(frozen=True, eq=False)
class VariableBox:
    """Bounds on every scaled variable implied by the model itself.

    Attributes
    ----------
    fn_max
        ``U_c``: upper bound of each contact's scaled normal force (inf where none is known).
    lower, upper
        Per variable: ``fn`` in ``[0, U_c]``; each tangential component in ``[-rho U_c, rho U_c]``
        with ``rho`` the outer radius of the Coulomb section (scaled force units).
    trace_weights
        Weights of the equality rows whose sum is the stress-trace row (None without one).
    trace_row, trace_rhs
        That row's coefficients (dense, per variable) and right-hand side ``W`` (scaled).
    effective
        ``a~_c = a_n - h(-a_t)``: the guaranteed weight of ``fn_c`` in the trace row.
    source
        How the box was found, or why there is none.
    """

    fn_max: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    trace_weights: np.ndarray | None
    trace_row: np.ndarray | None
    trace_rhs: float
    effective: np.ndarray | None
    source: str

    @property
    def finite(self) -> bool:
        """True when every normal force has a finite bound."""
        return bool(np.all(np.isfinite(self.fn_max)))


def section_support(model: ForceModel, w: np.ndarray) -> np.ndarray:
    """Support function ``h(w) = max over the Coulomb section of w . s`` (s = ft / fn).

    Parameters
    ----------
    model
        The force model (its friction, dimension and cone approximation).
    w
        Tangential vectors, shape (..., n_t, M) (component, contact); ``n_t`` = 0 frictionless.

    Returns
    -------
    ndarray, shape (..., M)
        2D: ``mu |w|``; 3D exact cone: ``mu ||w||``; 3D pyramid: the largest ``w . v`` over its
        vertices ``v`` (dimensionless, per unit normal force).
    """
    w = np.asarray(w, dtype=float)
    if model.n_tangential == 0:
        return np.zeros(w.shape[:-2] + w.shape[-1:])
    if model.n_tangential == 1:
        return model.mu * np.abs(w[..., 0, :])
    if model.cone.kind == "exact":
        return model.mu * np.hypot(w[..., 0, :], w[..., 1, :])
    vx, vy = pyramid_vertices(model)
    return np.max(w[..., 0, :, None] * vx + w[..., 1, :, None] * vy, axis=-1)


def pyramid_vertices(model: ForceModel) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (x, y components, each shape (k,)) of the pyramid section ``ft / fn`` (3D pyramids).

    The facets ``cos(theta_q) ft1 + sin(theta_q) ft2 <= reach fn`` (``theta_q = 2 pi q / k``,
    ``reach = mu cos(pi/k)`` inscribed, ``mu`` circumscribed) meet at the angles
    ``theta_q + pi/k``, at radius ``reach / cos(pi/k)``.
    """
    k = model.cone.facets
    reach = model.mu * (np.cos(np.pi / k) if model.cone.kind == "inscribed" else 1.0)
    radius = reach / np.cos(np.pi / k)
    phi = 2 * np.pi * np.arange(k) / k + np.pi / k
    return radius * np.cos(phi), radius * np.sin(phi)


def section_radius(model: ForceModel) -> float:
    """Largest ``||ft|| / fn`` the model allows (0 frictionless)."""
    if model.n_tangential == 0:
        return 0.0
    if model.n_tangential == 2 and model.cone.kind != "exact":
        vx, vy = pyramid_vertices(model)
        return float(np.max(np.hypot(vx, vy)))
    return float(model.mu)


def variable_box(model: ForceModel) -> VariableBox:
    """Finite bounds on every scaled variable, from the stress-trace row of a periodic cell
    or the virial row of a box loaded through its walls.

    With imposed stress the diagonal stress rows sum to ``sum_c (a_n,c fn_c + a_t,c . ft_c) = W``
    (``a_n = r_c . n_c / length_scale``, ``W = V tr(sigma) / (force_scale length_scale)``). Since
    ``a_t . ft >= -h(-a_t) fn``, every term is at least ``a~_c fn_c``. When every ``a~_c > 0``
    every term is >= 0, hence ``0 <= fn_c <= W / a~_c``. One contact with ``a~_c <= 0`` (a normal
    far from its branch vector, large mu) can carry a negative term and lets the others exceed
    ``W / a~_c``: then no contact gets a bound. Open networks, loaded through grain loads, have no
    trace row. The box says so (``inf``) rather than guess.

    Returns
    -------
    VariableBox
        Bounds of every scaled variable and where they came from.
    """
    m = model.n_contacts
    rho = section_radius(model)
    diag = [k for k, lab in enumerate(model.eq_labels) if _is_diagonal_stress(lab)]
    inf = np.full(m, np.inf)
    walls = [k for k, lab in enumerate(model.eq_labels) if lab.startswith("wall load ")]
    ineq = None  # soft ensembles: weights (>= 0) of the balance rows' inequality pairs
    if model.stress is None and walls:
        weights, ineq = virial_rows(model, walls, section_radius(model))
        source = "wall virial row" if not np.any(ineq) else "wall virial row with the grains' imbalance allowance"
    elif model.stress is None or not diag:
        why = ("none: open boundaries, loaded through grain loads; no equality row bounds the forces"
               if model.stress is None else "none: no diagonal stress row survived")
        return _box(model, inf, rho, None, None, 0.0, None, why)
    else:
        weights, source = np.zeros(model.A_eq.shape[0]), "stress trace row"
        weights[diag] = 1.0
    row = np.asarray(model.A_eq.T @ weights).ravel()
    rhs = float(weights @ model.b_eq)
    if ineq is not None and np.any(ineq):  # an inequality row: row x <= rhs still bounds every term
        row = row + np.asarray(model.G.T @ ineq).ravel()
        rhs += float(ineq @ model.h)
    a_t = row[m:].reshape(model.n_tangential, m) if model.n_tangential else np.zeros((0, m))
    eff = row[:m] - section_support(model, -a_t)
    bad = np.flatnonzero(~(eff > 0))
    if bad.size:
        ids = model.network.contact_id[bad[:5]].tolist()
        why = (f"none: {bad.size} contacts (ids {ids}...) have a~_c <= 0 (normal far from the branch vector at this "
               f"mu, or a support without an imposed load), so the {source} bounds no contact")
        return _box(model, inf, rho, weights, row, rhs, eff, why)
    return _box(model, max(rhs, 0.0) / eff, rho, weights, row, rhs, eff, source)


def _is_diagonal_stress(label: str) -> bool:
    parts = label.split()
    return len(parts) == 2 and parts[0] == "stress" and len(parts[1]) == 2 and parts[1][0] == parts[1][1]


def _box(model, fn_max, rho, weights, row, rhs, eff, source) -> VariableBox:
    reach = np.where(np.isfinite(fn_max), rho * np.where(np.isfinite(fn_max), fn_max, 0.0), np.inf if rho > 0 else 0.0)
    lower = np.concatenate([np.zeros(model.n_contacts)] + [-reach] * model.n_tangential)
    upper = np.concatenate([fn_max] + [reach] * model.n_tangential)
    return VariableBox(fn_max, lower, upper, weights, row, rhs, eff, source)


def _as_rows(a, n: int | None = None) -> tuple[np.ndarray, bool]:
    """Objectives / multipliers as a dense 2D array (k, n) and whether the input was a single vector."""
    if a is None:
        return None, False  # type: ignore[return-value]
    if sp.issparse(a):
        return np.asarray(a.toarray(), dtype=float), False
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 1:
        return arr[None, :], True
    return arr, False


def upper_bound(model: ForceModel, c, y, z=None, box: VariableBox | None = None,
                fn_max: np.ndarray | None = None) -> np.ndarray | float:
    """A valid upper bound of ``max c^T x`` over the feasible set, from any multipliers ``y``, ``z``.

    Parameters
    ----------
    model
        The force model (scaled variables).
    c
        Objective(s): shape (n_vars,), or (k, n_vars) dense or sparse for k objectives.
    y
        Equality multipliers, (n_eq,) or (k, n_eq); any values are valid.
    z
        Multipliers of ``G x <= h``, (n_ineq,) or (k, n_ineq), or None. Negative entries are
        clipped to 0 first (only ``z >= 0`` gives a valid bound).
    box
        From :func:`variable_box` (computed when None).
    fn_max
        Proven upper bounds of each contact's scaled normal force, tighter than the box's (e.g.
        maxima certified earlier in a sweep), or None. Each contact's wrong-sign reduced cost is
        then paid either by ``fn_max`` times it or by a shift along the trace row, whichever
        mix is cheapest (a convex piecewise-linear function of the shift, minimised over its
        breakpoints).

    Returns
    -------
    float or ndarray (k,)
        The bound, in the units of ``c^T x`` (scaled: multiply by ``force_scale`` for forces when
        ``c`` picks one component). ``inf`` when a per-contact term is unbounded (no finite box
        and a reduced cost of the wrong sign beyond rounding).
    """
    box = box or variable_box(model)
    C, single = _as_rows(c)
    Y, _ = _as_rows(y)
    if Y.shape[0] == 1 and C.shape[0] > 1:
        Y = np.broadcast_to(Y, (C.shape[0], Y.shape[1]))
    Z = None
    if z is not None and model.G.shape[0]:
        Z, _ = _as_rows(z)
        Z = np.maximum(Z, 0.0)
        if Z.shape[0] == 1 and C.shape[0] > 1:
            Z = np.broadcast_to(Z, (C.shape[0], Z.shape[1]))
    U = box.fn_max if fn_max is None else np.minimum(box.fn_max, np.asarray(fn_max, dtype=float))
    base = _bound_rows(model, C, Y, None, box, U)
    if Z is not None:
        base = np.minimum(base, _bound_rows(model, C, Y, Z, box, U))
    return float(base[0]) if single else base


def dual_infeasibility(model: ForceModel, c, y, z=None) -> float:
    """Largest wrong-sign reduced cost of multipliers ``y``, ``z`` for ``max c^T x`` (scaled units).

    Per contact, ``max(0, -r_n + h(-r_t))`` with ``r = A^T y + G^T z - c`` (``z`` clipped to >= 0):
    0 for exact dual feasibility. A simplex answer is optimal by its solver's own standard when this
    is within the solver's dual feasibility tolerance; the certified bound (:func:`upper_bound`)
    pays ``U_c`` times it per contact, which grows with the size of the network.

    Returns
    -------
    float
        The largest wrong-sign reduced cost (scaled units); 0 for exact dual feasibility.
    """
    C, _ = _as_rows(c)
    Y, _ = _as_rows(y)
    R = np.asarray(model.A_eq.T @ Y.T).T - C
    if z is not None and model.G.shape[0]:
        Z, _ = _as_rows(z)
        R = R + np.asarray(model.G.T @ np.maximum(Z, 0.0).T).T
    viol, _ = _violation(model, R, np.abs(R))
    return float(np.max(viol, initial=0.0))


def _bound_rows(model: ForceModel, C: np.ndarray, Y: np.ndarray, Z: np.ndarray | None, box: VariableBox,
                U: np.ndarray) -> np.ndarray:
    At = model.A_eq.T.tocsr()
    R = np.asarray(At @ Y.T).T - C
    mag = np.asarray(abs(At) @ np.abs(Y).T).T + np.abs(C)
    value = Y @ model.b_eq
    if Z is not None:
        Gt = model.G.T.tocsr()
        R = R + np.asarray(Gt @ Z.T).T
        mag = mag + np.asarray(abs(Gt) @ Z.T).T
        value = value + Z @ model.h
    corr = _contact_terms(model, R, mag, U)
    if box.trace_row is not None and box.finite:  # finite: every a~_c > 0
        # shift y along the trace row: by the largest violation ratio (no wrong sign left), and by
        # the shift that minimises the mix with the per-contact box U
        viol, _ = _violation(model, R, mag)
        full = np.maximum(np.max(viol / box.effective, axis=1), 0.0)
        for t in (full, _best_shift(viol, U, box.effective, box.trace_rhs)):
            if np.any(t > 0):
                R2 = R + t[:, None] * box.trace_row[None, :]
                mag2 = mag + t[:, None] * np.abs(box.trace_row)[None, :]
                corr = np.minimum(corr, _contact_terms(model, R2, mag2, U) + t * box.trace_rhs)
    return value + corr


def _best_shift(viol: np.ndarray, U: np.ndarray, eff: np.ndarray, W: float) -> np.ndarray:
    """Per row, the shift t >= 0 minimising ``t W + sum_c U_c max(0, viol_c - t eff_c)``.

    The function is convex and piecewise linear with breakpoints at ``viol_c / eff_c``; its value
    at the k-th largest breakpoint follows from cumulative sums over the contacts sorted by it.
    """
    v = np.maximum(viol, 0.0)
    ratio = v / eff[None, :]
    order = np.argsort(-ratio, axis=1)
    r = np.take_along_axis(ratio, order, axis=1)
    cum_uv = np.cumsum(np.take_along_axis(v * U[None, :], order, axis=1), axis=1)
    cum_ua = np.cumsum((U * eff)[order], axis=1)
    # at t = r[k]: the contacts before k still pay U (v - t eff); k and after pay nothing
    prev_uv = np.concatenate([np.zeros((v.shape[0], 1)), cum_uv[:, :-1]], axis=1)
    prev_ua = np.concatenate([np.zeros((v.shape[0], 1)), cum_ua[:, :-1]], axis=1)
    values = r * W + prev_uv - r * prev_ua
    k = np.argmin(values, axis=1)
    t = r[np.arange(v.shape[0]), k]
    return np.where(values[np.arange(v.shape[0]), k] < cum_uv[:, -1], t, 0.0)


def _violation(model: ForceModel, R: np.ndarray, mag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per objective and contact: ``-r_n + h(-r_t)`` and an estimate of its floating-point error."""
    m, n_t = model.n_contacts, model.n_tangential
    r_n = R[:, :m]
    r_t = R[:, m:].reshape(R.shape[0], n_t, m)
    viol = -r_n + section_support(model, -r_t)
    err = mag[:, :m] + section_radius(model) * mag[:, m:].reshape(R.shape[0], n_t, m).sum(axis=1)
    return viol, ROUNDING_FACTOR * EPS * err


def _contact_terms(model: ForceModel, R: np.ndarray, mag: np.ndarray, U: np.ndarray) -> np.ndarray:
    """sum over contacts of max over K_c of ``-r_c . x_c`` = ``U_c max(0, violation)``."""
    viol, err = _violation(model, R, mag)
    U = U[None, :]
    finite = np.isfinite(U)
    terms = np.where(finite, np.where(finite, U, 0.0) * np.maximum(viol, 0.0), np.where(viol > err, np.inf, 0.0))
    return terms.sum(axis=1)
