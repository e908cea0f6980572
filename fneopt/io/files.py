"""Reading a network file's text, with one set of error messages for every reader; atomic writes."""

from __future__ import annotations

import os
import uuid
from pathlib import Path

from fneopt.errors import NetworkError


def read_text(path: Path | str, *, expected: str = "a file", strict_utf8: bool = True) -> str:
    """The file's text; OS and decoding failures become a :class:`NetworkError` on field ``file``.

    Parameters
    ----------
    path
        The file.
    expected
        What the reader wanted, for the message when ``path`` is a folder (``a LAMMPS dump file``).
    strict_utf8
        Refuse bytes that are not UTF-8 (naming the offset); ``False`` replaces them, for
        formats whose free-text headers may hold other encodings (a bad number still fails
        where it is parsed).
    """
    src = str(path)
    try:
        raw = Path(path).read_bytes()
    except FileNotFoundError:
        raise NetworkError("file", "file not found", source=src) from None
    except IsADirectoryError:
        raise NetworkError("file", f"is a folder, expected {expected}", source=src) from None
    except OSError as exc:
        raise NetworkError("file", f"cannot read: {exc.strerror or exc}", source=src) from None
    try:
        return raw.decode("utf-8-sig", errors="strict" if strict_utf8 else "replace")
    except UnicodeDecodeError as exc:
        raise NetworkError("file", f"not UTF-8 text (bad byte at offset {exc.start})", source=src) from None


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old file or the whole new one (a unique
    temporary name in the same folder, flushed to disk, then renamed over ``path``)."""
    tmp = path.parent / f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
