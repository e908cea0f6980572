"""The certified bounds sweep: per-contact min/max to a chosen certified error, on every core.

:func:`certified_bounds` runs the sweep (threads or dask.distributed, checkpointed in chunks);
:class:`Selection` says which bounds to answer; :func:`sampled_eta` estimates <eta> with a
confidence interval from a random sample of contacts.
"""

from fneopt.sweep.engine import DEFAULT_ERROR, SweepResult, certified_bounds, default_workers
from fneopt.sweep.sampled import SampledEta, sampled_eta
from fneopt.sweep.selection import Selection, parse_region

__all__ = ["DEFAULT_ERROR", "SampledEta", "Selection", "SweepResult", "certified_bounds", "default_workers",
           "parse_region", "sampled_eta"]
