"""Convergence diagnostics: effective sample size and split R-hat (Vehtari et al. 2021, as arviz).

All functions take draws of shape (chains, draws) or (chains, draws, params) and work on every
parameter at once (vectorised; parameters are processed in blocks to bound memory).

- :func:`ess_mean`: ESS of the mean on split chains, from the multi-chain autocorrelation
  ``rho_t = 1 - (W - mean_c acov_c(t)) / var_plus`` (Stan's estimator), summed with Geyer's
  initial monotone sequence: pair sums ``P_k = rho_2k + rho_2k+1`` are kept while positive and
  made non-increasing; ``tau = -1 + 2 sum_{k<K} P_k + max(rho_2K, 0)`` (K the first pair that is not
  positive, or the last pair) with ``tau >= 1/log10(S)``
  and ``ESS = S / tau`` (S = chains x draws).
- :func:`ess_bulk`: the same on rank-normalised draws (``z = Phi^-1((rank - 3/8) / (S + 1/4))``).
- :func:`ess_folded`: the same on rank-normalised ``|x - median|``: the ESS of the spread and the
  tails. An antithetic walk (overrelaxation) can push the bulk ESS above the number of draws while
  the variances stay wrong; the folded ESS sees that, so a run counts as mixed only when both reach
  the target (:attr:`Diagnostics.min_ess` is the smaller of the two).
- :func:`rhat`: rank-normalised split R-hat, the larger of the bulk value (rank-normalised
  draws) and the tail value (rank-normalised ``|x - median|``), each
  ``sqrt(((n - 1)/n W + B/n) / W)`` over the split chains.

Constant parameters get NaN (their ESS and R-hat are undefined) and are skipped by
:func:`check_mixing`. So does every parameter of chains shorter than :data:`MIN_DRAWS`: the bulk
ESS needs split halves of 4 draws (as arviz), split R-hat halves of 2; no function raises on short
or empty chains, and :func:`diagnose` marks such figures unavailable (:attr:`Diagnostics.enough_draws`)
and :func:`check_mixing` warns about them.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.fft
from scipy.special import ndtri

#: R-hat above this counts as not mixed (Vehtari et al. 2021)
RHAT_LIMIT = 1.01
#: ESS below this per chain counts as too small (Vehtari et al. 2021 suggest 100 per chain)
ESS_PER_CHAIN = 100
#: draws per chain the diagnostics need: the chains are split in halves and the bulk ESS of
#: :func:`ess_bulk` takes at least 4 draws per half (arviz's ``min_draws=4`` on the split chains);
#: split R-hat alone would need 4 per chain (halves of 2). Shorter chains give NaN, never an error.
MIN_DRAWS = 8
_BLOCK = 256


class MixingWarning(UserWarning):
    """The chains have not mixed: R-hat above the limit, too few effective samples, or too few draws to tell."""


def _as3d(draws: np.ndarray) -> np.ndarray:
    a = np.asarray(draws, dtype=float)
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3:
        raise ValueError(f"draws must have shape (chains, draws) or (chains, draws, params), got {a.shape}")
    return a


def split_chains(draws: np.ndarray) -> np.ndarray:
    """Each chain cut into its first and second half (the middle draw dropped when odd).

    Parameters
    ----------
    draws
        Shape (chains, draws) or (chains, draws, params).

    Returns
    -------
    numpy.ndarray
        Shape (2 chains, draws // 2, params); zero draws when a chain has fewer than 2.
    """
    a = _as3d(draws)
    half = a.shape[1] // 2
    return np.concatenate([a[:, :half], a[:, a.shape[1] - half:]], axis=0)


def _constant(a: np.ndarray) -> np.ndarray:
    """Per parameter of (chains, draws, params) ``a``: whether it never varies (True when there are no draws)."""
    flat = a.reshape(-1, a.shape[2])
    if not flat.shape[0]:
        return np.ones(a.shape[2], dtype=bool)
    span = flat.max(axis=0) - flat.min(axis=0)
    return span <= 1e-14 * np.maximum(np.abs(flat).max(axis=0), 1e-300)


def _mean_autocov(a: np.ndarray) -> np.ndarray:
    """Biased autocovariance along axis 1 by FFT, averaged over the chains (axis 0): shape (draws, params).

    The average is taken on the power spectra (the transform is linear), so that one inverse
    transform per parameter serves every chain.
    """
    n = a.shape[1]
    centred = np.ascontiguousarray(np.moveaxis(a - a.mean(axis=1, keepdims=True), 1, 2))  # FFT along a contiguous axis
    size = scipy.fft.next_fast_len(2 * n - 1, real=True)  # >= 2n - 1: no wrap-around at lags < n
    f = scipy.fft.rfft(centred, n=size, axis=2)
    power = np.mean(f.real ** 2 + f.imag ** 2, axis=0)
    return scipy.fft.irfft(power, n=size, axis=1)[:, :n].T / n


def _ess_block(a: np.ndarray) -> np.ndarray:
    """ESS of the mean for (chains, draws, params) ``a`` (no splitting here)."""
    n_chain, n, p = a.shape
    if n < MIN_DRAWS // 2:
        return np.full(p, np.nan)
    acov = _mean_autocov(a)                                                  # (n, p), mean over chains
    chain_mean = a.mean(axis=1)
    mean_var = acov[0] * n / (n - 1.0)
    var_plus = mean_var * (n - 1.0) / n
    if n_chain > 1:
        var_plus = var_plus + chain_mean.var(axis=0, ddof=1)
    rho = 1.0 - (mean_var[None, :] - acov) / var_plus[None, :]               # (n, p)
    rho[0] = 1.0
    n_pairs = (n - 1) // 2
    pairs = rho[0:2 * n_pairs:2] + rho[1:2 * n_pairs:2]                     # (n_pairs, p)
    # initial positive sequence: the pairs before the first non-positive one (pair 0 always), or
    # before the last pair when none is; the even term of that stopping pair is added if positive
    negative = pairs <= 0
    negative[0] = False
    stop = np.where(negative.any(axis=0), negative.argmax(axis=0), n_pairs - 1)
    keep = np.arange(n_pairs)[:, None] < stop[None, :]
    # initial monotone sequence
    mono = np.minimum.accumulate(np.where(keep, pairs, np.inf), axis=0)
    mono = np.where(keep, mono, 0.0)
    tail = rho[2 * stop, np.arange(p)]
    tau = -1.0 + 2.0 * mono.sum(axis=0) + np.where(tail > 0, tail, 0.0)
    total = n_chain * n
    tau = np.maximum(tau, 1.0 / np.log10(total))
    return total / tau


def _blockwise(a: np.ndarray, fn: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """``fn`` of the non-constant parameters of split chains ``a``, in blocks; NaN for the others and
    for every parameter when the halves are shorter than ``MIN_DRAWS // 2``."""
    out = np.full(a.shape[2], np.nan)
    if a.shape[1] < MIN_DRAWS // 2:
        return out
    const = _constant(a)
    for start in range(0, a.shape[2], _BLOCK):
        sl = slice(start, start + _BLOCK)
        live = ~const[sl]
        if live.any():
            idx = np.arange(a.shape[2])[sl][live]
            out[idx] = fn(a[:, :, idx])
    return out


def _rank_normalise_pair(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rank-normalised ``a`` (chains, draws, p) and rank-normalised ``|a - median|`` (over all draws).

    ``z = Phi^-1((rank - 3/8) / (S + 1/4))`` with average ranks for ties (as ``scipy.stats.rankdata``),
    by the compiled :func:`~fneopt.sampling.kernels.rank_scores` on numpy's argsort: one sort per
    parameter for both, and ``Phi^-1`` tabulated once on the half-integer ranks.
    """
    from fneopt.sampling.kernels import rank_scores

    c, n, p = a.shape
    total = c * n
    x = np.ascontiguousarray(a.reshape(total, p).T)
    scores = ndtri((np.arange(2 * total - 1) / 2.0 + 1.0 - 0.375) / (total + 0.25))
    z, zf = rank_scores(x, np.argsort(x, axis=1), scores)
    return z.T.reshape(c, n, p), zf.T.reshape(c, n, p)


def _rank_normalise(a: np.ndarray) -> np.ndarray:
    return _rank_normalise_pair(a)[0]


def ess_mean(draws: np.ndarray) -> np.ndarray:
    """ESS of the mean of each parameter on split chains (no rank normalisation), shape (params,)."""
    return _blockwise(split_chains(draws), _ess_block)


def ess_bulk(draws: np.ndarray) -> np.ndarray:
    """Bulk ESS: rank-normalised split chains, shape (params,)."""
    return _blockwise(split_chains(draws), lambda a: _ess_block(_rank_normalise(a)))


def _rhat_block(a: np.ndarray) -> np.ndarray:
    n = a.shape[1]
    chain_mean = a.mean(axis=1)
    chain_var = a.var(axis=1, ddof=1)
    between = n * chain_mean.var(axis=0, ddof=1)
    within = chain_var.mean(axis=0)
    return np.sqrt((between / within + n - 1.0) / n)


def rhat(draws: np.ndarray) -> np.ndarray:
    """Rank-normalised split R-hat: max of bulk and tail (folded) values, shape (params,)."""
    return ess_bulk_and_rhat(draws)[1]


def ess_folded(draws: np.ndarray) -> np.ndarray:
    """Folded ESS: rank-normalised ``|x - median|`` of the split chains, shape (params,)."""
    return ess_bulk_folded_and_rhat(draws)[1]


def ess_bulk_and_rhat(draws: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`ess_bulk` and :func:`rhat` together, rank-normalising the split chains once for both."""
    bulk, _, r = ess_bulk_folded_and_rhat(draws)
    return bulk, r


def ess_bulk_folded_and_rhat(draws: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`ess_bulk`, :func:`ess_folded` and :func:`rhat`, rank-normalising the split chains once for all."""
    a = split_chains(draws)
    p = a.shape[2]
    ess = np.full(p, np.nan)
    folded = np.full(p, np.nan)
    r = np.full(p, np.nan)
    if a.shape[1] < 2:       # halves of fewer than 2 draws: neither figure is defined
        return ess, folded, r
    const = _constant(a)
    for start in range(0, p, _BLOCK):
        idx = np.arange(p)[start:start + _BLOCK][~const[start:start + _BLOCK]]
        if not idx.size:
            continue
        z, zf = _rank_normalise_pair(a[:, :, idx])
        ess[idx] = _ess_block(z)
        folded[idx] = _ess_block(zf)
        r[idx] = np.maximum(_rhat_block(z), _rhat_block(zf))
    return ess, folded, r


@dataclass(frozen=True)
class Diagnostics:
    """Per-parameter ESS and R-hat with their worst values.

    Attributes
    ----------
    ess, rhat
        Bulk ESS and rank-normalised split R-hat per parameter (NaN for constant parameters).
    min_ess, max_rhat
        Worst over non-constant parameters (NaN when none varies); ``min_ess`` is the smallest of
        the bulk and the folded ESS of any parameter (the figure the targets are checked against).
    chains, draws
        Chains and draws per chain the figures come from.
    mixed
        ``max_rhat <= rhat_limit`` and ``min_ess >= ess_limit`` (False when they are unavailable).
    rhat_limit, ess_limit
        The thresholds used.
    """

    ess: np.ndarray
    rhat: np.ndarray
    min_ess: float
    max_rhat: float
    chains: int
    draws: int
    mixed: bool
    rhat_limit: float
    ess_limit: float
    ess_folded: np.ndarray | None = None
    min_ess_bulk: float = float("nan")
    min_ess_folded: float = float("nan")

    @property
    def enough_draws(self) -> bool:
        """Whether the chains are long enough for the diagnostics (:data:`MIN_DRAWS` draws each)."""
        return self.draws >= MIN_DRAWS

    def unavailable_reason(self, option: str = "n_samples") -> str:
        """Why ``min_ess`` and ``max_rhat`` are unavailable, naming ``option``; empty when they are available.

        Parameters
        ----------
        option
            The option that sets the number of draws, as the caller knows it (``--n`` on the command line).
        """
        if self.enough_draws:
            return "" if np.isfinite(self.max_rhat) else "every variable is constant"
        return too_few_draws_message(self.chains, self.draws, option)

    def as_dict(self) -> dict[str, float | int | bool]:
        """The worst values, the chain sizes and the thresholds (NaN where a figure is unavailable)."""
        return {"min_ess": self.min_ess, "min_ess_bulk": self.min_ess_bulk, "min_ess_folded": self.min_ess_folded,
                "max_rhat": self.max_rhat, "chains": self.chains, "draws": self.draws,
                "min_draws": MIN_DRAWS, "mixed": self.mixed, "rhat_limit": self.rhat_limit,
                "ess_limit": self.ess_limit}


def too_few_draws_message(chains: int, draws: int, option: str = "n_samples") -> str:
    """The one-line reason why chains of ``draws`` draws get no ESS and R-hat.

    Parameters
    ----------
    chains
        Number of chains.
    draws
        Draws of the shortest chain.
    option
        The option that sets the number of draws (named in the advice).

    Returns
    -------
    str
        E.g. ``too few draws for the convergence diagnostics: 1 draw per chain (the shortest of 4),
        bulk ESS and split R-hat need at least 8 per chain (n_samples >= 32); ESS and R-hat are not
        available``.
    """
    return (f"too few draws for the convergence diagnostics: {draws} draw{'s' if draws != 1 else ''} per chain "
            f"(the shortest of {chains}), bulk ESS and split R-hat need at least {MIN_DRAWS} per chain "
            f"({option} >= {MIN_DRAWS * chains}); ESS and R-hat are not available")


def summarise(ess: np.ndarray, r: np.ndarray, chains: int, draws: int, rhat_limit: float = RHAT_LIMIT,
              ess_limit: float | None = None, folded: np.ndarray | None = None) -> Diagnostics:
    """The :class:`Diagnostics` of per-parameter ``ess`` and ``r`` (NaN where undefined).

    Parameters
    ----------
    ess, r
        Bulk ESS and R-hat per parameter.
    folded
        Folded ESS per parameter; when given, ``min_ess`` is the smaller of the bulk and folded minima.
    chains, draws
        Chains and (common) draws per chain they come from.
    rhat_limit, ess_limit
        Thresholds; ``ess_limit`` defaults to :data:`ESS_PER_CHAIN` times ``chains``.

    Returns
    -------
    Diagnostics
        With NaN worst values and ``mixed`` False when no parameter has both figures (constant
        parameters, or chains shorter than :data:`MIN_DRAWS`).
    """
    limit = float(ESS_PER_CHAIN * chains if ess_limit is None else ess_limit)
    live = np.isfinite(ess) & np.isfinite(r)
    if draws < MIN_DRAWS:
        live[:] = False
    min_bulk = float(np.min(ess[live])) if live.any() else float("nan")
    min_folded = float("nan")
    if folded is not None:
        ok = live & np.isfinite(folded)
        min_folded = float(np.min(folded[ok])) if ok.any() else float("nan")
    min_ess = float(np.nanmin([min_bulk, min_folded])) if live.any() else float("nan")
    max_rhat = float(np.max(r[live])) if live.any() else float("nan")
    mixed = bool(live.any() and max_rhat <= rhat_limit and min_ess >= limit)
    return Diagnostics(ess, r, min_ess, max_rhat, int(chains), int(draws), mixed, float(rhat_limit), limit,
                       folded, min_bulk, min_folded)


def diagnose(draws: np.ndarray, rhat_limit: float = RHAT_LIMIT, ess_limit: float | None = None) -> Diagnostics:
    """ESS and R-hat of every parameter of ``draws`` (chains, draws[, params]).

    Parameters
    ----------
    draws
        Shape (chains, draws) or (chains, draws, params); chains shorter than :data:`MIN_DRAWS`
        give NaN figures (see :attr:`Diagnostics.enough_draws`), not an error.
    rhat_limit
        R-hat above this counts as not mixed.
    ess_limit
        Bulk ESS below this counts as too small; default :data:`ESS_PER_CHAIN` times the number of chains.

    Returns
    -------
    Diagnostics
        Per-parameter figures and their worst values.
    """
    a = _as3d(draws)
    ess, folded, r = ess_bulk_folded_and_rhat(a)
    return summarise(ess, r, int(a.shape[0]), int(a.shape[1]), rhat_limit, ess_limit, folded)


def check_mixing(diag: Diagnostics, stacklevel: int = 2, option: str = "n_samples") -> None:
    """Emit a :class:`MixingWarning` when the chains have not mixed or are too short to tell.

    Parameters
    ----------
    diag
        The diagnostics of a run.
    stacklevel
        Of the warning, counted from the caller.
    option
        The option that sets the number of draws, named in the too-few-draws warning.
    """
    if not diag.enough_draws:
        warnings.warn(too_few_draws_message(diag.chains, diag.draws, option), MixingWarning, stacklevel=stacklevel + 1)
        return
    if diag.mixed or not np.isfinite(diag.max_rhat):
        return
    warnings.warn(
        f"chains have not mixed: max R-hat {diag.max_rhat:.4f} (limit {diag.rhat_limit}), min ESS "
        f"{diag.min_ess:.1f} (bulk {diag.min_ess_bulk:.1f}, folded {diag.min_ess_folded:.1f}; limit "
        f"{diag.ess_limit:g}) over {diag.chains} chains of {diag.draws} draws; draw more samples "
        "(--ess with a --time-limit) or give the run more time",
        MixingWarning, stacklevel=stacklevel + 1)
