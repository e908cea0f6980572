"""Compiled (numba) kernel of coordinate hit-and-run: the hot loop of :mod:`~fneopt.sampling.hit_and_run`.

On the small polytopes of force networks (tens to hundreds of dimensions) one coordinate step
costs O(rows) flops, far less than the per-call overhead of numpy; this kernel runs a whole block
of steps for every chain in one call. Chains are walked one after another (each chain's slack
vector stays in cache), steps of a chain in order; the random numbers ``u`` (one per step and
chain) come from the caller's numpy Generator, so a run is reproducible from its seed and the
same draws come out as from the numpy path up to rounding (which the walk amplifies over
hundreds of steps, as any difference in the order of floating-point operations would).

Per step of chain ``c`` along axis ``j = step mod dim`` of the rounded coordinates:

- linear rows: ``hi = 1 / max_i q_i``, ``lo = 1 / min_i q_i`` with ``q_i = D_ji / s_i``, the
  slack ``s = h - G w`` and ``D_j = G T e_j`` (as the numpy path: the same chord ends);
- cones ``||x_t|| <= mu x_n``: the chord of the line ``y + t E_jk`` (``y = (x_n, x_t)``) from the
  quadratic ``qa t^2 + 2 qb t + qc <= 0`` with ``qa = |b|^2 - mu^2 e^2``, ``qb = x_t . b - mu^2 x_n e``,
  ``qc = |x_t|^2 - mu^2 x_n^2`` (the same case analysis as :func:`~fneopt.sampling.hit_and_run.cone_chord`),
  never across the apex ``x_n + t e >= 0``;
- ``t = lo + (hi - lo) u``; ``w += t T e_j``, ``s -= t D_j``, ``y += t E_j``.

Every ``refresh`` steps ``s`` and ``y`` are recomputed from ``w`` (O(rows x dim), amortised), so
rounding errors do not accumulate. A chord that nothing bounds stops the kernel with status 1
(the set is unbounded). Compiled with ``cache=True``: the first call in a fresh install compiles
(a few seconds) and stores the machine code beside this file; later processes load it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: kernel return codes
OK = 0
UNBOUNDED = 1
#: 1 / _TINY bounds a chord that no linear row bounds (as in the numpy path); below it counts as unbounded
_TINY = 1e-300


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _refresh(c, w, s, y, G, h, xn0, Bn, xt0, Bt):  # pragma: no cover - compiled
    m, k = G.shape
    for i in range(m):
        acc = h[i]
        for d in range(k):
            acc -= G[i, d] * w[c, d]
        s[c, i] = acc if acc > 0.0 else 0.0
    K = xn0.shape[0]
    for kk in range(K):
        an = xn0[kk]
        a1 = xt0[kk, 0]
        a2 = xt0[kk, 1]
        for d in range(k):
            wd = w[c, d]
            an += Bn[kk, d] * wd
            a1 += Bt[kk, 0, d] * wd
            a2 += Bt[kk, 1, d] * wd
        y[c, kk, 0] = an
        y[c, kk, 1] = a1
        y[c, kk, 2] = a2


@njit(cache=True, nogil=True)
def _one_cone(yn, y1, y2, e, b1, b2, mu2, lo, hi):  # pragma: no cover - compiled
    """Narrow ``[lo, hi]`` by one cone ``|y_t| <= mu y_n`` along the direction ``(e, b1, b2)``."""
    bb = b1 * b1 + b2 * b2
    scale = bb + mu2 * e * e
    if scale == 0.0:
        return lo, hi
    qa = bb - mu2 * e * e
    qb = y1 * b1 + y2 * b2 - mu2 * yn * e
    qc = y1 * y1 + y2 * y2 - mu2 * yn * yn
    if qc > 0.0:
        qc = 0.0
    if abs(qa) <= 1e-12 * scale:
        # along the surface: 2 qb t + qc <= 0 is linear
        lo_c = -math.inf
        hi_c = math.inf
        if qb < 0.0:
            lo_c = -qc / (2.0 * qb)
        elif qb > 0.0:
            hi_c = -qc / (2.0 * qb)
    else:
        disc = qb * qb - qa * qc
        disc = math.sqrt(disc) if disc > 0.0 else 0.0
        p = -(qb + disc) if qb >= 0.0 else -(qb - disc)
        r1 = p / qa
        r2 = qc / p if p != 0.0 else 0.0
        small = r1 if r1 < r2 else r2
        big = r2 if r1 < r2 else r1
        if qa < 0.0:  # the direction points into the double cone
            if e > 0.0:
                lo_c = big
                hi_c = math.inf
            else:
                lo_c = -math.inf
                hi_c = small
        else:
            lo_c = small
            hi_c = big
    # never across the apex: x_n + t e >= 0
    if e > 0.0:
        tn = -yn / e
        if tn > lo_c:
            lo_c = tn
    elif e < 0.0:
        tn = -yn / e
        if tn < hi_c:
            hi_c = tn
    if lo_c > lo:
        lo = lo_c
    if hi_c < hi:
        hi = hi_c
    return lo, hi


@njit(cache=True, nogil=True)
def _cone_chord(y, c, Ej, mu2, lo, hi):  # pragma: no cover - compiled
    """Narrow ``[lo, hi]`` by every cone of chain ``c`` along the cone directions ``Ej`` (K, 3)."""
    for kk in range(y.shape[1]):
        lo, hi = _one_cone(y[c, kk, 0], y[c, kk, 1], y[c, kk, 2], Ej[kk, 0], Ej[kk, 1], Ej[kk, 2], mu2, lo, hi)
    return lo, hi


@njit(cache=True, nogil=True, error_model="numpy")
def _linear_chord(Dj, sc, buf):  # pragma: no cover - compiled
    """``(hi, lo)`` of the linear rows: ``1 / max_i q_i`` and ``1 / min_i q_i``, ``q_i = D_ji / s_i``.

    The divisions go to ``buf`` in their own loop, which compiles to packed (SIMD) divisions
    (``error_model="numpy"``: no zero-division check per element); the reduction ignores NaN
    (``0 / 0``: a row that neither bounds nor moves).
    """
    m = Dj.shape[0]
    for i in range(m):
        buf[i] = Dj[i] / sc[i]
    qmax = _TINY
    qmin = -_TINY
    for i in range(m):
        q = buf[i]
        qmax = q if q > qmax else qmax
        qmin = q if q < qmin else qmin
    hi = 1.0 / qmax if qmax > _TINY else math.inf
    lo = 1.0 / qmin if qmin < -_TINY else -math.inf
    return hi, lo


@njit(cache=True, nogil=True)
def _record(out, w, rec):  # pragma: no cover - compiled
    """Copy every chain's point into record ``rec`` of ``out`` (C, n_rec, dim) while there is room."""
    if rec < out.shape[1]:
        for c in range(w.shape[0]):
            for d in range(w.shape[1]):
                out[c, rec, d] = w[c, d]
        rec += 1
    return rec


@njit(cache=True, nogil=True, error_model="numpy")
def coordinate_block(w, s, y, Tt, D, E, G, h, xn0, Bn, xt0, Bt, mu, u, steps, refresh, done, record_every,
                     out, rec):  # pragma: no cover - compiled
    """``u.shape[0]`` coordinate steps of every chain, in place; returns ``(status, rec)``.

    Steps are the outer loop and chains the inner one: the axis data of a step (``D_j``, ``T e_j``,
    the cone directions) is read once from memory for the whole batch, which matters once
    ``D`` (rows x dim) no longer fits in cache. Each chain's arithmetic is the same as a chain
    walked alone (its own random numbers ``u[:, c]``, refreshes at the same step counts).

    Parameters
    ----------
    w, s, y
        State (C, dim), (C, rows), (C, K, 3), updated in place.
    Tt, D, E
        Per axis j: ``T e_j`` (dim,), ``G T e_j`` (rows,), cone directions (K, 3).
    G, h, xn0, Bn, xt0, Bt, mu
        The reduced set (for the refresh).
    u
        Uniform numbers, (block, C).
    steps
        Steps taken before this block (drives the axis cycle and the refresh).
    refresh
        Recompute ``s`` and ``y`` after every step count divisible by this.
    done, record_every, out, rec
        Steps of the run before this block, recording period, output (C, n_rec, dim) and the
        number of records already written (the same for every chain).
    """
    C, k = w.shape
    m = s.shape[1]
    K = y.shape[1]
    mu2 = mu * mu
    block = u.shape[0]
    # counters instead of three integer modulos per step
    j = steps % k
    since_refresh = steps % refresh
    since_record = done % record_every
    buf = np.empty(m)
    for b in range(block):
        Dj = D[j]
        Tj = Tt[j]
        Ej = E[j]
        for c in range(C):
            sc = s[c]
            wc = w[c]
            hi, lo = _linear_chord(Dj, sc, buf)
            if K:
                lo, hi = _cone_chord(y, c, Ej, mu2, lo, hi)
            if hi == math.inf or lo == -math.inf:
                return UNBOUNDED, rec
            t = lo + (hi - lo) * u[b, c]
            for d in range(k):
                wc[d] += t * Tj[d]
            for i in range(m):
                sc[i] -= t * Dj[i]
            for kk in range(K):
                y[c, kk, 0] += t * Ej[kk, 0]
                y[c, kk, 1] += t * Ej[kk, 1]
                y[c, kk, 2] += t * Ej[kk, 2]
        j += 1
        if j == k:
            j = 0
        since_refresh += 1
        if since_refresh == refresh:
            since_refresh = 0
            for c in range(C):
                _refresh(c, w, s, y, G, h, xn0, Bn, xt0, Bt)
        since_record += 1
        if since_record == record_every:
            since_record = 0
            rec = _record(out, w, rec)
    return OK, rec


@njit(cache=True, nogil=True, error_model="numpy")
def sparse_coordinate_block(w, s, y, col_ptr, col_row, col_val, cone_ptr, cone_id, cone_dir, row_ptr, row_col,
                            row_val, h, y0, cy_ptr, cy_col, cy_val, mu, u, steps, refresh, done, record_every,
                            out, rec, reflect):  # pragma: no cover - compiled
    """``u.shape[0]`` coordinate steps of every chain along sparse axes, in place; returns ``(status, rec)``.

    The sparse twin of :func:`coordinate_block` (identity transform): axis ``j`` moves ``w_j`` alone;
    its linear rows are ``col_row[col_ptr[j]:col_ptr[j + 1]]`` with entries ``col_val`` (column j of
    the reduced ``G``), its cones ``cone_id[cone_ptr[j]:cone_ptr[j + 1]]`` with directions
    ``cone_dir`` (rows ``(e, b1, b2)``). A step costs the rows and cones the axis touches. Every
    ``refresh`` steps ``s = h - G w`` (CSR ``row_*``) and ``y = y0 + C w`` (CSR ``cy_*`` over the
    3 K cone components) are recomputed.

    With ``reflect = R > 1``, in every ``R`` sweeps of the axes all but the last are *reflections*: the
    point jumps to its mirror image about the chord's midpoint (``t = lo + hi``), an involution of
    every chord that keeps the uniform measure (overrelaxation); the last sweep draws uniformly on
    the chords (ergodicity).
    """
    C, k = w.shape
    m = s.shape[1]
    K = y.shape[1]
    mu2 = mu * mu
    block = u.shape[0]
    j = steps % k
    since_refresh = steps % refresh
    since_record = done % record_every
    sweep = steps // k
    for b in range(block):
        mirror = reflect > 1 and sweep % reflect != reflect - 1
        a0 = col_ptr[j]
        a1 = col_ptr[j + 1]
        c0 = cone_ptr[j]
        c1 = cone_ptr[j + 1]
        for c in range(C):
            qmax = _TINY
            qmin = -_TINY
            for p in range(a0, a1):
                q = col_val[p] / s[c, col_row[p]]
                qmax = q if q > qmax else qmax
                qmin = q if q < qmin else qmin
            hi = 1.0 / qmax if qmax > _TINY else math.inf
            lo = 1.0 / qmin if qmin < -_TINY else -math.inf
            for p in range(c0, c1):
                kk = cone_id[p]
                lo, hi = _one_cone(y[c, kk, 0], y[c, kk, 1], y[c, kk, 2], cone_dir[p, 0], cone_dir[p, 1],
                                   cone_dir[p, 2], mu2, lo, hi)
            if hi == math.inf or lo == -math.inf:
                return UNBOUNDED, rec
            t = lo + hi if mirror else lo + (hi - lo) * u[b, c]
            w[c, j] += t
            for p in range(a0, a1):
                s[c, col_row[p]] -= t * col_val[p]
            for p in range(c0, c1):
                kk = cone_id[p]
                y[c, kk, 0] += t * cone_dir[p, 0]
                y[c, kk, 1] += t * cone_dir[p, 1]
                y[c, kk, 2] += t * cone_dir[p, 2]
        j += 1
        if j == k:
            j = 0
            sweep += 1
        since_refresh += 1
        if since_refresh == refresh:
            since_refresh = 0
            for c in range(C):
                for i in range(m):
                    acc = h[i]
                    for p in range(row_ptr[i], row_ptr[i + 1]):
                        acc -= row_val[p] * w[c, row_col[p]]
                    s[c, i] = acc if acc > 0.0 else 0.0
                for r in range(3 * K):
                    acc = y0[r]
                    for p in range(cy_ptr[r], cy_ptr[r + 1]):
                        acc += cy_val[p] * w[c, cy_col[p]]
                    y[c, r // 3, r % 3] = acc
        since_record += 1
        if since_record == record_every:
            since_record = 0
            rec = _record(out, w, rec)
    return OK, rec


def warm_up() -> float:
    """Compile (or load from the on-disk cache) the kernels on tiny inputs; returns the seconds it took."""
    import time

    t0 = time.perf_counter()
    w = np.zeros((1, 1))
    s = np.ones((1, 2))
    y = np.zeros((1, 0, 3))
    Tt = np.ones((1, 1))
    D = np.array([[1.0, -1.0]])
    E = np.zeros((1, 0, 3))
    G = np.array([[1.0], [-1.0]])
    h = np.ones(2)
    out = np.empty((1, 1, 1))
    coordinate_block(w, s, y, Tt, D, E, G, h, np.zeros(0), np.zeros((0, 1)), np.zeros((0, 2)), np.zeros((0, 2, 1)),
                     0.0, np.full((2, 1), 0.5), 0, 64, 0, 1, out, 0)
    x = np.array([[2.0, 1.0, 1.0]])
    rank_scores(x, np.argsort(x, axis=1), np.arange(5.0))
    return time.perf_counter() - t0


@njit(cache=True, nogil=True)
def _assign_scores(values, index, scores, out):  # pragma: no cover - compiled
    """``out[index[i]] = scores[i + j]`` for the tie group ``i..j`` of sorted ``values`` holding position i.

    A group at sorted positions i..j has the average 1-based rank ``(i + j) / 2 + 1``; ``scores``
    tabulates a function of that rank on the half-integer grid (index ``i + j``).
    """
    n = values.shape[0]
    i = 0
    while i < n:
        j = i
        while j + 1 < n and values[j + 1] == values[i]:
            j += 1
        score = scores[i + j]
        for t in range(i, j + 1):
            out[index[t]] = score
        i = j + 1


@njit(cache=True, nogil=True)
def rank_scores(x, orders, scores):  # pragma: no cover - compiled
    """Scores of the average ranks of each row of ``x`` (p, S) and of its folded values ``|x - median|``.

    Parameters
    ----------
    x
        Values, (p, S): one row per parameter.
    orders
        ``numpy.argsort(x, axis=1)`` (numpy's sort is several times faster than numba's).
    scores
        (2 S - 1,): ``scores[k]`` is the score of the average rank ``k / 2 + 1`` (1-based).

    Returns
    -------
    (p, S), (p, S)
        ``scores`` of the ranks of ``x`` and of ``|x - median|`` per row, ties getting their average
        rank (as ``scipy.stats.rankdata(method="average")``); the median is numpy's (the mean of
        the two middle values for even S). No second sort: the folded order is a merge of the
        values below the median (descending) and above it (ascending), since ``|v - m|`` is
        monotone on each side.
    """
    p, S = x.shape
    direct = np.empty((p, S))
    folded = np.empty((p, S))
    vals = np.empty(S)
    fvals = np.empty(S)
    fidx = np.empty(S, dtype=np.int64)
    for r in range(p):
        row = x[r]
        order = orders[r]
        for i in range(S):
            vals[i] = row[order[i]]
        _assign_scores(vals, order, scores, direct[r])
        med = 0.5 * (vals[(S - 1) // 2] + vals[S // 2])
        h = 0
        while h < S and vals[h] < med:
            h += 1
        a = h - 1
        b = h
        for pos in range(S):
            if b >= S or (a >= 0 and med - vals[a] <= vals[b] - med):
                fvals[pos] = med - vals[a]
                fidx[pos] = order[a]
                a -= 1
            else:
                fvals[pos] = vals[b] - med
                fidx[pos] = order[b]
                b += 1
        _assign_scores(fvals, fidx, scores, folded[r])
    return direct, folded


#: billiard kernel: a trajectory ended early by too many reflections (it stays where it started)
REJECTED = 2


@njit(cache=True, nogil=True)
def _billiard_reset(z, v, Gz, hz, Cz, y0, s, gv, y, cv):  # pragma: no cover - compiled
    """``s = hz - Gz z``, ``gv = Gz v``, ``y = y0 + Cz z``, ``cv = Cz v`` in one pass over each matrix."""
    m, k = Gz.shape
    for i in range(m):
        acc_s = hz[i]
        acc_v = 0.0
        for d in range(k):
            g = Gz[i, d]
            acc_s -= g * z[d]
            acc_v += g * v[d]
        s[i] = acc_s if acc_s > 0.0 else 0.0
        gv[i] = acc_v
    for r in range(Cz.shape[0]):
        acc_y = y0[r]
        acc_v = 0.0
        for d in range(k):
            c = Cz[r, d]
            acc_y += c * z[d]
            acc_v += c * v[d]
        y[r] = acc_y
        cv[r] = acc_v


@njit(cache=True, nogil=True, error_model="numpy")
def _first_linear_hit(s, gv):  # pragma: no cover - compiled
    """``(q, row)``: the largest ``q_i = gv_i / s_i`` and its row; the first facet the line meets is at
    ``t = 1 / q`` (rows moving away or parallel give ``q <= 0``)."""
    qmax = 0.0
    row = -1
    for i in range(s.shape[0]):
        q = gv[i] / s[i]
        if q > qmax:
            qmax = q
            row = i
    return qmax, row


@njit(cache=True, nogil=True, error_model="numpy")
def billiard_chain(z, Gz, hz, GG, Cz, y0, GC, CG, CC, mu, lengths, dirs, max_reflections, record_every, out,
                   rec, counts):  # pragma: no cover - compiled
    """Billiard trajectories of one chain from ``z``, in place; returns ``(status, rec)``.

    Each trajectory draws a direction ``v`` (a row of ``dirs``, normalised), runs straight for
    ``lengths[b]`` and reflects specularly at every facet it meets (linear rows, unit norm:
    ``v -= 2 (g . v) g``; cones ``|y_t| <= mu y_n`` about their surface normal). The row products
    ``gv = Gz v`` and ``cv = Cz v`` are updated at a reflection from the Gram blocks ``GG``,
    ``GC``, ``CC`` (O(rows) instead of O(rows x dim)), in the same pass as the slacks and the next
    hitting time (``CG = GC^T`` stored as well: a cone's reflection reads rows of ``CG`` and ``CC``,
    contiguous, where columns of ``GC`` and ``CC`` cost a cache miss per row: 3x per reflection on
    3D packings); slacks and products are recomputed from ``z`` at the start of every trajectory, so
    rounding errors last one trajectory. A trajectory with more than ``max_reflections``
    reflections is rejected: the chain stays where it was (the move and its reverse are rejected
    alike, so the uniform measure stays invariant).

    ``counts`` accumulates ``[trajectories, reflections, rejected]``.
    """
    m, k = Gz.shape
    r3 = Cz.shape[0]
    K = r3 // 3
    mu2 = mu * mu
    s = np.empty(m)
    gv = np.empty(m)
    y = np.empty(r3)
    cv = np.empty(r3)
    v = np.empty(k)
    z0 = np.empty(k)
    mvec = np.empty(3)
    since_record = 0
    for b in range(lengths.shape[0]):
        norm = 0.0
        for d in range(k):
            v[d] = dirs[b, d]
            norm += v[d] * v[d]
        norm = math.sqrt(norm)
        for d in range(k):
            v[d] /= norm
            z0[d] = z[d]
        _billiard_reset(z, v, Gz, hz, Cz, y0, s, gv, y, cv)
        qmax, row = _first_linear_hit(s, gv)
        left = lengths[b]
        bounces = 0
        counts[0] += 1
        while True:
            t_hit = left
            kind = 0
            hit = -1
            if row >= 0 and qmax * left > 1.0:
                t_hit = 1.0 / qmax
                kind = 1
                hit = row
            for kk in range(K):
                yn, y1, y2 = y[3 * kk], y[3 * kk + 1], y[3 * kk + 2]
                e, b1, b2 = cv[3 * kk], cv[3 * kk + 1], cv[3 * kk + 2]
                # f(t) = |y_t + t b|^2 - mu^2 (y_n + t e)^2 <= qc + 2 max(qb, 0) t + max(qa, 0) t^2: where
                # that is < 0 up to t_hit the point stays inside the (upper) cone, no root to find
                qa = b1 * b1 + b2 * b2 - mu2 * e * e
                qb = y1 * b1 + y2 * b2 - mu2 * yn * e
                qc = y1 * y1 + y2 * y2 - mu2 * yn * yn
                if qc + t_hit * (2.0 * max(qb, 0.0) + t_hit * max(qa, 0.0)) < 0.0:
                    continue
                lo, hi = _one_cone(yn, y1, y2, e, b1, b2, mu2, -math.inf, math.inf)
                if hi < t_hit:
                    t_hit = hi if hi > 0.0 else 0.0
                    kind = 2
                    hit = kk
            for d in range(k):
                z[d] += t_hit * v[d]
            for r in range(r3):
                y[r] += t_hit * cv[r]
            left -= t_hit
            if kind == 0:
                break
            bounces += 1
            if bounces > max_reflections:
                for d in range(k):
                    z[d] = z0[d]
                counts[2] += 1
                break
            if kind == 1:
                c2 = 2.0 * gv[hit]
                for d in range(k):
                    v[d] -= c2 * Gz[hit, d]
                for r in range(r3):
                    cv[r] -= c2 * GC[hit, r]
                # one pass: move the slacks, reflect the row products, find the next linear hit
                qmax = 0.0
                row = -1
                for i in range(m):
                    si = s[i] - t_hit * gv[i]
                    si = si if si > 0.0 else 0.0      # rounding: a slack never turns a row around
                    gi = gv[i] - c2 * GG[hit, i]
                    s[i] = si
                    gv[i] = gi
                    q = gi / si
                    if q > qmax:
                        qmax = q
                        row = i
                s[hit] = 0.0
                if row == hit:                 # moving away from the facet just left: look again
                    qmax, row = _first_linear_hit(s, gv)
            else:
                base = 3 * hit
                # outward normal of mu^2 y_n^2 - |y_t|^2 >= 0 in y: (-mu^2 y_n, y_t1, y_t2)
                mvec[0] = -mu2 * y[base]
                mvec[1] = y[base + 1]
                mvec[2] = y[base + 2]
                nv = mvec[0] * cv[base] + mvec[1] * cv[base + 1] + mvec[2] * cv[base + 2]
                nn = 0.0
                for a in range(3):
                    for bb in range(3):
                        nn += mvec[a] * CC[base + a, base + bb] * mvec[bb]
                if not nn > 0.0:          # at the apex: no normal to reflect about
                    for d in range(k):
                        z[d] = z0[d]
                    counts[2] += 1
                    break
                coef = 2.0 * nv / nn
                for d in range(k):
                    acc = 0.0
                    for a in range(3):
                        acc += Cz[base + a, d] * mvec[a]
                    v[d] -= coef * acc
                for r in range(r3):
                    cv[r] -= coef * (CC[base, r] * mvec[0] + CC[base + 1, r] * mvec[1] + CC[base + 2, r] * mvec[2])
                qmax = 0.0
                row = -1
                for i in range(m):
                    acc = CG[base, i] * mvec[0] + CG[base + 1, i] * mvec[1] + CG[base + 2, i] * mvec[2]
                    si = s[i] - t_hit * gv[i]
                    si = si if si > 0.0 else 0.0
                    gi = gv[i] - coef * acc
                    s[i] = si
                    gv[i] = gi
                    q = gi / si
                    if q > qmax:
                        qmax = q
                        row = i
        counts[1] += bounces
        since_record += 1
        if since_record == record_every:
            since_record = 0
            if rec < out.shape[0]:
                for d in range(k):
                    out[rec, d] = z[d]
                rec += 1
    return OK, rec
