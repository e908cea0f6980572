"""The reciprocal (Maxwell-Cremona) force tiling of a 2D frictionless force network.

Rotate every contact force by 90 degrees (counter-clockwise, ``R (x, y) = (-y, x)``). The forces
on a balanced, unloaded grain sum to zero, so their rotated copies, taken in the order of the
contact angles around the grain, close a convex polygon: the grain's *tile*. A contact is one
edge shared by the tiles of its two grains (traversed in opposite directions), and the tiles of
the grains around a void meet at one vertex (the void's "height", an Airy-like potential). In a
periodic cell the tiling is periodic with the cell vectors ``J_a = R sigma R^T L_a`` (``L_a`` the
cell vectors, ``sigma`` the stress), so the tiles of one cell cover an area
``|det(J_1, J_2)| = V det(sigma)`` (Tighe, van Eerd and Vlugt, PRL 100, 238001 (2008)).

Conventions (docs/conventions.md): the force of contact c on j is ``fn_c n_c``; grain g feels
``-fn_c u_c`` from contact c, ``u_c`` the unit vector from g towards its neighbour (``n_c`` for
``g = i``, ``-n_c`` for ``g = j``). Tile edges of grain g are ``e_k = R(-fn_k u_k)`` in increasing
angle of ``u_k``; the tile's area (shoelace, counter-clockwise positive) is the quadratic form
``a_g = 1/2 sum_{l < k} fn_l fn_k (u_l x u_k)`` (angular order), units force^2. Grain pressures
``p_g = sum_c fn_c`` are the tile perimeters.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from fneopt.errors import ModelError
from fneopt.model import stress_tensor
from fneopt.network import Network

#: relative closure error of a tile (|sum of edges| / perimeter) above which forces are not balanced
CLOSURE_TOL = 1e-8


def _check(net: Network) -> None:
    if net.dim != 2:
        raise ModelError(f"force tilings are 2D; this network has d = {net.dim}")
    if not net.periodic:
        raise ModelError(f"{net.source}: the tiling area invariant needs a periodic cell (box)")
    if np.any(net.fixed):
        raise ModelError(f"{net.source}: grain {int(net.grain_id[np.argmax(net.fixed)])} is fixed: tiles of "
                         "supports do not close")
    loaded = np.flatnonzero(np.any(net.load != 0, axis=1))
    if loaded.size:
        raise ModelError(f"{net.source}: grain {int(net.grain_id[loaded[0]])} carries an external load: its tile "
                         "does not close")


@dataclass(frozen=True, eq=False)
class TileLayout:
    """Angular order of the contacts of every grain (depends on the network only).

    Attributes
    ----------
    order
        Per grain, the contact indices in increasing angle of ``u`` (tuple of arrays).
    sign
        Per grain, +1 where the grain is ``i`` of the contact, -1 where it is ``j``.
    quadratic
        Sparse (P, N) matrix and pair columns ``left``, ``right`` (P,): ``areas = (fn[:, left] *
        fn[:, right]) @ quadratic`` for normal forces ``fn`` (S, M).
    """

    order: tuple[np.ndarray, ...]
    sign: tuple[np.ndarray, ...]
    left: np.ndarray
    right: np.ndarray
    quadratic: sp.csr_matrix


def tile_layout(net: Network) -> TileLayout:
    """The contacts of each grain in angular order and the quadratic form of the tile areas."""
    _check(net)
    n = net.normal
    order, sign = [], []
    left, right, grain, coef = [], [], [], []
    for g in range(net.n_grains):
        as_i = np.flatnonzero(net.i == g)
        as_j = np.flatnonzero(net.j == g)
        c = np.concatenate([as_i, as_j])
        s = np.concatenate([np.ones(as_i.size), -np.ones(as_j.size)])
        u = s[:, None] * n[c]
        k = np.argsort(np.arctan2(u[:, 1], u[:, 0]), kind="stable")
        c, s, u = c[k], s[k], u[k]
        order.append(c)
        sign.append(s)
        for a in range(c.size):
            for b in range(a + 1, c.size):
                left.append(c[a])
                right.append(c[b])
                grain.append(g)
                coef.append(0.5 * (u[a, 0] * u[b, 1] - u[a, 1] * u[b, 0]))
    q = sp.csr_matrix((np.asarray(coef, dtype=float), (np.arange(len(coef)), np.asarray(grain, dtype=np.int64))),
                      shape=(len(coef), net.n_grains))
    return TileLayout(tuple(order), tuple(sign), np.asarray(left, dtype=np.int64), np.asarray(right, dtype=np.int64), q)


def tile_areas(net: Network, fn: np.ndarray, layout: TileLayout | None = None) -> np.ndarray:
    """Signed tile area of every grain, shape (S, N) for ``fn`` (S, M) (or (N,) for (M,)), force^2 units."""
    lay = layout or tile_layout(net)
    f = np.asarray(fn, dtype=float)
    single = f.ndim == 1
    f = np.atleast_2d(f)
    if f.shape[1] != net.n_contacts:
        raise ModelError(f"fn has {f.shape[1]} contacts, the network {net.n_contacts}")
    areas = np.asarray((f[:, lay.left] * f[:, lay.right]) @ lay.quadratic)
    return areas[0] if single else areas


def cell_area(net: Network, fn: np.ndarray) -> np.ndarray:
    """``V det(sigma)`` of normal forces ``fn`` (S, M) -> (S,), with sigma from the forces (force^2 units)."""
    f = np.atleast_2d(np.asarray(fn, dtype=float))
    sig = np.einsum("sm,ma,mb->sab", f, net.normal, net.branch) / net.volume
    sym = 0.5 * (sig + np.swapaxes(sig, 1, 2))
    return net.volume * np.linalg.det(sym)


@dataclass(frozen=True, eq=False)
class Tiling:
    """The force tiling of one force network.

    Attributes
    ----------
    vertices
        Per grain (input order of ``network``), the tile's vertices (k, 2) in counter-clockwise
        order, placed so that neighbouring tiles share their common edge (force units).
    area
        Signed tile area per grain, force^2 (0 for grains without force).
    pressure
        ``p_g = sum fn`` per grain (the tile perimeter).
    total_area, cell_area
        Sum of tile areas and ``V det(sigma)``.
    stress
        sigma of the forces (2 x 2).
    cell
        Tiling cell vectors ``J_a = R sigma R^T L_a`` as rows (2 x 2).
    closure
        Largest |sum of tile edges| / tile perimeter (0 for a balanced network).
    mismatch
        Per contact, the offset between its edge in the two tiles it belongs to, in units of the
        tiling cell (M, 2): integers for a proper periodic tiling (0 on the placement tree).
    network
        The network.
    """

    vertices: tuple[np.ndarray, ...]
    area: np.ndarray
    pressure: np.ndarray
    total_area: float
    cell_area: float
    stress: np.ndarray
    cell: np.ndarray
    closure: float
    mismatch: np.ndarray
    network: Network

    @property
    def relative_error(self) -> float:
        """``|total_area - V det sigma| / (V det sigma)``."""
        return abs(self.total_area - self.cell_area) / abs(self.cell_area)


def force_tiling(net: Network, fn: np.ndarray, layout: TileLayout | None = None) -> Tiling:
    """Build the tiling of the normal forces ``fn`` (M,) of a periodic, unloaded 2D network.

    Tiles are placed by a breadth-first walk over the contact graph (one tree per connected
    cluster, each tree starting at the origin): a neighbour's tile is put where it shares the edge
    of their contact.

    Returns
    -------
    Tiling
        The tiles per grain (vertices in force units) and the total-area check.

    Raises
    ------
    ModelError
        Not 2D, not periodic, loaded or fixed grains, negative forces, or tiles that do not close
        (an unbalanced network: closure above :data:`CLOSURE_TOL`).
    """
    lay = layout or tile_layout(net)
    f = np.asarray(fn, dtype=float)
    if f.shape != (net.n_contacts,):
        raise ModelError(f"fn must have shape ({net.n_contacts},), got {f.shape}")
    if np.any(f < -CLOSURE_TOL * max(1.0, float(np.max(np.abs(f), initial=0.0)))):
        raise ModelError(f"contact {int(np.argmin(f))} has a negative normal force: no tiling")
    rot = np.array([[0.0, -1.0], [1.0, 0.0]])
    local, closure = [], 0.0
    where: dict[tuple[int, int], int] = {}
    for g in range(net.n_grains):
        c, s = lay.order[g], lay.sign[g]
        edges = -(f[c] * s)[:, None] * (net.normal[c] @ rot.T)
        v = np.vstack([np.zeros((1, 2)), np.cumsum(edges, axis=0)])
        perim = float(np.sum(np.abs(f[c])))
        if perim > 0:
            closure = max(closure, float(np.linalg.norm(v[-1])) / perim)
        local.append(v)
        for k, cc in enumerate(c):
            where[(g, int(cc))] = k
    if closure > CLOSURE_TOL:
        raise ModelError(f"tiles do not close (relative error {closure:.2e}): the forces are not balanced")
    offset = np.full((net.n_grains, 2), np.nan)
    neighbours: list[list[tuple[int, int]]] = [[] for _ in range(net.n_grains)]
    for c in range(net.n_contacts):
        neighbours[net.i[c]].append((c, int(net.j[c])))
        neighbours[net.j[c]].append((c, int(net.i[c])))

    def edge(g: int, c: int, o: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k = where[(g, c)]
        return o + local[g][k], o + local[g][k + 1]

    for root in range(net.n_grains):
        if np.isfinite(offset[root, 0]):
            continue
        offset[root] = 0.0
        queue = deque([root])
        while queue:
            g = queue.popleft()
            for c, h in neighbours[g]:
                if np.isfinite(offset[h, 0]):
                    continue
                start, end = edge(g, c, offset[g])
                # in h's tile the same edge runs from `end` to `start`
                offset[h] = end - local[h][where[(h, c)]]
                queue.append(h)
    sigma = stress_tensor(f[:, None] * net.normal, net.branch, net.volume)
    sigma = 0.5 * (sigma + sigma.T)
    cell = (rot @ sigma @ rot.T @ net.box.T).T
    mismatch = np.zeros((net.n_contacts, 2))
    for c in range(net.n_contacts):
        g, h = int(net.i[c]), int(net.j[c])
        start, _ = edge(g, c, offset[g])
        _, end_h = edge(h, c, offset[h])
        mismatch[c] = np.linalg.solve(cell.T, start - end_h) if abs(np.linalg.det(cell)) > 0 else np.nan
    vertices = tuple(offset[g] + local[g][:-1] for g in range(net.n_grains))
    area = tile_areas(net, f, lay)
    pressure = np.zeros(net.n_grains)
    np.add.at(pressure, net.i, f)
    np.add.at(pressure, net.j, f)
    return Tiling(vertices, area, pressure, float(area.sum()), float(net.volume * np.linalg.det(sigma)), sigma, cell,
                  closure, mismatch, net)


def plot_tiling(tiling: Tiling, *, ax: Any = None, color_by: str = "pressure", cmap: str = "viridis",
                edgecolor: str = "black", linewidth: float = 0.5, title: str | None = None) -> Any:
    """Draw the tiles (matplotlib, optional; the ``plot`` extra).

    Parameters
    ----------
    tiling
        From :func:`force_tiling`.
    ax
        Axes to draw on; default a new figure's (Agg canvas, no pyplot).
    color_by
        ``pressure`` (tile perimeter), ``area`` or ``none``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from fneopt.plot import _figure

    if color_by not in ("pressure", "area", "none"):
        raise ModelError(f"color_by must be pressure, area or none, got {color_by!r}")
    from matplotlib.collections import PolyCollection

    if ax is None:
        fig = _figure((6.0, 6.0))
        ax = fig.add_subplot(1, 1, 1)
    else:
        fig = ax.figure
    keep = [g for g, v in enumerate(tiling.vertices) if len(v) >= 3 and tiling.pressure[g] > 0]
    polys = PolyCollection([tiling.vertices[g] for g in keep], edgecolors=edgecolor, linewidths=linewidth)
    if color_by == "none":
        polys.set_facecolor("none")
    else:
        values = tiling.pressure if color_by == "pressure" else tiling.area
        polys.set_array(np.asarray(values)[keep])
        polys.set_cmap(cmap)
        fig.colorbar(polys, ax=ax, label="grain pressure p" if color_by == "pressure" else "tile area")
    ax.add_collection(polys)
    ax.autoscale_view()
    ax.set_aspect("equal")
    ax.set_xlabel("rotated force, x")
    ax.set_ylabel("rotated force, y")
    ax.set_title(title or f"force tiling: total area {tiling.total_area:.6g}, V det sigma {tiling.cell_area:.6g}")
    return fig
