"""Umbrella sampling of the tail of P(f): windows on one linear functional, stitched into log P.

Under the flat measure, the distribution of a linear functional ``y = g . f`` (one contact's
normal force, or the pressure on one grain) restricted to a window ``a <= y <= b`` is P(y) on
[a, b] up to a constant. Sampling the polytope with the window's two extra rows therefore gives
P(y) in each window to within a factor Z_i; overlapping windows fix the ratios of the Z_i (van
Eerd, Ellenbroek, van Hecke, Snoeijer, Vlugt, PRE 75, 060302, 2007, reached P ~ 1e-45 this way).
Windows adapt to the slope of P (see :func:`umbrella`), so that each overlap is well populated
from both sides however steep the tail.

Only linear constraints are handled (frictionless and 2D frictional models; 3D friction through
a pyramid approximation of the cone). Each window is sampled in the hull coordinates of the full
polytope, with its own Chebyshev centre as start.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fneopt.errors import ModelError
from fneopt.model import ForceModel
from fneopt.polytope import ReducedPolytope, reduce, solve_with_fallback
from fneopt.sampling.diagnostics import ess_bulk
from fneopt.sampling.sampler import sample
from fneopt.solve import ConicProblem, Status


@dataclass(frozen=True)
class UmbrellaResult:
    """Stitched distribution of one functional, as points (one per histogram bin of the windows).

    Attributes
    ----------
    centers, widths
        Bin centres and widths of y / <y>, sorted by centre.
    log_density
        Natural log of the density of y / <y> at each point.
    log_error
        One-sigma error of ``log_density`` (the window's chained normalisation included).
    mean
        The scale y was divided by: <y> under the stitched P unless given, force units.
    y_max
        Largest value y can take (from an LP), force units.
    windows
        (a, b) of every window, force units.
    log_norms
        Log normalisation ``log Z_i`` of every window (``P = Z_i p_i`` on window i), unscaled.
    draws
        Draws per window.
    """

    centers: np.ndarray
    widths: np.ndarray
    log_density: np.ndarray
    log_error: np.ndarray
    mean: float
    y_max: float
    windows: tuple[tuple[float, float], ...]
    log_norms: np.ndarray
    draws: int


def contact_functional(model: ForceModel, contact: int) -> np.ndarray:
    """``g`` (n_vars,) with ``g . x * force_scale`` the normal force of input contact ``contact``."""
    where = np.flatnonzero(model.network.contact_id == contact)
    if where.size == 0:
        raise ModelError(f"contact {contact} is not load-bearing (pruned or out of range)")
    g = np.zeros(model.n_vars)
    g[model.columns("n")[where[0]]] = 1.0
    return g


def grain_pressure_functional(model: ForceModel, grain: int) -> np.ndarray:
    """``g`` with ``g . x * force_scale`` the pressure p_i = sum of fn on input grain ``grain``."""
    net = model.network
    where = np.flatnonzero(net.grain_id == grain)
    if where.size == 0:
        raise ModelError(f"grain {grain} is not load-bearing (pruned or out of range)")
    g = np.zeros(model.n_vars)
    mine = (net.i == where[0]) | (net.j == where[0])
    g[model.columns("n")[mine]] = 1.0
    return g


def functional_range(model: ForceModel, functional: np.ndarray, reduced: ReducedPolytope | None = None
                     ) -> tuple[float, float]:
    """Smallest and largest value of ``y = g . f`` over the polytope (two LPs), force units."""
    poly = reduced if reduced is not None else reduce(model)
    g = np.asarray(functional, dtype=float)
    gw = poly.basis.T @ g
    y0 = float(g @ poly.x0)
    return ((_extreme(poly, gw, 1.0) + y0) * model.force_scale, (_extreme(poly, gw, -1.0) + y0) * model.force_scale)


def _extreme(poly: ReducedPolytope, gw: np.ndarray, sense: float) -> float:
    problem = ConicProblem.from_arrays(G=poly.G, h=poly.h, n_vars=poly.dim)
    sol, _ = solve_with_fallback(problem, sense * gw)
    if sol.status is not Status.OPTIMAL:
        raise ModelError("the functional is unbounded on the polytope")
    return float(gw @ sol.x)


def umbrella(model: ForceModel, functional: np.ndarray, *, windows: int = 10, draws: int = 2000,
             bins_per_window: int = 8, chains: int = 4, seed: int | np.random.Generator, scale: float | None = None,
             max_windows: int = 200, stop: float | None = None, reduced: ReducedPolytope | None = None
             ) -> UmbrellaResult:
    """Umbrella-sample ``y = g . f`` from its smallest to its largest value in adaptive windows.

    Parameters
    ----------
    model
        The force model (linear constraints only).
    functional
        ``g`` over the model's scaled variables (:func:`contact_functional`,
        :func:`grain_pressure_functional`); y is in force units.
    windows
        The widest window is ``(y_max - y_min) / windows``.
    draws, chains, seed
        Draws per window (over all chains), chains, and the random seed (or Generator).
    bins_per_window
        Histogram bins per window (the points of the result).
    scale
        Divide y by this (force units) instead of its mean under the stitched P (e.g. the known
        <f> = force_scale of a lattice); the stitched mean carries the statistical error of the
        window normalisations.
    max_windows
        Stop after this many windows even if y_max is not reached.
    stop
        Stop once a window reaches this value of y (force units; default y_max). Near y_max P
        vanishes like a power of (y_max - y) and the windows shrink, so tail fits that stay below
        the finite-size cutoff can save most windows.
    reduced
        A precomputed :func:`fneopt.polytope.reduce` of ``model``.

    Notes
    -----
    Window i is ``[a_i, a_i + width_i]``; the next starts at the median of window i's draws, so
    the overlap holds half of them, and its width is 8 (median - a_i), capped at the widest: where
    P falls steeply, windows shrink to a few decay lengths. Normalisations chain through the
    overlaps, ``Z_{i+1} / Z_i = f_i / f_{i+1}`` with ``f`` the fraction of each window's draws in
    the overlap; the variance of ``log f`` is ``(1 - f) / (f n_eff)`` with ``n_eff`` the draws
    times the window's ESS / draws of y. Each window reports the bins below the next window's
    start, and P is normalised over the windows.
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    poly = reduced if reduced is not None else reduce(model)
    if len(poly.cones):
        raise ModelError("umbrella sampling takes linear constraints only: use a pyramid for 3D friction")
    g = np.asarray(functional, dtype=float)
    gw = poly.basis.T @ g                     # y / force_scale = g . x0 + gw . w
    y0 = float(g @ poly.x0)
    lo = _extreme(poly, gw, 1.0) + y0
    hi = _extreme(poly, gw, -1.0) + y0
    span = hi - lo
    if span <= 1e-12 * max(1.0, abs(hi)):
        raise ModelError("the functional is constant on the polytope")
    widest = span / windows
    end = hi if stop is None else min(hi, float(stop) / model.force_scale)
    a, width = lo, widest
    wins: list[tuple[float, float, np.ndarray, float]] = []
    for _ in range(max_windows):
        b = min(a + width, hi)
        G = np.vstack([poly.G, gw[None, :], -gw[None, :]])
        h = np.concatenate([poly.h, [b - y0], [-(a - y0)]])
        res = sample(ConicProblem.from_arrays(G=G, h=h, n_vars=poly.dim), draws, seed=rng, chains=chains, warn=False)
        y = y0 + res.x @ gw
        ess = float(np.nanmin(ess_bulk((y0 + res.draws() @ gw)[:, :, None])))
        wins.append((a, b, y, min(max(ess, 1.0) / len(y), 1.0)))
        if b >= end - 1e-9 * span:
            break
        nxt = float(np.median(y))
        nxt = min(max(nxt, a + 1e-6 * span), b - 1e-9 * span)
        width = min(widest, 8.0 * (nxt - a))
        a = nxt
    # chained normalisations
    log_z = np.zeros(len(wins))
    var_z = np.zeros(len(wins))
    for i in range(len(wins) - 1):
        a_next, b_i = wins[i + 1][0], wins[i][1]
        y_i, r_i = wins[i][2], wins[i][3]
        y_n, r_n = wins[i + 1][2], wins[i + 1][3]
        f_i = max(np.mean(y_i >= a_next), 1.0 / len(y_i))
        f_n = max(np.mean(y_n <= b_i), 1.0 / len(y_n))
        log_z[i + 1] = log_z[i] + np.log(f_i) - np.log(f_n)
        var_z[i + 1] = var_z[i] + (1 - f_i) / (f_i * len(y_i) * r_i) + (1 - f_n) / (f_n * len(y_n) * r_n)
    centers, widths, logp, err = [], [], [], []
    total = first_moment = 0.0
    for i, (a_i, b_i, y, ratio) in enumerate(wins):
        top = wins[i + 1][0] if i + 1 < len(wins) else b_i
        edges = np.linspace(a_i, b_i, bins_per_window + 1)
        counts, _ = np.histogram(y, bins=edges)
        mid = 0.5 * (edges[1:] + edges[:-1])
        keep = (mid < top) | (i + 1 == len(wins))
        keep &= counts > 0
        dw = edges[1] - edges[0]
        centers += mid[keep].tolist()
        widths += [dw] * int(keep.sum())
        logp += (log_z[i] + np.log(counts[keep] / (len(y) * dw))).tolist()
        err += np.sqrt(var_z[i] + 1.0 / (counts[keep] * ratio)).tolist()
        own = y < top if i + 1 < len(wins) else np.ones(len(y), dtype=bool)
        total += np.exp(log_z[i]) * np.mean(own)
        first_moment += np.exp(log_z[i]) * np.sum(y[own]) / len(y)
    order = np.argsort(centers)
    centers_y = np.asarray(centers)[order]
    mean = first_moment / total if scale is None else float(scale) / model.force_scale
    force = model.force_scale
    return UmbrellaResult(
        centers=centers_y / mean, widths=np.asarray(widths)[order] / mean,
        log_density=np.asarray(logp)[order] - np.log(total) + np.log(mean), log_error=np.asarray(err)[order],
        mean=mean * force, y_max=hi * force, windows=tuple((w[0] * force, w[1] * force) for w in wins),
        log_norms=log_z, draws=int(draws),
    )
