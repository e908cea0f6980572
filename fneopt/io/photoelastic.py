"""Reader of photoelastic measurements: a particle list and a contact list with measured forces.

Photoelastic experiments (2D disks; contact forces fitted per disk from the fringe pattern,
errors of ~10%) publish two tables. Two layouts are built in (:data:`LAYOUTS`):

``multiframe``
    Comma separated, several frames in one file. Particles ``frame, id, x, y, radius,
    boundary_flag`` (pixels; flag 0 inside, non-zero for disks at the walls); contacts ``frame,
    i, j, ft, fn``, every contact listed twice (``i -> j`` from the fit of disk i and ``j -> i``
    from that of disk j), wall contacts with a negative ``j``. Forces in newtons.
``perframe``
    One pair of whitespace-separated files per frame. Particles ``x y radius`` (the particle id is
    the 1-based row), contacts ``i j 0 ft fn``, each contact once.

Other layouts are read through a column mapping (``particle_columns`` / ``contact_columns``:
semantic name -> header name, or a 0-based column position given as an integer string), on top
of a layout's defaults. Semantic names: particles ``frame id x y radius`` (or ``diameter``)
``boundary``; contacts ``frame i j fn ft``. A first line whose cells are not all numbers is a
header; lines starting with ``#`` are comments.

Conventions (the defaults; options ``force_on`` and ``tangent_sign``). For a contact row ``(a,
b, ft, fn)`` let ``n`` be the unit vector from the centre of a to that of b and ``t = (-n_y,
n_x)``. With ``force_on="i"`` the row is the force **on disk a** (that disk's fit):
``-fn n + s ft t`` with ``s = tangent_sign`` (+1: ``ft > 0`` turns disk a counter-clockwise);
with ``force_on="j"`` it is the force on b, ``fn n + s ft t``. ``fn > 0`` is compression. A
tangential force pair turns both disks the same way, so under the defaults the two listings of a
balanced contact have equal ``fn`` and equal ``ft``. The reader reports how well the recorded
forces balance with the opposite tangential sign (``metadata["photoelastic"]
["convention_check"]``), which exposes a wrong ``tangent_sign``.

Contacts listed twice are two measurements of one force: the network records their mean and the
number of measurements (``metadata["photoelastic"]["measurements"]``, per contact) with their
scatter (``pair_scatter``: sum of squared deviations from the mean, force units squared), so a
weighted least-squares fit of the mean with weight ``count / sigma^2`` is the fit of both rows
(:mod:`fneopt.inference`). A contact repeated in the same direction with other values is an
error (never silently one of them); an identical repeat is counted once.

Walls (negative ids): ``walls="fixed"`` (default) keeps each wall contact, the wall being a fixed
body: one small fixed grain (radius :data:`WALL_RADIUS_FRACTION` x the disk's) just beyond the
contact point, along the normal of the wall: a side of the packing's bounding box (min/max of
x -/+ r and y -/+ r). A wall id whose disks all lie within :data:`SIDE_REACH` radii of one side
is that side's wall; an id used all around the box (one id for every wall, as many experiments
write) gives each contact the side nearest to its disk (a disk with two contacts of that id, in a
corner, gets its nearest side and then the next). The boundary flags are not used for the side (their meaning varies
between experiments). The metadata lists the walls found (``walls_found``: side, contacts, total
normal force) and the side of every wall grain (``wall_side``, in wall-grain order; the wall
grains follow the ``disks`` disks). ``walls="drop"`` removes the wall contacts and
releases the balance of the boundary disks (``boundary`` flag non-zero, or touching a wall): they
become fixed grains.

Units: positions and radii are multiplied by ``pixel_size`` (length units per pixel, default 1:
pixels); forces are kept as given (newtons). ``mu`` is stored in the metadata for later commands.

Errors are :class:`~fneopt.errors.NetworkError` naming the file, the column and the 0-based data
row (messages also give the line of the file).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fneopt.errors import NetworkError
from fneopt.io.files import read_text
from fneopt.io.json_format import PathLike
from fneopt.network import Network

#: Radius of the fixed grain standing for a wall at a contact, relative to the disk's radius.
WALL_RADIUS_FRACTION = 0.1
#: a wall id is one side's wall when each of its disks is within this many radii of that side
SIDE_REACH = 1.5

#: Particle and contact semantic names.
PARTICLE_NAMES = ("frame", "id", "x", "y", "radius", "diameter", "boundary")
CONTACT_NAMES = ("frame", "i", "j", "fn", "ft")


@dataclass(frozen=True)
class PhotoelasticLayout:
    """Column layout of a pair of photoelastic tables.

    Attributes
    ----------
    name
        Layout name.
    delimiter
        ``","`` or ``None`` (whitespace).
    particle_columns, contact_columns
        Semantic name of each column in file order (``""``: a column not read), used when the
        file has no header or its header does not carry the semantic names.
    listed_twice
        Every contact appears once from each disk (``i -> j`` and ``j -> i``).
    """

    name: str
    delimiter: str | None
    particle_columns: tuple[str, ...]
    contact_columns: tuple[str, ...]
    listed_twice: bool


LAYOUTS: dict[str, PhotoelasticLayout] = {
    "multiframe": PhotoelasticLayout("multiframe", ",", ("frame", "id", "x", "y", "radius", "boundary"),
                                     ("frame", "i", "j", "ft", "fn"), True),
    "perframe": PhotoelasticLayout("perframe", None, ("x", "y", "radius"), ("i", "j", "", "ft", "fn"), False),
}


def detect_layout(particles: PathLike) -> str:
    """The layout of a particle table by its content: commas -> ``multiframe``, whitespace -> ``perframe``.

    The first line that is not blank or a comment decides (a header line counts: its separator is the
    data's). Raises a :class:`~fneopt.errors.NetworkError` for an empty file.
    """
    text = read_text(particles, expected="a photoelastic particles table")
    for line in text.replace("\r", "\n").split("\n"):
        stripped = line.strip()
        if stripped and not stripped.startswith("#"):
            return "multiframe" if "," in stripped else "perframe"
    raise NetworkError("particles", "no data lines", source=str(particles))


# ==================================================================================== tables
@dataclass
class _Table:
    path: str
    kind: str
    columns: dict[str, int]  # semantic name -> column index
    names: list[str]  # header name (or semantic name) of each column, for messages
    data: np.ndarray  # (rows, columns) floats
    lines: np.ndarray  # 1-based file line of each data row

    def at(self, row: int) -> str:
        return f"data row {row}, line {int(self.lines[row])} of the file"

    def col(self, name: str) -> np.ndarray:
        return self.data[:, self.columns[name]]

    def label(self, name: str) -> str:
        return self.names[self.columns[name]]

    def error(self, name: str, message: str, row: int) -> NetworkError:
        return NetworkError(self.label(name) if name in self.columns else name, f"{message} ({self.at(row)})",
                            row=row, source=self.path)

    def take(self, rows: np.ndarray) -> _Table:
        return _Table(self.path, self.kind, self.columns, self.names, self.data[rows], self.lines[rows])


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _read_table(path: PathLike, kind: str, delimiter: str | None, layout_columns: tuple[str, ...],
                mapping: Mapping[str, str] | None, known: tuple[str, ...], required: tuple[str, ...]) -> _Table:
    src = str(path)
    text = read_text(path, expected=f"a photoelastic {kind} table")
    header: list[str] | None = None
    rows: list[list[str]] = []
    lines: list[int] = []
    for number, line in enumerate(text.replace("\r\n", "\n").replace("\r", "\n").split("\n"), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        cells = [c.strip() for c in stripped.split(delimiter)] if delimiter else stripped.split()
        if header is None and not rows and not all(_is_number(c) for c in cells):
            header = cells
            continue
        rows.append(cells)
        lines.append(number)
    width = len(header) if header is not None else (len(rows[0]) if rows else len(layout_columns))
    names = list(header) if header is not None else [
        (layout_columns[k] if k < len(layout_columns) and layout_columns[k] else f"column {k}") for k in range(width)]
    columns = _resolve(src, kind, header, layout_columns, mapping, known, width)
    missing = [n for n in required if n not in columns and not (n == "radius" and "diameter" in columns)]
    if missing:
        hint = ""
        if rows and delimiter and len(rows[0]) == 1 and len(rows[0][0].split()) > 1:
            hint = "; the file is separated by whitespace, not commas: try layout perframe"
        elif rows and not delimiter and "," in rows[0][0]:
            hint = "; the file is separated by commas: try layout multiframe"
        raise NetworkError(missing[0], f"column missing from the {kind} table (map it with {kind[:-1]}_columns "
                           f"{missing[0]}=<column>){hint}", source=src)
    data = np.empty((len(rows), width))
    for r, cells in enumerate(rows):
        if len(cells) != width:
            raise NetworkError(kind, f"row has {len(cells)} cells, expected {width} (data row {r}, line {lines[r]} of "
                               "the file)", row=r, source=src)
        for c, cell in enumerate(cells):
            try:
                data[r, c] = float(cell)
            except ValueError:
                if c not in columns.values():
                    data[r, c] = np.nan  # a column that is not read may hold anything
                    continue
                raise NetworkError(names[c], f"expected a number, got {cell!r} (data row {r}, line {lines[r]} of the "
                                   "file)", row=r, source=src) from None
    table = _Table(src, kind, columns, names, data, np.array(lines, dtype=np.int64))
    for name, c in columns.items():
        bad = np.flatnonzero(~np.isfinite(data[:, c]))
        if bad.size:
            raise table.error(name, "not a finite number", int(bad[0]))
    return table


def _resolve(src: str, kind: str, header: list[str] | None, layout_columns: tuple[str, ...],
             mapping: Mapping[str, str] | None, known: tuple[str, ...], width: int) -> dict[str, int]:
    columns: dict[str, int] = {}
    if header is not None:
        lowered = [h.lower() for h in header]
        for name in known:
            if name in lowered:
                columns[name] = lowered.index(name)
    if not columns:  # positional: the layout's order
        columns = {name: k for k, name in enumerate(layout_columns) if name and k < width}
    for name, col in (mapping or {}).items():
        if name not in known:
            raise NetworkError(f"{kind[:-1]}_columns", f"unknown name {name!r}; expected one of {', '.join(known)}",
                               source=src)
        if col.strip().lstrip("-").isdigit():
            k = int(col)
            if not 0 <= k < width:
                raise NetworkError(f"{kind[:-1]}_columns", f"{name}={col}: the table has columns 0..{width - 1}",
                                   source=src)
        elif header is not None and col in header:
            k = header.index(col)
        else:
            raise NetworkError(f"{kind[:-1]}_columns", f"{name}={col}: no such column in the header "
                               f"({', '.join(header) if header else 'the file has no header'})", source=src)
        columns = {n: v for n, v in columns.items() if v != k or n == name}
        columns[name] = k
    return columns


def _frame(table: _Table, frame: int | None) -> tuple[_Table, int | None]:
    if "frame" not in table.columns:
        return table, frame
    values = table.col("frame")
    frames = np.unique(values)
    if frame is None:
        if frames.size > 1:
            raise NetworkError(table.label("frame"), f"the file holds {frames.size} frames ({_frames_text(frames)}): "
                               "choose one (--frame K)", source=table.path)
        frame = int(frames[0]) if frames.size else None
    rows = np.flatnonzero(values == frame)
    if rows.size == 0:
        raise NetworkError(table.label("frame"), f"frame {frame} is not in the {table.kind} table (frames "
                           f"{_frames_text(frames)})", source=table.path)
    return table.take(rows), frame


def _frames_text(frames: np.ndarray) -> str:
    vals = [f"{v:g}" for v in frames]
    return ", ".join(vals) if len(vals) <= 6 else f"{vals[0]} .. {vals[-1]}"


def _integers(table: _Table, name: str) -> np.ndarray:
    v = table.col(name)
    bad = np.flatnonzero(v != np.round(v))
    if bad.size:
        raise table.error(name, f"not an integer id: {v[bad[0]]:g}", int(bad[0]))
    return v.astype(np.int64)


# ==================================================================================== reading
def read_photoelastic(
    particles: PathLike,
    contacts: PathLike,
    *,
    frame: int | None = None,
    layout: str = "auto",
    particle_columns: Mapping[str, str] | None = None,
    contact_columns: Mapping[str, str] | None = None,
    mu: float | None = None,
    pixel_size: float = 1.0,
    walls: str = "fixed",
    force_on: str = "i",
    tangent_sign: int = 1,
    source: str | None = None,
) -> Network:
    """A 2D network with the measured contact forces from a photoelastic particle and contact table.

    Parameters
    ----------
    particles, contacts
        The two tables (see the module documentation for the layouts).
    frame
        Frame to read where the tables have a ``frame`` column; ``None``: the only frame.
    layout
        ``multiframe`` or ``perframe`` (:data:`LAYOUTS`): delimiter, default column order and
        whether contacts are listed twice; ``auto`` (default): by the particle table's content
        (:func:`detect_layout`), recorded in ``metadata["photoelastic"]["layout"]``.
    particle_columns, contact_columns
        Semantic name -> header name or 0-based column position, over the layout's defaults.
    mu
        Friction coefficient of the experiment, kept in the metadata (``metadata["mu"]``).
    pixel_size
        Length units per pixel (positions and radii are multiplied by it).
    walls
        ``fixed`` (wall contacts kept against fixed wall grains) or ``drop`` (wall contacts
        removed, boundary disks fixed).
    force_on, tangent_sign
        Sign conventions of the contact rows (module documentation).
    source
        ``Network.source`` (default: the contacts file name).

    Returns
    -------
    Network
        Open (no periodic box) 2D network; grains are the disks in particle-table order, then the
        wall grains (fixed); ``recorded_force`` is the force that i exerts on j (units of the
        table); ``metadata["photoelastic"]`` holds the particle ids, the measurement counts and
        scatter per contact, the conventions and their check.

    Raises
    ------
    NetworkError
        Naming the file, the column and the data row of the first problem: a missing frame, an
        unknown particle id, a non-positive radius, a duplicate contact that disagrees, ...
    """
    if layout == "auto":
        layout = detect_layout(particles)
    if layout not in LAYOUTS:
        raise NetworkError("layout", f"unknown layout {layout!r}; choose auto or one of {', '.join(LAYOUTS)}")
    if walls not in ("fixed", "drop"):
        raise NetworkError("walls", f"expected 'fixed' or 'drop', got {walls!r}")
    if force_on not in ("i", "j"):
        raise NetworkError("force_on", f"expected 'i' or 'j', got {force_on!r}")
    if tangent_sign not in (1, -1):
        raise NetworkError("tangent_sign", f"expected 1 or -1, got {tangent_sign!r}")
    if not (np.isfinite(pixel_size) and pixel_size > 0):
        raise NetworkError("pixel_size", f"must be a positive number, got {pixel_size!r}")
    if mu is not None and not (np.isfinite(mu) and mu >= 0):
        raise NetworkError("mu", f"must be a finite number >= 0, got {mu!r}")
    lay = LAYOUTS[layout]
    ptab = _read_table(particles, "particles", lay.delimiter, lay.particle_columns, particle_columns, PARTICLE_NAMES,
                       ("x", "y", "radius"))
    ctab = _read_table(contacts, "contacts", lay.delimiter, lay.contact_columns, contact_columns, CONTACT_NAMES,
                       ("i", "j", "fn", "ft"))
    ptab, pframe = _frame(ptab, frame)
    ctab, cframe = _frame(ctab, frame if frame is not None else pframe)
    if ptab.data.shape[0] == 0:
        raise NetworkError("particles", "no particle rows", source=ptab.path)

    ids = _integers(ptab, "id") if "id" in ptab.columns else np.arange(1, ptab.data.shape[0] + 1)
    order = np.argsort(ids, kind="stable")
    dup = np.flatnonzero(ids[order][1:] == ids[order][:-1])
    if dup.size:
        r = int(order[dup[0] + 1])
        raise ptab.error("id", f"particle id {ids[r]} given twice", r)
    neg = np.flatnonzero(ids < 0)
    if neg.size:
        raise ptab.error("id", f"particle id {ids[neg[0]]} is negative (negative ids are walls)", int(neg[0]))
    pos = np.column_stack([ptab.col("x"), ptab.col("y")]) * pixel_size
    rad = (ptab.col("radius") if "radius" in ptab.columns else 0.5 * ptab.col("diameter")) * pixel_size
    nonpos = np.flatnonzero(rad <= 0)
    if nonpos.size:
        name = "radius" if "radius" in ptab.columns else "diameter"
        raise ptab.error(name, f"radius must be positive, got {rad[nonpos[0]] / pixel_size:g}", int(nonpos[0]))
    boundary = ptab.col("boundary") != 0 if "boundary" in ptab.columns else np.zeros(len(ids), dtype=bool)

    row_of = {int(v): k for k, v in enumerate(ids)}
    a_ids, b_ids = _integers(ctab, "i"), _integers(ctab, "j")
    fn_rows, ft_rows = ctab.col("fn"), ctab.col("ft")
    n_disks = len(ids)
    # the sides of the packing's bounding box; a wall contact belongs to the side nearest to its disk (one
    # wall id often stands for every wall), a second contact of that disk with the same id to the next side
    lo_edge = (pos - rad[:, None]).min(axis=0)
    hi_edge = (pos + rad[:, None]).max(axis=0)
    gaps = np.column_stack([pos[:, 0] - lo_edge[0], hi_edge[0] - pos[:, 0], pos[:, 1] - lo_edge[1],
                            hi_edge[1] - pos[:, 1]])
    sides = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
    # a wall id whose disks all sit at one side is that side's wall (several ids: one per side); an id used
    # all around the box (a common convention) is split per contact
    by_id: dict[int, int] = {}
    ends, others = np.concatenate([a_ids, b_ids]), np.concatenate([b_ids, a_ids])
    for wid in sorted({int(v) for v in ends if v < 0}):
        disks = [row_of[int(o)] for o in others[ends == wid] if int(o) in row_of]
        side = int(np.argmin(gaps[disks].sum(axis=0))) if disks else 0
        if disks and np.all(gaps[disks, side] <= SIDE_REACH * rad[disks]):
            by_id[wid] = side
    # rows as (disk a, disk b or wall), a wall as the code n_disks + 4 (-1 - wall id) + side
    pairs: dict[tuple[int, int], list[int]] = {}
    rows_a = np.empty(len(a_ids), dtype=np.int64)
    rows_b = np.empty(len(a_ids), dtype=np.int64)
    taken: dict[tuple[int, int], int] = {}  # (disk, wall id) -> wall contacts of that disk so far
    for r, (a, b) in enumerate(zip(a_ids.tolist(), b_ids.tolist())):
        for name, v in (("i", a), ("j", b)):
            if v >= 0 and v not in row_of:
                raise ctab.error(name, f"unknown particle id {v} (not in the particle table of frame "
                                 f"{pframe if pframe is not None else '-'})", r)
        if a < 0 and b < 0:
            raise ctab.error("i", f"both ends are walls ({a}, {b})", r)
        if a == b:
            raise ctab.error("j", f"particle {a} in contact with itself", r)
        codes = []
        for v, other in ((a, b), (b, a)):
            if v >= 0:
                codes.append(row_of[v])
                continue
            disk = row_of[other]
            k = taken.get((disk, v), 0)
            if k >= 4:
                raise ctab.error("j", f"particle {other} touches wall {v} more than four times", r)
            taken[(disk, v)] = k + 1
            side = by_id[v] if v in by_id else int(np.argsort(gaps[disk], kind="stable")[k])
            codes.append(n_disks + 4 * (-1 - v) + side)
        rows_a[r], rows_b[r] = codes
        key = (min(rows_a[r], rows_b[r]), max(rows_a[r], rows_b[r]))
        pairs.setdefault(key, []).append(r)
    wall_normal = {code: sides[(code - n_disks) % 4] for code in {int(c) for c in np.concatenate([rows_a, rows_b])}
                   if code >= n_disks}

    def unit(a: int, b: int, r: int) -> np.ndarray:
        """Unit vector from the centre of a to b (a wall: the normal to the nearest side)."""
        if a >= n_disks:
            return -unit(b, a, r)
        if b >= n_disks:
            return wall_normal[b]
        d = pos[b] - pos[a]
        length = float(np.hypot(*d))
        if length <= 1e-12 * float(rad.max()):
            raise ctab.error("j", f"particles {ids[a]} and {ids[b]} sit at the same place", r)
        return d / length

    contact_i, contact_j, forces, counts, scatter, normals, first_rows = [], [], [], [], [], [], []
    for (i, j), rows in sorted(pairs.items(), key=lambda kv: kv[1][0]):
        n = unit(i, j, rows[0])
        t = np.array([-n[1], n[0]])
        vectors: list[np.ndarray] = []
        seen: dict[tuple[int, int], tuple[int, np.ndarray]] = {}
        for r in rows:
            a, b = int(rows_a[r]), int(rows_b[r])
            sign = 1.0 if (a, b) == (i, j) else -1.0  # n_ab = sign n, t_ab = sign t
            on = -1.0 if force_on == "i" else 1.0
            # force that a exerts on b: fn n_ab - on s ft t_ab ... see the module documentation
            f_ab = sign * (fn_rows[r] * n + on * tangent_sign * ft_rows[r] * t)
            f_c = sign * f_ab  # the force that i exerts on j
            direction = (a, b)
            if direction in seen or (not lay.listed_twice and seen):
                q, g = seen.get(direction, next(iter(seen.values())))
                if np.array_equal(g, f_c):
                    continue  # an identical repeat
                who = (f"particle {ids[i]}" if i < n_disks else "a wall") + " and " + (
                    f"particle {ids[j]}" if j < n_disks else f"wall {-1 - (j - n_disks) // 4}")
                listed = "listed twice in the same direction" if direction in seen else "listed twice"
                raise ctab.error("j", f"duplicate contact that disagrees: {who} {listed} (first at data row {q}, "
                                 f"fn {fn_rows[q]:g} vs {fn_rows[r]:g}, ft {ft_rows[q]:g} vs {ft_rows[r]:g})", r)
            seen[direction] = (r, f_c)
            vectors.append(f_c)
        stack = np.array(vectors)
        mean = stack.mean(axis=0)
        contact_i.append(i)
        contact_j.append(j)
        forces.append(mean)
        counts.append(len(vectors))
        scatter.append(float(np.sum((stack - mean) ** 2)))
        normals.append(n)
        first_rows.append(rows[0])
    ci = np.array(contact_i, dtype=np.int64)
    cj = np.array(contact_j, dtype=np.int64)
    force = np.array(forces).reshape(-1, 2)
    counts_arr = np.array(counts, dtype=np.int64)
    scatter_arr = np.array(scatter)
    normal = np.array(normals).reshape(-1, 2)
    first = np.array(first_rows, dtype=np.int64)

    wall = cj >= n_disks  # walls are always the second end (disk rows sort below wall codes)
    side_names = ("left", "right", "bottom", "top")
    walls_found = []
    for code in sorted(set(cj[wall].tolist())):
        here = cj == code
        walls_found.append({"wall_id": -1 - (code - n_disks) // 4, "side": side_names[(code - n_disks) % 4],
                            "contacts": int(here.sum()),
                            "normal_force": float(np.einsum("md,md->", force[here], normal[here]))})
    # the side of every wall grain (grain n_disks + k is the k-th wall contact), for fneopt.walls
    wall_side = [side_names[(code - n_disks) % 4] for code in cj[wall].tolist()] if walls == "fixed" else []
    fixed = np.zeros(n_disks, dtype=bool)
    position, radius = pos, rad
    branch = None
    arm_i = arm_j = None
    if walls == "drop":
        fixed = boundary.copy()
        fixed[ci[wall]] = True
        keep = ~wall
        ci, cj, force, counts_arr, scatter_arr, normal, first = (
            a[keep] for a in (ci, cj, force, counts_arr, scatter_arr, normal, first))
        n_walls = 0
    else:
        n_walls = int(wall.sum())
        disk = ci[wall]
        w_rad = WALL_RADIUS_FRACTION * rad[disk]
        w_pos = pos[disk] + (rad[disk] + w_rad)[:, None] * normal[wall]
        position = np.vstack([pos, w_pos])
        radius = np.concatenate([rad, w_rad])
        fixed = np.concatenate([fixed, np.ones(n_walls, dtype=bool)])
        cj = cj.copy()
        cj[wall] = n_disks + np.arange(n_walls)
    meta: dict[str, Any] = {
        "layout": layout, "frame": cframe, "pixel_size": pixel_size, "walls": walls, "force_on": force_on,
        "tangent_sign": tangent_sign, "disks": n_disks, "wall_contacts": int(wall.sum()), "walls_found": walls_found,
        "wall_side": wall_side,
        "particle_ids": ids.tolist(), "boundary": np.flatnonzero(boundary).tolist(),
        "contact_rows": first.tolist(), "measurements": counts_arr.tolist(), "pair_scatter": scatter_arr.tolist(),
        "particles_file": Path(str(particles)).name, "contacts_file": Path(str(contacts)).name,
    }
    metadata: dict[str, Any] = {"measured": "photoelastic", "photoelastic": meta}
    if mu is not None:
        metadata["mu"] = float(mu)
    try:
        net = Network.from_arrays(position, radius, ci, cj, fixed=fixed, branch=branch, normal=None, arm_i=arm_i,
                                  arm_j=arm_j, recorded_force=force, source=source or ctab.path, metadata=metadata)
    except NetworkError as exc:
        if exc.field.startswith("contacts") and exc.row is not None and exc.row < len(first):
            r = int(first[exc.row])
            raise NetworkError(ctab.label("j"), f"{exc.detail} ({ctab.at(r)})", row=r, source=ctab.path) from None
        raise NetworkError(exc.field, exc.detail, row=exc.row, source=ptab.path) from None
    meta["convention_check"] = convention_check(net)
    return net


def convention_check(net: Network) -> dict[str, float]:
    """Force and torque imbalance of the recorded forces, and the force imbalance with the tangential sign flipped.

    Flipping every tangential force negates every torque (torque imbalance unchanged), so only
    force balance tells the tangential sign convention: a ``force_flipped`` well below ``force``
    points at the other ``tangent_sign``.

    Returns
    -------
    dict
        ``force``, ``torque``, ``force_flipped``: root mean square over free grains of |sum of
        forces| and |sum of torques| / radius, relative to the mean |fn| (empty without forces).
    """
    f = net.recorded_force
    if f is None or net.n_contacts == 0 or not (~net.fixed).any():
        return {}
    fn = np.einsum("md,md->m", f, net.normal)
    scale = float(np.mean(np.abs(fn))) or 1.0
    free = ~net.fixed

    def rms_force(forces: np.ndarray) -> float:
        total = np.zeros((net.n_grains, 2))
        np.add.at(total, net.j, forces)
        np.add.at(total, net.i, -forces)
        return float(np.sqrt(np.mean(np.sum(total[free] ** 2, axis=1)))) / scale

    cross = net.normal[:, 0] * f[:, 1] - net.normal[:, 1] * f[:, 0]
    torque = np.zeros(net.n_grains)
    np.add.at(torque, net.i, -net.arm_i * cross)
    np.add.at(torque, net.j, -net.arm_j * cross)
    flipped = 2 * fn[:, None] * net.normal - f
    return {"force": rms_force(f), "torque": float(np.sqrt(np.mean((torque[free] / net.radius[free]) ** 2))) / scale,
            "force_flipped": rms_force(flipped)}
