"""One objective at a time, to a certified error: the per-worker solvers of the bounds sweep.

Each worker owns one :class:`ObjectiveSolver`. For an objective ``max c^T x`` (or ``min``) it
returns an :class:`Answer`: a certified interval ``[lower, upper]`` that contains the exact
optimum, and a verified feasible force network that attains the primal end of it. Paths, cheapest
first, each tried only when the one before leaves the interval wider than the requested error:

``ipm``
    One Clarabel solve at tolerance ``error / IPM_TOLERANCE_FACTOR`` (the solver object is built
    once per worker; only the objective is updated in place). The dual end comes from the
    multipliers by weak duality (:func:`fneopt.solve.certificates.upper_bound`, box from the
    stress-trace row), the primal end from a repaired feasible point
    (:meth:`fneopt.certificates.Certifier.repair`).
``ipm-tight``
    The same with a second Clarabel object at a 100x tighter tolerance.
``exact``
    Clarabel, then HiGHS crossover from its point and multipliers to an optimal vertex, proven by a
    closing simplex run (:mod:`fneopt.solve.crossover_backend`: 3x faster per LP than HiGHS's own
    interior point + crossover at 3337 variables).

Measured on a 2D frictionless jammed packing (N = 1500, 3337 variables, this machine), per LP:
Clarabel at 1e-8 took 21 iterations and left certified intervals up to 4.7e-5 <f> (its point
6.6e-6 off the vertex value); at 1e-9, 23 iterations and 4.2e-6; at 1e-10, 24 iterations and
1.1e-7; the certificate itself costs ~4 ms. Hence ``IPM_TOLERANCE_FACTOR = 5000``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from fneopt.certificates import Certifier
from fneopt.errors import FneoptError, ModelError
from fneopt.model import ForceModel, Residuals
from fneopt.solve import SolverOptions, Status, get_backend
from fneopt.solve.verified import infeasible_error

#: Clarabel tolerance = certified error (scaled) / this factor (see the module docstring)
IPM_TOLERANCE_FACTOR = 5000.0
#: tolerance range handed to Clarabel (it ends AlmostSolved below ~1e-12 on these LPs)
IPM_TOLERANCE_RANGE = (1e-12, 1e-5)
#: the ``ipm-tight`` path's tolerance is the first one divided by this
TIGHT_FACTOR = 100.0
#: names of the paths, in the order they are tried; ``Answer.path`` holds an index into this
PATHS = ("ipm", "ipm-tight", "exact")


@dataclass(frozen=True)
class Answer:
    """The certified optimum of one objective (scaled units, ``x = f / force_scale``).

    Attributes
    ----------
    lower, upper
        An interval that contains the exact optimum: for a maximum, ``lower`` is attained by ``x``
        and ``upper`` is proven by weak duality; for a minimum the other way round. ``inf`` /
        ``-inf`` for unbounded objectives.
    x
        A verified feasible force network (None when unbounded).
    path
        Index into :data:`PATHS`: which path gave the interval.
    iterations, seconds
        Solver iterations and wall time over every path tried.
    residual, residuals
        Largest relative residual of ``x``, and all of them (:meth:`ForceModel.verify`).
    duals
        ``(y, z)`` of a deferred answer (its interval wider than asked on the first path, kept so
        that the sweep can certify it again once every normal-force maximum is known), else None.
    """

    lower: float
    upper: float
    x: np.ndarray | None
    path: int
    iterations: int
    seconds: float
    residual: float
    duals: tuple[np.ndarray, np.ndarray | None] | None = None
    residuals: Residuals | None = None

    @property
    def width(self) -> float:
        return self.upper - self.lower


def ipm_tolerance(error_scaled: float) -> float:
    """The Clarabel tolerance of the ``ipm`` path for a certified error (scaled force units)."""
    lo, hi = IPM_TOLERANCE_RANGE
    return float(np.clip(error_scaled / IPM_TOLERANCE_FACTOR, lo, hi))


class ObjectiveSolver:
    """The solvers of one worker for objectives over one model, to a certified error.

    Parameters
    ----------
    model
        The force model.
    certifier
        Box, interior point and projection (built once per sweep, shared read-only).
    error
        Certified error per bound, scaled force units (``inf`` with ``exact``).
    exact
        Only the ``exact`` path: vertex-exact answers, certified by the vertex's multipliers.
    refine
        Keep Clarabel's iterative refinement on the first path of frictionless LPs. Off, a solve is
        ~20% faster and its interval wider; a sweep over most contacts certifies those intervals again
        with every proven maximum, a small subset cannot (its maxima bound few contacts).
    """

    def __init__(self, model: ForceModel, certifier: Certifier, error: float, exact: bool = False,
                 refine: bool = False):
        self.model = model
        self.certifier = certifier
        self.error = float(error)
        self.exact = bool(exact)
        self.refine = bool(refine)
        #: proven maxima of the scaled normal forces used by the certificates (None: the box's alone)
        self.fn_max: np.ndarray | None = None
        self._tolerance = ipm_tolerance(self.error) if np.isfinite(self.error) else 1e-8
        self._sessions: dict[int, object] = {}

    def _session(self, path: int):
        if path not in self._sessions:
            if path == 2:
                self._sessions[path] = get_backend("crossover").open(self.model)
            else:
                tol = self._tolerance if path == 0 else max(self._tolerance / TIGHT_FACTOR, IPM_TOLERANCE_RANGE[0])
                # the first path skips Clarabel's iterative refinement on LPs (20% faster per solve; its
                # wider intervals are certified again with the proven maxima), the tight path keeps it
                refine = self.refine or path == 1 or self.model.has_cones or self.model.G.shape[0] > 0
                self._sessions[path] = get_backend("clarabel").open(self.model, SolverOptions(tolerance=tol,
                                                                                              refinement=refine))
        return self._sessions[path]

    def solve(self, c: np.ndarray, sense: str, *, start: int = 0, defer: bool = False) -> Answer:
        """Certified optimum of ``c @ x``; ``sense`` is ``max`` or ``min``.

        ``start`` skips the paths before it; with ``defer``, an answer of the first path that is
        wider than the error is returned at once with its multipliers (:attr:`Answer.duals`).

        Raises
        ------
        InfeasibleError
            The polytope is empty (proven by the solver).
        FneoptError
            No path certified the interval to the requested error (the message gives the widths).
        """
        if sense not in ("max", "min"):
            raise ModelError(f"sense must be 'max' or 'min', got {sense!r}")
        c = np.asarray(c, dtype=float)
        # LPs go from the first interior point straight to the crossover vertex (cheaper than a 100x tighter
        # interior point at N = 2500, and certain to certify); cones have no vertex path
        paths = (2,) if self.exact else ((0, 2) if not self.model.has_cones else (0, 1))
        paths = tuple(p for p in paths if p >= start) or paths[-1:]
        if self.exact and self.model.has_cones:
            raise ModelError("exact (vertex) bounds need an LP; with 3D cones use a certified error instead")
        seconds, iterations, tried = 0.0, 0, []
        for path in paths:
            start = time.perf_counter()
            answer = self._attempt(path, c, sense)
            seconds += time.perf_counter() - start
            iterations += answer.iterations if answer is not None else 0
            if answer is None:
                tried.append(f"{PATHS[path]}: no solution")
                continue
            unbounded = answer.x is None
            if defer and path == 0 and not unbounded and answer.width > self.error:
                return Answer(answer.lower, answer.upper, answer.x, path, iterations, seconds, answer.residual,
                              answer.duals, answer.residuals)
            if unbounded or answer.width <= self.error or path == paths[-1]:
                # the last path's interval stands as it is, wider than asked or not: the sweep reports it
                return Answer(answer.lower, answer.upper, answer.x, path, iterations, seconds, answer.residual,
                              None, answer.residuals)
            tried.append(f"{PATHS[path]}: width {answer.width:.3g}")
        raise FneoptError(f"no path solved {sense} of the objective (error {self.error:.3g}, scaled): " + "; ".join(tried))

    def _attempt(self, path: int, c: np.ndarray, sense: str) -> Answer | None:
        session = self._session(path)
        q = -c if sense == "max" else c
        outcome = session.minimize(q)
        if outcome.status is Status.INFEASIBLE:
            raise infeasible_error(self.model, outcome)
        if outcome.status is Status.UNBOUNDED:
            bound = np.inf if sense == "max" else -np.inf
            return Answer(bound, bound, None, path, outcome.iterations, 0.0, 0.0)
        if outcome.status is not Status.OPTIMAL or outcome.x is None:
            return None
        cert = self.certifier
        # min q x >= -upper_bound(-q, y, z): the dual end of the interval
        dual_end = float(cert.upper_bound(-q, outcome.dual_eq, outcome.dual_ineq, self.fn_max))
        try:
            repaired = cert.repair(outcome.x)
        except FneoptError:
            return None
        x = repaired.x
        value = float(q @ x)  # attained: >= min q x
        lo_q, hi_q = -dual_end, value
        lower, upper = (-hi_q, -lo_q) if sense == "max" else (lo_q, hi_q)
        return Answer(lower, upper, x, path, outcome.iterations, 0.0, repaired.residuals.max,
                      (outcome.dual_eq, outcome.dual_ineq), repaired.residuals)

    def recertify(self, c: np.ndarray, sense: str, duals, attained: float, fn_max: np.ndarray) -> tuple[float, float]:
        """The interval of a deferred answer again, its dual end from ``duals`` with maxima ``fn_max``."""
        q = -c if sense == "max" else c
        y, z = duals
        dual_end = float(self.certifier.upper_bound(-q, y, z, fn_max))
        return (attained, dual_end) if sense == "max" else (-dual_end, attained)

