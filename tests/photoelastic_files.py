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


def jammed_box(n: int = 535, phi: float = 0.86, seed: int = 0):
    """A frictionless jammed packing of ``n`` bidisperse disks (radii 1 and 1.4) in a square box [0, L]^2.

    Soft harmonic disks and walls compressed to packing fraction ``phi`` and relaxed by L-BFGS to
    zero net force: the overlap forces then balance every disk (to ~1e-7 of <fn>). Returns
    positions (N, 2), radii (N,), contacts (a, b) with b = -1 - side (side 0..3: left, right,
    bottom, top) for a wall, and the force that a exerts on b per contact.
    """
    from scipy.optimize import minimize
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    rad = np.where(np.arange(n) % 2 == 0, 1.0, 1.4)
    side = float(np.sqrt(np.pi * np.sum(rad ** 2) / phi))
    x0 = rng.uniform(rad[:, None], side - rad[:, None], (n, 2))

    def overlaps(x):
        pos = x.reshape(n, 2)
        pairs = np.array(sorted(cKDTree(pos).query_pairs(2.8)), dtype=np.int64).reshape(-1, 2)
        d = pos[pairs[:, 1]] - pos[pairs[:, 0]]
        dist = np.linalg.norm(d, axis=1)
        over = rad[pairs[:, 0]] + rad[pairs[:, 1]] - dist
        keep = over > 0
        walls = np.stack([rad - pos[:, 0], rad - (side - pos[:, 0]), rad - pos[:, 1], rad - (side - pos[:, 1])], axis=1)
        return pos, pairs[keep], d[keep] / dist[keep, None], over[keep], walls

    def energy(x):
        pos, pairs, nrm, over, walls = overlaps(x)
        grad = np.zeros((n, 2))
        np.add.at(grad, pairs[:, 0], over[:, None] * nrm)
        np.add.at(grad, pairs[:, 1], -over[:, None] * nrm)
        w = np.maximum(walls, 0.0)
        grad[:, 0] += -w[:, 0] + w[:, 1]
        grad[:, 1] += -w[:, 2] + w[:, 3]
        return 0.5 * (np.sum(over ** 2) + np.sum(w ** 2)), grad.ravel()

    x = minimize(energy, x0.ravel(), jac=True, method="L-BFGS-B", options={"maxiter": 20000, "gtol": 1e-13,
                                                                           "ftol": 1e-16}).x
    pos, pairs_arr, nrm, over, walls = overlaps(x)
    pairs = [(int(a), int(b)) for a, b in pairs_arr]
    forces = list(over[:, None] * nrm)  # a pushes b along the normal from a to b
    outward = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
    for k, s in zip(*np.nonzero(walls > 0)):
        pairs.append((int(k), -1 - int(s)))
        forces.append(walls[k, s] * outward[s])
    return pos, rad, pairs, np.array(forces), side


def write_real_like_frame(folder: Path, pos, rad, pairs, forces, *, noise: float = 0.3, weak: float = 0.6,
                          seed: int = 0, pixel: float = 0.05) -> tuple[Path, Path]:
    """``particles.csv`` / ``contacts.csv`` laid out as a real square-box photoelastic frame.

    What real files do (a public 535-disk experiment and the PeGS format): one wall id ``-1`` for
    every wall; boundary flags -2..2 (0 inside; -1 / 1 left / right, -2 / 2 bottom / top); each
    contact listed from both disks with values that disagree (independent fits, ``noise`` <fn>
    each); positions and radii fitted (radii 5% small, positions jittered by 2% of a radius: the
    centre gaps of listed contacts spread about +0.1 radii); weak contacts (fn < ``weak`` <fn>) not
    detected. Positions in pixels (``pixel`` length units per pixel).
    """
    rng = np.random.default_rng(seed)
    fn_all = np.array([np.linalg.norm(f) for f in forces])
    mean_fn = float(fn_all.mean())
    fit_pos = pos + 0.02 * rad[:, None] * rng.standard_normal(pos.shape)
    fit_rad = 0.95 * rad * (1 + 0.01 * rng.standard_normal(rad.shape))
    outward = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
    flag = np.zeros(len(pos), dtype=int)
    for (a, b) in pairs:
        if b < 0:
            flag[a] = (-1, 1, -2, 2)[-1 - b]
    prows = ["frame,id,x,y,radius,boundary_flag"]
    for k, ((x, y), r) in enumerate(zip(fit_pos, fit_rad)):
        prows.append(f"1,{k + 1},{float(x / pixel)!r},{float(y / pixel)!r},{float(r / pixel)!r},{flag[k]}")
    crows = ["frame,i,j,ft,fn"]
    for (a, b), f, size in zip(pairs, forces, fn_all):
        if size < weak * mean_fn:
            continue
        sides = [(a, b, f)] if b < 0 else [(a, b, f), (b, a, -f)]
        for p, q, g in sides:
            n = outward[-1 - q] if q < 0 else (fit_pos[q] - fit_pos[p]) / np.linalg.norm(fit_pos[q] - fit_pos[p])
            t = np.array([-n[1], n[0]])
            ft = -float(g @ t) + noise * mean_fn * rng.standard_normal()
            fn = float(g @ n) + noise * mean_fn * rng.standard_normal()
            crows.append(f"1,{p + 1},{q + 1 if q >= 0 else -1},{ft!r},{fn!r}")
    folder.mkdir(parents=True, exist_ok=True)
    particles, contacts = folder / "particles.csv", folder / "contacts.csv"
    particles.write_text("\n".join(prows) + "\n")
    contacts.write_text("\n".join(crows) + "\n")
    return particles, contacts
