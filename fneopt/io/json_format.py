"""Reader and writer of the JSON network format ``fneopt-network/1`` (docs/file-format.md).

A document looks like this (``#`` comments are not part of the format)::

    {"format": "fneopt-network/1", "dim": 2,
     "box": [Lx, Ly] | null,                # periodic orthorhombic cell, or null: open boundaries;
                                            # also [[ax, ay], [bx, by]]: cell vectors as rows
     "grains": {"position": [[x, y], ...],  # required, N rows of dim numbers
                "radius": [r, ...],         # required, N positive numbers
                "load": [[fx, fy], ...],    # optional external force per grain, default 0
                "fixed": [false, ...]},     # optional supports (true/false or 1/0), default false
     "contacts": {"i": [...], "j": [...],   # required, M grain indices (0-based rows of grains)
                  "branch": [[dx, dy], ...],# optional, default x_j - x_i (minimum image)
                  "normal": [[nx, ny], ...],# optional unit vectors from i to j, default branch/|branch|
                  "arm_i": [...],           # optional lever arms, default the radii
                  "arm_j": [...],
                  "force": [[fx, fy], ...]},# optional recorded force that i exerts on j (DEM)
     "metadata": {...}}                     # optional free-form object (scene parameters)

Required: ``format``, ``dim``, ``box`` (``null`` for open boundaries: leaving it out is an error,
so a periodic packing cannot silently become an open one), ``grains.position``,
``grains.radius``, ``contacts.i`` and ``contacts.j``. Every key is checked: an unknown key (a
typo such as ``"raduis"``) is an error, and so are a key given twice in one object and the
non-standard tokens ``NaN``/``Infinity`` that Python's ``json`` module would otherwise accept.
Every problem raises :class:`~fneopt.errors.NetworkError` naming the file, the field and, where
one row is at fault, the row (0-based, in input order).

:func:`write_json` writes every field (branch, normal, arms, load, fixed included) with the
shortest float representation that round-trips, so ``read_json(write_json(net))`` reproduces
every array of ``net`` exactly. Grain and contact ids are not stored: a pruned network is
renumbered 0..N-1 when written.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fneopt.errors import NetworkError
from fneopt.io.files import read_text, write_atomic
from fneopt.network import Network

#: The value of the ``"format"`` key this module reads and writes.
FORMAT = "fneopt-network/1"

TOP_KEYS = ("format", "dim", "box", "grains", "contacts", "metadata")
GRAIN_KEYS = ("position", "radius", "load", "fixed")
CONTACT_KEYS = ("i", "j", "branch", "normal", "arm_i", "arm_j", "force")
_REQUIRED = {"top": ("format", "dim", "box", "grains", "contacts"), "grains": ("position", "radius"),
             "contacts": ("i", "j")}

PathLike = str | os.PathLike[str]

# Normals whose length is within this many ulps of 1 are kept bit for bit (see _build_network).
_UNIT_ULPS = 4


# ---------------------------------------------------------------------------------------- reading
def read_json(path: PathLike) -> Network:
    """Read a network from a ``fneopt-network/1`` JSON file.

    Parameters
    ----------
    path
        The file to read.

    Returns
    -------
    Network
        The validated network; its ``source`` is ``str(path)``.

    Raises
    ------
    NetworkError
        If the file is missing or unreadable (field ``"file"``), is not valid JSON (with the
        line and column), or does not describe a valid network (naming the field and row).
    """
    src = str(path)
    text = read_text(path, expected="a JSON network file")
    try:
        obj = json.loads(text, object_pairs_hook=_reject_duplicate_keys)
    except _DuplicateKeyError as exc:
        raise NetworkError(exc.key, "key given twice in the same JSON object", source=src) from None
    except json.JSONDecodeError as exc:
        raise NetworkError("file", f"not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}",
                           source=src) from None
    except RecursionError:
        raise NetworkError("file", "not valid JSON for this reader: nested too deeply", source=src) from None
    except ValueError as exc:  # e.g. an integer literal beyond Python's digit limit
        raise NetworkError("file", f"not valid JSON: {exc}", source=src) from None
    return network_from_dict(obj, source=src)


def network_from_dict(obj: Any, source: str | None = None) -> Network:
    """Build a network from a parsed ``fneopt-network/1`` document.

    Parameters
    ----------
    obj
        The document, as returned by ``json.load`` (lists may also be numpy arrays).
    source
        Where the document came from, for error messages and ``Network.source``.

    Returns
    -------
    Network
        The validated network.

    Raises
    ------
    NetworkError
        For a malformed document: unknown or missing keys, a wrong ``"format"``, values of the
        wrong type or shape, non-finite numbers, and every problem :meth:`Network.from_arrays`
        detects (indices out of range, self or duplicate contacts, non-positive radii, zero
        branch vectors, normals that are not unit vectors).
    """
    src = source
    doc = _mapping(obj, "document", src, what="the top level")
    _check_keys(doc, "", TOP_KEYS, _REQUIRED["top"], src)

    fmt = doc["format"]
    if fmt != FORMAT:
        raise NetworkError("format", f"unsupported format {_describe(fmt)}: this reader reads {FORMAT!r}", source=src)

    dim = doc["dim"]
    if not isinstance(dim, (int, np.integer)) or isinstance(dim, (bool, np.bool_)):
        raise NetworkError("dim", f"expected an integer >= 2, got {_describe(dim)}", source=src)
    dim = int(dim)
    if dim < 2:
        raise NetworkError("dim", f"expected an integer >= 2, got {dim}", source=src)

    grains = _mapping(doc["grains"], "grains", src)
    _check_keys(grains, "grains.", GRAIN_KEYS, _REQUIRED["grains"], src)
    contacts = _mapping(doc["contacts"], "contacts", src)
    _check_keys(contacts, "contacts.", CONTACT_KEYS, _REQUIRED["contacts"], src)

    position = real_matrix(grains["position"], "grains.position", src, dim)
    n = position.shape[0]
    if n == 0:
        raise NetworkError("grains.position", "a network needs at least one grain", source=src)
    box = None if doc["box"] is None else read_box(doc["box"], dim, src)
    radius = real_vector(grains["radius"], "grains.radius", src, length=n, what="one radius per grain")
    load = _optional(grains, "load", lambda v: real_matrix(v, "grains.load", src, dim, rows=n))
    fixed = _optional(grains, "fixed", lambda v: bool_vector(v, "grains.fixed", src, length=n))

    ci = index_vector(contacts["i"], "contacts.i", src, n)
    m = ci.shape[0]
    cj = index_vector(contacts["j"], "contacts.j", src, n, length=m)
    per_contact = "one per contact"
    branch = _optional(contacts, "branch", lambda v: real_matrix(v, "contacts.branch", src, dim, rows=m))
    normal = _optional(contacts, "normal", lambda v: real_matrix(v, "contacts.normal", src, dim, rows=m))
    arm_i = _optional(contacts, "arm_i", lambda v: real_vector(v, "contacts.arm_i", src, length=m, what=per_contact))
    arm_j = _optional(contacts, "arm_j", lambda v: real_vector(v, "contacts.arm_j", src, length=m, what=per_contact))
    force = _optional(contacts, "force", lambda v: real_matrix(v, "contacts.force", src, dim, rows=m))

    metadata = check_metadata(doc.get("metadata", {}), src)
    return build_network(position, radius, ci, cj, box=box, load=load, fixed=fixed, branch=branch,
                         normal=normal, arm_i=arm_i, arm_j=arm_j, recorded_force=force, source=src,
                         metadata=metadata)


# ---------------------------------------------------------------------------------------- writing
def network_to_dict(net: Network) -> dict[str, Any]:
    """The ``fneopt-network/1`` document of a network, made of plain Python values.

    Every field is included (``load``, ``fixed``, ``branch``, ``normal``, ``arm_i``, ``arm_j``,
    ``metadata``; ``force`` when the network has a recorded force), so that
    ``network_from_dict(network_to_dict(net))`` reproduces the arrays exactly.

    Raises
    ------
    NetworkError
        If the metadata cannot be represented in JSON (field ``"metadata"``).
    """
    contacts: dict[str, Any] = {
        "i": net.i.tolist(),
        "j": net.j.tolist(),
        "branch": net.branch.tolist(),
        "normal": net.normal.tolist(),
        "arm_i": net.arm_i.tolist(),
        "arm_j": net.arm_j.tolist(),
    }
    if net.recorded_force is not None:
        contacts["force"] = net.recorded_force.tolist()
    return {
        "format": FORMAT,
        "dim": int(net.dim),
        "box": box_to_list(net.box),
        "grains": {
            "position": net.position.tolist(),
            "radius": net.radius.tolist(),
            "load": net.load.tolist(),
            "fixed": [bool(f) for f in net.fixed],
        },
        "contacts": contacts,
        "metadata": jsonable_metadata(net.metadata, net.source),
    }


def write_json(net: Network, path: PathLike) -> None:
    """Write a network as a ``fneopt-network/1`` JSON file (one grain or contact per line).

    Parameters
    ----------
    net
        The network to write.
    path
        The file to (over)write; its folder must exist.

    Raises
    ------
    NetworkError
        If the metadata is not representable in JSON, or the file cannot be written
        (field ``"file"``).
    """
    text = dumps_document(network_to_dict(net))
    try:
        write_atomic(Path(path), text.encode("utf-8"))  # a failed write leaves the old file whole
    except OSError as exc:
        raise NetworkError("file", f"cannot write: {exc.strerror or exc}", source=str(path)) from None


def dumps_document(doc: Mapping[str, Any]) -> str:
    """Serialise a document readably: one key per line, one matrix row per line.

    Floats use ``repr`` (via :func:`json.dumps`), the shortest text that round-trips exactly.
    """
    out = ["{"]
    items = list(doc.items())
    for k, (key, value) in enumerate(items):
        comma = "," if k < len(items) - 1 else ""
        if key in ("grains", "contacts") and isinstance(value, Mapping):
            out.append(f"  {json.dumps(key)}: {{")
            fields = list(value.items())
            for f, (name, column) in enumerate(fields):
                inner_comma = "," if f < len(fields) - 1 else ""
                out.append(f"    {json.dumps(name)}: {_dump_array(column, '      ')}{inner_comma}")
            out.append(f"  }}{comma}")
        else:
            out.append(f"  {json.dumps(key)}: {_dumps(value)}{comma}")
    out.append("}")
    return "\n".join(out) + "\n"


def _dump_array(value: Any, indent: str) -> str:
    if isinstance(value, list) and value and all(isinstance(row, list) for row in value):
        rows = f",\n{indent}".join(_dump_row(row) for row in value)
        return f"[\n{indent}{rows}\n{indent[:-2]}]"
    return _dumps(value)


def _dump_row(row: list[Any]) -> str:
    # json.dumps writes a float as repr(float) too; this shortcut only skips its overhead
    if all(type(v) is float and math.isfinite(v) for v in row):
        return "[" + ", ".join(map(repr, row)) + "]"
    return _dumps(row)


def _dumps(value: Any) -> str:
    return json.dumps(value, allow_nan=False, ensure_ascii=False)


# ---------------------------------------------------------------------------------------- shared helpers
def build_network(position: np.ndarray, radius: np.ndarray, i: np.ndarray, j: np.ndarray, *,
                  source: str | None, **optional: Any) -> Network:
    """Call :meth:`Network.from_arrays` on pre-validated arrays; make file round trips exact.

    ``from_arrays`` divides given normals by their length, which changes the last bit of about
    a third of the rows that are already unit vectors, so a written-and-read network would not
    reproduce its normals exactly. Given normals whose length is within a few ulps of 1 are
    therefore kept as given (the others stay normalised by ``from_arrays``).
    """
    with np.errstate(over="ignore", invalid="ignore"):
        net = Network.from_arrays(position, radius, i, j, source=source, **optional)
        length = np.linalg.norm(net.branch, axis=1)
    bad = np.flatnonzero(~np.isfinite(length) | ~np.isfinite(net.normal).all(axis=1))
    if bad.size:
        raise NetworkError("contacts.branch", "branch vector too long (its length overflows)", row=int(bad[0]),
                           source=source)
    given = optional.get("normal")
    if given is not None and len(given):
        given = np.asarray(given, dtype=float)
        unit = np.abs(np.linalg.norm(given, axis=1) - 1.0) <= _UNIT_ULPS * np.finfo(float).eps
        if unit.any():
            normal = np.where(unit[:, None], given, net.normal)
            normal.setflags(write=False)
            net = dataclasses.replace(net, normal=normal)
    return net


def read_box(value: Any, dim: int, source: str | None) -> np.ndarray:
    """Check a box: ``dim`` side lengths, or a ``dim`` x ``dim`` list of cell vectors (rows).

    Returns the side lengths (shape (dim,)) or the cell matrix (shape (dim, dim)) as given;
    :meth:`Network.from_arrays` checks positivity and handedness.
    """
    data = _sequence(value, "box", source, what=f"{dim} side lengths, a {dim} x {dim} list of cell vectors, or null")
    if any(isinstance(row, (list, tuple, np.ndarray)) for row in data):
        return real_matrix(data, "box", source, dim, rows=dim)
    return real_vector(data, "box", source, length=dim,
                       what=f"dim = {dim} side lengths, a {dim} x {dim} list of cell vectors, or null for open")


def box_to_list(box: np.ndarray | None) -> list[float] | list[list[float]] | None:
    """The JSON form of a network's cell: side lengths if orthorhombic, else the rows of the matrix."""
    if box is None:
        return None
    if np.array_equal(box, np.diag(np.diag(box))):
        return np.diag(box).tolist()
    return box.tolist()


def real_matrix(value: Any, field: str, source: str | None, cols: int, rows: int | None = None) -> np.ndarray:
    """Check a list of rows of ``cols`` finite numbers and return it as a float array (rows, cols)."""
    data = _sequence(value, field, source, what=f"a list of rows of {cols} numbers")
    if rows is not None and len(data) != rows:
        raise NetworkError(field, f"expected {rows} rows (one per {_owner(field)}), got {len(data)}", source=source)
    fast = _fast_floats(data, cols)
    if fast is not None:
        return fast
    for r, row in enumerate(data):
        if isinstance(row, np.ndarray):
            row = row.tolist()
        if not isinstance(row, (list, tuple)):
            raise NetworkError(field, f"expected a row of {cols} numbers, got {_describe(row)}", row=r, source=source)
        if len(row) != cols:
            raise NetworkError(field, f"expected {cols} numbers (dim = {cols}), got {len(row)}", row=r, source=source)
        for c, v in enumerate(row):
            _check_real(v, field, r, source, column=c)
    return np.array([list(row) for row in data], dtype=float).reshape(len(data), cols)


def real_vector(value: Any, field: str, source: str | None, length: int | None = None, what: str = "") -> np.ndarray:
    """Check a flat list of finite numbers and return it as a float array."""
    data = _sequence(value, field, source, what="a list of numbers")
    if length is not None and len(data) != length:
        hint = f" ({what})" if what else ""
        raise NetworkError(field, f"expected {length} numbers{hint}, got {len(data)}", source=source)
    fast = _fast_floats(data, None)
    if fast is not None:
        return fast
    for r, v in enumerate(data):
        _check_real(v, field, r, source)
    return np.array(list(data), dtype=float).reshape(len(data))


def index_vector(value: Any, field: str, source: str | None, n_grains: int, length: int | None = None) -> np.ndarray:
    """Check a flat list of grain indices in 0..n_grains-1 and return it as an int64 array."""
    data = _sequence(value, field, source, what="a list of grain indices")
    if length is not None and len(data) != length:
        raise NetworkError(field, f"expected {length} grain indices (as many as contacts.i), got {len(data)}",
                           source=source)
    if {type(v) for v in data} <= {int}:  # fast path: plain JSON integers
        try:
            out = np.array(data, dtype=np.int64).reshape(len(data))
        except OverflowError:
            pass
        else:
            if not len(out) or (out.min() >= 0 and out.max() < n_grains):
                return out
    out = np.empty(len(data), dtype=np.int64)
    for r, v in enumerate(data):
        if not _is_integer(v):
            raise NetworkError(field, f"expected an integer grain index, got {_describe(v)}", row=r, source=source)
        k = int(v)
        if not 0 <= k < n_grains:
            raise NetworkError(field, f"grain index {k} out of range 0..{n_grains - 1}", row=r, source=source)
        out[r] = k
    return out


def bool_vector(value: Any, field: str, source: str | None, length: int) -> np.ndarray:
    """Check a flat list of true/false (or 1/0) and return it as a bool array."""
    data = _sequence(value, field, source, what="a list of true/false")
    if len(data) != length:
        raise NetworkError(field, f"expected {length} values (one per grain), got {len(data)}", source=source)
    out = np.empty(len(data), dtype=bool)
    for r, v in enumerate(data):
        if isinstance(v, (bool, np.bool_)) or (_is_integer(v) and not isinstance(v, float) and int(v) in (0, 1)):
            out[r] = bool(v)
        else:
            raise NetworkError(field, f"expected true or false, got {_describe(v)}", row=r, source=source)
    return out


def check_metadata(value: Any, source: str | None) -> dict[str, Any]:
    """Check that metadata read from a file is a JSON object of finite values; return a copy."""
    meta = _mapping(value, "metadata", source)
    _walk_json(meta, source)
    return dict(meta)


def jsonable_metadata(metadata: Mapping[str, Any], source: str | None = None) -> dict[str, Any]:
    """Metadata as plain JSON values (numpy scalars and arrays, tuples converted).

    Raises
    ------
    NetworkError
        For values JSON cannot hold: other objects, non-string keys, NaN or infinities.
    """

    def convert(v: Any, where: str) -> Any:
        if isinstance(v, np.ndarray):
            v = v.tolist()
        elif isinstance(v, np.generic):
            v = v.item()
        if v is None or isinstance(v, (bool, str, int)):
            return v
        if isinstance(v, float):
            if not math.isfinite(v):
                raise NetworkError("metadata", f"{where}: {_describe(v)} cannot be written to JSON", source=source)
            return v
        if isinstance(v, Mapping):
            out = {}
            for k, item in v.items():
                if not isinstance(k, str):
                    raise NetworkError("metadata", f"{where}: key {k!r} is not a string", source=source)
                out[k] = convert(item, f"{where}.{k}")
            return out
        if isinstance(v, (list, tuple)):
            return [convert(item, f"{where}[{n}]") for n, item in enumerate(v)]
        raise NetworkError("metadata", f"{where}: a {type(v).__name__} cannot be written to JSON", source=source)

    if not isinstance(metadata, Mapping):
        raise NetworkError("metadata", f"expected a mapping, got {type(metadata).__name__}", source=source)
    try:
        return convert(metadata, "metadata")
    except RecursionError:
        raise NetworkError("metadata", "nested too deeply to write", source=source) from None


# ---------------------------------------------------------------------------------------- internals
class _DuplicateKeyError(Exception):
    def __init__(self, key: str):
        self.key = key


def _reject_duplicate_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKeyError(key)
        out[key] = value
    return out


def _check_keys(obj: Mapping[str, Any], prefix: str, allowed: Sequence[str], required: Sequence[str],
                source: str | None) -> None:
    for key in obj:
        if key not in allowed:
            where = prefix.rstrip(".") or "the top level"
            raise NetworkError(f"{prefix}{key}", f"unknown key in {where} (allowed: {', '.join(allowed)})",
                               source=source)
    for key in required:
        if key not in obj:
            hint = " (a list, or null for open boundaries)" if key == "box" else ""
            raise NetworkError(f"{prefix}{key}", f"required field missing{hint}", source=source)


def _mapping(value: Any, field: str, source: str | None, what: str | None = None) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        where = what or field
        raise NetworkError(field, f"expected a JSON object at {where}, got {_describe(value)}", source=source)
    for key in value:
        if not isinstance(key, str):
            raise NetworkError(field, f"keys must be strings, got {key!r}", source=source)
    return value


def _sequence(value: Any, field: str, source: str | None, what: str) -> Sequence[Any]:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)):
        raise NetworkError(field, f"expected {what}, got {_describe(value)}", source=source)
    return value


def _optional(obj: Mapping[str, Any], key: str, convert: Any) -> Any:
    return convert(obj[key]) if key in obj else None


def _fast_floats(data: Sequence[Any], cols: int | None) -> np.ndarray | None:
    """The float array of well-formed plain JSON numbers, or None (then the slow path names the problem).

    ``cols`` is the row length of a matrix, ``None`` for a flat list.
    """
    if cols is None:
        items = data
    else:
        if {type(row) for row in data} - {list} or {len(row) for row in data} - {cols}:
            return None
        items = [v for row in data for v in row]
    if {type(v) for v in items} - {float, int}:
        return None
    try:
        arr = np.array(items, dtype=float)
    except OverflowError:
        return None
    if not np.isfinite(arr).all():
        return None
    return arr.reshape(len(data)) if cols is None else arr.reshape(len(data), cols)


def _is_real(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _is_integer(v: Any) -> bool:
    if not _is_real(v):
        return False
    if isinstance(v, (float, np.floating)):
        return math.isfinite(v) and float(v).is_integer()
    return True


def _check_real(v: Any, field: str, row: int, source: str | None, column: int | None = None) -> None:
    at = "" if column is None else f" in column {column}"
    if not _is_real(v):
        raise NetworkError(field, f"expected a number{at}, got {_describe(v)}", row=row, source=source)
    try:
        x = float(v)
    except OverflowError:
        raise NetworkError(field, f"number{at} too large for a float", row=row, source=source) from None
    if not math.isfinite(x):
        raise NetworkError(field, f"{_describe(x)}{at} is not allowed: numbers must be finite", row=row,
                           source=source)


def _walk_json(root: Any, source: str | None) -> None:
    """Reject non-finite floats anywhere in metadata (iteratively: no recursion limit)."""
    stack = [("metadata", root)]
    while stack:
        where, v = stack.pop()
        if isinstance(v, float) and not math.isfinite(v):
            raise NetworkError("metadata", f"{where}: {_describe(v)} is not allowed (not standard JSON)",
                               source=source)
        if isinstance(v, Mapping):
            stack.extend((f"{where}.{k}", item) for k, item in v.items())
        elif isinstance(v, list):
            stack.extend((f"{where}[{n}]", item) for n, item in enumerate(v))


def _describe(v: Any) -> str:
    """Name a JSON value the way a user wrote it."""
    if v is None:
        return "null"
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)) and not math.isfinite(v):
        return "NaN" if math.isnan(v) else ("Infinity" if v > 0 else "-Infinity")
    if isinstance(v, str):
        text = v if len(v) <= 40 else v[:37] + "..."
        return f"the string {text!r}"
    if isinstance(v, (list, tuple)):
        return f"a list of {len(v)} items"
    if isinstance(v, Mapping):
        return "an object"
    if _is_real(v):
        return repr(v.item() if isinstance(v, np.generic) else v)
    return f"a {type(v).__name__}"


def _owner(field: str) -> str:
    return "contact" if field.startswith("contacts") else "grain"
