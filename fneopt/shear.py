"""The yield limit tau_m: the largest shear a contact network can carry at fixed pressure.

At fixed pressure ``p`` the imposed stress is ``sigma(tau) = p (I + tau D)`` with ``D`` the
traceless unit shear ``D = u u^T - v v^T``: ``u`` is the major principal axis, ``v`` the minor
one, and every other principal axis keeps the principal stress ``p``. So the principal stresses
are ``s1 = p (1 + tau)``, ``s_min = p (1 - tau)`` and ``tau = (s1 - s_min) / (s1 + s_min)``
(docs/conventions.md; compressive stress is positive).

The axes lie in the plane of the first two columns ``f0, f1`` of a principal frame (an
orthogonal d x d matrix, default identity): ``u = cos(phi) f0 + sin(phi) f1`` and
``v = -sin(phi) f0 + cos(phi) f1``, ``phi`` the angle of the major axis from ``f0`` (from x with
the default frame). In 2D this is ``D = [[cos 2phi, sin 2phi], [sin 2phi, -cos 2phi]]``, and
``phi = 45`` degrees gives ``sigma_xx = sigma_yy = p``, ``sigma_xy = tau p``. In 3D with
``phi = 0`` the frame is the principal frame: major axis ``f0``, minor ``f1``, intermediate ``f2``.

``tau_m`` is the optimum of one LP (2D, or 3D frictionless or with a pyramid cone) or SOCP (3D,
exact Coulomb cone): the force model's rows at pressure ``p`` plus one variable ``tau >= 0`` whose
column holds ``-p D`` in the stress rows (scaled like the model), maximised. The network carries
isotropic pressure exactly when both ``phi`` and ``phi + 90`` degrees are feasible (``D`` changes
sign; the feasible set is convex): the two optima are combined into an isotropic network, which
is verified. Otherwise :class:`~fneopt.errors.InfeasibleError` says the network cannot carry
isotropic pressure. A scan with an even number of equally spaced angles needs no extra solve.

Bounds that always hold for spheres (normals along the branch vectors), derived from the
per-contact stress ``|r| sym(n f^T)``: frictionless ``sigma`` is positive semidefinite, so
``tau_m <= 1``; with friction ``s1 - s_min <= sum_c |r_c| |f_c| <= sqrt(1 + mu^2) tr(sigma) V``,
so ``tau_m <= (d / 2) sqrt(1 + mu^2)`` (:func:`tau_upper_bound`). ``tau_m`` is therefore finite
for spheres; an unbounded LP (possible only when normals are far from the branch vectors) is
returned explicitly as ``status = "unbounded"`` with ``tau_m = inf``.

:func:`shear_scan` solves K angles in one HiGHS session, changing only the stress-row
coefficients of the tau column between solves (the last basis is kept as a hot start), checks
the minimising angle with a cold solve, and falls back to cold sessions for other backends.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.sparse as sp

from fneopt.errors import InfeasibleError, ModelError, SolverError, VerificationError
from fneopt.model import ForceModel, Residuals, build_model, stress_pairs
from fneopt.network import Network
from fneopt.solve import ConicProblem, SolverOptions, Status, VerifyTolerance, get_backend, verify_outcome
from fneopt.solve.base import Outcome, Session
from fneopt.solve.highs_backend import HighsBackend, HighsSession
from fneopt.solve.scaled import friction_metric, open_scaled

#: the smallest tau (at the first angle) above which isotropic pressure counts as infeasible
ISOTROPIC_TOL = 1e-7
#: warm and cold optimum of the minimising angle must agree to this (absolute, in tau)
WARM_COLD_TOL = 1e-7
#: ``method`` values of :func:`shear_scan`
SCAN_METHODS = ("warm", "cold")


@dataclass(frozen=True, eq=False)
class ShearResult:
    """The yield limit along one principal direction and the force network that attains it.

    Attributes
    ----------
    tau_m
        Largest carried shear amplitude (dimensionless, >= 0); ``inf`` when unbounded.
    angle
        Angle phi of the major principal axis from the frame's first axis, degrees.
    pressure
        Imposed pressure p = tr(sigma) / d, force / length^(d-1).
    mu
        Friction coefficient (0: frictionless).
    stress
        The stress ``p (I + tau_m D)`` the returned network carries, d x d, compressive positive.
    axes
        d x d matrix whose columns are the principal axes: major, minor, then intermediate ones.
    contact_id, i, j
        Input contact ids and grain ids of the load-bearing contacts (rattlers pruned).
    fn, ft
        The maximising force network: normal force (M,) and tangential components (M, d - 1)
        (zero columns when frictionless), force units, the force that i exerts on j.
    status
        ``optimal`` or ``unbounded`` (then ``tau_m`` is inf, ``fn``, ``ft`` and ``stress`` are NaN and
        ``residuals`` is None).
    residuals
        :meth:`fneopt.model.ForceModel.verify` of the network against ``stress``.
    backend, iterations, seconds
        Provenance of the maximisation (seconds of the solver calls, not of model building).
    """

    tau_m: float
    angle: float
    pressure: float
    mu: float
    stress: np.ndarray
    axes: np.ndarray
    contact_id: np.ndarray
    i: np.ndarray
    j: np.ndarray
    fn: np.ndarray
    ft: np.ndarray
    status: str
    residuals: Residuals | None
    backend: str
    iterations: int
    seconds: float

    def forces(self) -> Any:
        """The maximising network as a DataFrame: contact, i, j, fn and ft (or ft1, ft2)."""
        import pandas as pd

        cols: dict[str, Any] = {"contact": self.contact_id, "i": self.i, "j": self.j, "fn": self.fn}
        names = ["ft"] if self.ft.shape[1] == 1 else [f"ft{k + 1}" for k in range(self.ft.shape[1])]
        for k, name in enumerate(names):
            cols[name] = self.ft[:, k]
        return pd.DataFrame(cols)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready figures (no per-contact arrays)."""
        return {
            "tau_m": self.tau_m,
            "angle": self.angle,
            "pressure": self.pressure,
            "mu": self.mu,
            "status": self.status,
            "stress": self.stress.tolist(),
            "residuals": None if self.residuals is None else self.residuals.as_dict(),
            "max_residual": None if self.residuals is None else self.residuals.max,
            "backend": self.backend,
            "iterations": self.iterations,
            "n_solves": 1,
            "seconds": self.seconds,
        }


@dataclass(frozen=True, eq=False)
class ShearScan:
    """tau_m over a set of principal directions.

    Attributes
    ----------
    angles
        Angles of the major axis, degrees (K,).
    tau_m
        Yield limit at each angle (K,).
    results
        The :class:`ShearResult` of every angle.
    tau_min, min_angle
        Smallest tau_m over the angles and where it is reached (degrees).
    tau_mean, tau_max
        Mean and largest tau_m over the angles (for K equally spaced angles in [0, 180) the mean
        is the angle average).
    method
        ``warm`` (one HiGHS session, tau column coefficients changed in place) or ``cold``.
    warm_cold_gap
        |warm - cold| tau_m at the minimising angle (0 for cold scans), after the check.
    residuals
        Worst residual components over all returned networks.
    backend, iterations, seconds
        Provenance; seconds is the wall time of the whole scan.
    """

    angles: np.ndarray
    tau_m: np.ndarray
    results: tuple[ShearResult, ...]
    tau_min: float
    min_angle: float
    tau_mean: float
    tau_max: float
    method: str
    warm_cold_gap: float
    residuals: Residuals | None
    backend: str
    iterations: int
    seconds: float

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready figures."""
        statuses = {r.status for r in self.results}
        return {
            "angles": self.angles.tolist(),
            "tau_m": self.tau_m.tolist(),
            "min": self.tau_min,
            "min_angle": self.min_angle,
            "mean": self.tau_mean,
            "max": self.tau_max,
            "pressure": self.results[0].pressure,
            "mu": self.results[0].mu,
            "status": "optimal" if statuses == {"optimal"} else "unbounded",
            "residuals": None if self.residuals is None else self.residuals.as_dict(),
            "max_residual": None if self.residuals is None else self.residuals.max,
            "method": self.method,
            "warm_cold_gap": self.warm_cold_gap,
            "backend": self.backend,
            "iterations": self.iterations,
            "n_solves": len(self.results),
            "seconds": self.seconds,
        }


def tau_upper_bound(dim: int, mu: float = 0.0) -> float:
    """A bound on tau_m that every network of spheres obeys (see the module docstring).

    Frictionless: 1 (sigma is positive semidefinite). Frictional: ``(d / 2) sqrt(1 + mu^2)``.
    """
    return 1.0 if mu <= 0 else 0.5 * dim * float(np.sqrt(1.0 + mu * mu))


def friction_label(mu: float) -> str:
    """``mu = 0.3`` or ``frictionless``, for messages."""
    return f"mu = {mu:g}" if mu > 0 else "frictionless"


def principal_axes(dim: int, angle_deg: float, frame: Any = None) -> np.ndarray:
    """Principal axes as columns (major, minor, intermediate...) for the major axis at ``angle_deg``.

    ``frame`` is an orthogonal d x d matrix (columns f0, f1, ...; default identity); the major
    axis is ``cos(phi) f0 + sin(phi) f1``, the minor ``-sin(phi) f0 + cos(phi) f1``.
    """
    if frame is None:
        f = np.eye(dim)
    else:
        try:
            f = np.asarray(frame, dtype=float)
        except (TypeError, ValueError):
            raise ModelError(f"the principal frame must be a {dim} x {dim} matrix of numbers") from None
        if f.shape != (dim, dim) or not np.all(np.isfinite(f)):
            raise ModelError(f"the principal frame must be a finite {dim} x {dim} matrix, got shape {f.shape}")
        if not np.allclose(f.T @ f, np.eye(dim), rtol=0, atol=1e-9):
            raise ModelError("the principal frame must be orthogonal (its columns orthonormal)")
    try:
        phi = np.radians(float(angle_deg))
    except (TypeError, ValueError):
        raise ModelError(f"the angle must be a number of degrees, got {angle_deg!r}") from None
    if not np.isfinite(phi):
        raise ModelError(f"the angle must be finite, got {angle_deg!r}")
    axes = f.copy()
    axes[:, 0] = np.cos(phi) * f[:, 0] + np.sin(phi) * f[:, 1]
    axes[:, 1] = -np.sin(phi) * f[:, 0] + np.cos(phi) * f[:, 1]
    return axes


def unit_shear(axes: np.ndarray) -> np.ndarray:
    """``D = u u^T - v v^T`` from the principal axes (columns: major u, minor v, ...)."""
    u, v = axes[:, 0], axes[:, 1]
    return np.outer(u, u) - np.outer(v, v)


# ====================================================================== the LP
class _ShearLP:
    """The force model plus the tau column; ``y = tau * tau_scale`` is the solver's variable.

    The model's stress rows read ``A_s x = V p delta_ab / (F L)`` (scaled); with the extra column
    they read ``A_s x - y D_ab = V p delta_ab / (F L)`` where ``tau_scale = V p / (F L)``, so the
    tau column has O(1) entries.
    """

    def __init__(self, model: ForceModel, solver: str, options: SolverOptions | None, method: str):
        self.model = model
        net = model.network
        self.dim = net.dim
        self.pressure = float(np.trace(model.stress)) / self.dim
        self.tau_scale = net.volume * self.pressure / (model.force_scale * model.length_scale)
        pairs = stress_pairs(self.dim)
        label_row = {lab: k for k, lab in enumerate(model.eq_labels)}
        rows, extra = [], 0
        for a, b in pairs:
            lab = f"stress {'xyzw'[a]}{'xyzw'[b]}"
            if lab in label_row:
                rows.append(label_row[lab])
            else:  # dropped by the model: no contact contributes; the row still constrains tau
                rows.append(model.A_eq.shape[0] + extra)
                extra += 1
        self.pairs = pairs
        self.rows = np.asarray(rows, dtype=np.int64)
        self.n_extra = extra
        self.col = model.n_vars
        self.options = options or SolverOptions()
        self.method = method
        self.solver = solver
        self.backend = get_backend(solver, model)
        self.session: Session | None = None
        self.solves = 0

    # ------------------------------------------------------------------ problem
    def column(self, shear: np.ndarray) -> np.ndarray:
        return np.array([-shear[a, b] for a, b in self.pairs])

    def problem(self, shear: np.ndarray) -> ConicProblem:
        m = self.model
        n_eq = m.A_eq.shape[0]
        A = sp.vstack([m.A_eq, sp.csr_matrix((self.n_extra, m.n_vars))], format="csr")
        col = sp.csr_matrix((self.column(shear), (self.rows, np.zeros(len(self.rows), dtype=np.int64))),
                            shape=(n_eq + self.n_extra, 1))
        extra_labels = tuple(f"stress {'xyzw'[a]}{'xyzw'[b]} (tau only)" for (a, b), r in zip(self.pairs, self.rows)
                             if r >= n_eq)
        return ConicProblem(
            A_eq=sp.hstack([A, col], format="csr"),
            b_eq=np.concatenate([m.b_eq, np.zeros(self.n_extra)]),
            G=sp.hstack([m.G, sp.csr_matrix((m.G.shape[0], 1))], format="csr"),
            h=m.h,
            lb=np.append(m.lb, 0.0),
            ub=np.append(m.ub, np.inf),
            soc_normal=m.soc_normal,
            soc_tangent=m.soc_tangent,
            mu=m.mu,
            eq_labels=tuple(m.eq_labels) + extra_labels,
            ineq_labels=tuple(m.ineq_labels),
            imposed={"pressure": self.pressure, "mu": m.mu},
        )

    def open(self, shear: np.ndarray, cold: bool = False) -> None:
        """Point the session at ``shear``: change coefficients in the warm session, or open a new one."""
        inner = getattr(self.session, "inner", self.session)  # a friction-scaled session wraps the solver's
        warm_ok = self.method == "warm" and not cold and isinstance(inner, HighsSession)
        problem = self.problem(shear)
        if warm_ok:
            self.session.change_coefficients(self.rows, self.col, self.column(shear))
            self.session.model = problem  # what verification checks against
            return
        # small friction: solved in ft / mu and the shear column as it is (fneopt.solve.scaled), verified here in
        # the model's units (unscaled, Clarabel's optimum at mu = 1e-8 broke |ft| <= mu fn by 1.9 mu <f>)
        D = np.append(friction_metric(self.model), 1.0)
        backend = HighsBackend() if isinstance(self.backend, HighsBackend) and not problem.has_cones else self.backend
        self.session = open_scaled(backend, problem, self.options, D)

    # ------------------------------------------------------------------ solves
    def solve(self, sense: float) -> Outcome:
        """Minimise ``sense * y``; returns the raw outcome."""
        c = np.zeros(self.col + 1)
        c[self.col] = sense
        self.solves += 1
        return self.session.minimize(c)

    def objective(self, sense: float) -> np.ndarray:
        c = np.zeros(self.col + 1)
        c[self.col] = sense
        return c


def build_shear_model(network: Network, *, mu: float | None = None, pressure: float | None = None,
                      cone: Any = None) -> ForceModel:
    """The force model at isotropic ``pressure`` that :func:`max_shear` starts from.

    As :func:`fneopt.model.build_model`, but an open network is a ModelError and a load that no
    network balances (found while building) is an InfeasibleError saying that the network cannot
    carry isotropic pressure.
    """
    if not network.periodic:
        raise ModelError("the yield limit needs a periodic cell (a stress is imposed); this network has open boundaries")
    try:
        return build_model(network, mu=mu, pressure=pressure, cone=cone)
    except InfeasibleError as exc:
        detail = str(exc).removeprefix("infeasible: ")
        p = "" if pressure is None else f" p = {pressure:.6g}"
        raise InfeasibleError(f"{network.source} cannot carry the isotropic pressure{p}: {detail}") from None


def _as_model(network_or_model: Network | ForceModel, mu: float | None, pressure: float | None,
              cone: Any) -> ForceModel:
    if isinstance(network_or_model, ForceModel):
        model = network_or_model
        if mu is not None or pressure is not None or cone is not None:
            raise ModelError("mu, pressure and cone are taken from the model: give them only with a network")
    elif isinstance(network_or_model, Network):
        model = build_shear_model(network_or_model, mu=mu, pressure=pressure, cone=cone)
    else:
        raise ModelError(f"expected a Network or a ForceModel, got {type(network_or_model).__name__}")
    if model.stress is None:
        raise ModelError("the yield limit needs a periodic cell with an imposed pressure; this model has none")
    d = model.dim
    p = float(np.trace(model.stress)) / d
    if not p > 0 or not np.allclose(model.stress, p * np.eye(d), rtol=0, atol=1e-12 * p):
        raise ModelError("the yield limit starts from isotropic pressure: build the model with pressure=..., "
                         f"not the stress {np.asarray(model.stress).tolist()}")
    return model


def _infeasible(lp: _ShearLP, angle: float, perpendicular: bool) -> InfeasibleError:
    model = lp.model
    what = (f"{model.network.source} ({model.n_contacts} load-bearing contacts, "
            f"{friction_label(model.mu)}) cannot carry the isotropic pressure "
            f"p = {lp.pressure:.6g}")
    if perpendicular:
        return InfeasibleError(what + f"; with the major axis at {angle - 90:g} degrees it carries only shears tau > 0")
    return InfeasibleError(what + f", nor any shear of it with the major axis at {angle:g} degrees")


def _isotropic_certificate(lp: _ShearLP, a: ShearResult, b: ShearResult, tol: VerifyTolerance) -> None:
    """Verify the isotropic network made of the optima at phi and phi + 90 degrees.

    They carry ``p (I + t_a D)`` and ``p (I - t_b D)``; the combination with weights
    ``t_b / (t_a + t_b)`` and ``t_a / (t_a + t_b)`` carries ``p I`` (the feasible set is convex).
    """
    model = lp.model
    if not (np.isfinite(a.tau_m) and np.isfinite(b.tau_m)):
        return  # both directions feasible: 0 lies between them by convexity; no finite pair to combine
    total = a.tau_m + b.tau_m
    wa = 0.5 if total <= 0 else b.tau_m / total
    x = wa * model.scaled(a.fn, a.ft) + (1 - wa) * model.scaled(b.fn, b.ft)
    res = model.verify(x)
    if max(res.force_balance, res.torque_balance, res.stress) > tol.balance or \
            max(res.nonnegativity, res.coulomb) > tol.constraint:
        raise VerificationError(f"the isotropic network combined from the optima at {a.angle:g} and {b.angle:g} "
                                f"degrees has residuals {res.as_dict()} above tolerance")


def _maximise(lp: _ShearLP, angle: float, axes: np.ndarray, tol: VerifyTolerance, retry_cold: bool) -> ShearResult:
    """One verified maximisation at the current session state; a failed hot start is re-solved cold."""
    model = lp.model
    shear = unit_shear(axes)
    c = lp.objective(-1.0)
    start = time.perf_counter()
    try:
        out = lp.solve(-1.0)
        if out.status is Status.UNKNOWN and out.raw_status == "kUnboundedOrInfeasible":
            # HiGHS presolve could not tell: a feasibility solve (zero objective) decides
            check = lp.solve(0.0)
            if check.status is Status.INFEASIBLE:
                raise InfeasibleError("no tau >= 0 along this direction")
            if check.status is Status.OPTIMAL:
                out = Outcome(Status.UNBOUNDED, out.raw_status, None, -np.inf, out.iterations, out.seconds)
        sol = verify_outcome(lp.session.model, out, c, lp.session.backend, tol)
        if sol.status is Status.OPTIMAL:
            result = _result(lp, angle, axes, shear, sol.x, sol.backend, sol.iterations, time.perf_counter() - start)
            if result.residuals.max > max(tol.balance, tol.constraint):
                raise VerificationError(f"{sol.backend} returned a force network with residuals "
                                        f"{result.residuals.as_dict()} against the stress it should carry")
            return result
    except (SolverError, VerificationError, InfeasibleError):
        if not retry_cold:
            raise
        lp.open(shear, cold=True)
        return _maximise(lp, angle, axes, tol, retry_cold=False)
    net = model.network
    d, m = net.dim, model.n_contacts
    return ShearResult(np.inf, float(angle), lp.pressure, model.mu, np.full((d, d), np.nan), axes,
                       net.contact_id, net.grain_id[net.i], net.grain_id[net.j], np.full(m, np.nan),
                       np.full((m, model.n_tangential), np.nan), "unbounded", None, sol.backend, sol.iterations,
                       time.perf_counter() - start)


def _solve(lp: _ShearLP, angle: float, axes: np.ndarray, tol: VerifyTolerance, perpendicular: bool = False,
           cold: bool = False) -> ShearResult:
    """Point the session at ``axes`` and maximise; infeasibility means no isotropic network exists."""
    lp.open(unit_shear(axes), cold=cold)
    try:
        return _maximise(lp, angle, axes, tol, retry_cold=isinstance(lp.session, HighsSession) and not cold)
    except InfeasibleError:
        raise _infeasible(lp, angle, perpendicular) from None


def _result(lp: _ShearLP, angle: float, axes: np.ndarray, shear: np.ndarray, x: np.ndarray, backend: str,
            iterations: int, seconds: float) -> ShearResult:
    model = lp.model
    tau = max(0.0, float(x[lp.col]) / lp.tau_scale)
    xf = np.asarray(x[: lp.col])
    stress = lp.pressure * (np.eye(lp.dim) + tau * shear)
    carried = replace(model, stress=stress, imposed={**model.imposed, "stress": stress.tolist()})
    residuals = carried.verify(xf)
    fn, ft = model.split(xf)
    net = model.network
    return ShearResult(tau, float(angle), lp.pressure, model.mu, stress, axes, net.contact_id,
                       net.grain_id[net.i], net.grain_id[net.j], fn, ft, "optimal", residuals, backend,
                       iterations, seconds)


def _tolerance(lp: _ShearLP, tolerance: VerifyTolerance | None) -> VerifyTolerance:
    if tolerance is not None:
        return tolerance
    return VerifyTolerance(lp.backend.default_verify, lp.backend.default_verify)


def _check_method(method: str) -> None:
    if method not in SCAN_METHODS:
        raise ModelError(f"method must be one of {', '.join(SCAN_METHODS)}, got {method!r}")


# ====================================================================== public API
def max_shear(
    network_or_model: Network | ForceModel,
    *,
    mu: float | None = None,
    pressure: float | None = None,
    angle_deg: float = 45.0,
    frame: Any = None,
    cone: Any = None,
    solver: str = "auto",
    options: SolverOptions | None = None,
    tolerance: VerifyTolerance | None = None,
) -> ShearResult:
    """The yield limit tau_m along one principal direction, by one maximisation at fixed pressure.

    Parameters
    ----------
    network_or_model
        A periodic :class:`~fneopt.network.Network` (then ``mu``, ``pressure`` and ``cone`` build
        the model, rattlers pruned) or a :class:`~fneopt.model.ForceModel` built at isotropic
        pressure (then those three must be None).
    mu
        Coulomb friction coefficient; None or 0 is frictionless.
    pressure
        p = tr(sigma) / d, force / length^(d-1); None: build_model's default (<f> = 1 by length).
    angle_deg
        Angle phi of the major principal axis from the frame's first axis (x by default), degrees.
        tau_m(phi) has period 180 degrees.
    frame
        Orthogonal d x d matrix whose first two columns span the shear plane (default identity:
        the xy-plane); see :func:`principal_axes`.
    cone
        3D friction: a :class:`~fneopt.model.ConeApproximation` (default the exact cone: SOCP).
    solver
        Backend name (``auto``: :func:`fneopt.solve.get_backend` picks HiGHS frictionless, Clarabel
        with friction).
    options, tolerance
        Solver options, and the residuals the force network must pass (default: the backend's).

    Returns
    -------
    ShearResult
        tau_m, the maximising force network, verified against the stress it carries. Two
        maximisations run (phi, then phi + 90 degrees warm in the same session): together they
        prove and verify that the network carries isotropic pressure.

    Raises
    ------
    ModelError
        Open boundaries, a model built at an anisotropic stress, a bad frame or angle.
    InfeasibleError
        The network cannot carry isotropic pressure p (the message says whether it can carry a
        shear of it along this direction).
    SolverError, VerificationError
        The solver failed, also after a cold re-solve.
    """
    model = _as_model(network_or_model, mu, pressure, cone)
    axes = principal_axes(model.dim, angle_deg, frame)
    lp = _ShearLP(model, solver, options, "warm")
    tol = _tolerance(lp, tolerance)
    result = _solve(lp, float(angle_deg), axes, tol)
    partner = float(angle_deg) + 90.0
    _isotropic_certificate(lp, result, _solve(lp, partner, principal_axes(model.dim, partner, frame), tol, True), tol)
    return result


def scan_angles(k: int) -> np.ndarray:
    """``k`` equally spaced angles in [0, 180) degrees, starting at 0."""
    if not isinstance(k, (int, np.integer)) or isinstance(k, bool) or k < 1:
        raise ModelError(f"the number of scan angles must be a positive integer, got {k!r}")
    return 180.0 * np.arange(int(k)) / int(k)


def shear_scan(
    network_or_model: Network | ForceModel,
    k: int = 12,
    *,
    mu: float | None = None,
    pressure: float | None = None,
    angles: Sequence[float] | None = None,
    frame: Any = None,
    cone: Any = None,
    solver: str = "auto",
    options: SolverOptions | None = None,
    tolerance: VerifyTolerance | None = None,
    method: str = "warm",
) -> ShearScan:
    """tau_m at ``k`` equally spaced angles in [0, 180) (or at given ``angles``), and their minimum.

    Parameters
    ----------
    network_or_model, mu, pressure, frame, cone, solver, options, tolerance
        As in :func:`max_shear`.
    k
        Number of equally spaced angles (ignored when ``angles`` is given).
    angles
        Angles of the major axis, degrees.
    method
        ``warm``: with HiGHS, one session for all angles; between angles only the stress-row
        coefficients of the tau column change (``changeCoeff``) and the previous basis is the hot
        start. Every solve is verified; a failed hot start is re-solved cold, and the minimising
        angle is always re-solved cold (``warm_cold_gap``). Other backends have no warm start and
        open a session per angle. ``cold``: a new session per angle.

        Measured here (12 angles, 2D frictionless n = 1000, idle machine): near isostaticity
        (z = 4.17) warm HiGHS took 0.85 s (primal simplex 0.74 s) against 1.5 s cold (2.3k against
        16.7k simplex iterations); at z = 5.49 warm took 5.4 s (primal 11.3 s) against 6.3 s cold
        (20.6k against 37.7k iterations, the later ones dearer). Clarabel (no warm
        start) took 0.63 s and 1.3 s: for large packings ``solver="clarabel"`` is the fast choice,
        HiGHS the exact one (vertices to ~1e-15, Clarabel ~1e-8 in tau).

    Returns
    -------
    ShearScan
    """
    _check_method(method)
    start = time.perf_counter()
    model = _as_model(network_or_model, mu, pressure, cone)
    phis = scan_angles(k) if angles is None else np.asarray(angles, dtype=float).ravel()
    if phis.size == 0:
        raise ModelError("give at least one angle")
    all_axes = [principal_axes(model.dim, phi, frame) for phi in phis]
    lp = _ShearLP(model, solver, options, method)
    tol = _tolerance(lp, tolerance)
    results = [_solve(lp, float(phi), axes, tol) for phi, axes in zip(phis, all_axes)]
    offset = np.mod(phis - phis[0] - 90.0 + 1e-9, 180.0)
    partner = np.flatnonzero(offset < 2e-9)
    if partner.size:
        other = results[int(partner[0])]
    else:
        other = _solve(lp, float(phis[0]) + 90.0, principal_axes(model.dim, float(phis[0]) + 90.0, frame), tol, True)
    _isotropic_certificate(lp, results[0], other, tol)
    taus = np.array([r.tau_m for r in results])
    best = int(np.argmin(taus))
    gap = 0.0
    if method == "warm" and isinstance(lp.session, HighsSession) and np.isfinite(taus[best]):
        check = _solve(lp, float(phis[best]), all_axes[best], tol, cold=True)
        gap = abs(check.tau_m - taus[best])
        if gap > WARM_COLD_TOL:
            results[best] = check
            taus[best] = check.tau_m
            best = int(np.argmin(taus))
    worst = [r.residuals for r in results if r.residuals is not None]
    residuals = Residuals(*np.max([list(r.as_dict().values()) for r in worst], axis=0).tolist()) if worst else None
    return ShearScan(
        angles=phis,
        tau_m=taus,
        results=tuple(results),
        tau_min=float(taus[best]),
        min_angle=float(phis[best]),
        tau_mean=float(np.mean(taus)),
        tau_max=float(np.max(taus)),
        method=method,
        warm_cold_gap=float(gap),
        residuals=residuals,
        backend=results[0].backend,
        iterations=int(sum(r.iterations for r in results)),
        seconds=time.perf_counter() - start,
    )


def triangular_tau_m(angle_deg: Any) -> np.ndarray:
    """Exact tau_m of the frictionless triangular lattice (bonds at 0, 60, 120 degrees).

    ``tau_m = 1 / (2 max_k [-cos 2 (phi - theta_k)]) = 1 / (2 cos(60 deg - 2 alpha))`` with
    ``alpha`` in [0, 30] degrees the angle between the major axis and the nearest bond: 1 along a
    bond, 1/2 midway between two bonds. Derivation in ``tests/test_shear.py``.
    """
    phi = np.radians(np.asarray(angle_deg, dtype=float))
    theta = np.radians([0.0, 60.0, 120.0])
    worst = np.max(-np.cos(2 * (phi[..., None] - theta)), axis=-1)
    return 1.0 / (2.0 * worst)
