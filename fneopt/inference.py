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

Every solve checks its status and verifies the answer against the network (force and torque
balance, fn >= 0, Coulomb, stress) to :data:`BALANCE_TOL` of the mean measured normal force
``<fn>``. OSQP's own polish usually reaches that. Otherwise (and always after Clarabel, whose
interior point stops near but not at the optimum) an active-set polish (:func:`polish`) solves
the KKT system of the constraints active at the optimum exactly; it is kept when it is feasible,
its multipliers prove optimality and its objective is not worse.

Stress: ``"free"`` imposes balance only; ``"measured"`` also the stress of the measured forces
(periodic cells: ``(1/V) sum f r`` as in :mod:`fneopt.model`; open networks: the Love-Weber sum
``sum_c f_c (x) (arm_i n_c [i free] + arm_j n_c [j free])`` over the contacts, divided by the area of
the bounding box of the free grains).

The per-grain answer to "how far from mechanical equilibrium is my measurement?" is
:func:`grain_imbalance` (net force and torque on every free grain relative to <fn>, torques
divided by the grain radius) with its map :func:`plot_imbalance` (``fneopt check --per-grain
--plot``).

Units: forces in the network's units; ``sigma_n``, ``sigma_t`` in force units.
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
import scipy.sparse as sp

from fneopt.errors import InfeasibleError, ModelError, SolverError, VerificationError
from fneopt.model import ForceModel, build_model, stress_pairs
from fneopt.network import Network
from fneopt.solve.status import Status, translate

#: Largest accepted residual of an inferred network (force and torque balance, fn >= 0, Coulomb,
#: stress), relative to the mean measured normal force.
BALANCE_TOL = 1e-9
#: A contact counts as carrying zero force below this fraction of <fn>, and as at the Coulomb
#: limit when |ft| >= (1 - LIMIT_RTOL) mu fn.
ZERO_RTOL = 1e-7
LIMIT_RTOL = 1e-6
#: Inequalities within this (scaled) distance of active at the solver's point start the polish.
ACTIVE_TOL = 1e-6
SOLVERS = ("osqp", "clarabel")


@dataclass(frozen=True)
class InferenceResult:
    """The inferred force network and how it differs from the measurement.

    Attributes
    ----------
    table
        One row per input contact, indexed by ``contact`` id: ``i, j`` (grain ids), ``fn_measured,
        ft_measured, fn, ft`` (force units; 2D ``ft`` along ``t = (-n_y, n_x)``; 3D the tangential
        magnitude), ``dfn, dft`` (inferred minus measured), ``change`` (|f - f_meas| / <fn>),
        ``at_zero``, ``at_coulomb`` (bools), ``rattler`` (pruned: carries no force in any balanced
        network), ``measurements``.
    forces
        Inferred force that i exerts on j, shape (M, d), input contact order.
    chi2, dof, chi2_per_dof
        Weighted misfit of the inferred network, the number of independent constraints it had to
        meet (equality rows after the structural redundancies are dropped, plus the active
        inequalities) and their ratio (about 1 when the sigmas are right and the truth is balanced).
    pair_chi2, pair_dof
        Misfit between repeated measurements of one contact (constant; not in ``chi2``).
    mean_normal_force
        <fn> of the measurement (force units): the unit of every relative figure.
    residuals_before, residuals_after
        Figures of the measured and of the inferred network relative to <fn>: ``force_balance``,
        ``torque_balance`` (max over free grains; torque divided by the grain radius),
        ``force_balance_rms``, ``torque_balance_rms``, ``negative_fn`` (count), ``min_fn``,
        ``coulomb_violations`` (count), ``coulomb`` (max |ft| - mu fn), ``stress`` (relative to the
        largest imposed component; 0 when free).
    rms_change, max_change
        Root mean square and largest |f - f_meas| per contact, relative to <fn>.
    at_zero, at_coulomb
        Contacts (load-bearing) inferred with zero force / at the Coulomb limit.
    backend, status, raw_status, iterations, seconds, polished
        Provenance: solver, its translated and own status, iterations, wall time of the solves
        (seconds), and which polish produced the answer (``"osqp"``, ``"active-set"`` or ``"none"``).
    mu, sigma_n, sigma_t, stress
        The options of the fit (sigmas in force units; ``stress`` ``free`` or ``measured``).
    """

    table: pd.DataFrame
    forces: np.ndarray
    chi2: float
    dof: int
    chi2_per_dof: float
    pair_chi2: float
    pair_dof: int
    mean_normal_force: float
    residuals_before: dict[str, float]
    residuals_after: dict[str, float]
    rms_change: float
    max_change: float
    at_zero: int
    at_coulomb: int
    backend: str
    status: str
    raw_status: str
    iterations: int
    seconds: float
    polished: str
    mu: float
    sigma_n: float
    sigma_t: float
    stress: str
    x: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    def as_dict(self) -> dict[str, Any]:
        """The figures (no per-contact table) as plain Python values."""
        return {
            "chi2": self.chi2, "dof": self.dof, "chi2_per_dof": self.chi2_per_dof,
            "pair_chi2": self.pair_chi2, "pair_dof": self.pair_dof,
            "mean_normal_force": self.mean_normal_force,
            "residuals_before": dict(self.residuals_before), "residuals_after": dict(self.residuals_after),
            "rms_change": self.rms_change, "max_change": self.max_change,
            "at_zero": self.at_zero, "at_coulomb": self.at_coulomb, "contacts": int(len(self.table)),
            "rattler_contacts": int(self.table["rattler"].sum()),
            "backend": self.backend, "status": self.status, "raw_status": self.raw_status,
            "iterations": self.iterations, "seconds": self.seconds, "polished": self.polished,
            "mu": self.mu, "sigma_n": self.sigma_n, "sigma_t": self.sigma_t, "stress": self.stress,
        }

    def network(self, measured: Network) -> Network:
        """``measured`` with the inferred forces as its recorded forces (and the fit in the metadata)."""
        meta = {**dict(measured.metadata), "inferred": {k: v for k, v in self.as_dict().items()
                                                        if not isinstance(v, dict)}}
        forces = np.array(self.forces)
        forces.setflags(write=False)
        return dataclasses.replace(measured, recorded_force=forces, metadata=meta)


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


# ==================================================================================== the model
def inference_model(net: Network, *, mu: float | None, stress: str = "free",
                    force_scale: float) -> tuple[ForceModel, sp.csr_matrix, np.ndarray]:
    """The force model of the fit and the extra stress rows of an open network.

    Returns
    -------
    model, S, s
        The balance model (stress rows only for ``stress="measured"`` in a periodic cell) and,
        for an open network with ``stress="measured"``, Love-Weber rows ``S x = s`` (scaled
        variables; empty otherwise).
    """
    if stress not in ("free", "measured"):
        raise ModelError(f"stress must be 'free' or 'measured', got {stress!r}")
    target = None
    if stress == "measured" and net.periodic:
        sigma = np.einsum("ma,mb->ab", net.recorded_force, net.branch) / net.volume
        target = 0.5 * (sigma + sigma.T)
    model = build_model(net, mu=mu, stress=target, force_scale=force_scale)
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


# ==================================================================================== solving
@dataclass(frozen=True)
class _Fit:
    x: np.ndarray
    backend: str
    status: Status
    raw: str
    iterations: int
    seconds: float
    polished: str


def _osqp(P: sp.csc_matrix, q: np.ndarray, A: sp.csc_matrix, lo: np.ndarray, hi: np.ndarray, tol: float) -> _Fit:
    import osqp

    from fneopt.solve.osqp_backend import STATUS_TABLE

    solver = osqp.OSQP()
    solver.setup(P, q, A, lo, hi, verbose=False, eps_abs=tol, eps_rel=tol, polishing=True, polish_refine_iter=10,
                 max_iter=200000, eps_prim_inf=1e-12, eps_dual_inf=1e-12)
    start = time.perf_counter()
    res = solver.solve(raise_error=False)
    seconds = time.perf_counter() - start
    raw = str(res.info.status)
    status = translate(STATUS_TABLE, raw)
    x = np.array(res.x) if res.x is not None else np.zeros(0)
    polished = "osqp" if int(res.info.status_polish) == 1 else "none"
    return _Fit(x, "osqp", status, raw, int(res.info.iter), seconds, polished)


def _clarabel(model: ForceModel, P: sp.csc_matrix, q: np.ndarray, S: sp.csr_matrix, s: np.ndarray, tol: float) -> _Fit:
    import clarabel

    from fneopt.solve.clarabel_backend import STATUS_TABLE, conic_form

    A, b, cone_list = conic_form(model)
    cones = []
    for kind, dim in cone_list:
        cones.append({"zero": clarabel.ZeroConeT, "nonneg": clarabel.NonnegativeConeT,
                      "soc": clarabel.SecondOrderConeT}[kind](dim))
    if S.shape[0]:
        A = sp.vstack([S, A], format="csc")
        b = np.concatenate([s, b])
        cones.insert(0, clarabel.ZeroConeT(S.shape[0]))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tol
    start = time.perf_counter()
    sol = clarabel.DefaultSolver(sp.triu(P, format="csc"), q, A, b, cones, settings).solve()
    seconds = time.perf_counter() - start
    raw = str(sol.status)
    return _Fit(np.array(sol.x), "clarabel", translate(STATUS_TABLE, raw), raw, int(sol.iterations), seconds, "none")


def polish(model: ForceModel, weights: np.ndarray, target: np.ndarray, x: np.ndarray, S: sp.csr_matrix | None = None,
           s: np.ndarray | None = None, rounds: int = 30) -> np.ndarray | None:
    """Active-set polish of an approximate QP optimum (linear constraints only).

    Starting from the inequalities active at ``x`` (fn within :data:`ACTIVE_TOL` of 0, Coulomb
    rows within it of their limit), the KKT system of ``min sum w (x - target)^2`` with the balance
    rows and the active rows as equalities is solved by a regularised sparse LU with iterative
    refinement; violated rows are added and rows whose multipliers have the wrong sign dropped,
    for up to ``rounds`` rounds. Returns the point once it satisfies every inequality and every
    active multiplier has the sign of optimality (it is then the optimum), else ``None``.
    """
    if model.has_cones:
        return None
    n, m = model.n_vars, model.n_contacts
    S = S if S is not None else sp.csr_matrix((0, n))
    s = s if s is not None else np.zeros(0)
    # every inequality as a row of R x <= r: the Coulomb rows, then -fn <= 0
    R = sp.vstack([model.G, -sp.identity(n, format="csr")[:m]], format="csr")
    r = np.concatenate([model.h, np.zeros(m)])
    active = R @ x - r >= -ACTIVE_TOL
    for _ in range(rounds):
        solved = _kkt(model, weights, target, S, s, R[active], r[active])
        if solved is None:
            return None
        xp, lam = solved
        slack = R @ xp - r
        violated = ~active & (slack > 1e-12)
        scale = max(1.0, float(np.max(np.abs(lam), initial=0.0)))
        wrong = np.zeros_like(active)
        wrong[np.flatnonzero(active)] = lam < -1e-9 * scale
        if not violated.any() and not wrong.any():
            return xp
        active = (active & ~wrong) | violated
    return None


def _kkt(model: ForceModel, weights: np.ndarray, target: np.ndarray, S: sp.csr_matrix, s: np.ndarray,
         R: sp.csr_matrix, r: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Solve min sum w (x - t)^2 s.t. balance, S x = s, R x = r; the multipliers of the R rows (>= 0 at an optimum)."""
    from scipy.sparse.linalg import splu

    n = model.n_vars
    C = sp.vstack([model.A_eq, S, R], format="csc")
    d = np.concatenate([model.b_eq, s, r])
    k = C.shape[0]
    w = weights / float(np.max(weights))  # the optimum does not depend on the objective's scale
    K = sp.bmat([[sp.diags(w), C.T], [C, None]], format="csc")
    K_reg = (K - sp.block_diag([sp.csc_matrix((n, n)), 1e-11 * sp.identity(k)], format="csc")).tocsc()
    rhs = np.concatenate([w * target, d])
    try:
        lu = splu(K_reg)
    except RuntimeError:
        return None
    sol = lu.solve(rhs)
    for _ in range(50):
        res = rhs - K @ sol
        if np.max(np.abs(res)) <= 1e-14 * max(1.0, float(np.max(np.abs(rhs)))):
            break
        sol = sol + lu.solve(res)
    # stationarity W (x - t) + C^T lam = 0 with lam >= 0 on rows R x <= r
    return sol[:n], sol[n + model.A_eq.shape[0] + S.shape[0]:]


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
        The answer is not balanced (or violates a constraint) to :data:`BALANCE_TOL` <fn>.
    InfeasibleError
        No balanced network exists (a loaded grain without contacts), or on an open network without
        loads only the zero network balances (:func:`fneopt.check.balanceability`, named grains).
    """
    if solver not in SOLVERS:
        raise ModelError(f"inference solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
    fn_all, ft_all = measured_components(network)
    mean_fn = float(np.mean(fn_all)) if fn_all.size else 0.0
    if not mean_fn > 0:
        raise ModelError(f"{network.source}: the mean measured normal force is {mean_fn:g}; nothing to fit")
    if mu is None:
        meta_mu = network.metadata.get("mu") if isinstance(network.metadata, dict) else None
        mu = float(meta_mu) if isinstance(meta_mu, (int, float)) else None
    sn = _sigma(sigma_n, network.n_contacts, "sigma_n")
    st = _sigma(sigma_t, network.n_contacts, "sigma_t")
    counts = measurement_counts(network)
    model, S, s = inference_model(network, mu=mu, stress=stress, force_scale=mean_fn)
    if not network.periodic and not np.any(network.load != 0) and not model.has_cones and stress == "free":
        from fneopt.check import balanceability

        balance = balanceability(network, mu=mu)
        if not balance.balanceable:  # a fit would return (nearly) the zero network: no answer
            raise InfeasibleError(balance.message() + "; exact balance is not this data's physics (base friction, "
                                  "missed contacts): fit a subset, or check the walls and contact list")
    if model.has_cones and solver == "osqp":
        raise ModelError("OSQP takes linear constraints only: 3D friction needs --solver clarabel")
    kept = np.flatnonzero(np.isin(network.contact_id, model.network.contact_id))
    nt = model.n_tangential
    fs = model.force_scale
    target = model.scaled(fn_all[kept], ft_all[kept] if nt else None)
    w_n = counts[kept] * (fs / sn[kept]) ** 2
    weights = np.concatenate([w_n] + [counts[kept] * (fs / st[kept]) ** 2] * nt)
    P = sp.diags(weights, format="csc")
    q = -weights * target

    if solver == "osqp":
        n = model.n_vars
        A = sp.vstack([model.A_eq, S, model.G, sp.identity(n, format="csr")], format="csc")
        lo = np.concatenate([model.b_eq, s, np.full(model.G.shape[0], -np.inf), model.lb])
        hi = np.concatenate([model.b_eq, s, model.h, model.ub])
        fit = _osqp(P, q, A, lo, hi, tolerance or 1e-7)
    else:
        fit = _clarabel(model, P, q, S, s, tolerance or 1e-10)
    if fit.status is not Status.OPTIMAL:
        raise SolverError(fit.backend, fit.status.value, f"{fit.raw} (force inference on {network.source})")
    x = fit.x
    polished = fit.polished
    if polished != "osqp" or _worst(model, x, S, s) > BALANCE_TOL:
        # an interior point stops inside the optimal face's neighbourhood (Clarabel at 1e-10 was 4e-6 <fn> off
        # the optimum on an 80-disk packing): the active-set polish lands on it when it can prove it
        better = polish(model, weights, target, x, S, s)
        objective = lambda z: float(np.sum(weights * (z - target) ** 2))  # noqa: E731
        # an infeasible x may undercut the optimum's objective: compare objectives only against a verified x
        if better is not None and _worst(model, better, S, s) <= BALANCE_TOL and (
                _worst(model, x, S, s) > BALANCE_TOL or objective(better) <= objective(x) * (1 + 1e-12) + 1e-12):
            x, polished = better, "active-set"
    worst = _worst(model, x, S, s)
    if worst > BALANCE_TOL:
        raise VerificationError(f"{fit.backend}: the inferred network violates balance or a constraint by "
                                f"{worst:.2e} <fn> (tolerance {BALANCE_TOL:g}); try --solver clarabel")
    return _result(network, model, x, S, s, fn_all, ft_all, kept, counts, sn, st, mean_fn, fit, polished, stress)


def _sigma(value: Any, m: int, name: str) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(value, dtype=float), (m,)) if np.ndim(value) == 0 else np.asarray(value, float)
    if arr.shape != (m,):
        raise ModelError(f"{name} must be a number or one value per contact ({m}), got shape {arr.shape}")
    if not np.all(np.isfinite(arr) & (arr > 0)):
        raise ModelError(f"{name} must be finite and > 0")
    return np.array(arr)


def _worst(model: ForceModel, x: np.ndarray, S: sp.csr_matrix, s: np.ndarray) -> float:
    """Largest residual of x relative to <fn> (= the force scale here)."""
    res = model.verify(x)
    extra = float(np.max(np.abs(S @ x - s), initial=0.0)) if S.shape[0] else 0.0
    return max(res.max, res.cone, extra)


def _figures(net: Network, forces: np.ndarray, mu: float, scale: float, stress_target: np.ndarray | None) -> dict[str, float]:
    """Residual figures of contact forces ``forces`` (M, d) on the whole network, relative to ``scale``."""
    free = ~net.fixed
    total = net.load.copy()
    np.add.at(total, net.j, forces)
    np.add.at(total, net.i, -forces)
    force = np.linalg.norm(total[free], axis=1) / scale
    out = {"force_balance": float(np.max(force, initial=0.0)),
           "force_balance_rms": float(np.sqrt(np.mean(force ** 2))) if force.size else 0.0}
    n = net.normal
    cross = n[:, 0] * forces[:, 1] - n[:, 1] * forces[:, 0] if net.dim == 2 else np.cross(n, forces)
    torque = np.zeros((net.n_grains,) + cross.shape[1:])
    shape = (-1,) + (1,) * (cross.ndim - 1)
    np.add.at(torque, net.i, -net.arm_i.reshape(shape) * cross)
    np.add.at(torque, net.j, -net.arm_j.reshape(shape) * cross)
    mag = np.abs(torque[free]) if torque.ndim == 1 else np.linalg.norm(torque[free], axis=1)
    mag = mag / (net.radius[free] * scale)
    out["torque_balance"] = float(np.max(mag, initial=0.0))
    out["torque_balance_rms"] = float(np.sqrt(np.mean(mag ** 2))) if mag.size else 0.0
    fn = np.einsum("md,md->m", forces, n)
    ft = np.linalg.norm(forces - fn[:, None] * n, axis=1)
    out["negative_fn"] = int(np.sum(fn < -ZERO_RTOL * scale))
    out["min_fn"] = float(np.min(fn, initial=0.0)) / scale
    excess = ft - mu * fn
    out["coulomb_violations"] = int(np.sum(excess > LIMIT_RTOL * scale))
    out["coulomb"] = max(0.0, float(np.max(excess, initial=0.0))) / scale
    out["stress"] = 0.0
    if stress_target is not None:
        sigma = (np.einsum("ma,mb->ab", forces, net.branch) / net.volume if net.periodic
                 else love_weber_stress(net, forces))
        sigma = 0.5 * (sigma + sigma.T)
        out["stress"] = float(np.max(np.abs(sigma - stress_target))) / max(float(np.max(np.abs(stress_target))), 1e-300)
    return out


def _constraint_rank(model, x: np.ndarray, fn_k: np.ndarray, ft_k: np.ndarray, S: sp.spmatrix) -> int:
    """The number of independent constraints that hold at the fit: the rank of the balance (and stress)
    rows with the active ones (normal forces at zero, Coulomb rows at their limit) stacked below.

    Counting the rows instead would count a contact at fn = 0 in 2D three times (fn = 0 and both
    Coulomb rows, which then only say ft = 0): the chi2 of a fit has one degree of freedom per
    independent constraint."""
    from fneopt.polytope import RowSpace

    m, n = model.n_contacts, model.n_vars
    zero = np.flatnonzero(fn_k <= ZERO_RTOL * model.force_scale)
    parts = [model.A_eq, S, sp.csr_matrix((np.ones(zero.size), (np.arange(zero.size), zero)), shape=(zero.size, n))]
    if model.G.shape[0]:
        parts.append(model.G[np.flatnonzero(model.G @ x - model.h >= -ZERO_RTOL)])
    elif model.frictional:
        # the exact cone at its limit: its tangent plane, mu fn - u . ft = 0 with u = ft / |ft|
        norm = np.linalg.norm(ft_k, axis=1)
        lim = np.flatnonzero((norm >= (1 - LIMIT_RTOL) * model.mu * fn_k) & (fn_k > ZERO_RTOL * model.force_scale))
        u = ft_k[lim] / norm[lim, None]
        nt = model.n_tangential
        rows = np.repeat(np.arange(lim.size), 1 + nt)
        cols = np.column_stack([lim] + [lim + (k + 1) * m for k in range(nt)]).ravel()
        vals = np.column_stack([np.full(lim.size, model.mu)] + [-u[:, k] for k in range(nt)]).ravel()
        parts.append(sp.csr_matrix((vals, (rows, cols)), shape=(lim.size, n)))
    stacked = sp.vstack(parts, format="csr")
    space = RowSpace(stacked, np.zeros(stacked.shape[0]))
    return int(space.m - space.n_dependent)


def _result(network, model, x, S, s, fn_all, ft_all, kept, counts, sn, st, mean_fn, fit, polished, stress):
    m_in = network.n_contacts
    nt = model.n_tangential
    fn_inf = np.zeros(m_in)
    ft_inf = np.zeros((m_in, ft_all.shape[1]))
    fn_k, ft_k = model.split(x)
    fn_inf[kept] = fn_k
    if nt:
        ft_inf[kept] = ft_k
    forces = fn_inf[:, None] * network.normal + np.einsum("mk,mkd->md", ft_inf, network.tangent_basis())
    # chi2 over every measured component: pruned contacts and frictionless tangential parts count against 0
    chi2 = float(np.sum(counts * ((fn_inf - fn_all) / sn) ** 2 + counts * np.sum(((ft_inf - ft_all) / st[:, None]) ** 2,
                                                                                  axis=1)))
    target = None
    if stress == "measured":
        target = model.stress if network.periodic else love_weber_stress(network, network.recorded_force)
    dof = _constraint_rank(model, x, fn_k, ft_k, S)
    scatter = network.metadata.get("photoelastic", {}).get("pair_scatter") if isinstance(network.metadata, dict) else None
    pair_chi2, pair_dof = 0.0, 0
    if scatter is not None and len(scatter) == m_in:
        sig2 = 0.5 * (sn ** 2 + st ** 2)
        pair_chi2 = float(np.sum(np.asarray(scatter) / sig2))
        pair_dof = int(np.sum(np.maximum(counts - 1, 0)) * network.dim)
    change = np.linalg.norm(forces - network.recorded_force, axis=1) / mean_fn
    rattler = ~np.isin(network.contact_id, model.network.contact_id)
    at_zero = np.zeros(m_in, dtype=bool)
    at_zero[kept] = fn_k <= ZERO_RTOL * mean_fn
    at_lim = np.zeros(m_in, dtype=bool)
    if model.frictional:
        at_lim[kept] = (fn_k > ZERO_RTOL * mean_fn) & (np.linalg.norm(ft_k, axis=1) >= (1 - LIMIT_RTOL) * model.mu * fn_k)
    ft_col = ft_all[:, 0] if ft_all.shape[1] == 1 else np.linalg.norm(ft_all, axis=1)
    ft_inf_col = ft_inf[:, 0] if ft_inf.shape[1] == 1 else np.linalg.norm(ft_inf, axis=1)
    table = pd.DataFrame({
        "i": network.grain_id[network.i], "j": network.grain_id[network.j],
        "fn_measured": fn_all, "ft_measured": ft_col, "fn": fn_inf, "ft": ft_inf_col,
        "dfn": fn_inf - fn_all, "dft": ft_inf_col - ft_col, "change": change,
        "at_zero": at_zero, "at_coulomb": at_lim, "rattler": rattler, "measurements": counts.astype(int),
    }, index=pd.Index(network.contact_id, name="contact"))
    uniq_sn, uniq_st = float(np.median(sn)), float(np.median(st))
    return InferenceResult(
        table=table, forces=forces, chi2=chi2, dof=dof, chi2_per_dof=chi2 / dof if dof else float("nan"),
        pair_chi2=pair_chi2, pair_dof=pair_dof, mean_normal_force=mean_fn,
        residuals_before=_figures(network, network.recorded_force, model.mu, mean_fn, target),
        residuals_after=_figures(network, forces, model.mu, mean_fn, target),
        rms_change=float(np.sqrt(np.mean(change ** 2))), max_change=float(np.max(change, initial=0.0)),
        at_zero=int(at_zero[kept].sum()), at_coulomb=int(at_lim.sum()), backend=fit.backend,
        status=fit.status.value, raw_status=fit.raw, iterations=fit.iterations, seconds=fit.seconds,
        polished=polished, mu=model.mu, sigma_n=uniq_sn, sigma_t=uniq_st, stress=stress, x=x)


# ==================================================================================== per-grain imbalance
def grain_imbalance(net: Network, forces: np.ndarray | None = None) -> pd.DataFrame:
    """Net force and torque on every grain from the recorded (or given) contact forces.

    Parameters
    ----------
    net
        The network (2D or 3D).
    forces
        Force that i exerts on j per contact, shape (M, d); default ``net.recorded_force``.

    Returns
    -------
    pandas.DataFrame
        Indexed by ``grain`` id: ``x, y`` (centre), ``radius``, ``fixed``, ``contacts``,
        ``force_x, force_y[, force_z]`` (net force, force units), ``force`` (|F| / <fn>),
        ``torque`` (|T| / (radius <fn>)); NaN force and torque for fixed grains. ``<fn>`` is
        the mean normal force of the contacts (``DataFrame.attrs["mean_normal_force"]``).

    Raises
    ------
    ModelError
        No forces, or a mean normal force <= 0.
    """
    f = net.recorded_force if forces is None else np.asarray(forces, dtype=float)
    if f is None:
        raise ModelError(f"{net.source}: the network has no recorded contact forces (contacts.force)")
    if f.shape != (net.n_contacts, net.dim):
        raise ModelError(f"forces must have shape {(net.n_contacts, net.dim)}, got {f.shape}")
    fn = np.einsum("md,md->m", f, net.normal)
    mean_fn = float(np.mean(fn)) if fn.size else 0.0
    if not mean_fn > 0:
        raise ModelError(f"{net.source}: the mean normal force is {mean_fn:g}; nothing to compare with")
    total = net.load.astype(float).copy()
    np.add.at(total, net.j, f)
    np.add.at(total, net.i, -f)
    n = net.normal
    cross = n[:, 0] * f[:, 1] - n[:, 1] * f[:, 0] if net.dim == 2 else np.cross(n, f)
    torque = np.zeros((net.n_grains,) + cross.shape[1:])
    shape = (-1,) + (1,) * (cross.ndim - 1)
    np.add.at(torque, net.i, -net.arm_i.reshape(shape) * cross)
    np.add.at(torque, net.j, -net.arm_j.reshape(shape) * cross)
    t_mag = np.abs(torque) if torque.ndim == 1 else np.linalg.norm(torque, axis=1)
    axes = "xyzw"[:net.dim]
    data: dict[str, Any] = {a: net.position[:, k] for k, a in enumerate(axes[:2])}
    data.update(radius=net.radius, fixed=net.fixed, contacts=net.contacts_per_grain())
    for k, a in enumerate(axes):
        data[f"force_{a}"] = np.where(net.fixed, np.nan, total[:, k])
    data["force"] = np.where(net.fixed, np.nan, np.linalg.norm(total, axis=1) / mean_fn)
    data["torque"] = np.where(net.fixed, np.nan, t_mag / (net.radius * mean_fn))
    table = pd.DataFrame(data, index=pd.Index(net.grain_id, name="grain"))
    table.attrs["mean_normal_force"] = mean_fn
    return table


def plot_imbalance(net: Network, table: pd.DataFrame, path: str | os.PathLike[str] | None = None,
                   title: str | None = None) -> Any:
    """Map of the per-grain imbalance over a 2D packing: force (left) and torque (right) as disk colours.

    Returns the matplotlib Figure (drawn with the Agg canvas); writes it to ``path`` if given.
    """
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import PatchCollection
        from matplotlib.figure import Figure
        from matplotlib.patches import Circle
    except ImportError:
        raise ModelError("plots need matplotlib: pip install 'fneopt[plot]'") from None
    if net.dim != 2:
        raise ModelError("the imbalance map is drawn for 2D packings")
    fig = Figure(figsize=(11, 5))
    FigureCanvasAgg(fig)
    free = ~table["fixed"].to_numpy()
    for ax, column, label in zip(fig.subplots(1, 2), ("force", "torque"), ("|net force| / <fn>",
                                                                          "|net torque| / (R <fn>)")):
        circles = [Circle((x, y), r) for x, y, r in zip(table["x"][free], table["y"][free], table["radius"][free])]
        coll = PatchCollection(circles, cmap="viridis", edgecolor="none")
        coll.set_array(table[column].to_numpy()[free])
        ax.add_collection(coll)
        walls = [Circle((x, y), r) for x, y, r in zip(table["x"][~free], table["y"][~free], table["radius"][~free])]
        ax.add_collection(PatchCollection(walls, facecolor="lightgray", edgecolor="gray"))
        ax.set_xlim(float((table["x"] - table["radius"]).min()), float((table["x"] + table["radius"]).max()))
        ax.set_ylim(float((table["y"] - table["radius"]).min()), float((table["y"] + table["radius"]).max()))
        ax.set_aspect("equal")
        fig.colorbar(coll, ax=ax, shrink=0.8, label=label)
        ax.set_title(f"{column} imbalance: median {np.nanmedian(table[column]):.3g}, max {np.nanmax(table[column]):.3g}")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig


def imbalance_summary(net: Network, table: pd.DataFrame, mu: float | None = None) -> dict[str, Any]:
    """Median, 90th percentile and max of the per-grain figures, and the contacts outside the Coulomb cone.

    ``coulomb_violations`` counts contacts with ``|ft| > mu fn`` (``mu`` None or 0: not counted),
    ``negative_fn`` those with ``fn < 0``.
    """
    out: dict[str, Any] = {"mean_normal_force": table.attrs.get("mean_normal_force")}
    for column in ("force", "torque"):
        v = table[column].to_numpy()
        v = v[np.isfinite(v)]
        out[column] = {"median": float(np.median(v)) if v.size else 0.0,
                       "p90": float(np.quantile(v, 0.9)) if v.size else 0.0,
                       "max": float(np.max(v, initial=0.0))}
    f = net.recorded_force
    fn = np.einsum("md,md->m", f, net.normal)
    ft = np.linalg.norm(f - fn[:, None] * net.normal, axis=1)
    out["negative_fn"] = int(np.sum(fn < 0))
    out["coulomb_violations"] = int(np.sum(ft > mu * fn)) if mu else None
    return out
