"""Peer samplers of the uniform distribution on fneopt's reduced polytope, on a wall-time budget.

Every peer samples the same set, fneopt's hull coordinates ``G w <= h`` of
:func:`fneopt.polytope.reduce` (dense ``G``; polytopes only, no second-order cones), from the same
strictly interior start (the Chebyshev centre), and is scored the same way as fneopt's own runs: the
minimum over all full-space variables (``poly.to_full(w)``) of the bulk and the folded ESS of
:func:`fneopt.sampling.diagnostics.ess_bulk_folded_and_rhat`, divided by its whole wall time (setup
plus sampling), with the maximum rank split R-hat beside it (an ESS from chains that have not mixed,
R-hat >= 1.01, is an unreliable figure).

- hopsy (:func:`run_hopsy`): ``UniformCoordinateHitAndRunProposal``, 4 chains run sequentially in
  one process, thinning ``dim``; optionally on ``hopsy.round`` (PolyRound), whose time is ``setup_s``;
  or ``BilliardWalkProposal`` (thinning 1, step size the Chebyshev radius times ``2 sqrt(dim)``,
  volesti's default billiard length).
- MMCS on hopsy (:func:`run_hopsy_mmcs`): multiphase sampling as volesti's MMCS does it, built on hopsy's
  billiard walk: phases of doubling length, each rounding the polytope by the Cholesky factor of the
  previous phase's sample covariance (hopsy's ``transformation`` / ``shift``) and setting the
  billiard length to the diameter the phase saw; the last phase's map is kept for the scored run,
  and only the scored run's draws count.
- polytopewalk (:func:`run_polytopewalk`): the dense ``Ax <= b`` barrier walks (Dikin, Vaidya,
  John) with their default radius ``r = 0.5``, 4 independently seeded chains run one after the
  other, every step kept (no thinning: their steps are costly, their draws cheap to store).

Budget: a short calibration run (its draws discarded as warm-up, its time counted in ``seconds``)
measures the time per step, and the kept run is sized to fill the rest of ``seconds``; a peer whose
rest of the budget reaches fewer than ``MIN_DRAWS`` draws per chain is not run further (its row says so).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/peers.py [--n 300] [--mu 0.5] [--seconds 20]
"""

from __future__ import annotations

import argparse
import time
import warnings
from collections.abc import Callable

import numpy as np

from fneopt.center import chebyshev_center
from fneopt.model import build_model
from fneopt.polytope import ReducedPolytope, reduce
from fneopt.sampling.diagnostics import RHAT_LIMIT, ess_bulk, ess_bulk_folded_and_rhat
from fneopt.scenes.jammed import jammed

#: fewest kept draws per chain: fneopt's split-chain bulk ESS is NaN below 8 (4 per half chain); a peer whose
#: budget does not reach this after calibration is not run further (``note`` says so) rather than overrun it
MIN_DRAWS = 8
#: share of the budget the calibration (warm-up) run aims at
CALIBRATION_SHARE = 0.05
#: polytopewalk's dense walks by name
WALKS = ("dikin", "vaidya", "john")


def mixing(poly: ReducedPolytope, w: np.ndarray) -> tuple[float, float]:
    """Minimum bulk ESS and maximum R-hat over the full-space variables of hull-coordinate draws.

    Parameters
    ----------
    poly
        The reduced polytope the draws ``w`` are in.
    w
        Draws in hull coordinates, shape (chains, draws, dim).

    Returns
    -------
    min_ess, max_rhat
        The smallest bulk or folded ESS and the largest R-hat over ``poly.to_full(w)`` (rank split R-hat; the
        ESS figure means little unless R-hat is below :data:`~fneopt.sampling.diagnostics.RHAT_LIMIT`);
        NaN when no variable varies or there are fewer than :data:`MIN_DRAWS` draws per chain.
    """
    if w.ndim != 3 or w.shape[1] < MIN_DRAWS:
        return float("nan"), float("nan")
    x = poly.to_full(w)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        bulk, folded, r = ess_bulk_folded_and_rhat(x)
        ess = np.fmin(bulk, folded)
        return (float(np.nanmin(ess)) if np.isfinite(ess).any() else float("nan"),
                float(np.nanmax(r)) if np.isfinite(r).any() else float("nan"))


def _chain_seeds(seed: int, chains: int) -> list[int]:
    """Distinct non-negative 31-bit seeds for ``chains`` chains, derived from ``seed``."""
    state = np.random.SeedSequence(seed).generate_state(chains, dtype=np.uint32)
    return [int(s) & 0x7FFFFFFF for s in state]


def _result(sampler: str, poly: ReducedPolytope, w: np.ndarray, *, setup_s: float, seconds: float, warmup_s: float,
            steps_per_chain: int, ns_per_step: float, chains: int, thinning: int, **extra) -> dict:
    """The common result dict of a peer run (see :func:`run_hopsy`)."""
    ess, r = mixing(poly, w)
    total = setup_s + seconds
    return {"sampler": sampler, "dim": poly.dim, "chains": chains, "setup_s": setup_s, "seconds": seconds,
            "warmup_s": warmup_s, "steps_per_chain": int(steps_per_chain), "ns_per_step": ns_per_step,
            "thinning": thinning, "draws": int(w.shape[1]) if w.ndim == 3 else 0, "min_ess": ess, "max_rhat": r,
            "ess_per_s": ess / total if total > 0 else float("nan"), **extra}


def _calibrate(run: Callable[[int], object], seconds: float) -> tuple[float, int]:
    """Warm-up runs of 1, 2, 4, ... draws until they took :data:`CALIBRATION_SHARE` of ``seconds``: (seconds, draws)."""
    warm, n_warm, n = 0.0, 0, 1
    while True:
        t0 = time.perf_counter()
        run(n)
        warm += time.perf_counter() - t0
        n_warm += n
        if warm >= CALIBRATION_SHARE * seconds:
            return warm, n_warm
        n *= 2


def _too_short(n: int, per_step_s: float, seconds: float, warm: float) -> str:
    """The ``note`` of a peer whose remaining budget reaches only ``n`` < :data:`MIN_DRAWS` draws per chain."""
    return (f"not run: {per_step_s:.3g} s per kept draw and chain leaves {n} draws per chain in the "
            f"{max(seconds - warm, 0.0):.1f} s after calibration (< {MIN_DRAWS}); raise --seconds")


def run_hopsy(poly: ReducedPolytope, start_w: np.ndarray, seconds: float, seed: int, rounded: bool = False,
              chains: int = 4, billiard_radius: float | None = None) -> dict:
    """hopsy's uniform coordinate hit-and-run on ``poly.G w <= poly.h`` for about ``seconds`` of sampling.

    ``hopsy.Problem(G, h, starting_point=start_w)`` (optionally ``hopsy.round`` of it, timed as
    ``setup_s``), ``hopsy.setup(problem, seed, n_chains=chains,
    proposal=hopsy.UniformCoordinateHitAndRunProposal)``, then ``hopsy.sample(chains, rngs, n, thinning=dim)``
    (sequential, ``n_procs=1``): first a calibration run whose draws are discarded (warm-up; it doubles
    until it takes ``CALIBRATION_SHARE`` of the budget), then one run sized to fill the rest of it.
    hopsy returns its states in the original (unrounded) space.

    Parameters
    ----------
    poly
        The reduced polytope (dense ``G``; its cones, if any, are not sampled).
    start_w
        A strictly interior point in hull coordinates, shape (dim,).
    seconds
        Wall-time budget of the sampling (calibration included; rounding not included).
    seed
        Seed of ``hopsy.setup`` (which derives one generator per chain).
    rounded
        Sample ``hopsy.round(problem)`` (PolyRound: slow, cubic-ish in the dimension) instead.
    chains
        Number of chains.
    billiard_radius
        Given: hopsy's ``BilliardWalkProposal`` with step size ``2 sqrt(dim) billiard_radius``
        (thinning 1) instead of coordinate hit-and-run.

    Returns
    -------
    dict
        ``sampler``, ``dim``, ``chains``, ``setup_s`` (rounding; 0 without), ``seconds`` (sampling wall,
        calibration included), ``warmup_s`` (the calibration part of it), ``steps_per_chain`` (all
        steps, calibration included), ``ns_per_step`` (one chain step, from the kept run),
        ``thinning``, ``draws`` (kept draws per chain), ``min_ess``, ``max_rhat`` (see :func:`mixing`),
        ``ess_per_s`` (``min_ess / (setup_s + seconds)``), ``acceptance`` (mean over chains) and
        ``max_violation`` (largest ``G w - h`` over the draws). If the budget left after calibration
        reaches fewer than :data:`MIN_DRAWS` draws per chain, no kept run is made: ``draws`` is 0,
        ``min_ess`` NaN and ``note`` says why.
    """
    import hopsy

    problem = hopsy.Problem(np.asarray(poly.G, dtype=float), np.asarray(poly.h, dtype=float),
                            starting_point=np.asarray(start_w, dtype=float))
    setup_s = 0.0
    if rounded:
        t0 = time.perf_counter()
        problem = hopsy.round(problem)
        setup_s = time.perf_counter() - t0
    if billiard_radius is None:
        mcs, rngs = hopsy.setup(problem, seed, n_chains=chains, proposal=hopsy.UniformCoordinateHitAndRunProposal)
        thin = poly.dim
    else:
        mcs, rngs = hopsy.setup(problem, seed, n_chains=chains, proposal=hopsy.BilliardWalkProposal)
        for mc in mcs:
            mc.proposal.stepsize = 2.0 * np.sqrt(poly.dim) * billiard_radius
        thin = 1

    warm, n_warm = _calibrate(lambda n: hopsy.sample(mcs, rngs, n_samples=n, thinning=thin), seconds)
    per_step = warm / (chains * n_warm * thin)
    n_draws = int((seconds - warm) / (chains * thin * per_step))
    name = ("hopsy CHR" if billiard_radius is None else "hopsy billiard") + (" + hopsy.round" if rounded else "")
    if n_draws < MIN_DRAWS:
        return _result(name, poly, np.empty((chains, 0, poly.dim)), setup_s=setup_s, seconds=warm, warmup_s=warm,
                       steps_per_chain=n_warm * thin, ns_per_step=1e9 * per_step, chains=chains, thinning=thin,
                       note=_too_short(n_draws, chains * thin * per_step, seconds, warm))
    t0 = time.perf_counter()
    acc, w = hopsy.sample(mcs, rngs, n_samples=n_draws, thinning=thin)
    run = time.perf_counter() - t0
    w = np.asarray(w)
    return _result(name, poly, w, setup_s=setup_s, seconds=warm + run,
                   warmup_s=warm, steps_per_chain=(n_warm + n_draws) * thin, ns_per_step=1e9 * run / (chains * n_draws * thin),
                   chains=chains, thinning=thin, acceptance=float(np.mean(acc)),
                   max_violation=float(np.max(w @ poly.G.T - poly.h)))


def run_hopsy_mmcs(poly: ReducedPolytope, start_w: np.ndarray, seconds: float, seed: int, radius: float,
                   chains: int = 4, phases: int = 4, adapt_share: float = 0.5) -> dict:
    """MMCS-style sampling built on hopsy's billiard walk (module docstring) for about ``seconds``.

    Phase ``p`` runs ``max(dim/2, 50) 2^p`` billiard steps per chain on the polytope rounded by the
    previous phase (phase 0: unrounded, step ``2 sqrt(dim) radius``); after it the map becomes
    ``T' = chol(Sigma)`` of the phase's draws (second halves, shrunk towards the mean variance by
    ``dim / (dim + n_eff)``), the shift their mean and the step size twice the largest distance of a
    draw from that mean in the new coordinates. Phases stop after ``phases`` or once they used
    ``adapt_share`` of ``seconds`` (a phase is cut to what fits, from the step time of a short first
    run); the rest of the budget is the scored run from the phases' end points.
    """
    import hopsy

    G = np.asarray(poly.G, dtype=float)
    h = np.asarray(poly.h, dtype=float)
    k = poly.dim
    T, shift = np.eye(k), np.zeros(k)
    step = 2.0 * np.sqrt(k) * radius
    points = np.repeat(np.asarray(start_w, dtype=float)[None], chains, axis=0)
    n = max(k // 2, 50)
    t_start = time.perf_counter()
    rng_seed = seed
    done_phases = 0

    def make(T, shift, step, points, seed):
        problem = hopsy.Problem(G @ T, h - G @ shift, transformation=T, shift=shift)
        mcs, rngs = hopsy.setup(problem, seed, n_chains=chains, proposal=hopsy.BilliardWalkProposal)
        for mc, x in zip(mcs, points):
            mc.proposal.stepsize = step
            mc.state = x                                    # hopsy takes states in the original space
        return mcs, rngs

    per_step = None
    while done_phases < phases and time.perf_counter() - t_start < adapt_share * seconds:
        mcs, rngs = make(T, shift, step, points, rng_seed)
        if per_step is None:                                # hopsy's billiard step costs vary 1000-fold
            t_probe = time.perf_counter()
            hopsy.sample(mcs, rngs, n_samples=2, thinning=1)
            per_step = (time.perf_counter() - t_probe) / (2 * chains)
        left = adapt_share * seconds - (time.perf_counter() - t_start)
        n = min(n, int(left / (chains * per_step)))
        if n < 2 * MIN_DRAWS:
            break
        _, w = hopsy.sample(mcs, rngs, n_samples=n, thinning=1)
        w = np.asarray(w)                                   # original (hull) coordinates
        points = w[:, -1]
        flat = w[:, n // 2:].reshape(-1, k)
        n_eff = float(np.nanmedian(ess_bulk(w)))
        cov = np.atleast_2d(np.cov(flat, rowvar=False))
        a = k / (k + max(n_eff, 1.0))
        cov = (1 - a) * cov + a * (np.trace(cov) / k) * np.eye(k)
        T = np.linalg.cholesky(0.5 * (cov + cov.T))
        shift = flat.mean(axis=0)
        z = np.linalg.solve(T, (flat - shift).T)
        step = 2.0 * float(np.sqrt((z * z).sum(axis=0)).max())
        n *= 2
        rng_seed += 1
        done_phases += 1
    adapt = time.perf_counter() - t_start
    mcs, rngs = make(T, shift, step, points, rng_seed)
    warm, n_warm = _calibrate(lambda m: hopsy.sample(mcs, rngs, n_samples=m, thinning=1), max(seconds - adapt, 1e-3))
    per_step = warm / (chains * n_warm)
    n_draws = int((seconds - adapt - warm) / (chains * per_step))
    if n_draws < MIN_DRAWS:
        return _result("MMCS on hopsy", poly, np.empty((chains, 0, k)), setup_s=adapt, seconds=warm, warmup_s=warm,
                       steps_per_chain=n_warm, ns_per_step=1e9 * per_step, chains=chains, thinning=1,
                       note=_too_short(n_draws, chains * per_step, seconds - adapt, warm), phases=done_phases)
    t0 = time.perf_counter()
    acc, w = hopsy.sample(mcs, rngs, n_samples=n_draws, thinning=1)
    run = time.perf_counter() - t0
    w = np.asarray(w)
    return _result("MMCS on hopsy", poly, w, setup_s=adapt, seconds=warm + run, warmup_s=warm,
                   steps_per_chain=n_warm + n_draws, ns_per_step=1e9 * run / (chains * n_draws), chains=chains,
                   thinning=1, acceptance=float(np.mean(acc)), phases=done_phases,
                   max_violation=float(np.max(w @ G.T - h)))


def run_polytopewalk(poly: ReducedPolytope, start_w: np.ndarray, seconds: float, seed: int, walk: str = "dikin",
                     chains: int = 4) -> dict:
    """A polytopewalk dense barrier walk on ``poly.G w <= poly.h`` for about ``seconds`` of sampling.

    ``polytopewalk.dense.DikinWalk()`` (or ``VaidyaWalk()``, ``JohnWalk()``; default ``r = 0.5``) and
    ``walker.generateCompleteWalk(niter, start_w, G, h, burnin=0, thin=1, seed=s)``, which runs
    ``niter`` steps from ``start_w`` and returns the ``niter // thin`` kept points, shape
    (niter // thin, dim). Calibration: chain 0 from ``start_w`` with 1, 2, 4, ... steps until it
    takes ``CALIBRATION_SHARE`` of the budget (these points are discarded); then ``chains``
    independent chains, each seeded separately, each from ``start_w``, are run one after the other,
    sized to fill the rest of the budget (if that is under :data:`MIN_DRAWS` steps each, they are not
    run: ``draws`` is 0, ``min_ess`` NaN and ``note`` says why).

    Parameters
    ----------
    poly
        The reduced polytope (dense ``G``; its cones, if any, are not sampled).
    start_w
        A strictly interior point in hull coordinates, shape (dim,).
    seconds
        Wall-time budget of the sampling, calibration included.
    seed
        Seed from which the per-chain seeds are derived.
    walk
        ``"dikin"``, ``"vaidya"`` or ``"john"``.
    chains
        Number of chains.

    Returns
    -------
    dict
        As :func:`run_hopsy` (``setup_s`` is 0: the dense walks need no preprocessing), without
        ``acceptance`` (polytopewalk does not report it; ``moved`` is the share of steps that
        changed the point instead).
    """
    import polytopewalk as pw

    classes = {"dikin": pw.dense.DikinWalk, "vaidya": pw.dense.VaidyaWalk, "john": pw.dense.JohnWalk}
    if walk not in classes:
        raise ValueError(f"walk must be one of {sorted(classes)}, not {walk!r}")
    walker = classes[walk]()
    G = np.ascontiguousarray(poly.G, dtype=float)
    h = np.ascontiguousarray(poly.h, dtype=float)
    x0 = np.ascontiguousarray(start_w, dtype=float)
    seeds = _chain_seeds(seed, chains + 1)

    warm, n_warm = _calibrate(lambda n: walker.generateCompleteWalk(n, x0.copy(), G, h, burnin=0, thin=1,
                                                                    seed=seeds[-1]), seconds)
    per_step = warm / n_warm
    n_steps = int((seconds - warm) / (chains * per_step))
    if n_steps < MIN_DRAWS:
        return _result(f"polytopewalk {walk}", poly, np.empty((chains, 0, poly.dim)), setup_s=0.0, seconds=warm,
                       warmup_s=warm, steps_per_chain=0, ns_per_step=1e9 * per_step, chains=chains, thinning=1,
                       warmup_steps=n_warm, note=_too_short(n_steps, chains * per_step, seconds, warm))
    t0 = time.perf_counter()
    w = np.stack([walker.generateCompleteWalk(n_steps, x0.copy(), G, h, burnin=0, thin=1, seed=s) for s in seeds[:chains]])
    run = time.perf_counter() - t0
    moved = float(np.mean(np.any(np.diff(w, axis=1) != 0.0, axis=2)))
    return _result(f"polytopewalk {walk}", poly, w, setup_s=0.0, seconds=warm + run, warmup_s=warm,
                   steps_per_chain=n_steps, ns_per_step=1e9 * run / (chains * n_steps), chains=chains, thinning=1,
                   warmup_steps=n_warm, moved=moved, max_violation=float(np.max(w @ G.T - h)))


def _line(r: dict) -> str:
    """One printed row of a peer result."""
    moved = f"acc {r['acceptance']:.2f}" if "acceptance" in r else f"moved {r.get('moved', float('nan')):.2f}"
    line = (f"{r['sampler']:24s} {r['chains']} chains  setup {r['setup_s']:6.2f} s  sampling {r['seconds']:6.2f} s  "
            f"steps/chain {r['steps_per_chain']:9d}  {r['ns_per_step']:11.0f} ns/step  {moved}  draws {r['draws']:6d}  "
            f"min ESS {r['min_ess']:7.1f}  max R-hat {r['max_rhat']:6.3f}  ESS/s {r['ess_per_s']:8.3f}")
    if "note" in r:
        line += f"  ({r['note']})"
    elif not r["max_rhat"] < RHAT_LIMIT:
        line += f"  (R-hat >= {RHAT_LIMIT}: not mixed, ESS unreliable)"
    return line


def main() -> None:
    """Build a jammed 2D packing, reduce it and print one line per peer sampler."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=300, help="grains of the jammed 2D packing (default 300)")
    ap.add_argument("--mu", type=float, default=0.5, help="friction coefficient; 0 for frictionless (default 0.5)")
    ap.add_argument("--seconds", type=float, default=20.0, help="sampling budget per peer (default 20)")
    ap.add_argument("--seed", type=int, default=1, help="packing and sampler seed (default 1)")
    ap.add_argument("--round-max-dim", type=int, default=100, help="run hopsy.round only up to this dimension (default 100)")
    ap.add_argument("--walks", default=",".join(WALKS), help="polytopewalk walks, comma-separated (default dikin,vaidya,john)")
    args = ap.parse_args()

    t0 = time.perf_counter()
    model = build_model(jammed(args.n, 2, pressure=1e-2, seed=args.seed), mu=args.mu or None)
    poly = reduce(model)
    start = chebyshev_center(model, reduced=poly).w
    print(f"jammed 2D N={args.n} mu={args.mu}: dim {poly.dim}, {poly.G.shape[0]} inequalities, {poly.n_vars} variables, "
          f"cones {len(poly.cones)} (not sampled); model + reduce + centre {time.perf_counter() - t0:.1f} s; "
          f"budget {args.seconds:g} s per peer")
    runs = [("hopsy", {"rounded": False})]
    if poly.dim <= args.round_max_dim:
        runs.append(("hopsy", {"rounded": True}))
    runs += [("polytopewalk", {"walk": w.strip()}) for w in args.walks.split(",") if w.strip()]
    for peer, kw in runs:
        fn = run_hopsy if peer == "hopsy" else run_polytopewalk
        try:
            print(_line(fn(poly, start, args.seconds, args.seed, **kw)), flush=True)
        except Exception as exc:  # one failing peer must not stop the others
            print(f"{peer} {kw}: failed: {type(exc).__name__}: {exc}", flush=True)


if __name__ == "__main__":
    main()
