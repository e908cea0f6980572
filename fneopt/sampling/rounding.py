"""Cheap rounding of elongated sets (no maximum-volume ellipsoid), and the analytic centre.

Hit-and-run mixes in O(dim^2 (R/r)^2) steps for a set between balls of radii r and R; a linear
map ``w = w_c + T z`` that makes the set roughly isotropic in ``z`` removes the (R/r)^2 factor.
PolyRound's maximum-volume inscribed ellipsoid took 240 s on a 98-dimensional packing here, so
two cheaper estimates are offered:

- :func:`dikin_rounding`: the Dikin ellipsoid of the logarithmic barrier at the analytic centre,
  ``{u : u^T H u <= 1}`` with ``H = sum_i g_i g_i^T / s_i^2`` (plus the Hessians of the cone barriers
  ``-log(mu^2 x_n^2 - |x_t|^2)``), found by a damped Newton method (a handful of dense
  dim x dim solves). It lies inside the set, and the set lies inside its ``m``-fold blow-up
  (``m`` = number of constraints), so ``T = chol(H^-1)`` bounds the elongation the walk sees.
- :func:`covariance_rounding`: coordinate hit-and-run pilots from the start points, the
  covariance ``Sigma`` of the points visited (second half of each pilot, every chain pooled), and
  ``T = chol(Sigma)``; each round pilots in the current ``z`` with a doubled length. Used after
  the Dikin step to refine it.

Noise in the covariance: ``n_eff`` (the median bulk ESS of the pilot coordinates) points in
``dim`` dimensions give an isotropic set a sample covariance with condition number about
``((1 + sqrt(dim/n_eff)) / (1 - sqrt(dim/n_eff)))^2`` (Marchenko-Pastur). The estimate is shrunk
towards its mean variance, ``(1 - a) Sigma + a (tr Sigma / dim) I`` with ``a = dim / (dim + n_eff)``,
and rounds stop when the pilot covariance in ``z`` is as round as that noise allows (times
:data:`NOISE_FACTOR`) or below :data:`CONDITION_TARGET`, or after ``rounds``.

Any fixed invertible ``T`` keeps the uniform measure, so the main run (after the pilots, with
``T`` frozen) is an exact uniform sampler whatever the rounding found.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from fneopt.polytope import ReducedPolytope
from fneopt.sampling.diagnostics import ess_bulk
from fneopt.sampling.hit_and_run import HitAndRun, WalkState

#: stop rounding once the pilot covariance in the rounded coordinates is this well conditioned...
CONDITION_TARGET = 3.0
#: ...or within this factor of the condition number that sampling noise alone gives
NOISE_FACTOR = 2.0


@dataclass(frozen=True)
class Rounding:
    """Result of :func:`covariance_rounding`.

    Attributes
    ----------
    transform
        ``T`` (dim x dim): directions ``T v``.
    rounds
        Pilot rounds run.
    condition_w
        Condition number (largest / smallest eigenvalue) of the last covariance estimate in the
        hull coordinates ``w`` (for the Dikin rounding: of the barrier Hessian): how elongated
        the set is.
    condition_z
        The same in the rounded coordinates of the last pilot: how round the walk saw it.
    steps
        Hit-and-run steps per chain spent in the pilots.
    """

    transform: np.ndarray
    rounds: int
    condition_w: float
    condition_z: float
    steps: int


def noise_condition(dim: int, n_eff: float) -> float:
    """Condition number of the sample covariance of ``n_eff`` isotropic points (Marchenko-Pastur edges)."""
    q = dim / max(n_eff, 1.0)
    if q >= 1:
        return float("inf")
    return float(((1 + np.sqrt(q)) / (1 - np.sqrt(q))) ** 2)


def covariance_rounding(poly: ReducedPolytope, state: WalkState, rng: np.random.Generator, *, rounds: int = 10,
                        sweeps: int = 10, direction: str = "coordinate", max_steps: int | None = None,
                        transform: np.ndarray | None = None, engine: str = "numba") -> tuple[Rounding, WalkState]:
    """Estimate a rounding transform by pilot runs from ``state``; returns it and the pilots' end state.

    Parameters
    ----------
    poly
        The set.
    state
        Start points of the chains (the returned state continues from the last pilot).
    rng
        Random numbers.
    rounds
        Largest number of pilot rounds.
    sweeps
        Length of the first pilot in sweeps of ``dim`` steps; it doubles every round.
    direction
        Pilot direction type.
    max_steps
        Stop starting new rounds once the pilots have used this many steps per chain.
    transform
        Initial ``T`` (e.g. from :func:`dikin_rounding`); identity by default.
    engine
        Hit-and-run engine of the pilots (:class:`~fneopt.sampling.hit_and_run.HitAndRun`).
    """
    k = poly.dim
    T = np.eye(k) if transform is None else np.asarray(transform, dtype=float)
    steps = 0
    cond_w = cond_z = 1.0
    done = 0
    record = max(1, k // 10)
    length = sweeps
    for r in range(1, rounds + 1):
        done = r
        walker = HitAndRun(poly, T, direction, engine=engine)
        walker_state = walker.start(state.w)
        pts = walker.run(walker_state, length * k, record, rng)
        steps += length * k
        state = walker_state
        tail = pts[:, pts.shape[1] // 2:]
        if tail.shape[1] < 4:
            break
        z = np.linalg.solve(T, (tail.reshape(-1, k) - tail.reshape(-1, k).mean(axis=0)).T).T.reshape(tail.shape)
        ess = ess_bulk(z)
        n_eff = float(np.nanmedian(ess)) if np.isfinite(ess).any() else 1.0
        cov = np.atleast_2d(np.cov(tail.reshape(-1, k), rowvar=False))
        tr = float(np.trace(cov)) / k
        if not np.isfinite(tr) or tr <= 0:
            break
        a = k / (k + n_eff)
        cov = (1 - a) * cov + a * tr * np.eye(k)
        Tinv = np.linalg.inv(T)
        cov_z = Tinv @ cov @ Tinv.T
        ev_z = np.linalg.eigvalsh(0.5 * (cov_z + cov_z.T))
        ev_w = np.linalg.eigvalsh(cov)
        cond_z = float(ev_z[-1] / max(ev_z[0], 1e-300))
        cond_w = float(ev_w[-1] / max(ev_w[0], 1e-300))
        if cond_z < CONDITION_TARGET or cond_z < NOISE_FACTOR * noise_condition(k, n_eff):
            break  # as round as the pilot can tell: keep the current T
        T = np.linalg.cholesky(0.5 * (cov + cov.T))
        length *= 2
        if max_steps is not None and steps >= max_steps:
            break
    return Rounding(T, done, cond_w, cond_z, steps), state


def _margins(poly: ReducedPolytope, w: np.ndarray):
    """Linear slacks ``s``, and for cones ``x_n``, ``x_t`` and ``q = mu^2 x_n^2 - |x_t|^2``, at ``w``; None outside."""
    s = poly.h - poly.G @ w
    if np.any(s <= 0):
        return None
    if not len(poly.cones):
        return s, None, None, None
    xn = poly.xn0 + poly.Bn @ w
    xt = poly.xt0 + poly.Bt @ w
    q = poly.mu ** 2 * xn * xn - np.sum(xt * xt, axis=1)
    if np.any(q <= 0) or np.any(xn <= 0):
        return None
    return s, xn, xt, q


def _barrier_value(poly: ReducedPolytope, w: np.ndarray) -> float:
    """The value of :func:`_barrier` alone (``inf`` outside)."""
    margins = _margins(poly, w)
    if margins is None:
        return float("inf")
    s, _, _, q = margins
    return -float(np.sum(np.log(s))) - (float(np.sum(np.log(q))) if q is not None else 0.0)


def _barrier(poly: ReducedPolytope, w: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Value, gradient and Hessian of ``-sum log s_i - sum_k log(mu^2 x_n^2 - |x_t|^2)`` at ``w``."""
    margins = _margins(poly, w)
    if margins is None:
        return float("inf"), np.empty(0), np.empty(0)
    s, xn, xt, q = margins
    Gs = poly.G / s[:, None]
    value = -float(np.sum(np.log(s)))
    grad = Gs.sum(axis=0)
    hess = Gs.T @ Gs
    if q is not None:
        mu2 = poly.mu ** 2
        J = np.concatenate([poly.Bn[:, None, :], poly.Bt], axis=1)        # (K, 3, dim)
        My = np.concatenate([(mu2 * xn)[:, None], -xt], axis=1)            # M y, M = diag(mu^2, -1, -1)
        value -= float(np.sum(np.log(q)))
        gy = -2.0 * My / q[:, None]                                        # (K, 3)
        grad = grad + np.einsum("ka,kad->d", gy, J)
        Mdiag = np.array([mu2, -1.0, -1.0])
        # sum_k J_k^T M J_k / q_k as one matrix product (an einsum over three operands does not use BLAS:
        # 32 s against ~1 s at 1418 cones and 1413 dimensions)
        JM = (J * (Mdiag[None, :, None] / q[:, None, None])).reshape(-1, J.shape[2])
        hess = hess - 2.0 * (JM.T @ J.reshape(-1, J.shape[2]))
        v = np.einsum("ka,kad->kd", My, J) / q[:, None]                    # (K, dim)
        hess = hess + 4.0 * v.T @ v
    return value, grad, hess


def damped_newton(barrier: Callable[[np.ndarray], tuple[float, np.ndarray, Any]], w_start: np.ndarray,
                  newton_step: Callable[[Any, np.ndarray], np.ndarray], max_iter: int, tol: float,
                  value: Callable[[np.ndarray], float] | None = None) -> tuple[np.ndarray, Any]:
    """Minimise a barrier by damped Newton (backtracking to a quarter of the predicted decrease).

    ``barrier(w)`` returns value, gradient and Hessian (value ``inf`` outside); ``newton_step(hess, grad)``
    solves ``hess step = -grad``; ``value(w)``, if given, the barrier's value alone, for the
    backtracking trials (a dense Hessian costs rows x dim^2). Stops when the Newton decrement is
    below ``tol``. Returns the minimiser and the Hessian there.

    Raises
    ------
    ValueError
        ``w_start`` is not strictly inside.
    """
    w = np.asarray(w_start, dtype=float).copy()
    value_at = value if value is not None else (lambda x: barrier(x)[0])
    current, grad, hess = barrier(w)
    if not np.isfinite(current):
        raise ValueError("the analytic-centre start is not strictly inside")
    for _ in range(max_iter):
        step = newton_step(hess, grad)
        decrement = float(-grad @ step)
        if not decrement >= tol:
            break
        a = 1.0
        while a > 1e-12:
            trial_value = value_at(w + a * step)
            if trial_value <= current - 0.25 * a * decrement:
                break
            a *= 0.5
        else:
            break
        w = w + a * step
        current, grad, hess = barrier(w)
    return w, hess


def analytic_center(poly: ReducedPolytope, w_start: np.ndarray, max_iter: int = 100, tol: float = 1e-10
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Minimiser of the logarithmic barrier by damped Newton from a strictly feasible ``w_start``.

    Returns the analytic centre and the barrier Hessian there (dim x dim).
    """
    def newton_step(hess: np.ndarray, grad: np.ndarray) -> np.ndarray:
        reg = 1e-14 * max(float(np.trace(hess)) / max(len(grad), 1), 1e-300)
        return -np.linalg.solve(hess + reg * np.eye(len(grad)), grad)

    return damped_newton(lambda w: _barrier(poly, w), w_start, newton_step, max_iter, tol,
                         value=lambda w: _barrier_value(poly, w))


def dikin_rounding(poly: ReducedPolytope, w_start: np.ndarray) -> Rounding:
    """``T = chol(H^-1)`` from the barrier Hessian ``H`` at the analytic centre (module docstring)."""
    k = poly.dim
    _, hess = analytic_center(poly, w_start)
    hess = 0.5 * (hess + hess.T)
    ev = np.linalg.eigvalsh(hess)
    with np.errstate(over="ignore"):  # numerically singular Hessian (|ft| <= 1e-8 fn rows): condition inf
        cond = float(ev[-1] / ev[0]) if ev[0] > 0 else float("inf")
    cov = np.linalg.inv(hess + 1e-14 * float(ev[-1]) * np.eye(k))
    T = np.linalg.cholesky(0.5 * (cov + cov.T))
    return Rounding(T, 0, cond, 1.0, 0)
