"""<eta> from a random sample of contacts, with a confidence interval: bounds of K contacts, not all.

The mean indeterminacy over a packing is a population mean over its M load-bearing contacts.
Bounding K contacts drawn without replacement gives an unbiased estimate, and the t interval with
the finite-population correction ``sqrt((M - K) / (M - 1))`` covers it at the stated level (zero
width when every contact is drawn).

With a target relative half-width, the sample is not grown until the interval looks narrow enough
(stopping on the observed half-width makes the nominal interval anti-conservative). It is Stein's
two-stage procedure (Stein 1945): a pilot of K contacts gives the standard deviation ``s0`` and the
total size ``N`` it needs; the second stage draws the other ``N - K`` contacts at once, and the
interval ``mean_N +- t_{K-1} s0 / sqrt(N) * fpc`` has the stated coverage (for normal per-contact
eta; its width is fixed by the pilot, not by the data that decide when to stop).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd
import scipy.stats

#: confidence level of the interval
LEVEL = 0.95


@dataclass(frozen=True)
class SampledEta:
    """<eta> per component (and over all) from a random sample of contacts.

    Attributes
    ----------
    estimate
        Sample mean of eta per component (``n``, ``t``, ...) and ``all`` (the per-contact mean of
        every component's eta).
    half_width
        Half-width of the 95% confidence interval of each estimate (same keys).
    sampled, pilot, population
        Contacts drawn in all and in the first stage, and load-bearing contacts in the model.
    method
        ``one-stage`` (a fixed sample) or ``two-stage (Stein)`` (a target relative half-width).
    target
        The target relative half-width of the two-stage procedure (None: one stage).
    """

    estimate: dict[str, float]
    half_width: dict[str, float]
    sampled: int
    pilot: int
    population: int
    method: str
    target: float | None = None

    def interval(self, component: str = "all") -> tuple[float, float]:
        """The 95% confidence interval of ``estimate[component]``."""
        return self.estimate[component] - self.half_width[component], self.estimate[component] + self.half_width[component]

    def as_dict(self) -> dict[str, Any]:
        return {"estimate": self.estimate, "half_width": self.half_width, "level": LEVEL, "sampled": self.sampled,
                "pilot": self.pilot, "population": self.population, "method": self.method, "target": self.target}


def _fpc(k: int, population: int) -> float:
    return math.sqrt(max(population - k, 0) / max(population - 1, 1))


def per_contact(table: pd.DataFrame) -> dict[str, np.ndarray]:
    """The eta values of the live rows per component and ``all`` (per-contact mean of the components)."""
    live = table[table["status"] != "rattler"]
    out = {comp: live.xs(comp, level="component")["eta"].to_numpy(float)
           for comp in dict.fromkeys(live.index.get_level_values("component"))}
    out["all"] = live["eta"].groupby(level="contact").mean().to_numpy(float)
    return {k: v[np.isfinite(v)] for k, v in out.items()}


def second_stage_size(pilot: pd.DataFrame, population: int, target: float) -> int:
    """Stein's total sample size for a relative half-width ``target`` of the overall <eta>."""
    v = per_contact(pilot)["all"]
    k = v.size
    if k < 2 or not np.isfinite(v.mean()) or v.mean() == 0:
        return population
    half_infinite = (scipy.stats.t.ppf(0.5 + LEVEL / 2, k - 1) * v.std(ddof=1) / (target * abs(v.mean()))) ** 2
    # with the finite-population correction: n (M - 1) = n_inf (M - n)
    need = half_infinite * population / (population - 1 + half_infinite)
    return int(min(population, max(k, math.ceil(need))))


def estimate(table: pd.DataFrame, population: int, pilot: pd.DataFrame | None = None,
             target: float | None = None) -> SampledEta:
    """The estimate and its interval from the sampled bounds (``pilot``: the first stage, if two)."""
    values = per_contact(table)
    spread = per_contact(pilot) if pilot is not None else values
    est, half = {}, {}
    for key, v in values.items():
        s = spread.get(key, np.zeros(0))
        est[key] = float(v.mean()) if v.size else float("nan")
        if v.size == 0 or s.size < 2:
            half[key] = float("nan") if v.size == 0 else (0.0 if v.size >= population else float("inf"))
            continue
        t = scipy.stats.t.ppf(0.5 + LEVEL / 2, s.size - 1)
        half[key] = float(t * s.std(ddof=1) / math.sqrt(v.size) * _fpc(v.size, population))
    n = int(table.index.get_level_values("contact").nunique())
    first = int(pilot.index.get_level_values("contact").nunique()) if pilot is not None else n
    return SampledEta(est, half, n, first, population, "two-stage (Stein)" if pilot is not None else "one-stage", target)
