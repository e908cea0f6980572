"""Finished chunks of a bounds sweep on disk, so that a killed sweep resumes without redoing them.

A checkpoint folder holds ``manifest.json`` (what the sweep is: a fingerprint of the model's
matrices, the certified error, the paths and solver options) and one ``chunk-<key>.npz`` per finished chunk, where the
key is a hash of the chunk's objectives. Files are written to a temporary name and renamed, so a
reader sees a whole chunk or none. A rerun with the same model and settings reads every finished
chunk and computes only the others; a folder of another sweep is refused, never mixed in.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from fneopt.errors import FneoptError
from fneopt.io.files import write_atomic
from fneopt.model import ForceModel

MANIFEST_FORMAT = "fneopt-bounds-checkpoint/2"
#: arrays every chunk file holds (one entry per objective, except ``solves``: one per path, ``attained_min``: one
#: per contact, ``worst_residuals``, and the multipliers of the deferred objectives)
CHUNK_FIELDS = ("cols", "senses", "lower", "upper", "path", "solves", "attained_min", "deferred", "deferred_y",
                "deferred_z", "worst_residuals")


class CheckpointError(FneoptError):
    """A checkpoint folder that belongs to another sweep, or an unreadable manifest."""


def model_fingerprint(model: ForceModel) -> str:
    """A hash of everything that defines the polytope (matrices, right-hand sides, friction, cones)."""
    h = hashlib.sha256()
    for mat in (model.A_eq.tocsr(), model.G.tocsr()):
        for arr in (mat.indptr, mat.indices, mat.data):
            h.update(np.ascontiguousarray(arr).tobytes())
    for arr in (model.b_eq, model.h, model.lb, model.ub):
        h.update(np.ascontiguousarray(arr, dtype=float).tobytes())
    h.update(repr((model.mu, model.cone, model.force_scale, model.n_vars)).encode())
    return h.hexdigest()[:32]


def chunk_key(cols: np.ndarray, senses: np.ndarray, stage: str) -> str:
    """Name of the chunk that solves these objectives (columns, +1 max / -1 min) in one stage of the sweep."""
    h = hashlib.sha1(stage.encode() + np.asarray(cols, dtype=np.int64).tobytes()
                     + np.asarray(senses, dtype=np.int8).tobytes())
    return h.hexdigest()[:20]


class ChunkStore:
    """Read and write the chunks of one sweep in ``folder`` (created if missing).

    Parameters
    ----------
    folder
        The checkpoint folder.
    manifest
        What identifies the sweep (JSON-serialisable); a folder whose manifest differs is refused.

    Raises
    ------
    CheckpointError
        The folder holds the checkpoint of another sweep (delete it or choose another folder).
    """

    def __init__(self, folder: str | os.PathLike, manifest: dict):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        manifest = {"format": MANIFEST_FORMAT, **manifest}
        path = self.folder / "manifest.json"
        if path.exists():
            try:
                stored = json.loads(path.read_text(encoding="utf-8"))
            except ValueError as exc:
                raise CheckpointError(f"{path}: unreadable manifest ({exc}); delete the folder") from None
            if stored != manifest:
                diff = sorted(k for k in set(stored) | set(manifest) if stored.get(k) != manifest.get(k))
                raise CheckpointError(f"{self.folder} is the checkpoint of another sweep (differs in {diff}): "
                                      "delete it or choose another folder")
        else:
            write_atomic(path, json.dumps(manifest, indent=1).encode())
        self.written = 0
        self.loaded = 0

    def path(self, key: str) -> Path:
        return self.folder / f"chunk-{key}.npz"

    def load(self, key: str) -> dict[str, np.ndarray] | None:
        """The stored chunk, or None when it is missing or truncated."""
        path = self.path(key)
        if not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as data:
                chunk = {name: np.array(data[name]) for name in CHUNK_FIELDS}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            return None  # truncated or foreign: computed again
        self.loaded += 1
        return chunk

    def save(self, key: str, chunk: dict[str, np.ndarray]) -> None:
        import io

        buf = io.BytesIO()
        np.savez(buf, **{name: np.asarray(chunk[name]) for name in CHUNK_FIELDS})
        write_atomic(self.path(key), buf.getvalue())
        self.written += 1

