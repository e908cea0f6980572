"""Coordinate hit-and-run along the axes of a local basis (:mod:`~fneopt.sampling.local_basis`).

Axis ``j`` of ``w`` is one local self-stress state: a step moves ``w_j`` alone and touches only the
rows and cones that state touches, so it costs O(support) instead of O(rows) (the compiled kernel
:func:`~fneopt.sampling.kernels.sparse_coordinate_block`). Axes are visited cyclically, as in
:class:`~fneopt.sampling.hit_and_run.HitAndRun`; each coordinate update leaves the uniform measure
invariant, and so does their composition. Chains are split into groups walked by the GIL-free kernel
in their own threads; a chain's arithmetic and random numbers are its own, so the chains do not
depend on the number of threads.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from fneopt.errors import ModelError
from fneopt.sampling.hit_and_run import BLOCK_STEPS, WalkState, _pool, default_threads
from fneopt.sampling.local_basis import LocalPolytope

#: sweeps (``dim`` steps) between recomputations of the slacks from ``w``: an update adds ~1e-16
#: relative error per touched row, and a recomputation costs about one sweep
REFRESH_SWEEPS = 8


class SparseHitAndRun:
    """Coordinate hit-and-run on a :class:`~fneopt.sampling.local_basis.LocalPolytope`.

    Parameters
    ----------
    poly
        The set in local coordinates.
    refresh
        Recompute slacks from ``w`` every this many steps (default ``REFRESH_SWEEPS * dim``).
    threads
        Threads (chain groups); default :func:`~fneopt.sampling.hit_and_run.default_threads`.
    """

    def __init__(self, poly: LocalPolytope, refresh: int | None = None, threads: int | None = None,
                 reflect: int = 0):
        self.reflect = int(reflect)
        k = poly.dim
        if k == 0:
            raise ModelError("the feasible set is a single point (dimension 0): there is nothing to sample")
        self.poly = poly
        self.threads = max(1, int(threads)) if threads else default_threads()
        self.refresh = int(refresh) if refresh else max(REFRESH_SWEEPS * k, 64)
        Gc = poly.G.tocsc()
        Gc.sort_indices()
        self.col = (Gc.indptr.astype(np.int64), Gc.indices.astype(np.int64), Gc.data.astype(float))
        Gr = poly.G.tocsr()
        self.row = (Gr.indptr.astype(np.int64), Gr.indices.astype(np.int64), Gr.data.astype(float))
        K = len(poly.cones)
        Cr = poly.C.tocsr()
        self.cy = (Cr.indptr.astype(np.int64), Cr.indices.astype(np.int64), Cr.data.astype(float))
        self.cone = _cone_axes(poly.C, K)
        self.K = K

    def start(self, w: np.ndarray) -> WalkState:
        """A state at points ``w`` (C, dim), each strictly inside.

        Raises
        ------
        ModelError
            A start point is not strictly inside.
        """
        w = np.ascontiguousarray(np.atleast_2d(np.asarray(w, dtype=float)).copy())
        C = w.shape[0]
        state = WalkState(w, np.empty((C, self.poly.G.shape[0])), np.empty((C, self.K, 3)), np.empty((C, 0)))
        self._recompute(state)
        if np.any(state.s <= 0) or (self.K and np.any(self.poly.cone_slack(w) <= 0)):
            raise ModelError("a start point is not strictly inside the feasible set")
        return state

    def _recompute(self, state: WalkState) -> None:
        p = self.poly
        state.s[...] = p.linear_slack(state.w)
        np.maximum(state.s, 0.0, out=state.s)
        if self.K:
            state.y[...] = (p.y0[:, None] + p.C @ state.w.T).T.reshape(-1, self.K, 3)

    def run(self, state: WalkState, n_steps: int, record_every: int, rng: np.random.Generator,
            callback: Callable[[int], None] | None = None) -> np.ndarray:
        """Advance every chain ``n_steps`` steps, recording ``w`` after every ``record_every``-th.

        Returns
        -------
        ndarray
            Recorded points, (C, n_steps // record_every, dim).
        """
        from fneopt.sampling.kernels import UNBOUNDED, sparse_coordinate_block

        C, k = state.w.shape
        out = np.empty((C, n_steps // record_every, k))
        rec = 0
        done = 0
        groups = min(self.threads, C)
        cuts = np.linspace(0, C, groups + 1).round().astype(int)
        p = self.poly
        while done < n_steps:
            block = min(BLOCK_STEPS, n_steps - done)
            u = rng.random((block, C))

            def walk(a: int, b: int, u=u, done=done, rec=rec) -> tuple[int, int]:
                return sparse_coordinate_block(state.w[a:b], state.s[a:b], state.y[a:b], *self.col, *self.cone,
                                               *self.row, p.h, p.y0, *self.cy, float(p.mu),
                                               np.ascontiguousarray(u[:, a:b]), state.steps, self.refresh, done,
                                               record_every, out[a:b], rec, self.reflect)

            results = [walk(0, C)] if groups == 1 else list(_pool(groups).map(walk, cuts[:-1], cuts[1:]))
            if any(status == UNBOUNDED for status, _ in results):
                raise ModelError("a chain left every bound: the feasible set is unbounded in some direction")
            rec = int(results[0][1])
            state.steps += block
            done += block
            if callback is not None:
                callback(done)
        self._recompute(state)
        return out


def _cone_axes(C: sp.spmatrix, K: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per axis, the cones it moves and their directions ``(e, b1, b2)``: CSC-like ``(ptr, cone, dir)``."""
    k = C.shape[1]
    if K == 0:
        return np.zeros(k + 1, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros((0, 3))
    coo = C.tocoo()
    cone = coo.row // 3
    key = coo.col.astype(np.int64) * K + cone
    keys, inverse = np.unique(key, return_inverse=True)
    direction = np.zeros((keys.size, 3))
    np.add.at(direction, (inverse, coo.row % 3), coo.data)
    axis = keys // K
    ptr = np.zeros(k + 1, dtype=np.int64)
    np.add.at(ptr, axis + 1, 1)
    return np.cumsum(ptr), (keys % K).astype(np.int64), direction
