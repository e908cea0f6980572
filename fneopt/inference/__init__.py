"""Force inference: the balanced force network nearest to a measured one.

- :mod:`~fneopt.inference.fit`: :func:`infer_forces` (weighted least squares over the force
  network ensemble; exact or soft balance, candidate contacts, gravity) and its model;
- :mod:`~fneopt.inference.qp`: the least-squares problem, its OSQP / Clarabel solves and the
  active-set polish;
- :mod:`~fneopt.inference.result`: :class:`InferenceResult` (table, misfit by part, residuals);
- :mod:`~fneopt.inference.candidates`: unlisted pairs close enough to touch;
- :mod:`~fneopt.inference.imbalance`: per-grain imbalance of a measurement, its map and summary.
"""

from fneopt.inference.candidates import candidate_pairs, with_candidates
from fneopt.inference.fit import (
    BALANCE_TOL,
    CANDIDATE_WEIGHT,
    SOLVERS,
    infer_forces,
    inference_model,
    love_weber_stress,
    measured_components,
    measurement_counts,
    with_gravity,
)
from fneopt.inference.imbalance import grain_imbalance, imbalance_summary, plot_imbalance
from fneopt.inference.qp import FitProblem, fit_problem, polish
from fneopt.inference.result import InferenceResult

__all__ = [
    "BALANCE_TOL", "CANDIDATE_WEIGHT", "SOLVERS", "FitProblem", "InferenceResult", "candidate_pairs", "fit_problem",
    "grain_imbalance", "imbalance_summary", "infer_forces", "inference_model", "love_weber_stress",
    "measured_components", "measurement_counts", "plot_imbalance", "polish", "with_candidates", "with_gravity",
]
