"""How well the forces recorded in a network (a DEM's own) satisfy the force-network model.

A DEM packing at rest is one member of its force network ensemble: its contact forces balance
every grain (forces and, with friction, torques), are non-cohesive, obey Coulomb and produce the
measured stress. :func:`check_forces` measures each of these with
:meth:`fneopt.model.ForceModel.verify` and reports them relative to the mean normal force, so a
packing can be trusted (or not) before its ensemble is studied.

Conventions: the recorded force ``f_c`` is the force that grain i exerts on grain j; its normal
part is ``fn = f . n`` and its tangential components are ``ft_k = f . t_k`` in the basis of
:meth:`fneopt.network.Network.tangent_basis`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fneopt.errors import ModelError
from fneopt.model import ConeApproximation, ForceModel, build_model
from fneopt.network import Network

#: Relative slack under which a contact counts as sliding: ``|ft| >= (1 - SLIDING_RTOL) mu fn``.
SLIDING_RTOL = 1e-6


def recorded_components(net: Network) -> tuple[np.ndarray, np.ndarray]:
    """Normal and tangential components of the recorded forces.

    Returns
    -------
    fn, ft
        ``fn`` shape (M,), ``ft`` shape (M, d - 1) in the network's tangent basis (force units);
        for d > 3, ``ft`` has 0 columns and the tangential part is not decomposed.

    Raises
    ------
    ModelError
        If the network has no recorded forces.
    """
    if net.recorded_force is None:
        raise ModelError(f"{net.source}: the network has no recorded contact forces (contacts.force)")
    f = net.recorded_force
    fn = np.einsum("md,md->m", f, net.normal)
    if net.dim in (2, 3):
        ft = np.einsum("md,mkd->mk", f, net.tangent_basis())
    else:
        ft = np.zeros((net.n_contacts, 0))
    return fn, ft


def measured_stress(net: Network) -> np.ndarray:
    """Stress of the recorded forces, ``(1/V) sum_c f_c r_c`` symmetrised (compressive positive), d x d.

    Returns
    -------
    ndarray, shape (d, d)
        The symmetrised stress of the recorded forces, ``sum f (x) r / V``.
    """
    if net.recorded_force is None:
        raise ModelError(f"{net.source}: the network has no recorded contact forces (contacts.force)")
    if not net.periodic:
        raise ModelError(f"{net.source}: a measured stress needs a periodic box")
    sigma = np.einsum("ma,mb->ab", net.recorded_force, net.branch) / net.volume
    return 0.5 * (sigma + sigma.T)


def balanced_forces(network: Network, *, mu: float | None = None) -> tuple[np.ndarray, float]:
    """The exactly balanced force network nearest to the recorded forces (least squares).

    DEM forces balance every grain only to the rest criterion of the run (~1e-7 of the mean
    force). Near-isostatic packings have (almost) as many balance and stress equations as force
    components, so the stress of the recorded forces may fit no exactly balanced network: a
    frictionless isostatic packing's stress tensor is fixed by its geometry, and the last digits
    of the measured one then make the polytope empty. This projects the recorded forces, in the
    model's variables (fn, and ft with friction), onto the force-balance rows (and torque-balance
    rows when ``mu > 0``) by the minimum-norm correction (``scipy.sparse.linalg.lsqr``).

    Returns
    -------
    forces, correction
        Force that i exerts on j per contact, shape (M, d) (0 on contacts pruned as rattlers),
        and the largest change of a component relative to the mean recorded normal force.

    Raises
    ------
    ModelError
        No recorded forces, or an open network without loads.
    """
    from scipy.sparse.linalg import lsqr

    fn_all, ft_all = recorded_components(network)
    stress = measured_stress(network) if network.periodic else None
    model = build_model(network, mu=mu, stress=stress)
    kept = np.flatnonzero(np.isin(network.contact_id, model.network.contact_id))
    x0 = model.scaled(fn_all[kept], ft_all[kept] if model.n_tangential else None)
    rows = np.array([lab.startswith(("force balance", "torque balance")) for lab in model.eq_labels], dtype=bool)
    A, b = model.A_eq[rows], model.b_eq[rows]
    dx = lsqr(A, A @ x0 - b, atol=1e-15, btol=1e-15, iter_lim=50 * max(1, A.shape[1]))[0] if A.shape[0] else 0 * x0
    x = x0 - dx
    forces = np.zeros((network.n_contacts, network.dim))
    forces[kept] = model.force_vectors(x)
    mean_fn = float(np.mean(fn_all[kept])) if kept.size else 0.0
    correction = float(np.max(np.abs(dx), initial=0.0)) * model.force_scale / mean_fn if mean_fn > 0 else float("nan")
    return forces, correction


def balanced_stress(network: Network, *, mu: float | None = None) -> np.ndarray:
    """Stress (symmetrised, d x d) of :func:`balanced_forces`: a stress some balanced network carries.

    Use it in place of :func:`measured_stress` to bound the ensemble of near-isostatic DEM
    packings (frictionless ones above all), whose measured stress may fit no exactly balanced
    network.

    Returns
    -------
    ndarray, shape (d, d)
        The stress of the least-squares balanced correction of the recorded forces (force / length^(d-1)).
    """
    forces, _ = balanced_forces(network, mu=mu)
    sigma = np.einsum("ma,mb->ab", forces, network.branch) / network.volume
    return 0.5 * (sigma + sigma.T)


def ensemble_distance(model: ForceModel, x0: np.ndarray, solver: str = "auto") -> float:
    """Distance (max norm, scaled variables) from ``x0`` to the nearest member of the model's ensemble.

    One LP (SOCP with 3D cones): minimise ``t`` over ``x`` in the polytope with ``|x - x0| <= t``
    componentwise. A recorded network at distance ``d`` has every component within ``d`` of a
    member's, so it lies in ``[min - d, max + d]`` of every per-contact bound: this is what makes
    "the DEM's forces lie inside the bounds" checkable with a tolerance that is proven rather
    than guessed (near-isostatic polytopes are thin, and an imbalance of 1e-7 can move the nearest
    member by more).

    Raises
    ------
    InfeasibleError
        The ensemble is empty (e.g. an isostatic packing under its rounded measured stress).
    SolverError, VerificationError
        The solve failed.
    """
    import scipy.sparse as sp

    from fneopt.solve import ConicProblem, VerifyTolerance, get_backend, minimize

    n = model.n_vars
    x0 = np.asarray(x0, dtype=float)
    eye = sp.identity(n, format="csr")
    ones = sp.csr_matrix(np.ones((n, 1)))
    G = sp.vstack([sp.hstack([model.G, sp.csr_matrix((model.G.shape[0], 1))]),
                   sp.hstack([eye, -ones]), sp.hstack([-eye, -ones])], format="csr")
    problem = ConicProblem(
        A_eq=sp.hstack([model.A_eq, sp.csr_matrix((model.A_eq.shape[0], 1))], format="csr"), b_eq=model.b_eq,
        G=G, h=np.concatenate([model.h, x0, -x0]), lb=np.append(model.lb, 0.0), ub=np.append(model.ub, np.inf),
        soc_normal=model.soc_normal, soc_tangent=model.soc_tangent, mu=model.mu,
        eq_labels=model.eq_labels, imposed=dict(model.imposed))
    session = get_backend(solver, problem).open(problem)
    c = np.zeros(n + 1)
    c[-1] = 1.0
    sol = minimize(session, c, VerifyTolerance(1e-6, 1e-6))
    x = sol.x[:n]
    return float(np.max(np.abs(x - x0), initial=0.0))


def at_coulomb_limit(fn: np.ndarray, ft: np.ndarray, mu: float, rtol: float = SLIDING_RTOL) -> np.ndarray:
    """Boolean mask of contacts at the Coulomb limit, ``|ft| >= (1 - rtol) mu fn`` with ``fn > 0``.

    ``ft`` is (M,) or (M, d - 1); ``mu = 0`` marks none.
    """
    fn = np.asarray(fn, dtype=float)
    tn = np.abs(ft) if np.ndim(ft) == 1 else np.linalg.norm(np.asarray(ft, dtype=float).reshape(len(fn), -1), axis=1)
    if mu <= 0:
        return np.zeros(len(fn), dtype=bool)
    return (fn > 0) & (tn >= (1.0 - rtol) * mu * fn)


@dataclass(frozen=True)
class CheckResult:
    """The residuals of the recorded forces against the model.

    Attributes
    ----------
    max_violation
        The largest of ``residuals`` (dimensionless).
    residuals
        Per kind, relative to the mean normal force ``<fn>`` of the load-bearing contacts:
        ``force_balance`` (max over free grains of |sum of forces + load|), ``torque_balance``
        (max |sum of torques|, relative to ``<fn>`` times the mean branch length; friction only),
        ``nonnegativity`` (max(0, -min fn)), ``coulomb`` (max(0, max |ft| - mu fn), against the
        constraint the model imposes), ``cone`` (the same against the exact cone), ``stress``
        (max |sigma(kept forces) - sigma imposed| relative to the largest imposed component),
        ``rattlers`` (largest |f| on a contact the model pruned: forces that no balanced network
        can carry) and, for a frictionless model, ``tangential`` (largest |ft|: forces it cannot
        represent).
    worst
        Where the worst of each kind sits (grain or contact id), for the kinds above 0.
    mean_normal_force
        ``<fn>`` over the load-bearing contacts (force units).
    contacts, load_bearing_contacts, rattlers
        Input contacts, contacts kept by the model, grains pruned.
    sliding_contacts
        Load-bearing contacts at the Coulomb limit (``|ft| >= (1 - 1e-6) mu fn``).
    ensemble_distance
        Max-norm distance from the recorded forces to the nearest member of the ensemble,
        relative to ``<fn>`` (:func:`ensemble_distance`); ``None`` when not computed or when the
        ensemble is empty (then ``ensemble`` says so).
    ensemble
        ``"member within ensemble_distance"``, ``"empty"`` (no balanced network carries the
        imposed stress), ``"not computed"`` or the solver failure.
    balance
        Open networks without loads (measured forces against walls): :func:`balanceability`,
        whether any non-zero balanced network exists on the contacts (None otherwise).
    mu
        Friction coefficient of the model.
    stress_imposed
        The imposed stress (d x d list) or ``None`` (open network).
    model_summary
        :meth:`ForceModel.summary` of the model checked against.
    """

    max_violation: float
    residuals: dict[str, float]
    worst: dict[str, str]
    mean_normal_force: float
    contacts: int
    load_bearing_contacts: int
    rattlers: int
    sliding_contacts: int
    mu: float
    stress_imposed: list[list[float]] | None
    ensemble_distance: float | None = None
    ensemble: str = "not computed"
    model_summary: dict[str, Any] = field(default_factory=dict)
    balance: Balanceability | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "max_violation": self.max_violation,
            "residuals": dict(self.residuals),
            "worst": dict(self.worst),
            "mean_normal_force": self.mean_normal_force,
            "contacts": self.contacts,
            "load_bearing_contacts": self.load_bearing_contacts,
            "rattlers": self.rattlers,
            "sliding_contacts": self.sliding_contacts,
            "mu": self.mu,
            "stress_imposed": self.stress_imposed,
            "ensemble_distance": self.ensemble_distance,
            "ensemble": self.ensemble,
            "balanceable": None if self.balance is None else self.balance.as_dict(),
            "model": self.model_summary,
        }


def check_forces(
    network: Network,
    *,
    mu: float | None = None,
    pressure: float | None = None,
    stress: Any = None,
    cone: ConeApproximation | None = None,
    distance: bool = True,
    solver: str = "auto",
    wall_loads: Any = None,
    max_imbalance: Any = None,
) -> CheckResult:
    """Residuals of the network's recorded forces against its force-network model.

    Parameters
    ----------
    network
        A network with ``recorded_force``.
    mu
        Friction coefficient of the model (``None``: frictionless, which also reports the
        recorded tangential forces as the ``tangential`` residual).
    pressure, stress
        As for :func:`fneopt.model.build_model`. With neither, a periodic network gets the
        measured stress of all its recorded forces (so ``stress`` then measures the force
        carried by pruned contacts); an open one is loaded through its grains' loads.
    cone
        3D friction: the exact cone (default) or a pyramid.
    distance, solver
        Also compute :func:`ensemble_distance` (one LP/SOCP with ``solver``).
    wall_loads, max_imbalance
        As for :func:`fneopt.model.build_model`: imposed wall loads (the recorded forces' wall
        totals then differ from them by the ``force_balance`` residual) and the soft ensemble's
        allowance (residuals count only what exceeds it).

    Returns
    -------
    CheckResult
        Residuals of the recorded forces relative to the mean normal force, the worst contacts, and
        (``distance=True``) the max-norm distance to the ensemble.

    Raises
    ------
    ModelError
        No recorded forces, bad options, or nothing imposed.
    """
    fn_all, ft_all = recorded_components(network)
    if pressure is None and stress is None and network.periodic:
        stress = measured_stress(network)
    # measured forces against fixed walls (photoelastic): nothing is imposed; the forces set the unit
    scale = float(np.mean(np.abs(fn_all))) or None if not network.periodic and not np.any(network.load != 0) else None
    model = build_model(network, mu=mu, pressure=pressure, stress=stress, cone=cone, force_scale=scale,
                        wall_loads=wall_loads, max_imbalance=max_imbalance)
    # model contacts keep the input order, so the rows of the kept ids are in model order
    kept_mask = np.isin(network.contact_id, model.network.contact_id)
    kept = np.flatnonzero(kept_mask)
    fn, ft = fn_all[kept], ft_all[kept]
    if model.n_contacts == 0:
        raise ModelError(f"{network.source}: no load-bearing contacts to check")
    mean_fn = float(np.mean(fn))
    if not mean_fn > 0:
        raise ModelError(f"{network.source}: the mean recorded normal force is {mean_fn:g}; nothing to compare with")
    x = model.scaled(fn, ft if model.n_tangential else None)
    res = model.verify(x)
    rel = model.force_scale / mean_fn
    residuals = {
        "force_balance": res.force_balance * rel,
        "torque_balance": res.torque_balance * rel,
        "nonnegativity": res.nonnegativity * rel,
        "stress": res.stress,
    }
    if model.frictional:
        residuals["coulomb"] = res.coulomb * rel
        residuals["cone"] = res.cone * rel
    elif ft.shape[1]:
        residuals["tangential"] = float(np.max(np.linalg.norm(ft, axis=1), initial=0.0)) / mean_fn
    pruned = np.flatnonzero(~kept_mask)
    rattler_force = np.linalg.norm(network.recorded_force[pruned], axis=1) if pruned.size else np.zeros(0)
    residuals["rattlers"] = float(np.max(rattler_force, initial=0.0)) / mean_fn
    worst = _worst(model, x, fn, ft, residuals, network.contact_id[pruned], rattler_force)
    sliding = int(at_coulomb_limit(fn, ft, model.mu).sum()) if model.frictional else 0
    balance = None
    if not network.periodic and not np.any(network.load != 0) and not (model.frictional and network.dim == 3):
        balance = balanceability(network, mu=mu)
    dist, verdict = None, "not computed"
    if balance is not None and not balance.balanceable:  # the only member is zero: a distance to it says nothing
        verdict = "empty: " + balance.message()
    elif distance:
        from fneopt.errors import InfeasibleError, SolverError, VerificationError

        try:
            dist = ensemble_distance(model, x, solver) * model.force_scale / mean_fn
            verdict = "member within ensemble_distance"
        except InfeasibleError:
            verdict = ("empty: no balanced force network carries the imposed stress (near-isostatic packings: impose "
                       "balanced_stress(), fneopt check --balanced-stress)")
        except (SolverError, VerificationError) as exc:
            verdict = f"not computed: {str(exc).splitlines()[0]}"
    return CheckResult(
        max_violation=float(max(residuals.values())),
        residuals={k: float(v) for k, v in residuals.items()},
        worst=worst,
        mean_normal_force=mean_fn,
        contacts=network.n_contacts,
        load_bearing_contacts=model.n_contacts,
        rattlers=len(model.prune_report.grains),
        sliding_contacts=sliding,
        mu=model.mu,
        stress_imposed=None if model.stress is None else model.stress.tolist(),
        ensemble_distance=dist,
        ensemble=verdict,
        model_summary=model.summary(),
        balance=balance,
    )


def _worst(model: ForceModel, x: np.ndarray, fn: np.ndarray, ft: np.ndarray, residuals: dict[str, float],
           pruned_ids: np.ndarray, rattler_force: np.ndarray) -> dict[str, str]:
    net = model.network
    out: dict[str, str] = {}
    f = model.force_vectors(x)
    free = np.flatnonzero(~net.fixed)
    if residuals["force_balance"] > 0 and free.size:
        total = net.load.copy()
        np.add.at(total, net.j, f)
        np.add.at(total, net.i, -f)
        g = free[int(np.argmax(np.abs(total[free]).max(axis=1)))]
        out["force_balance"] = f"grain {int(net.grain_id[g])}"
    if residuals["torque_balance"] > 0 and free.size:
        torque = model.grain_torques(f)
        mag = np.abs(torque[free]) if torque.ndim == 1 else np.abs(torque[free]).max(axis=1)
        out["torque_balance"] = f"grain {int(net.grain_id[free[int(np.argmax(mag))]])}"
    if residuals["nonnegativity"] > 0:
        out["nonnegativity"] = f"contact {int(net.contact_id[int(np.argmin(fn))])}"
    if residuals.get("coulomb", 0.0) > 0 or residuals.get("cone", 0.0) > 0:
        excess = np.linalg.norm(ft, axis=1) - model.mu * fn
        out["coulomb"] = f"contact {int(net.contact_id[int(np.argmax(excess))])}"
    if residuals.get("tangential", 0.0) > 0:
        out["tangential"] = f"contact {int(net.contact_id[int(np.argmax(np.linalg.norm(ft, axis=1)))])}"
    if residuals["rattlers"] > 0:
        out["rattlers"] = f"contact {int(pruned_ids[int(np.argmax(rattler_force))])}"
    return out


#: a balanced network counts as non-zero when its total normal force exceeds this fraction of the bound
BALANCE_ZERO_TOL = 1e-9


@dataclass(frozen=True)
class Balanceability:
    """Whether any non-zero force network balances every free grain of a network with no loads on it.

    Attributes
    ----------
    balanceable
        True when the LP ``max sum fn`` subject to force (and, with friction, torque) balance of
        every free grain, ``fn >= 0``, Coulomb and ``mean fn <= 1`` reaches more than
        :data:`BALANCE_ZERO_TOL`: some non-zero balanced, non-cohesive network exists.
    max_mean_fn
        That LP's optimum: 1 (the normalisation) when balanceable, ~0 when not (dimensionless).
    heaviest_grains
        Without a non-zero network: the grain ids (up to 5) that the LP's multipliers, the
        certificate that ``sum fn = 0`` is optimal, weigh most (the sum of |multiplier| over their
        balance rows), with those weights; empty when balanceable.
    pruned_grains
        Grains removed first as rattlers (they can carry no force in any balanced network).
    """

    balanceable: bool
    max_mean_fn: float
    heaviest_grains: tuple[tuple[int, float], ...]
    pruned_grains: int

    def message(self) -> str:
        """One line for users."""
        if self.balanceable:
            return "a non-zero balanced network exists on these contacts"
        head = "no non-zero balanced network exists on these contacts: "
        if not self.heaviest_grains:
            # no certificate names a grain: every contact went with the rattlers (or the LP had no rows)
            return head + (f"pruning {self.pruned_grains} rattler grains left no contact that can carry force"
                           if self.pruned_grains else "every balanced, non-cohesive, Coulomb network is zero")
        heavy = ", ".join(f"{g} ({w:.3g})" for g, w in self.heaviest_grains)
        return head + f"every balanced, non-cohesive, Coulomb network is zero (certificate weighs grains {heavy} most)"

    def as_dict(self) -> dict[str, Any]:
        return {"balanceable": self.balanceable, "max_mean_fn": self.max_mean_fn,
                "heaviest_grains": [list(p) for p in self.heaviest_grains], "pruned_grains": self.pruned_grains,
                "message": self.message()}


def balanceability(network: Network, *, mu: float | None = None) -> Balanceability:
    """Is there a non-zero balanced force network on these contacts? One LP (HiGHS), loads ignored.

    The question an experiment's contact list must pass before a fit: with walls as fixed bodies and
    no loads, the balanced networks form a cone through zero; if it holds only zero, a least-squares
    fit of measured forces returns (nearly) zero forces, which is no answer. 2D, or 3D pyramids.

    Raises
    ------
    ModelError
        Exact 3D cones (not an LP).
    """
    import scipy.sparse as sp
    from scipy.optimize import linprog

    if mu and network.dim == 3:
        raise ModelError("the balance LP takes 2D networks (or frictionless 3D): 3D Coulomb cones are not linear")
    model = build_model(network.with_load(np.zeros_like(network.load)), mu=mu, force_scale=1.0)
    pruned = model.input_grains - model.network.n_grains
    if model.n_contacts == 0:
        return Balanceability(False, 0.0, (), pruned)
    keep = np.array([lab.startswith(("force balance", "torque balance")) for lab in model.eq_labels], dtype=bool)
    A, labels = model.A_eq[keep], [lab for lab, k in zip(model.eq_labels, keep) if k]
    m, n = model.n_contacts, model.n_vars
    cost = np.zeros(n)
    cost[:m] = -1.0 / m
    norm = np.zeros((1, n))
    norm[0, :m] = 1.0 / m
    G = sp.vstack([model.G, sp.csr_matrix(norm)], format="csr")
    h = np.concatenate([model.h, [1.0]])
    bounds = [(lo if np.isfinite(lo) else None, hi if np.isfinite(hi) else None) for lo, hi in zip(model.lb, model.ub)]
    res = linprog(cost, A_ub=G, b_ub=h, A_eq=A if A.shape[0] else None, b_eq=np.zeros(A.shape[0]) if A.shape[0] else None,
                  bounds=bounds, method="highs")
    if res.status != 0:
        raise ModelError(f"the balance LP failed: {res.message}")
    best = max(float(-res.fun), 0.0)
    if best > BALANCE_ZERO_TOL:
        return Balanceability(True, best, (), pruned)
    weight: dict[int, float] = {}
    for lab, y in zip(labels, np.abs(res.eqlin.marginals) if A.shape[0] else []):
        grain = int(lab.split("grain ")[1].split()[0])
        weight[grain] = weight.get(grain, 0.0) + float(y)
    top = sorted(weight.items(), key=lambda kv: -kv[1])[:5]
    return Balanceability(False, best, tuple((g, w) for g, w in top if w > 0), pruned)
