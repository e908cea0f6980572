"""Moved to :mod:`fneopt.polytope` (its own layer between the solve layer and the analyses).

This module re-exports it for old imports (``from fneopt.sampling.polytope import reduce``); new
code imports :mod:`fneopt.polytope`.
"""

from fneopt.polytope import (  # noqa: F401
    DENSE_HULL_LIMIT,
    FALLBACK_TOLERANCE,
    IMPLICIT_THRESHOLD,
    RANK_RTOL,
    ImplicitEqualities,
    LinearForm,
    ReducedPolytope,
    Target,
    affine_hull,
    fallback_backend,
    find_implicit_equalities,
    linear_form,
    pick_backend,
    reduce,
    solve_with_fallback,
    zero_force_contacts,
)
