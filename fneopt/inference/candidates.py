"""Candidate contacts: unlisted pairs of grains close enough to touch.

Photoelastic contact detection misses weak contacts (a faint fringe pattern), so a contact list
from an experiment can be missing exactly the contacts that would let it balance. A candidate is
a pair of grains, not listed, whose surfaces are closer than ``gap`` times their mean radius:
``|x_j - x_i| - r_i - r_j < gap (r_i + r_j) / 2``. It enters the fit as an unmeasured contact
(fn >= 0, Coulomb, no data term). Wall grains (the fixed grains of an imported photoelastic
box, each standing for one wall contact) and pairs of fixed grains are not candidates.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fneopt.errors import ModelError
from fneopt.network import Network


def candidate_pairs(net: Network, gap: float) -> np.ndarray:
    """Unlisted pairs (grain indices, shape (K, 2), i < j) whose surface gap is below ``gap`` mean radii."""
    from scipy.spatial import cKDTree

    if not (np.isfinite(gap) and gap >= 0):
        raise ModelError(f"candidates takes a gap >= 0 in radii, got {gap!r}")
    if net.periodic:
        raise ModelError("candidate contacts are for open networks (experiments); this network is periodic")
    meta = net.metadata.get("photoelastic", {}) if isinstance(net.metadata, dict) else {}
    n_disks = int(meta.get("disks", net.n_grains)) if isinstance(meta, dict) else net.n_grains
    pos, rad = net.position[:n_disks], net.radius[:n_disks]
    reach = float(2 * rad.max() * (1 + gap / 2)) if n_disks else 0.0
    pairs = np.array(sorted(cKDTree(pos).query_pairs(reach)), dtype=np.int64).reshape(-1, 2)
    if not pairs.size:
        return pairs
    i, j = pairs[:, 0], pairs[:, 1]
    mean_r = 0.5 * (rad[i] + rad[j])
    surface = np.linalg.norm(pos[j] - pos[i], axis=1) - rad[i] - rad[j]
    close = (surface < gap * mean_r) & ~(net.fixed[i] & net.fixed[j])
    listed = {(min(a, b), max(a, b)) for a, b in zip(net.i.tolist(), net.j.tolist())}
    new = [k for k in np.flatnonzero(close) if (int(i[k]), int(j[k])) not in listed]
    return pairs[new]


def with_candidates(net: Network, gap: float) -> tuple[Network, int]:
    """``net`` with its candidate contacts appended (zero recorded force) and their number.

    Candidates get normals along their branch vectors and lever arms splitting the centre distance
    in proportion to the radii; their contact ids follow the largest listed id.
    """
    pairs = candidate_pairs(net, gap)
    if not pairs.size:
        return net, 0
    i, j = pairs[:, 0], pairs[:, 1]
    branch = net.position[j] - net.position[i]
    dist = np.linalg.norm(branch, axis=1)
    share = net.radius[i] / (net.radius[i] + net.radius[j])
    recorded = net.recorded_force if net.recorded_force is not None else np.zeros((net.n_contacts, net.dim))
    out = Network.from_arrays(
        net.position, net.radius, np.concatenate([net.i, i]), np.concatenate([net.j, j]), load=net.load,
        fixed=net.fixed, branch=np.vstack([net.branch, branch]), normal=np.vstack([net.normal, branch / dist[:, None]]),
        arm_i=np.concatenate([net.arm_i, share * dist]), arm_j=np.concatenate([net.arm_j, (1 - share) * dist]),
        recorded_force=np.vstack([recorded, np.zeros((pairs.shape[0], net.dim))]), source=net.source,
        metadata=net.metadata)
    start = int(net.contact_id.max(initial=-1)) + 1
    ids = np.concatenate([net.contact_id, start + np.arange(pairs.shape[0])])
    ids.setflags(write=False)
    return dataclasses.replace(out, grain_id=net.grain_id, contact_id=ids), int(pairs.shape[0])
