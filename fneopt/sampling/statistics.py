"""Statistics of flat-measure samples: P(f), P(p), angle-resolved forces, and eta_1, eta_2.

Inputs are the arrays a sampling run writes (``fn`` of shape (S, M) in input contact order, ``ft``
(S, M, d - 1), ``chain`` (S,)) plus the network they belong to, so that saved ``samples.npz``
files can be analysed without re-running anything. Forces are in the units of the samples.

Errors of histograms: draws of a Markov chain are correlated, so counting (Poisson) errors are
too small; with two or more chains the error of each bin is the standard error of the mean over
the chains' own normalised histograms (``std / sqrt(C)``), otherwise the Poisson error
``sqrt(count) / (total width)``, flagged in :attr:`Histogram.error_method`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fneopt.errors import ModelError
from fneopt.network import Network


@dataclass(frozen=True)
class Histogram:
    """A normalised histogram (a probability density) with errors.

    Attributes
    ----------
    edges
        Bin edges, shape (B + 1,), in units of the scale (e.g. f / <f>).
    centers
        Bin centres, shape (B,).
    density
        Probability density per bin (integrates to the fraction of values inside the range).
    counts
        Raw counts per bin.
    error
        One-sigma error of ``density`` per bin.
    error_method
        ``chains`` (spread between chains) or ``poisson``.
    scale
        The value the data were divided by (e.g. <f>), in the data's units.
    n_values
        Number of values histogrammed.
    """

    edges: np.ndarray
    centers: np.ndarray
    density: np.ndarray
    counts: np.ndarray
    error: np.ndarray
    error_method: str
    scale: float
    n_values: int

    def as_dict(self) -> dict[str, object]:
        return {"edges": self.edges.tolist(), "density": self.density.tolist(), "counts": self.counts.tolist(),
                "error": self.error.tolist(), "error_method": self.error_method, "scale": self.scale}


def _histogram(values: np.ndarray, chain_of: np.ndarray | None, bins: int | np.ndarray, value_range: tuple[float, float]
               ) -> Histogram:
    counts, edges = np.histogram(values, bins=bins, range=value_range)
    width = np.diff(edges)
    total = max(values.size, 1)
    density = counts / (total * width)
    method = "poisson"
    error = np.sqrt(counts) / (total * width)
    if chain_of is not None:
        ids = np.unique(chain_of)
        if ids.size >= 2:
            per = []
            for c in ids:
                v = values[chain_of == c]
                h, _ = np.histogram(v, bins=edges)
                per.append(h / (max(v.size, 1) * width))
            error = np.std(per, axis=0, ddof=1) / np.sqrt(ids.size)
            method = "chains"
    centers = 0.5 * (edges[1:] + edges[:-1])
    return Histogram(edges, centers, density, counts, error, method, 1.0, int(values.size))


def live_contacts(fn: np.ndarray) -> np.ndarray:
    """Columns of ``fn`` that are not identically zero (load-bearing contacts)."""
    return np.flatnonzero(np.any(np.asarray(fn) != 0, axis=0))


def force_distribution(fn: np.ndarray, chain: np.ndarray | None = None, *, bins: int = 50, f_max: float = 4.0,
                       contacts: np.ndarray | None = None) -> Histogram:
    """P(f) of normal forces scaled by their mean, f / <f>.

    Parameters
    ----------
    fn
        Normal forces, shape (S, M).
    chain
        Chain id per row (for the errors), or None.
    bins, f_max
        Histogram of ``f / <f>`` on ``[0, f_max]`` with ``bins`` bins.
    contacts
        Columns to use; default the live ones (contacts pruned as rattlers carry 0 and are left out).

    Returns
    -------
    Histogram
        With ``scale = <f>`` (the mean over the chosen contacts and all draws).
    """
    fn = np.asarray(fn, dtype=float)
    cols = live_contacts(fn) if contacts is None else np.asarray(contacts)
    if cols.size == 0:
        raise ModelError("no contact carries force in these samples")
    data = fn[:, cols]
    mean = float(data.mean())
    if mean <= 0:
        raise ModelError("the mean normal force is not positive")
    chain_of = None if chain is None else np.repeat(np.asarray(chain), cols.size)
    h = _histogram((data / mean).ravel(), chain_of, bins, (0.0, float(f_max)))
    return Histogram(h.edges, h.centers, h.density, h.counts, h.error, h.error_method, mean, h.n_values)


def grain_pressures(fn: np.ndarray, network: Network) -> np.ndarray:
    """p_i = sum of the normal forces of grain i's contacts, shape (S, N) (input grain order).

    ``network`` is the *input* network the samples' contact order refers to.
    """
    fn = np.asarray(fn, dtype=float)
    if fn.shape[1] != network.n_contacts:
        raise ModelError(f"fn has {fn.shape[1]} contacts, the network {network.n_contacts}")
    incidence = np.zeros((network.n_contacts, network.n_grains))
    rows = np.arange(network.n_contacts)
    incidence[rows, network.i] += 1.0
    incidence[rows, network.j] += 1.0
    return fn @ incidence


def pressure_distribution(fn: np.ndarray, network: Network, chain: np.ndarray | None = None, *, bins: int = 50,
                          p_max: float = 3.0) -> Histogram:
    """P(p) of grain pressures p_i (sum of fn on grain i) scaled by <p>, over free load-bearing grains."""
    p = grain_pressures(fn, network)
    grains = np.flatnonzero(~network.fixed & np.any(p != 0, axis=0))
    if grains.size == 0:
        raise ModelError("no free grain carries force in these samples")
    data = p[:, grains]
    mean = float(data.mean())
    chain_of = None if chain is None else np.repeat(np.asarray(chain), grains.size)
    h = _histogram((data / mean).ravel(), chain_of, bins, (0.0, float(p_max)))
    return Histogram(h.edges, h.centers, h.density, h.counts, h.error, h.error_method, mean, h.n_values)


@dataclass(frozen=True)
class AngleResolved:
    """Angle-resolved normal forces of a 2D network.

    Attributes
    ----------
    edges, centers
        Angle bins on [0, pi), radians; phi is the angle of the contact normal with the x axis,
        taken modulo pi (a contact has no direction).
    mean_force
        f(phi): mean normal force in each bin divided by the overall mean <f> (NaN for empty bins).
    contacts
        Number of contacts per bin.
    a0, tau, b2
        Least-squares fit of ``f(phi) = a0 + 2 tau sin 2phi - b2 cos 4phi`` to ``mean_force`` of
        the populated bins, each at the mean angle of its contacts and weighted by the square
        root of its contact count (a0 ~ 1 by construction). Needs at least three populated bins.
    histograms
        P_phi(f): one :class:`Histogram` of f / <f> per angle bin (same <f> for all).
    """

    edges: np.ndarray
    centers: np.ndarray
    mean_force: np.ndarray
    contacts: np.ndarray
    a0: float
    tau: float
    b2: float
    histograms: tuple[Histogram, ...]


def angle_resolved(fn: np.ndarray, network: Network, chain: np.ndarray | None = None, *, angle_bins: int = 12,
                   bins: int = 30, f_max: float = 4.0) -> AngleResolved:
    """f(phi), its Fourier coefficients tau and b2, and P_phi(f) (2D networks).

    The fit model ``f(phi) = a0 + 2 tau sin 2phi - b2 cos 4phi`` has the major stress axis at
    45 degrees for tau > 0 (the imposed-shear convention of docs/conventions.md); tau is the
    force anisotropy, b2 the fourfold (lattice) modulation.
    """
    if network.dim != 2:
        raise ModelError("angle-resolved statistics are defined for 2D networks")
    fn = np.asarray(fn, dtype=float)
    cols = live_contacts(fn)
    phi = np.mod(np.arctan2(network.normal[:, 1], network.normal[:, 0]), np.pi)[cols]
    edges = np.linspace(0.0, np.pi, angle_bins + 1)
    which = np.clip(np.digitize(phi, edges) - 1, 0, angle_bins - 1)
    data = fn[:, cols]
    mean = float(data.mean())
    per_contact = data.mean(axis=0) / mean
    counts = np.bincount(which, minlength=angle_bins)
    sums = np.bincount(which, weights=per_contact, minlength=angle_bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_force = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
    # least squares on the binned means, at the mean angle of each bin's contacts, weighted by sqrt(count)
    full = counts > 0
    phi_bin = np.bincount(which, weights=phi, minlength=angle_bins)[full] / counts[full]
    weight = np.sqrt(counts[full])
    X = np.column_stack([np.ones_like(phi_bin), 2 * np.sin(2 * phi_bin), -np.cos(4 * phi_bin)])
    coef, *_ = np.linalg.lstsq(X * weight[:, None], mean_force[full] * weight, rcond=None)
    hists = []
    for b in range(angle_bins):
        sel = which == b
        if not sel.any():
            hists.append(_histogram(np.zeros(0), None, bins, (0.0, f_max)))
            continue
        chain_of = None if chain is None else np.repeat(np.asarray(chain), int(sel.sum()))
        h = _histogram((data[:, sel] / mean).ravel(), chain_of, bins, (0.0, float(f_max)))
        hists.append(Histogram(h.edges, h.centers, h.density, h.counts, h.error, h.error_method, mean, h.n_values))
    centers = 0.5 * (edges[1:] + edges[:-1])
    return AngleResolved(edges, centers, mean_force, counts, float(coef[0]), float(coef[1]), float(coef[2]), tuple(hists))


def _components(fn: np.ndarray, ft: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    fn = np.asarray(fn, dtype=float)
    cols = live_contacts(fn)
    parts = [fn[:, cols]]
    if ft is not None:
        ft = np.asarray(ft, dtype=float)
        parts += [ft[:, cols, a] for a in range(ft.shape[2])]
    return np.concatenate(parts, axis=1), fn[:, cols]


def eta_1(fn: np.ndarray, ft: np.ndarray | None = None, *, per_component: bool = False) -> float:
    """Indeterminacy from the relative fluctuations of the force network over uniform samples.

    With ``F`` the vector of every force component of the load-bearing contacts (normal and, if
    ``ft`` is given, tangential; K components) and averages over the samples,

        eta_1 = sqrt(sum_k Var f_k) / ||<F>|| = sqrt(<||F - <F>||^2>) / ||<F>||,

    the root-mean-square distance of a sample from the ensemble's mean network, relative to the
    size of that mean network (dimensionless; 0 for a single network). This follows the
    description of Shaebani, Unger and Kertesz, PRE 79, 052302 (2009) (relative fluctuations of
    the components over the ensemble); the paper's text was not available here to check the exact
    normalisation, so compare numbers with it only after checking. The same normalisation as
    :func:`eta_2` makes the two comparable: for many weakly correlated components
    ``||F_a - F_b||`` concentrates at ``sqrt(2 sum_k Var f_k)``, so ``eta_2 ~ sqrt(2) eta_1``
    (and ``eta_2 <= sqrt(2) eta_1`` always, by Jensen).

    ``per_component=True`` gives the earlier per-component form ``(1/K) sum_k sigma_k / <f_n>``
    (standard deviations ``sigma_k`` averaged over components, divided by the mean normal force,
    which keeps the tangential components, of mean ~0, finite).

    Parameters
    ----------
    fn, ft
        Normal forces (S, M) and tangential forces (S, M, d - 1) or None, any force unit.
    """
    comps, normal = _components(fn, ft)
    if per_component:
        return float(np.mean(comps.std(axis=0, ddof=1)) / normal.mean())
    return float(np.sqrt(np.sum(comps.var(axis=0, ddof=1))) / np.linalg.norm(comps.mean(axis=0)))


#: pairs per block of the sampled eta_2
_PAIR_BLOCK = 4096


def eta_2(fn: np.ndarray, ft: np.ndarray | None = None, *, max_pairs: int = 200_000,
          rng: np.random.Generator | None = None) -> float:
    """Indeterminacy from the mean Euclidean distance between samples (Shaebani et al. 2009).

    ``eta_2 = <||F_a - F_b||> / ||<F>||``: the mean over pairs of distinct draws a != b of the
    Euclidean distance between their force vectors F (all components of the load-bearing
    contacts, as :func:`eta_1`), divided by the norm of the mean force vector (dimensionless).
    ``eta_2 <= sqrt(2) eta_1``, with near equality for many weakly correlated components. All
    pairs are used when there are at most ``max_pairs``, otherwise ``max_pairs`` random pairs
    (drawn with ``rng``, required then); draws close in a chain are correlated, so thin the
    samples first.
    """
    comps, _ = _components(fn, ft)
    S = comps.shape[0]
    if S < 2:
        raise ModelError("eta_2 needs at least two samples")
    if S * (S - 1) // 2 <= max_pairs:
        from scipy.spatial.distance import pdist

        dist = float(np.mean(pdist(comps)))
    else:
        if rng is None:
            raise ModelError("eta_2 on this many samples draws random pairs: give rng")
        a = rng.integers(0, S, max_pairs)
        b = (a + rng.integers(1, S, max_pairs)) % S
        # in blocks of pairs: one (pairs, components) difference array would take GBs at 10^3 contacts
        total = 0.0
        for k in range(0, max_pairs, _PAIR_BLOCK):
            total += float(np.sum(np.linalg.norm(comps[a[k:k + _PAIR_BLOCK]] - comps[b[k:k + _PAIR_BLOCK]], axis=1)))
        dist = total / max_pairs
    return dist / float(np.linalg.norm(comps.mean(axis=0)))


@dataclass(frozen=True)
class TailFit:
    """Fit of ``log P(f) = log A - c f^b`` to the tail of a histogram.

    Attributes
    ----------
    b, c
        Tail exponent and rate (b = 1 exponential, b = 2 Gaussian).
    b_error
        One-sigma error of b from the weighted least-squares covariance.
    f_min
        Smallest f / <f> used.
    """

    b: float
    c: float
    b_error: float
    f_min: float


def fit_tail(hist: Histogram, f_min: float = 1.5, f_max: float = np.inf) -> TailFit:
    """Weighted fit of ``log P = log A - c f^b`` over populated bins with ``f_min <= f <= f_max``."""
    sel = (hist.counts > 0) & (hist.error > 0)
    with np.errstate(divide="ignore"):
        log_p = np.where(sel, np.log(np.where(sel, hist.density, 1.0)), np.nan)
        sigma = np.where(sel, hist.error / np.where(sel, hist.density, 1.0), np.nan)
    return fit_tail_arrays(hist.centers, log_p, sigma, f_min, f_max)


def fit_tail_arrays(f: np.ndarray, log_p: np.ndarray, sigma: np.ndarray, f_min: float = 1.5, f_max: float = np.inf
                    ) -> TailFit:
    """Weighted least squares of ``log P = log A - c f^b`` on points with finite values in [f_min, f_max].

    ``sigma`` is the one-sigma error of ``log_p``; ``b_error`` comes from the fit covariance.
    """
    from scipy.optimize import curve_fit

    f = np.asarray(f, dtype=float)
    log_p = np.asarray(log_p, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    sel = (f >= f_min) & (f <= f_max) & np.isfinite(log_p) & np.isfinite(sigma) & (sigma > 0)
    if sel.sum() < 4:
        raise ModelError("too few populated tail bins to fit an exponent")

    def model(x, log_a, c, b):
        return log_a - c * x ** b

    p, cov = curve_fit(model, f[sel], log_p[sel], p0=(0.0, 1.0, 1.5), sigma=sigma[sel], absolute_sigma=True,
                       maxfev=20000)
    return TailFit(float(p[2]), float(p[1]), float(np.sqrt(cov[2, 2])), float(f_min))
