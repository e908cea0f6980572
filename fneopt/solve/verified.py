"""Turn a backend outcome into a verified solution or a typed error."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fneopt.errors import InfeasibleError, SolverError, VerificationError
from fneopt.model import ForceModel, Residuals, imposed_description
from fneopt.solve.base import Outcome, Session
from fneopt.solve.duality import dual_infeasibility, upper_bound
from fneopt.solve.status import Status


@dataclass(frozen=True)
class VerifyTolerance:
    """Largest accepted residuals (relative, see :class:`fneopt.model.Residuals`).

    The defaults accept what an interior-point solver at tolerance 1e-9 reaches on packings of
    10^4 grains; simplex vertices are typically exact to 1e-12.
    """

    balance: float = 1e-6
    constraint: float = 1e-6


@dataclass(frozen=True)
class Solution:
    """A verified optimum of one objective.

    Attributes
    ----------
    status
        OPTIMAL, or UNBOUNDED (then ``x`` is None and ``objective`` is -inf).
    x
        Scaled variables (see :class:`fneopt.model.ForceModel`).
    objective
        ``c @ x`` in scaled units.
    residuals
        The verification figures of ``x``.
    backend, raw_status, iterations, seconds
        Provenance.
    gap
        ``objective`` minus the lower bound that the solver's multipliers prove by weak duality
        (:func:`fneopt.solve.duality.upper_bound`), scaled units: the optimum lies in
        ``[objective - gap, objective]``. NaN where the backend gives no multipliers (OSQP, cvxpy)
        or the target is not a force model.
    """

    status: Status
    x: np.ndarray | None
    objective: float
    residuals: Residuals | None
    backend: str
    raw_status: str
    iterations: int
    seconds: float
    gap: float = float("nan")


def describe_imposed(model: ForceModel) -> str:
    """The one message of an empty set (:func:`fneopt.model.imposed_description`), the loads in the input's units."""
    return imposed_description(model.imposed, model.mu if hasattr(model, "network") else None)


def infeasible_error(model: ForceModel, outcome: Outcome) -> InfeasibleError:
    rows: tuple[str, ...] = ()
    if outcome.farkas_eq is not None and len(outcome.farkas_eq) == len(model.eq_labels):
        weight = np.abs(outcome.farkas_eq)
        if weight.max(initial=0) > 0:
            top = np.argsort(-weight)[:3]
            rows = tuple(model.eq_labels[k] for k in top if weight[k] > 1e-9 * weight.max())
    return InfeasibleError(describe_imposed(model), rows)


def verify_outcome(model: ForceModel, outcome: Outcome, c: np.ndarray, backend: str,
                   tolerance: VerifyTolerance | None = None, gap_tolerance: float = float("inf")) -> Solution:
    """Check the status, then the residuals of the returned point, then its duality gap.

    With a finite ``gap_tolerance`` (simplex sessions) the multipliers must prove the optimum by the
    solver's own standard: dual feasible to :data:`DUAL_INFEASIBILITY_TOL` and a dual objective equal
    to the primal one within ``gap_tolerance`` relative to ``max(1, |objective|)`` (a wrong hot start
    fails this). The certified gap is reported in every case (:attr:`Solution.gap`).

    Raises
    ------
    InfeasibleError
        The solver proved infeasibility.
    SolverError
        Any status other than optimal, infeasible or unbounded.
    VerificationError
        An 'optimal' point whose residuals exceed ``tolerance``, or (finite ``gap_tolerance``) whose
        multipliers do not prove it optimal.
    """
    tol = tolerance or VerifyTolerance()
    if outcome.status is Status.INFEASIBLE:
        raise infeasible_error(model, outcome)
    if outcome.status is Status.UNBOUNDED:
        return Solution(Status.UNBOUNDED, None, -np.inf, None, backend, outcome.raw_status,
                        outcome.iterations, outcome.seconds)
    if outcome.status is not Status.OPTIMAL or outcome.x is None:
        raise SolverError(backend, outcome.status.value, f"raw status {outcome.raw_status!r}")
    res = model.verify(outcome.x)
    balance = max(res.force_balance, res.torque_balance, res.stress)
    constraint = max(res.nonnegativity, res.coulomb)
    if balance > tol.balance or constraint > tol.constraint:
        raise VerificationError(
            f"{backend} returned a point with residuals {res.as_dict()} above tolerance "
            f"(balance {tol.balance:g}, constraints {tol.constraint:g})")
    objective = float(np.dot(c, outcome.x))
    gap = duality_gap(model, outcome, c, objective)
    if np.isfinite(gap_tolerance) and isinstance(model, ForceModel):  # also where the certified gap is infinite
        _check_optimality(model, outcome, c, objective, backend, gap_tolerance)
    return Solution(Status.OPTIMAL, outcome.x, objective, res, backend, outcome.raw_status,
                    outcome.iterations, outcome.seconds, gap)


#: wrong-sign reduced costs accepted in a simplex optimum: 10x HiGHS's default dual feasibility tolerance
DUAL_INFEASIBILITY_TOL = 1e-6


def _check_optimality(model: ForceModel, outcome: Outcome, c: np.ndarray, objective: float, backend: str,
                      tolerance: float) -> None:
    """A simplex 'optimal' must be optimal by the solver's own standard: its multipliers dual feasible
    (to :data:`DUAL_INFEASIBILITY_TOL`) and their dual objective equal to the primal one (``tolerance``
    relative). A stale or wrong hot start fails one of the two."""
    if outcome.dual_eq is None:
        raise VerificationError(f"{backend} returned 'optimal' without multipliers: nothing proves it")
    minus_c = -np.asarray(c, dtype=float)
    worst = dual_infeasibility(model, minus_c, outcome.dual_eq, outcome.dual_ineq)
    dual_value = float(np.dot(model.b_eq, outcome.dual_eq))
    if outcome.dual_ineq is not None and model.G.shape[0]:
        dual_value += float(np.dot(model.h, np.maximum(outcome.dual_ineq, 0.0)))
    mismatch = abs(-objective - dual_value)
    if worst > DUAL_INFEASIBILITY_TOL or mismatch > tolerance * max(1.0, abs(objective)):
        raise VerificationError(
            f"{backend} returned 'optimal' but its multipliers do not prove it: dual infeasibility {worst:.3g} "
            f"(tolerance {DUAL_INFEASIBILITY_TOL:g}), primal {objective:.12g} against dual {-dual_value:.12g}")


def duality_gap(model: ForceModel, outcome: Outcome, c: np.ndarray, objective: float) -> float:
    """``objective`` minus the weak-duality lower bound of ``min c @ x`` from the outcome's multipliers.

    NaN without multipliers, for targets other than force models, or where the certificate is not
    finite (an open network whose forces have no bound from the model itself).
    """
    if outcome.dual_eq is None or not isinstance(model, ForceModel):
        return float("nan")
    lower = -float(upper_bound(model, -np.asarray(c, dtype=float), outcome.dual_eq, outcome.dual_ineq))
    return objective - lower if np.isfinite(lower) else float("nan")


def minimize(session: Session, c: np.ndarray, tolerance: VerifyTolerance | None = None) -> Solution:
    """Minimise ``c @ x`` in an open session and verify the answer."""
    outcome = session.minimize(c)
    return verify_outcome(session.model, outcome, c, session.backend, tolerance, session.gap_tolerance)
