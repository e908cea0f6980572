"""Force inference: the balanced force network nearest to a measured one (weighted least squares).

Measured contact forces (photoelastic fits, noisy DEM output) do not balance. The inferred
network is the member of the force network ensemble nearest to the measurement,

    minimise  sum_c w_n,c (fn_c - fn_c^meas)^2 + w_t,c (ft_c - ft_c^meas)^2
    subject to  force balance on every free grain (and torque balance with friction),
                fn_c >= 0,  |ft_c| <= mu fn_c  (2D: two linear rows; 3D: the exact cone),
                optionally the stress of the measurement,

with ``w = n_c / sigma^2`` (``n_c`` measurements of contact c, e.g. the two per-disk fits of a
photoelastic contact: fitting their mean with weight 2 / sigma^2 is fitting both). The objective
is strictly convex, so the answer is unique: a QP (OSQP's own class, the fast path) or, with
3D cones, an SOCP; Clarabel solves both (the accurate path).

Two remedies for data whose contacts cannot balance exactly (:func:`fneopt.check.balanceability`
says so):

- soft balance (``sigma_balance``): the net force and torque / radius of every free grain become
  residual variables with the term ``(residual / sigma_balance)^2`` in the objective, an allowance
  for forces the contact list does not hold (base friction of disks lying on a table, gravity);
  rattlers are kept then, since a grain with one contact can carry force against its allowance;
- candidate contacts (``candidates``): unlisted pairs of disks whose surfaces are closer than
  ``candidates`` times their mean radius are added as unmeasured contacts (fn >= 0, Coulomb, no
  data term but a weak pull to zero, :data:`CANDIDATE_WEIGHT`), since photoelastic detection
  misses weak contacts.

Gravity (``gravity``, an acceleration along -y in 2D / -z in 3D) loads every free grain with its
weight, the masses from ``density`` (and ``thickness`` in 2D) or the metadata keys of these names.

Every solve checks its status and verifies the answer against the network (force and torque
balance unless soft, fn >= 0, Coulomb, stress) to :data:`BALANCE_TOL` of the mean measured normal
force ``<fn>``. OSQP's own polish usually reaches that. Otherwise (and always after Clarabel, whose
interior point stops near but not at the optimum) an active-set polish
(:func:`fneopt.inference.qp.polish`) solves the KKT system of the constraints active at the
optimum exactly; it is kept when it is feasible, its multipliers prove optimality and its
objective is not worse.

Stress: ``"free"`` imposes balance only; ``"measured"`` also the stress of the measured forces
(periodic cells: ``(1/V) sum f r`` as in :mod:`fneopt.model`; open networks: the Love-Weber sum
``sum_c f_c (x) (arm_i n_c [i free] + arm_j n_c [j free])`` over the contacts, divided by the area of
the bounding box of the free grains).

Units: forces in the network's units; ``sigma_n``, ``sigma_t``, ``sigma_balance`` in force units.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import scipy.sparse as sp

from fneopt.errors import InfeasibleError, ModelError, SolverError, VerificationError
from fneopt.inference.candidates import with_candidates
from fneopt.inference.qp import Fit, FitProblem, fit_problem, polish, solve_clarabel, solve_osqp
from fneopt.inference.result import InferenceResult, Measured, build_result
from fneopt.model import ForceModel, build_model, stress_pairs
from fneopt.network import Network
from fneopt.solve.status import Status

#: Largest accepted residual of an inferred network (force and torque balance, fn >= 0, Coulomb,
#: stress), relative to the mean measured normal force.
BALANCE_TOL = 1e-9
#: Weight of a candidate contact's pull to zero, relative to the median weight of a measured one:
#: small enough to leave the fit to the data, large enough to make the answer unique.
CANDIDATE_WEIGHT = 1e-6
SOLVERS = ("osqp", "clarabel")


# ==================================================================================== measured data
def measured_components(net: Network) -> tuple[np.ndarray, np.ndarray]:
    """Normal and tangential components (tangent basis of the network) of the recorded forces.

    Raises
    ------
    ModelError
        The network has no recorded forces.
    """
    if net.recorded_force is None:
        raise ModelError(f"{net.source}: the network has no recorded (measured) contact forces (contacts.force)")
    if net.dim not in (2, 3):
        raise ModelError(f"force inference is defined for d = 2 or 3, not d = {net.dim}")
    f = net.recorded_force
    return np.einsum("md,md->m", f, net.normal), np.einsum("md,mkd->mk", f, net.tangent_basis())


def measurement_counts(net: Network) -> np.ndarray:
    """Measurements per contact (``metadata["photoelastic"]["measurements"]``; default 1 each)."""
    meta = net.metadata.get("photoelastic", {}) if isinstance(net.metadata, dict) else {}
    counts = meta.get("measurements") if isinstance(meta, dict) else None
    if counts is None or len(counts) != net.n_contacts:
        return np.ones(net.n_contacts)
    out = np.asarray(counts, dtype=float)
    return np.where(out > 0, out, 1.0)


def love_weber_stress(net: Network, forces: np.ndarray) -> np.ndarray:
    """Symmetrised stress of an open network: sum_c f_c (x) l_c over the bounding-box area of free grains.

    ``l_c = arm_i n_c`` (when i is free) ``+ arm_j n_c`` (when j is free): the vectors from the
    centres of free grains to the contact point. Shape (d, d), force / length^(d-1).
    """
    lever = _lever(net)
    sigma = np.einsum("ma,mb->ab", forces, lever) / _area(net)
    return 0.5 * (sigma + sigma.T)


def _lever(net: Network) -> np.ndarray:
    free = ~net.fixed
    return (net.arm_i * free[net.i] + net.arm_j * free[net.j])[:, None] * net.normal


def _area(net: Network) -> float:
    free = ~net.fixed
    pos, rad = net.position[free], net.radius[free]
    if not free.any():
        raise ModelError(f"{net.source}: no free grains")
    return float(np.prod((pos + rad[:, None]).max(axis=0) - (pos - rad[:, None]).min(axis=0)))


def with_gravity(net: Network, gravity: float, density: float | None = None,
                 thickness: float | None = None) -> Network:
    """``net`` with the weight of every free grain in contact added to its load (along -y in 2D, -z in 3D).

    Masses: ``density * pi r^2 * thickness`` (2D disks) or ``density * 4/3 pi r^3`` (3D), with
    ``density`` and ``thickness`` from the arguments or else the metadata keys of these names;
    ``gravity * mass`` must come out in the network's force units.

    Raises
    ------
    ModelError
        A value missing, not finite or not > 0.
    """
    meta = net.metadata if isinstance(net.metadata, dict) else {}
    values = {"gravity": gravity, "density": density if density is not None else meta.get("density")}
    if net.dim == 2:
        values["thickness"] = thickness if thickness is not None else meta.get("thickness")
    for name, value in values.items():
        if value is None:
            raise ModelError(f"gravity needs the grains' {name}: give --{name} (or the metadata key {name!r})")
        if not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
            raise ModelError(f"{name} must be a finite number > 0, got {value!r}")
    r = net.radius
    volume = np.pi * r ** 2 * values["thickness"] if net.dim == 2 else 4.0 / 3.0 * np.pi * r ** 3
    load = np.array(net.load)
    # a grain without contacts rests on something the contact list does not hold: no weight to balance
    free = ~net.fixed & (net.contacts_per_grain() > 0)
    load[free, net.dim - 1] -= float(gravity) * float(values["density"]) * volume[free]
    return net.with_load(load)


# ==================================================================================== the model
def inference_model(net: Network, *, mu: float | None, stress: str = "free", force_scale: float,
                    prune: bool = True) -> tuple[ForceModel, sp.csr_matrix, np.ndarray]:
    """The force model of the fit and the extra stress rows of an open network.

    Returns
    -------
    model, S, s
        The balance model (stress rows only for ``stress="measured"`` in a periodic cell) and,
        for an open network with ``stress="measured"``, Love-Weber rows ``S x = s`` (scaled
        variables; empty otherwise). ``prune=False`` keeps rattlers (soft balance).
    """
    if stress not in ("free", "measured"):
        raise ModelError(f"stress must be 'free' or 'measured', got {stress!r}")
    target = None
    if stress == "measured" and net.periodic:
        sigma = np.einsum("ma,mb->ab", net.recorded_force, net.branch) / net.volume
        target = 0.5 * (sigma + sigma.T)
    model = build_model(net, mu=mu, stress=target, force_scale=force_scale, prune=prune)
    if model.stress is not None and target is None:  # a periodic cell always gets a stress: drop it (free)
        keep = np.array([not lab.startswith("stress") for lab in model.eq_labels], dtype=bool)
        imposed = {k: v for k, v in model.imposed.items() if k != "stress"}
        model = dataclasses.replace(model, A_eq=model.A_eq[keep], b_eq=model.b_eq[keep],
                                    eq_labels=tuple(lab for lab, k in zip(model.eq_labels, keep) if k), stress=None,
                                    imposed=imposed)
    S, s = sp.csr_matrix((0, model.n_vars)), np.zeros(0)
    if stress == "measured" and not net.periodic:
        S, s = _love_weber_rows(model, net)
    return model, S, s


def _love_weber_rows(model: ForceModel, measured: Network) -> tuple[sp.csr_matrix, np.ndarray]:
    net = model.network
    lever = _lever(net) / model.length_scale
    blocks = [net.normal] + ([net.tangent_basis()[:, k, :] for k in range(model.n_tangential)])
    target = love_weber_stress(measured, measured.recorded_force) * _area(measured)
    rows, rhs = [], []
    for a, b in stress_pairs(net.dim):
        rows.append(np.concatenate([0.5 * (v[:, a] * lever[:, b] + v[:, b] * lever[:, a]) for v in blocks]))
        rhs.append(target[a, b] / (model.force_scale * model.length_scale))
    return sp.csr_matrix(np.array(rows)), np.array(rhs)


# ==================================================================================== inference
def infer_forces(
    network: Network,
    *,
    sigma_n: float | np.ndarray,
    sigma_t: float | np.ndarray,
    mu: float | None = None,
    stress: str = "free",
    solver: str = "osqp",
    tolerance: float | None = None,
    sigma_balance: float | None = None,
    candidates: float | None = None,
    gravity: float | None = None,
    density: float | None = None,
    thickness: float | None = None,
) -> InferenceResult:
    """The balanced, non-cohesive, Coulomb-obeying force network nearest to the measured one.

    Parameters
    ----------
    network
        A network with measured forces (``recorded_force``); ``metadata["photoelastic"]
        ["measurements"]`` (if present) counts the measurements per contact.
    sigma_n, sigma_t
        Measurement error of the normal and tangential components, force units; scalars or one
        value per contact (input order). ``sigma_t`` is ignored when frictionless (the measured
        tangential forces then count in ``chi2`` against 0).
    mu
        Coulomb coefficient; ``None``: ``metadata["mu"]`` if the file has one, else frictionless.
    stress
        ``free`` (balance only) or ``measured`` (also the stress of the measured forces).
    solver
        ``osqp`` (fast path, polished) or ``clarabel`` (accurate path; needed for 3D cones).
    tolerance
        Solver tolerance (default: OSQP 1e-7, Clarabel 1e-10).
    sigma_balance
        Soft balance: the allowance (force units) for each free grain's net force and torque /
        radius; ``None``: exact balance.
    candidates
        Add unlisted pairs of disks closer than this many mean radii (surface gap) as unmeasured
        contacts (open networks); ``None``: the listed contacts only.
    gravity, density, thickness
        Gravity as a load (:func:`with_gravity`); ``None``: no gravity.

    Returns
    -------
    InferenceResult

    Raises
    ------
    ModelError
        No measured forces, <fn> <= 0, bad sigmas or options.
    SolverError
        The solver did not reach an optimum (status named).
    VerificationError
        The answer violates a constraint (or, with exact balance, balance) by more than
        :data:`BALANCE_TOL` <fn>.
    InfeasibleError
        No balanced network exists (a loaded grain without contacts, loads no contact network
        carries), or on an open network without loads only the zero network balances
        (:func:`fneopt.check.balanceability`, named grains).
    """
    if solver not in SOLVERS:
        raise ModelError(f"inference solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
    if sigma_balance is not None and not (np.isfinite(sigma_balance) and sigma_balance > 0):
        raise ModelError(f"sigma_balance must be finite and > 0, got {sigma_balance!r}")
    fn_meas, ft_meas = measured_components(network)
    mean_fn = float(np.mean(fn_meas)) if fn_meas.size else 0.0
    if not mean_fn > 0:
        raise ModelError(f"{network.source}: the mean measured normal force is {mean_fn:g}; nothing to fit")
    if mu is None:
        meta_mu = network.metadata.get("mu") if isinstance(network.metadata, dict) else None
        mu = float(meta_mu) if isinstance(meta_mu, (int, float)) else None
    sn = _sigma(sigma_n, network.n_contacts, "sigma_n")
    st = _sigma(sigma_t, network.n_contacts, "sigma_t")
    counts = measurement_counts(network)
    fitted = network
    if gravity is not None:
        fitted = with_gravity(fitted, gravity, density, thickness)
    n_new = 0
    if candidates is not None:
        fitted, n_new = with_candidates(fitted, candidates)
    pad = lambda a, value: np.concatenate([a, np.full((n_new,) + a.shape[1:], value)])  # noqa: E731
    measured = Measured(pad(fn_meas, 0.0), pad(ft_meas, 0.0), pad(counts, 0.0), pad(sn, np.median(sn)),
                        pad(st, np.median(st)), mean_fn, pad(np.zeros(network.n_contacts, dtype=bool), True))
    soft = sigma_balance is not None
    model, S, s = inference_model(fitted, mu=mu, stress=stress, force_scale=mean_fn, prune=not soft)
    if not soft:
        _require_balanceable(fitted, model, mu, stress, n_new, candidates)
    if model.has_cones and solver == "osqp":
        raise ModelError("OSQP takes linear constraints only: 3D friction needs --solver clarabel")
    problem = _problem(fitted, model, S, s, measured, sigma_balance)
    fit, x, polished = _solve(problem, solver, tolerance, network.source,
                              _imposed(network, gravity, stress, model.mu if model.frictional else 0.0))
    target = None
    if stress == "measured":
        target = model.stress if network.periodic else love_weber_stress(network, network.recorded_force)
    options = {"sigma_balance": None if sigma_balance is None else float(sigma_balance),
               "gravity": None if gravity is None else float(gravity)}
    return build_result(fitted, problem, S, x, measured, fit, polished, stress, target, love_weber_stress, options)


#: OSQP iterations before the fit goes to Clarabel: OSQP needed 96,000 (15 s) on a 535-disk frame with
#: 257 candidate contacts, where Clarabel took 17 iterations (0.09 s)
OSQP_MAX_ITER = 10000


def _imposed(net: Network, gravity: float | None, stress: str, mu: float) -> str:
    """What the exact-balance fit imposes, in the user's words (for the one message of an empty set)."""
    parts = []
    if gravity is not None:
        parts.append(f"gravity {gravity:g}")
    elif np.any(net.load != 0):
        parts.append("the grain loads")
    if stress == "measured":
        parts.append("the measured stress")
    loads = " and ".join(parts) or "the imposed loads"
    return loads + (f" with fn >= 0 and Coulomb (mu = {mu:g})" if mu > 0 else " with fn >= 0 (frictionless)")


def _infeasible(source: str, imposed: str, fit: Fit) -> InfeasibleError:
    """The one message of a fit whose exact balance has no non-cohesive, Coulomb network (either solver)."""
    return InfeasibleError(f"{source}: no force network on these contacts balances {imposed} "
                           f"({fit.backend}: {fit.raw}); try --sigma-balance")


def _solve(problem: FitProblem, solver: str, tolerance: float | None, source: str,
           imposed: str = "the loads") -> tuple[Fit, np.ndarray, str]:
    """The verified optimum: the solver's point or its polish; OSQP that stalls or misses goes to Clarabel.

    ``imposed`` describes the loads and stress for the message of an empty set (:func:`_infeasible`).
    """
    fit = solve_osqp(problem, tolerance or 1e-7, OSQP_MAX_ITER) if solver == "osqp" else \
        solve_clarabel(problem, tolerance or 1e-10)
    if fit.status is Status.INFEASIBLE:
        raise _infeasible(source, imposed, fit)
    stalled = fit.backend == "osqp" and fit.status in (Status.ITERATION_LIMIT, Status.INACCURATE)
    if fit.status is not Status.OPTIMAL and not stalled:
        raise SolverError(fit.backend, fit.status.value, f"{fit.raw} (force inference on {source})")
    x, polished = _polished(problem, fit) if not stalled else (fit.x, "none")
    worst = problem.violation(x) if not stalled else float("inf")
    if worst > BALANCE_TOL and fit.backend == "osqp":
        # OSQP stalled, or its point and both polishes missed (seen on a box with 12 of 98 contacts unlisted,
        # 5e-9 <fn>): the interior point with the active-set polish is the accurate path
        first = fit
        fit = solve_clarabel(problem, 1e-10)
        if fit.status is Status.INFEASIBLE:  # OSQP stalled on an empty set: Clarabel proves it empty
            raise _infeasible(source, imposed, dataclasses.replace(fit, raw=f"{fit.raw}, after osqp {first.raw}"))
        if fit.status is not Status.OPTIMAL:
            raise SolverError(fit.backend, fit.status.value, f"{fit.raw} (force inference on {source}, "
                                                             f"after osqp {first.raw})")
        x, polished = _polished(problem, fit)
        fit = dataclasses.replace(fit, raw=f"{fit.raw} (after osqp {first.raw})",
                                  iterations=first.iterations + fit.iterations, seconds=first.seconds + fit.seconds)
        worst = problem.violation(x)
    if worst > BALANCE_TOL:
        raise VerificationError(f"{fit.backend}: the inferred network violates balance or a constraint by "
                                f"{worst:.2e} <fn> (tolerance {BALANCE_TOL:g})")
    return fit, x, polished


def _require_balanceable(net: Network, model: ForceModel, mu: float | None, stress: str, n_new: int,
                         candidates: float | None) -> None:
    """Refuse a fit whose only balanced network is zero (open network, no loads, exact balance)."""
    if net.periodic or np.any(net.load != 0) or model.has_cones or stress != "free":
        return
    from fneopt.check import balanceability

    balance = balanceability(net, mu=mu)
    if balance.balanceable:
        return
    tried = f" (with {n_new} candidate contacts closer than {candidates:g} radii)" if candidates is not None else ""
    raise InfeasibleError(balance.message() + tried + "; exact balance is not this data's physics (base friction, "
                          "missed contacts): try --sigma-balance or --candidates, or check the walls and contact list")


def _problem(net: Network, model: ForceModel, S: sp.csr_matrix, s: np.ndarray, me: Measured,
             sigma_balance: float | None) -> FitProblem:
    """Weights and target of the kept contacts' variables (scaled units), and the soft rows' weights."""
    kept = np.flatnonzero(np.isin(net.contact_id, model.network.contact_id))
    nt = model.n_tangential
    fs = model.force_scale
    target = model.scaled(me.fn[kept], me.ft[kept] if nt else None)
    w_n = me.counts[kept] * (fs / me.sigma_n[kept]) ** 2
    w_t = me.counts[kept] * (fs / me.sigma_t[kept]) ** 2
    candidate = me.candidate[kept]
    if candidate.any():
        floor = CANDIDATE_WEIGHT * float(np.median(w_n[~candidate]))
        w_n, w_t = np.where(candidate, floor, w_n), np.where(candidate, floor, w_t)
    weights = np.concatenate([w_n] + [w_t] * nt)
    soft_weight = None
    if sigma_balance is not None:
        n_soft = sum(lab.startswith(("force", "torque")) for lab in model.eq_labels)
        soft_weight = np.full(n_soft, (fs / sigma_balance) ** 2)
    return fit_problem(model, weights, target, S, s, soft_weight)


def _polished(problem: FitProblem, fit: Fit) -> tuple[np.ndarray, str]:
    """The solver's point, or its active-set polish when that is verified and not worse."""
    x, polished = fit.x, fit.polished
    if polished == "osqp" and problem.violation(x) <= BALANCE_TOL:
        return x, polished
    # an interior point stops inside the optimal face's neighbourhood (Clarabel at 1e-10 was 4e-6 <fn> off
    # the optimum on an 80-disk packing): the active-set polish lands on it when it can prove it
    better = polish(problem, x)
    if better is None or problem.violation(better) > BALANCE_TOL:
        return x, polished
    objective = lambda z: float(np.sum(problem.weights * (z - problem.target) ** 2))  # noqa: E731
    # an infeasible x may undercut the optimum's objective: compare objectives only against a verified x
    if problem.violation(x) > BALANCE_TOL or objective(better) <= objective(x) * (1 + 1e-12) + 1e-12:
        return better, "active-set"
    return x, polished


def _sigma(value: Any, m: int, name: str) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (m,)) if np.ndim(value) == 0 else np.asarray(value, float)
    if arr.shape != (m,):
        raise ModelError(f"{name} must be a number or one value per contact ({m}), got shape {arr.shape}")
    if not np.all(np.isfinite(arr) & (arr > 0)):
        raise ModelError(f"{name} must be finite and > 0")
    return np.array(arr)
