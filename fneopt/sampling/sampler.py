"""Uniform (flat-measure) samples of a force polytope or a plain conic set.

Pipeline: reduce to the affine hull (:mod:`fneopt.polytope`), Chebyshev centre
(:mod:`fneopt.center`) as the start of every chain, then one of three walks (:func:`choose_method`):

- ``billiard`` (the default): the billiard walk of :mod:`~fneopt.sampling.billiard` with rounding
  while sampling (:mod:`~fneopt.sampling.phases`: phases from the Dikin ellipsoid at the centre,
  each rounding the set from the previous one's draws, until the walk is frozen; the frozen walk's
  draws are kept, the adapting ones discarded). A trajectory crosses the set, so an effective
  sample costs a few trajectories: on a near-isostatic LAMMPS packing (2D, N = 1000, mu = 0.3,
  dimension 244, condition ~1e5) the whole run to ESS 200 and R-hat 1.01 took ~36 s where the
  overrelaxed local coordinate walk had ESS 35 after 122 s;
- ``dense``: hit-and-run along an orthonormal hull basis with the ``rounding`` option (Dikin
  ellipsoid when :func:`rounding_pays`, pilot covariance), coordinate or random directions;
- ``local``: coordinate hit-and-run along a sparse basis of local self-stress states
  (:mod:`~fneopt.sampling.local_basis`), where the billiard walk's Gram matrix would not fit.

All chains run as one batch (threads over chain groups) and are checked by the ESS / R-hat
diagnostics (:mod:`~fneopt.sampling.diagnostics`: bulk and folded ESS, rank split R-hat, a
:class:`MixingWarning` when the chains have not mixed). The measure is uniform in the scaled
variables ``x = f / force_scale`` on the hull, i.e. uniform in the forces: every valid force
network has equal weight.

Start-up costs are timed and reported (:attr:`SampleResult.timings`). With ``ess=N`` the run grows
in rounds until every variable's bulk and folded ESS reach ``N`` and its R-hat is below
``rhat_limit``; recorded draws whose autocorrelation time exceeds :data:`THIN_AT` draws are
thinned on the way (keeping the most recent), so the diagnostics and the output stay proportional
to the ESS asked for, not to the steps walked.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from fneopt.center import ChebyshevCenter, chebyshev_center, forces_in_input_order
from fneopt.errors import ModelError
from fneopt.model import ForceModel
from fneopt.polytope import ReducedPolytope, Target, reduce
from fneopt.sampling.billiard import GRAM_LIMIT_BYTES, BilliardWalk
from fneopt.sampling.diagnostics import (
    MIN_DRAWS,
    RHAT_LIMIT,
    Diagnostics,
    check_mixing,
    ess_bulk_folded_and_rhat,
    summarise,
)
from fneopt.sampling.hit_and_run import DIRECTIONS, ENGINES, HitAndRun
from fneopt.sampling.local_basis import LocalPolytope, reduce_local
from fneopt.sampling.phases import Adapted, friction_coordinates, round_while_sampling
from fneopt.sampling.rounding import Rounding, covariance_rounding, dikin_rounding
from fneopt.sampling.sparse_walk import SparseHitAndRun
from fneopt.solve import SolverOptions

ROUNDINGS = ("auto", "dikin", "covariance", "none")
#: ``billiard``: billiard walk with rounding while sampling (:mod:`~fneopt.sampling.phases`);
#: ``local``: coordinate hit-and-run along a sparse basis of local states (:mod:`~fneopt.sampling.local_basis`);
#: ``dense``: hit-and-run along an orthonormal hull basis, with the rounding option; ``auto``: see :func:`choose_method`
METHODS = ("auto", "billiard", "local", "dense")
#: with ``method="billiard"`` and ``ess``: at most this fraction of ``time_limit`` goes to the adapting phases
ADAPT_TIME_FRACTION = 0.4
#: ``method="auto"`` picks the local basis from this many force variables on
LOCAL_FROM_VARIABLES = 1000
#: local method: sweeps per cycle of overrelaxation (all but the last of every cycle reflect the point about
#: the chord's midpoint); 16 doubled the median ESS per step on a jammed 2D N = 1000 mu = 0.3 packing
OVERRELAX = 16
#: local method, default ``overrelax``: pilots of this many sweeps with and without overrelaxation decide it
OVERRELAX_PILOT_SWEEPS = 32
#: Newton iterations assumed by the cost model of the Dikin rounding (10-40 measured)
NEWTON_ITERATIONS = 30
#: the Dikin rounding is always done below this predicted cost (~0.1 s): skipping only pays at large dimension
ROUND_ALWAYS_FLOPS = 1e9
#: with ``ess=N``: assumed steps per effective sample per dimension before any is measured
STEPS_PER_ESS = 50
#: with ``ess=N``: thin the recorded draws once their autocorrelation time exceeds this (draws)
THIN_AT = 4.0
#: with ``ess=N``: thinning keeps at least this many draws (all chains) per effective sample asked for
KEEP_DRAWS = 4.0
#: with ``ess=N``: largest growth of the run per round
MAX_GROWTH = 4.0
#: with ``ess=N``: default cap on recorded draws (all chains, at the base thinning)
MAX_SAMPLES = 2_000_000
#: variables of smallest ESS named in the summary
SLOWEST = 5
#: rows (draws) per block when forces are computed from the reduced coordinates
_ROW_BLOCK = 4096
#: variables per block of the diagnostics
_VAR_BLOCK = 2048


@dataclass(frozen=True, eq=False)
class SampleResult:
    """Draws of a sampling run, in chain-major order.

    Attributes
    ----------
    w
        Hull coordinates of every draw, shape (rows, dim); rows hold chain 0's draws in draw
        order, then chain 1's, and so on. :attr:`x` (full space) and :meth:`fn` are computed from
        them on demand.
    chain
        Chain id of each row, shape (rows,).
    diagnostics
        Bulk ESS and split R-hat of every variable over the common length of the chains.
    center
        The Chebyshev centre the chains started from (when they did).
    rounding
        The rounding transform (None without rounding).
    poly
        The reduced set that was sampled.
    thin
        Hit-and-run steps per recorded draw.
    burn_in
        Steps per chain discarded after the pilots (pilot steps are in ``rounding.steps``).
    direction
        ``coordinate`` or ``random``.
    seconds
        Wall time of the whole run: hull, centre, rounding, sampling and diagnostics.
    model
        The force model, if the target was one (for :meth:`fn` and :meth:`ft`).
    timings
        Seconds per stage: ``reduce``, ``centre``, ``rounding``, ``sampling``, ``diagnostics``.
    steps
        Hit-and-run steps per chain after burn-in.
    ess_target
        The ``ess`` the run was asked for (None: a fixed number of samples).
    rounding_choice
        How the rounding was chosen: the option, and for ``auto`` the predicted costs.
    overrelax
        Sweeps per overrelaxation cycle of the local walk (0: none).
    method
        The walk: ``billiard``, ``local`` or ``dense`` (hit-and-run).
    walk
        Billiard runs: trajectories, reflections and rejected trajectories over every chain.
    """

    w: np.ndarray
    chain: np.ndarray
    diagnostics: Diagnostics
    center: ChebyshevCenter | None
    rounding: Rounding | None
    poly: ReducedPolytope | LocalPolytope
    thin: int
    burn_in: int
    direction: str
    seconds: float
    model: ForceModel | None
    timings: dict[str, float] = field(default_factory=dict)
    steps: int = 0
    ess_target: float | None = None
    rounding_choice: dict[str, Any] = field(default_factory=dict)
    overrelax: int = 0
    method: str = "dense"
    walk: dict[str, Any] = field(default_factory=dict)

    @property
    def n_chains(self) -> int:
        return int(self.chain.max()) + 1 if self.chain.size else 0

    @cached_property
    def x(self) -> np.ndarray:
        """Scaled full-space variables of every draw, (rows, n_vars), in the target's layout."""
        return self.poly.to_full(self.w)

    def columns(self, index: np.ndarray, dtype: type = np.float64) -> np.ndarray:
        """Scaled variables ``index`` of every draw, (rows, len(index)), computed in row blocks."""
        index = np.asarray(index, dtype=np.int64)
        out = np.empty((self.w.shape[0], index.size), dtype=dtype)
        for a in range(0, self.w.shape[0], _ROW_BLOCK):
            out[a:a + _ROW_BLOCK] = self.poly.full_columns(self.w[a:a + _ROW_BLOCK], index)
        return out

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

    def load_bearing_forces(self, dtype: type = np.float32) -> tuple[np.ndarray, np.ndarray | None]:
        """``fn`` (rows, M) and ``ft`` (rows, M, d - 1) or None of the model's (load-bearing) contacts.

        Force units, in the model's contact order (input ids: ``model.network.contact_id``),
        computed block-wise from :attr:`w` without forming :attr:`x`.
        """
        if self.model is None:
            raise ModelError("forces need a force model; this run sampled a plain set")
        m, nt, scale = self.model.n_contacts, self.model.n_tangential, self.model.force_scale
        fn = self.columns(np.arange(m), np.float64)
        fn *= scale
        if not nt:
            return fn.astype(dtype, copy=False), None
        ft = self.columns(np.arange(m, (nt + 1) * m), np.float64) * scale
        ft = ft.reshape(-1, nt, m).transpose(0, 2, 1)
        return fn.astype(dtype, copy=False), np.ascontiguousarray(ft, dtype=dtype)

    def max_violation(self) -> dict[str, float]:
        """Worst constraint residuals over every draw, scaled variables (absolute)."""
        form = self.poly.form
        eq = lin = cone = 0.0
        for a in range(0, self.w.shape[0], _ROW_BLOCK):
            x = self.poly.to_full(self.w[a:a + _ROW_BLOCK])
            eq = max(eq, float(np.abs(form.A_eq @ x.T - form.b_eq[:, None]).max(initial=0.0)))
            lin = max(lin, float((form.G @ x.T - form.h[:, None]).max(initial=0.0)))
            if form.n_cones:
                xt = np.linalg.norm(x[:, form.cone_tangent], axis=2)
                cone = max(cone, float(np.max(xt - form.mu * x[:, form.cone_normal], initial=0.0)))
        return {"equality": eq, "inequality": lin, "cone": cone}

    def slowest(self, count: int = SLOWEST) -> list[dict[str, Any]]:
        """The ``count`` variables of smallest bulk ESS: contact id and component (or index), ESS, R-hat."""
        ess, rhat = self.diagnostics.ess, self.diagnostics.rhat
        order = [int(v) for v in np.argsort(np.where(np.isfinite(ess), ess, np.inf))[:count] if np.isfinite(ess[v])]
        out = []
        for v in order:
            row: dict[str, Any] = {"ess": float(ess[v]), "rhat": float(rhat[v])}
            if self.model is not None:
                m = self.model.n_contacts
                row.update(contact=int(self.model.network.contact_id[v % m]),
                           component=self.model.component_names[v // m])
            else:
                row["variable"] = v
            out.append(row)
        return out

    def summary(self) -> dict[str, Any]:
        """The run in plain values: sizes, walk, rounding, diagnostics, timings, worst residuals.

        When the chains are too short for the diagnostics (fewer than
        :data:`~fneopt.sampling.diagnostics.MIN_DRAWS` draws each) ``diagnostics_available`` is
        False and ``min_ess``, ``max_rhat`` and ``ess_per_second`` are None.
        """
        d = self.diagnostics
        available = d.enough_draws
        out: dict[str, Any] = {
            "rows": int(self.w.shape[0]),
            "chains": self.n_chains,
            "dimension": self.poly.dim,
            "hull": self.poly.hull_method,
            "method": self.method,
            "walk": dict(self.walk),
            "overrelax": self.overrelax,
            "local_basis": self.poly.local.as_dict() if isinstance(self.poly, LocalPolytope) else None,
            "thin": self.thin,
            "burn_in": self.burn_in,
            "steps_per_chain": self.steps,
            "direction": self.direction,
            "rounding": None if self.rounding is None else {
                "rounds": self.rounding.rounds, "condition_w": self.rounding.condition_w,
                "condition_z": self.rounding.condition_z, "pilot_steps": self.rounding.steps},
            "rounding_choice": self.rounding_choice,
            "ess_target": self.ess_target,
            **d.as_dict(),
            "diagnostics_available": available,
            "ess_per_second": d.min_ess / self.seconds if self.seconds > 0 else float("nan"),
            "seconds": self.seconds,
            "timings": dict(self.timings),
            "max_violation": self.max_violation(),
            "slowest": self.slowest(),
        }
        if not available:
            out.update(min_ess=None, max_rhat=None, ess_per_second=None)
        if self.center is not None:
            out["center_radius"] = self.center.radius
        return out


def rounding_pays(poly: ReducedPolytope, run_steps: float) -> tuple[bool, dict[str, float]]:
    """Whether the Dikin rounding is predicted to cost less than half of a run of ``run_steps`` steps.

    Flop model (deterministic, so the choice does not depend on the machine's load): the rounding
    is :data:`NEWTON_ITERATIONS` barrier Hessians and solves, ``rows dim^2 + dim^3 / 3`` each; the
    run, ``run_steps`` coordinate steps (all chains) of ``rows`` divisions and updates each. The
    unrounded walk needs about as many more steps as the rounding saves (9x on a jammed 300-disk
    packing, never less than 2x on the packings tried), hence the factor one half. Below
    :data:`ROUND_ALWAYS_FLOPS` the rounding is always done.
    """
    m, k = poly.G.shape[0] + 3 * len(poly.cones), poly.dim
    cost_round = NEWTON_ITERATIONS * (m * k * k + k ** 3 / 3.0)
    cost_run = float(run_steps) * max(m, 1)
    return cost_round <= max(0.5 * cost_run, ROUND_ALWAYS_FLOPS), {"predicted_rounding_flops": float(cost_round),
                                          "predicted_run_flops": cost_run}


def predicted_gram_bytes(target: Target) -> float:
    """Bytes of the billiard walk's Gram matrix, from the target's inequality rows and cones (an upper
    bound: the hull drops rows that are constant or implicit equalities on it)."""
    lb, ub = np.asarray(target.lb, dtype=float), np.asarray(target.ub, dtype=float)
    rows = target.G.shape[0] + int(np.isfinite(lb).sum()) + int(np.isfinite(ub).sum())
    rows += 3 * len(np.asarray(target.soc_normal).reshape(-1))
    return 8.0 * rows * rows


def choose_method(target: Target, method: str, rounding: str, direction: str) -> str:
    """``billiard``, ``local`` or ``dense`` for ``method``.

    ``auto`` is ``billiard`` (rounding while sampling, :mod:`~fneopt.sampling.phases`) unless a
    rounding or random directions (options of the dense hit-and-run) were asked for, or its Gram
    matrix would exceed :data:`~fneopt.sampling.billiard.GRAM_LIMIT_BYTES`; then ``local`` from
    :data:`LOCAL_FROM_VARIABLES` variables on without cones, else ``dense``.

    Raises
    ------
    ModelError
        An unknown method, or ``local`` / ``billiard`` with a rounding or random directions.
    """
    if method not in METHODS:
        raise ModelError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    dense_only = rounding in ("dikin", "covariance") or direction == "random"
    if method == "local" and dense_only:
        raise ModelError("method 'local' walks coordinate axes of the local basis without rounding: "
                         "use rounding='none' or 'auto' and direction='coordinate', or method='dense'")
    if method == "billiard" and dense_only:
        raise ModelError("method 'billiard' rounds while it samples and draws its own directions: "
                         "use rounding='auto' and direction='coordinate', or method='dense'")
    if method == "auto":
        if not dense_only and predicted_gram_bytes(target) <= GRAM_LIMIT_BYTES:
            return "billiard"
        cones = len(np.asarray(target.soc_normal).reshape(-1)) > 0
        return "local" if target.n_vars >= LOCAL_FROM_VARIABLES and not dense_only and not cones else "dense"
    return method


def sample(
    target: Target,
    n_samples: int | None = None,
    *,
    seed: int | np.random.Generator,
    chains: int = 4,
    thin: int | None = None,
    burn_in: int | None = None,
    direction: str = "coordinate",
    rounding: str = "auto",
    start: np.ndarray | None = None,
    solver: str = "auto",
    options: SolverOptions | None = None,
    reduced: ReducedPolytope | None = None,
    warn: bool = True,
    rhat_limit: float = RHAT_LIMIT,
    ess_limit: float | None = None,
    engine: str = "numba",
    method: str = "auto",
    overrelax: int | None = None,
    ess: float | None = None,
    max_samples: int | None = None,
    time_limit: float | None = None,
    threads: int | None = None,
    progress: Callable[[float, str], None] | None = None,
) -> SampleResult:
    """Draw uniform samples of a force model or a plain conic set.

    Parameters
    ----------
    target
        :class:`~fneopt.model.ForceModel` or :class:`~fneopt.solve.ConicProblem` (bounded).
    n_samples
        Total number of recorded draws over all chains (chain lengths differ by at most one).
        Required unless ``ess`` is given. The ESS and R-hat need
        :data:`~fneopt.sampling.diagnostics.MIN_DRAWS` (8) draws in every chain: with fewer the
        draws are returned with NaN diagnostics (``diagnostics.enough_draws`` False) and a
        :class:`~fneopt.sampling.diagnostics.MixingWarning` says so.
    seed
        Integer seed or a numpy Generator; the run is reproducible given it and the options
        (not on ``threads``).
    chains
        Independent chains, run as one batch.
    thin
        Steps per recorded draw (default ``dim``: one sweep of coordinate directions); with
        ``ess`` the starting value, grown by the thinning of the draws (module docstring).
    burn_in
        Steps per chain discarded before recording (after any rounding pilots); default: a
        tenth of the run, at least 10 sweeps (``10 dim`` steps).
    direction
        ``coordinate`` (axes of the rounded coordinates, cyclic) or ``random``.
    rounding
        ``auto`` (``dikin`` when :func:`rounding_pays`, else ``none``), ``dikin`` (the barrier's
        Dikin ellipsoid at the analytic centre), ``covariance`` (Dikin, then refined by the
        covariance of pilot runs, which also serve as burn-in) or ``none``
        (:mod:`~fneopt.sampling.rounding`).
    start
        Start points, full-space scaled variables, shape (chains, n_vars) or (n_vars,), strictly
        inside; default: the Chebyshev centre for every chain.
    solver, options
        For the hull (implicit equalities) and the centre.
    reduced
        A precomputed :func:`~fneopt.polytope.reduce` of ``target``.
    warn
        Emit a :class:`~fneopt.sampling.diagnostics.MixingWarning` when R-hat exceeds
        ``rhat_limit``, the smallest bulk ESS is below ``ess_limit`` (default 100 per chain;
        ``ess`` when given) or the chains are too short for either (``n_samples`` below
        ``MIN_DRAWS * chains``).
    engine
        ``numba`` (compiled coordinate steps, the default) or ``numpy`` (the vectorised reference);
        see :mod:`~fneopt.sampling.hit_and_run`. Both sample the same chain up to rounding. The
        local method always runs compiled.
    method
        ``local`` (coordinate steps along a sparse basis of local self-stress states,
        :mod:`~fneopt.sampling.local_basis`: a step costs the rows a state touches), ``dense``
        (an orthonormal hull basis, with ``rounding``) or ``auto`` (:func:`choose_method`).
    overrelax
        Local method: in every ``overrelax`` sweeps of the axes, all but the last move each point to
        its mirror image about the chord's midpoint (a measure-preserving involution: overrelaxation),
        the last draws uniformly. Default :data:`OVERRELAX`; 0 or 1: plain hit-and-run.
    ess
        Run until every variable's bulk ESS is at least this and every R-hat below
        ``rhat_limit`` (or ``max_samples`` is reached, with a warning).
    max_samples
        With ``ess``: cap on the draws (all chains) at the starting thinning; default
        :data:`MAX_SAMPLES`.
    time_limit
        With ``ess``: start no new round once the run has taken this many seconds (the diagnostics
        say what was reached; a :class:`MixingWarning` when short of the targets).
    threads
        Threads of the compiled engine (default: the cores this process may use).
    progress
        ``progress(fraction, text)``, called as the run advances (fraction of the planned steps,
        or with ``ess`` of the ESS asked for).

    Raises
    ------
    ModelError
        Bad options, an unbounded or zero-dimensional set, a start point outside.
    InfeasibleError
        The set is empty.
    """
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    if rounding not in ROUNDINGS:
        raise ModelError(f"rounding must be one of {', '.join(ROUNDINGS)}, got {rounding!r}")
    if direction not in DIRECTIONS:
        raise ModelError(f"direction must be one of {', '.join(DIRECTIONS)}, got {direction!r}")
    if engine not in ENGINES:
        raise ModelError(f"engine must be one of {', '.join(ENGINES)}, got {engine!r}")
    if ess is None and (n_samples is None or int(n_samples) < 1):
        raise ModelError(f"need n_samples >= 1 (or an ess target), got {n_samples}")
    if ess is not None and not float(ess) > 0:
        raise ModelError(f"ess must be positive, got {ess}")
    if time_limit is not None and (ess is None or not float(time_limit) > 0):
        raise ModelError(f"time_limit needs an ess target and must be positive, got {time_limit}")
    if int(chains) < 1:
        raise ModelError(f"need chains >= 1, got {chains}")
    if reduced is not None:
        kind = "local" if isinstance(reduced, LocalPolytope) else "a dense hull"
        if (kind == "local") != (method == "local") and method != "auto":
            raise ModelError(f"method {method!r} does not walk the given reduced set ({kind}): "
                             "leave method='auto' or pass the matching reduction")
        if kind == "local":
            method = "local"
    method = choose_method(target, method, rounding, direction)
    if overrelax is not None and (int(overrelax) < 0 or (method != "local" and int(overrelax) > 1)):
        raise ModelError(f"overrelax must be >= 0 and applies to the local method only, got {overrelax} "
                         f"with method {method!r}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    if reduced is not None:
        poly = reduced
    else:
        poly = reduce_local(target, solver, options) if method == "local" else reduce(target, solver, options)
    timings["reduce"] = time.perf_counter() - t0
    local = isinstance(poly, LocalPolytope)
    k = poly.dim
    if k == 0:
        raise ModelError("the feasible set is a single point (dimension 0): there is nothing to sample")
    t = time.perf_counter()
    center = None
    if start is None and local:
        w_start = np.repeat(poly.start[None, :], chains, axis=0)     # the analytic centre
    elif start is None:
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
    timings["centre"] = time.perf_counter() - t
    billiard = method == "billiard"
    # a billiard step is a whole trajectory, which crosses the set: one per draw
    thin = int(thin) if thin else (1 if billiard else k)
    if thin < 1:
        raise ModelError(f"thin must be >= 1, got {thin}")
    if ess is None:
        per_chain = -(-int(n_samples) // chains)
        planned = per_chain * thin
    else:
        per_chain = max(int(np.ceil(2.0 * float(ess) / chains)), 50)
        planned = int(float(ess) / chains * STEPS_PER_ESS * k)
    if burn_in is None:
        # billiard: the adapting phases are the burn-in
        burn_in = 0 if billiard else max(planned // 10, 10 * k)

    t = time.perf_counter()
    choice: dict[str, Any] = {"option": rounding}
    rnd = None
    reflect = 0
    adapted: Adapted | None = None
    if local:
        choice.update(chosen="none", reason="the local method walks the axes of its sparse basis")
        if overrelax is None:
            reflect, pilot = _choose_overrelax(poly, w_start, rng, threads)
            choice["overrelax_pilot"] = pilot
            w_start = pilot.pop("end")
        else:
            reflect = int(overrelax)
    elif billiard:
        radius = center.radius_scaled if center is not None else _inner_radius(poly, w_start)
        scaled = friction_coordinates(poly)
        if scaled is not None:
            # tiny friction: walk where the Coulomb slabs are as wide as the normal forces' range
            poly, M = scaled
            w_start = np.linalg.solve(M, w_start.T).T
            choice["coordinates"] = "friction-scaled (tangential forces over mu)"
        adapt_deadline = None
        if time_limit is not None:
            adapt_deadline = t0 + ADAPT_TIME_FRACTION * float(time_limit)
        # chains start at the analytic centre unless the caller gave start points
        adapted = round_while_sampling(poly, w_start, radius, rng, threads=threads, deadline=adapt_deadline, ess=ess,
                                       max_trajectories=None if ess is not None else planned, recentre=start is None)
        rnd = Rounding(adapted.walker.T, len(adapted.phases), adapted.condition_w, adapted.phases[-1].condition_z,
                       sum(p.trajectories for p in adapted.phases))
        choice.update(chosen="while sampling", reason="billiard phases, each rounding the set from the one before",
                      start="analytic centre" if start is None else "the given start points", **adapted.as_dict())
    else:
        if rounding == "auto":
            pays, costs = rounding_pays(poly, chains * (planned + burn_in))
            choice.update(costs, chosen="dikin" if pays else "none")
            rounding = "dikin" if pays else "none"
        # the start points are checked (strictly inside) before any rounding uses them
        pilots = HitAndRun(poly, None, direction, engine=engine, threads=threads).start(w_start)
        if rounding in ("dikin", "covariance"):
            rnd = dikin_rounding(poly, w_start[0])
        if rounding == "covariance":
            rnd, pilots = covariance_rounding(poly, pilots, rng, transform=rnd.transform,
                                              max_steps=max(planned // 5, 20 * k), engine=engine)
            w_start = pilots.w
    timings["rounding"] = time.perf_counter() - t

    t = time.perf_counter()
    initial = None
    phase_seconds_per_step = None
    if adapted is not None:
        walker, state = adapted.walker, adapted.state
        initial = adapted.draws[:, ::thin] if thin > 1 else adapted.draws
        last = adapted.phases[-1]
        phase_seconds_per_step = last.seconds / max(last.trajectories, 1)
    elif local:
        walker = SparseHitAndRun(poly, threads=threads, reflect=reflect)
        state = walker.start(w_start)
    else:
        walker = HitAndRun(poly, None if rnd is None else rnd.transform, direction, engine=engine, threads=threads)
        state = walker.start(w_start)
    if burn_in:
        walker.run(state, int(burn_in), int(burn_in) + 1, rng)
    diag_seconds = 0.0
    if ess is None:
        total = per_chain * thin

        def tick(done: int) -> None:
            if progress is not None:
                progress(done / total, f"{done}/{total} steps per chain")

        w = walker.run(state, total, thin, rng, callback=tick)            # (chains, per_chain, k)
        steps = total
        timings["sampling"] = time.perf_counter() - t
        lengths = [per_chain - (1 if c >= chains - (per_chain * chains - int(n_samples)) else 0)
                   for c in range(chains)]
        td = time.perf_counter()
        diag = _diagnose(poly, w[:, :min(lengths)], rhat_limit, ess_limit)
        diag_seconds = time.perf_counter() - td
    else:
        deadline = None if time_limit is None else t0 + float(time_limit)
        w, thin, steps, diag, diag_seconds = _run_to_ess(poly, walker, state, rng, float(ess), per_chain, thin,
                                                        max_samples or MAX_SAMPLES, rhat_limit, progress, deadline,
                                                        initial, phase_seconds_per_step)
        lengths = [w.shape[1]] * chains
        timings["sampling"] = time.perf_counter() - t - diag_seconds
    timings["diagnostics"] = diag_seconds
    w_rows = np.concatenate([w[c, :lengths[c]] for c in range(chains)])
    chain = np.concatenate([np.full(lengths[c], c, dtype=np.int64) for c in range(chains)])
    if warn:
        check_mixing(diag, stacklevel=2)
    return SampleResult(w=w_rows, chain=chain, diagnostics=diag, center=center, rounding=rnd, poly=poly, thin=thin,
                        burn_in=int(burn_in), direction=direction, seconds=time.perf_counter() - t0,
                        model=target if isinstance(target, ForceModel) else None, timings=timings, steps=int(steps),
                        ess_target=None if ess is None else float(ess), rounding_choice=choice,
                        overrelax=reflect, method=method, walk=_walk_counts(walker, state))


def _run_to_ess(poly: ReducedPolytope | LocalPolytope, walker: HitAndRun | SparseHitAndRun | BilliardWalk, state,
                rng: np.random.Generator, target: float, per_chain: int, thin: int, max_samples: int,
                rhat_limit: float, progress: Callable[[float, str], None] | None, deadline: float | None = None,
                initial: np.ndarray | None = None, seconds_per_step: float | None = None
                ) -> tuple[np.ndarray, int, int, Diagnostics, float]:
    """Grow the run in rounds until min ESS (bulk and folded) >= ``target`` and max R-hat < ``rhat_limit``
    (or ``max_samples`` draws, or the ``deadline`` of ``time.perf_counter()`` passed).

    ``initial`` (chains, draws, dim): draws of the same walk already made (at thinning ``thin``),
    which the run continues; ``seconds_per_step``: the walk's measured time per step of every
    chain, if known (the billiard phases'), so that even the first round keeps the ``deadline``.
    Returns the draws (chains, draws, dim), the final thinning, steps per chain, the diagnostics
    and the seconds spent in them.
    """
    chains = state.w.shape[0]
    base_thin = thin
    max_steps = max(int(max_samples) // chains, 1) * base_thin
    w = np.empty((chains, 0, poly.dim)) if initial is None else np.ascontiguousarray(initial)
    steps = 0 if initial is None else w.shape[1] * thin
    if initial is not None and w.shape[1] >= MIN_DRAWS:
        # the walk's own draws so far: the first round only adds what they lack
        td = time.perf_counter()
        diag0 = _diagnose(poly, w, rhat_limit, target)
        diag_seconds0 = time.perf_counter() - td
        min0 = diag0.min_ess if np.isfinite(diag0.min_ess) else 0.0
        if (min0 >= target and diag0.max_rhat < rhat_limit) or (deadline is not None
                                                                and time.perf_counter() >= deadline):
            return w, thin, steps, diag0, diag_seconds0
        growth = min(max(target / max(min0, 1.0) * 1.2, 1.25), MAX_GROWTH)
        per_chain = max(int(np.ceil(w.shape[1] * (growth - 1.0))), 4)
    diag_seconds = diag_seconds0 if initial is not None and w.shape[1] >= MIN_DRAWS else 0.0
    new = per_chain
    while True:
        n_steps = min(new * thin, max_steps - steps)
        if deadline is not None and seconds_per_step is not None:
            # the round ends near the deadline (at least one draw): a time limit is a promise
            n_steps = min(n_steps, max(int((deadline - time.perf_counter()) / seconds_per_step), thin))
        n_steps -= n_steps % thin
        if n_steps <= 0:
            break
        t_round = time.perf_counter()
        w = np.concatenate([w, walker.run(state, n_steps, thin, rng)], axis=1)
        seconds_per_step = (time.perf_counter() - t_round) / n_steps
        steps += n_steps
        td = time.perf_counter()
        diag = _diagnose(poly, w, rhat_limit, target)
        diag_seconds += time.perf_counter() - td
        min_ess = diag.min_ess if np.isfinite(diag.min_ess) else 0.0
        if progress is not None:
            progress(min(min_ess / target, 1.0), f"min ESS {min_ess:.0f}/{target:g}, max R-hat {diag.max_rhat:.4f}")
        if min_ess >= target and diag.max_rhat < rhat_limit:
            return w, thin, steps, diag, diag_seconds
        if deadline is not None and time.perf_counter() >= deadline:
            if progress is not None:
                progress(min(min_ess / target, 1.0), "stopped at the time limit")
            return w, thin, steps, diag, diag_seconds
        n = w.shape[1]
        tau = chains * n / max(min_ess, 1.0)                  # autocorrelation time, in draws
        # thin only while at least KEEP_DRAWS x target draws stay (an early ESS is an underestimate:
        # thinning by it would cap the ESS the kept draws can show at their number)
        f = int(min(tau / (THIN_AT / 2), chains * n / (KEEP_DRAWS * target)))
        if tau > THIN_AT and f >= 2:
            w = np.ascontiguousarray(w[:, (n - 1) % f::f])   # keep the newest draw: equal spacing goes on
            thin *= f
        growth = min(max(target / max(min_ess, 1.0) * 1.2, 1.25), MAX_GROWTH)
        new = max(int(np.ceil(w.shape[1] * (growth - 1.0))), 4)
    td = time.perf_counter()
    diag = _diagnose(poly, w, rhat_limit, target)              # of the draws as kept
    diag_seconds += time.perf_counter() - td
    if progress is not None:
        progress(1.0, "stopped at max_samples")
    return w, thin, steps, diag, diag_seconds


def _diagnose(poly: ReducedPolytope | LocalPolytope, w: np.ndarray, rhat_limit: float, ess_limit: float | None) -> Diagnostics:
    """Bulk ESS and R-hat of every full-space variable of draws ``w`` (chains, draws, dim), in blocks.

    Chains shorter than :data:`~fneopt.sampling.diagnostics.MIN_DRAWS` get NaN figures without
    being transformed (no draws may be there at all).
    """
    n = poly.n_vars
    ess = np.full(n, np.nan)
    folded = np.full(n, np.nan)
    r = np.full(n, np.nan)
    if w.shape[1] >= MIN_DRAWS:
        for a in range(0, n, _VAR_BLOCK):
            idx = slice(a, min(a + _VAR_BLOCK, n))
            ess[idx], folded[idx], r[idx] = ess_bulk_folded_and_rhat(poly.full_columns(w, idx))
    return summarise(ess, r, int(w.shape[0]), int(w.shape[1]), rhat_limit, ess_limit, folded)


def _choose_overrelax(poly: LocalPolytope, w_start: np.ndarray, rng: np.random.Generator, threads: int | None
                      ) -> tuple[int, dict[str, Any]]:
    """:data:`OVERRELAX` or 0: whichever gives the larger median folded ESS per step in two pilots of
    :data:`OVERRELAX_PILOT_SWEEPS` sweeps from ``w_start`` (overrelaxation can raise the bulk ESS of a
    coordinate while it leaves the spread wrong, so the folded ESS decides). The pilots are burn-in:
    the returned dict holds their figures and, under ``end``, where the chosen pilot's chains stopped."""
    from fneopt.sampling.diagnostics import ess_folded

    k = poly.dim
    steps = OVERRELAX_PILOT_SWEEPS * k
    record = max(1, k // 4)
    figures: dict[str, Any] = {}
    ends = {}
    for reflect in (OVERRELAX, 0):
        walker = SparseHitAndRun(poly, threads=threads, reflect=reflect)
        state = walker.start(w_start)
        draws = walker.run(state, steps, record, rng)
        folded = ess_folded(poly.full_columns(draws, slice(0, poly.n_vars)))
        figures[f"median_folded_ess_overrelax_{reflect}"] = float(np.nanmedian(folded)) if np.isfinite(folded).any() else 0.0
        ends[reflect] = state.w.copy()
    best = OVERRELAX if figures[f"median_folded_ess_overrelax_{OVERRELAX}"] > figures["median_folded_ess_overrelax_0"] else 0
    figures.update(sweeps=OVERRELAX_PILOT_SWEEPS, chosen=best, end=ends[best])
    return best, figures


def _walk_counts(walker: HitAndRun | SparseHitAndRun | BilliardWalk, state) -> dict[str, Any]:
    """Billiard trajectories, reflections per trajectory, rejected trajectories and the mean length
    (after the adapting phases); empty for hit-and-run."""
    if not isinstance(walker, BilliardWalk):
        return {}
    traj, refl, rejected = (int(v) for v in state.counts.sum(axis=0))
    return {"trajectories": traj, "reflections_per_trajectory": refl / traj if traj else float("nan"),
            "rejected": rejected, "length": walker.length}


def _inner_radius(poly: ReducedPolytope, w: np.ndarray) -> float:
    """Distance from the first start point to the nearest linear facet (unit rows), in ``w``: the
    first billiard length's scale when the caller gave the start points."""
    slack = poly.linear_slack(w[0]) / np.maximum(poly.row_norm, 1e-300)
    return float(slack.min(initial=1.0))
