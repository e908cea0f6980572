"""The hard-case catalogue, second part: the other entry points on the networks of ``cases.py``.

:mod:`tests.hard.cases` checks the bounds engine (``fneopt.bounds``) on every hard network; this
module runs the same networks (its builders, imported) through

- ``chebyshev_center`` (``center/...``; HiGHS and Clarabel, the two backends it is meant for):
  the centre verifies, the radius is >= 0 and equals the exact value where one is known
  (triangular lattice ``sqrt(3N / (N - 1)) <f>``, chain lattices, the groove's segment, the
  unique network's 0), else agrees between HiGHS and Clarabel; unbounded and empty sets raise a
  named error whose message says what is wrong;
- ``sample`` (``sample/...``; hull and centre by HiGHS): every draw verifies (relative residual
  <= :data:`SAMPLE_TOL`) and lies inside the per-contact HiGHS bounds (+ :data:`SAMPLE_TOL` <f>;
  vertex-exact, ``fneopt.bounds(..., exact=True, backend="highs")``, whose status must be ``exact``);
  a single-point set, an unbounded or an empty one raise a named error;
- ``max_shear`` (``shear/...``; HiGHS and Clarabel): tau_m against ``triangular_tau_m`` and the
  chain lattices' exact values, HiGHS against Clarabel, and errors where no isotropic pressure
  can be carried.

Each entry is a :class:`~tests.hard.cases.HardCase` (``check(backend) -> (got, passed,
residual)``), so ``run_case`` and ``benchmarks/hard_cases.py`` treat both catalogues alike.

Exact radii. Triangular L x L (and two copies of it in one cell, and with a rattler chain pruned):
every contact is equivalent, so the projection of ``fn_c >= 0`` onto the hull has squared length
``N_w / M``; with ``<f> = 1`` fixed by the stress trace, ``r = sqrt(M / N_w)`` at the uniform
network (tests/test_center.py). Chain lattice (L x L big disks joined by chains of ``k`` links):
the x-chains of row ``y`` carry one force ``F_y``, ``sum_y F_y = p L a``, each ``F_y`` on ``L (k + 1)``
contacts: a simplex of inradius ``p L a / sqrt(L (L - 1))`` scaled by ``sqrt(L (k + 1))``, the same
for y, so ``r = p L a sqrt((k + 1) / (L - 1))``; ft = 0 is implicit with friction. A set of
dimension 1 (groove, near-isostatic thin packing) is a segment: ``r`` is half its length,
``0.5 sqrt(sum over components (max - min)^2)``, from the closed form or the HiGHS bounds.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Callable
from functools import cache

import numpy as np
from conftest import CROSS_SOLVER_TOL, EXACT_TOL

from fneopt.center import chebyshev_center
from fneopt.errors import FneoptError, InfeasibleError, ModelError
from fneopt.model import ForceModel, build_model
from fneopt.sampling.diagnostics import MixingWarning
from fneopt.sampling.sampler import sample
from fneopt.scenes import square, triangular
from fneopt.scenes.groove import groove, groove_bounds
from fneopt.shear import max_shear, tau_upper_bound, triangular_tau_m
from fneopt.sweep import BoundsResult, bounds

from .cases import (
    NEAR_EMPTY_TOL,
    RESIDUAL,
    HardCase,
    chain_lattice,
    groove_and_pair,
    measured_stress,
    near_isostatic,
    packing_4d,
    shear_packing,
    two_lattices,
    with_rattler_chain,
)

#: the backends chebyshev_center and max_shear are checked on (OSQP is not accurate enough for a
#: radius; cvxpy is the readable reference of the same solvers)
SOLVERS = ("highs", "clarabel")
#: accepted error of a radius or centre, relative to the case's force scale <f>
RADIUS_TOL = {"highs": EXACT_TOL, "clarabel": CROSS_SOLVER_TOL}
#: every draw satisfies the model to this (relative residual), and its bounds to this times <f>
SAMPLE_TOL = 1e-9
#: exact lattice tau_m per backend: simplex vertices (~1e-15; tests/test_shear.py's 1e-8), interior point
#: at tolerance 1e-8 (measured 3e-8 below tau_m = 1 on the frictionless chain lattices)
SHEAR_EXACT_TOL = {"highs": 1e-8, "clarabel": 1e-7}
#: HiGHS against Clarabel on tau_m, relative to max(1, tau_m)
SHEAR_CROSS_TOL = 1e-6
#: short sampling runs: draws, chains, seed
N_DRAWS, N_CHAINS, SEED = 200, 2, 20240817


# ============================================================================ the models
CHAIN_L, CHAIN_P = 3, 1.0
POLY_BIG, POLY_LINKS = 10.0, (0.5,)
BRANCH_BIG, BRANCH_LINKS = 500.0, (5e-4, 5e-4)


def _tau_model(mu: float, factor: float) -> ForceModel:
    net, tau, shear = shear_packing(mu)
    return build_model(net, mu=mu or None, stress=1e-2 * (np.eye(2) + tau * factor * shear))


def _unique() -> ForceModel:
    net = near_isostatic(True)
    return build_model(net, stress=measured_stress(net))


def _thin() -> ForceModel:
    net = near_isostatic(False)
    return build_model(net, stress=measured_stress(net))


#: every model the entry points are run on, by case name (built once, see :func:`model`)
MODELS: dict[str, Callable[[], ForceModel]] = {
    "triangular-degenerate": lambda: build_model(triangular(6)),
    "near-isostatic-unique": _unique,
    "near-isostatic-thin": _thin,
    "collinear-groove": lambda: build_model(groove(1e-3, 1.0)),
    "collinear-groove-mu-1e-6": lambda: build_model(groove(1e-3, 1.0), mu=1e-6),
    "polydisperse-1:20": lambda: build_model(chain_lattice(CHAIN_L, POLY_BIG, POLY_LINKS), pressure=CHAIN_P),
    "polydisperse-1:20-mu-0.5": lambda: build_model(chain_lattice(CHAIN_L, POLY_BIG, POLY_LINKS), mu=0.5,
                                                    pressure=CHAIN_P),
    "branch-1e-3..1e3": lambda: build_model(chain_lattice(CHAIN_L, BRANCH_BIG, BRANCH_LINKS), pressure=CHAIN_P),
    "branch-1e-3..1e3-mu-0.5": lambda: build_model(chain_lattice(CHAIN_L, BRANCH_BIG, BRANCH_LINKS), mu=0.5,
                                                   pressure=CHAIN_P),
    "mu-1e-8-groove": lambda: build_model(groove(90.0, 1.0), mu=1e-8),
    "mu-1e-8-triangular": lambda: build_model(triangular(4), mu=1e-8),
    "mu-1e6-groove": lambda: build_model(groove(90.0, 1.0), mu=1e6),
    "mu-1e6-triangular": lambda: build_model(triangular(4), mu=1e6),
    "tau-1e-6-below-tau_m": lambda: _tau_model(0.0, 1 - 1e-6),
    "tau-1e-6-below-tau_m-mu-0.5": lambda: _tau_model(0.5, 1 - 1e-6),
    "tau-1e-4-beyond-tau_m": lambda: _tau_model(0.0, 1 + 1e-4),
    "tau-1e-4-beyond-tau_m-mu-0.5": lambda: _tau_model(0.5, 1 + 1e-4),
    "disconnected-periodic": lambda: build_model(two_lattices(4)),
    "disconnected-open": lambda: build_model(groove_and_pair(2.5), mu=0.3),
    "floating-cluster-net-load": lambda: build_model(groove_and_pair(2.5, net_load=0.1), mu=0.3),
    "rattler-chain": lambda: build_model(with_rattler_chain(4, 5)),
    "N=1e4-square": lambda: build_model(square(100)),
    "4d-packing": lambda: build_model(packing_4d()),
}


@cache
def model(name: str) -> ForceModel:
    """The model of a case (cached: models are immutable)."""
    return MODELS[name]()


#: contacts whose HiGHS bounds the sampler is checked against (None: all); large frictional cases use a subset
BOUND_CONTACTS: dict[str, int] = {"tau-1e-6-below-tau_m": 12, "tau-1e-6-below-tau_m-mu-0.5": 8, "4d-packing": 12}


@cache
def highs_bounds(name: str) -> BoundsResult:
    """Per-contact vertex-exact HiGHS bounds of a case (the sampler's reference), on every contact or a subset.

    A reference is only one when the engine proves it (status ``exact``: every bound a vertex, certified to
    the default error); the checks that use it fail otherwise (the old sweep raised instead)."""
    m = model(name)
    k = BOUND_CONTACTS.get(name)
    contacts = None if k is None else m.network.contact_id[:: max(1, m.n_contacts // k)]
    return bounds(m, exact=True, backend="highs", contacts=contacts)


def force_scale(result: BoundsResult) -> float:
    """<f>: mean midrange of the normal-force bounds of the load-bearing contacts."""
    n = result.for_component("n")
    n = n[n["status"] != "rattler"]
    mid = 0.5 * (n["min"] + n["max"]).to_numpy()
    return float(np.mean(mid[np.isfinite(mid)]))


# ============================================================================ shared checks
def expect(error: type[FneoptError], pattern: str, action: Callable[[], object]) -> tuple[str, bool, float]:
    """``action`` must raise ``error`` with a message matching ``pattern`` (case-insensitive regex)."""
    try:
        action()
    except error as exc:
        text = str(exc)
        return f"{type(exc).__name__}: {text[:100]}", re.search(pattern, text, re.IGNORECASE) is not None, 0.0
    except FneoptError as exc:
        return f"wrong error {type(exc).__name__}: {str(exc)[:90]}", False, float("nan")
    return "no error", False, float("nan")


# ---------------------------------------------------------------------------- centre
def segment_radius(lo: np.ndarray, hi: np.ndarray) -> float:
    """Half the length of a segment whose coordinates range over [lo, hi]."""
    return 0.5 * float(np.sqrt(np.sum((np.asarray(hi) - np.asarray(lo)) ** 2)))


def groove_radius(opening: float, mu: float) -> float:
    """Chebyshev radius of the frictional groove (weight 1): its set is a segment (4 unknowns, 3 rows)."""
    b = groove_bounds(opening, 1.0, mu)
    keys = ("fn_left", "ft_left", "fn_right", "ft_right")
    return segment_radius([b[k][0] for k in keys], [b[k][1] for k in keys])


def chain_radius(big: float, links: tuple[float, ...]) -> float:
    a = 2 * big + 2 * sum(links)
    return CHAIN_P * CHAIN_L * a * float(np.sqrt((len(links) + 1) / (CHAIN_L - 1)))


def lattice_radius(grains: int, copies: int = 1) -> float:
    """``sqrt(M / N_w)`` for ``copies`` triangular lattices of ``grains`` grains in one cell (stress shared).

    ``M = 3 N`` per copy; each copy has ``2 N - 2`` independent balance rows (its two translations are
    redundant), and the three stress rows are shared: ``N_w = copies (N + 2) - 3`` (``N - 1`` for one).
    """
    m = 3 * grains * copies
    n_w = copies * (grains + 2) - 3
    return float(np.sqrt(m / n_w))


@cache
def _center(name: str, backend: str):
    return chebyshev_center(model(name), solver=backend)


def check_center(name: str, backend: str, *, radius: float | None = None, scale: float = 1.0,
                 fn: np.ndarray | None = None, dimension: int | None = None) -> tuple[str, bool, float]:
    """Centre verifies, radius >= 0 and margin >= -tol; radius (and centre fn) against an exact value,
    or, without one, against the other backend's radius."""
    c = _center(name, backend)
    m = model(name)
    tol = RADIUS_TOL[backend]
    ok = c.residuals.max <= RESIDUAL[backend] and c.radius >= 0 and c.margin * m.force_scale >= -tol * scale
    if radius is None:
        other = "clarabel" if backend == "highs" else "highs"
        ref, what = _center(name, other).radius, f"{other}'s"
        tol = max(tol, RADIUS_TOL[other])
    else:
        ref, what = radius, "exact"
    err = abs(c.radius - ref) / scale
    ok = ok and err <= tol
    text = f"r = {c.radius:.10g} ({what} {ref:.10g}: {err:.2g} <f>), dim {c.dimension}"
    if fn is not None:
        fn_err = float(np.max(np.abs(c.fn - fn))) / scale
        ok = ok and fn_err <= tol
        text += f", centre fn {fn_err:.2g} <f> off"
    if dimension is not None:
        ok = ok and c.dimension == dimension
    return text, ok, c.residuals.max


def _center_exact(name: str, radius: Callable[[], float], scale: float | Callable[[], float] = 1.0,
                  fn: Callable[[], np.ndarray] | None = None, dimension: int | None = None):
    def check(backend: str):
        return check_center(name, backend, radius=radius(), scale=scale() if callable(scale) else scale,
                            fn=None if fn is None else fn(), dimension=dimension)

    return check


def _center_segment(name: str):
    """Dimension 1: the radius is half the segment, from the HiGHS bounds of every component."""
    def check(backend: str):
        b = highs_bounds(name)
        t = b.table
        text, ok, worst = check_center(name, backend, radius=segment_radius(t["min"], t["max"]), scale=force_scale(b),
                                       dimension=1)
        return f"{text}; reference bounds {b.status}", ok and b.status == "exact", worst

    return check


def _center_cross(name: str, scale: float = 1.0):
    return lambda backend: check_center(name, backend, scale=scale)


def _center_near_empty(name: str):
    """~1e-6 from empty: Clarabel at its default 1e-8 finds a radius a few 1e-7 <f> short (measured
    4.2e-8 against HiGHS' 2.74e-7, scaled): agreement to NEAR_EMPTY_TOL."""
    def check(backend: str):
        c, ref = _center(name, backend), _center(name, "highs" if backend == "clarabel" else "clarabel")
        scale = model(name).force_scale  # scaled forces are O(1): <f> ~ force_scale
        err = abs(c.radius - ref.radius) / scale
        ok = c.residuals.max <= RESIDUAL[backend] and c.radius >= 0 and err <= NEAR_EMPTY_TOL
        return f"r = {c.radius:.4g} ({err:.2g} <f> from {ref.backend}), dim {c.dimension}", ok, c.residuals.max

    return check


def _unique_fn() -> np.ndarray:
    net = near_isostatic(True)
    keep = np.isin(np.arange(net.n_contacts), model("near-isostatic-unique").network.contact_id)
    return np.where(keep, np.linalg.norm(net.recorded_force, axis=1), 0.0)


def _rattler_fn() -> np.ndarray:
    return np.concatenate([np.ones(48), np.zeros(5)])


def _center_error(name: str, error: type[FneoptError], pattern: str):
    return lambda backend: expect(error, pattern, lambda: chebyshev_center(model(name), solver=backend))


# ---------------------------------------------------------------------------- sampler
def check_sample(name: str) -> tuple[str, bool, float]:
    """Every draw verifies and lies inside the HiGHS bounds of every (checked) component."""
    m = model(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MixingWarning)
        s = sample(m, N_DRAWS, seed=SEED, chains=N_CHAINS, solver="highs")
    worst = max(m.verify(x).max for x in s.x)
    ref = highs_bounds(name)
    scale = force_scale(ref)
    fn, ft = s.fn(), s.ft()
    out = 0.0
    for k, comp in enumerate(m.component_names):
        rows = ref.for_component(comp)
        ids = rows.index.to_numpy()
        vals = fn[:, ids] if k == 0 else ft[:, ids, k - 1]
        # every draw inside the certified outer ends (the exact min and max lie within them)
        out = max(out, float(np.max(rows["min_lower"].to_numpy() - vals.min(axis=0))),
                  float(np.max(vals.max(axis=0) - rows["max_upper"].to_numpy())))
    proven = ref.status in ("exact", "certified")  # mu = 1e-8: vertices cannot be certified, the interior point is
    ok = s.x.shape[0] == N_DRAWS and worst <= SAMPLE_TOL and out / scale <= SAMPLE_TOL and proven
    return (f"{s.x.shape[0]} draws in dim {s.poly.dim}: worst residual {worst:.2g}, "
            f"outside bounds by {max(out, 0.0) / scale:.2g} <f> (bounds {ref.status})"), ok, worst


def _sample_error(name: str, error: type[FneoptError], pattern: str):
    return lambda backend: expect(error, pattern, lambda: sample(model(name), N_DRAWS, seed=SEED, chains=N_CHAINS,
                                                                 solver=backend))


# ---------------------------------------------------------------------------- max_shear
def _shear_triangular(backend: str):
    net = triangular(6)
    angles = (0.0, 7.3, 30.0, 45.0, 90.0)
    got = [max_shear(net, angle_deg=phi, solver=backend) for phi in angles]
    err = float(np.max(np.abs([r.tau_m for r in got] - triangular_tau_m(angles))))
    worst = max(r.residuals.max for r in got)
    ok = err <= SHEAR_EXACT_TOL[backend] and worst <= RESIDUAL[backend]
    return f"tau_m at {angles} deg: {err:.2g} from triangular_tau_m", ok, worst


@cache
def _chain_tau(big: float, links: tuple[float, ...], mu: float, angle: float, backend: str):
    return max_shear(chain_lattice(CHAIN_L, big, links), mu=mu or None, pressure=CHAIN_P, angle_deg=angle,
                     solver=backend)


def _shear_chain(big: float, links: tuple[float, ...], mu: float):
    """Chains carry only normal forces (ft = 0 at every link, friction or not) along x and y: sigma_xx and
    sigma_yy are free, sigma_xy = 0. So tau_m = 1 with the major axis along x (or y), 0 at 45 degrees
    (unlike the frictional square lattice, mu / (|sin 2phi| + mu |cos 2phi|))."""
    def check(backend: str):
        other = "clarabel" if backend == "highs" else "highs"
        text, ok, worst = [], True, 0.0
        for angle, exact in ((0.0, 1.0), (45.0, 0.0), (90.0, 1.0)):
            r, ref = _chain_tau(big, links, mu, angle, backend), _chain_tau(big, links, mu, angle, other)
            cross = abs(r.tau_m - ref.tau_m) / max(1.0, ref.tau_m)
            ok = ok and abs(r.tau_m - exact) <= SHEAR_EXACT_TOL[backend] and cross <= SHEAR_CROSS_TOL
            ok = ok and r.tau_m <= tau_upper_bound(2, mu) + SHEAR_EXACT_TOL[backend] and r.residuals.max <= RESIDUAL[backend]
            worst = max(worst, r.residuals.max)
            text.append(f"{angle:g} deg: {r.tau_m:.10g} ({cross:.1g} from {other})")
        return "; ".join(text), ok, worst

    return check


def _shear_packing(mu: float):
    def check(backend: str):
        net, tau_highs, _ = shear_packing(mu)
        r = max_shear(net, mu=mu or None, pressure=1e-2, angle_deg=45.0, solver=backend)
        cross = abs(r.tau_m - tau_highs) / max(1.0, tau_highs)
        ok = 0 < r.tau_m <= tau_upper_bound(2, mu) and cross <= SHEAR_CROSS_TOL and r.residuals.max <= RESIDUAL[backend]
        return f"tau_m = {r.tau_m:.10g} ({cross:.2g} from highs)", ok, r.residuals.max

    return check


def _shear_isotropic_infeasible(backend: str):
    net = near_isostatic(True)
    p = float(np.trace(measured_stress(net))) / 2
    return expect(InfeasibleError, "cannot carry the isotropic pressure",
                  lambda: max_shear(net, pressure=p, angle_deg=0.0, solver=backend))


def _shear_open(backend: str):
    return expect(ModelError, "periodic cell", lambda: max_shear(groove(90.0, 1.0), mu=0.3, solver=backend))


# ============================================================================ the catalogue
def _c(name: str, expected: str, check, **kw) -> HardCase:
    return HardCase(f"center/{name}", expected, check, backends=SOLVERS, **kw)


def _s(name: str, expected: str, check=None, **kw) -> HardCase:
    return HardCase(f"sample/{name}", expected, check or (lambda backend: check_sample(name)), backends=("highs",),
                    **kw)


def _y(name: str, expected: str, check, **kw) -> HardCase:
    return HardCase(f"shear/{name}", expected, check, backends=SOLVERS, **kw)


_UNBOUNDED = "unbounded within its affine hull"
_EMPTY = "infeasible"
_FLOATING = r"cluster of grain 3 .*net external load"

ENTRY_CASES: tuple[HardCase, ...] = (
    # ------------------------------------------------------------------ Chebyshev centre
    _c("triangular-degenerate", "r = sqrt(3N/(N-1)) <f> at fn = 1 (L = 6)",
       _center_exact("triangular-degenerate", lambda: lattice_radius(36), fn=lambda: np.ones(108), dimension=35)),
    _c("near-isostatic-unique", "N_w = 0: r = 0, centre = the recorded network",
       _center_exact("near-isostatic-unique", lambda: 0.0, scale=lambda: float(np.mean(_unique_fn()[_unique_fn() > 0])),
                     fn=_unique_fn, dimension=0)),
    _c("near-isostatic-thin", "N_w = 1: r = half the segment (HiGHS bounds)", _center_segment("near-isostatic-thin")),
    _c("collinear-groove", "a point: r = 0, fn = W / (2 sin a) = 5.7e4 W",
       _center_exact("collinear-groove", lambda: 0.0, scale=groove_bounds(1e-3, 1.0, 0.0)["fn_left"][0],
                     fn=lambda: np.full(2, groove_bounds(1e-3, 1.0, 0.0)["fn_left"][0]), dimension=0)),
    _c("collinear-groove-mu-1e-6", "segment: r from the closed form (opening 1e-3 deg)",
       _center_exact("collinear-groove-mu-1e-6", lambda: groove_radius(1e-3, 1e-6),
                     scale=groove_bounds(1e-3, 1.0, 1e-6)["fn_left"][0], dimension=1)),
    _c("polydisperse-1:20", "r = p L a sqrt((k+1)/(L-1)) = 63",
       _center_exact("polydisperse-1:20", lambda: chain_radius(POLY_BIG, POLY_LINKS), scale=21.0, dimension=4)),
    _c("polydisperse-1:20-mu-0.5", "r = 63 (ft = 0 implicit)",
       _center_exact("polydisperse-1:20-mu-0.5", lambda: chain_radius(POLY_BIG, POLY_LINKS), scale=21.0, dimension=4)),
    _c("branch-1e-3..1e3", "r = p L a sqrt(3/2) = 3674.24",
       _center_exact("branch-1e-3..1e3", lambda: chain_radius(BRANCH_BIG, BRANCH_LINKS), scale=1000.0, dimension=4)),
    _c("branch-1e-3..1e3-mu-0.5", "r = 3674.24 (ft = 0 implicit)",
       _center_exact("branch-1e-3..1e3-mu-0.5", lambda: chain_radius(BRANCH_BIG, BRANCH_LINKS), scale=1000.0,
                     dimension=4)),
    _c("mu-1e-8-groove", "segment: r = sqrt(2) mu W (closed form, 1.4e-8)",
       _center_exact("mu-1e-8-groove", lambda: groove_radius(90.0, 1e-8), dimension=1)),
    _c("mu-1e-8-triangular", "r ~ mu: HiGHS and Clarabel agree", _center_cross("mu-1e-8-triangular")),
    _c("mu-1e6-groove", "ModelError: unbounded (self-locking)",
       _center_error("mu-1e6-groove", ModelError, _UNBOUNDED)),
    _c("mu-1e6-triangular", "HiGHS and Clarabel agree", _center_cross("mu-1e6-triangular")),
    _c("tau-1e-6-below-tau_m", "r >= 0 (a few 1e-7 <f>), agree to 1e-5 <f>", _center_near_empty("tau-1e-6-below-tau_m")),
    _c("tau-1e-6-below-tau_m-mu-0.5", "r >= 0, agree to 1e-5 <f>", _center_near_empty("tau-1e-6-below-tau_m-mu-0.5")),
    _c("tau-1e-4-beyond-tau_m", "InfeasibleError", _center_error("tau-1e-4-beyond-tau_m", InfeasibleError, _EMPTY)),
    _c("tau-1e-4-beyond-tau_m-mu-0.5", "InfeasibleError",
       _center_error("tau-1e-4-beyond-tau_m-mu-0.5", InfeasibleError, _EMPTY)),
    _c("disconnected-periodic", "r = sqrt(M / N_w) = sqrt(96/33) at fn = 1",
       _center_exact("disconnected-periodic", lambda: lattice_radius(16, copies=2), fn=lambda: np.ones(96),
                     dimension=33)),
    _c("disconnected-open", "segment of the groove (pair fixed): closed form",
       _center_exact("disconnected-open", lambda: groove_radius(90.0, 0.3), dimension=1)),
    _c("floating-cluster-net-load", "InfeasibleError naming the cluster", _center_error(
        "floating-cluster-net-load", InfeasibleError, _FLOATING)),
    _c("rattler-chain", "r = sqrt(48/15), chain fn = 0",
       _center_exact("rattler-chain", lambda: lattice_radius(16), fn=_rattler_fn, dimension=15)),
    _c("N=1e4-square", "sparse affine hull (20000 variables): HiGHS and Clarabel agree", _center_cross("N=1e4-square")),
    _c("4d-packing", "HiGHS and Clarabel agree (d = 4)", _center_cross("4d-packing")),
    # ------------------------------------------------------------------ sampler
    _s("triangular-degenerate", "draws verify, inside bounds"),
    _s("near-isostatic-unique", "ModelError: a single point, nothing to sample (use center: r = 0)",
       _sample_error("near-isostatic-unique", ModelError, "single point")),
    _s("near-isostatic-thin", "draws verify, inside bounds (a segment)"),
    _s("collinear-groove", "ModelError: a single point", _sample_error("collinear-groove", ModelError, "single point")),
    _s("collinear-groove-mu-1e-6", "draws verify, inside bounds (fn ~ 5.7e4)"),
    _s("polydisperse-1:20", "draws verify, inside bounds"),
    _s("polydisperse-1:20-mu-0.5", "draws verify, inside bounds"),
    _s("branch-1e-3..1e3", "draws verify, inside bounds"),
    _s("branch-1e-3..1e3-mu-0.5", "draws verify, inside bounds"),
    _s("mu-1e-8-groove", "draws verify, inside bounds"),
    _s("mu-1e-8-triangular", "draws verify, inside bounds"),
    _s("mu-1e6-groove", "ModelError: unbounded", _sample_error("mu-1e6-groove", ModelError, _UNBOUNDED)),
    _s("mu-1e6-triangular", "draws verify, inside bounds"),
    _s("tau-1e-6-below-tau_m", "draws verify, inside bounds (12 contacts)"),
    _s("tau-1e-6-below-tau_m-mu-0.5", "draws verify, inside bounds (8 contacts)"),
    _s("tau-1e-4-beyond-tau_m", "InfeasibleError", _sample_error("tau-1e-4-beyond-tau_m", InfeasibleError, _EMPTY)),
    _s("tau-1e-4-beyond-tau_m-mu-0.5", "InfeasibleError",
       _sample_error("tau-1e-4-beyond-tau_m-mu-0.5", InfeasibleError, _EMPTY)),
    _s("disconnected-periodic", "draws verify, inside bounds"),
    _s("disconnected-open", "draws verify, inside bounds"),
    _s("floating-cluster-net-load", "InfeasibleError naming the cluster",
       _sample_error("floating-cluster-net-load", InfeasibleError, _FLOATING)),
    _s("rattler-chain", "draws verify, inside bounds"),
    _s("N=1e4-square", "sparse affine hull (20000 variables): draws verify, inside bounds", slow=True),
    _s("4d-packing", "draws verify, inside bounds (12 contacts)"),
    # ------------------------------------------------------------------ yield limit
    _y("triangular-degenerate", "tau_m = triangular_tau_m(phi) (L = 6)", _shear_triangular),
    _y("polydisperse-1:20", "tau_m = 1 at 0 and 90 deg, 0 at 45; HiGHS = Clarabel",
       _shear_chain(POLY_BIG, POLY_LINKS, 0.0)),
    _y("polydisperse-1:20-mu-0.5", "tau_m = 1, 0, 1 (ft = 0 on chains); HiGHS = Clarabel",
       _shear_chain(POLY_BIG, POLY_LINKS, 0.5)),
    _y("branch-1e-3..1e3", "tau_m = 1, 0, 1; HiGHS = Clarabel", _shear_chain(BRANCH_BIG, BRANCH_LINKS, 0.0)),
    _y("branch-1e-3..1e3-mu-0.5", "tau_m = 1, 0, 1; HiGHS = Clarabel", _shear_chain(BRANCH_BIG, BRANCH_LINKS, 0.5)),
    _y("jammed-60", "0 < tau_m <= 1, HiGHS = Clarabel", _shear_packing(0.0)),
    _y("jammed-60-mu-0.5", "0 < tau_m <= sqrt(1 + mu^2), HiGHS = Clarabel", _shear_packing(0.5)),
    _y("near-isostatic-isotropic", "InfeasibleError: cannot carry the isotropic pressure", _shear_isotropic_infeasible),
    _y("open-groove", "ModelError: needs a periodic cell", _shear_open),
)


def entry_case_ids() -> list[tuple[HardCase, str]]:
    """Every (entry case, backend) pair."""
    return [(case, backend) for case in ENTRY_CASES for backend in case.backends]
