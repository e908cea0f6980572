"""The size of the force space: N_w by rank and by counting, and implicit equalities.

- ``n_w`` = number of force variables - rank(equality rows), the dimension of the affine hull of
  the balance conditions (the polytope itself is thinner where inequalities are implicit
  equalities).
- ``n_w_counting`` = (1/2) (z - z_iso) d_f N with d_f = 1 frictionless and d frictional, over the
  N non-rattler free grains.
- implicit zeros: contacts whose normal force is 0 in every balanced network, found with one
  optimisation over the homogenised feasible set (maximise the total slack of every inequality,
  each capped at 1): a contact whose ``fn >= 0`` row has no slack at the optimum can carry no
  force (the feasible set is convex, so one point with the largest support suffices).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from fneopt.errors import require_model
from fneopt.model import ForceModel
from fneopt.polytope import find_implicit_equalities, hull_equalities, linear_form, zero_force_contacts

#: largest rows x columns for the dense rank-revealing QR (about 400 MB of float64)
DENSE_RANK_LIMIT = 5e7


@dataclass(frozen=True)
class ForceSpace:
    """Figures of the force space of a model (see the module docstring)."""

    grains: int
    contacts: int
    load_bearing_grains: int
    load_bearing_contacts: int
    z: float
    z_iso: float
    rattlers: int
    n_w: int | None
    n_w_method: str
    n_w_counting: float
    implicit_zero_contacts: tuple[int, ...]
    variables: int
    equality_rows: int
    rank: int | None
    #: dimension of the polytope itself: N_w less the rank the implicit equalities add (None: rank skipped)
    dimension: int | None = None
    #: inequalities (and cones) that hold with equality on the whole set
    n_implicit_equalities: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {
            "grains": self.grains,
            "contacts": self.contacts,
            "load_bearing_grains": self.load_bearing_grains,
            "load_bearing_contacts": self.load_bearing_contacts,
            "z": self.z,
            "z_iso": self.z_iso,
            "rattlers": self.rattlers,
            "n_w": self.n_w,
            "n_w_method": self.n_w_method,
            "n_w_counting": self.n_w_counting,
            "implicit_zero_contacts": [int(c) for c in self.implicit_zero_contacts],
            "n_implicit_zero_contacts": len(self.implicit_zero_contacts),
            "variables": self.variables,
            "equality_rows": self.equality_rows,
            "rank": self.rank,
            "dimension": self.dimension,
            "n_implicit_equalities": self.n_implicit_equalities,
        }


def matrix_rank(A: sp.spmatrix, limit: float = DENSE_RANK_LIMIT) -> tuple[int | None, str]:
    """Numerical rank by QR with column pivoting (tolerance max(shape) * eps * |R_00|).

    Returns ``(None, reason)`` when the matrix exceeds ``limit`` entries: a dense factorisation
    would not fit this machine comfortably.
    """
    rows, cols = A.shape
    if rows == 0 or cols == 0:
        return 0, "qr"
    if rows * cols > limit:
        return None, f"skipped: {rows} x {cols} exceeds the dense QR limit {limit:.0e}"
    dense = A.T.toarray() if rows < cols else A.toarray()
    r = scipy.linalg.qr(dense, mode="r", pivoting=True, check_finite=False)[0]
    diag = np.abs(np.diag(r))
    if diag.size == 0 or diag[0] == 0:
        return 0, "qr"
    tol = max(dense.shape) * np.finfo(float).eps * diag[0]
    return int(np.sum(diag > tol)), "qr"


def implicit_zero_contacts(model: ForceModel) -> tuple[int, ...]:
    """Input ids of contacts whose normal force vanishes in every balanced network.

    One optimisation finds every implicit equality of the model
    (:func:`fneopt.polytope.find_implicit_equalities`); the contacts are those whose
    ``fn >= 0`` row or Coulomb-cone apex is one.
    """
    if model.n_contacts == 0:
        return ()
    form = linear_form(model)
    return zero_force_contacts(model, form, find_implicit_equalities(form))


def force_space(model: ForceModel, implicit: bool = True, solver: str = "auto") -> ForceSpace:
    """N_w (by rank and by counting), z, rattlers and implicit zero contacts of ``model``.

    Parameters
    ----------
    model
        The force model.
    implicit
        Find the implicit equalities (one optimisation); ``False`` skips them.
    solver
        Backend of that optimisation (``auto``: Clarabel, HiGHS where it stops short,
        :func:`fneopt.polytope.find_implicit_equalities`; an LP-only backend refuses cones).

    Returns
    -------
    ForceSpace
        Counts of the network and the model, ``n_w`` (None where the rank is skipped), the
        contacts that can only carry zero force (input contact ids; empty with ``implicit=False``)
        and the polytope's own dimension (``n_w`` less what its implicit equalities remove: the
        dimension ``center`` and ``sample`` work in).

    Raises
    ------
    NotAModelError
        ``model`` is a Network (build the model first).
    """
    require_model(model, "force_space")
    net = model.network
    free = ~net.fixed
    rank, method = matrix_rank(model.A_eq)
    # the structurally redundant rows were dropped while building: they do not lower the rank
    n_w = None if rank is None else model.n_vars - rank
    z = net.coordination()
    frictional = model.frictional
    z_iso = net.z_iso(frictional)
    n_free = int(np.sum(free & (net.contacts_per_grain() > 0)))
    d_f = net.dim if frictional else 1
    counting = 0.5 * (z - z_iso) * d_f * n_free
    zeros: tuple[int, ...] = ()
    dimension, n_implicit = n_w, 0
    if implicit and model.n_contacts:
        form = linear_form(model)
        imp = find_implicit_equalities(form, solver)
        zeros = zero_force_contacts(model, form, imp)
        n_implicit = imp.count
        if n_w is not None:
            hull_rank, _ = matrix_rank(hull_equalities(form, imp).A_hull) if imp.count else (rank, "qr")
            dimension = None if hull_rank is None else model.n_vars - hull_rank
    return ForceSpace(
        grains=model.input_grains,
        contacts=model.input_contacts,
        load_bearing_grains=n_free,
        load_bearing_contacts=net.n_contacts,
        z=z,
        z_iso=z_iso,
        rattlers=len(model.prune_report.grains),
        n_w=n_w,
        n_w_method=method,
        n_w_counting=float(counting),
        implicit_zero_contacts=zeros,
        variables=model.n_vars,
        equality_rows=int(model.A_eq.shape[0]),
        rank=rank,
        dimension=dimension,
        n_implicit_equalities=n_implicit,
    )
