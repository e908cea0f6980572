"""Synthetic photoelastic measurements for the tests: a balanced disk packing in a box, written in both layouts."""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: wall ids of the synthetic box: left, right, bottom, top
WALLS = {-1: np.array([-1.0, 0.0]), -2: np.array([1.0, 0.0]), -3: np.array([0.0, -1.0]), -4: np.array([0.0, 1.0])}


def box_packing(nx: int = 4, ny: int = 3, fx: float = 2.0, fy: float = 1.0):
    """Disks of radius 1 on a square grid touching each other and the walls of [0, 2 nx] x [0, 2 ny].

    Returns positions (N, 2), radii (N,), contacts as (a, b) with b < 0 a wall id, and the balanced
    force that a exerts on b per contact (horizontal fx, vertical fy compression).
    """
    pos = np.array([[2 * a + 1.0, 2 * b + 1.0] for b in range(ny) for a in range(nx)])
    rad = np.ones(len(pos))
    pairs, forces = [], []
    for k, (x, y) in enumerate(pos):
        a, b = int(x // 2), int(y // 2)
        if a + 1 < nx:
            pairs.append((k, k + 1))
            forces.append([fx, 0.0])
        if b + 1 < ny:
            pairs.append((k, k + nx))
            forces.append([0.0, fy])
        for wall, n in WALLS.items():
            at = (wall == -1 and a == 0) or (wall == -2 and a == nx - 1) or (wall == -3 and b == 0) or (
                wall == -4 and b == ny - 1)
            if at:
                pairs.append((k, wall))
                forces.append((fx if n[0] else fy) * n)
    return pos, rad, pairs, np.array(forces)


def _row_components(pos, a, b, f_ab):
    """(ft, fn) of the row (a, b) under the default conventions (force on a, +1 tangential sign)."""
    n = WALLS[b] if b < 0 else (pos[b] - pos[a]) / np.linalg.norm(pos[b] - pos[a])
    t = np.array([-n[1], n[0]])
    return -float(f_ab @ t), float(f_ab @ n)


def write_multiframe(folder: Path, pos, rad, pairs, forces, *, frames=(1, 2), noise: float = 0.0, seed: int = 0,
                     pixel: float = 1.0) -> tuple[Path, Path]:
    """``particles.csv`` and ``contacts.csv`` of the multiframe layout (contacts twice, walls negative)."""
    rng = np.random.default_rng(seed)
    prows = ["frame,id,x,y,radius,boundary_flag"]
    crows = ["frame,i,j,ft,fn"]
    for frame in frames:
        for k, (x, y) in enumerate(pos):
            edge = int(any(p == (k,) for p in [(a,) for a, b in pairs if b < 0]))
            prows.append(f"{frame},{k + 1},{float(x / pixel)!r},{float(y / pixel)!r},{float(rad[k] / pixel)!r},{edge}")
        for (a, b), f in zip(pairs, forces):
            sides = [(a, b, f)] if b < 0 else [(a, b, f), (b, a, -f)]
            for p, q, g in sides:
                ft, fn = _row_components(pos, p, q, g * frame)
                ft += noise * rng.standard_normal()
                fn += noise * rng.standard_normal()
                crows.append(f"{frame},{p + 1},{q + 1 if q >= 0 else q},{ft!r},{fn!r}")
    folder.mkdir(parents=True, exist_ok=True)
    particles, contacts = folder / "particles.csv", folder / "contacts.csv"
    particles.write_text("\n".join(prows) + "\n")
    contacts.write_text("\n".join(crows) + "\n")
    return particles, contacts


def write_perframe(folder: Path, pos, rad, pairs, forces, *, noise: float = 0.0, seed: int = 0) -> tuple[Path, Path]:
    """``frame_particles.txt`` (x y radius) and ``frame_contacts.txt`` (i j 0 ft fn, each contact once)."""
    rng = np.random.default_rng(seed)
    prows = [f"{float(x)!r} {float(y)!r} {float(r)!r}" for (x, y), r in zip(pos, rad)]
    crows = []
    for (a, b), f in zip(pairs, forces):
        ft, fn = _row_components(pos, a, b, f)
        crows.append(f"{a + 1} {b + 1 if b >= 0 else b} 0 {ft + noise * rng.standard_normal()!r} "
                     f"{fn + noise * rng.standard_normal()!r}")
    particles, contacts = folder / "frame_particles.txt", folder / "frame_contacts.txt"
    particles.write_text("\n".join(prows) + "\n")
    contacts.write_text("\n".join(crows) + "\n")
    return particles, contacts
