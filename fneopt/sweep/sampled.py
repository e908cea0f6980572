"""<eta> from a random sample of contacts, with a confidence interval: bounds of K contacts, not all.

The mean indeterminacy over a packing is a population mean over its M load-bearing contacts.
Bounding K contacts drawn without replacement gives an unbiased estimate, and the t interval
with the finite-population correction ``sqrt((M - K) / (M - 1))`` covers it at the stated level
(it shrinks to zero width when every contact is drawn). With ``eta_error`` the sample grows in
batches until the half-width relative to the estimate is at most that.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.stats

from fneopt.certificates import Certifier
from fneopt.errors import ModelError
from fneopt.model import ForceModel
from fneopt.sweep.engine import DEFAULT_ERROR, SweepResult, certified_bounds
from fneopt.sweep.selection import Selection

#: confidence level of the interval
LEVEL = 0.95


@dataclass(frozen=True)
class SampledEta:
    """<eta> per component (and over all) from a random sample of contacts.

    Attributes
    ----------
    estimate
        Sample mean of eta per component (``n``, ``t``, ...) and ``all`` (every component's eta).
    half_width
        Half-width of the 95% confidence interval of each estimate (same keys).
    sampled, population
        Contacts drawn, and load-bearing contacts in the model.
    bounds
        The certified bounds of the drawn contacts.
    """

    estimate: dict[str, float]
    half_width: dict[str, float]
    sampled: int
    population: int
    bounds: SweepResult

    def interval(self, component: str = "all") -> tuple[float, float]:
        """The 95% confidence interval of ``estimate[component]``."""
        return self.estimate[component] - self.half_width[component], self.estimate[component] + self.half_width[component]

    def as_dict(self) -> dict[str, Any]:
        return {"estimate": self.estimate, "half_width": self.half_width, "level": LEVEL, "sampled": self.sampled,
                "population": self.population, "bounds": self.bounds.as_dict()}


def mean_interval(values: np.ndarray, population: int) -> tuple[float, float]:
    """Mean and 95% t half-width of a sample drawn without replacement from ``population`` values."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    k = v.size
    if k == 0:
        return float("nan"), float("nan")
    if k == 1:
        return float(v[0]), float("inf") if population > 1 else 0.0
    fpc = np.sqrt(max(population - k, 0) / max(population - 1, 1))
    half = scipy.stats.t.ppf(0.5 + LEVEL / 2, k - 1) * v.std(ddof=1) / np.sqrt(k) * fpc
    return float(v.mean()), float(half)


def sampled_eta(
    model: ForceModel,
    sample: int,
    seed: int | np.random.Generator,
    *,
    eta_error: float | None = None,
    error: float | None = DEFAULT_ERROR,
    components: tuple[str, ...] | None = None,
    normalisation: str | float = "auto",
    workers: int | None = None,
    progress: bool = False,
) -> SampledEta:
    """Estimate <eta> from the certified bounds of ``sample`` random load-bearing contacts.

    Parameters
    ----------
    model
        The force model.
    sample
        Contacts per batch (the whole sample without ``eta_error``).
    seed
        Seed or Generator of the draw.
    eta_error
        Keep drawing batches of ``sample`` more contacts until the half-width of the overall
        <eta> is at most this fraction of it (or every contact is drawn).
    error, components, normalisation, workers, progress
        As :func:`fneopt.sweep.certified_bounds`. The ``mean-normal`` scale of tangential eta is
        the sample's mean normal midrange.

    Returns
    -------
    SampledEta
    """
    if eta_error is not None and not (np.isfinite(eta_error) and eta_error > 0):
        raise ModelError(f"eta_error must be a positive fraction, got {eta_error!r}")
    if int(sample) < 2:
        raise ModelError(f"a sample needs at least 2 contacts for an interval, got {sample}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    population = model.n_contacts
    order = rng.permutation(population)  # the draw: a prefix of one random order
    cert = Certifier(model, method="relative-interior", solver="clarabel")
    k = min(int(sample), population)
    while True:
        ids = tuple(int(v) for v in model.network.contact_id[np.sort(order[:k])])
        result = certified_bounds(model, error=error, selection=Selection(contacts=ids, components=components),
                                  normalisation=normalisation, workers=workers, progress=progress, certifier=cert)
        live = result.table[result.table["status"] != "rattler"]
        estimate, half = {}, {}
        for comp in dict.fromkeys(live.index.get_level_values("component")):
            estimate[comp], half[comp] = mean_interval(live.xs(comp, level="component")["eta"].to_numpy(), population)
        per_contact = live["eta"].groupby(level="contact").mean().to_numpy()
        estimate["all"], half["all"] = mean_interval(per_contact, population)
        done = eta_error is None or k >= population or half["all"] <= eta_error * abs(estimate["all"])
        if done:
            return SampledEta(estimate, half, k, population, result)
        k = min(k + int(sample), population)
