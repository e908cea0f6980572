"""Reader and writer of a network as a CSV pair: ``grains.csv`` and ``contacts.csv``.

The columns are the fields of the JSON format (docs/file-format.md) flattened, with
the axes named ``x, y`` (d = 2), ``x, y, z`` (d = 3) and ``x, y, z, w`` (d = 4); the dimension is
given by the position columns present. Higher dimensions need the JSON format.

``grains.csv`` (one row per grain, in grain order)::

    # box: 4.0 3.4641016151377544
    # metadata: {"scene": "triangular", "L": 4}
    x,y,radius,load_x,load_y,fixed
    0.0,0.0,0.5,0.0,0.0,0
    ...

- required columns: ``x, y[, z[, w]]`` and ``radius``;
- optional: ``load_x, load_y[, load_z[, load_w]]`` (all of them or none; default 0) and ``fixed``
  (``0``/``1`` or ``true``/``false``, any case; default false).

``contacts.csv`` (one row per contact)::

    i,j,branch_x,branch_y,normal_x,normal_y,arm_i,arm_j
    0,1,1.0,0.0,1.0,0.0,0.5,0.5
    ...

- required columns: ``i, j`` (0-based data rows of ``grains.csv``);
- optional: ``branch_*``, ``normal_*``, ``force_*`` (each group all or none; ``force`` is a
  recorded force that i exerts on j) and ``arm_i``, ``arm_j``. A header alone means no contacts.

The box cannot be a CSV row. It is read from a comment line ``# box: Lx Ly [Lz]`` before the
header of ``grains.csv`` (numbers separated by spaces or commas: d side lengths of an
orthorhombic cell, or the d x d entries of the cell matrix row by row, rows being the cell
vectors; ``# box: none`` means open boundaries), or from the ``box`` argument of
:func:`read_csv`; with neither, the boundaries are open. A ``# metadata: {...}`` line holds the
metadata as one JSON object. Other lines that start with ``#`` are comments, blank lines are
skipped; cells may have surrounding spaces.

Errors are :class:`~fneopt.errors.NetworkError` naming the file, the column and the data row:
the row is 0-based and counts data rows only (header, comments and blank lines excluded), the
same convention as the JSON reader's rows; messages also give the line number in the file.
"""

from __future__ import annotations

import csv
import json
import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from fneopt.errors import NetworkError
from fneopt.io.files import read_text, write_atomic_group
from fneopt.io.json_format import (
    PathLike,
    _DuplicateKeyError,
    _reject_duplicate_keys,
    box_to_list,
    build_network,
    check_metadata,
    jsonable_metadata,
    read_box,
)
from fneopt.network import Network

#: Axis names of vector columns for each supported dimension.
AXES: dict[int, tuple[str, ...]] = {2: ("x", "y"), 3: ("x", "y", "z"), 4: ("x", "y", "z", "w")}

_DIRECTIVE = re.compile(r"^#\s*(box|metadata)\s*:(.*)$", re.IGNORECASE)
_TRUE = {"1", "true"}
_FALSE = {"0", "false"}


def vector_columns(prefix: str, dim: int) -> list[str]:
    """Column names of a vector field, e.g. ``vector_columns("load", 3) == ["load_x", "load_y", "load_z"]``."""
    return [f"{prefix}_{axis}" for axis in AXES[dim]]


# ---------------------------------------------------------------------------------------- reading
@dataclass
class _Table:
    """The parsed text of one CSV file."""

    path: str
    header: list[str]
    rows: list[list[str]]
    lines: list[int]  # 1-based line in the file of each data row
    directives: dict[str, tuple[int, str]]  # "box"/"metadata" -> (line, text after the colon)

    def at(self, row: int) -> str:
        return f"data row {row}, line {self.lines[row]} of the file"

    def column(self, name: str) -> list[str]:
        k = self.header.index(name)
        return [cells[k] for cells in self.rows]


def read_csv(grains_csv: PathLike, contacts_csv: PathLike, box: Any = None) -> Network:
    """Read a network from a ``grains.csv`` / ``contacts.csv`` pair.

    Parameters
    ----------
    grains_csv, contacts_csv
        The two files (see the module documentation for their columns).
    box
        The periodic cell (d side lengths, or a d x d list of cell vectors as rows), when
        ``grains.csv`` has no ``# box:`` line. If both are given they must agree. ``None`` and
        no box line: open boundaries.

    Returns
    -------
    Network
        The validated network; its ``source`` is the grains file name.

    Raises
    ------
    NetworkError
        Naming the file, the column and the data row of the first problem found.
    """
    grains = _read_table(grains_csv, "grains")
    contacts = _read_table(contacts_csv, "contacts")
    if contacts.directives:
        key, (line, _) = next(iter(contacts.directives.items()))
        raise NetworkError(key, f"the '# {key}:' line (line {line}) belongs in the grains file", source=contacts.path)

    dim = _grain_dim(grains)
    axes = AXES[dim]
    load_cols = vector_columns("load", dim)
    _check_columns(grains, required=[*axes, "radius"], optional=["fixed"], groups=[load_cols])
    branch_cols, normal_cols, force_cols = (vector_columns(p, dim) for p in ("branch", "normal", "force"))
    _check_columns(contacts, required=["i", "j"], optional=["arm_i", "arm_j"],
                   groups=[branch_cols, normal_cols, force_cols])

    position = np.column_stack([_floats(grains, a) for a in axes]) if grains.rows else np.zeros((0, dim))
    if position.shape[0] == 0:
        raise NetworkError("grains", "no data rows: a network needs at least one grain", source=grains.path)
    n = position.shape[0]
    optional: dict[str, Any] = {
        "box": _box(grains, box, dim),
        "load": _vector(grains, load_cols),
        "fixed": _bools(grains, "fixed") if "fixed" in grains.header else None,
        "branch": _vector(contacts, branch_cols),
        "normal": _vector(contacts, normal_cols),
        "arm_i": _floats(contacts, "arm_i") if "arm_i" in contacts.header else None,
        "arm_j": _floats(contacts, "arm_j") if "arm_j" in contacts.header else None,
        "recorded_force": _vector(contacts, force_cols),
        "metadata": _metadata(grains),
    }
    ci = _indices(contacts, "i", n, grains.path)
    cj = _indices(contacts, "j", n, grains.path)
    try:
        return build_network(position, _floats(grains, "radius"), ci, cj, source=grains.path, **optional)
    except NetworkError as exc:
        raise _relocate(exc, grains, contacts, dim) from None


def _read_table(path: PathLike, kind: str) -> _Table:
    src = str(path)
    text = read_text(path, expected="a CSV table")
    header: list[str] | None = None
    rows: list[list[str]] = []
    lines: list[int] = []
    directives: dict[str, tuple[int, str]] = {}
    for number, line in enumerate(text.replace("\r\n", "\n").replace("\r", "\n").split("\n"), start=1):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            match = _DIRECTIVE.match(stripped)
            if match:
                key = match.group(1).lower()
                if header is not None:
                    raise NetworkError(key, f"the '# {key}:' line (line {number}) must come before the header",
                                       source=src)
                if key in directives:
                    raise NetworkError(key, f"'# {key}:' given twice (lines {directives[key][0]} and {number})",
                                       source=src)
                directives[key] = (number, match.group(2).strip())
            continue
        if '"' in line:
            try:
                cells = [c.strip() for c in next(csv.reader([line], strict=True))]
            except csv.Error as exc:
                raise NetworkError(kind, f"line {number}: not valid CSV ({exc})", source=src) from None
        else:  # the usual case: no quoting
            cells = [c.strip() for c in line.split(",")]
        if header is None:
            header = cells
            _check_header(header, kind, src)
            continue
        if len(cells) != len(header):
            r = len(rows)
            raise NetworkError(kind, f"has {len(cells)} cells, the header has {len(header)} (data row {r}, "
                               f"line {number} of the file)", row=r, source=src)
        rows.append(cells)
        lines.append(number)
    if header is None:
        raise NetworkError("file", "no header line (the file is empty or holds only comments)", source=src)
    return _Table(src, header, rows, lines, directives)


def _check_header(header: list[str], kind: str, src: str) -> None:
    seen: set[str] = set()
    for k, name in enumerate(header):
        if not name:
            raise NetworkError("header", f"column {k} of the header has no name", source=src)
        if name in seen:
            raise NetworkError(name, "column given twice in the header", source=src)
        seen.add(name)


def _grain_dim(t: _Table) -> int:
    if "x" not in t.header or "y" not in t.header:
        missing = "x" if "x" not in t.header else "y"
        raise NetworkError(missing, f"required column missing (header: {', '.join(t.header)})", source=t.path)
    if "w" in t.header and "z" not in t.header:
        raise NetworkError("w", "column w (4th axis) needs column z", source=t.path)
    return 2 + ("z" in t.header) + ("w" in t.header)


def _check_columns(t: _Table, required: list[str], optional: list[str], groups: list[list[str]]) -> None:
    allowed = [*required, *optional, *(c for g in groups for c in g)]
    for name in t.header:
        if name not in allowed:
            raise NetworkError(name, f"unknown column (allowed here: {', '.join(allowed)})", source=t.path)
    for name in required:
        if name not in t.header:
            raise NetworkError(name, f"required column missing (header: {', '.join(t.header)})", source=t.path)
    for group in groups:
        present = [c for c in group if c in t.header]
        if present and len(present) != len(group):
            missing = next(c for c in group if c not in t.header)
            raise NetworkError(missing, f"column missing: give all of {', '.join(group)} or none", source=t.path)


def _floats(t: _Table, name: str) -> np.ndarray:
    cells = t.column(name)
    try:  # fast path; the loop below names the first bad cell
        out = np.array(cells, dtype=float).reshape(len(cells))
        if np.isfinite(out).all():
            return out
    except (ValueError, OverflowError):
        pass
    out = np.empty(len(t.rows))
    for r, cell in enumerate(cells):
        try:
            x = float(cell)
        except ValueError:
            what = "an empty cell" if not cell else repr(cell)
            raise NetworkError(name, f"expected a number, got {what} ({t.at(r)})", row=r, source=t.path) from None
        if not math.isfinite(x):
            word = "NaN" if math.isnan(x) else "Infinity"
            raise NetworkError(name, f"{word} ({cell!r}) is not allowed: numbers must be finite ({t.at(r)})",
                               row=r, source=t.path)
        out[r] = x
    return out


def _vector(t: _Table, columns: list[str]) -> np.ndarray | None:
    if columns[0] not in t.header:
        return None
    if not t.rows:
        return np.zeros((0, len(columns)))
    return np.column_stack([_floats(t, c) for c in columns])


def _indices(t: _Table, name: str, n_grains: int, grains_path: str) -> np.ndarray:
    out = np.empty(len(t.rows), dtype=np.int64)
    for r, cell in enumerate(t.column(name)):
        try:
            k = int(cell)
        except ValueError:
            try:
                x = float(cell)
            except ValueError:
                x = math.nan
            if not (math.isfinite(x) and x.is_integer()):
                what = "an empty cell" if not cell else repr(cell)
                raise NetworkError(name, f"expected an integer grain index, got {what} ({t.at(r)})", row=r,
                                   source=t.path) from None
            k = int(x)
        if not 0 <= k < n_grains:
            raise NetworkError(name, f"grain index {k} out of range 0..{n_grains - 1} (the data rows of "
                               f"{grains_path}) ({t.at(r)})", row=r, source=t.path)
        out[r] = k
    return out


def _bools(t: _Table, name: str) -> np.ndarray:
    out = np.empty(len(t.rows), dtype=bool)
    for r, cell in enumerate(t.column(name)):
        word = cell.lower()
        if word in _TRUE:
            out[r] = True
        elif word in _FALSE:
            out[r] = False
        else:
            what = "an empty cell" if not cell else repr(cell)
            raise NetworkError(name, f"expected 0/1 or true/false, got {what} ({t.at(r)})", row=r, source=t.path)
    return out


def _box(t: _Table, given: Any, dim: int) -> np.ndarray | None:
    from_arg = None
    if given is not None:
        from_arg = read_box(given, dim, "box argument")
    if "box" not in t.directives:
        return from_arg
    line, text = t.directives["box"]
    if text.lower() in ("none", "null", "open"):
        from_file = None
    else:
        parts = [p for p in re.split(r"[\s,]+", text) if p]
        try:
            values = np.array([float(p) for p in parts])
        except ValueError:
            raise NetworkError("box", f"line {line}: expected numbers or 'none', got {text!r}", source=t.path) from None
        if values.shape == (dim,):
            from_file = values
        elif values.shape == (dim * dim,):
            from_file = values.reshape(dim, dim)
        else:
            raise NetworkError("box", f"line {line}: expected {dim} side lengths or {dim * dim} cell-matrix entries "
                               f"(dim = {dim}), got {len(parts)} numbers", source=t.path)
        if not np.isfinite(values).all():
            raise NetworkError("box", f"line {line}: the box must be finite, got {text!r}", source=t.path)
    if given is not None:
        same = (from_file is None and from_arg is None) or (
            from_file is not None and from_arg is not None and np.array_equal(_cell(from_file), _cell(from_arg)))
        if not same:
            raise NetworkError("box", f"the box argument {np.asarray(given).tolist()} contradicts the "
                               f"'# box: {text}' line (line {line})", source=t.path)
    return from_file


def _cell(box: np.ndarray) -> np.ndarray:
    return np.diag(box) if box.ndim == 1 else box


def _metadata(t: _Table) -> dict[str, Any]:
    if "metadata" not in t.directives:
        return {}
    line, text = t.directives["metadata"]
    try:
        obj = json.loads(text, object_pairs_hook=_reject_duplicate_keys)
    except _DuplicateKeyError as exc:
        raise NetworkError("metadata", f"line {line}: key {exc.key!r} given twice", source=t.path) from None
    except (ValueError, RecursionError) as exc:  # JSONDecodeError, an integer beyond the digit limit
        raise NetworkError("metadata", f"line {line}: not valid JSON ({exc})", source=t.path) from None
    return check_metadata(obj, t.path)


_CONTACT_FIELDS = {"contacts.i": "i", "contacts.j": "j", "contacts": "i,j", "contacts.arm_i": "arm_i",
                   "contacts.arm_j": "arm_j"}


def _relocate(exc: NetworkError, grains: _Table, contacts: _Table, dim: int) -> NetworkError:
    """Re-address an error of Network.from_arrays to the CSV file, column and line at fault."""
    field = exc.field
    if field.startswith("contacts"):
        table = contacts
        if field in _CONTACT_FIELDS:
            column = _CONTACT_FIELDS[field]
        else:  # contacts.branch / contacts.normal / contacts.force
            prefix = field.split(".", 1)[1]
            if prefix == "branch" and "branch_x" not in contacts.header:
                column = "i,j (branch from the positions)"
            else:
                column = ",".join(vector_columns(prefix, dim))
    elif field == "box":
        table, column = grains, "box"
    else:
        table = grains
        name = field.split(".", 1)[-1]
        column = {"position": ",".join(AXES[dim]), "load": ",".join(vector_columns("load", dim))}.get(name, name)
    detail = exc.detail
    if exc.row is not None and 0 <= exc.row < len(table.rows):
        detail = f"{detail} ({table.at(exc.row)})"
    return NetworkError(column, detail, row=exc.row, source=table.path)


# ---------------------------------------------------------------------------------------- writing
def write_csv(net: Network, grains_csv: PathLike, contacts_csv: PathLike, box: bool = True) -> None:
    """Write a network as a ``grains.csv`` / ``contacts.csv`` pair, every field included.

    Floats are written with ``repr`` (shortest text that round-trips), so :func:`read_csv`
    reproduces the arrays exactly.

    Parameters
    ----------
    net
        The network; its dimension must be 2, 3 or 4.
    grains_csv, contacts_csv
        The files to (over)write; their folders must exist.
    box
        Write the ``# box:`` line (``# box: none`` for open boundaries) and, if the network has
        metadata, the ``# metadata:`` line before the header of ``grains.csv``. ``False`` writes
        plain CSV for tools that do not skip comments; :func:`read_csv` then needs the box.

    Raises
    ------
    NetworkError
        If the dimension has no CSV column names (field ``"dim"``), the metadata is not JSON, or
        a file cannot be written (field ``"file"``).
    """
    if net.dim not in AXES:
        raise NetworkError("dim", f"CSV columns are defined for d = 2, 3, 4, not d = {net.dim}: use JSON",
                           source=str(grains_csv))
    d = net.dim
    g_lines = []
    if box:
        cell = box_to_list(net.box)
        flat = [] if cell is None else np.ravel(cell).tolist()
        g_lines.append("# box: " + (" ".join(_num(v) for v in flat) if flat else "none"))
        meta = jsonable_metadata(net.metadata, net.source)
        if meta:
            g_lines.append("# metadata: " + json.dumps(meta, allow_nan=False, ensure_ascii=False))
    g_lines.append(",".join([*AXES[d], "radius", *vector_columns("load", d), "fixed"]))
    for k in range(net.n_grains):
        cells = [*map(_num, net.position[k]), _num(net.radius[k]), *map(_num, net.load[k]), str(int(net.fixed[k]))]
        g_lines.append(",".join(cells))

    header = ["i", "j", *vector_columns("branch", d), *vector_columns("normal", d), "arm_i", "arm_j"]
    if net.recorded_force is not None:
        header += vector_columns("force", d)
    c_lines = [",".join(header)]
    for c in range(net.n_contacts):
        cells = [str(int(net.i[c])), str(int(net.j[c])), *map(_num, net.branch[c]), *map(_num, net.normal[c]),
                 _num(net.arm_i[c]), _num(net.arm_j[c])]
        if net.recorded_force is not None:
            cells += map(_num, net.recorded_force[c])
        c_lines.append(",".join(cells))

    # both files written beside their targets first: a failed write leaves the old pair whole
    try:
        write_atomic_group([(grains_csv, ("\n".join(g_lines) + "\n").encode("utf-8")),
                            (contacts_csv, ("\n".join(c_lines) + "\n").encode("utf-8"))])
    except OSError as exc:
        where = exc.filename if isinstance(exc.filename, str) else f"{grains_csv}, {contacts_csv}"
        raise NetworkError("file", f"cannot write: {exc.strerror or exc}", source=str(where)) from None


def _num(x: Any) -> str:
    return repr(float(x))
