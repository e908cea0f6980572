"""Real frames to their ensemble: the wall loads a balanced network carries, and the smallest soft allowance.

Measured wall totals (photoelastic frames) need not balance: opposite walls of a frictionless box
must carry equal totals without a body force, a vertical frame's bottom carries the top's load plus
the weight. :func:`balanced_wall_loads` finds the totals nearest to the measured ones (weighted
least squares) that some member of the ensemble carries (``fneopt ... --wall-load balanced``).
:func:`smallest_imbalance` finds the smallest allowance S of the soft ensemble
(``build_model(max_imbalance=S)``: each grain's net force and torque / radius within S) at which
every recorded component lies within its interval (``fneopt check --max-imbalance auto``).

Conventions as in :mod:`fneopt.check`: forces in the network's units, ``fn`` compression positive.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from fneopt.check import recorded_components
from fneopt.errors import ModelError
from fneopt.model import ConeApproximation, build_model
from fneopt.network import Network

# ==================================================================================== balanced wall loads
#: a balanced wall load within this fraction of the force scale of the measured one is the measured one
LOAD_SNAP_RTOL = 1e-7
#: largest residual (relative to the force scale) of the member that proves the balanced loads carried
LOAD_VERIFY_RTOL = 1e-6
#: balanced loads whose sum is below this fraction of the measured sum are zero: no balanced network carries force
LOAD_ZERO_RTOL = 1e-6


@dataclass(frozen=True)
class WallLoadFit:
    """The wall loads nearest to the measured ones that a balanced network on these contacts carries.

    Attributes
    ----------
    measured, used
        Wall name -> total normal force on the wall, force units (compression positive): the
        measured total (sum of the recorded normal forces of its contacts with free grains) and the
        nearest total some member of the ensemble carries (weighted least squares).
    sigma
        Wall name -> the spread assumed for its measured total (force units, up to one common
        factor: only the ratios weigh): ``sqrt(sum_c 1 / n_c)`` over its contacts, ``n_c`` the number
        of measurements of contact c (uniform error per measurement).
    exact
        True when the measured loads themselves balance (``used`` is ``measured``).
    residual
        Largest residual of the member that proves ``used`` carried (relative to the force scale).
    """

    measured: dict[str, float]
    used: dict[str, float]
    sigma: dict[str, float]
    exact: bool
    residual: float

    @property
    def imbalance(self) -> dict[str, float]:
        """Wall name -> measured minus used total (force units): what no balanced network carries."""
        return {k: self.measured[k] - self.used[k] for k in self.measured}

    @property
    def imbalance_percent(self) -> dict[str, float]:
        """Wall name -> the imbalance as a percentage of the measured total (NaN for a zero total)."""
        return {k: 100.0 * v / self.measured[k] if self.measured[k] else float("nan") for k, v in self.imbalance.items()}

    def as_dict(self) -> dict[str, Any]:
        return {"measured": dict(self.measured), "used": dict(self.used), "imbalance": self.imbalance,
                "imbalance_percent": self.imbalance_percent, "sigma": dict(self.sigma), "exact": self.exact,
                "residual": self.residual,
                "weights": "uniform error per measurement: sigma_wall^2 = sum over its contacts of 1 / measurements"}


def _wall_sigma(network: Network, loads: dict[str, Any]) -> dict[str, float]:
    meta = network.metadata.get("photoelastic", {}) if isinstance(network.metadata, dict) else {}
    counts = meta.get("measurements") if isinstance(meta, dict) else None
    n = np.ones(network.n_contacts) if counts is None or len(counts) != network.n_contacts else \
        np.where(np.asarray(counts, dtype=float) > 0, np.asarray(counts, dtype=float), 1.0)
    row = {int(c): k for k, c in enumerate(network.contact_id)}
    return {name: float(np.sqrt(sum(1.0 / n[row[c]] for c in (w.contacts or ())))) for name, w in loads.items()}


def balanced_wall_loads(network: Network, measured: dict[str, Any], *, mu: float | None = None,
                        cone: ConeApproximation | None = None, max_imbalance: Any = None) -> tuple[dict[str, Any], WallLoadFit]:
    """The wall loads nearest to ``measured`` that some member of the ensemble carries.

    One QP (Clarabel; an SOCP with 3D cones): minimise ``sum_w ((W_w(f) - M_w) / sigma_w)^2`` over
    force networks ``f`` that balance every free grain (with its load, e.g. gravity; within
    ``max_imbalance`` for a soft ensemble), with ``fn >= 0`` and Coulomb, where ``W_w(f)`` is the
    total normal force on wall w and ``M_w`` its measured total. The set of totals that members
    carry is convex, so the nearest one is unique even where the member is not. Without a body
    force, opposite walls of a frictionless box must carry equal totals; a vertical frame under
    gravity carries its weight on the bottom. The answer is verified: the solver's member, with
    its balance corrected to rounding (least squares), must satisfy the model at the loads used to
    :data:`LOAD_VERIFY_RTOL` of the force scale. Loads within :data:`LOAD_SNAP_RTOL` of the
    measured ones are the measured ones.

    Parameters
    ----------
    network
        The network, loads included (e.g. :func:`fneopt.inference.with_gravity`).
    measured
        Wall name -> :class:`fneopt.walls.WallLoad` (:func:`fneopt.walls.measured_wall_loads`).
    mu, cone, max_imbalance
        As for :func:`fneopt.model.build_model`.

    Returns
    -------
    loads, fit
        Wall name -> WallLoad with the balanced total (same grains and contacts), and the
        :class:`WallLoadFit` report.

    Raises
    ------
    InfeasibleError
        No member carries any of the measured load (every balanced network on these contacts is
        zero, or the grain loads cannot be balanced at all).
    SolverError, VerificationError
        The QP failed, or its answer does not verify.
    """
    import dataclasses

    import clarabel
    import scipy.sparse as sp
    from scipy.sparse.linalg import lsqr

    from fneopt.errors import InfeasibleError, SolverError, VerificationError
    from fneopt.solve.clarabel_backend import conic_form
    from fneopt.walls import WallLoad, check_wall_loads

    loads = check_wall_loads(network, measured)
    target = {k: float(w.total) for k, w in loads.items()}
    sigma = _wall_sigma(network, loads)
    n_wall = sum(len(w.contacts or ()) for w in loads.values())
    total = sum(target.values())
    if not total > 0:
        raise ModelError("the measured wall loads are all zero: there is no load to balance")
    scale = None if np.any(network.load != 0) else total / n_wall
    # zero totals: the rows of walls whose contacts were all pruned drop out (they carry nothing)
    zero = {k: WallLoad(w.grains, 0.0, w.contacts) for k, w in loads.items()}
    model = build_model(network, mu=mu, cone=cone, wall_loads=zero, force_scale=scale, max_imbalance=max_imbalance)
    fs = model.force_scale
    rows = {lab.removeprefix("wall load "): k for k, lab in enumerate(model.eq_labels) if lab.startswith("wall load ")}
    names = [k for k in loads if k in rows]
    if not names or model.n_contacts == 0:
        raise InfeasibleError(f"{network.source}: no non-zero balanced network exists on these contacts (every wall "
                              "contact is a rattler's), so no wall load is carried: allow each grain a net force "
                              "(--max-imbalance S) or add the contacts the detection missed (fneopt infer --candidates)")
    keep = np.array([not lab.startswith("wall load ") for lab in model.eq_labels], dtype=bool)
    reduced = dataclasses.replace(model, A_eq=model.A_eq[keep], b_eq=model.b_eq[keep],
                                  eq_labels=tuple(lab for lab, k in zip(model.eq_labels, keep) if k))
    A, b, cones = conic_form(reduced)
    Aw = model.A_eq[[rows[k] for k in names]]
    w = np.array([1.0 / sigma[k] ** 2 for k in names])
    w = w / np.mean(w)
    m_w = np.array([target[k] for k in names]) / fs
    P = sp.triu(2.0 * (Aw.T @ sp.diags(w) @ Aw), format="csc")
    q = -2.0 * np.asarray(Aw.T @ (w * m_w)).ravel()
    kinds = {"zero": clarabel.ZeroConeT, "nonneg": clarabel.NonnegativeConeT, "soc": clarabel.SecondOrderConeT}
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    sol = clarabel.DefaultSolver(P, q, A, b, [kinds[kind](dim) for kind, dim in cones if dim], settings).solve()
    status = str(sol.status)
    if status in ("PrimalInfeasible", "AlmostPrimalInfeasible"):
        raise InfeasibleError(f"{network.source}: no force network balances the grain loads on these contacts, "
                              "whatever the wall loads")
    if status not in ("Solved", "AlmostSolved"):
        raise SolverError(f"the balanced wall loads' QP ended {status} (Clarabel)")
    x = np.asarray(sol.x, dtype=float)
    eq = reduced.A_eq
    if eq.shape[0]:  # the member's balance corrected to rounding: its wall totals are then exactly carried
        x = x - lsqr(eq, eq @ x - reduced.b_eq, atol=1e-15, btol=1e-15, iter_lim=50 * max(1, eq.shape[1]))[0]
    carried = np.maximum(np.asarray(Aw @ x).ravel(), 0.0) * fs
    used = {k: 0.0 for k in loads}
    used.update({k: float(v) for k, v in zip(names, carried)})
    if not sum(used.values()) > LOAD_ZERO_RTOL * total:
        raise InfeasibleError(f"{network.source}: no non-zero balanced network exists on these contacts, so no wall "
                              "load is carried (measured " + ", ".join(f"{k} {v:.4g}" for k, v in target.items()) +
                              "): allow each grain a net force (--max-imbalance S) or add the contacts the detection "
                              "missed (fneopt infer --candidates)")
    exact = all(abs(used[k] - target[k]) <= LOAD_SNAP_RTOL * fs for k in loads)
    if exact:
        used = dict(target)
    final = {k: WallLoad(v.grains, used[k], v.contacts) for k, v in loads.items()}
    check = build_model(network, mu=mu, cone=cone, wall_loads=final, force_scale=fs, max_imbalance=max_imbalance)
    res = check.verify(x)
    if not res.max <= LOAD_VERIFY_RTOL:
        raise VerificationError(f"the balanced wall loads are not carried by the QP's member: residuals "
                                f"{res.as_dict()} (relative to the force scale {fs:.6g}) above {LOAD_VERIFY_RTOL:g}")
    return final, WallLoadFit(target, used, sigma, exact, float(res.max))


# ==================================================================================== the smallest allowance
#: a witness of the smallest allowance must satisfy the soft model to this fraction of the force scale
ALLOWANCE_VERIFY_RTOL = 1e-7


@dataclass(frozen=True)
class SmallestImbalance:
    """The smallest allowance S at which the recorded forces fit the soft ensemble (``fneopt check --max-imbalance auto``).

    Attributes
    ----------
    member
        The smallest S at which the recorded network satisfies every grain's balance rows: the
        largest net force component or torque / radius over the free grains (force units). It is
        then a member of the soft ensemble only if it also obeys ``fn >= 0``, Coulomb and the wall
        loads (``member_violations`` counts the contacts that do not).
    interval
        The smallest S at which every recorded component lies within its interval ``[min, max]``
        over the soft ensemble: the largest, over components, of ``min S`` subject to the component
        at its recorded value (one LP each, HiGHS). Components outside at every S (a recorded
        ``fn < 0``; a wall load they cannot reach) are left out and listed in ``outside``.
    worst
        The component that sets ``interval`` (``contact ID n``).
    outside
        Components (``contact ID n``) that lie outside their interval at every S.
    per_component
        ``contact ID n`` -> its own smallest S (force units), for the components that needed an LP;
        the others lie between two points found earlier, inside their interval at ``interval``.
    mean_normal_force
        ``<|fn|>`` of the recorded forces (force units): the unit of the percentages.
    member_violations
        Contacts where the recorded forces break ``fn >= 0`` or Coulomb.
    n_solves, seconds
        LPs solved and their wall time.
    """

    member: float
    interval: float
    worst: str
    outside: tuple[str, ...]
    per_component: dict[str, float]
    mean_normal_force: float
    member_violations: int
    n_solves: int
    seconds: float

    def as_dict(self) -> dict[str, Any]:
        f = self.mean_normal_force
        return {"member": self.member, "member_percent": 100.0 * self.member / f, "interval": self.interval,
                "interval_percent": 100.0 * self.interval / f, "worst": self.worst, "outside": list(self.outside),
                "member_violations": self.member_violations, "n_solves": self.n_solves, "seconds": self.seconds,
                "mean_normal_force": f}


def smallest_imbalance(network: Network, *, mu: float | None = None, wall_loads: Any = None,
                       cone: ConeApproximation | None = None) -> SmallestImbalance:
    """The smallest uniform allowance ``S`` (force units) at which the recorded forces fit the soft ensemble.

    The soft ensemble at ``S`` (``build_model(max_imbalance=S)``) grows with ``S``, so each
    component's interval widens with it. With ``S`` as one more LP variable, the smallest ``S`` at
    which component k can take its recorded value is ``min S`` subject to the soft model's rows
    with ``S`` and ``x_k = recorded``: one LP per component, HiGHS warm-started from the last
    basis (only the fixed column's bounds change). The answer is the largest of these (at least the
    smallest S at which the soft ensemble is non-empty). Every point found lies in the ensemble at
    the largest S so far, so a component whose recorded value lies between two of them needs no LP:
    components are taken farthest from the first point first, and on the 535-disk test frame most
    are settled that way. Each answer's status is checked and its point verified against the soft
    model's rows at its own ``S`` (to :data:`ALLOWANCE_VERIFY_RTOL` of the force scale), the largest
    one also against the network (:meth:`fneopt.model.ForceModel.verify`). Minimality rests on
    HiGHS's optimal status.

    Raises
    ------
    ModelError
        No recorded forces, 3D Coulomb cones (not an LP; use a pyramid), or bad options.
    SolverError, VerificationError
        An LP failed, or its point does not verify.
    """
    import dataclasses
    import time

    import scipy.sparse as sp

    from fneopt.errors import InfeasibleError, SolverError, VerificationError
    from fneopt.solve import ConicProblem, SolverOptions, Status, get_backend

    if mu and network.dim == 3 and (cone is None or cone.kind == "exact"):
        raise ModelError("--max-imbalance auto solves LPs: 3D friction needs a pyramid (--cone inscribed-K)")
    start = time.perf_counter()
    fn_all, ft_all = recorded_components(network)
    mean_fn = float(np.mean(np.abs(fn_all)))
    if not mean_fn > 0:
        raise ModelError(f"{network.source}: the recorded normal forces are all zero")
    # built at S = <|fn|> (one scaled unit) to get every balance row as a soft pair, then moved to S = 0
    model = build_model(network, mu=mu, cone=cone, wall_loads=wall_loads, max_imbalance=mean_fn, force_scale=mean_fn)
    soft = np.array([lab.endswith((" upper", " lower")) and "balance grain" in lab for lab in model.ineq_labels])
    model = dataclasses.replace(model, h=model.h - soft.astype(float), max_imbalance=np.zeros(network.n_grains))
    x0 = model.scaled(fn_all, ft_all if model.n_tangential else None)
    gap = np.asarray(model.G @ x0 - model.h)
    member = float(np.max(gap[soft], initial=0.0)) * model.force_scale
    hard = model.G[~soft] @ x0 - model.h[~soft]
    violated = np.zeros(model.n_contacts, dtype=bool)
    violated |= x0[: model.n_contacts] < -ALLOWANCE_VERIFY_RTOL
    if hard.size:
        rows = np.flatnonzero(hard > ALLOWANCE_VERIFY_RTOL)
        cols = model.G[~soft][rows].indices
        violated[cols[cols < model.n_contacts]] = True

    n = model.n_vars
    # the soft model with S as one more column: soft rows row x - S <= b, the others as they are
    lower = np.append(model.lb, 0.0)
    upper = np.append(model.ub, np.inf)
    problem = ConicProblem(A_eq=sp.hstack([model.A_eq, sp.csr_matrix((model.A_eq.shape[0], 1))], format="csr"),
                           b_eq=np.asarray(model.b_eq, dtype=float),
                           G=sp.hstack([model.G, sp.csr_matrix(-soft.astype(float)[:, None])], format="csr"),
                           h=np.asarray(model.h, dtype=float), lb=lower, ub=upper)
    session = get_backend("highs").open(problem, SolverOptions())  # hot-started: only costs and bounds change
    names = [f"contact {int(c)} {comp}" for comp in model.component_names for c in model.network.contact_id]
    per: dict[str, float] = {}
    outside: list[str] = []
    tol = ALLOWANCE_VERIFY_RTOL

    counter = {"lps": 0}

    def solve(k: int | None, what: str, cost: np.ndarray | None = None, s_fixed: float | None = None):
        """One LP: min S with component k at its recorded value (None: free), or ``cost`` at S = ``s_fixed``.

        Returns the verified point (x, then S), or None if infeasible."""
        counter["lps"] += 1
        c = np.zeros(n + 1)
        if cost is None:
            c[-1] = 1.0
        else:
            c[:n] = cost
        if k is not None:
            session.change_bounds(k, x0[k], x0[k])
        if s_fixed is not None:
            session.change_bounds(n, s_fixed, s_fixed)
        out = session.minimize(c)
        if k is not None:
            session.change_bounds(k, lower[k], upper[k])
        if s_fixed is not None:
            session.change_bounds(n, 0.0, np.inf)
        if out.status is Status.INFEASIBLE:
            return None
        if out.status is not Status.OPTIMAL or out.x is None:
            raise SolverError("highs", out.status.value, f"the smallest allowance of {what}: HiGHS ended "
                              f"{out.raw_status}")
        x = np.asarray(out.x, dtype=float)
        x[-1] = max(float(x[-1]), 0.0)
        # the point, checked on the rows themselves: soft rows within S, the others exactly, x_k at its value
        rows = model.G @ x[:n] - model.h - np.where(soft, x[-1], 0.0)
        worst_row = max(float(np.max(rows, initial=0.0)),
                        float(np.max(np.abs(model.A_eq @ x[:n] - model.b_eq), initial=0.0)),
                        float(np.max(model.lb - x[:n], initial=0.0)), 0.0 if k is None else abs(float(x[k] - x0[k])))
        if not worst_row <= tol:
            raise VerificationError(f"the smallest allowance of {what}: HiGHS's point breaks the soft model by "
                                    f"{worst_row:.3g} of the force scale")
        return x

    first = solve(None, "a non-empty soft ensemble")
    if first is None:
        raise InfeasibleError(f"{network.source}: no allowance makes the soft ensemble non-empty (the wall loads or "
                              "grain loads cannot be carried at any S)")
    # every verified point lies in P(S) for the largest S so far (the sets grow with S): a component whose value
    # lies between two of them is inside its interval there (convexity) and needs no LP of its own
    lo, hi = first[:n].copy(), first[:n].copy()
    s_cur = float(first[-1])
    best: tuple[float, str, np.ndarray] = (s_cur * model.force_scale, "", first[:n])
    dead = np.zeros(n, dtype=bool)  # outside at every S
    dead[: model.n_contacts] = x0[: model.n_contacts] < 0
    outside = [names[k] for k in np.flatnonzero(dead)]
    while True:
        need_up = (x0 > hi + tol) & ~dead
        need_down = (x0 < lo - tol) & ~dead
        open_ = need_up | need_down
        if not open_.any():
            break
        # one aggregate LP at the current S pushes every unsettled component towards its value at once
        x = solve(None, "the unsettled components", cost=np.where(need_down, 1.0, 0.0) - np.where(need_up, 1.0, 0.0),
                  s_fixed=s_cur)
        if x is not None:
            lo, hi = np.minimum(lo, x[:n]), np.maximum(hi, x[:n])
            if int((((x0 > hi + tol) | (x0 < lo - tol)) & ~dead).sum()) < int(open_.sum()):
                continue
        # no progress: the farthest unsettled component needs a larger S, found by its own LP
        k = int(np.argmax(np.where(open_, np.maximum(x0 - hi, lo - x0), -np.inf)))
        x = solve(k, names[k])
        if x is None:
            dead[k] = True
            outside.append(names[k])
            continue
        per[names[k]] = float(x[-1]) * model.force_scale
        lo, hi = np.minimum(lo, x[:n]), np.maximum(hi, x[:n])
        if x[-1] > s_cur:
            s_cur = float(x[-1])
            best = (per[names[k]], names[k], x[:n])
    n_solves = counter["lps"]
    worst = best[1] or "(none: every component lies inside at the smallest non-empty S)"
    # the witness of the largest, verified against the network by the soft model at S
    res = build_model(network, mu=mu, cone=cone, wall_loads=wall_loads, max_imbalance=best[0],
                      force_scale=model.force_scale).verify(best[2])
    if not res.max <= tol:
        raise VerificationError(f"the smallest allowance ({worst}): its point breaks the soft model by "
                                f"{res.max:.3g} of the force scale ({res.as_dict()})")
    return SmallestImbalance(member, best[0], worst, tuple(outside), per, mean_fn, int(violated.sum()), n_solves,
                             time.perf_counter() - start)
