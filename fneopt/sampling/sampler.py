"""Uniform (flat-measure) samples of a force polytope or a plain conic set.

Pipeline: reduce to the affine hull (:mod:`fneopt.polytope`), Chebyshev centre
(:mod:`fneopt.center`) as the start of every chain, covariance rounding by pilot runs
(:mod:`~fneopt.sampling.rounding`; the pilots double as burn-in), then hit-and-run
(:mod:`~fneopt.sampling.hit_and_run`) of all chains as one batch, thinned, and the ESS / R-hat
diagnostics (:mod:`~fneopt.sampling.diagnostics`) with a :class:`MixingWarning` when the chains
have not mixed. The measure is uniform in the scaled variables ``x = f / force_scale`` on the
hull, i.e. uniform in the forces: every valid force network has equal weight.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from fneopt.center import ChebyshevCenter, chebyshev_center, forces_in_input_order
from fneopt.errors import ModelError
from fneopt.model import ForceModel
from fneopt.polytope import ReducedPolytope, Target, reduce
from fneopt.sampling.diagnostics import RHAT_LIMIT, Diagnostics, check_mixing, diagnose
from fneopt.sampling.hit_and_run import DIRECTIONS, ENGINES, HitAndRun
from fneopt.sampling.rounding import Rounding, covariance_rounding, dikin_rounding
from fneopt.solve import SolverOptions

ROUNDINGS = ("dikin", "covariance", "none")


@dataclass(frozen=True, eq=False)
class SampleResult:
    """Draws of a sampling run, in chain-major order.

    Attributes
    ----------
    x
        Scaled variables of every draw, shape (rows, n_vars), in the target's layout. Rows hold
        chain 0's draws in draw order, then chain 1's, and so on.
    chain
        Chain id of each row, shape (rows,).
    diagnostics
        Bulk ESS and split R-hat of every variable over the common length of the chains.
    center
        The Chebyshev centre the chains started from (when they did).
    rounding
        The rounding transform found by the pilots (None without rounding).
    poly
        The reduced set that was sampled.
    thin
        Hit-and-run steps per recorded draw.
    burn_in
        Steps per chain discarded after the pilots (pilot steps are in ``rounding.steps``).
    direction
        ``coordinate`` or ``random``.
    seconds
        Wall time of the whole run: hull, centre, pilots, sampling and diagnostics.
    model
        The force model, if the target was one (for :meth:`fn` and :meth:`ft`).
    """

    x: np.ndarray
    chain: np.ndarray
    diagnostics: Diagnostics
    center: ChebyshevCenter | None
    rounding: Rounding | None
    poly: ReducedPolytope
    thin: int
    burn_in: int
    direction: str
    seconds: float
    model: ForceModel | None

    @property
    def n_chains(self) -> int:
        return int(self.chain.max()) + 1 if self.chain.size else 0

    def draws(self) -> np.ndarray:
        """Draws as (chains, draws, n_vars), cut to the common chain length."""
        per = min(int(np.sum(self.chain == c)) for c in range(self.n_chains))
        return np.stack([self.x[self.chain == c][:per] for c in range(self.n_chains)])

    def fn(self) -> np.ndarray:
        """Normal forces per input contact, (rows, M_input), force units; pruned contacts are 0."""
        if self.model is None:
            raise ModelError("normal forces need a force model; this run sampled a plain set")
        return forces_in_input_order(self.model, self.x)[0]

    def ft(self) -> np.ndarray | None:
        """Tangential forces per input contact, (rows, M_input, d - 1), or None when frictionless."""
        if self.model is None:
            raise ModelError("tangential forces need a force model; this run sampled a plain set")
        return forces_in_input_order(self.model, self.x)[1]

    def max_violation(self) -> dict[str, float]:
        """Worst constraint residuals over every draw, scaled variables (absolute)."""
        form = self.poly.form
        eq = np.abs(form.A_eq @ self.x.T - form.b_eq[:, None])
        lin = form.G @ self.x.T - form.h[:, None]
        out = {"equality": float(eq.max(initial=0.0)), "inequality": float(max(0.0, lin.max(initial=0.0)))}
        cone = 0.0
        if form.n_cones:
            xt = np.linalg.norm(self.x[:, form.cone_tangent], axis=2)
            cone = float(max(0.0, np.max(xt - form.mu * self.x[:, form.cone_normal], initial=0.0)))
        out["cone"] = cone
        return out

    def summary(self) -> dict[str, Any]:
        d = self.diagnostics
        out: dict[str, Any] = {
            "rows": int(self.x.shape[0]),
            "chains": self.n_chains,
            "dimension": self.poly.dim,
            "thin": self.thin,
            "burn_in": self.burn_in,
            "direction": self.direction,
            "rounding": None if self.rounding is None else {
                "rounds": self.rounding.rounds, "condition_w": self.rounding.condition_w,
                "condition_z": self.rounding.condition_z, "pilot_steps": self.rounding.steps},
            **d.as_dict(),
            "ess_per_second": d.min_ess / self.seconds if self.seconds > 0 else float("nan"),
            "seconds": self.seconds,
            "max_violation": self.max_violation(),
        }
        if self.center is not None:
            out["center_radius"] = self.center.radius
        return out


def sample(
    target: Target,
    n_samples: int,
    *,
    seed: int | np.random.Generator,
    chains: int = 4,
    thin: int | None = None,
    burn_in: int | None = None,
    direction: str = "coordinate",
    rounding: str = "dikin",
    start: np.ndarray | None = None,
    solver: str = "auto",
    options: SolverOptions | None = None,
    reduced: ReducedPolytope | None = None,
    warn: bool = True,
    rhat_limit: float = RHAT_LIMIT,
    ess_limit: float | None = None,
    engine: str = "numba",
) -> SampleResult:
    """Draw ``n_samples`` uniform samples of a force model or a plain conic set.

    Parameters
    ----------
    target
        :class:`~fneopt.model.ForceModel` or :class:`~fneopt.solve.ConicProblem` (bounded).
    n_samples
        Total number of recorded draws over all chains (chain lengths differ by at most one).
    seed
        Integer seed or a numpy Generator; the run is reproducible given it and the options.
    chains
        Independent chains, run as one vectorised batch.
    thin
        Steps per recorded draw (default ``dim``: one sweep of coordinate directions).
    burn_in
        Steps per chain discarded before recording (after any rounding pilots); default: a
        tenth of the run, at least 10 sweeps (``10 dim`` steps).
    direction
        ``coordinate`` (axes of the rounded coordinates, cyclic) or ``random``.
    rounding
        ``dikin`` (the barrier's Dikin ellipsoid at the analytic centre), ``covariance`` (Dikin,
        then refined by the covariance of pilot runs, which also serve as burn-in) or ``none``
        (:mod:`~fneopt.sampling.rounding`).
    start
        Start points, full-space scaled variables, shape (chains, n_vars) or (n_vars,), strictly
        inside; default: the Chebyshev centre for every chain.
    solver, options
        For the hull (implicit equalities) and the centre.
    reduced
        A precomputed :func:`fneopt.polytope.reduce` of ``target``.
    warn
        Emit a :class:`~fneopt.sampling.diagnostics.MixingWarning` when R-hat exceeds
        ``rhat_limit`` or the smallest bulk ESS is below ``ess_limit`` (default 100 per chain).
    engine
        ``numba`` (compiled coordinate steps, the default) or ``numpy`` (the vectorised reference);
        see :mod:`~fneopt.sampling.hit_and_run`. Both sample the same chain up to rounding.

    Raises
    ------
    ModelError
        Bad options, an unbounded or zero-dimensional set, a start point outside.
    InfeasibleError
        The set is empty.
    """
    t0 = time.perf_counter()
    if rounding not in ROUNDINGS:
        raise ModelError(f"rounding must be one of {', '.join(ROUNDINGS)}, got {rounding!r}")
    if direction not in DIRECTIONS:
        raise ModelError(f"direction must be one of {', '.join(DIRECTIONS)}, got {direction!r}")
    if engine not in ENGINES:
        raise ModelError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    if int(n_samples) < 1 or int(chains) < 1:
        raise ModelError(f"need n_samples >= 1 and chains >= 1, got {n_samples} and {chains}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    poly = reduced if reduced is not None else reduce(target, solver, options)
    k = poly.dim
    if k == 0:
        raise ModelError("the feasible set is a single point (dimension 0): there is nothing to sample")
    center = None
    if start is None:
        center = chebyshev_center(target, solver=solver, options=options, reduced=poly)
        if center.radius_scaled <= 0:
            raise ModelError("the Chebyshev radius is 0: the set has no interior within its hull")
        w_start = np.repeat(center.w[None, :], chains, axis=0)
    else:
        x_start = np.atleast_2d(np.asarray(start, dtype=float))
        if x_start.shape[0] == 1:
            x_start = np.repeat(x_start, chains, axis=0)
        if x_start.shape != (chains, poly.n_vars):
            raise ModelError(f"start must have shape ({chains}, {poly.n_vars}), got {x_start.shape}")
        w_start = poly.to_reduced(x_start)
    thin = int(thin) if thin else k
    if thin < 1:
        raise ModelError(f"thin must be >= 1, got {thin}")
    per_chain = -(-int(n_samples) // chains)
    if burn_in is None:
        burn_in = max(per_chain * thin // 10, 10 * k)

    state = HitAndRun(poly, None, direction, engine=engine).start(w_start)
    rnd = None
    if rounding in ("dikin", "covariance"):
        rnd = dikin_rounding(poly, w_start[0])
    if rounding == "covariance":
        rnd, state = covariance_rounding(poly, state, rng, transform=rnd.transform,
                                         max_steps=max(per_chain * thin // 5, 20 * k), engine=engine)
    walker = HitAndRun(poly, None if rnd is None else rnd.transform, direction, engine=engine)
    state = walker.start(state.w)
    if burn_in:
        walker.run(state, int(burn_in), int(burn_in) + 1, rng)
    w = walker.run(state, per_chain * thin, thin, rng)            # (chains, per_chain, k)
    lengths = [per_chain - (1 if c >= chains - (per_chain * chains - int(n_samples)) else 0) for c in range(chains)]
    x_all = poly.to_full(w)
    x = np.concatenate([x_all[c, :lengths[c]] for c in range(chains)])
    chain = np.concatenate([np.full(lengths[c], c, dtype=np.int64) for c in range(chains)])
    common = min(lengths)
    diag = diagnose(x_all[:, :common], rhat_limit=rhat_limit, ess_limit=ess_limit)
    if warn:
        check_mixing(diag, stacklevel=2)
    return SampleResult(x=x, chain=chain, diagnostics=diag, center=center, rounding=rnd, poly=poly, thin=thin,
                        burn_in=int(burn_in), direction=direction, seconds=time.perf_counter() - t0,
                        model=target if isinstance(target, ForceModel) else None)
