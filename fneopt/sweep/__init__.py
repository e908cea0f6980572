"""Per-contact force bounds to a certified error: one engine, :func:`bounds`.

- :mod:`~fneopt.sweep.engine`: :func:`bounds` and :class:`BoundsResult` (the phases of the sweep);
- :mod:`~fneopt.sweep.paths`: one objective through the solver paths, each answer certified;
- :mod:`~fneopt.sweep.repair`: feasible points near approximate ones (the primal end of an interval);
- :mod:`~fneopt.sweep.runner`: chunks of objectives on threads or dask workers;
- :mod:`~fneopt.sweep.table`: the bounds table, eta and its interval;
- :mod:`~fneopt.sweep.selection`: which contacts and components, and the one random draw;
- :mod:`~fneopt.sweep.sampled`: <eta> from a random sample of contacts (one or two stages);
- :mod:`~fneopt.sweep.checkpoint`: finished chunks on disk;
- :mod:`~fneopt.sweep.legacy`: the old entry points, as thin aliases that warn;
- the dual end of every interval: :mod:`fneopt.solve.duality` (weak duality, in the solve layer).
"""

from fneopt.sweep.engine import DEFAULT_ERROR, BoundsResult, bounds, default_workers
from fneopt.sweep.sampled import SampledEta
from fneopt.sweep.selection import Selection, parse_region
from fneopt.sweep.table import eta

__all__ = ["DEFAULT_ERROR", "BoundsResult", "SampledEta", "Selection", "bounds", "default_workers", "eta",
           "parse_region"]
