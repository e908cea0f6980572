"""Reading a network file's text, with one set of error messages for every reader; atomic writes."""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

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


def _temporary_beside(path: Path) -> Path:
    """A unique hidden name in ``path``'s folder (same file system, so the rename is atomic)."""
    return path.parent / f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"


@contextmanager
def atomic_open(path: Path | str, mode: str = "wb") -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path``; when the block ends without error, rename it over ``path``.

    Readers see the old file or the whole new one, never a part: a write that fails (disk full,
    a file-size limit, an exception while serialising) leaves ``path`` as it was and removes the
    temporary file. The data is flushed to disk before the rename.

    Parameters
    ----------
    path
        The file to (over)write; its folder must exist.
    mode
        ``"wb"`` (default; e.g. ``np.savez(fh, ...)``, which writes to the handle without adding
        ``.npz``) or ``"w"`` (UTF-8 text).

    Yields
    ------
    file object
        The open temporary file.

    Raises
    ------
    OSError
        The temporary file cannot be created or written, or the rename fails.

    Examples
    --------
    >>> with atomic_open("samples.npz") as fh:  # doctest: +SKIP
    ...     np.savez(fh, fn=fn)
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_open writes files whole: mode 'wb' or 'w', got {mode!r}")
    path = Path(path)
    tmp = _temporary_beside(path)
    try:
        with open(tmp, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        if exc.filename in (None, str(tmp)):  # name the file the user asked for, not the temporary one
            exc.filename = str(path)
        raise
    finally:
        if tmp.exists():
            tmp.unlink()


def write_atomic(path: Path | str, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old file or the whole new one
    (:func:`atomic_open`: a unique temporary name in the same folder, flushed, renamed over ``path``)."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)


def write_atomic_group(files: Sequence[tuple[Path | str, bytes]]) -> None:
    """Write several files (a CSV pair) so that a failure leaves every one of them as it was.

    All temporary files are written and flushed first; only then are they renamed, one after the
    other (two renames are not one atomic step, but no file is ever left part-written, and a
    failed write replaces none).
    """
    done: list[tuple[Path, Path]] = []
    try:
        for path, data in files:
            path = Path(path)
            tmp = _temporary_beside(path)
            done.append((tmp, path))
            with open(tmp, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
        for tmp, path in done:
            os.replace(tmp, path)
    finally:
        for tmp, _ in done:
            if tmp.exists():
                tmp.unlink()
