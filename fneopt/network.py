"""The contact network: an immutable, validated description of grains and contacts.

Conventions (see docs/conventions.md):

- contact ``c`` joins grains ``i[c]`` and ``j[c]``; the branch vector ``r_c = x_j - x_i`` is taken
  as the minimum image in a periodic box;
- the unit normal ``n_c`` points from ``i`` to ``j`` (``n_c = r_c / |r_c|`` unless given);
- the force of contact ``c`` is the force that ``i`` exerts on ``j``; grain ``j`` receives ``+f_c``;
- the contact point lies at distance ``arm_i`` from centre ``i`` along ``+n_c`` and at ``arm_j``
  from centre ``j`` along ``-n_c`` (default: the radii).

Contact and grain ids are stable: they are the row indices of the input and survive pruning.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from fneopt.errors import NetworkError

#: Relative tolerance on given normals being unit vectors.
NORMAL_UNIT_TOL = 1e-6


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


def _as_float_array(value: Any, name: str, shape: tuple[int | None, ...], source: str | None) -> np.ndarray:
    try:
        raw = np.asarray(value)
        if raw.dtype == bool:
            raise NetworkError(name, "expected numbers, got true/false", source=source)
        arr = raw.astype(float)
    except (TypeError, ValueError, OverflowError) as exc:
        if isinstance(exc, NetworkError):
            raise
        raise NetworkError(name, f"expected numbers ({exc})", source=source) from None
    if arr.ndim != len(shape):
        raise NetworkError(name, f"expected a {len(shape)}-dimensional array, got shape {arr.shape}", source=source)
    for axis, (want, got) in enumerate(zip(shape, arr.shape)):
        if want is not None and want != got:
            what = "rows" if axis == 0 else "columns"
            raise NetworkError(name, f"expected {want} {what}, got {got}", source=source)
    bad = ~np.isfinite(arr)
    if bad.any():
        row = int(np.argwhere(bad)[0][0])
        raise NetworkError(name, f"not a finite number: {arr[row]!r}", row=row, source=source)
    return arr


def _as_index_array(value: Any, name: str, n: int | None, n_grains: int, source: str | None) -> np.ndarray:
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged input
        raise NetworkError(name, f"expected integers ({exc})", source=source) from None
    if raw.ndim != 1:
        raise NetworkError(name, f"expected a list of grain indices, got shape {raw.shape}", source=source)
    if n is not None and raw.shape[0] != n:
        raise NetworkError(name, f"expected {n} rows, got {raw.shape[0]}", source=source)
    if raw.size and (raw.dtype == bool or raw.dtype.kind not in "iuf"):
        raise NetworkError(name, f"expected integer grain indices, got {raw.dtype}", source=source)
    as_float = raw.astype(float) if raw.size else np.zeros(0)
    bad = np.flatnonzero(~np.isfinite(as_float) | (as_float != np.floor(as_float)))
    if bad.size:
        row = int(bad[0])
        raise NetworkError(name, f"not an integer grain index: {raw[row]!r}", row=row, source=source)
    out = np.flatnonzero((as_float < 0) | (as_float >= n_grains))
    if out.size:
        row = int(out[0])
        raise NetworkError(name, f"grain index {int(as_float[row])} out of range 0..{n_grains - 1}", row=row, source=source)
    return as_float.astype(np.int64)


def minimum_image(delta: np.ndarray, box: np.ndarray | None) -> np.ndarray:
    """Wrap separation vectors ``delta`` (rows) to their minimum image in a periodic cell.

    ``box`` is the cell matrix (rows are the cell vectors; diagonal for an orthorhombic box),
    or ``None`` for open boundaries. Wrapping is done in fractional coordinates, which is the
    exact minimum image for orthorhombic cells and for the moderately skewed cells used here
    (e.g. the 60-degree cell of the triangular lattice).
    """
    if box is None:
        return delta
    frac = np.linalg.solve(box.T, np.asarray(delta, dtype=float).T).T
    frac -= np.round(frac)
    return frac @ box


def cell_matrix(box: Any, dim: int, source: str | None = None) -> np.ndarray:
    """The d x d cell matrix from a list of d side lengths or a d x d list of cell vectors (rows)."""
    try:
        arr = np.asarray(box, dtype=float)
    except (TypeError, ValueError) as exc:
        raise NetworkError("box", f"expected {dim} side lengths or a {dim} x {dim} matrix ({exc})", source=source) from None
    if arr.shape == (dim,):
        cell = np.diag(arr)
    elif arr.shape == (dim, dim):
        cell = arr
    else:
        raise NetworkError("box", f"expected {dim} side lengths or a {dim} x {dim} matrix, got shape {arr.shape}",
                           source=source)
    if not np.all(np.isfinite(cell)):
        raise NetworkError("box", "box entries must be finite numbers", source=source)
    if arr.ndim == 1 and np.any(arr <= 0):
        raise NetworkError("box", f"box sides must be positive, got {arr.tolist()}", source=source)
    if arr.ndim == 2 and (np.any(np.diag(cell) <= 0) or (
            np.any(cell != np.diag(np.diag(cell))) and np.linalg.det(cell / np.max(np.abs(cell))) <= 0)):
        raise NetworkError("box", "cell vectors must be right-handed with positive diagonal "
                           "(rows are the cell vectors)", source=source)
    return cell


@dataclass(frozen=True)
class PruneReport:
    """What :meth:`Network.prune_rattlers` removed.

    Attributes
    ----------
    grains
        Ids of the removed grains (rattlers), in removal order.
    contacts
        Ids of the removed contacts: those of rattlers and those between two fixed grains.
    rounds
        Number of pruning passes (a removal can make a neighbour a rattler).
    contact_grains
        (i, j) grain ids of each removed contact, in the order of ``contacts``.
    """

    grains: tuple[int, ...]
    contacts: tuple[int, ...]
    rounds: int
    contact_grains: tuple[tuple[int, int], ...] = ()

    def __str__(self) -> str:
        return f"pruned {len(self.grains)} rattlers and {len(self.contacts)} contacts in {self.rounds} rounds"


#: attributes of a ForceModel that a Network lacks: asking a Network for one raises NotAModelError
_MODEL_ATTRIBUTES = frozenset({
    "A_eq", "b_eq", "G", "h", "lb", "ub", "n_vars", "force_scale", "length_scale", "eq_labels", "ineq_labels",
    "soc_normal", "soc_tangent", "n_tangential", "frictional", "has_cones", "prune_report", "input_contacts",
    "input_grains", "imposed", "mu", "cone", "verify", "force_vectors", "grain_torques", "dropped_rows",
    "component_names", "network", "scaled", "columns", "split",
})


@dataclass(frozen=True, eq=False)
class Network:
    """A frozen contact network. Build it with :meth:`from_arrays` (which validates).

    Attributes
    ----------
    dim
        Spatial dimension d >= 2.
    box
        The periodic cell as a d x d matrix whose rows are the cell vectors (diagonal for an
        orthorhombic box), or ``None`` for open boundaries.
    position
        Grain centres, shape (N, d), length units.
    radius
        Grain radii, shape (N,), length units.
    load
        External force on each grain, shape (N, d), force units. Gravity points along -y (2D).
    fixed
        Shape (N,), True for supports (walls) whose balance is not imposed.
    i, j
        Grain indices (positions in this network's arrays) of each contact, shape (M,).
    branch
        Branch vectors ``x_j - x_i`` (minimum image), shape (M, d).
    normal
        Unit normals from i to j, shape (M, d).
    arm_i, arm_j
        Lever arms: distances from centres i and j to the contact point, shape (M,).
    grain_id, contact_id
        Stable ids: the row of each grain and contact in the original input.
    recorded_force
        Optional force that i exerts on j as recorded by a simulation, shape (M, d).
    source
        Where the network came from (file name or scene), for messages.
    metadata
        Free-form scene parameters (kept in files under ``"metadata"``).
    """

    dim: int
    box: np.ndarray | None
    position: np.ndarray
    radius: np.ndarray
    load: np.ndarray
    fixed: np.ndarray
    i: np.ndarray
    j: np.ndarray
    branch: np.ndarray
    normal: np.ndarray
    arm_i: np.ndarray
    arm_j: np.ndarray
    grain_id: np.ndarray
    contact_id: np.ndarray
    recorded_force: np.ndarray | None = None
    source: str = "arrays"
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __getattr__(self, name: str) -> Any:
        # only reached for missing attributes: a Network passed where a ForceModel is expected
        if name in _MODEL_ATTRIBUTES:
            from fneopt.errors import NotAModelError

            raise NotAModelError(f"this is a Network, not a ForceModel (it has no {name!r}): build the model "
                                 "first, model = fneopt.build_model(network, mu=...)")
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arrays(
        cls,
        position: Any,
        radius: Any,
        i: Any,
        j: Any,
        *,
        box: Any = None,
        load: Any = None,
        fixed: Any = None,
        branch: Any = None,
        normal: Any = None,
        arm_i: Any = None,
        arm_j: Any = None,
        recorded_force: Any = None,
        source: str | None = None,
        metadata: Mapping[str, Any] | None = None,
    ) -> Network:
        """Validate input arrays and build a network.

        Raises
        ------
        NetworkError
            Naming the field and row of the first problem found: non-finite numbers, wrong
            shapes, non-positive radii or box sides, indices out of range, self contacts,
            duplicate contacts, zero branch vectors, normals that are not unit vectors or point
            away from j.
        """
        src = source
        if metadata is not None and not isinstance(metadata, Mapping):
            raise NetworkError("metadata", f"expected a mapping, got {type(metadata).__name__}", source=src)
        try:
            pos_shape = np.shape(np.asarray(position, dtype=object))
        except (TypeError, ValueError):
            pos_shape = ()
        if len(pos_shape) != 2:
            raise NetworkError("grains.position", "expected a list of coordinate rows of equal length", source=src)
        n_grains, dim = pos_shape
        if n_grains == 0:
            raise NetworkError("grains.position", "the network has no grains", source=src)
        if dim < 2:
            raise NetworkError("grains.position", f"dimension must be at least 2, got {dim}", source=src)
        pos = _as_float_array(position, "grains.position", (n_grains, dim), src)
        rad = _as_float_array(radius, "grains.radius", (n_grains,), src)
        nonpos = np.flatnonzero(rad <= 0)
        if nonpos.size:
            raise NetworkError("grains.radius", f"radius must be positive, got {rad[nonpos[0]]}", row=int(nonpos[0]), source=src)

        box_arr = None if box is None else cell_matrix(box, dim, src)

        ld = np.zeros((n_grains, dim)) if load is None else _as_float_array(load, "grains.load", (n_grains, dim), src)
        if fixed is None:
            fx = np.zeros(n_grains, dtype=bool)
        else:
            try:
                fx_raw = np.asarray(fixed)
            except (TypeError, ValueError):
                raise NetworkError("grains.fixed", "expected a list of true/false", source=src) from None
            if fx_raw.shape != (n_grains,):
                raise NetworkError("grains.fixed", f"expected {n_grains} rows, got shape {fx_raw.shape}", source=src)
            if fx_raw.dtype != bool:
                bad = [r for r, v in enumerate(fx_raw.tolist()) if v not in (0, 1, True, False)]
                if bad:
                    raise NetworkError("grains.fixed", f"expected true/false, got {fx_raw[bad[0]]!r}", row=bad[0], source=src)
            fx = fx_raw.astype(bool)

        ci = _as_index_array(i, "contacts.i", None, n_grains, src)
        m = ci.shape[0]
        cj = _as_index_array(j, "contacts.j", m, n_grains, src)
        selfc = np.flatnonzero(ci == cj)
        if selfc.size:
            raise NetworkError("contacts", f"self contact: grain {ci[selfc[0]]} touches itself", row=int(selfc[0]), source=src)

        if branch is None:
            br = minimum_image(pos[cj] - pos[ci], box_arr)
        else:
            br = _as_float_array(branch, "contacts.branch", (m, dim), src)
        length = np.linalg.norm(br, axis=1)
        scale = max(float(np.max(rad)), 1e-300)
        zero = np.flatnonzero(length <= 1e-12 * scale)
        if zero.size:
            raise NetworkError("contacts.branch", "zero branch vector (grains at the same place)", row=int(zero[0]), source=src)
        huge = np.flatnonzero(~np.isfinite(length))
        if huge.size:
            raise NetworkError("contacts.branch", "branch vector too long to represent", row=int(huge[0]), source=src)

        if normal is None:
            nrm = br / length[:, None]
        else:
            nrm = _as_float_array(normal, "contacts.normal", (m, dim), src)
            nlen = np.linalg.norm(nrm, axis=1)
            off = np.flatnonzero(np.abs(nlen - 1.0) > NORMAL_UNIT_TOL)
            if off.size:
                raise NetworkError("contacts.normal", f"not a unit vector (length {nlen[off[0]]:.6g})",
                                   row=int(off[0]), source=src)
            # rows already unit to rounding are kept bit for bit (exact file round trips)
            renorm = np.abs(nlen - 1.0) > 4 * np.finfo(float).eps
            nrm = np.where(renorm[:, None], nrm / nlen[:, None], nrm)
            away = np.flatnonzero(np.einsum("ij,ij->i", nrm, br) <= 0)
            if away.size:
                raise NetworkError("contacts.normal", "normal must point from grain i to grain j (n . branch > 0)",
                                   row=int(away[0]), source=src)

        _check_duplicates(ci, cj, br, src)

        a_i = rad[ci].copy() if arm_i is None else _as_float_array(arm_i, "contacts.arm_i", (m,), src)
        a_j = rad[cj].copy() if arm_j is None else _as_float_array(arm_j, "contacts.arm_j", (m,), src)
        for name, arm in (("contacts.arm_i", a_i), ("contacts.arm_j", a_j)):
            bad = np.flatnonzero(arm <= 0)
            if bad.size:
                raise NetworkError(name, f"lever arm must be positive, got {arm[bad[0]]}", row=int(bad[0]), source=src)

        rec = None
        if recorded_force is not None:
            rec = _as_float_array(recorded_force, "contacts.force", (m, dim), src)

        return cls(
            dim=dim,
            box=None if box_arr is None else _frozen(box_arr),
            position=_frozen(pos),
            radius=_frozen(rad),
            load=_frozen(ld),
            fixed=_frozen(fx),
            i=_frozen(ci),
            j=_frozen(cj),
            branch=_frozen(br),
            normal=_frozen(nrm),
            arm_i=_frozen(a_i),
            arm_j=_frozen(a_j),
            grain_id=_frozen(np.arange(n_grains)),
            contact_id=_frozen(np.arange(m)),
            recorded_force=None if rec is None else _frozen(rec),
            source=src or "arrays",
            metadata=dict(metadata or {}),
        )

    # ------------------------------------------------------------------ basic figures
    @property
    def n_grains(self) -> int:
        return int(self.position.shape[0])

    @property
    def n_contacts(self) -> int:
        return int(self.i.shape[0])

    @property
    def periodic(self) -> bool:
        return self.box is not None

    @property
    def volume(self) -> float:
        """Volume (area in 2D) of the periodic cell; raises for open boundaries."""
        if self.box is None:
            raise ValueError("an open network has no cell volume")
        return float(abs(np.linalg.det(self.box)))

    @property
    def orthorhombic(self) -> bool:
        """True for a periodic cell with axis-aligned sides."""
        return self.box is not None and bool(np.all(self.box == np.diag(np.diag(self.box))))

    @property
    def branch_length(self) -> np.ndarray:
        return np.linalg.norm(self.branch, axis=1)

    def contacts_per_grain(self) -> np.ndarray:
        """Number of contacts of each grain, shape (N,)."""
        return np.bincount(self.i, minlength=self.n_grains) + np.bincount(self.j, minlength=self.n_grains)

    def coordination(self) -> float:
        """Mean contact number z over free grains that have contacts (fixed grains excluded).

        A contact with a fixed grain counts once for the free grain; the usual z = 2M/N when no
        grain is fixed.
        """
        counts = self.contacts_per_grain()
        free = ~self.fixed
        members = free & (counts > 0)
        if not members.any():
            return 0.0
        return float(counts[members].sum() / members.sum())

    def z_iso(self, frictional: bool) -> float:
        """Isostatic contact number: 2d frictionless, d + 1 frictional."""
        return float(self.dim + 1 if frictional else 2 * self.dim)

    # ------------------------------------------------------------------ derived networks
    def subset(self, grain_mask: np.ndarray, contact_mask: np.ndarray) -> Network:
        """A new network with the selected grains and contacts; ids are kept, indices remapped."""
        grain_mask = np.asarray(grain_mask, dtype=bool)
        contact_mask = np.asarray(contact_mask, dtype=bool)
        if np.any(contact_mask & ~(grain_mask[self.i] & grain_mask[self.j])):
            raise ValueError("a kept contact refers to a removed grain")
        new_index = np.full(self.n_grains, -1, dtype=np.int64)
        new_index[grain_mask] = np.arange(int(grain_mask.sum()))
        take = lambda a: _frozen(a[contact_mask])  # noqa: E731
        return Network(
            dim=self.dim,
            box=self.box,
            position=_frozen(self.position[grain_mask]),
            radius=_frozen(self.radius[grain_mask]),
            load=_frozen(self.load[grain_mask]),
            fixed=_frozen(self.fixed[grain_mask]),
            i=_frozen(new_index[self.i[contact_mask]]),
            j=_frozen(new_index[self.j[contact_mask]]),
            branch=take(self.branch),
            normal=take(self.normal),
            arm_i=take(self.arm_i),
            arm_j=take(self.arm_j),
            grain_id=_frozen(self.grain_id[grain_mask]),
            contact_id=take(self.contact_id),
            recorded_force=None if self.recorded_force is None else take(self.recorded_force),
            source=self.source,
            metadata=self.metadata,
        )

    def prune_rattlers(self, frictional: bool = False) -> tuple[Network, PruneReport]:
        """Remove grains that provably carry no force, repeatedly, and contacts between supports.

        A free, unloaded grain is a rattler when force balance forces all its contacts to zero:
        frictionless, when it has at most d contacts with linearly independent normals (a grain
        held between two exactly opposite contacts is *not* a rattler: it can carry a chain
        force); frictional, when it has fewer than 2 contacts. Contacts between two fixed grains
        enter no balance and are removed too. Loaded grains are never removed (a loaded grain
        that cannot balance its load makes the model infeasible, which is reported there).

        Returns
        -------
        network, report
            The pruned network (the caller's is unchanged) and what was removed.
        """
        grains = np.ones(self.n_grains, dtype=bool)
        contacts = ~(self.fixed[self.i] & self.fixed[self.j])
        removed_grains: list[int] = []
        loaded = np.any(self.load != 0, axis=1)
        rounds = 0
        while True:
            rounds += 1
            counts = np.bincount(self.i[contacts], minlength=self.n_grains) + np.bincount(
                self.j[contacts], minlength=self.n_grains
            )
            limit = 1 if frictional else self.dim
            candidates = np.flatnonzero(grains & ~self.fixed & ~loaded & (counts <= limit))
            newly = []
            for g in candidates:
                if counts[g] == 0 or frictional:
                    newly.append(g)
                    continue
                mine = np.flatnonzero(contacts & ((self.i == g) | (self.j == g)))
                normals = self.normal[mine]
                if np.linalg.matrix_rank(normals, tol=1e-9) == len(mine):
                    newly.append(g)
            if not newly:
                break
            for g in newly:
                grains[g] = False
                removed_grains.append(int(self.grain_id[g]))
            contacts &= grains[self.i] & grains[self.j]
        # grains left without any contact (e.g. isolated fixed grains) are kept: they do no harm
        pruned = self.subset(grains, contacts)
        gone = ~contacts
        report = PruneReport(
            grains=tuple(removed_grains),
            contacts=tuple(int(c) for c in self.contact_id[gone]),
            rounds=rounds - 1,
            contact_grains=tuple(zip(self.grain_id[self.i[gone]].tolist(), self.grain_id[self.j[gone]].tolist())),
        )
        return pruned, report

    def with_load(self, load: np.ndarray) -> Network:
        """A copy with another external load (shape (N, d))."""
        ld = _as_float_array(load, "grains.load", (self.n_grains, self.dim), self.source)
        return replace(self, load=_frozen(ld))

    def tangent_basis(self) -> np.ndarray:
        """Tangent vectors of every contact, shape (M, d - 1, d).

        2D: ``t = (-n_y, n_x)``. 3D: ``t1 = normalise(e_k x n)`` with ``e_k`` the coordinate
        axis least aligned with ``n`` (lowest k on ties), ``t2 = n x t1``; so (n, t1, t2) is
        right-handed and the choice is reproducible. Tangential friction needs d in {2, 3}.
        """
        n = self.normal
        if self.dim == 2:
            return np.stack([-n[:, 1], n[:, 0]], axis=1)[:, None, :]
        if self.dim == 3:
            k = np.argmin(np.abs(n), axis=1)
            e = np.zeros_like(n)
            e[np.arange(len(n)), k] = 1.0
            t1 = np.cross(e, n)
            t1 /= np.linalg.norm(t1, axis=1)[:, None]
            t2 = np.cross(n, t1)
            return np.stack([t1, t2], axis=1)
        raise ValueError(f"tangential forces are defined for d = 2 or 3, not d = {self.dim}")

    def __repr__(self) -> str:
        kind = "periodic" if self.periodic else "open"
        return f"Network(dim={self.dim}, grains={self.n_grains}, contacts={self.n_contacts}, {kind}, source={self.source!r})"


def _check_duplicates(ci: np.ndarray, cj: np.ndarray, br: np.ndarray, source: str | None) -> None:
    """Two rows joining the same pair through the same image (branch equal to 1e-9 relative) are duplicates."""
    if len(ci) < 2:
        return
    lo = np.minimum(ci, cj)
    hi = np.maximum(ci, cj)
    order = np.lexsort((hi, lo))
    same = (lo[order][1:] == lo[order][:-1]) & (hi[order][1:] == hi[order][:-1])
    if not same.any():
        return
    oriented = br * np.where(ci <= cj, 1.0, -1.0)[:, None]
    length = np.linalg.norm(br, axis=1)
    groups: dict[tuple[int, int], list[int]] = {}
    for k in np.flatnonzero(same):
        for row in (int(order[k]), int(order[k + 1])):
            members = groups.setdefault((int(lo[row]), int(hi[row])), [])
            if row not in members:
                members.append(row)
    for members in groups.values():
        members.sort()
        for a_idx, a in enumerate(members):
            for b in members[a_idx + 1:]:
                if np.linalg.norm(oriented[a] - oriented[b]) <= 1e-9 * length[a]:
                    raise NetworkError(
                        "contacts",
                        f"duplicate contact: grains {ci[b]} and {cj[b]} already joined by row {a}",
                        row=b,
                        source=source,
                    )
