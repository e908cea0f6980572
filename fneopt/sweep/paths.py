"""One objective at a time, to a certified error: the solver paths of the bounds sweep.

Each worker owns one :class:`ObjectiveSolver`. For an objective ``max c^T x`` (or ``min``) it
returns an :class:`Answer`: a certified interval ``[lower, upper]`` that contains the exact
optimum, and a verified feasible force network that attains the primal end of it. A path is one
solver; whatever it returns is certified the same way (the solver is trusted for nothing): the
dual end by weak duality from its multipliers (:func:`fneopt.solve.duality.upper_bound`), the
primal end by a repaired feasible point (:meth:`fneopt.sweep.repair.Certifier.repair`). Paths
are tried in the order of :func:`route`, each only when the one before leaves the interval wider
than the requested error:

- ``ipm``: Clarabel at tolerance ``error / IPM_TOLERANCE_FACTOR`` (built once per worker; only the
  objective changes);
- ``ipm-tight``: 100x tighter: the second path of cones, the last resort after a vertex whose
  certificate stays wide (a polytope thinner than the simplex's feasibility tolerance, mu ~ 1e-8),
  and the fallback when no path returned a point. Of the intervals found, the narrowest stands;
- ``exact``: Clarabel, then HiGHS crossover to an optimal vertex, proven by a closing simplex run
  (:mod:`fneopt.solve.crossover_backend`: 3x faster per LP than HiGHS's own IPM + crossover); after an
  ``ipm`` answer that did not certify, the crossover starts from that point (no second interior-point
  solve, and a closer start: 36 s instead of 15 s + 60 s per vertex at 22420 contacts, loaded machine);
- ``simplex``: HiGHS hot-started from the last basis (``backend="highs"``); ``admm``: OSQP,
  warm-started, its point and multipliers polished (``backend="osqp"``; its multipliers rarely
  certify); ``cvxpy``, ``cvxpy-highs``: the reference, no multipliers here, so open intervals.

Measured on a 2D frictionless jammed packing (N = 1500, 3337 variables, this machine), per LP:
Clarabel at 1e-8 took 21 iterations and left certified intervals up to 4.7e-5 <f> (its point
6.6e-6 off the vertex value); at 1e-9, 23 iterations and 4.2e-6; at 1e-10, 24 iterations and
1.1e-7; the certificate itself costs ~4 ms. Hence ``IPM_TOLERANCE_FACTOR = 5000``. The width at a
given tolerance grows with size (the multipliers' wrong-sign reduced costs, ~1e-9 at 22420 contacts, are
paid times the stress-trace weight of the whole packing), so an answer wider than the error tightens the
``ipm`` tolerance of that worker for every later objective (unless the user set one).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fneopt.errors import FneoptError, ModelError, SolverError
from fneopt.model import ForceModel, Residuals
from fneopt.solve import SolverOptions, Status, clarabel_backend, get_backend
from fneopt.solve.clarabel_backend import SPLIT_MU, split_map
from fneopt.solve.scaled import open_session
from fneopt.solve.verified import infeasible_error
from fneopt.sweep.repair import Certifier

#: Clarabel tolerance = certified error (scaled) / this factor (see the module docstring)
IPM_TOLERANCE_FACTOR = 5000.0
#: tolerance range handed to Clarabel (it ends AlmostSolved below ~1e-12 on these LPs)
IPM_TOLERANCE_RANGE = (1e-12, 1e-5)
#: the ``ipm-tight`` path's tolerance is the first one divided by this
TIGHT_FACTOR = 100.0
#: Clarabel's iterative refinement on the ``ipm`` path of cone programs (the tight path keeps it). Off, the 3D
#: LAMMPS 500-sphere packing at mu = 0.5 took the same iterations to the same certified widths (3.4e-7 against
#: 3.3e-7 <f> on 8 objectives) in 2.2-2.4 s per objective against 3.1-3.9 s (same run, load ~11 on 2 cores); kept
#: on until it is measured on the study's packings (one of them, d3 mu = 0.001, lost its certificate to the
#: regularisation below, refined or not)
CONE_REFINEMENT = True
#: cone programs take fneopt.solve.clarabel_backend.CONE_REGULARIZATION (1e-7) from friction mu >= this: below, they are
#: solved in ft / mu (fneopt.solve.scaled) and the study's d3 mu = 0.001 seed 1 packing came out uncertified with it
#: (32 bounds, worst 8.8e-6 <f>; at Clarabel's default 24 bounds, 5.7e-6: not the only cause). Certified with it:
#: mu = 0.3, 0.5, 1
CONE_REGULARIZATION_FROM_MU = 0.3
#: a too-wide ``ipm`` answer scales the tolerance by this times error / width (the width is noisy in it)
RETUNE_MARGIN = 0.3
#: OSQP's eps on the ``admm`` path unless ``SolverOptions.tolerance`` says otherwise
ADMM_TOLERANCE = 1e-4
#: OSQP iteration cap unless ``SolverOptions.max_iter`` is given (the certificates need no convergence)
ADMM_MAX_ITER = 50000
#: rounds of alternating projections polishing an ``admm`` point and its multipliers
ADMM_POLISH = 10
#: the ``simplex`` path solves LPs of at least this many variables cold, by HiGHS interior point + crossover
#: (still vertices; per-LP break-even with the hot-started simplex near 2200 variables on 2D jammed packings)
SIMPLEX_IPM_FROM = 3000
#: slack (relative to the point's largest entry, scaled) below which the face repair holds a row as an equality
FACE_THRESHOLD = 1e-6
#: names of the paths; ``Answer.path`` holds an index into this
PATHS = ("ipm", "ipm-tight", "exact", "simplex", "admm", "cvxpy", "cvxpy-highs")
#: paths whose answers are optimal vertices (``exact`` mode)
VERTEX_PATHS = ("exact", "simplex")
#: named backends and the paths they run (LPs; cones in :func:`route`)
BACKEND_PATHS = {"clarabel": ("ipm", "exact"), "highs": ("simplex", "exact"), "crossover": ("exact",),
                 "osqp": ("admm", "ipm", "exact"), "cvxpy": ("cvxpy",), "cvxpy-highs": ("cvxpy-highs",)}


def route(model: ForceModel, backend: str | None, exact: bool) -> tuple[int, ...]:
    """The paths (indices into :data:`PATHS`) tried for each objective, cheapest first.

    Raises
    ------
    ModelError
        An unknown backend, exact mode on cones or on a backend without vertices, a cone model on
        an LP-only backend.
    """
    name = "clarabel" if backend in (None, "auto") else str(backend).lower()
    if name not in BACKEND_PATHS:
        raise ModelError(f"unknown backend {backend!r} for bounds; choose one of {', '.join(BACKEND_PATHS)}")
    if model.has_cones:
        if exact:
            raise ModelError("exact (vertex) bounds need an LP; with 3D cones give a certified error instead")
        if name not in ("clarabel", "cvxpy"):
            raise ModelError(f"backend {name} takes LPs only; 3D cones need clarabel or cvxpy")
        return tuple(PATHS.index(p) for p in (("ipm", "ipm-tight") if name == "clarabel" else ("cvxpy",)))
    names = BACKEND_PATHS[name]
    if exact:
        # clarabel's vertex path is the crossover from its point; the others have none
        if name not in ("clarabel", "crossover", "highs"):
            raise ModelError(f"exact (vertex) bounds run on highs, crossover or clarabel, not {name}")
        names = tuple(p for p in names if p in VERTEX_PATHS)
    if names[-1] in VERTEX_PATHS:
        # a vertex whose certificate stays wide (a polytope thinner than the simplex's feasibility
        # tolerance: mu ~ 1e-8) gets one tight interior point; the narrower interval stands
        names = names + ("ipm-tight",)
    return tuple(PATHS.index(p) for p in names)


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
    solves
        Solver calls per path (length ``len(PATHS)``): every path tried counts.
    residuals
        :meth:`ForceModel.verify` of ``x`` (None when unbounded).
    duals
        ``(y, z)`` of a deferred answer (its interval wider than asked on the first path, kept so
        that the sweep can certify it again once every normal-force maximum is known), else None.
    """

    lower: float
    upper: float
    x: np.ndarray | None
    path: int
    solves: np.ndarray
    residuals: Residuals | None = None
    duals: tuple[np.ndarray, np.ndarray | None] | None = None

    @property
    def width(self) -> float:
        return self.upper - self.lower


def ipm_tolerance(error_scaled: float) -> float:
    """The Clarabel tolerance of the ``ipm`` path for a certified error (scaled force units)."""
    lo, hi = IPM_TOLERANCE_RANGE
    return float(np.clip(error_scaled / IPM_TOLERANCE_FACTOR, lo, hi))


def _split_solved(model: ForceModel, options: SolverOptions) -> bool:
    """Whether Clarabel solves ``model`` in the split variables ``p, q >= 0`` of 2D friction (its LP has no rows
    but the balance: :func:`fneopt.solve.clarabel_backend.split_map`)."""
    if options.formulation == "standard" or split_map(model) is None:
        return False
    return options.formulation == "split" or SPLIT_MU[0] <= model.mu <= SPLIT_MU[1]


@dataclass(frozen=True)
class PathSettings:
    """What every worker's solver needs to know, shared by the whole sweep (picklable for dask).

    Attributes
    ----------
    error
        Certified error per bound, scaled force units.
    paths
        From :func:`route`.
    options
        The caller's solver options: ``tolerance`` replaces the first path's, ``max_iter`` and
        ``time_limit`` reach every path.
    refine
        Keep Clarabel's iterative refinement on the ``ipm`` path of frictionless LPs. Off, a solve is
        ~20% faster and its interval wider; a sweep over most contacts certifies those intervals
        again with every proven maximum, a small subset cannot (its maxima bound few contacts).
    """

    error: float
    paths: tuple[int, ...]
    options: SolverOptions = SolverOptions()
    refine: bool = False


class ObjectiveSolver:
    """The solvers of one worker for objectives over one model, to a certified error.

    Parameters
    ----------
    model
        The force model.
    certifier
        Box, interior point and projection (built once per sweep, shared read-only).
    settings
        Error, paths and options of the sweep.
    """

    def __init__(self, model: ForceModel, certifier: Certifier, settings: PathSettings):
        self.model = model
        self.certifier = certifier
        self.settings = settings
        #: proven maxima of the scaled normal forces used by the certificates (None: the box's alone)
        self.fn_max: np.ndarray | None = None
        self._sessions: dict[int, object] = {}
        #: the ``ipm`` tolerance learned from answers wider than the error (None: from the error alone)
        self._ipm_tolerance: float | None = None
        self._retune_failed = False
        #: later paths that neither certified nor narrowed an answer here: skipped once an answer exists
        self._in_vain: set[int] = set()
        #: the solver's outcome of the last attempt (its point starts the next path's crossover)
        self._last_outcome = None

    def _session(self, path: int):
        if path in self._sessions:
            return self._sessions[path]
        name, user = PATHS[path], self.settings.options
        first = path == self.settings.paths[0]
        given = user.tolerance if first else None
        limits = dict(max_iter=user.max_iter, time_limit=user.time_limit)
        if name in ("ipm", "ipm-tight"):
            tol = given if given is not None else (self._ipm_tolerance or ipm_tolerance(self.settings.error))
            if name == "ipm-tight":
                tol = max(tol / TIGHT_FACTOR, IPM_TOLERANCE_RANGE[0])
            # the ipm path skips Clarabel's iterative refinement on frictionless LPs and on 2D friction in the split
            # variables (20-30% faster per solve; its wider intervals are certified again with the proven maxima;
            # the 1246-contact frame at mu = 0.3: 3743 solves either way, all certified, 71 against 105 ms CPU per
            # solve), the tight path keeps it
            refine = (self.settings.refine or name == "ipm-tight" or (self.model.has_cones and CONE_REFINEMENT)
                      or (self.model.G.shape[0] > 0 and not _split_solved(self.model, user)))
            # cones at mu >= CONE_REGULARIZATION_FROM_MU: one solve at Clarabel's raised regularisation, not two
            reg = (clarabel_backend.CONE_REGULARIZATION
                   if self.model.has_cones and self.model.mu >= CONE_REGULARIZATION_FROM_MU else None)
            options = SolverOptions(tolerance=tol, refinement=refine, formulation=user.formulation, regularization=reg,
                                    **limits)
            backend = "clarabel"
        elif name == "admm":
            options = SolverOptions(tolerance=given if given is not None else ADMM_TOLERANCE,
                                    max_iter=user.max_iter or ADMM_MAX_ITER, time_limit=user.time_limit)
            backend = "osqp"
        elif name == "simplex":
            method = "ipm" if self.model.n_vars >= SIMPLEX_IPM_FROM else user.lp_method
            backend, options = "highs", SolverOptions(simplex=user.simplex, lp_method=method, **limits)
        else:
            backend = {"exact": "crossover"}.get(name, name)
            # the crossover starts from a Clarabel point: the formulation reaches that solve
            options = SolverOptions(tolerance=given, formulation=user.formulation, **limits)
        # small friction: solved in ft / mu (fneopt.solve.scaled), answers certified here in the model's units.
        # Not without a finite box (open networks): there a certificate needs reduced costs of the right sign to
        # rounding, and the scaled solve's tangential ones are right only to its tolerance / mu (the groove at
        # mu = 1e-8 came out uncertified scaled, certified as it is)
        self._sessions[path] = open_session(get_backend(backend), self.model, options,
                                            scale=self.certifier.box.finite)
        return self._sessions[path]

    def solve(self, c: np.ndarray, sense: str, *, start: int = 0, defer: bool = False) -> Answer:
        """Certified optimum of ``c @ x``; ``sense`` is ``max`` or ``min``.

        ``start`` skips the routed paths before that position; with ``defer``, an answer of the
        first path that is wider than the error is returned at once with its multipliers
        (:attr:`Answer.duals`). An interval no path can close (an open network: no finite box) ends
        on the last path, the most accurate, and is reported as it is.

        Raises
        ------
        InfeasibleError
            The polytope is empty (proven by the solver).
        SolverError
            No path returned a usable point (the message names them and their statuses).
        """
        if sense not in ("max", "min"):
            raise ModelError(f"sense must be 'max' or 'min', got {sense!r}")
        c = np.asarray(c, dtype=float)
        routed = self.settings.paths
        paths = routed[min(start, len(routed) - 1):]
        solves = np.zeros(len(PATHS), dtype=np.int64)
        tried = []
        status = "no usable point"
        best = None
        point = None  # this objective's last interior point: the vertex path's crossover starts from it
        for path in paths:
            if path in self._in_vain and best is not None:
                continue
            answer = self._attempt(path, c, sense, start=point if PATHS[path] == "exact" else None)
            solves[path] += 1
            retry = None if defer else self._retuned(path, c, sense, answer)
            if retry is not None:
                answer = retry
                solves[path] += 1
            if PATHS[path] in ("ipm", "ipm-tight"):
                point = self._last_outcome
            if isinstance(answer, str):
                status = answer
                tried.append(f"{PATHS[path]}: {answer}")
                continue
            width = answer.width
            done = answer.x is None or width <= self.settings.error
            if defer and path == routed[0] and not done and path != paths[-1]:
                return Answer(answer.lower, answer.upper, answer.x, path, solves, answer.residuals, answer.duals)
            if best is not None and PATHS[path] == "ipm-tight" and not (done or width < best.width):
                self._in_vain.add(path)  # the last resort of thin polytopes; at large sizes it loses to the vertex
            if best is None or width < best.width:  # NaN widths never replace an answer
                best = answer
            if done:
                break
            tried.append(f"{PATHS[path]}: width {width:.3g}")
        fallback = PATHS.index("ipm-tight")
        if best is None and fallback not in paths:
            # no path returned a point (cvxpy's 'optimal_inaccurate'): one tight interior point
            answer = self._attempt(fallback, c, sense)
            solves[fallback] += 1
            if isinstance(answer, str):
                tried.append(f"{PATHS[fallback]}: {answer}")
            else:
                best = answer
        if best is not None:
            # the narrowest interval found stands, wider than asked or not: the sweep reports it
            return Answer(best.lower, best.upper, best.x, best.path, solves, best.residuals)
        raise SolverError("/".join(PATHS[p] for p in paths), status, f"no path solved {sense} of an objective: "
                          + "; ".join(tried))

    def _retuned(self, path: int, c: np.ndarray, sense: str, answer: Answer | str) -> Answer | str | None:
        """A too-wide ``ipm`` answer again at a tolerance tightened by error / width; the tolerance is kept for
        this worker's later objectives if that certifies, else dropped for good (None: no retune tried)."""
        error, before = self.settings.error, self._ipm_tolerance
        if (PATHS[path] != "ipm" or isinstance(answer, str) or self.settings.options.tolerance is not None
                or self._retune_failed or not np.isfinite(answer.width) or answer.width <= error):
            return None
        tol = before or ipm_tolerance(error)
        self._ipm_tolerance = max(IPM_TOLERANCE_RANGE[0], tol * RETUNE_MARGIN * error / answer.width)
        if self._ipm_tolerance > tol / 2:
            self._ipm_tolerance = before
            return None
        self._sessions.pop(path, None)
        retry = self._attempt(path, c, sense)
        if isinstance(retry, str) or not retry.width <= error:
            self._ipm_tolerance, self._retune_failed = before, True  # the floor of this size is above the error
            self._sessions.pop(path, None)
            return answer if isinstance(retry, str) or not retry.width < answer.width else retry
        return retry

    def _attempt(self, path: int, c: np.ndarray, sense: str, start=None) -> Answer | str:
        """One path's certified answer, or why it has none (the solver's status). ``start``: an interior
        point of the same objective for the ``exact`` path's crossover (a new solve when None)."""
        q = -c if sense == "max" else c
        session = self._session(path)
        outcome = session.minimize(q) if start is None else session.minimize(q, start=start)
        self._last_outcome = outcome
        none = np.zeros(len(PATHS), dtype=np.int64)
        if outcome.status is Status.INFEASIBLE:
            raise infeasible_error(self.model, outcome)
        if outcome.status is Status.UNBOUNDED:
            bound = np.inf if sense == "max" else -np.inf
            return Answer(bound, bound, None, path, none)
        # the certificate trusts no status: an interior point that stalled near its tolerance (AlmostSolved)
        # still gives a point and multipliers to certify, and ADMM's answer is certified whatever it says
        loose = PATHS[path] == "admm"
        usable = loose or outcome.status in (Status.OPTIMAL, Status.INACCURATE)
        if outcome.x is None or not np.all(np.isfinite(outcome.x)) or not usable:
            return f"{outcome.status.value} (raw {outcome.raw_status!r})"
        cert = self.certifier
        x, y, z = outcome.x, outcome.dual_eq, outcome.dual_ineq
        if loose:
            y = cert.polish_dual(-q, y, ADMM_POLISH) if y is not None else None
            x = cert.polish_primal(x[None, :], ADMM_POLISH)[0]
        # min q x >= -upper_bound(-q, y, z): the dual end of the interval; no multipliers, no end
        dual_end = float(cert.upper_bound(-q, y, z, self.fn_max)) if y is not None else np.inf
        if loose and outcome.dual_eq is not None:
            dual_end = min(dual_end, float(cert.upper_bound(-q, outcome.dual_eq, outcome.dual_ineq, self.fn_max)))
        try:
            repaired = cert.repair(x)
        except FneoptError as exc:
            return f"its point could not be repaired ({exc})"
        value = float(q @ repaired.x)  # attained: >= min q x
        if value - float(q @ x) > 0.5 * self.settings.error and not self.model.has_cones:
            # the repair itself cost the error: it left the optimal face (thin polytopes); try staying on it
            basis = session.face() if hasattr(session, "face") else None  # a vertex knows its face
            try:
                rows, cols = basis or cert.face_of(x, FACE_THRESHOLD * max(1.0, float(np.max(np.abs(x), initial=0.0))))
                on_face = cert.repair_on_face(x, rows, cols)
                if float(q @ on_face.x) < value:
                    repaired, value = on_face, float(q @ on_face.x)
            except FneoptError:
                pass
        lower, upper = (-value, dual_end) if sense == "max" else (-dual_end, value)
        return Answer(lower, upper, repaired.x, path, none, repaired.residuals, (y, z) if y is not None else None)

    def recertify(self, c: np.ndarray, sense: str, duals, attained: float, fn_max: np.ndarray) -> tuple[float, float]:
        """The interval of a deferred answer again, its dual end from ``duals`` with maxima ``fn_max``."""
        q = -c if sense == "max" else c
        y, z = duals
        dual_end = float(self.certifier.upper_bound(-q, y, z, fn_max))
        return (attained, dual_end) if sense == "max" else (-dual_end, attained)
