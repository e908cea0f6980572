"""The hard-case catalogue: networks where solvers quietly go wrong, each with its expected outcome.

Every case is checked on every backend that supports it (:data:`BACKENDS`; HiGHS and OSQP solve
LPs only) and gives either an exact / closed-form value, agreement with a cross-checked
reference (HiGHS vertices, confirmed by Clarabel), or a named error. Bounds come from the one
engine, :func:`fneopt.bounds`, run per backend as :data:`ENGINE` says, and each result must carry
the status the engine proves for it (:data:`STATUS` on periodic networks, :data:`OPEN_STATUS` on
open ones). ``tests/hard/test_cases.py`` asserts every outcome; ``benchmarks/hard_cases.py``
prints them as a table.

Tolerances (relative to the mean normal force ``<f>`` of the case unless said otherwise) are
those of ``tests/conftest.py``: simplex vertices ``EXACT_TOL``, interior point
``CROSS_SOLVER_TOL``, OSQP ``OSQP_TOL``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

import numpy as np
from conftest import CROSS_SOLVER_TOL, EXACT_TOL, OSQP_TOL

from fneopt.errors import FneoptError, InfeasibleError, ModelError
from fneopt.model import ForceModel, build_model
from fneopt.network import Network
from fneopt.scenes import square, triangular
from fneopt.scenes.groove import groove, groove_bounds
from fneopt.scenes.jammed import jammed
from fneopt.shear import max_shear, unit_shear
from fneopt.solve import SolverOptions, get_backend, minimize
from fneopt.sweep import BoundsResult, bounds

#: every backend; LP-only ones are skipped for cones
BACKENDS = ("highs", "clarabel", "osqp", "cvxpy")
#: accepted error of a bound, relative to <f>, per backend
TOL = {"highs": EXACT_TOL, "clarabel": CROSS_SOLVER_TOL, "cvxpy": CROSS_SOLVER_TOL, "osqp": OSQP_TOL}
#: interior point (tolerance 1e-8) on a polytope ~1e-6 from empty (tau_m (1 - 1e-6)), relative to <f>:
#: measured 1.4e-6 frictionless and 5.7e-6 at mu = 0.5 (4e-8 at tolerance 1e-10)
NEAR_EMPTY_TOL = 1e-5
#: largest accepted residual of a verified network, per backend (OSQP's verification default)
RESIDUAL = {"highs": 1e-6, "clarabel": 1e-6, "cvxpy": 1e-6, "osqp": 1e-2}
#: how each backend runs the bounds engine: HiGHS vertex-exact (hot-started simplex, then crossover for
#: what it leaves wider than the error); Clarabel certified to the default error 1e-6 <f> (= CROSS_SOLVER_TOL);
#: OSQP the fast mode, certified to its TOL (ADMM, then interior point and crossover for what stays wider);
#: cvxpy the reference (no multipliers: its intervals stay open)
ENGINE = {"highs": dict(exact=True, backend="highs"), "clarabel": dict(backend="clarabel"),
          "osqp": dict(backend="osqp", error=OSQP_TOL), "cvxpy": dict(backend="cvxpy")}
#: BoundsResult.status on a periodic network (the stress trace row bounds every force: a finite box)
STATUS = {"highs": "exact", "clarabel": "certified", "osqp": "certified", "cvxpy": "uncertified"}
#: ... on an open network (walls, grooves: no box bounds the forces): the same. Interior-point and ADMM
#: multipliers leave a reduced cost of the wrong sign that no box pays for (an open interval), so those
#: objectives go on to the crossover vertex, whose multipliers certify them without a box; cvxpy stays open
OPEN_STATUS = dict(STATUS)


@dataclass(frozen=True)
class Outcome:
    """One case on one backend: what was expected, what came out, and whether they match."""

    case: str
    backend: str
    expected: str
    got: str
    passed: bool
    residual: float
    seconds: float


@dataclass(frozen=True)
class HardCase:
    """A named hard case; ``check(backend)`` returns (got, passed, worst residual)."""

    name: str
    expected: str
    check: Callable[[str], tuple[str, bool, float]]
    backends: tuple[str, ...] = BACKENDS
    slow: bool = False
    note: str = ""
    #: backends on which the expected outcome is known not to hold, with the reason (strict xfail)
    known_failures: tuple[tuple[str, str], ...] = ()


def run_case(case: HardCase, backend: str) -> Outcome:
    """Run one case; an unexpected fneopt error is a failed outcome that names the error."""
    start = time.perf_counter()
    try:
        got, passed, residual = case.check(backend)
    except FneoptError as exc:
        got, passed, residual = f"{type(exc).__name__}: {str(exc)[:120]}", False, float("nan")
    return Outcome(case.name, backend, case.expected, got, bool(passed), float(residual), time.perf_counter() - start)


# ============================================================================ scenes built here
def chain_lattice(L: int, big: float, links: tuple[float, ...]) -> Network:
    """Periodic L x L square lattice of big disks (radius ``big``) joined along x and y by chains of
    small disks (radii ``links``), every neighbour touching.

    Each chain carries one normal force along its whole length and no tangential force (a disk
    with two diametrically opposite contacts balances torque and force only with ft = 0), so at
    pressure p the x-chains of the L rows share ``sum_rows fn = p L a`` (``a = 2 big + 2 sum(links)``,
    the lattice spacing) and the same for y: every contact has min 0 and max ``p L a``.
    """
    a = 2 * big + 2 * sum(links)
    offsets, x = [], big
    for r in links:
        offsets.append(x + r)
        x += 2 * r
    pos, rad = [], []
    for k in range(L):
        for m in range(L):
            pos.append((m * a, k * a))
            rad.append(big)
    index = lambda m, k: (m % L) + L * (k % L)  # noqa: E731
    i, j = [], []
    for k in range(L):
        for m in range(L):
            for axis in (0, 1):
                prev = index(m, k)
                for off, r in zip(offsets, links):
                    p = np.array((m * a, k * a), dtype=float)
                    p[axis] += off
                    pos.append(tuple(p))
                    rad.append(r)
                    i.append(prev)
                    j.append(len(pos) - 1)
                    prev = len(pos) - 1
                i.append(prev)
                j.append(index(m + 1, k) if axis == 0 else index(m, k + 1))
    return Network.from_arrays(np.array(pos), np.array(rad), i, j, box=[L * a, L * a],
                               source=f"chain-lattice(L={L}, big={big:g}, links={links})")


def two_lattices(L: int) -> Network:
    """Two independent triangular L x L lattices in one periodic cell (disconnected clusters)."""
    t = triangular(L)
    n = t.n_grains
    return Network.from_arrays(np.vstack([t.position, t.position + [0.25, 0.1]]), np.tile(t.radius, 2),
                               np.concatenate([t.i, t.i + n]), np.concatenate([t.j, t.j + n]), box=t.box,
                               branch=np.vstack([t.branch, t.branch]), source=f"two-triangular(L={L})")


def groove_and_pair(load: float, net_load: float = 0.0) -> Network:
    """The 90-degree groove (weight 1) plus a floating pair of grains far away, pressed together along x
    by loads ``+load`` (on i, towards j) and ``-load + net_load`` (on j): a second, unsupported cluster."""
    g = groove(90.0, 1.0)
    pos = np.vstack([g.position, [[10.0, 0.0], [11.0, 0.0]]])
    ld = np.vstack([g.load, [[load, 0.0], [-load + net_load, 0.0]]])
    return Network.from_arrays(pos, np.full(5, 0.5), [*g.i, 3], [*g.j, 4], load=ld,
                               fixed=[*g.fixed, False, False], source="groove+floating-pair")


def with_rattler_chain(L: int, length: int) -> Network:
    """triangular(L) with a dangling chain of ``length`` grains hung off grain 0 (a rattler chain)."""
    t = triangular(L)
    n = t.n_grains
    chain = t.position[0] + np.outer(np.arange(1, length + 1), [0.3, 0.4])
    i = np.concatenate([t.i, [0], n + np.arange(length - 1)])
    j = np.concatenate([t.j, n + np.arange(length)])
    branch = np.vstack([t.branch, np.tile([0.3, 0.4], (length, 1))])
    return Network.from_arrays(np.vstack([t.position, chain]), np.full(n + length, 0.5), i, j, box=t.box,
                               branch=branch, source=f"triangular({L})+rattler-chain({length})")


def measured_stress(net: Network) -> np.ndarray:
    """The stress of the network's recorded (exactly balanced) forces."""
    s = np.einsum("ma,mb->ab", net.recorded_force, net.branch) / net.volume
    return 0.5 * (s + s.T)


@cache
def near_isostatic(unique: bool) -> Network:
    """Jammed 2D frictionless packings close to isostaticity (rattlers pruned when modelled).

    ``unique``: n = 40, p = 1e-3, seed 4: 39 load-bearing disks, 79 contacts, z - z_iso = 0.051,
    N_w = 0 at the measured stress (the recorded forces are the only network). Else n = 56,
    seed 2: 53 disks, 108 contacts, z - z_iso = 0.075, N_w = 1 (a segment).
    """
    return jammed(40, 2, pressure=1e-3, seed=4) if unique else jammed(56, 2, pressure=1e-3, seed=2)


@cache
def shear_packing(mu: float) -> tuple[Network, float, np.ndarray]:
    """A 60-disk packing at p = 1e-2, its tau_m at 45 degrees (HiGHS) and the unit shear D."""
    net = jammed(60, 2, pressure=1e-2, seed=1)
    res = max_shear(net, mu=mu or None, pressure=1e-2, angle_deg=45.0, solver="highs")
    return net, res.tau_m, unit_shear(res.axes)


@cache
def packing_4d() -> Network:
    return jammed(48, 4, pressure=1e-2, seed=1)


# ============================================================================ checks
def _bounds(model: ForceModel, backend: str, contacts=None) -> BoundsResult:
    return bounds(model, contacts=contacts, **ENGINE[backend])


def escalations(result: BoundsResult) -> int:
    """Solves on a later path than the first (what the old ``fallbacks`` counted: answers the first
    solver left wider than the error, sent on to the next path)."""
    return int(sum(result.n_solves[p] for p in result.paths[1:]))


def _mean_f(result: BoundsResult) -> float:
    n = result.for_component("n")
    n = n[n["status"] != "rattler"]
    mid = 0.5 * (n["min"] + n["max"])
    return float(np.mean(mid[np.isfinite(mid)]))


def _compare(result: BoundsResult, lo: np.ndarray, hi: np.ndarray, scale: float, tol: float) -> tuple[float, bool]:
    """Largest error of the bounds against (lo, hi) over scale; infinite entries must match exactly."""
    got_lo, got_hi = result.table["min"].to_numpy(), result.table["max"].to_numpy()
    err = 0.0
    for got, want in ((got_lo, lo), (got_hi, hi)):
        inf = ~np.isfinite(want)
        if np.any(got[inf] != want[inf]) or np.any(~np.isfinite(got[~inf])):
            return float("inf"), False
        if (~inf).any():
            err = max(err, float(np.max(np.abs(got[~inf] - want[~inf]))) / scale)
    return err, err <= tol


def _status_ok(res: BoundsResult, expected: str) -> tuple[str, bool]:
    return f"status {res.status}" + ("" if res.status == expected else f" (expected {expected})"), \
        res.status == expected


def check_exact_bounds(model: ForceModel, backend: str, lo, hi, scale: float | None = None,
                       tol: float | None = None, contacts=None, status: str | None = None) -> tuple[str, bool, float]:
    """Bounds of every component against exact (lo, hi) arrays in table order, with the result's ``status``
    (default ``STATUS[backend]``, that of a periodic network)."""
    res = _bounds(model, backend, contacts)
    scale = _mean_f(res) if scale is None else scale
    err, ok = _compare(res, np.broadcast_to(lo, len(res.table)), np.broadcast_to(hi, len(res.table)), scale,
                       TOL[backend] if tol is None else tol)
    text, good = _status_ok(res, STATUS[backend] if status is None else status)
    ok = ok and good and res.residuals.max <= RESIDUAL[backend]
    # total_solves: every solver call (the old lps_solved); escalated: the old fallbacks (see escalations)
    return (f"max error {err:.2g} <f>, {res.total_solves} solves, {escalations(res)} escalated, {text}"), \
        ok, res.residuals.max


@cache
def _reference(key: str, backend: str) -> BoundsResult:
    model, contacts = REFERENCE_MODELS[key]()
    return _bounds(model, backend, contacts)


def check_cross(key: str, backend: str, extra: Callable[[BoundsResult], tuple[str, bool]] | None = None):
    """Bounds agree with HiGHS (TOL[backend]); HiGHS itself must agree with Clarabel (CROSS_SOLVER_TOL).
    Every reference model is periodic: both results carry their backend's :data:`STATUS`."""
    ref_name = "clarabel" if backend == "highs" else "highs"
    ref = _reference(key, ref_name)
    if backend in ("highs", "clarabel"):
        res = _reference(key, backend)
    else:
        model, contacts = REFERENCE_MODELS[key]()
        res = _bounds(model, backend, contacts)
    tol = max(TOL[backend], TOL[ref_name])
    err, ok = _compare(res, ref.table["min"].to_numpy(), ref.table["max"].to_numpy(), _mean_f(ref), tol)
    status, good = _status_ok(res, STATUS[backend])
    ok = ok and good and ref.status == STATUS[ref_name] and res.residuals.max <= RESIDUAL[backend]
    text = f"{err:.2g} <f> from {ref_name} ({ref.status}), <eta> {res.eta_mean:.4g}, {status}"
    if extra is not None:
        more, good = extra(res)
        text += f"; {more}"
        ok = ok and good
    return text, ok, res.residuals.max


def expect_error(error: type[FneoptError], action: Callable[[], object],
                 also: tuple[type[FneoptError], ...] = ()) -> tuple[str, bool, float]:
    """``action`` must raise ``error`` (or one of ``also``, for a backend that cannot tell)."""
    try:
        action()
    except (error, *also) as exc:
        return f"{type(exc).__name__}: {str(exc)[:90]}", True, 0.0
    return "no error", False, float("nan")


# ============================================================================ the cases
def _tri_exact(backend: str):
    L = 6
    return check_exact_bounds(build_model(triangular(L)), backend, 0.0, float(L), scale=1.0)


def _near_iso_unique(backend: str):
    net = near_isostatic(True)
    model = build_model(net, stress=measured_stress(net))
    keep = np.isin(np.arange(net.n_contacts), model.network.contact_id)
    fn = np.linalg.norm(net.recorded_force, axis=1)
    pruned = np.zeros(net.n_contacts)
    pruned[keep] = fn[keep]
    return check_exact_bounds(model, backend, pruned, pruned, scale=float(fn[keep].mean()))


def _contains_recorded(net: Network):
    def extra(res: BoundsResult) -> tuple[str, bool]:
        n = res.for_component("n")
        fn = np.linalg.norm(net.recorded_force, axis=1)[n.index.to_numpy()]
        live = (n["status"] != "rattler").to_numpy()
        slack = TOL[res.backend] * _mean_f(res)
        out = np.maximum(n["min"].to_numpy() - fn, fn - n["max"].to_numpy())[live]
        return f"recorded network outside bounds by {max(0.0, float(out.max())):.2g}", bool(out.max() <= slack)

    return extra


def _near_iso_thin(backend: str):
    return check_cross("near-iso-thin", backend, _contains_recorded(near_isostatic(False)))


def _near_iso_isotropic(backend: str):
    # every backend, OSQP included: the sweep's set-up (Clarabel's relative-interior point) proves the
    # polytope empty before any path runs (the old OSQP sweep was allowed a SolverError instead)
    net = near_isostatic(True)
    model = build_model(net, pressure=float(np.trace(measured_stress(net))) / 2)
    return expect_error(InfeasibleError, lambda: _bounds(model, backend, contacts=[0]))


def _groove_case(opening: float, mu: float):
    """The groove is open (walls, no stress row): :data:`OPEN_STATUS`, or ``unbounded`` when self-locking."""
    def check(backend: str):
        exact = groove_bounds(opening, 1.0, mu)
        model = build_model(groove(opening, 1.0), mu=mu or None)
        order = [("fn_left", "ft_left"), ("fn_right", "ft_right")]
        names = [name for pair in order for name in (pair if mu else pair[:1])]
        lo = np.array([exact[k][0] for k in names])
        hi = np.array([exact[k][1] for k in names])
        scale = max(float(exact["fn_left"][0]), 1.0)  # the weight, or the wedged normal force
        status = "unbounded" if not np.all(np.isfinite(hi)) else OPEN_STATUS[backend]
        # OSQP on the collinear groove too: where ADMM stalls on forces 5.7e4 x the load scale (the old
        # expected SolverError), the sweep sends the objective on to the interior point and crossover
        return check_exact_bounds(model, backend, lo, hi, scale=scale, status=status)

    return check


def _chain_case(big: float, links: tuple[float, ...], mu: float | None):
    def check(backend: str):
        L, p = 3, 1.0
        net = chain_lattice(L, big, links)
        model = build_model(net, mu=mu, pressure=p)
        a = 2 * big + 2 * sum(links)
        k = len(model.component_names)
        lo = np.zeros(net.n_contacts * k)
        hi = np.tile(np.array([p * L * a] + [0.0] * (k - 1)), net.n_contacts)
        return check_exact_bounds(model, backend, lo, hi, scale=p * a)

    return check


def _tri_tiny_mu(backend: str):
    """mu = 1e-8 on triangular(4): the frictionless bounds (0, L) up to O(mu), |ft| <= 1e-6.

    The Coulomb rows leave a slack of mu fn ~ 1e-8, below the simplex's feasibility tolerance in the
    model's variables. Solved in ft / mu (:mod:`fneopt.solve.scaled`) and repaired in that metric, the
    vertices certify: ``exact`` on HiGHS (before, the vertex routes ended on the tight interior point
    and claimed ``certified``)."""
    L = 4
    res = _bounds(build_model(triangular(L), mu=1e-8), backend)
    n, t = res.for_component("n"), res.for_component("t")
    err = max(float(np.max(np.abs(n["min"]))), float(np.max(np.abs(n["max"] - L))))
    tang = float(np.max(np.abs(t[["min", "max"]].to_numpy())))
    status, good = _status_ok(res, STATUS[backend])
    ok = err <= TOL[backend] + 1e-6 and tang <= max(1e-6, TOL[backend]) and res.residuals.max <= RESIDUAL[backend]
    return f"fn error {err:.2g}, |ft| <= {tang:.2g}, {status}", ok and good, res.residuals.max


def _trace_bound(res: BoundsResult) -> tuple[str, bool]:
    L = 4
    top = float(res.for_component("n")["max"].max())
    return f"max fn {top:.7g} <= 3 L^2 = {3 * L * L}", top <= 3 * L * L + TOL[res.backend]


def _tau_near(mu: float):
    """At tau_m (1 - 1e-6) the polytope is ~1e-6 from empty: HiGHS against Clarabel at tolerance
    1e-10 (CROSS_SOLVER_TOL), the others against HiGHS (NEAR_EMPTY_TOL, or OSQP's TOL). OSQP too:
    where ADMM stalls on a polytope this thin (the old expected SolverError) the sweep escalates the objective."""

    def check(backend: str):
        net, tau, shear = shear_packing(mu)
        p = 1e-2
        model = build_model(net, mu=mu or None, stress=p * (np.eye(2) + tau * (1 - 1e-6) * shear))
        contacts = model.network.contact_id[:6]

        def run():
            res = _bounds(model, backend, contacts=contacts)
            if backend == "highs":
                ref = bounds(model, backend="clarabel", contacts=contacts, options=SolverOptions(tolerance=1e-10))
                tol = CROSS_SOLVER_TOL
            else:
                ref, tol = _bounds(model, "highs", contacts=contacts), max(TOL[backend], NEAR_EMPTY_TOL)
            err, agree = _compare(res, ref.table["min"].to_numpy(), ref.table["max"].to_numpy(), _mean_f(ref), tol)
            # the reference: Clarabel certified (not exact mode), HiGHS exact
            ref_ok = ref.status == ("certified" if backend == "highs" else STATUS["highs"])
            status, good = _status_ok(res, STATUS[backend])
            ok = res.residuals.max <= RESIDUAL[backend] and agree and good and ref_ok
            return (f"feasible at tau_m (1 - 1e-6) = {tau * (1 - 1e-6):.6g}, {err:.2g} <f> from {ref.backend} "
                    f"({ref.status}), {status}"), ok, res.residuals.max

        return run()

    return check


def _tau_beyond(mu: float):
    """InfeasibleError on every backend, OSQP included: the sweep's set-up (Clarabel's relative-interior
    point) proves the polytope empty before any path runs."""
    def check(backend: str):
        net, tau, shear = shear_packing(mu)
        p = 1e-2
        model = build_model(net, mu=mu or None, stress=p * (np.eye(2) + tau * (1 + 1e-4) * shear))
        return expect_error(InfeasibleError, lambda: _bounds(model, backend, contacts=[int(model.network.contact_id[0])]))

    return check


def _two_lattices(backend: str):
    L = 4
    return check_exact_bounds(build_model(two_lattices(L)), backend, 0.0, 2.0 * L, scale=1.0)


def _groove_pair(backend: str):
    mu, F = 0.3, 2.5
    exact = groove_bounds(90.0, 1.0, mu)
    model = build_model(groove_and_pair(F), mu=mu)
    lo = np.array([exact["fn_left"][0], exact["ft_left"][0], exact["fn_right"][0], exact["ft_right"][0], F, 0.0])
    hi = np.array([exact["fn_left"][1], exact["ft_left"][1], exact["fn_right"][1], exact["ft_right"][1], F, 0.0])
    return check_exact_bounds(model, backend, lo, hi, scale=1.0, status=OPEN_STATUS[backend])  # open: groove walls


def _floating_load(backend: str):
    return expect_error(InfeasibleError, lambda: _bounds(build_model(groove_and_pair(2.5, net_load=0.1), mu=0.3),
                                                         backend))


def _rattler_chain(backend: str):
    L, length = 4, 5
    net = with_rattler_chain(L, length)
    model = build_model(net)
    rep = model.prune_report
    pruned_ok = len(rep.grains) == length and rep.rounds == length and len(rep.contacts) == length
    res = _bounds(model, backend)
    n = res.for_component("n")
    lattice = n[n["status"] != "rattler"]
    chain = n[n["status"] == "rattler"]
    err = max(float(np.max(np.abs(lattice["min"]))), float(np.max(np.abs(lattice["max"] - L))))
    ok = pruned_ok and err <= TOL[backend] and len(chain) == length and (chain[["min", "max"]] == 0).all().all()
    status, good = _status_ok(res, STATUS[backend])
    return (f"{len(rep.grains)} rattlers in {rep.rounds} rounds, lattice error {err:.2g}, {status}",
            ok and good, res.residuals.max)


def _big_square(backend: str):
    """square(100): N = 10^4 grains; one max LP (= L exactly) and one min LP (= 0) on contact 0."""
    L = 100
    model = build_model(square(L))
    uniform = model.verify(np.ones(model.n_vars) / model.force_scale)
    session = get_backend(backend, model).open(model)
    c = np.zeros(model.n_vars)
    c[0] = -1.0
    top = minimize(session, c).x[0] * model.force_scale
    c[0] = 1.0
    low = minimize(session, c).x[0] * model.force_scale
    # interior point: the max of this degenerate LP is within 1e-6 relative to the bound itself (2.4e-7 measured)
    tol = TOL[backend] * (1.0 if backend == "highs" else L)
    err = max(abs(top - L), abs(low))
    ok = err <= tol and uniform.max < 1e-12
    return f"max {top:.10g}, min {low:.3g}, uniform network residual {uniform.max:.1g}", ok, uniform.max


def _big_triangular(backend: str):
    L = 100
    model = build_model(triangular(L))
    c = np.zeros(model.n_vars)
    c[0] = -1.0
    sol = minimize(get_backend(backend, model).open(model), c)
    top = sol.x[0] * model.force_scale
    tol = TOL[backend] * (1.0 if backend == "highs" else L)
    return f"max {top:.10g} (L = {L})", abs(top - L) <= tol, sol.residuals.max


def _four_d(backend: str):
    return check_cross("4d", backend)


def _four_d_friction(backend: str):
    return expect_error(ModelError, lambda: _bounds(build_model(packing_4d(), mu=0.3), backend))


def _model_near_iso_thin():
    net = near_isostatic(False)
    return build_model(net, stress=measured_stress(net)), None


def _model_tri_huge_mu():
    return build_model(triangular(4), mu=1e6), None


def _model_4d():
    model = build_model(packing_4d())
    return model, model.network.contact_id[:: max(1, model.n_contacts // 10)]


REFERENCE_MODELS: dict[str, Callable[[], tuple[ForceModel, np.ndarray | None]]] = {
    "near-iso-thin": _model_near_iso_thin,
    "tri-mu-1e6": _model_tri_huge_mu,
    "4d": _model_4d,
}

CASES: tuple[HardCase, ...] = (
    HardCase("triangular-degenerate", "every fn in [0, L] (L = 6)", _tri_exact),
    HardCase("near-isostatic-unique", "N_w = 0: min = max = recorded fn (z - z_iso = 0.051)", _near_iso_unique),
    HardCase("near-isostatic-thin", "agrees with HiGHS / Clarabel, contains the DEM network (z - z_iso = 0.075)",
             _near_iso_thin),
    HardCase("near-isostatic-isotropic", "InfeasibleError (isotropic p on a near-isostatic packing)",
             _near_iso_isotropic),
    HardCase("collinear-groove", "closed form, opening 1e-3 deg (fn = 5.7e4 W)", _groove_case(1e-3, 0.0),
             note="OSQP: ADMM stalls, the sweep escalates"),
    HardCase("collinear-groove-mu-1e-6", "closed form, opening 1e-3 deg, mu = 1e-6", _groove_case(1e-3, 1e-6),
             note="OSQP: ADMM stalls, the sweep escalates"),
    HardCase("polydisperse-1:20", "fn in [0, p L a], ft = 0 (radii 10 and 0.5)", _chain_case(10.0, (0.5,), None)),
    HardCase("polydisperse-1:20-mu-0.5", "fn in [0, p L a], ft = 0 (radii 10 and 0.5, mu = 0.5)",
             _chain_case(10.0, (0.5,), 0.5)),
    HardCase("branch-1e-3..1e3", "fn in [0, p L a], branches 1e-3 and 500", _chain_case(500.0, (5e-4, 5e-4), None)),
    HardCase("branch-1e-3..1e3-mu-0.5", "fn in [0, p L a], ft = 0, branches 1e-3 and 500",
             _chain_case(500.0, (5e-4, 5e-4), 0.5)),
    HardCase("mu-1e-8-groove", "closed form (eta ~ 2e-8)", _groove_case(90.0, 1e-8)),
    HardCase("mu-1e-8-triangular", "fn in [0, L] + O(mu), |ft| <= 1e-6", _tri_tiny_mu),
    HardCase("mu-1e6-groove", "closed form, self-locking: fn max = inf (status unbounded)", _groove_case(90.0, 1e6)),
    HardCase("mu-1e6-triangular", "agrees with HiGHS / Clarabel; max fn <= 3 L^2",
             lambda b: check_cross("tri-mu-1e6", b, _trace_bound)),
    HardCase("tau-1e-6-below-tau_m", "feasible, bounds verify, agree with HiGHS", _tau_near(0.0),
             note="OSQP: ADMM stalls, the sweep escalates"),
    HardCase("tau-1e-6-below-tau_m-mu-0.5", "feasible, bounds verify, agree with HiGHS", _tau_near(0.5),
             note="OSQP: ADMM stalls, the sweep escalates"),
    HardCase("tau-1e-4-beyond-tau_m", "InfeasibleError", _tau_beyond(0.0),
             note="every backend: the sweep's Clarabel interior point proves it empty"),
    HardCase("tau-1e-4-beyond-tau_m-mu-0.5", "InfeasibleError", _tau_beyond(0.5),
             note="every backend: the sweep's Clarabel interior point proves it empty"),
    HardCase("disconnected-periodic", "two lattices in one cell: fn in [0, 2L]", _two_lattices),
    HardCase("disconnected-open", "groove closed form + floating pair fn = F", _groove_pair),
    HardCase("floating-cluster-net-load", "InfeasibleError (unsupported cluster with net load)", _floating_load),
    HardCase("rattler-chain", "5 rattlers in 5 rounds; lattice fn in [0, L]", _rattler_chain),
    HardCase("N=1e4-square", "one max LP = L = 100, min = 0", _big_square, backends=("highs", "clarabel", "cvxpy")),
    HardCase("N=1e4-square-osqp", "one max LP = L = 100, min = 0", _big_square, backends=("osqp",), slow=True),
    HardCase("N=1e4-triangular", "one max LP = L = 100", _big_triangular, backends=("clarabel",), slow=True,
             note="HiGHS: a cold simplex solve of this degenerate LP ran > 3.5 min (stopped), left out"),
    HardCase("4d-packing", "agrees with HiGHS / Clarabel (48 grains, d = 4)", _four_d),
    HardCase("4d-friction", "ModelError (friction only in 2D and 3D)", _four_d_friction),
)


def case_ids() -> list[tuple[HardCase, str]]:
    """Every (case, backend) pair."""
    return [(case, backend) for case in CASES for backend in case.backends]


def as_params(pairs) -> list:
    """pytest parameters for (case, backend) pairs: slow cases marked, known failures strict xfail."""
    import pytest

    params = []
    for case, backend in pairs:
        marks = [pytest.mark.slow] if case.slow else []
        reason = dict(case.known_failures).get(backend)
        if reason:
            marks.append(pytest.mark.xfail(strict=True, reason=reason))
        params.append(pytest.param(case, backend, id=f"{case.name}-{backend}", marks=marks))
    return params
