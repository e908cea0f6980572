"""Export a force polytope in reduced inequality form for other samplers (hopsy, PolyRound, any LP tool).

The set is written in hull coordinates ``w`` (:mod:`fneopt.polytope`): ``A w <= b`` with
``A = G`` (dense) and ``b = h``; full-space scaled variables are ``x = shift + basis @ w`` and forces
``f = force_scale * x``. The start point is the Chebyshev centre in ``w``.

Formats:

- ``npz``: everything: ``A``, ``b``, ``basis``, ``shift``, ``start``, ``radius``, ``force_scale``,
  ``row_labels`` and, with 3D friction, the cones ``||xt0_k + Bt_k w|| <= mu (xn0_k + Bn_k w)`` as
  ``cone_Bn``, ``cone_xn0``, ``cone_Bt``, ``cone_xt0``, ``mu``.
- ``hopsy``: an npz with exactly the arguments of ``hopsy.Problem(A, b, starting_point=...)``
  (``A``, ``b``, ``starting_point``) plus ``basis`` and ``shift`` to map hopsy's draws back; linear
  constraints only (hopsy has no cones: use a pyramid, ``--cone inscribed-K``).
- ``mps``: the inequality system as a free-MPS LP with zero objective (written by HiGHS), free
  variables ``w``; linear constraints only.
"""

from __future__ import annotations

import numpy as np

from fneopt.center import chebyshev_center
from fneopt.errors import ModelError
from fneopt.model import ForceModel
from fneopt.polytope import Target, reduce

FORMATS = ("npz", "hopsy", "mps")


def export_polytope(target: Target, path: str, fmt: str = "npz", solver: str = "auto") -> dict[str, object]:
    """Write the reduced polytope of ``target`` to ``path``; returns a summary (dimension, rows, radius).

    Raises
    ------
    ModelError
        Unknown format, or cones in a format without them.
    """
    if fmt not in FORMATS:
        raise ModelError(f"format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    poly = reduce(target, solver)
    if fmt in ("hopsy", "mps") and len(poly.cones):
        raise ModelError(f"the {fmt} format takes linear constraints only; this model has {len(poly.cones)} "
                         "second-order cones (use npz, or a pyramid: --cone inscribed-8)")
    center = chebyshev_center(target, solver=solver, reduced=poly)
    scale = target.force_scale if isinstance(target, ForceModel) else 1.0
    labels = np.array([poly.form.labels[r] if r >= 0 else f"ray cone {-1 - r} normal >= 0" for r in poly.rows])
    if fmt == "npz":
        np.savez_compressed(path, A=poly.G, b=poly.h, basis=poly.basis, shift=poly.x0, start=center.w,
                            radius=np.float64(center.radius_scaled), force_scale=np.float64(scale), row_labels=labels,
                            cone_Bn=poly.Bn, cone_xn0=poly.xn0, cone_Bt=poly.Bt, cone_xt0=poly.xt0, mu=np.float64(poly.mu))
    elif fmt == "hopsy":
        np.savez_compressed(path, A=poly.G, b=poly.h, starting_point=center.w, basis=poly.basis, shift=poly.x0,
                            force_scale=np.float64(scale))
    else:
        _write_mps(poly.G, poly.h, path)
    return {"format": fmt, "out": path, "dimension": poly.dim, "rows": int(poly.G.shape[0]),
            "variables": poly.n_vars, "cones": int(len(poly.cones)), "radius_scaled": center.radius_scaled,
            "implicit_equalities": poly.implicit.count}


def _write_mps(A: np.ndarray, b: np.ndarray, path: str) -> None:
    import highspy

    from fneopt.solve.highs_backend import _new_quiet_highs

    h = _new_quiet_highs()
    m, k = A.shape
    inf = highspy.kHighsInf
    lp = highspy.HighsLp()
    lp.num_col_ = k
    lp.num_row_ = m
    lp.col_cost_ = np.zeros(k)
    lp.col_lower_ = np.full(k, -inf)
    lp.col_upper_ = np.full(k, inf)
    lp.row_lower_ = np.full(m, -inf)
    lp.row_upper_ = np.asarray(b, dtype=float)
    cols = np.asfortranarray(A)
    nz = cols != 0
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_ = np.concatenate([[0], np.cumsum(nz.sum(axis=0))]).astype(np.int32)
    lp.a_matrix_.index_ = np.concatenate([np.flatnonzero(nz[:, j]) for j in range(k)]).astype(np.int32)
    lp.a_matrix_.value_ = np.concatenate([cols[nz[:, j], j] for j in range(k)]).astype(float)
    h.passModel(lp)
    status = h.writeModel(path)
    if status == highspy.HighsStatus.kError:
        raise ModelError(f"HiGHS could not write {path}: {status}")
