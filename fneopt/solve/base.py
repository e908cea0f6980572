"""The backend interface: open a session on a model, then minimise linear objectives over it."""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from fneopt.errors import ModelError
from fneopt.model import ForceModel
from fneopt.solve.status import Status

#: Clarabel's formulations of 2D friction (:attr:`SolverOptions.formulation`)
FORMULATIONS = ("auto", "standard", "split")


@dataclass(frozen=True)
class SolverOptions:
    """Options shared by every backend.

    Attributes
    ----------
    tolerance
        Feasibility and optimality tolerance handed to the solver, relative to the force scale
        (interior point and first-order solvers; simplex uses its own, ~1e-7 primal/dual on
        scaled data, and returns vertices exact to rounding). ``None``: the backend's default
        (Clarabel 1e-8, OSQP 1e-5).
    time_limit
        Seconds per solve (``inf``: none).
    refinement
        Clarabel only: iterative refinement of every KKT solve (its default). Off, a solve of a 2D
        jammed packing (N = 1500) took 0.13 s instead of 0.17 s at the same 24 iterations, its
        certified interval 1.5e-6 instead of 4e-7 <f> (measured here).
    max_iter
        Iteration cap for iterative solvers (0: the solver's default).
    simplex
        HiGHS only: ``primal`` or ``dual`` simplex for the warm-started re-solves, or ``auto``
        (primal when the model has no inequality rows, i.e. frictionless; dual otherwise).
        Neither wins everywhere: primal was 1.4x faster on 2D frictionless packings, dual 3x
        faster on 3D pyramid LPs (measured here).
    formulation
        Clarabel only, 2D friction: ``split`` solves in the variables ``p, q = (fn +- ft / mu) / 2``
        (``p, q >= 0`` replace ``fn >= 0`` and both Coulomb rows: a smaller KKT system), ``standard``
        in ``fn, ft`` with the Coulomb rows; ``auto`` is ``split`` for 2D friction with 1e-4 <= mu <= 100. Points and
        multipliers come back in ``fn, ft`` either way. Measured here on a LAMMPS 2D packing
        (N = 1000, mu = 0.3, 1408 contacts): 0.088 s against 0.136 s per LP, same maxima to 1e-6.
    regularization
        Clarabel only: its static KKT regularisation for the first solve of each objective (``None``: the
        backend's choice, :data:`fneopt.solve.clarabel_backend.RETRY_REGULARIZATION` on the retry).
    lp_method
        HiGHS only: ``simplex`` (re-solves hot-started from the last basis) or ``ipm`` (every
        solve cold, interior point followed by crossover to an optimal vertex and basis, so
        answers stay vertex-exact). Warm simplex wins on small models and loses on large ones:
        per LP on 2D frictionless packings, ipm/simplex time was 2.4 at 672 variables, 1.1 at
        2241 and 0.42 at 5581 (measured here, one run).
    """

    tolerance: float | None = None
    time_limit: float = float("inf")
    refinement: bool = True
    max_iter: int = 0
    simplex: str = "auto"
    lp_method: str = "simplex"
    formulation: str = "auto"
    regularization: float | None = None

    def __post_init__(self) -> None:
        if self.tolerance is not None and not (np.isfinite(self.tolerance) and self.tolerance > 0):
            raise ModelError(f"tolerance must be a positive number, got {self.tolerance!r}")
        if self.max_iter < 0 or not self.time_limit > 0:
            raise ModelError(f"max_iter must be >= 0 and time_limit > 0, got {self.max_iter}, {self.time_limit}")
        if self.formulation not in FORMULATIONS:
            raise ModelError(f"formulation must be 'auto', 'standard' or 'split', got {self.formulation!r}")


@dataclass(frozen=True)
class Outcome:
    """Raw result of one backend solve (scaled variables)."""

    status: Status
    raw_status: str
    x: np.ndarray | None
    objective: float
    iterations: int = 0
    seconds: float = 0.0
    #: a Farkas certificate on the equality rows when the problem is infeasible, if the backend has one
    farkas_eq: np.ndarray | None = field(default=None, repr=False)
    #: at an optimum, multipliers ``y`` (equality rows) and ``z >= 0`` (rows of ``G x <= h``) in the
    #: convention of :func:`fneopt.solve.duality.upper_bound`: ``min c @ x >= -upper_bound(model, -c, y, z)``
    dual_eq: np.ndarray | None = field(default=None, repr=False)
    dual_ineq: np.ndarray | None = field(default=None, repr=False)


class Session(ABC):
    """A model loaded into one solver, ready for many objectives (warm starts where possible)."""

    backend: str
    default_tolerance: float = 1e-8
    #: simplex sessions: an 'optimal' must be proven by its multipliers (dual feasible, dual objective equal
    #: to the primal one within this, relative to max(1, |objective|)); inf: the gap is reported only
    gap_tolerance: float = float("inf")

    def __init__(self, model: ForceModel, options: SolverOptions):
        self.model = model
        self.options = options

    @property
    def tolerance(self) -> float:
        return self.options.tolerance if self.options.tolerance is not None else self.default_tolerance

    @abstractmethod
    def minimize(self, c: np.ndarray) -> Outcome:
        """Minimise ``c @ x`` over the model's feasible set (x scaled)."""


class Backend(ABC):
    """A solver family. ``supports_cones`` says whether second-order cones can be passed."""

    name: str
    supports_cones: bool
    #: default solver tolerance when SolverOptions.tolerance is None
    default_tolerance: float = 1e-8
    #: residuals accepted by default; first-order backends are looser, and the result reports its figures
    default_verify: float = 1e-6

    @abstractmethod
    def open(self, model: ForceModel, options: SolverOptions | None = None) -> Session:
        """Load ``model`` into a new session."""


def available_cores() -> int:
    """CPU cores this process may run on (``os.sched_getaffinity``), at least 1: the default
    number of workers of the bounds sweep and of sampler threads."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)
