"""fneopt: the force network ensemble of granular packings as convex optimisation.

The entry points are re-exported here and imported on first use (``import fneopt`` stays light,
about 0.2 s; loading every analysis takes about 0.8 s)::

    import fneopt

    net = fneopt.scenes.triangular(6)
    model = fneopt.build_model(net, mu=0.3)
    result = fneopt.bounds(model)  # every min and max, certified to 1e-6 <f>

Conventions (units, signs, the order of forces) are in docs/conventions.md.
"""

from __future__ import annotations

import importlib
from typing import Any

from fneopt.errors import (
    FneoptError,
    InfeasibleError,
    ModelError,
    NetworkError,
    SolverError,
    UnsupportedProblemError,
    VerificationError,
)
from fneopt.network import Network, PruneReport

#: name -> (module, attribute or None for the module itself), imported on first access
_LAZY: dict[str, tuple[str, str | None]] = {
    "build_model": ("fneopt.model", "build_model"),
    "ConeApproximation": ("fneopt.model", "ConeApproximation"),
    "ForceModel": ("fneopt.model", "ForceModel"),
    "bounds": ("fneopt.sweep", "bounds"),
    "BoundsResult": ("fneopt.sweep", "BoundsResult"),
    "contact_bounds": ("fneopt.sweep.legacy", "contact_bounds"),
    "fast_contact_bounds": ("fneopt.sweep.legacy", "fast_contact_bounds"),
    "chebyshev_center": ("fneopt.center", "chebyshev_center"),
    "force_space": ("fneopt.space", "force_space"),
    "max_shear": ("fneopt.shear", "max_shear"),
    "shear_scan": ("fneopt.shear", "shear_scan"),
    "check_forces": ("fneopt.check", "check_forces"),
    "infer_forces": ("fneopt.inference", "infer_forces"),
    "WallLoad": ("fneopt.walls", "WallLoad"),
    "measured_wall_loads": ("fneopt.walls", "measured_wall_loads"),
    "sample": ("fneopt.sampling.sampler", "sample"),
    "load_network": ("fneopt.io", "load_network"),
    "save_network": ("fneopt.io", "save_network"),
    "SolverOptions": ("fneopt.solve", "SolverOptions"),
    "scenes": ("fneopt.scenes", None),
}


def __getattr__(name: str) -> Any:
    try:
        module, attr = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'fneopt' has no attribute {name!r}") from None
    value = importlib.import_module(module)
    if attr is not None:
        value = getattr(value, attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "BoundsResult",
    "ConeApproximation",
    "ForceModel",
    "SolverOptions",
    "WallLoad",
    "bounds",
    "build_model",
    "chebyshev_center",
    "check_forces",
    "contact_bounds",
    "fast_contact_bounds",
    "force_space",
    "infer_forces",
    "load_network",
    "max_shear",
    "measured_wall_loads",
    "sample",
    "save_network",
    "scenes",
    "shear_scan",
    "FneoptError",
    "InfeasibleError",
    "ModelError",
    "Network",
    "NetworkError",
    "PruneReport",
    "SolverError",
    "UnsupportedProblemError",
    "VerificationError",
]
__version__ = "0.1.0"
