"""Imposed wall loads: the total normal force that walls (fixed grains) receive in a box packing.

An open packing in a box has no stress to impose and, without grain loads, nothing that sets the
size of its forces: the force polytope is a cone through zero. Photoelastic experiments measure
the normal force on each wall; imposing it makes the polytope bounded where the normals are
parallel to the branch vectors (the virial of the free grains equals that of the wall forces).

A wall load (:class:`WallLoad`) names fixed grains (by grain id), optionally the contacts among
theirs that it covers, and the total normal force those contacts carry. :func:`fneopt.model.build_model`
turns each into one equality row ``sum_c fn_c = total`` (``wall_loads=``), labelled
``wall load NAME``. :func:`measured_wall_loads` reads them off a network's recorded forces.

Walls are found as follows (``per="side"``):

- a photoelastic import (``metadata["photoelastic"]["wall_side"]``: the side of every wall grain,
  in wall-grain order, the wall grains following the ``disks`` disks) groups its wall grains by
  side: ``left``, ``right``, ``bottom``, ``top``;
- any other fixed grain belongs to a **body**: a set of fixed grains joined by contacts among
  them (a single fixed grain is a body of its own). Bodies are named ``body 0``, ``body 1``, ...
  in the order of their smallest grain id.

Only contacts between a fixed and a free grain count: contacts between two fixed grains enter no
balance (they are pruned). The normal force of contact c is ``fn_c = f_c . n_c`` (compression
positive) whichever of its grains is the fixed one.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from fneopt.errors import ModelError
from fneopt.network import Network

#: ``per`` values of :func:`measured_wall_loads`
PER = ("side", "contact")


@dataclass(frozen=True)
class WallLoad:
    """The total normal force imposed on a wall: a set of fixed grains.

    Attributes
    ----------
    grains
        Grain ids (rows of the input network) of the fixed grains that make up the wall.
    total
        Total normal force the wall receives over its contacts, force units, >= 0.
    contacts
        Contact ids the total covers; ``None``: every contact between these grains and a free grain.
        Each must join one of ``grains`` to a free grain.
    """

    grains: tuple[int, ...]
    total: float
    contacts: tuple[int, ...] | None = None


def _ids(value: Any, what: str, name: str) -> tuple[int, ...]:
    arr = np.atleast_1d(np.asarray(value))
    if arr.ndim != 1 or arr.size == 0:
        raise ModelError(f"wall load {name!r}: {what} must be a non-empty list of ids, got {value!r}")
    if arr.dtype == bool or arr.dtype.kind not in "iuf" or np.any(~np.isfinite(arr.astype(float))) or np.any(
            arr.astype(float) != np.round(arr.astype(float))):
        raise ModelError(f"wall load {name!r}: {what} must be integer ids, got {value!r}")
    return tuple(int(v) for v in arr.astype(np.int64))


def _entry(name: str, value: Any) -> WallLoad:
    if isinstance(value, WallLoad):
        grains, total, contacts = value.grains, value.total, value.contacts
    elif isinstance(value, (tuple, list)) and len(value) in (2, 3):
        grains, total = value[0], value[1]
        contacts = value[2] if len(value) == 3 else None
    else:
        raise ModelError(f"wall load {name!r}: expected a WallLoad or (grain ids, total normal force), got {value!r}")
    try:
        total_val = float(total)
    except (TypeError, ValueError):
        raise ModelError(f"wall load {name!r}: the total normal force must be a number, got {total!r}") from None
    if not (np.isfinite(total_val) and total_val >= 0):
        raise ModelError(f"wall load {name!r}: the total normal force must be finite and >= 0 (compression, force "
                         f"units), got {total!r}")
    return WallLoad(_ids(grains, "grains", name), total_val, None if contacts is None else _ids(contacts, "contacts", name))


def check_wall_loads(network: Network, wall_loads: Mapping[str, Any]) -> dict[str, WallLoad]:
    """Validate wall loads against ``network`` and resolve the contacts each covers.

    Parameters
    ----------
    network
        The network the loads refer to (before rattler pruning).
    wall_loads
        Wall name -> :class:`WallLoad` or ``(grain ids, total normal force)`` (force units).

    Returns
    -------
    dict
        Name -> WallLoad with ``contacts`` listing every contact id it covers.

    Raises
    ------
    ModelError
        Naming the wall and the grain or contact at fault: a grain that is not in the network or not
        fixed, a wall without contacts to free grains, a contact that does not touch the wall or is
        in two walls, a total that is not finite or < 0.
    """
    if not isinstance(wall_loads, Mapping):
        raise ModelError(f"wall_loads must map wall names to (grain ids, total normal force), got "
                         f"{type(wall_loads).__name__}")
    if not wall_loads:
        raise ModelError("wall_loads is empty: give at least one wall, or None")
    index_of = {int(g): k for k, g in enumerate(network.grain_id)}
    contact_index = {int(c): k for k, c in enumerate(network.contact_id)}
    fixed = network.fixed
    owner: dict[int, str] = {}
    out: dict[str, WallLoad] = {}
    for name, value in wall_loads.items():
        if not isinstance(name, str) or not name.strip():
            raise ModelError(f"wall names must be non-empty strings, got {name!r}")
        entry = _entry(name, value)
        rows = []
        for g in entry.grains:
            if g not in index_of:
                raise ModelError(f"wall load {name!r}: grain {g} is not in the network")
            if not fixed[index_of[g]]:
                raise ModelError(f"wall load {name!r}: grain {g} is not fixed (a wall is made of fixed grains)")
            rows.append(index_of[g])
        mine = np.zeros(network.n_grains, dtype=bool)
        mine[rows] = True
        touching = (mine[network.i] & ~fixed[network.j]) | (mine[network.j] & ~fixed[network.i])
        if entry.contacts is None:
            chosen = tuple(int(c) for c in network.contact_id[touching])
            if not chosen:
                raise ModelError(f"wall load {name!r}: grains {list(entry.grains)} have no contacts with free grains")
        else:
            for c in entry.contacts:
                if c not in contact_index:
                    raise ModelError(f"wall load {name!r}: contact {c} is not in the network")
                if not touching[contact_index[c]]:
                    raise ModelError(f"wall load {name!r}: contact {c} does not join grains {list(entry.grains)} to a "
                                     "free grain")
            chosen = tuple(sorted(set(entry.contacts)))
        for c in chosen:
            if c in owner:
                raise ModelError(f"wall load {name!r}: contact {c} is already in wall {owner[c]!r}")
            owner[c] = name
        out[name] = WallLoad(entry.grains, entry.total, chosen)
    return out


def wall_groups(network: Network) -> dict[str, tuple[int, ...]]:
    """The walls of ``network``: name -> grain ids of the fixed grains touching free grains.

    Photoelastic wall grains are grouped by the side recorded in their metadata; other fixed
    grains by body (module documentation). Walls whose grains touch no free grain are left out.
    """
    fixed = network.fixed
    in_contact = np.zeros(network.n_grains, dtype=bool)
    for a, b in ((network.i, network.j), (network.j, network.i)):
        in_contact[a[fixed[a] & ~fixed[b]]] = True
    groups: dict[str, list[int]] = {}
    meta = network.metadata.get("photoelastic") if isinstance(network.metadata, Mapping) else None
    sides = list(meta.get("wall_side") or []) if isinstance(meta, Mapping) else []
    disks = int(meta.get("disks", 0)) if isinstance(meta, Mapping) else 0
    rest = fixed.copy()
    for k in np.flatnonzero(fixed):
        g = int(network.grain_id[k])
        if sides and 0 <= g - disks < len(sides):
            rest[k] = False
            if in_contact[k]:
                groups.setdefault(str(sides[g - disks]), []).append(g)
    both = rest[network.i] & rest[network.j]
    n = network.n_grains
    adj = sp.coo_matrix((np.ones(int(both.sum())), (network.i[both], network.j[both])), shape=(n, n))
    _, comp = connected_components(adj, directed=False)
    bodies: dict[int, list[int]] = {}
    for k in np.flatnonzero(rest):
        bodies.setdefault(int(comp[k]), []).append(k)
    order = sorted(bodies.values(), key=lambda ks: int(np.min(network.grain_id[ks])))
    for b, members in enumerate(order):
        touching = [int(network.grain_id[k]) for k in members if in_contact[k]]
        if touching:
            groups[f"body {b}"] = touching
    return {name: tuple(sorted(gs)) for name, gs in groups.items()}


def measured_wall_loads(network: Network, per: str = "side") -> dict[str, WallLoad]:
    """Wall loads from the network's recorded forces.

    Parameters
    ----------
    network
        A network with recorded forces (``recorded_force``: the force i exerts on j, force units)
        and fixed grains in contact with free ones.
    per
        ``side``: one load per wall (:func:`wall_groups`), the sum of the recorded normal forces
        of its contacts with free grains; ``contact``: one load per such contact, named
        ``WALL contact ID``.

    Returns
    -------
    dict
        Name -> :class:`WallLoad` (totals in force units), ready for ``build_model(wall_loads=...)``.
        A total may be negative where a recorded normal force is tensile: ``build_model`` refuses it.

    Raises
    ------
    ModelError
        An unknown ``per``, no recorded forces, or no fixed grain touching a free grain.
    """
    if per not in PER:
        raise ModelError(f"per must be one of {', '.join(PER)}, got {per!r}")
    if network.recorded_force is None:
        raise ModelError(f"{network.source}: measured wall loads need recorded contact forces (contacts.force)")
    groups = wall_groups(network)
    if not groups:
        raise ModelError(f"{network.source}: no fixed grain (wall) touches a free grain: there is no wall load to measure")
    fn = np.einsum("md,md->m", network.recorded_force, network.normal)
    index_of = {int(g): k for k, g in enumerate(network.grain_id)}
    fixed = network.fixed
    out: dict[str, WallLoad] = {}
    for name, grains in groups.items():
        mine = np.zeros(network.n_grains, dtype=bool)
        mine[[index_of[g] for g in grains]] = True
        touching = np.flatnonzero((mine[network.i] & ~fixed[network.j]) | (mine[network.j] & ~fixed[network.i]))
        if per == "side":
            out[name] = WallLoad(grains, float(np.sum(fn[touching])),
                                 tuple(int(c) for c in network.contact_id[touching]))
            continue
        for c in touching:
            wall_grain = int(network.grain_id[network.i[c] if mine[network.i[c]] else network.j[c]])
            out[f"{name} contact {int(network.contact_id[c])}"] = WallLoad((wall_grain,), float(fn[c]),
                                                                            (int(network.contact_id[c]),))
    return out


def virial_weights(model: Any, walls: list[int], outer_radius: float) -> np.ndarray:
    """Weights of a force model's equality rows whose combination is the virial of its box.

    The equality part of :func:`virial_rows` (all of it for a model with exact balance).
    """
    return virial_rows(model, walls, outer_radius)[0]


def virial_rows(model: Any, walls: list[int], outer_radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Weights of a force model's rows whose combination bounds the virial of its box.

    Weighting the force balance row of free grain g along axis a by ``v = (x_g - x_0)_a`` (``x_0`` the
    centroid of the free grains, lengths in the model's ``length_scale``) gives ``f_c . r_c`` for a
    contact between free grains (``n . r > 0``) and ``-f_c . (x_i - x_0)`` for a contact of free grain
    i with a wall, which can be negative. Adding ``v_w`` times the load row of wall w (rows
    ``walls``: ``sum fn = W_w`` over its contacts) with ``v_w = 1 + max over its contacts of
    -(a_n - outer_radius |a_t|)`` makes every wall contact's weight at least 1 for any tangential
    force in the Coulomb section (``outer_radius``: its largest ``|ft| / fn``). Whether every
    contact's weight is then positive (a variable box, :func:`fneopt.solve.duality.variable_box`)
    the caller checks on the combined row itself.

    A soft ensemble (``model.max_imbalance``) has its balance rows as pairs ``row x <= b + s`` (label
    ``... upper``) and ``-row x <= -b + s`` (``... lower``): weight ``v`` goes on the upper row when
    ``v > 0`` and ``-v`` on the lower one otherwise, both >= 0, so the combination is the inequality
    ``virial <= W + sum |v| s``: still a bound on every contact, larger by the grains' allowance.

    Returns
    -------
    eq_weights, ineq_weights
        One weight per row of ``A_eq`` and one (>= 0) per row of ``G``.
    """
    net = model.network
    m = model.n_contacts
    weights = np.zeros(model.A_eq.shape[0])
    ineq = np.zeros(model.G.shape[0])
    index = {int(g): k for k, g in enumerate(net.grain_id)}
    free = ~net.fixed
    origin = net.position[free].mean(axis=0) if free.any() else np.zeros(net.dim)

    def lever(parts: list[str]) -> float:
        axis = "xyz".index(parts[4])
        return (net.position[index[int(parts[3])], axis] - origin[axis]) / model.length_scale

    for k, label in enumerate(model.eq_labels):
        parts = label.split()
        if label.startswith("force balance grain ") and len(parts) == 5 and parts[4] in "xyz":
            weights[k] = lever(parts)
    for k, label in enumerate(getattr(model, "ineq_labels", ())):
        parts = label.split()
        if label.startswith("force balance grain ") and len(parts) == 6 and parts[4] in "xyz":
            v = lever(parts)
            ineq[k] = max(v, 0.0) if parts[5] == "upper" else max(-v, 0.0)
    row = np.asarray(model.A_eq.T @ weights).ravel() + np.asarray(model.G.T @ ineq).ravel()
    tangential = row[m:].reshape(-1, m)
    weight = row[:m] - outer_radius * np.sqrt(np.sum(tangential ** 2, axis=0))
    for k in walls:
        contacts = model.A_eq[k].indices[model.A_eq[k].indices < m]
        if contacts.size:
            weights[k] = 1.0 + max(0.0, float(np.max(-weight[contacts])))
    return weights, ineq
