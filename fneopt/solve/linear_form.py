"""The feasible set of a force model or conic problem with every linear inequality as a row.

:func:`linear_form` turns a :class:`~fneopt.model.ForceModel` or a plain
:class:`~fneopt.solve.ConicProblem` into ``A_eq x = b_eq``, ``G x <= h`` (finite variable bounds
included as rows) and second-order cones, with labels; :func:`friction_scaled` gives the same set
in variables whose Coulomb rows are on the normal forces' scale. :mod:`fneopt.polytope` (implicit
equalities, affine hull) works on this form and re-exports both.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from fneopt.errors import require_model
from fneopt.model import ForceModel
from fneopt.solve.problem import ConicProblem
from fneopt.solve.rescale import unit_rows
from fneopt.solve.verified import describe_imposed

Target = ForceModel | ConicProblem


@dataclass(frozen=True, eq=False)
class LinearForm:
    """The feasible set with every linear inequality as a row (full space, scaled variables).

    Attributes
    ----------
    A_eq, b_eq
        Equalities ``A_eq x = b_eq``.
    G, h
        All linear inequalities ``G x <= h``: the target's ``G`` rows, then its finite lower
        bounds (``-x_j <= -lb_j``), then its finite upper bounds.
    labels
        One label per row of ``G``.
    bound_variable
        For bound rows the variable index, -1 for general rows.
    cone_normal, cone_tangent, mu
        Second-order cones ``||x[cone_tangent[k]]|| <= mu x[cone_normal[k]]``.
    """

    A_eq: sp.csr_matrix
    b_eq: np.ndarray
    G: sp.csr_matrix
    h: np.ndarray
    labels: tuple[str, ...]
    bound_variable: np.ndarray
    cone_normal: np.ndarray
    cone_tangent: np.ndarray
    mu: float
    #: one label per row of ``A_eq`` (the model's: "force x grain 3", "stress xx", ...)
    eq_labels: tuple[str, ...] = ()
    #: tangential (friction) variables, whose range is ~ mu times the normal forces' (see
    #: :func:`friction_scaled`); empty for frictionless models and plain problems without cones
    tangent: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    #: the friction coefficient bounding ``|x[tangent]|`` by ``friction`` times the normal forces (0: none)
    friction: float = 0.0
    #: what the target imposes, in its own words and units ("no force network balances wall loads
    #: {...}, mu = 0.4"): the message of an empty set, whichever solve finds it empty
    imposed: str = "the constraints have no common point"

    @property
    def n_vars(self) -> int:
        return int(self.A_eq.shape[1])

    @property
    def n_cones(self) -> int:
        return int(len(self.cone_normal))


def linear_form(target: Target) -> LinearForm:
    """The :class:`LinearForm` of a force model or a plain conic problem.

    Returns
    -------
    LinearForm
        Every linear inequality as a row of ``G x <= h`` (finite variable bounds included), the
        equalities and the cones of ``target``, in its (scaled) variables.

    Raises
    ------
    NotAModelError
        ``target`` is a Network or another object without equality rows.
    """
    require_model(target, "this function")
    n = target.n_vars
    lb = np.asarray(target.lb, dtype=float)
    ub = np.asarray(target.ub, dtype=float)
    lo = np.flatnonzero(np.isfinite(lb))
    hi = np.flatnonzero(np.isfinite(ub))
    eye = sp.identity(n, format="csr")
    G = sp.vstack([sp.csr_matrix(target.G), -eye[lo], eye[hi]], format="csr")
    h = np.concatenate([np.asarray(target.h, dtype=float), -lb[lo], ub[hi]])
    base = list(target.ineq_labels) if len(target.ineq_labels) == target.G.shape[0] else [
        f"inequality {k}" for k in range(target.G.shape[0])]
    cone_n = np.asarray(target.soc_normal, dtype=np.int64).reshape(-1)
    cone_t = np.asarray(target.soc_tangent, dtype=np.int64).reshape(-1, 2)
    if isinstance(target, ForceModel):
        names = _variable_names(target)
        tangent = np.arange(target.n_contacts, n, dtype=np.int64) if target.frictional else cone_t.ravel()
        friction = float(target.mu) if target.frictional else 0.0
    else:
        names = [f"x[{k}]" for k in range(n)]
        tangent = cone_t.ravel()
        friction = float(target.mu) if len(cone_n) else 0.0
    labels = base + [f"{names[k]} >= {lb[k]:g}" for k in lo] + [f"{names[k]} <= {ub[k]:g}" for k in hi]
    bound_var = np.concatenate([np.full(target.G.shape[0], -1), lo, hi]).astype(np.int64)
    n_eq = target.A_eq.shape[0]
    eq_labels = tuple(target.eq_labels) if len(target.eq_labels) == n_eq else tuple(f"equality {k}" for k in range(n_eq))
    return LinearForm(sp.csr_matrix(target.A_eq), np.asarray(target.b_eq, dtype=float), G, h, tuple(labels),
                      bound_var, cone_n, cone_t, float(target.mu) if len(cone_n) else 0.0, eq_labels,
                      np.unique(tangent).astype(np.int64), friction, describe_imposed(target))


def friction_scaled(form: LinearForm, mu: float) -> tuple[LinearForm, np.ndarray]:
    """The same set in variables ``y = x / D`` whose rows all have a slack on the normal forces' scale.

    A Coulomb row ``ft - mu fn <= 0`` is slack by at most ~``2 mu fn``: at mu = 1e-8 that is below any
    solver's tolerance, and a threshold on the scale of ``x`` takes every Coulomb row for an implicit
    equality (a 2D N = 200 packing at mu = 1e-8 came out 0-dimensional, its "centre" with fn down to
    -0.06 <f>). With ``D = mu`` on the tangential variables (:attr:`LinearForm.tangent`, for mu < 1)
    and every row scaled to unit norm, the row reads ``u - fn <= 0`` (``u = ft / mu``) and its slack
    ranges over ~``fn``; the cones become ``||u|| <= y_n``. The map is linear and invertible, so
    implicit equalities (and which cones sit at their apex or on one ray) are the same in ``y``;
    lengths are not, so only the search uses it.

    Returns
    -------
    scaled, D
        The form in ``y`` (row order and labels unchanged) and the per-variable scale (``x = D y``).
    """
    D = np.ones(form.n_vars)
    t = min(float(mu), 1.0)
    if not (len(form.tangent) and 0 < t < 1):
        return form, D
    D[form.tangent] = t
    A, b = unit_rows(form.A_eq @ sp.diags(D), form.b_eq)
    G, h = unit_rows(form.G @ sp.diags(D), form.h)
    return dataclasses.replace(form, A_eq=A, b_eq=b, G=G, h=h, mu=form.mu / t if form.n_cones else form.mu), D


def _variable_names(model: ForceModel) -> list[str]:
    ids = model.network.contact_id
    return [f"f{comp} contact {cid}" for comp in model.component_names for cid in ids]
