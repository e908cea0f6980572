"""Hit-and-run in hull coordinates, for a batch of chains at once.

Each step picks a direction ``v`` (in the rounded coordinates ``z``, ``w = w_c + T z``), finds the
chord ``{w + t T v}`` inside the set and jumps to a uniform point on it, which leaves the uniform
(flat) measure invariant. Directions:

- ``coordinate``: the axes of ``z`` in a fixed cyclic order (systematic-scan Gibbs sampling; every
  coordinate update keeps the uniform measure, so their composition does too); all chains share
  the axis of a step, so its column data is used once for the whole batch;
- ``random``: an isotropic random unit vector in ``z`` per chain and step.

The slack ``s = h - G w`` of the linear rows is kept per chain and updated incrementally,
``s -= t (G T v)`` (one BLAS rank-1 update for the batch): a coordinate step costs O(rows) per
chain (the column ``G T e_j`` is precomputed), a random direction O(rows x dim). The chord ends
along an axis are ``1 / max_i q_i`` and ``1 / min_i q_i`` with ``q_i = D_i / s_i`` (one division
and two reductions, no masks). For the cones the walk keeps ``y = (x_n, x_t)`` and
``q = mu^2 x_n^2 - |x_t|^2`` per chain and cone; along ``y + t E`` the cone holds where

    qa t^2 + 2 qb t + q >= 0,   qa = E^T M E,  qb = y^T M E,  M = diag(mu^2, -1, -1),

on the branch with ``x_n >= 0``: between the roots when ``qa < 0``, from the larger root on
(``e > 0``) or up to the smaller (``e < 0``) when the line runs into the double cone (``qa > 0``).
For coordinate directions ``qa`` and the case of every cone are precomputed per axis, and ``q``
is updated exactly, ``q += t (2 qb + t qa)``. Everything is recomputed from ``w`` every
``refresh`` steps so that rounding errors do not accumulate.

Engines: coordinate steps run in the compiled kernel of :mod:`~fneopt.sampling.kernels`
(``numba``, the default: one call per block of steps for every chain) or in the numpy code
below (``numpy``: one vectorised step of the whole batch per Python iteration, kept as the
readable reference the kernel is tested against). Random directions always use numpy (a step
costs O(rows x dim) anyway, which BLAS does well for a batch).
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy.linalg.blas import dger as _dger

from fneopt.errors import ModelError
from fneopt.polytope import ReducedPolytope
from fneopt.solve.base import available_cores as default_threads

DIRECTIONS = ("coordinate", "random")
_POOLS: dict[int, ThreadPoolExecutor] = {}


def _pool(n: int) -> ThreadPoolExecutor:
    """A process-wide pool of ``n`` threads for the compiled kernel (created once)."""
    if n not in _POOLS:
        _POOLS[n] = ThreadPoolExecutor(max_workers=n, thread_name_prefix="fneopt-walk")
    return _POOLS[n]

ENGINES = ("numba", "numpy")
#: steps drawn per block of random numbers (bounds memory: block x chains x dim for random directions)
BLOCK_STEPS = 4096
#: 1 / _TINY bounds a chord that no linear row bounds (cones may still); |w| beyond _UNBOUNDED means unbounded
_TINY = 1e-300
_UNBOUNDED = 1e100


@dataclass
class WalkState:
    """Current points of a batch of chains (mutable).

    Attributes
    ----------
    w
        Hull coordinates, shape (C, dim).
    s
        Linear slacks ``h - G w``, shape (C, rows).
    y
        Cone variables ``(x_n, x_t1, x_t2)`` at the current points, shape (C, K, 3).
    q
        ``mu^2 x_n^2 - |x_t|^2`` per cone (>= 0 inside), shape (C, K).
    steps
        Steps taken so far (drives the coordinate cycle and the refresh).
    """

    w: np.ndarray
    s: np.ndarray
    y: np.ndarray
    q: np.ndarray
    steps: int = 0

    @property
    def xn(self) -> np.ndarray:
        return self.y[..., 0]

    @property
    def xt(self) -> np.ndarray:
        return self.y[..., 1:]


class HitAndRun:
    """Hit-and-run on a :class:`ReducedPolytope` with a fixed linear transform ``T`` (rounding).

    Parameters
    ----------
    poly
        The set, in hull coordinates.
    transform
        ``T`` (dim x dim, invertible): directions are ``T v`` for ``v`` an axis or a random unit
        vector. The uniform measure is invariant under any fixed ``T``; a ``T`` close to the
        Cholesky factor of the set's covariance makes the walk mix faster (rounding).
    direction
        ``coordinate`` or ``random``.
    refresh
        Recompute slacks from ``w`` every this many steps (default: ``max(dim, 64)``).
    engine
        ``numba`` (compiled coordinate steps) or ``numpy`` (module docstring); random directions
        use numpy either way.
    threads
        Threads of the compiled engine: the chains are split into this many groups, each walked
        by the (GIL-free) kernel in its own thread. Default :func:`default_threads`. The chains
        do not depend on it (each chain's arithmetic and random numbers are its own).
    """

    def __init__(self, poly: ReducedPolytope, transform: np.ndarray | None = None, direction: str = "coordinate",
                 refresh: int | None = None, engine: str = "numba", threads: int | None = None):
        if direction not in DIRECTIONS:
            raise ModelError(f"direction must be one of {', '.join(DIRECTIONS)}, got {direction!r}")
        if engine not in ENGINES:
            raise ModelError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
        self.engine = engine
        self.threads = max(1, int(threads)) if threads else default_threads()
        self.poly = poly
        k = poly.dim
        if k == 0:
            raise ModelError("the feasible set is a single point (dimension 0): there is nothing to sample")
        T = np.eye(k) if transform is None else np.asarray(transform, dtype=float)
        if T.shape != (k, k):
            raise ModelError(f"transform must be {k} x {k}, got {T.shape}")
        self.T = T
        self.direction = direction
        self.refresh = int(refresh) if refresh else max(k, 64)
        # column data per axis j of z: w-direction T e_j, slack direction G T e_j, cone directions
        self.Tt = np.ascontiguousarray(T.T)                       # (k, k): row j = T e_j
        self.D = np.ascontiguousarray((poly.G @ T).T)             # (k, m)
        self.Dn = np.ascontiguousarray((poly.Bn @ T).T)           # (k, K)
        self.Dt = np.ascontiguousarray(np.einsum("kad,dj->jka", poly.Bt, T))  # (k, K, 2)
        self.has_cones = len(poly.cones) > 0
        # per axis j and cone: direction E = (e, b1, b2), M E with M = diag(mu^2, -1, -1), and E^T M E
        mu2 = poly.mu ** 2
        self.E = np.ascontiguousarray(np.concatenate([self.Dn[:, :, None], self.Dt], axis=2))   # (k, K, 3)
        self.ME = self.E * np.array([mu2, -1.0, -1.0])
        self.qa = np.einsum("jka,jka->jk", self.E, self.ME)                                   # (k, K)
        scale = np.einsum("jka,jka->jk", self.E, self.E * np.array([mu2, 1.0, 1.0]))
        flat = np.abs(self.qa) <= 1e-12 * scale
        untouched = scale == 0
        self.flat_axis = np.any(flat & ~untouched, axis=1)      # axes needing the general chord
        inside = self.qa > 0                                    # the line runs into the double cone
        e_pos = self.Dn > 0
        # lower end: the smaller root (bounded case), the larger (inside, e > 0), else -inf; upper alike
        self.lo_small = ~inside & ~untouched
        self.lo_big = inside & e_pos
        self.hi_big = ~inside & ~untouched
        self.hi_small = inside & ~e_pos
        with np.errstate(divide="ignore"):
            self.inv_qa = np.where(untouched | flat, 0.0, 1.0 / np.where(self.qa != 0, self.qa, 1.0))

    # ------------------------------------------------------------------ state
    def start(self, w: np.ndarray) -> WalkState:
        """A state at reduced points ``w`` (C, dim); every point must be strictly inside.

        Raises
        ------
        ModelError
            A start point is not strictly inside the set.
        """
        w = np.ascontiguousarray(np.atleast_2d(np.asarray(w, dtype=float)).copy())
        C, K = w.shape[0], len(self.poly.cones)
        state = WalkState(w, np.empty((C, self.poly.G.shape[0])), np.empty((C, K, 3)), np.empty((C, K)))
        self._recompute(state)
        if np.any(state.s <= 0) or (self.has_cones and np.any(self.poly.mu * state.xn - np.linalg.norm(state.xt, axis=2) <= 0)):
            raise ModelError("a start point is not strictly inside the feasible set")
        return state

    def _recompute(self, state: WalkState) -> None:
        p = self.poly
        if not np.all(np.isfinite(state.w)) or np.max(np.abs(state.w), initial=0.0) > _UNBOUNDED:
            raise ModelError("a chain left every bound: the feasible set is unbounded in some direction")
        state.s[...] = p.h - state.w @ p.G.T
        np.maximum(state.s, 0.0, out=state.s)
        if self.has_cones:
            state.y[..., 0] = p.xn0 + state.w @ p.Bn.T
            state.y[..., 1:] = p.xt0 + np.einsum("cd,kad->cka", state.w, p.Bt)
            yn = state.y[..., 0]
            state.q[...] = p.mu ** 2 * yn * yn - np.sum(state.y[..., 1:] ** 2, axis=2)
            np.maximum(state.q, 0.0, out=state.q)

    # ------------------------------------------------------------------ walking
    def run(self, state: WalkState, n_steps: int, record_every: int, rng: np.random.Generator,
            callback: Callable[[int], None] | None = None) -> np.ndarray:
        """Advance every chain ``n_steps`` steps; record ``w`` after every ``record_every``-th step.

        ``callback(steps_done)`` is called after every block of :data:`BLOCK_STEPS` steps (progress).

        Returns
        -------
        ndarray
            Recorded points, shape (C, n_steps // record_every, dim).
        """
        C, k = state.w.shape
        n_rec = n_steps // record_every
        out = np.empty((C, n_rec, k))
        rec = 0
        done = 0
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            while done < n_steps:
                block = min(BLOCK_STEPS, n_steps - done)
                u = rng.random((block, C))
                if self.direction == "random":
                    dirs = rng.standard_normal((block, C, k))
                    dirs /= np.linalg.norm(dirs, axis=2, keepdims=True)
                    for b in range(block):
                        self._random_step(state, u[b], dirs[b])
                        state.steps += 1
                        if state.steps % self.refresh == 0:
                            self._recompute(state)
                        if (done + b + 1) % record_every == 0 and rec < n_rec:
                            out[:, rec] = state.w
                            rec += 1
                elif self.engine == "numba":
                    rec = self._compiled_block(state, u, done, record_every, out, rec)
                else:
                    rec = self._coordinate_block(state, u, done, record_every, out, rec)
                done += block
                if callback is not None:
                    callback(done)
        self._recompute(state)
        return out

    def _compiled_block(self, state: WalkState, u: np.ndarray, done: int, record_every: int, out: np.ndarray,
                        rec: int) -> int:
        """``len(u)`` coordinate steps of every chain in the compiled kernel (chain groups in threads)."""
        from fneopt.sampling.kernels import UNBOUNDED, coordinate_block

        p = self.poly
        C = state.w.shape[0]
        groups = min(self.threads, C)
        cuts = np.linspace(0, C, groups + 1).round().astype(int)

        def walk(a: int, b: int) -> tuple[int, int]:
            return coordinate_block(state.w[a:b], state.s[a:b], state.y[a:b], self.Tt, self.D, self.E, p.G, p.h,
                                    p.xn0, p.Bn, p.xt0, p.Bt, float(p.mu), np.ascontiguousarray(u[:, a:b]),
                                    state.steps, self.refresh, done, record_every, out[a:b], rec)

        if groups == 1:
            results = [walk(0, C)]
        else:
            results = list(_pool(groups).map(walk, cuts[:-1], cuts[1:]))
        if any(status == UNBOUNDED for status, _ in results):
            raise ModelError("a chain left every bound: the feasible set is unbounded in some direction")
        state.steps += u.shape[0]
        return int(results[0][1])

    def _coordinate_block(self, state: WalkState, u: np.ndarray, done: int, record_every: int, out: np.ndarray,
                          rec: int) -> int:
        """``len(u)`` coordinate steps of every chain (the hot loop: locals only, in-place BLAS updates)."""
        k = self.poly.dim
        C = state.w.shape[0]
        s, w = state.s, state.w                       # C-ordered (C, m), (C, k)
        sT, wT = s.T, w.T                              # Fortran views: dger updates them in place
        D, Tt = self.D, self.Tt
        buf = np.empty((C, s.shape[1]))
        n_rec = out.shape[1]
        refresh = self.refresh
        cones = self.has_cones
        steps = state.steps
        fmax, fmin, divide = np.fmax.reduce, np.fmin.reduce, np.divide
        v = 1.0 - u
        for b in range(u.shape[0]):
            j = steps % k
            # chord ends: q_i = D_i / s_i; the upper end is 1 / max_i q_i (rows with D_i > 0), the lower
            # 1 / min_i q_i (rows with D_i < 0); q_i = 0 rows do not bound, and 0/0 = nan is ignored by fmax/fmin
            divide(D[j], s, out=buf)
            qmax = fmax(buf, axis=1, initial=_TINY)
            qmin = fmin(buf, axis=1, initial=-_TINY)
            if not cones:
                # t = lo + (hi - lo) u = u / qmax + (1 - u) / qmin
                t = divide(u[b], qmax) + divide(v[b], qmin)
            else:
                hi = 1.0 / qmax
                lo = 1.0 / qmin
                if self.flat_axis[j]:
                    lo, hi = self._cone_chord(state, self.Dn[j], self.Dt[j], lo, hi)
                    qb = np.einsum("cka,ka->ck", state.y, self.ME[j])
                else:
                    lo, hi, qb = self._cone_chord_axis(state, j, lo, hi)
                t = lo + (hi - lo) * u[b]
            _dger(1.0, Tt[j], t, a=wT, overwrite_a=1)
            _dger(-1.0, D[j], t, a=sT, overwrite_a=1)
            if cones:
                # q(t) = q + 2 t qb + t^2 qa exactly; y += t E
                state.q += t[:, None] * (2.0 * qb + t[:, None] * self.qa[j])
                _dger(1.0, self.E[j].ravel(), t, a=state.y.reshape(C, -1).T, overwrite_a=1)
            steps += 1
            if steps % refresh == 0:
                state.steps = steps
                self._recompute(state)
            if (done + b + 1) % record_every == 0 and rec < n_rec:
                out[:, rec] = w
                rec += 1
        state.steps = steps
        return rec

    def _random_step(self, state: WalkState, u: np.ndarray, v: np.ndarray) -> None:
        s = state.s
        d = v @ self.D                                    # (C, m)
        ratio = s / d
        hi = np.fmin.reduce(np.where(d > 0, ratio, np.inf), axis=1)
        lo = np.fmax.reduce(np.where(d < 0, ratio, -np.inf), axis=1)
        if self.has_cones:
            e = v @ self.Dn                               # (C, K)
            b = np.einsum("cj,jka->cka", v, self.Dt)      # (C, K, 2)
            lo, hi = self._cone_chord(state, e, b, lo, hi)
        t = lo + (hi - lo) * u
        t = np.where(hi > lo, t, 0.0)
        state.w += t[:, None] * (v @ self.Tt)
        s -= t[:, None] * d
        if self.has_cones:
            state.y[..., 0] += t[:, None] * e
            state.y[..., 1:] += t[:, None, None] * b
            yn = state.y[..., 0]
            state.q[...] = self.poly.mu ** 2 * yn * yn - np.sum(state.y[..., 1:] ** 2, axis=2)

    def _cone_chord_axis(self, state: WalkState, j: int, lo: np.ndarray, hi: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cone chord along axis j with the per-axis case masks precomputed; also returns y^T M E."""
        qb = np.einsum("cka,ka->ck", state.y, self.ME[j])
        q = state.q
        qa = self.qa[j]
        disc = np.sqrt(np.maximum(qb * qb - qa * q, 0.0))
        # roots of qa t^2 + 2 qb t + q = 0, stably: r1 = p / qa, r2 = q / p with p = -(qb + sign(qb) disc)
        pp = -(qb + np.copysign(disc, qb))
        r1 = pp * self.inv_qa[j]
        r2 = q / pp
        small = np.minimum(r1, r2)
        big = np.maximum(r1, r2)
        lo_c = np.where(self.lo_small[j], small, np.where(self.lo_big[j], big, -np.inf))
        hi_c = np.where(self.hi_big[j], big, np.where(self.hi_small[j], small, np.inf))
        return np.maximum(lo, np.fmax.reduce(lo_c, axis=1)), np.minimum(hi, np.fmin.reduce(hi_c, axis=1)), qb

    def _cone_chord(self, state: WalkState, e: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        lo_c, hi_c = cone_chord(state.xn, state.xt, e, b, self.poly.mu)
        return np.maximum(lo, lo_c.max(axis=1)), np.minimum(hi, hi_c.min(axis=1))


def cone_chord(xn: np.ndarray, xt: np.ndarray, e: np.ndarray, b: np.ndarray, mu: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """Chord ``[lo, hi]`` of the line ``(xn + t e, xt + t b)`` inside ``||x_t|| <= mu x_n``, per cone.

    Parameters
    ----------
    xn, xt
        Current point, shapes (C, K) and (C, K, 2); inside (or on) every cone.
    e, b
        Direction, shapes (K,) / (K, 2) shared by the chains, or (C, K) / (C, K, 2).
    mu
        Cone aperture (friction coefficient).

    Returns
    -------
    lo, hi
        Shapes (C, K); ``-inf`` / ``inf`` where the cone does not bound the chord.
    """
    mu2 = mu * mu
    qa = np.sum(b * b, axis=-1) - mu2 * e * e
    qb = np.sum(xt * b, axis=-1) - mu2 * xn * e
    qc = np.minimum(np.sum(xt * xt, axis=-1) - mu2 * xn * xn, 0.0)
    scale = np.sum(b * b, axis=-1) + mu2 * e * e
    disc = np.sqrt(np.maximum(qb * qb - qa * qc, 0.0))
    # stable roots of qa t^2 + 2 qb t + qc: r1 = q / qa, r2 = qc / q with q = -(qb + sign(qb) disc)
    q = -(qb + np.where(qb >= 0, disc, -disc))
    r1 = q / qa
    r2 = np.where(q != 0, qc / q, 0.0)
    small, big = np.minimum(r1, r2), np.maximum(r1, r2)
    flat = np.abs(qa) <= 1e-12 * scale
    inside = qa < 0  # the direction points into the (double) cone
    lo = np.where(inside, np.where(e > 0, big, -np.inf), small)
    hi = np.where(inside, np.where(e > 0, np.inf, small), big)
    # direction along the surface: 2 qb t + qc <= 0 (linear)
    lin = np.where(qb != 0, -qc / (2 * qb), np.inf)
    lo = np.where(flat, np.where(qb < 0, lin, -np.inf), lo)
    hi = np.where(flat, np.where(qb > 0, lin, np.inf), hi)
    # never across the apex: x_n + t e >= 0
    tn = np.where(e != 0, -xn / e, np.inf)
    lo = np.where(e > 0, np.maximum(lo, tn), lo)
    hi = np.where(e < 0, np.minimum(hi, tn), hi)
    none = scale == 0
    return np.where(none, -np.inf, lo), np.where(none, np.inf, hi)
