"""Rescaled copies of a conic problem, and a plain feasibility check of one.

Rescaling changes no feasible set, only what the solvers' tolerances mean: a problem in
``y = x / D`` with every row of unit norm puts a thin slab (a Coulomb row ``ft - mu fn <= 0`` is
~``mu fn`` wide) on the scale of the other rows when ``D = mu`` on the tangential forces
(:mod:`fneopt.polytope`, :mod:`fneopt.center`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp

from fneopt.errors import FneoptError
from fneopt.solve.problem import ConicProblem
from fneopt.solve.status import Status


def unit_rows(M: sp.spmatrix, rhs: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """Rows of ``M x <= rhs`` (or ``= rhs``) divided by their Euclidean norms; zero rows are left as they are."""
    M = sp.csr_matrix(M)
    norms = np.sqrt(np.asarray(M.multiply(M).sum(axis=1)).ravel())
    norms[norms == 0] = 1.0
    return sp.csr_matrix(sp.diags(1.0 / norms) @ M), np.asarray(rhs, dtype=float) / norms


def column_scaled(problem: ConicProblem, D: np.ndarray, mu: float) -> ConicProblem:
    """``problem`` in ``y = x / D`` (``D > 0``, one entry per variable) with every row of unit norm.

    The cones ``||x_t|| <= mu x_n`` become ``||y_t|| <= mu' y_n``: ``mu`` is that ``mu'`` (the caller
    knows how ``D`` treats the cone's variables). ``D`` all ones returns ``problem`` itself.
    """
    D = np.asarray(D, dtype=float)
    if np.all(D == 1.0):
        return problem
    cols = sp.diags(D)
    A, b = unit_rows(sp.csr_matrix(problem.A_eq) @ cols, problem.b_eq)
    G, h = unit_rows(sp.csr_matrix(problem.G) @ cols, problem.h)
    return dataclasses.replace(problem, A_eq=A, b_eq=b, G=G, h=h, lb=problem.lb / D, ub=problem.ub / D, mu=mu)


def proven_empty(problem: ConicProblem) -> tuple[str, ...] | None:
    """The equality rows a Farkas certificate weighs most (up to 3) if a feasibility solve proves ``problem`` empty.

    HiGHS for LPs (its Farkas ray names the rows), Clarabel with cones (no rows). ``None`` when the
    solve does not prove the set empty (feasible, or the solve itself failed).
    """
    from fneopt.solve import get_backend

    backend = get_backend("clarabel" if problem.has_cones else "highs", problem)
    try:
        outcome = backend.open(problem, None).minimize(np.zeros(problem.lb.size))  # type: ignore[arg-type]
    except FneoptError:
        return None
    if outcome.status is not Status.INFEASIBLE:
        return None
    weight = None if outcome.farkas_eq is None else np.abs(np.asarray(outcome.farkas_eq, dtype=float))
    if weight is None or len(weight) != len(problem.eq_labels) or not weight.max(initial=0) > 0:
        return ()
    top = np.argsort(-weight)[:3]
    return tuple(problem.eq_labels[k] for k in top if weight[k] > 1e-9 * weight.max())
