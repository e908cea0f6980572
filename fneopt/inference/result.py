"""The result of a force inference: the inferred network, its misfit and its residuals."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
import scipy.sparse as sp

from fneopt.inference.qp import Fit, FitProblem
from fneopt.model import ForceModel
from fneopt.network import Network

#: A contact counts as carrying zero force below this fraction of <fn>, and as at the Coulomb
#: limit when |ft| >= (1 - LIMIT_RTOL) mu fn.
ZERO_RTOL = 1e-7
LIMIT_RTOL = 1e-6


@dataclass(frozen=True)
class InferenceResult:
    """The inferred force network and how it differs from the measurement.

    Attributes
    ----------
    table
        One row per contact of the fit, indexed by ``contact`` id: ``i, j`` (grain ids),
        ``fn_measured, ft_measured, fn, ft`` (force units; 2D ``ft`` along ``t = (-n_y, n_x)``;
        3D the tangential magnitude; NaN measured forces for candidate contacts), ``dfn, dft``
        (inferred minus measured), ``change`` (|f - f_meas| / <fn>), ``at_zero``, ``at_coulomb``
        (bools), ``rattler`` (pruned: carries no force in any balanced network), ``measurements``,
        ``candidate`` (an unlisted pair added by ``candidates``: no data term).
    forces
        Inferred force that i exerts on j, shape (M, d), in the table's contact order.
    chi2, dof, chi2_per_dof
        Weighted misfit of the inferred network (the data term plus, with soft balance, the balance
        terms), the number of independent constraints it had to meet (equality rows after the
        structural redundancies are dropped, plus the active inequalities) and their ratio (about 1
        when the sigmas are right and the model is the physics).
    chi2_parts
        ``chi2`` by part: ``data`` (measured components), ``force_balance`` and ``torque_balance``
        (soft balance: sum of (residual / sigma_balance)^2; 0 when balance is exact).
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
    rms_change, max_change, relative_change
        Root mean square and largest |f - f_meas| per measured contact, relative to <fn>, and
        ``||F - F_meas|| / ||F_meas||`` over all measured contacts (F the stacked force vectors).
    at_zero, at_coulomb
        Contacts (load-bearing) inferred with zero force / at the Coulomb limit.
    backend, status, raw_status, iterations, seconds, polished
        Provenance: solver, its translated and own status, iterations, wall time of the solves
        (seconds), and which polish produced the answer (``"osqp"``, ``"active-set"`` or ``"none"``).
    mu, sigma_n, sigma_t, stress, sigma_balance, gravity
        The options of the fit (sigmas in force units; ``stress`` ``free`` or ``measured``;
        ``sigma_balance`` ``None`` for exact balance; ``gravity`` the acceleration or ``None``).
    candidates_tried, candidates_used
        Candidate contacts added to the fit, and those that carry force in the answer.
    """

    table: pd.DataFrame
    forces: np.ndarray
    chi2: float
    dof: int
    chi2_per_dof: float
    chi2_parts: dict[str, float]
    pair_chi2: float
    pair_dof: int
    mean_normal_force: float
    residuals_before: dict[str, float]
    residuals_after: dict[str, float]
    rms_change: float
    max_change: float
    relative_change: float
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
    sigma_balance: float | None = None
    gravity: float | None = None
    candidates_tried: int = 0
    candidates_used: int = 0
    x: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    fitted: Network | None = field(repr=False, default=None)

    def as_dict(self) -> dict[str, Any]:
        """The figures (no per-contact table) as plain Python values."""
        return {
            "chi2": self.chi2, "dof": self.dof, "chi2_per_dof": self.chi2_per_dof,
            "chi2_parts": dict(self.chi2_parts), "pair_chi2": self.pair_chi2, "pair_dof": self.pair_dof,
            "mean_normal_force": self.mean_normal_force,
            "residuals_before": dict(self.residuals_before), "residuals_after": dict(self.residuals_after),
            "rms_change": self.rms_change, "max_change": self.max_change, "relative_change": self.relative_change,
            "at_zero": self.at_zero, "at_coulomb": self.at_coulomb, "contacts": int(len(self.table)),
            "rattler_contacts": int(self.table["rattler"].sum()),
            "candidates_tried": self.candidates_tried, "candidates_used": self.candidates_used,
            "backend": self.backend, "status": self.status, "raw_status": self.raw_status,
            "iterations": self.iterations, "seconds": self.seconds, "polished": self.polished,
            "mu": self.mu, "sigma_n": self.sigma_n, "sigma_t": self.sigma_t, "stress": self.stress,
            "sigma_balance": self.sigma_balance, "gravity": self.gravity,
        }

    def network(self, measured: Network) -> Network:
        """The fitted network with the inferred forces as its recorded forces (and the fit in the metadata).

        That is ``measured`` with the loads of the fit (gravity) unless candidate contacts were
        added: then the candidates that carry force are kept as contacts (their ids follow the
        measured ones), the others dropped.
        """
        meta = {**dict(measured.metadata), "inferred": {k: v for k, v in self.as_dict().items()
                                                        if not isinstance(v, dict)}}
        base = self.fitted if self.fitted is not None else measured
        forces = np.array(self.forces)
        if self.candidates_tried:
            carries = self.table["fn"].to_numpy() > ZERO_RTOL * self.mean_normal_force
            keep = ~self.table["candidate"].to_numpy() | carries
            base = base.subset(np.ones(base.n_grains, dtype=bool), keep)
            forces = forces[keep]
        forces.setflags(write=False)
        return dataclasses.replace(base, recorded_force=forces, metadata=meta)


def figures(net: Network, forces: np.ndarray, mu: float, scale: float, stress_target: np.ndarray | None,
            love_weber: Any) -> dict[str, float]:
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
                 else love_weber(net, forces))
        sigma = 0.5 * (sigma + sigma.T)
        out["stress"] = float(np.max(np.abs(sigma - stress_target))) / max(float(np.max(np.abs(stress_target))), 1e-300)
    return out


def constraint_rank(model: ForceModel, x: np.ndarray, fn_k: np.ndarray, ft_k: np.ndarray, S: sp.spmatrix) -> int:
    """The number of independent constraints that hold at the fit: the rank of the balance (and stress)
    rows with the active ones (normal forces at zero, Coulomb rows at their limit) stacked below.

    Counting the rows instead would count a contact at fn = 0 in 2D three times (fn = 0 and both
    Coulomb rows, which then only say ft = 0): the chi2 of a fit has one degree of freedom per
    independent constraint. Soft balance rows count as constraints too: each is a pseudo-measurement
    of a zero residual."""
    from fneopt.polytope import RowSpace

    m, n = model.n_contacts, model.n_vars
    x = x[:n]
    zero = np.flatnonzero(fn_k <= ZERO_RTOL * model.force_scale)
    parts = [model.A_eq, S[:, :n], sp.csr_matrix((np.ones(zero.size), (np.arange(zero.size), zero)),
                                                 shape=(zero.size, n))]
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


def chi2_parts(problem: FitProblem, x: np.ndarray, data: float) -> dict[str, float]:
    """The misfit by part: the data term and, with soft balance, the force and torque balance terms."""
    parts = {"data": data, "force_balance": 0.0, "torque_balance": 0.0}
    if problem.soft_rows.size:
        residual = problem.residuals(x)
        terms = problem.weights[problem.model.n_vars:] * residual ** 2
        torque = np.array([problem.model.eq_labels[k].startswith("torque") for k in problem.soft_rows], dtype=bool)
        parts["force_balance"] = float(np.sum(terms[~torque]))
        parts["torque_balance"] = float(np.sum(terms[torque]))
    return parts


@dataclass(frozen=True)
class Measured:
    """The measured side of a fit: components, counts, sigmas (force units), <fn>, candidate flags."""

    fn: np.ndarray
    ft: np.ndarray
    counts: np.ndarray
    sigma_n: np.ndarray
    sigma_t: np.ndarray
    mean_fn: float
    candidate: np.ndarray


def build_result(network: Network, problem: FitProblem, S: sp.csr_matrix, x: np.ndarray, measured: Measured,
                 fit: Fit, polished: str, stress: str, stress_target: np.ndarray | None, love_weber: Any,
                 options: dict[str, Any]) -> InferenceResult:
    """Assemble the :class:`InferenceResult` of the fit ``x`` of ``problem`` on ``network``."""
    model = problem.model
    me = measured
    m_in = network.n_contacts
    kept = np.flatnonzero(np.isin(network.contact_id, model.network.contact_id))
    fn_inf = np.zeros(m_in)
    ft_inf = np.zeros((m_in, me.ft.shape[1]))
    fn_k, ft_k = model.split(x[:model.n_vars])
    fn_inf[kept] = fn_k
    if model.n_tangential:
        ft_inf[kept] = ft_k
    forces = fn_inf[:, None] * network.normal + np.einsum("mk,mkd->md", ft_inf, network.tangent_basis())
    # chi2 over every measured component: pruned contacts and frictionless tangential parts count against 0
    meas = ~me.candidate
    data = float(np.sum((me.counts * ((fn_inf - me.fn) / me.sigma_n) ** 2
                         + me.counts * np.sum(((ft_inf - me.ft) / me.sigma_t[:, None]) ** 2, axis=1))[meas]))
    parts = chi2_parts(problem, x, data)
    chi2 = float(sum(parts.values()))
    dof = constraint_rank(model, x, fn_k, ft_k, S)
    meta = network.metadata.get("photoelastic", {}) if isinstance(network.metadata, dict) else {}
    scatter = meta.get("pair_scatter") if isinstance(meta, dict) else None
    pair_chi2, pair_dof = 0.0, 0
    if scatter is not None and len(scatter) == int(meas.sum()):
        sig2 = 0.5 * (me.sigma_n[meas] ** 2 + me.sigma_t[meas] ** 2)
        pair_chi2 = float(np.sum(np.asarray(scatter) / sig2))
        pair_dof = int(np.sum(np.maximum(me.counts[meas] - 1, 0)) * network.dim)
    recorded = np.where(meas[:, None], network.recorded_force, 0.0)
    change = np.linalg.norm(forces - recorded, axis=1) / me.mean_fn
    change[~meas] = np.nan
    rattler = ~np.isin(network.contact_id, model.network.contact_id)
    at_zero = np.zeros(m_in, dtype=bool)
    at_zero[kept] = fn_k <= ZERO_RTOL * me.mean_fn
    at_lim = np.zeros(m_in, dtype=bool)
    if model.frictional:
        at_lim[kept] = (fn_k > ZERO_RTOL * me.mean_fn) & (np.linalg.norm(ft_k, axis=1) >= (1 - LIMIT_RTOL) * model.mu * fn_k)
    ft_col = me.ft[:, 0] if me.ft.shape[1] == 1 else np.linalg.norm(me.ft, axis=1)
    ft_inf_col = ft_inf[:, 0] if ft_inf.shape[1] == 1 else np.linalg.norm(ft_inf, axis=1)
    fn_meas = np.where(meas, me.fn, np.nan)
    ft_meas = np.where(meas, ft_col, np.nan)
    table = pd.DataFrame({
        "i": network.grain_id[network.i], "j": network.grain_id[network.j],
        "fn_measured": fn_meas, "ft_measured": ft_meas, "fn": fn_inf, "ft": ft_inf_col,
        "dfn": fn_inf - fn_meas, "dft": ft_inf_col - ft_meas, "change": change,
        "at_zero": at_zero, "at_coulomb": at_lim, "rattler": rattler, "measurements": me.counts.astype(int),
        "candidate": me.candidate,
    }, index=pd.Index(network.contact_id, name="contact"))
    measured_net = network.subset(np.ones(network.n_grains, dtype=bool), meas)
    target = stress_target
    norm_meas = float(np.linalg.norm(network.recorded_force[meas]))
    return InferenceResult(
        table=table, forces=forces, chi2=chi2, dof=dof, chi2_per_dof=chi2 / dof if dof else float("nan"),
        chi2_parts=parts, pair_chi2=pair_chi2, pair_dof=pair_dof, mean_normal_force=me.mean_fn,
        residuals_before=figures(measured_net, network.recorded_force[meas], model.mu, me.mean_fn, target, love_weber),
        residuals_after=figures(network, forces, model.mu, me.mean_fn, target, love_weber),
        rms_change=float(np.sqrt(np.mean(change[meas] ** 2))), max_change=float(np.max(change[meas], initial=0.0)),
        relative_change=float(np.linalg.norm(forces[meas] - network.recorded_force[meas]) / norm_meas)
        if norm_meas > 0 else float("nan"),
        at_zero=int(at_zero[kept].sum()), at_coulomb=int(at_lim.sum()), backend=fit.backend,
        status=fit.status.value, raw_status=fit.raw, iterations=fit.iterations, seconds=fit.seconds,
        polished=polished, mu=model.mu, sigma_n=float(np.median(me.sigma_n[meas])),
        sigma_t=float(np.median(me.sigma_t[meas])), stress=stress,
        candidates_used=int(np.sum(me.candidate & (fn_inf > ZERO_RTOL * me.mean_fn))), candidates_tried=int(me.candidate.sum()),
        x=x, fitted=network, **options)
