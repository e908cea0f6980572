"""The force-polytope model: matrices, index maps and the verification of force networks.

A :class:`ForceModel` holds only what a scene needs:

- frictionless (``mu`` None or 0): one variable ``fn >= 0`` per contact, force-balance rows,
  stress rows in a periodic cell; no tangential variables, no torque rows (for spheres the
  torques of normal forces vanish identically);
- frictional 2D: ``fn``, one ``ft`` per contact, torque rows, and ``|ft| <= mu fn`` as two linear
  rows (the model stays an LP);
- frictional 3D: ``fn``, ``ft1``, ``ft2`` per contact, torque rows, and a second-order cone
  ``||ft|| <= mu fn`` per contact, or optionally a k-facet pyramid (LP) inscribed in or
  circumscribed about the cone.

Variables are scaled: ``x = f / force_scale``, so that solver tolerances are relative to the
typical force. All user-facing numbers are unscaled. The variable layout is ``[fn (M), ft (M)]``
in 2D and ``[fn (M), ft1 (M), ft2 (M)]`` in 3D, where M counts the contacts that survive rattler
pruning; ``contact_id`` maps model contacts to input rows.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from fneopt.errors import InfeasibleError, ModelError
from fneopt.network import Network, PruneReport
from fneopt.walls import WallLoad, check_wall_loads

COMPONENTS_2D = ("xx", "yy", "xy")
COMPONENTS_3D = ("xx", "yy", "zz", "xy", "xz", "yz")
AXES = "xyzw"


def stress_pairs(dim: int) -> list[tuple[int, int]]:
    """Index pairs (a, b), a <= b, of the independent stress components: diagonal first."""
    return [(a, a) for a in range(dim)] + [(a, b) for a in range(dim) for b in range(a + 1, dim)]


def stress_from_components(values: Any, dim: int) -> np.ndarray:
    """A symmetric d x d tensor from its independent components (xx, yy, xy / xx, yy, zz, xy, xz, yz)."""
    vals = np.asarray(values, dtype=float).ravel()
    pairs = stress_pairs(dim)
    if vals.shape[0] != len(pairs):
        names = ",".join(AXES[a] + AXES[b] for a, b in pairs)
        raise ModelError(f"stress needs {len(pairs)} components ({names}) in {dim}D, got {vals.shape[0]}")
    if not np.all(np.isfinite(vals)):
        raise ModelError(f"stress components must be finite, got {vals.tolist()}")
    s = np.zeros((dim, dim))
    for (a, b), v in zip(pairs, vals):
        s[a, b] = s[b, a] = v
    return s


@dataclass(frozen=True)
class ConeApproximation:
    """How the 3D Coulomb cone enters the model: ``exact`` (SOC) or a k-facet pyramid (LP).

    ``inscribed`` pyramids are conservative (every force they allow obeys Coulomb);
    ``circumscribed`` ones relax the cone. Either differs from the cone by a relative
    ``1 - cos(pi/k)`` in the tangential reach, reported as :attr:`relative_error`.
    """

    kind: str = "exact"
    facets: int = 0

    def __post_init__(self) -> None:
        if self.kind not in ("exact", "inscribed", "circumscribed"):
            raise ModelError(f"cone approximation must be exact, inscribed or circumscribed, got {self.kind!r}")
        if self.kind != "exact" and self.facets < 3:
            raise ModelError(f"a pyramid needs at least 3 facets, got {self.facets}")

    @property
    def relative_error(self) -> float:
        return 0.0 if self.kind == "exact" else float(1.0 - np.cos(np.pi / self.facets))


@dataclass(frozen=True)
class Residuals:
    """How well a force network satisfies the model, each figure relative (dimensionless).

    Attributes
    ----------
    force_balance
        max over free grains of |sum of forces + load|, and over imposed wall loads of |sum of the
        wall's normal forces - its load| (the balance of the wall), divided by the force scale.
    torque_balance
        max over free grains of |sum of torques| / (force scale x the grain's radius): the
        tangential-force imbalance the torque amounts to (0 when frictionless: no torque rows).
        Per-grain radii keep a torque error on a grain much smaller than the mean branch visible
        (with the mean length, OSQP bounds 0.75 <f> off verified on radii 5e-4 among 500).
    stress
        max over components of |sigma(f) - sigma_imposed|, divided by the largest imposed
        component (0 for open boundaries).
    nonnegativity
        max(0, -min fn) / force scale.
    coulomb
        max(0, max(|ft| - mu fn)) / (mu x force scale), against the constraint the model imposes
        (the pyramid where one is used): relative to the width of the Coulomb slab, ~mu fn, for any
        mu and in any units. A bare force-scale denominator passed a network at mu = 1e-8 whose
        tangential forces broke the bound by 100 times its width; ``max(1, mu)`` alone kept mu >> 1
        honest (a rounding error in fn, multiplied by mu: mu = 1e6 gave 0.02 on a vertex exact to
        1e-14), and mu does both.
    cone
        The same against the exact Coulomb cone (differs from ``coulomb`` with pyramids).
    """

    force_balance: float
    torque_balance: float
    stress: float
    nonnegativity: float
    coulomb: float
    cone: float

    @property
    def max(self) -> float:
        return max(self.force_balance, self.torque_balance, self.stress, self.nonnegativity, self.coulomb)

    def as_dict(self) -> dict[str, float]:
        return {
            "force_balance": self.force_balance,
            "torque_balance": self.torque_balance,
            "stress": self.stress,
            "nonnegativity": self.nonnegativity,
            "coulomb": self.coulomb,
            "cone": self.cone,
        }


@dataclass(frozen=True, eq=False)
class ForceModel:
    """The force polytope of one network under one load, in scaled variables ``x = f / force_scale``.

    Feasible set: ``A_eq x = b_eq``, ``G x <= h``, ``lb <= x <= ub`` and, for 3D friction with
    the exact cone, ``||x[soc_tangent[k]]|| <= mu x[soc_normal[k]]`` for every k. ``wall_loads``
    holds the imposed wall loads (name -> :class:`~fneopt.walls.WallLoad`, contacts resolved).
    ``max_imbalance`` (soft ensemble, force units, one per grain of ``network``): each free grain's
    balance rows are then rows of ``G x <= h``, ``|net force component| <= S_g`` and ``|torque| /
    radius <= S_g`` (labels ``force balance grain ID x upper`` / ``lower``); ``None``: exact balance.
    """

    network: Network
    prune_report: PruneReport
    input_contacts: int
    input_grains: int
    mu: float
    cone: ConeApproximation
    A_eq: sp.csr_matrix
    b_eq: np.ndarray
    eq_labels: tuple[str, ...]
    G: sp.csr_matrix
    h: np.ndarray
    ineq_labels: tuple[str, ...]
    lb: np.ndarray
    ub: np.ndarray
    soc_normal: np.ndarray
    soc_tangent: np.ndarray
    force_scale: float
    length_scale: float
    stress: np.ndarray | None
    dropped_rows: tuple[str, ...]
    imposed: dict[str, Any] = field(default_factory=dict)
    wall_loads: dict[str, WallLoad] = field(default_factory=dict)
    max_imbalance: np.ndarray | None = None

    # ---------------------------------------------------------------- layout
    @property
    def dim(self) -> int:
        return self.network.dim

    @property
    def frictional(self) -> bool:
        return self.mu > 0

    @property
    def n_contacts(self) -> int:
        return self.network.n_contacts

    @property
    def n_tangential(self) -> int:
        return (self.dim - 1) if self.frictional else 0

    @property
    def n_vars(self) -> int:
        return self.n_contacts * (1 + self.n_tangential)

    @property
    def has_cones(self) -> bool:
        return len(self.soc_normal) > 0

    @property
    def component_names(self) -> tuple[str, ...]:
        """Names of the per-contact components, in variable-block order."""
        return ("n",) + {0: (), 1: ("t",), 2: ("t1", "t2")}[self.n_tangential]

    def columns(self, component: str) -> np.ndarray:
        """Variable indices of one component (``n``, ``t``, ``t1``, ``t2``) for every model contact."""
        k = self.component_names.index(component)
        return np.arange(self.n_contacts) + k * self.n_contacts

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Physical forces from scaled variables: fn (M,) and ft (M, d-1) (ft has 0 columns if frictionless)."""
        f = np.asarray(x, dtype=float) * self.force_scale
        m = self.n_contacts
        fn = f[:m]
        ft = f[m:].reshape(self.n_tangential, m).T if self.n_tangential else np.zeros((m, 0))
        return fn, ft

    def force_vectors(self, x: np.ndarray) -> np.ndarray:
        """Force that i exerts on j for every model contact, shape (M, d), force units."""
        fn, ft = self.split(x)
        f = fn[:, None] * self.network.normal
        if ft.shape[1]:
            f = f + np.einsum("mk,mkd->md", ft, self.network.tangent_basis())
        return f

    def scaled(self, fn: np.ndarray, ft: np.ndarray | None = None) -> np.ndarray:
        """Scaled variable vector from physical components (the inverse of :meth:`split`)."""
        parts = [np.asarray(fn, dtype=float)]
        if self.n_tangential:
            if ft is None:
                raise ValueError("a frictional model needs tangential forces")
            parts.extend(np.asarray(ft, dtype=float).reshape(self.n_contacts, self.n_tangential).T)
        return np.concatenate(parts) / self.force_scale

    # ---------------------------------------------------------------- verification
    def verify(self, x: np.ndarray) -> Residuals:
        """Residuals of a scaled solution, recomputed from the network (not from the matrices)."""
        net = self.network
        fn, ft = self.split(x)
        f = self.force_vectors(x)
        d = net.dim
        free = ~net.fixed
        total = net.load.copy()
        np.add.at(total, net.j, f)
        np.add.at(total, net.i, -f)
        allowance = np.zeros(net.n_grains) if self.max_imbalance is None else self.max_imbalance
        force_res = float(np.max(np.maximum(np.abs(total[free]) - allowance[free, None], 0.0),
                                 initial=0.0)) / self.force_scale
        if self.wall_loads:
            wall, col = _wall_columns(net, self.wall_loads)
            on_wall = np.bincount(wall, weights=fn[col], minlength=len(self.wall_loads))
            totals = np.array([w.total for w in self.wall_loads.values()])
            force_res = max(force_res, float(np.max(np.abs(on_wall - totals))) / self.force_scale)

        torque_res = 0.0
        if self.frictional:
            torque = self.grain_torques(f)
            per_grain = np.abs(torque[free]) / net.radius[free].reshape(-1, *([1] * (torque.ndim - 1)))
            per_grain = np.maximum(per_grain - allowance[free].reshape(-1, *([1] * (torque.ndim - 1))), 0.0)
            torque_res = float(np.max(per_grain, initial=0.0)) / self.force_scale

        stress_res = 0.0
        if self.stress is not None:
            sigma = stress_tensor(f, net.branch, net.volume)
            sym = 0.5 * (sigma + sigma.T)
            ref = max(float(np.max(np.abs(self.stress))), 1e-300)
            stress_res = float(np.max(np.abs(sym - self.stress))) / ref

        nonneg = max(0.0, -float(np.min(fn, initial=0.0))) / self.force_scale
        coulomb = cone = 0.0
        if self.frictional:
            tnorm = np.linalg.norm(ft, axis=1)
            # relative to mu <f>, the Coulomb slab's own scale (not to <f>: at mu = 1e-8 that is no check at all)
            cone = max(0.0, float(np.max(tnorm - self.mu * fn, initial=0.0))) / (self.force_scale * self.mu)
            if self.cone.kind == "exact" or d == 2:
                coulomb = cone
            else:
                # pyramid rows (a . ft - mu fn) / max(1, mu) <= 0 in scaled units: their slab is min(mu, 1) wide;
                # the first facets x contacts rows of G (a soft ensemble's balance rows follow them)
                k = self.cone.facets * self.n_contacts
                viol = self.G[:k] @ np.asarray(x) - self.h[:k]
                coulomb = max(0.0, float(np.max(viol, initial=0.0))) / min(self.mu, 1.0)
        return Residuals(force_res, torque_res, stress_res, nonneg, coulomb, cone)

    def grain_torques(self, f: np.ndarray) -> np.ndarray:
        """Torque on every grain from contact forces ``f`` (M, d) about its centre: (N,) in 2D, (N, 3) in 3D."""
        net = self.network
        n = net.normal
        # contact point: +arm_i n from i (which receives -f), -arm_j n from j (which receives +f)
        if net.dim == 2:
            cross = n[:, 0] * f[:, 1] - n[:, 1] * f[:, 0]
            torque = np.zeros(net.n_grains)
        else:
            cross = np.cross(n, f)
            torque = np.zeros((net.n_grains, 3))
        np.add.at(torque, net.i, -net.arm_i.reshape(-1, *([1] * (cross.ndim - 1))) * cross)
        np.add.at(torque, net.j, -net.arm_j.reshape(-1, *([1] * (cross.ndim - 1))) * cross)
        return torque

    def summary(self) -> dict[str, Any]:
        return {
            "contacts": self.n_contacts,
            "variables": self.n_vars,
            "equality_rows": int(self.A_eq.shape[0]),
            "inequality_rows": int(self.G.shape[0]),
            "cones": int(len(self.soc_normal)),
            "mu": self.mu,
            "force_scale": self.force_scale,
            **self.imposed,
        }


def stress_tensor(f: np.ndarray, branch: np.ndarray, volume: float) -> np.ndarray:
    """sigma_ab = (1/V) sum_c f_c,a r_c,b (compressive positive)."""
    return np.einsum("ma,mb->ab", f, branch) / volume


# ====================================================================== building


def build_model(
    network: Network,
    *,
    mu: float | None = None,
    pressure: float | None = None,
    stress: Any = None,
    cone: ConeApproximation | None = None,
    prune: bool = True,
    force_scale: float | None = None,
    wall_loads: Mapping[str, Any] | None = None,
    max_imbalance: Any = None,
) -> ForceModel:
    """Build the force polytope of ``network``.

    Parameters
    ----------
    network
        The contact network (not modified).
    mu
        Coulomb friction coefficient; ``None`` or 0 is frictionless. Must be finite and >= 0.
    pressure
        Periodic cells: impose sigma = pressure * identity (every component), force/length^(d-1).
    stress
        Periodic cells: impose this symmetric tensor (d x d array, or its independent components
        xx, yy, xy / xx, yy, zz, xy, xz, yz). Exclusive with ``pressure``. With neither, a periodic
        cell gets the pressure at which the length-weighted mean normal force is 1,
        ``p = sum_c |r_c| / (d V)`` (so lattices have <f> = 1). Open networks are loaded through
        the grains' ``load`` with ``fixed`` grains as supports.
    cone
        3D friction only: the exact cone (default) or a pyramid.
    prune
        Remove rattlers first (reported in ``prune_report``).
    force_scale
        Force unit of the scaled variables (``x = f / force_scale``); default: from the imposed
        stress, loads or wall loads. Needed by an open network with none of them (measured forces
        against fixed walls: the polytope is then a cone through zero), e.g. the mean measured
        normal force.
    wall_loads
        Walls of fixed grains with an imposed total normal force: name -> :class:`~fneopt.walls.WallLoad`
        or ``(grain ids, total)`` (total in force units; :func:`fneopt.walls.measured_wall_loads`
        reads them off recorded forces). Each adds the row ``sum_c fn_c = total`` over the wall's
        contacts with free grains, labelled ``wall load NAME`` (contacts pruned as rattlers drop
        out of it). Without stress, grain loads or ``force_scale`` the force scale is the mean
        wall load per wall contact.
    max_imbalance
        Soft ensemble: the largest net force (each component) and torque / radius every free grain
        may carry, force units: a number, or one per grain (input order), each finite and >= 0.
        Base friction of disks lying on a table (``mu_base m g``) is such an allowance. The force
        and torque balance rows become pairs of inequality rows (the model stays an LP, or an SOCP
        with 3D cones); rattlers are kept (a grain with one contact can carry up to its allowance);
        rows of grains with a zero allowance stay equalities, so ``0`` gives the exact ensemble (without
        rattler pruning: a rattler's contacts then carry zero). ``None``: exact balance.

    Raises
    ------
    ModelError
        Bad options (mu < 0, a stress on an open network, friction in d > 3, nothing imposed, a wall
        load on a grain that is not fixed, on a wall without contacts, or not finite and >= 0).
    InfeasibleError
        A load no force network can balance, found while building (a loaded grain without
        contacts, a cluster whose loads do not sum to zero, a stress component no contact carries,
        a non-zero wall load whose contacts were all pruned as rattlers).
    """
    mu_val = _check_mu(mu, network.dim)
    cone = cone or ConeApproximation()
    frictional = mu_val > 0
    allowance = _check_allowance(max_imbalance, network)
    prune = prune and allowance is None
    net, report = network.prune_rattlers(frictional=frictional) if prune else (network, PruneReport((), (), 0))
    target = _target_stress(net, pressure, stress)
    walls = check_wall_loads(network, wall_loads) if wall_loads is not None else {}
    if target is None and not np.any(net.load != 0) and force_scale is None:
        if not walls:
            raise ModelError("nothing is imposed: give a pressure or stress (periodic cell), grain loads or wall loads")
        total = sum(w.total for w in walls.values())
        if not total > 0:
            raise ModelError(f"the wall loads ({', '.join(walls)}) are all zero and nothing else is imposed: the only "
                             "force network is zero (give force_scale to build it anyway)")
        force_scale = total / sum(len(w.contacts or ()) for w in walls.values())
    if force_scale is not None and not (np.isfinite(force_scale) and force_scale > 0):
        raise ModelError(f"force_scale must be finite and > 0, got {force_scale!r}")

    length_scale = float(np.mean(net.branch_length)) if net.n_contacts else 1.0
    force_scale = float(force_scale) if force_scale is not None else _force_scale(net, target, length_scale)
    m = net.n_contacts
    n_t = (net.dim - 1) if frictional else 0
    tangents = net.tangent_basis() if frictional else None

    rows: list[sp.csr_matrix] = []
    rhs: list[np.ndarray] = []
    labels: list[str] = []

    A_f, b_f, lab_f, dropped = _force_rows(net, tangents, n_t, force_scale, soft=allowance is not None)
    rows.append(A_f)
    rhs.append(b_f)
    labels += lab_f
    if frictional:
        A_t, lab_t = _torque_rows(net, tangents, length_scale)
        rows.append(A_t)
        rhs.append(np.zeros(A_t.shape[0]))
        labels += lab_t
    if target is not None:
        A_s, b_s, lab_s = _stress_rows(net, tangents, n_t, target, force_scale, length_scale)
        rows.append(A_s)
        rhs.append(b_s)
        labels += lab_s
    if walls:
        A_w, b_w, lab_w = _wall_rows(net, walls, n_t, force_scale)
        rows.append(A_w)
        rhs.append(b_w)
        labels += lab_w
    A_eq = sp.vstack(rows, format="csr") if rows else sp.csr_matrix((0, m * (1 + n_t)))
    b_eq = np.concatenate(rhs) if rhs else np.zeros(0)
    A_eq, b_eq, labels, zero_dropped, unreachable = _drop_zero_rows(A_eq, b_eq, labels, net, force_scale, length_scale)
    dropped += zero_dropped

    n_vars = m * (1 + n_t)
    lb = np.full(n_vars, -np.inf)
    lb[:m] = 0.0
    ub = np.full(n_vars, np.inf)
    G, h, ineq_labels, soc_n, soc_t = _friction_rows(net, mu_val, n_t, cone)
    if allowance is not None:
        A_eq, b_eq, labels, G, h, ineq_labels = _soften(net, A_eq, b_eq, labels, G, h, ineq_labels, allowance,
                                                        force_scale)

    imposed: dict[str, Any] = {"mu": mu_val}
    if target is not None:
        imposed["stress"] = target.tolist()
    if np.any(net.load != 0):
        imposed["total_load"] = net.load[~net.fixed].sum(axis=0).tolist()
    if walls:
        imposed["wall_loads"] = {name: w.total for name, w in walls.items()}
    if allowance is not None:
        imposed["max_imbalance"] = float(np.max(allowance, initial=0.0))
    if frictional and net.dim == 3:
        imposed["cone"] = cone.kind if cone.kind == "exact" else f"{cone.kind}-{cone.facets}"
    if unreachable:  # the one message of an empty set (fneopt.solve.verified), the rows' loads in the input's units
        raise InfeasibleError(imposed_description(imposed, mu_val), tuple(unreachable))

    return ForceModel(
        network=net,
        prune_report=report,
        input_contacts=network.n_contacts,
        input_grains=network.n_grains,
        mu=mu_val,
        cone=cone,
        A_eq=A_eq,
        b_eq=b_eq,
        eq_labels=tuple(labels),
        G=G,
        h=h,
        ineq_labels=tuple(ineq_labels),
        lb=lb,
        ub=ub,
        soc_normal=soc_n,
        soc_tangent=soc_t,
        force_scale=force_scale,
        length_scale=length_scale,
        stress=target,
        dropped_rows=tuple(dropped),
        imposed=imposed,
        wall_loads=walls,
        max_imbalance=allowance,
    )


def _check_allowance(value: Any, net: Network) -> np.ndarray | None:
    """``max_imbalance`` as one allowance per grain (force units), or None."""
    if value is None:
        return None
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (net.n_grains,)).copy()
    except (TypeError, ValueError):
        raise ModelError(f"max_imbalance must be a number or one number per grain ({net.n_grains}), got "
                         f"{np.shape(value)}") from None
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ModelError("max_imbalance must be finite and >= 0 (force units)")
    return arr


def _soften(net: Network, A_eq, b_eq, labels, G, h, ineq_labels, allowance: np.ndarray, force_scale: float):
    """Move the force and torque balance rows into ``G x <= h`` as ``|row x - b| <= S_g / force_scale``.

    Rows of grains with ``S_g = 0`` stay equalities (the same set, without a pair of rows of zero width).
    """
    index = {int(g): k for k, g in enumerate(net.grain_id)}
    balance = [lab.startswith(("force balance grain ", "torque balance grain ")) for lab in labels]
    width = np.array([allowance[index[int(lab.split()[3])]] if b else 0.0 for lab, b in zip(labels, balance)])
    soft = np.array(balance, dtype=bool) & (width > 0)
    s = width[soft] / force_scale
    A_s, b_s = A_eq[soft], b_eq[soft]
    soft_labels = [lab for lab, k in zip(labels, soft) if k]
    G = sp.vstack([G, A_s, -A_s], format="csr")
    h = np.concatenate([h, b_s + s, -b_s + s])
    ineq_labels = list(ineq_labels) + [f"{lab} upper" for lab in soft_labels] + [f"{lab} lower" for lab in soft_labels]
    keep = ~soft
    return (A_eq[keep], b_eq[keep], [lab for lab, k in zip(labels, keep) if k], G, h, ineq_labels)


def _check_mu(mu: float | None, dim: int) -> float:
    if mu is None:
        return 0.0
    try:
        value = float(mu)
    except (TypeError, ValueError):
        raise ModelError(f"mu must be a number, got {mu!r}") from None
    if not np.isfinite(value) or value < 0:
        raise ModelError(f"mu must be finite and >= 0, got {mu!r}")
    if value > 0 and dim not in (2, 3):
        raise ModelError(f"friction is modelled in 2D and 3D only; this network has d = {dim}")
    return value


def _target_stress(net: Network, pressure: float | None, stress: Any) -> np.ndarray | None:
    if pressure is not None and stress is not None:
        raise ModelError("give either pressure or stress, not both")
    if not net.periodic:
        if pressure is not None or stress is not None:
            raise ModelError("a pressure or stress needs a periodic box; this network has open boundaries "
                             "(load it through grain loads and fixed supports)")
        return None
    if stress is not None:
        arr = np.asarray(stress, dtype=float)
        if arr.shape == (net.dim, net.dim):
            if not np.all(np.isfinite(arr)) or not np.allclose(arr, arr.T, rtol=0, atol=1e-12 * np.max(np.abs(arr))):
                raise ModelError("the stress tensor must be finite and symmetric")
            return 0.5 * (arr + arr.T)
        return stress_from_components(arr, net.dim)
    if pressure is not None:
        p = float(pressure)
        if not np.isfinite(p) or p <= 0:
            raise ModelError(f"pressure must be finite and > 0, got {pressure!r}")
        return p * np.eye(net.dim)
    if net.n_contacts == 0:
        raise ModelError("the network has no load-bearing contacts")
    return float(np.sum(net.branch_length)) / (net.dim * net.volume) * np.eye(net.dim)


def _force_scale(net: Network, target: np.ndarray | None, length_scale: float) -> float:
    if target is not None and net.n_contacts:
        # the mean normal force for which sum_c fn_c |r_c| matches the trace of the stress
        scale = abs(np.trace(target)) * net.volume / (net.n_contacts * length_scale)
        if scale <= 0:
            scale = float(np.max(np.abs(target))) * net.volume / (net.n_contacts * length_scale)
        return float(scale)
    loads = np.linalg.norm(net.load, axis=1)
    return float(np.mean(loads[loads > 0]))


def _force_rows(net: Network, tangents: np.ndarray | None, n_t: int, force_scale: float, soft: bool = False):
    """d rows per free grain: sum of received forces + load = 0; one grain per floating cluster dropped
    (``soft``: kept, each grain's own allowance bounds its row)."""
    d, m, n = net.dim, net.n_contacts, net.n_grains
    free = ~net.fixed
    grain_row = np.full(n, -1)
    grain_row[free] = np.arange(int(free.sum()))
    keep_grain = free.copy()
    dropped: list[str] = []

    # A cluster with no support is balanced as a whole by construction: its d total-force rows are
    # redundant (the global translations of a periodic cell). Drop one grain's rows per cluster,
    # after checking that the cluster's loads sum to zero (otherwise nothing can balance them).
    both_free = free[net.i] & free[net.j]
    adj = sp.coo_matrix((np.ones(int(both_free.sum())), (net.i[both_free], net.j[both_free])), shape=(n, n))
    n_comp, comp = connected_components(adj, directed=False)
    anchored = np.zeros(n_comp, dtype=bool)
    # a cluster touching a fixed grain is supported: its total force is not balanced by itself
    for support, member in ((net.i, net.j), (net.j, net.i)):
        anchored[comp[member[net.fixed[support] & free[member]]]] = True
    counts = net.contacts_per_grain()
    for c in range(n_comp):
        members = np.flatnonzero((comp == c) & free)
        if members.size == 0 or anchored[c] or (soft and members.size > 1):
            continue
        total = net.load[members].sum(axis=0)
        if members.size == 1 and counts[members[0]] == 0:
            if np.any(net.load[members[0]] != 0):
                raise InfeasibleError(
                    f"grain {net.grain_id[members[0]]} carries load {net.load[members[0]].tolist()} but has no contacts")
            keep_grain[members[0]] = False
            continue
        if np.max(np.abs(total)) > 1e-9 * force_scale * max(1, members.size):
            raise InfeasibleError(
                f"the cluster of grain {net.grain_id[members[0]]} ({members.size} grains, no support) has net "
                f"external load {total.tolist()}: contact forces cannot balance it")
        last = members[-1]
        keep_grain[last] = False
        dropped += [f"force balance grain {net.grain_id[last]} {AXES[a]} (redundant: cluster translation)"
                    for a in range(d)]

    kept = np.flatnonzero(keep_grain)
    row_of = np.full(n, -1)
    row_of[kept] = np.arange(kept.size)
    n_rows = kept.size * d
    blocks = [net.normal] + ([tangents[:, k, :] for k in range(n_t)] if n_t else [])
    data, ri, ci = [], [], []
    for k, vec in enumerate(blocks):
        col = np.arange(m) + k * m
        for sign, g in ((1.0, net.j), (-1.0, net.i)):
            ok = row_of[g] >= 0
            for a in range(d):
                data.append(sign * vec[ok, a])
                ri.append(row_of[g[ok]] * d + a)
                ci.append(col[ok])
    A = sp.csr_matrix((np.concatenate(data), (np.concatenate(ri), np.concatenate(ci))),
                      shape=(n_rows, m * (1 + n_t)))
    b = -(net.load[kept] / force_scale).ravel()
    labels = [f"force balance grain {net.grain_id[g]} {AXES[a]}" for g in kept for a in range(d)]
    return A, b, labels, dropped


def _torque_rows(net: Network, tangents: np.ndarray, length_scale: float):
    """Torque balance of free grains; only tangential forces have a torque about the centre.

    The row of grain g is divided by its radius (coefficients arm / R_g ~ 1), so that a torque
    row of a grain 1e6 times smaller than the mean branch is not ~1e-6 (below solver tolerances).
    """
    d, m = net.dim, net.n_contacts
    free = np.flatnonzero(~net.fixed)
    row_of = np.full(net.n_grains, -1)
    row_of[free] = np.arange(free.size)
    n_axes = 1 if d == 2 else 3
    data, ri, ci = [], [], []
    n = net.normal
    for k in range(d - 1):
        col = np.arange(m) + (k + 1) * m
        # torque of ft_k t_k at the contact point: -arm (n x t_k) ft_k on both grains
        n_cross_t = (n[:, 0] * tangents[:, k, 1] - n[:, 1] * tangents[:, k, 0])[:, None] if d == 2 \
            else np.cross(n, tangents[:, k, :])
        for g, arm in ((net.i, net.arm_i), (net.j, net.arm_j)):
            ok = row_of[g] >= 0
            for a in range(n_axes):
                data.append(-(arm[ok] / net.radius[g[ok]]) * n_cross_t[ok, a])
                ri.append(row_of[g[ok]] * n_axes + a)
                ci.append(col[ok])
    A = sp.csr_matrix((np.concatenate(data), (np.concatenate(ri), np.concatenate(ci))),
                      shape=(free.size * n_axes, m * d))
    axis_names = [""] if d == 2 else [" x", " y", " z"]
    labels = [f"torque balance grain {net.grain_id[g]}{ax}" for g in free for ax in axis_names]
    return A, labels


def _stress_rows(net, tangents, n_t, target, force_scale, length_scale):
    """sum_c (f_a r_b + f_b r_a) / 2 = V sigma_ab, for a <= b, scaled by force and length scales."""
    m = net.n_contacts
    r = net.branch / length_scale
    blocks = [net.normal] + ([tangents[:, k, :] for k in range(n_t)] if n_t else [])
    rows, rhs, labels = [], [], []
    for a, b in stress_pairs(net.dim):
        coeffs = [0.5 * (vec[:, a] * r[:, b] + vec[:, b] * r[:, a]) for vec in blocks]
        rows.append(np.concatenate(coeffs))
        rhs.append(net.volume * target[a, b] / (force_scale * length_scale))
        labels.append(f"stress {AXES[a]}{AXES[b]}")
    A = sp.csr_matrix(np.array(rows).reshape(len(rows), m * (1 + n_t)))
    return A, np.array(rhs), labels


def _wall_columns(net: Network, walls: dict[str, WallLoad]) -> tuple[np.ndarray, np.ndarray]:
    """(wall index, model contact) of every contact of every wall that survived pruning."""
    ids = np.concatenate([np.asarray(w.contacts or (), dtype=np.int64) for w in walls.values()])
    wall = np.repeat(np.arange(len(walls)), [len(w.contacts or ()) for w in walls.values()])
    order = np.argsort(net.contact_id, kind="stable")
    sorted_ids = net.contact_id[order]
    at = np.minimum(np.searchsorted(sorted_ids, ids), max(len(order) - 1, 0))
    kept = (sorted_ids[at] == ids) if len(order) else np.zeros(ids.size, dtype=bool)
    return wall[kept], order[at[kept]]


def _wall_rows(net: Network, walls: dict[str, WallLoad], n_t: int, force_scale: float):
    """One row per wall: the sum of the scaled normal forces of its (unpruned) contacts = total / force_scale."""
    wall, col = _wall_columns(net, walls)
    A = sp.csr_matrix((np.ones(wall.size), (wall, col)), shape=(len(walls), net.n_contacts * (1 + n_t)))
    b = np.array([w.total for w in walls.values()]) / force_scale
    return A, b, [f"wall load {name}" for name in walls]


def _drop_zero_rows(A, b, labels, net, force_scale: float, length_scale: float):
    """Rows without any contact: dropped where their right-hand side is 0, else named as unreachable.

    Returns the kept rows, the dropped labels and, per unreachable row, its label with the load it asks
    for in the input's units (a wall load whose contacts were all pruned as rattlers: ``wall load left
    (21.8 in the input's force units, but no load-bearing contact reaches it)``).
    """
    norms = np.sqrt(np.asarray(A.multiply(A).sum(axis=1)).ravel())
    zero = norms == 0
    dropped, unreachable = [], []
    for r in np.flatnonzero(zero):
        if abs(b[r]) > 1e-12 * max(1.0, float(np.max(np.abs(b), initial=0.0))):
            if labels[r].startswith("stress"):
                value, units = b[r] * force_scale * length_scale / net.volume, "stress"
            elif labels[r].startswith("torque"):
                value, units = b[r] * force_scale * length_scale, "torque"
            else:
                value, units = abs(b[r]) * force_scale, "force"
            unreachable.append(f"{labels[r]} ({value:.6g} in the input's {units} units, but no load-bearing contact "
                               "reaches it)")
            continue
        dropped.append(f"{labels[r]} (no contact contributes)")
    keep = ~zero
    return A[keep], b[keep], [lab for lab, k in zip(labels, keep) if k], dropped, unreachable


def imposed_description(imposed: dict[str, Any], mu: float | None) -> str:
    """What a model imposes, in the input's units: ``no force network balances wall loads {...}, mu = 0.4``.

    The message of every empty set (:func:`fneopt.solve.verified.describe_imposed`); ``mu`` None for a
    plain problem (no friction named).
    """
    parts = []
    if "stress" in imposed:
        parts.append(f"stress {np.round(np.asarray(imposed['stress']), 12).tolist()}")
    if "total_load" in imposed:
        parts.append(f"grain loads (net {np.round(np.asarray(imposed['total_load']), 12).tolist()})")
    if "wall_loads" in imposed:
        parts.append(f"wall loads {imposed['wall_loads']}")
    if mu is not None:
        parts.append(f"mu = {mu:g}" if mu > 0 else "frictionless")
    return "no force network balances " + ", ".join(parts) if parts else "the constraints have no common point"


def coulomb_row_scale(mu: float) -> float:
    """Coulomb rows and residuals are divided by ``max(1, mu)``: coefficients stay <= 1 for any mu."""
    return max(1.0, float(mu))


def _friction_rows(net: Network, mu: float, n_t: int, cone: ConeApproximation):
    """Coulomb: 2D two linear rows; 3D a second-order cone or pyramid rows. G x <= h with h = 0.

    Linear rows are divided by :func:`coulomb_row_scale` (mu = 1e6 made HiGHS return vertices
    violating the unscaled rows by 0.02 and Clarabel fail with NumericalError).
    """
    m = net.n_contacts
    row_scale = coulomb_row_scale(mu)
    n_vars = m * (1 + n_t)
    empty = (sp.csr_matrix((0, n_vars)), np.zeros(0), [], np.zeros(0, dtype=np.int64), np.zeros((0, 2), dtype=np.int64))
    if n_t == 0:
        return empty
    c = np.arange(m)
    ids = net.contact_id
    if n_t == 1:
        # ft - mu fn <= 0 and -ft - mu fn <= 0
        rows = np.concatenate([2 * c, 2 * c, 2 * c + 1, 2 * c + 1])
        cols = np.concatenate([m + c, c, m + c, c])
        vals = np.concatenate([np.ones(m), -mu * np.ones(m), -np.ones(m), -mu * np.ones(m)]) / row_scale
        G = sp.csr_matrix((vals, (rows, cols)), shape=(2 * m, n_vars))
        labels = [f"coulomb contact {cid} {side}" for cid in ids for side in ("+", "-")]
        return G, np.zeros(2 * m), labels, empty[3], empty[4]
    if cone.kind == "exact":
        return (sp.csr_matrix((0, n_vars)), np.zeros(0), [], c.copy(), np.column_stack([m + c, 2 * m + c]))
    k = cone.facets
    angles = 2 * np.pi * np.arange(k) / k
    reach = mu * (np.cos(np.pi / k) if cone.kind == "inscribed" else 1.0)
    rows, cols, vals = [], [], []
    for q, th in enumerate(angles):
        r = c * k + q
        rows += [r, r, r]
        cols += [m + c, 2 * m + c, c]
        vals += [np.full(m, np.cos(th)), np.full(m, np.sin(th)), np.full(m, -reach)]
    G = sp.csr_matrix((np.concatenate(vals) / row_scale, (np.concatenate(rows), np.concatenate(cols))),
                      shape=(k * m, n_vars))
    labels = [f"coulomb contact {cid} facet {q}" for cid in ids for q in range(k)]
    return G, np.zeros(k * m), labels, empty[3], empty[4]
