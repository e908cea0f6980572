"""Which bounds a sweep answers: contact ids, a region of the cell, components, a random sample."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from fneopt.errors import ModelError
from fneopt.model import ForceModel


@dataclass(frozen=True)
class Selection:
    """The bounds to compute; every field narrows the set, None means no restriction.

    Attributes
    ----------
    contacts
        Input contact ids (rows of the network file, as in the bounds table). Unknown ids are an
        error; pruned contacts (rattlers) appear as ``rattler`` rows (min = max = 0).
    region
        A box ``[(lo_1, hi_1), ..., (lo_d, hi_d)]`` for the contact points (midpoints of the
        branch vectors): in cell (fractional) coordinates for a periodic cell, wrapped into
        [0, 1); in the network's length units for an open one.
    components
        Subset of ``n``, ``t`` (2D), ``t1``, ``t2`` (3D).
    sample
        Draw this many of the remaining load-bearing contacts at random (``seed``).
    seed
        Seed of that draw (an int, or a ``numpy.random.Generator``).
    """

    contacts: tuple[int, ...] | None = None
    region: tuple[tuple[float, float], ...] | None = None
    components: tuple[str, ...] | None = None
    sample: int | None = None
    seed: int | np.random.Generator | None = None

    def resolve(self, model: ForceModel) -> tuple[np.ndarray, tuple[str, ...]]:
        """Model contact rows (ascending) and component names.

        Raises
        ------
        ModelError
            Unknown contact ids or components, a malformed region, a sample size below 1 or a
            sample without a seed.
        """
        names = tuple(self.components) if self.components else tuple(model.component_names)
        unknown = [c for c in names if c not in model.component_names]
        if unknown:
            raise ModelError(f"unknown components {unknown}; this model has {list(model.component_names)}")
        keep = np.ones(model.n_contacts, dtype=bool)
        if self.contacts is not None:
            only = np.zeros(model.n_contacts, dtype=bool)
            only[contact_rows(model, self.contacts)] = True
            keep &= only
        if self.region is not None:
            keep &= self._in_region(model)
        rows = np.flatnonzero(keep)
        if self.sample is not None:
            k = int(self.sample)
            if k < 1:
                raise ModelError(f"sample must be at least 1 contact, got {self.sample}")
            rows = np.sort(self.draw_order(rows)[:k])
        return rows, names

    def draw_order(self, rows: np.ndarray) -> np.ndarray:
        """``rows`` in the random order of this selection's seed: a sample of k is the first k.

        Raises
        ------
        ModelError
            No seed.
        """
        if self.seed is None:
            raise ModelError("a random sample of contacts needs a seed")
        rng = self.seed if isinstance(self.seed, np.random.Generator) else np.random.default_rng(self.seed)
        return np.asarray(rows)[rng.permutation(len(rows))]

    def _in_region(self, model: ForceModel) -> np.ndarray:
        net = model.network
        d = net.dim
        try:
            box = np.asarray(self.region, dtype=float).reshape(d, 2)
        except ValueError:
            raise ModelError(f"region needs {d} (lo, hi) pairs for a {d}D network, got {self.region!r}") from None
        if not np.all(np.isfinite(box)) or np.any(box[:, 0] > box[:, 1]):
            raise ModelError(f"region bounds must be finite with lo <= hi, got {box.tolist()}")
        point = net.position[net.i] + 0.5 * net.branch
        if net.periodic:
            cell = np.asarray(net.box, dtype=float)  # rows: cell vectors
            frac = np.linalg.solve(cell.T, point.T).T
            point = frac - np.floor(frac)
        return np.all((point >= box[:, 0]) & (point <= box[:, 1]), axis=1)

    def asked_rattlers(self) -> np.ndarray | None:
        """Input ids whose rattler rows the table shows: the asked contacts, none for a region or a
        sample (rattlers have no force to sample), every one when nothing narrows the contacts."""
        if self.contacts is not None:
            return np.asarray(self.contacts, dtype=np.int64)
        if self.region is not None or self.sample is not None:
            return np.zeros(0, dtype=np.int64)
        return None

    def describe(self, model: ForceModel, rows: np.ndarray, names: tuple[str, ...]) -> dict[str, Any]:
        """What was asked and how many load-bearing contacts it selected (JSON-ready)."""
        return {
            "contacts": None if self.contacts is None else len(self.contacts),
            "region": None if self.region is None else [list(map(float, r)) for r in self.region],
            "components": list(names),
            "sample": self.sample,
            "seed": self.seed if isinstance(self.seed, int) or self.seed is None else "generator",
            "selected_contacts": int(len(rows)),
            "load_bearing_contacts": int(model.n_contacts),
        }


def contact_rows(model: ForceModel, contacts) -> np.ndarray:
    """Model rows of the given input contact ids (pruned ones, rattlers, have no row).

    Raises
    ------
    ModelError
        Ids that are neither load-bearing contacts nor pruned ones, named.
    """
    try:
        asked = np.unique(np.asarray(contacts, dtype=np.int64).ravel())
    except (TypeError, ValueError):
        raise ModelError(f"contacts must be integer contact ids, got {contacts!r}") from None
    known = np.concatenate([model.network.contact_id, np.asarray(model.prune_report.contacts, dtype=np.int64)])
    missing = np.setdiff1d(asked, known)
    if missing.size:
        raise ModelError(f"unknown contact ids {missing[:10].tolist()}: the network has ids 0..{model.input_contacts - 1}")
    return np.flatnonzero(np.isin(model.network.contact_id, asked))


def parse_region(text: str) -> tuple[tuple[float, float], ...]:
    """``--region x0,x1,y0,y1[,z0,z1]`` as (lo, hi) pairs.

    Raises
    ------
    ModelError
        Not an even number of numbers.
    """
    try:
        values = [float(v) for v in text.replace(" ", "").split(",") if v != ""]
    except ValueError:
        raise ModelError(f"--region takes numbers lo,hi per axis (e.g. 0,0.5,0,0.5), got {text!r}") from None
    if len(values) not in (4, 6):
        raise ModelError(f"--region takes 2 numbers per axis (4 in 2D, 6 in 3D), got {len(values)}")
    return tuple((values[k], values[k + 1]) for k in range(0, len(values), 2))
