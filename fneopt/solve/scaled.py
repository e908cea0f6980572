"""Sessions that solve a frictional model in friction-scaled variables and answer in the model's own.

At small friction a Coulomb row ``ft - mu fn <= 0`` leaves a slack of at most ~``2 mu fn``: at mu = 1e-6
that is below what an interior point resolves at its tolerance, so its points violate the Coulomb rows
by more than the slab is wide and their multipliers lose the digits a certificate needs (measured on a
2D jammed packing, N = 200, mu = 1e-6: certified intervals of normal-force maxima up to 0.1 <f> wide).
:func:`open_session` opens the backend on the same set in ``y = x / D`` (``D = min(mu, 1)`` on the
tangential forces, every row of unit norm: :func:`fneopt.solve.rescale.column_scaled`), where the
Coulomb rows read ``u - fn <= 0`` with ``u = ft / mu``, and maps every answer back: the point
``x = D y``, the multipliers of each row times that row's scale (the scaled rows are the original
ones divided by their norms), a Farkas ray the same way. Objectives are mapped forward (``c_y = D c``,
the same objective value). Nothing is trusted from the scaled solve: callers certify and verify
the mapped answer against the original model, as they would any other.

2D friction on Clarabel (and the crossover, which starts from a Clarabel point) in its split range
(:data:`fneopt.solve.clarabel_backend.SPLIT_MU`) is solved in ``p, q = (fn +- ft / mu) / 2``, already
on the normal forces' scale: those sessions are opened as they are, and so are frictionless models,
mu >= 1 and the cvxpy reference (no multipliers to map).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp

from fneopt.model import ForceModel
from fneopt.solve.base import Backend, Outcome, Session, SolverOptions
from fneopt.solve.clarabel_backend import SPLIT_MU, split_map
from fneopt.solve.problem import ConicProblem

#: backends whose sessions are opened in friction-scaled variables (cvxpy's have no multipliers to map)
SCALED_BACKENDS = ("clarabel", "crossover", "highs", "osqp")


def friction_metric(model: ForceModel) -> np.ndarray:
    """``D`` per variable: ``min(mu, 1)`` on the tangential forces of a frictional model, 1 elsewhere.

    The natural scale of each variable: a tangential force ranges over ~``mu fn``. Used for the
    friction-scaled solves (:func:`open_session`) and as the metric of the projections that repair
    a point (:class:`fneopt.sweep.repair.Projector`): a correction of the balance rows then falls on
    the normal forces, whose rows have room, not on the tangential ones, whose Coulomb slab is thin.
    """
    D = np.ones(model.n_vars)
    t = min(float(getattr(model, "mu", 0.0) or 0.0), 1.0)
    if isinstance(model, ForceModel) and model.frictional and 0 < t < 1:
        m = model.n_contacts
        D[m:m * (1 + model.n_tangential)] = t
    return D


def scaled_by(model: ForceModel, backend: str, options: SolverOptions) -> np.ndarray | None:
    """``D`` of :func:`friction_metric` where ``backend`` should solve ``model`` scaled, else None."""
    D = friction_metric(model)
    if backend not in SCALED_BACKENDS or np.all(D == 1.0):
        return None
    if backend in ("clarabel", "crossover") and options.formulation != "standard" and split_map(model) is not None:
        if options.formulation == "split" or SPLIT_MU[0] <= model.mu <= SPLIT_MU[1]:
            return None  # the split variables are on the normal forces' scale already
    return D


def open_session(backend: Backend, model: ForceModel, options: SolverOptions, scale: bool = True) -> Session:
    """``backend.open(model, options)``, in friction-scaled variables where :func:`scaled_by` says so.

    ``scale=False`` opens it as it is. The caller knows when scaling costs more than it gives: the scaled
    solve's multipliers are dual feasible to its tolerance in ``y``, which is that tolerance / mu on the
    tangential reduced costs in ``x``; a certificate with a finite box pays it times the box (tiny), one
    without a box (an open network) cannot pay it at all.
    """
    D = scaled_by(model, getattr(backend, "name", ""), options) if scale else None  # no name (a stand-in): as it is
    if D is None:
        return backend.open(model, options)
    return ScaledSession(backend, model, options, D)


def open_scaled(backend: Backend, problem, options: SolverOptions, D: np.ndarray) -> Session:
    """``backend.open(problem, options)`` in ``y = x / D`` (a :class:`ScaledSession`), or as it is where ``D`` is
    all ones or the backend has no multipliers to map; for problems that extend a force model by columns of
    their own (the shear amplitude of :mod:`fneopt.shear`: ``D`` is the model's :func:`friction_metric` and 1
    on the extra column)."""
    D = np.asarray(D, dtype=float)
    if getattr(backend, "name", "") not in SCALED_BACKENDS or np.all(D == 1.0):
        return backend.open(problem, options)
    return ScaledSession(backend, problem, options, D)


def _row_scales(M: sp.spmatrix, D: np.ndarray) -> np.ndarray:
    """``1 / ||row of M diag(D)||`` per row (1 for zero rows)."""
    MD = sp.csr_matrix(M) @ sp.diags(D)
    norms = np.sqrt(np.asarray(MD.multiply(MD).sum(axis=1)).ravel())
    norms[norms == 0] = 1.0
    return 1.0 / norms


class ScaledSession(Session):
    """A backend session on ``model`` in ``y = x / D`` with unit rows; answers mapped back to ``x``.

    ``minimize`` takes and returns the original model's units (objective, point, multipliers, Farkas
    ray); a ``start`` outcome (the crossover's) is mapped forward. ``face`` is the inner session's:
    row and column order are unchanged by the scaling.
    """

    def __init__(self, backend: Backend, model: ForceModel, options: SolverOptions, D: np.ndarray):
        super().__init__(model, options)
        self.backend = getattr(backend, "name", "")
        self.D = np.asarray(D, dtype=float)
        self.row_eq = _row_scales(model.A_eq, self.D)
        self.row_g = _row_scales(model.G, self.D)
        cols = sp.diags(self.D)
        cones = len(model.soc_normal)
        t = float(np.min(self.D))
        problem = ConicProblem(
            A_eq=sp.csr_matrix(sp.diags(self.row_eq) @ (sp.csr_matrix(model.A_eq) @ cols)),
            b_eq=np.asarray(model.b_eq, dtype=float) * self.row_eq,
            G=sp.csr_matrix(sp.diags(self.row_g) @ (sp.csr_matrix(model.G) @ cols)),
            h=np.asarray(model.h, dtype=float) * self.row_g,
            lb=np.asarray(model.lb, dtype=float) / self.D, ub=np.asarray(model.ub, dtype=float) / self.D,
            soc_normal=np.asarray(model.soc_normal), soc_tangent=np.asarray(model.soc_tangent),
            # ||t u|| <= mu fn: the cone of y is ||u|| <= (mu / t) fn (tangential columns all carry t)
            mu=float(model.mu) / t if cones else float(model.mu),
            eq_labels=tuple(model.eq_labels), ineq_labels=tuple(getattr(model, "ineq_labels", ())))
        self.inner = backend.open(problem, options)  # type: ignore[arg-type]

    @property
    def tolerance(self) -> float:
        return self.inner.tolerance

    @property
    def gap_tolerance(self) -> float:  # type: ignore[override]
        """The inner session's (a simplex answer's multipliers must prove it optimal, here in the model's units)."""
        return self.inner.gap_tolerance

    def minimize(self, c: np.ndarray, start: Outcome | None = None) -> Outcome:
        q = np.asarray(c, dtype=float) * self.D
        out = self.inner.minimize(q) if start is None else self.inner.minimize(q, start=self._forward(start))
        return self._back(out)

    def change_coefficients(self, rows: np.ndarray, col: int, values: np.ndarray) -> None:
        """Change entries of one column of the equality rows (the model's units) in the inner session, each
        times its row's scale and the column's (the scales stay those of the first matrix: still exact)."""
        rows = np.asarray(rows, dtype=np.int64)
        self.inner.change_coefficients(rows, col, np.asarray(values, dtype=float) * self.row_eq[rows] * self.D[col])

    def face(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The inner session's optimal face (None where it has none)."""
        face = getattr(self.inner, "face", None)
        return face() if face is not None else None

    def _back(self, out: Outcome) -> Outcome:
        """An outcome in ``y`` as one in ``x``: ``x = D y``, each row's multiplier times its scale."""
        return dataclasses.replace(
            out,
            x=None if out.x is None else np.asarray(out.x, dtype=float) * self.D,
            farkas_eq=None if out.farkas_eq is None else np.asarray(out.farkas_eq, dtype=float) * self.row_eq,
            dual_eq=None if out.dual_eq is None else np.asarray(out.dual_eq, dtype=float) * self.row_eq,
            dual_ineq=None if out.dual_ineq is None else np.asarray(out.dual_ineq, dtype=float) * self.row_g)

    def _forward(self, out: Outcome) -> Outcome:
        """The inverse of :meth:`_back` (a start handed to the inner session)."""
        return dataclasses.replace(
            out,
            x=None if out.x is None else np.asarray(out.x, dtype=float) / self.D,
            farkas_eq=None if out.farkas_eq is None else np.asarray(out.farkas_eq, dtype=float) / self.row_eq,
            dual_eq=None if out.dual_eq is None else np.asarray(out.dual_eq, dtype=float) / self.row_eq,
            dual_ineq=None if out.dual_ineq is None else np.asarray(out.dual_ineq, dtype=float) / self.row_g)


__all__ = ["SCALED_BACKENDS", "ScaledSession", "friction_metric", "open_scaled", "open_session", "scaled_by"]
