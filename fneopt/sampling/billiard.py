"""Billiard walk (Gryazina and Polyak 2014) in rounded hull coordinates, for a batch of chains.

A step is one *trajectory*: from the current point, a direction uniform on the sphere (in the
rounded coordinates ``z``, ``w = T z``), a length drawn from an exponential distribution of mean
``length``, and a straight run with specular reflection at every facet met (linear rows and the
second-order cones of 3D friction). The billiard flow preserves the Lebesgue measure of the
phase space and a reversed trajectory retraces itself, so the uniform (flat) measure is invariant
for any fixed ``T`` and ``length``; a trajectory with more than ``max_reflections`` reflections is
rejected (the chain stays), which keeps that property (volesti does the same).

Unlike hit-and-run the walk is not diffusive: one trajectory of about the set's diameter crosses
the set, so an effective sample costs a few trajectories rather than ~dim^2 chords. Per
reflection the row products ``G v`` are updated from the precomputed Gram matrix of the unit rows
(``G G^T``: O(rows) per reflection, as volesti's accelerated billiard walk), and the slacks are
recomputed from ``z`` at the start of every trajectory (O(rows x dim), one pass), so rounding
errors never accumulate beyond one trajectory. The Gram matrix is (rows + 3 cones)^2 doubles
(its off-diagonal block stored both ways, for contiguous reads):
:data:`GRAM_LIMIT_BYTES` bounds it.

The compiled kernel is :func:`~fneopt.sampling.kernels.billiard_chain`; chains are split into
groups walked in their own threads (GIL-free), each chain with its own random numbers, so the
draws do not depend on the number of threads.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fneopt.errors import ModelError
from fneopt.polytope import ReducedPolytope
from fneopt.sampling.hit_and_run import _pool, default_threads

#: largest Gram matrix (bytes) the walk builds; beyond it the sampler uses hit-and-run
GRAM_LIMIT_BYTES = 4.0e9
#: a trajectory with more reflections than this times the dimension is rejected
REFLECTIONS_PER_DIM = 50
#: random numbers drawn per block: at most this many doubles of directions (bounds memory)
BLOCK_DOUBLES = 2 ** 21


def gram_bytes(poly: ReducedPolytope) -> float:
    """Bytes of the Gram matrix the billiard walk needs on ``poly``."""
    rows = poly.G.shape[0] + 3 * len(poly.cones)
    return 8.0 * rows * rows


@dataclass
class BilliardState:
    """Current points of a batch of chains (mutable): hull coordinates ``w`` (C, dim) and counters.

    ``counts`` holds, per chain, ``[trajectories, reflections, rejected]``.
    """

    w: np.ndarray
    counts: np.ndarray
    steps: int = 0


class BilliardWalk:
    """Billiard walk on a :class:`~fneopt.polytope.ReducedPolytope` with a fixed transform ``T``.

    Parameters
    ----------
    poly
        The set in hull coordinates ``w``.
    transform
        ``T`` (dim x dim, invertible): the walk is isotropic in ``z = T^-1 w``. Default identity.
    length
        Mean trajectory length in ``z`` (the set's diameter there is a good choice).
    threads
        Threads (chain groups); default :func:`~fneopt.sampling.hit_and_run.default_threads`.
    max_reflections
        Reflections after which a trajectory is rejected; default ``REFLECTIONS_PER_DIM * dim``.

    Raises
    ------
    ModelError
        A zero-dimensional set, a bad transform or length, or a Gram matrix above
        :data:`GRAM_LIMIT_BYTES`.
    """

    def __init__(self, poly: ReducedPolytope, transform: np.ndarray | None = None, length: float = 1.0,
                 threads: int | None = None, max_reflections: int | None = None):
        k = poly.dim
        if k == 0:
            raise ModelError("the feasible set is a single point (dimension 0): there is nothing to sample")
        if not (np.isfinite(length) and length > 0):
            raise ModelError(f"the billiard length must be positive and finite, got {length}")
        if gram_bytes(poly) > GRAM_LIMIT_BYTES:
            raise ModelError(f"the billiard walk's Gram matrix needs {gram_bytes(poly) / 1e9:.1f} GB "
                             f"(limit {GRAM_LIMIT_BYTES / 1e9:g} GB)")
        T = np.eye(k) if transform is None else np.asarray(transform, dtype=float)
        if T.shape != (k, k):
            raise ModelError(f"transform must be {k} x {k}, got {T.shape}")
        self.poly = poly
        self.T = T
        self.length = float(length)
        self.threads = max(1, int(threads)) if threads else default_threads()
        self.max_reflections = int(max_reflections) if max_reflections else REFLECTIONS_PER_DIM * k
        Gz = poly.G @ T
        norms = np.linalg.norm(Gz, axis=1)
        if np.any(norms <= 0):
            raise ModelError("a constraint row is constant on the hull")
        self.Gz = np.ascontiguousarray(Gz / norms[:, None])
        self.hz = np.ascontiguousarray(poly.h / norms)
        K = len(poly.cones)
        if K:
            Cw = np.concatenate([poly.Bn[:, None, :], poly.Bt], axis=1).reshape(3 * K, k)   # (3K, dim)
            y0 = np.column_stack([poly.xn0, poly.xt0]).reshape(-1)
        else:
            Cw = np.zeros((0, k))
            y0 = np.zeros(0)
        self.Cz = np.ascontiguousarray(Cw @ T)
        self.y0 = np.ascontiguousarray(y0)
        self.GG = np.ascontiguousarray(self.Gz @ self.Gz.T)
        self.GC = np.ascontiguousarray(self.Gz @ self.Cz.T)
        self.CG = np.ascontiguousarray(self.GC.T)
        self.CC = np.ascontiguousarray(self.Cz @ self.Cz.T)
        self._Tinv = np.linalg.inv(T)

    def start(self, w: np.ndarray) -> BilliardState:
        """A state at points ``w`` (C, dim), each strictly inside.

        Raises
        ------
        ModelError
            A start point is not strictly inside the set.
        """
        w = np.ascontiguousarray(np.atleast_2d(np.asarray(w, dtype=float)).copy())
        if np.any(self.poly.linear_slack(w) <= 0) or (len(self.poly.cones) and np.any(self.poly.cone_slack(w) <= 0)):
            raise ModelError("a start point is not strictly inside the feasible set")
        return BilliardState(w, np.zeros((w.shape[0], 3), dtype=np.int64))

    def run(self, state: BilliardState, n_steps: int, record_every: int, rng: np.random.Generator,
            callback: Callable[[int], None] | None = None) -> np.ndarray:
        """Advance every chain ``n_steps`` trajectories, recording ``w`` after every ``record_every``-th.

        Returns
        -------
        ndarray
            Recorded points, (C, n_steps // record_every, dim).
        """
        from fneopt.sampling.kernels import billiard_chain

        C, k = state.w.shape
        n_rec = n_steps // record_every
        out_z = np.empty((C, n_rec, k))
        z = np.ascontiguousarray(state.w @ self._Tinv.T)
        block_steps = max(record_every, (BLOCK_DOUBLES // max(C * k, 1)) // record_every * record_every)
        groups = min(self.threads, C)
        rec = np.zeros(C, dtype=np.int64)
        done = 0
        while done < n_steps:
            block = min(block_steps, n_steps - done)
            dirs = rng.standard_normal((C, block, k))
            lengths = -self.length * np.log1p(-rng.random((C, block)))

            def walk(c: int, dirs=dirs, lengths=lengths) -> None:
                _, rec[c] = billiard_chain(z[c], self.Gz, self.hz, self.GG, self.Cz, self.y0, self.GC, self.CG, self.CC,
                                           float(self.poly.mu), lengths[c], dirs[c], self.max_reflections,
                                           record_every, out_z[c], rec[c], state.counts[c])

            if groups == 1:
                for c in range(C):
                    walk(c)
            else:
                list(_pool(groups).map(walk, range(C)))
            done += block
            state.steps += block
            if callback is not None:
                callback(done)
        state.w[...] = z @ self.T.T
        if not np.all(np.isfinite(state.w)):
            raise ModelError("a billiard trajectory left every bound: the feasible set is unbounded")
        return out_z @ self.T.T

    def reflections_per_trajectory(self, state: BilliardState) -> float:
        """Mean reflections per trajectory so far, over every chain."""
        traj = int(state.counts[:, 0].sum())
        return float(state.counts[:, 1].sum()) / traj if traj else float("nan")
