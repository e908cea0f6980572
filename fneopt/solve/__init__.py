"""Solver backends and the verified solve.

``get_backend(name)`` returns one of ``highs``, ``clarabel``, ``osqp``, ``cvxpy`` (cvxpy with
Clarabel) or ``cvxpy-highs``. ``auto`` picks HiGHS for frictionless LPs and Clarabel for
frictional models: on a 300-disk packing at mu = 0.5 the warm-started simplex needed ~2000
iterations per re-solve (0.4-0.6 s) against 0.16 s for one Clarabel solve; frictionless, HiGHS
took 9 ms per re-solve against 12 ms.
"""

from __future__ import annotations

from fneopt.errors import ModelError
from fneopt.model import ForceModel
from fneopt.solve.base import Backend, Outcome, Session, SolverOptions
from fneopt.solve.clarabel_backend import ClarabelBackend
from fneopt.solve.crossover_backend import CrossoverBackend
from fneopt.solve.cvxpy_backend import CvxpyBackend
from fneopt.solve.highs_backend import HighsBackend
from fneopt.solve.osqp_backend import OsqpBackend
from fneopt.solve.problem import ConicProblem
from fneopt.solve.status import Status
from fneopt.solve.verified import Solution, VerifyTolerance, minimize, verify_outcome

BACKEND_NAMES = ("auto", "highs", "clarabel", "crossover", "osqp", "cvxpy", "cvxpy-highs")


def get_backend(name: str, model: ForceModel | None = None) -> Backend:
    """The backend called ``name``; ``auto`` needs the model to choose (HiGHS unless it has cones)."""
    key = name.lower()
    if key == "auto":
        frictional = model is not None and (model.has_cones or model.G.shape[0] > 0)
        return ClarabelBackend() if frictional else HighsBackend()
    if key == "highs":
        return HighsBackend()
    if key == "clarabel":
        return ClarabelBackend()
    if key == "crossover":
        return CrossoverBackend()
    if key == "osqp":
        return OsqpBackend()
    if key == "cvxpy":
        return CvxpyBackend("CLARABEL")
    if key == "cvxpy-highs":
        return CvxpyBackend("HIGHS")
    raise ModelError(f"unknown solver {name!r}; choose one of {', '.join(BACKEND_NAMES)}")


__all__ = [
    "BACKEND_NAMES",
    "Backend",
    "ConicProblem",
    "Outcome",
    "Session",
    "Solution",
    "SolverOptions",
    "Status",
    "VerifyTolerance",
    "get_backend",
    "minimize",
    "verify_outcome",
]
