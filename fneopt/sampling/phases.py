"""Rounding while sampling: billiard-walk phases, each rounding the set from the previous one's draws.

Multiphase Monte Carlo sampling (MMCS; Chalkis, Fisikopoulos, Tsigaridas, Zafeiropoulos, SoCG 2021,
as in volesti and dingo) does not round before sampling: it samples in phases, and the draws of
each phase give the next phase's linear map. Here a phase is a batch of billiard trajectories
(:class:`~fneopt.sampling.billiard.BilliardWalk`) of every chain from where the previous phase
stopped. The first phase starts at the analytic centre (damped Newton from the Chebyshev centre)
and walks in the coordinates of the barrier's Dikin ellipsoid there (``T = chol(H^-1)``,
``H = sum_i g_i g_i^T / s_i^2`` plus the cone terms, ``rows x dim^2`` flops per Newton step),
which already sees the thin directions of a near-isostatic packing (Coulomb slabs ~mu fn wide)
that a few unrounded trajectories cannot resolve. The analytic centre matters: the Chebyshev
centre maximises the smallest distance to a constraint, so many constraints sit at that distance
(on a 3D packing at mu = 1e-3, half the contacts within 0.9% of their cone's radius, against 57%
at the analytic centre), and the Dikin ellipsoid there is squeezed along all of them (the same
first phase: min ESS 6 against 851 from 2824 trajectories). After a phase:

- the covariance ``S`` of its pooled draws (the second half of each chain), in the phase's own
  coordinates ``z``, is shrunk towards its mean variance, ``(1 - a) S + a (tr S / dim) I`` with
  ``a = dim / (dim + n_eff)`` (``n_eff``: the median bulk ESS of the phase's coordinates), and
  ``T' = T chol(S)`` is the next phase's map (``w = T' z'``): shrinking in ``z`` keeps what the
  earlier map knew of directions the draws resolve poorly;
- the mean trajectory length is the set's diameter as the phase saw it in the new coordinates
  (twice the largest distance of a draw from the draws' mean), as MMCS tunes its billiard on a
  burn-in.

The phases stop when the set looks round in the current coordinates (the covariance's condition
number below :data:`~fneopt.sampling.rounding.CONDITION_TARGET` or within
:data:`~fneopt.sampling.rounding.NOISE_FACTOR` of what sampling noise alone gives), when a phase
no longer raised the effective samples per second by :data:`RATE_GAIN`, when the draws asked for
would take less time at the phase's rate than a further (twice as long) phase, after
:data:`MAX_PHASES`, or when the next phase would end after the time allowed for adapting. The walk
is then frozen: the last phase ran with the final map and length, so its draws come from the same
Markov chain as every later draw and are kept (the chain's burn-in is every earlier phase); the draws of earlier phases, made
while the map changed, are discarded.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_triangular

from fneopt.polytope import ReducedPolytope
from fneopt.sampling.billiard import BilliardState, BilliardWalk
from fneopt.sampling.diagnostics import ess_bulk
from fneopt.sampling.rounding import (
    CONDITION_TARGET,
    NOISE_FACTOR,
    _barrier,
    _barrier_value,
    analytic_center,
    noise_condition,
)

#: largest number of phases (the first one unrounded)
MAX_PHASES = 6
#: a phase must raise the min ESS per second of the one before by this factor to go on adapting
RATE_GAIN = 1.3
#: trajectories per chain of the first phase, per dimension (at least :data:`FIRST_PHASE_MIN`)
FIRST_PHASE_PER_DIM = 0.5
FIRST_PHASE_MIN = 50
#: first mean trajectory length, in inner radii (the Dikin ball's: 1) times sqrt(dim) (volesti's default)
FIRST_LENGTH_RADII = 2.0
#: the rate rule ("no gain") needs a phase's min ESS to be at least this (smaller ones are mostly noise)
RATE_MIN_ESS = 50.0
#: below this friction coefficient the walk runs in friction-scaled hull coordinates (:func:`friction_coordinates`)
FRICTION_SCALED_BELOW = 1e-2


@dataclass(frozen=True, eq=False)
class PhaseRecord:
    """One phase: its trajectories per chain, mean length, seconds, min and median bulk ESS of the
    hull coordinates, reflections per trajectory, and the covariance condition number in its coordinates."""

    trajectories: int
    length: float
    seconds: float
    min_ess: float
    median_ess: float
    reflections: float
    condition_z: float

    def as_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True, eq=False)
class Adapted:
    """The frozen walk after the phases, its state, and the last phase's draws (kept).

    Attributes
    ----------
    walker, state
        The billiard walk with the final map and length, and where its chains are.
    draws
        Draws of the last phase, (chains, trajectories, dim), hull coordinates ``w``: from the
        frozen walk, so they count.
    phases
        Every phase, in order.
    stop
        Why the adaptation stopped.
    condition_w
        Condition number of the last covariance estimate in ``w`` (how elongated the set is).
    discarded
        Trajectories per chain of the earlier phases (made while the map changed; not kept).
    """

    walker: BilliardWalk
    state: BilliardState
    draws: np.ndarray
    phases: tuple[PhaseRecord, ...]
    stop: str
    condition_w: float
    discarded: int = 0

    def as_dict(self) -> dict:
        return {"phases": [p.as_dict() for p in self.phases], "stop": self.stop, "condition_w": self.condition_w,
                "discarded_trajectories_per_chain": self.discarded, "length": self.walker.length}


def round_while_sampling(poly: ReducedPolytope, w_start: np.ndarray, radius: float, rng: np.random.Generator, *,
                         threads: int | None = None, max_phases: int = MAX_PHASES,
                         deadline: float | None = None, ess: float | None = None,
                         max_trajectories: int | None = None, recentre: bool = True) -> Adapted:
    """Billiard phases from ``w_start`` (chains, dim) until the walk is frozen (module docstring).

    Parameters
    ----------
    poly
        The set in hull coordinates.
    w_start
        Start points, strictly inside (the Chebyshev centre).
    radius
        Chebyshev radius in ``w``: the scale of the first trajectory length where the Dikin map is unavailable.
    rng
        Random numbers.
    threads
        Threads of the walk.
    max_phases
        Largest number of phases.
    deadline
        ``time.perf_counter()`` by which the phases should end: no phase starts that would end
        after it at the last phase's speed (the first phase always runs).
    ess
        The effective samples the run is after (per variable), if known: adapting stops once the
        rest would take less time at the current rate than another phase.
    max_trajectories
        No new phase starts once the phases have used this many trajectories per chain (a run of a
        fixed number of draws adapts for about as long as it samples).
    recentre
        Start every chain at the analytic centre (found from ``w_start[0]``) instead of ``w_start``
        (the default: the caller's start is the Chebyshev centre); False keeps the caller's start
        points. The first map is the Dikin ellipsoid at the analytic centre either way (at a
        start point near the boundary it would be squeezed along every constraint close by).
    """
    k = poly.dim
    w = np.asarray(w_start, dtype=float)
    centre, hess = analytic_start(poly, w[0])
    if recentre:
        w = np.repeat(centre[None, :], w.shape[0], axis=0)
    T = dikin_transform(poly, centre, hess)
    length = FIRST_LENGTH_RADII * np.sqrt(k)
    if T is None:
        T = np.eye(k)
        length *= max(float(radius), 1e-300)
    n = max(int(FIRST_PHASE_PER_DIM * k), FIRST_PHASE_MIN)
    records: list[PhaseRecord] = []
    discarded = 0
    best_rate = 0.0
    cond_w = float("nan")
    while True:
        t0 = time.perf_counter()
        walker = BilliardWalk(poly, T, length=length, threads=threads)
        state = walker.start(w)
        draws = walker.run(state, n, 1, rng)
        seconds = time.perf_counter() - t0
        w = state.w
        flat = draws[:, draws.shape[1] // 2:].reshape(-1, k)
        phase_ess = ess_bulk(draws)
        finite = phase_ess[np.isfinite(phase_ess)]
        min_ess = float(finite.min()) if finite.size else 0.0
        n_eff = float(np.median(finite)) if finite.size else 1.0
        cov = np.atleast_2d(np.cov(flat, rowvar=False))
        Tinv = np.linalg.inv(T)
        cov_z = Tinv @ cov @ Tinv.T
        cov_z = 0.5 * (cov_z + cov_z.T)
        tr = float(np.trace(cov_z)) / k
        ev_z = np.linalg.eigvalsh(0.5 * (cov_z + cov_z.T))
        cond_z = float(ev_z[-1] / max(ev_z[0], 1e-300 * max(ev_z[-1], 1e-300)))
        ev_w = np.linalg.eigvalsh(0.5 * (cov + cov.T))
        cond_w = float(ev_w[-1] / max(ev_w[0], 1e-300 * max(ev_w[-1], 1e-300)))
        records.append(PhaseRecord(n, length, seconds, min_ess, n_eff, walker.reflections_per_trajectory(state),
                                   cond_z))
        rate = min_ess / max(seconds, 1e-9)
        stop = ""
        noise = noise_condition(k, n_eff)     # inf: too few effective draws to judge the shape
        if cond_z < CONDITION_TARGET or (np.isfinite(noise) and cond_z < NOISE_FACTOR * noise):
            stop = "round"
        elif len(records) > 1 and min_ess >= RATE_MIN_ESS and rate < RATE_GAIN * best_rate:
            stop = "no gain"
        elif ess is not None and (ess - min_ess) / max(rate, 1e-300) < 2.0 * seconds:
            stop = "enough"
        elif len(records) >= max_phases:
            stop = "max phases"
        elif deadline is not None and time.perf_counter() + 2.0 * seconds >= deadline:
            stop = "time"          # the next phase, twice as long, would end after the deadline
        elif max_trajectories is not None and discarded + 3 * n > max_trajectories:
            stop = "budget"
        elif not (np.isfinite(tr) and tr > 0):
            stop = "degenerate covariance"
        if stop:
            return Adapted(walker, state, draws, tuple(records), stop, cond_w, discarded)
        best_rate = max(best_rate, rate)
        discarded += n
        a = k / (k + n_eff)
        T = T @ np.linalg.cholesky((1.0 - a) * cov_z + a * tr * np.eye(k))
        z = np.linalg.solve(T, (flat - flat.mean(axis=0)).T)
        length = 2.0 * float(np.sqrt((z * z).sum(axis=0)).max())
        n *= 2


#: damped Newton for the analytic centre: largest number of steps and the Newton decrement to stop at
#: (the Dikin map needs the centre only roughly: a decrement of 1e-6 is well inside its basin)
CENTRE_NEWTON_STEPS = 50
CENTRE_DECREMENT = 1e-6


def analytic_start(poly: ReducedPolytope, w: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """The analytic centre of the set (minimiser of its logarithmic barrier) by damped Newton from the
    interior point ``w``, and the barrier Hessian there; ``w`` itself (and None) where Newton cannot
    start or leaves no finite barrier."""
    w = np.asarray(w, dtype=float)
    try:
        centre, hess = analytic_center(poly, w, max_iter=CENTRE_NEWTON_STEPS, tol=CENTRE_DECREMENT)
    except (ValueError, np.linalg.LinAlgError):
        return w, None
    return (centre, hess) if np.isfinite(_barrier_value(poly, centre)) else (w, None)


def dikin_transform(poly: ReducedPolytope, w: np.ndarray, hess: np.ndarray | None = None) -> np.ndarray | None:
    """``T = L^-T`` with ``H = L L^T`` the barrier Hessian at the interior point ``w``: ``T T^T = H^-1``,
    so the unit ball in the new coordinates is the Dikin ellipsoid there, which lies inside the set.
    One triangular solve (forming ``H^-1`` and factoring it again squares the condition number).
    ``hess``: that Hessian if already computed (the analytic centre's Newton ends with it).
    None where ``H`` is not positive definite to working precision."""
    if hess is None:
        value, _, hess = _barrier(poly, np.asarray(w, dtype=float))
        if not np.isfinite(value):
            return None
    hess = 0.5 * (hess + hess.T)
    try:
        L = np.linalg.cholesky(hess)                  # H = L L^T, so H^-1 = L^-T L^-1
    except np.linalg.LinAlgError:
        return None
    return np.ascontiguousarray(solve_triangular(L, np.eye(len(L)), lower=True).T)


def friction_coordinates(poly: ReducedPolytope) -> tuple[ReducedPolytope, np.ndarray] | None:
    """The same set in hull coordinates of the friction-scaled variables (tangential forces over mu), or None.

    A Coulomb slab ``|ft| <= mu fn`` is ~``mu fn`` wide: at mu = 1e-8 the set's covariance in the
    hull coordinates ``w`` has a condition number ~1e16, beyond what a Cholesky factor or a sample
    covariance resolves in double precision. In ``y = x / D`` (``D = mu`` on the tangential
    variables) the slabs are ~``fn`` wide; with ``D^-1 B = Q R`` (thin QR), ``u = R w`` are
    orthonormal hull coordinates of ``y`` and the returned polytope is the same set in ``u``
    (``basis R^-1``, rows ``G R^-1``; the uniform measure is the same, a linear map having a constant
    Jacobian). Returns that polytope and ``R^-1``, or None for frictionless sets and
    ``mu >= FRICTION_SCALED_BELOW``.
    """
    form = poly.form
    mu = float(form.friction)
    if not (len(form.tangent) and 0.0 < mu < FRICTION_SCALED_BELOW):
        return None
    scale = np.ones(poly.n_vars)
    scale[form.tangent] = mu
    R = np.linalg.qr(poly.basis / scale[:, None], mode="r")
    M = np.linalg.inv(R)
    G = poly.G @ M
    return dataclasses.replace(poly, basis=poly.basis @ M, G=np.ascontiguousarray(G),
                               row_norm=np.linalg.norm(G, axis=1), Bn=poly.Bn @ M,
                               Bt=np.einsum("kad,de->kae", poly.Bt, M), orthonormal=False), M
