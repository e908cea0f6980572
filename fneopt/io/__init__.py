"""Reading and writing contact networks.

Formats:

- JSON ``fneopt-network/1`` (:mod:`fneopt.io.json_format`), the native format: one ``.json`` file;
- a CSV pair ``grains.csv`` + ``contacts.csv`` (:mod:`fneopt.io.csv_format`) with the same
  fields flattened into columns.

:func:`load_network` and :func:`save_network` pick the format from the path:

- ``*.json``: JSON;
- a folder: ``grains.csv`` and ``contacts.csv`` inside it;
- ``[prefix]grains.csv`` (or ``[prefix]contacts.csv``): that file and its partner
  ``[prefix]contacts.csv`` (``[prefix]grains.csv``) in the same folder, e.g. ``tri_grains.csv``
  with ``tri_contacts.csv``.

Every problem with the input is a :class:`~fneopt.errors.NetworkError`.
"""

from __future__ import annotations

from pathlib import Path

from fneopt.errors import NetworkError
from fneopt.io.csv_format import read_csv, write_csv
from fneopt.io.files import atomic_open, write_atomic
from fneopt.io.json_format import FORMAT, PathLike, network_from_dict, network_to_dict, read_json, write_json
from fneopt.network import Network

__all__ = [
    "FORMAT",
    "atomic_open",
    "load_network",
    "network_from_dict",
    "network_to_dict",
    "read_csv",
    "read_json",
    "save_network",
    "write_atomic",
    "write_csv",
    "write_json",
]

_GRAINS = "grains.csv"
_CONTACTS = "contacts.csv"
_KINDS = "expected a .json file, a folder holding grains.csv and contacts.csv, or a grains.csv path"


def _csv_pair(path: Path) -> tuple[Path, Path] | None:
    """The (grains, contacts) pair a path names, or None if it names no CSV pair."""
    name = path.name.lower()
    if name.endswith(_GRAINS):
        prefix = path.name[: len(path.name) - len(_GRAINS)]
        return path, path.with_name(prefix + _CONTACTS)
    if name.endswith(_CONTACTS):
        prefix = path.name[: len(path.name) - len(_CONTACTS)]
        return path.with_name(prefix + _GRAINS), path
    return None


def load_network(path: PathLike) -> Network:
    """Read a network, choosing the format from the path (see the module documentation).

    Parameters
    ----------
    path
        A ``.json`` file, a folder with ``grains.csv`` and ``contacts.csv``, or a
        ``[prefix]grains.csv`` path.

    Returns
    -------
    Network
        The validated network, contact ids in file order.

    Raises
    ------
    NetworkError
        If the path is missing or of an unknown kind (field ``"file"``), or the data is invalid.
    """
    p = Path(path)
    if p.is_dir():
        return read_csv(p / _GRAINS, p / _CONTACTS)
    if p.suffix.lower() == ".json":
        return read_json(p)
    pair = _csv_pair(p)
    if pair is not None:
        return read_csv(*pair)
    if not p.exists():
        raise NetworkError("file", "no such file or folder", source=str(p))
    if p.suffix.lower() == ".csv":
        raise NetworkError("file", f"a CSV network is a pair grains.csv + contacts.csv: {_KINDS}", source=str(p))
    raise NetworkError("file", f"unknown network file type {p.suffix or '(no extension)'!r}: {_KINDS}",
                       source=str(p))


def save_network(net: Network, path: PathLike) -> None:
    """Write a network, choosing the format from the path like :func:`load_network`.

    A path without extension (or an existing folder) is a folder: it is created if needed and
    receives ``grains.csv`` and ``contacts.csv``.

    Returns
    -------
    None
        The file (or the CSV pair in a folder) is written.

    Raises
    ------
    NetworkError
        If the path is of an unknown kind or the files cannot be written (field ``"file"``).
    """
    p = Path(path)
    if p.suffix.lower() == ".json" and not p.is_dir():
        write_json(net, p)
        return
    pair = _csv_pair(p)
    if pair is not None and not p.is_dir():
        write_csv(net, *pair)
        return
    if p.is_dir() or not p.suffix:
        try:
            p.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise NetworkError("file", f"cannot create the folder: {exc.strerror or exc}", source=str(p)) from None
        write_csv(net, p / _GRAINS, p / _CONTACTS)
        return
    raise NetworkError("file", f"unknown network file type {p.suffix!r}: {_KINDS}", source=str(p))
