"""The entry points of earlier releases, kept one release as thin aliases of :func:`fneopt.bounds`.

Each warns (``DeprecationWarning``) and forwards; every argument it takes reaches the engine.
"""

from __future__ import annotations

import warnings

from fneopt.errors import ModelError
from fneopt.sweep.engine import DEFAULT_ERROR, BoundsResult, bounds
from fneopt.sweep.selection import Selection

#: the error the old fast mode ran at (it took none)
FAST_ERROR = 1e-3


def _warn(old: str, new: str) -> None:
    warnings.warn(f"{old} is deprecated and will be removed in the next release; use {new}", DeprecationWarning,
                  stacklevel=3)


def contact_bounds(model, *, solver="auto", options=None, components=None, contacts=None, normalisation="auto",
                   threads=1, progress=False) -> BoundsResult:
    """Deprecated: ``fneopt.bounds(model, backend=solver)``; ``auto``/``highs`` on LPs: ``exact=True``."""
    _warn("contact_bounds", "fneopt.bounds(model, backend=..., exact=...)")
    name = solver.lower()
    exact = not model.has_cones and name in ("auto", "highs", "crossover")
    backend = "highs" if exact and name == "auto" else (None if name == "auto" else name)
    return bounds(model, exact=exact, backend=backend, options=options, components=components, contacts=contacts,
                  normalisation=normalisation, workers=threads, progress=progress)


def fast_contact_bounds(model, *, solver="osqp", options=None, contacts=None, components=None) -> BoundsResult:
    """Deprecated: ``fneopt.bounds(model, error=1e-3, backend=solver)``."""
    _warn("fast_contact_bounds", "fneopt.bounds(model, error=1e-3, backend='clarabel')")
    return bounds(model, error=FAST_ERROR, backend=solver, options=options, contacts=contacts, components=components)


def certified_bounds(model, *, error=DEFAULT_ERROR, selection: Selection | None = None, normalisation="auto",
                     workers=None, scheduler=None, dask=False, checkpoint=None, progress=False,
                     certifier=None) -> BoundsResult:
    """Deprecated: ``fneopt.bounds(model, error=..., contacts=..., ...)`` (``error=None``: ``exact=True``)."""
    _warn("certified_bounds", "fneopt.bounds(model, ...)")
    sel = selection or Selection()
    if sel.sample is not None:
        raise ModelError("certified_bounds: pass sample= and seed= to fneopt.bounds instead of a sampled Selection")
    return bounds(model, error=DEFAULT_ERROR if error is None else error, exact=error is None, contacts=sel.contacts,
                  region=sel.region, components=sel.components, normalisation=normalisation, workers=workers,
                  scheduler=scheduler, dask=dask, checkpoint=checkpoint, progress=progress, certifier=certifier)


def sampled_eta(model, sample, seed, *, eta_error=None, error=DEFAULT_ERROR, components=None, normalisation="auto",
                workers=None, progress=False) -> BoundsResult:
    """Deprecated: ``fneopt.bounds(model, sample=..., seed=..., eta_error=...)``; the estimate is ``.sampled``."""
    _warn("sampled_eta", "fneopt.bounds(model, sample=K, seed=S)")
    return bounds(model, error=error, sample=sample, seed=seed, eta_error=eta_error, components=components,
                  normalisation=normalisation, workers=workers, progress=progress)
