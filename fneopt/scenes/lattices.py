"""Periodic lattices: grains of diameter 1 at lattice spacing 1 (every neighbour touches)."""

from __future__ import annotations

import numpy as np

from fneopt.errors import ModelError
from fneopt.network import Network
from fneopt.scenes.common import network_from_positions


def _check_size(name: str, L: int, minimum: int, even: bool = False) -> None:
    if not isinstance(L, (int, np.integer)) or L < minimum or (even and L % 2):
        rule = f"an even integer >= {minimum}" if even else f"an integer >= {minimum}"
        raise ModelError(f"{name} lattice size L must be {rule}, got {L!r}")


def triangular(L: int) -> Network:
    """Periodic L x L triangular lattice, N = L^2, z = 6, one bond family along x.

    The cell is spanned by L a1 and L a2 with a1 = (1, 0) and a2 = (1/2, sqrt(3)/2), so that all
    three bond families form closed lines of L bonds (an orthorhombic cell would give the two
    inclined families lines of 2L bonds and break the symmetry between families).

    Returns
    -------
    Network
        The periodic lattice (equal grains, no grain loads).
    """
    _check_size("triangular", L, 3)
    a1 = np.array([1.0, 0.0])
    a2 = np.array([0.5, np.sqrt(3) / 2])
    m, k = (a.ravel() for a in np.meshgrid(np.arange(L), np.arange(L), indexing="xy"))
    pos = m[:, None] * a1 + k[:, None] * a2
    index = lambda mm, kk: (mm % L) + L * (kk % L)  # noqa: E731
    pairs = [(index(m, k), index(m + 1, k)), (index(m, k), index(m, k + 1)), (index(m, k), index(m - 1, k + 1))]
    i = np.concatenate([p[0] for p in pairs])
    j = np.concatenate([p[1] for p in pairs])
    return Network.from_arrays(pos, np.full(L * L, 0.5), i, j, box=np.array([L * a1, L * a2]),
                               source=f"triangular(L={L})", metadata={"scene": "triangular", "L": L})


def square(L: int) -> Network:
    """Periodic L x L square lattice, N = L^2, z = 4 (isostatic without friction).

    Returns
    -------
    Network
        The periodic lattice (equal grains, no grain loads).
    """
    _check_size("square", L, 3)
    m, k = np.meshgrid(np.arange(L), np.arange(L), indexing="xy")
    pos = np.column_stack([m.ravel(), k.ravel()]).astype(float)
    return network_from_positions(pos, np.full(L * L, 0.5), np.array([L, L], dtype=float),
                                  source=f"square(L={L})", metadata={"scene": "square", "L": L})


def simple_cubic(L: int) -> Network:
    """Periodic L x L x L simple cubic lattice, N = L^3, z = 6.

    Returns
    -------
    Network
        The periodic lattice (equal grains, no grain loads).
    """
    _check_size("simple-cubic", L, 3)
    g = np.arange(L)
    pos = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T.astype(float)
    return network_from_positions(pos, np.full(L**3, 0.5), np.full(3, float(L)),
                                  source=f"simple-cubic(L={L})", metadata={"scene": "simple-cubic", "L": L})


def fcc(L: int) -> Network:
    """Periodic fcc crystal of L^3 cubic cells (N = 4 L^3), nearest-neighbour distance 1, z = 12.

    Returns
    -------
    Network
        The periodic lattice (equal grains, no grain loads).
    """
    _check_size("fcc", L, 2)
    a = np.sqrt(2.0)
    basis = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    g = np.arange(L)
    cells = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T
    pos = ((cells[:, None, :] + basis[None, :, :]).reshape(-1, 3) * a).astype(float)
    return network_from_positions(pos, np.full(len(pos), 0.5), np.full(3, L * a),
                                  source=f"fcc(L={L})", metadata={"scene": "fcc", "L": L})
