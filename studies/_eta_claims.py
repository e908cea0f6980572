"""The claims of the eta-vs-mu study: each line HOLDS or DOES NOT HOLD, with its numbers and errors.

Per dimension (the mu grid at one pressure):

- the rigid-grain limit at mu = 0 and the fall of z between mu = 0.01 and 1;
- the mechanism, independent of the protocol: the peak of each measure lies within one grid step
  of the mu where z(mu) falls fastest (most negative dz / dlog mu, central differences of the seed
  means), with how often a bootstrap over seeds agrees;
- the literature's picture (Unger et al. 2005; Shaebani et al. 2009): a peak at mu ~ 0.1 and
  vanishing indeterminacy at both ends;
- how trustworthy the inputs are: certified bounds, chains at their targets.

Then the isostatic ends (the 2D pressure series at mu = 0 and 10): how close to z_iso the
protocol got, and a power-law fit eta_3 = A (z - z_iso)^beta with the exponent's 95% interval.

Errors are over seeds where a mu has >= 2 packings, else the packing's own interval; every
section says which.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from _eta_measures import NOT_RUN_YET, TARGET_ESS, TARGET_RHAT
from _eta_report import ok_rows

#: a measure "tends to 0" at an end of the mu range when its value there is below this fraction of its peak
VANISH_FRACTION = 0.2
#: where the published peak lies (mu ~ 0.1): the grid neighbours of 0.1
PEAK_RANGE = (0.03, 0.3)
#: rigid-grain limit asked of the mu = 0 packings
Z_EXCESS_LIMIT = 0.05
#: the pressure series has reached the isostatic end once z - z_iso is at most this
SERIES_REACH = 0.005
#: bootstrap resamples over seeds (fixed generator seed: the claims file is reproducible)
BOOTSTRAP = 1000
#: the measures whose peak is located, and their meaning
PEAK_MEASURES = {
    "eta3_all": "eta_3, <max - min> / <f_n> over all components",
    "eta3_n": "eta_3 of the normal forces, <max - min> / <f_n>",
    "eta3_n_midrange": "eta_3 of the normal forces, <(max - min) / ((max + min) / 2)> (the literature's normalisation)",
    "eta_1": "sqrt(sum Var f_k) / ||<F>||, chains",
    "eta_2": "<||F_a - F_b||> / ||<F>||, chains",
}
VERDICT = {True: "HOLDS", False: "DOES NOT HOLD"}


def steepest_fall(z_by_mu: pd.Series) -> float:
    """The positive mu with the most negative dz / dlog10(mu) (central differences; one-sided at the ends)."""
    z = z_by_mu[z_by_mu.index > 0].dropna().sort_index()
    if len(z) < 2:
        return float("nan")
    slope = np.gradient(z.to_numpy(float), np.log10(z.index.to_numpy(float)))
    return float(z.index[int(np.argmin(slope))])


def _grid_step(grid: Sequence[float], a: float, b: float) -> int:
    order = sorted(grid)
    return abs(order.index(a) - order.index(b))


def _mechanism(r: pd.DataFrame, name: str, grid: Sequence[float], rng: np.random.Generator) -> tuple[float, float, float]:
    """Peak mu and steepest-fall mu of the seed means, and the bootstrap share (over packings per
    mu, z and the measure drawn from the same packings) in which they are within one grid step."""
    rows = r[np.isfinite(pd.to_numeric(r[name], errors="coerce"))]
    values = {mu: (pd.to_numeric(g["z"]).to_numpy(float), pd.to_numeric(g[name]).to_numpy(float))
              for mu, g in rows.groupby("mu")}
    if len(values) < 3:
        return float("nan"), float("nan"), float("nan")
    mus = np.array(list(values))

    def locate(picks: list[np.ndarray]) -> tuple[float, float]:  # picks: per mu, indices of its packings
        z = pd.Series([values[mu][0][i].mean() for mu, i in zip(mus, picks)], index=mus)
        eta = np.array([values[mu][1][i].mean() for mu, i in zip(mus, picks)])
        return float(mus[int(np.argmax(eta))]), steepest_fall(z)

    peak, fall = locate([np.arange(len(values[mu][0])) for mu in mus])
    hits = 0
    for _ in range(BOOTSTRAP):
        n = [len(values[mu][0]) for mu in mus]
        p, f = locate([rng.integers(0, k, k) for k in n])
        hits += np.isfinite(f) and _grid_step(grid, p, f) <= 1
    return peak, fall, hits / BOOTSTRAP


def _chains_note(at: pd.DataFrame) -> str:
    mixed = int(at["sampler_ok"].astype(bool).sum())
    ess = pd.to_numeric(at["sampler_min_ess"], errors="coerce")
    rhat = pd.to_numeric(at["sampler_max_rhat"], errors="coerce")
    return (f"chains at their targets in {mixed} of {len(at)} packings there (min ESS {ess.min():.0f}-{ess.max():.0f}, "
            f"max R-hat {rhat.min():.3f}-{rhat.max():.3f})")


def _rests_on(r: pd.DataFrame, name: str) -> str:
    """Which packings a claim on ``name`` rests on: how many, and seeds per mu."""
    rows = r[np.isfinite(pd.to_numeric(r[name], errors="coerce"))]
    per_mu = rows.groupby("mu")["seed"].apply(lambda v: ",".join(str(int(x)) for x in sorted(v)))
    return (f"rests on {len(rows)} packings, seeds per mu: "
            + "; ".join(f"{mu:g}: {seeds}" for mu, seeds in per_mu.items()))


def _short_chains(r: pd.DataFrame) -> str:
    """Where chains ran and missed their targets, and where none ran yet at them: either way those packings
    are left out of eta_1 / eta_2 (a chain that starts at the centre and has not mixed underestimates the
    spread), so a mu with none left has no value."""
    pending = r["sampler"].fillna("").astype(str).str.startswith(NOT_RUN_YET)
    short = r[~r["sampler_ok"].astype(bool) & ~pending]
    parts = []
    if len(short):
        parts.append(f"chains short of their targets left out at mu = {', '.join(f'{m:g}' for m in sorted(set(short['mu'])))}")
    if pending.any():
        parts.append(f"no chains yet at mu = {', '.join(f'{m:g}' for m in sorted(set(r.loc[pending, 'mu'])))}")
    return "".join(f"; {p}" for p in parts)


def _dimension(s: pd.DataFrame, r: pd.DataFrame, dim: int, grid: Sequence[float], rng: np.random.Generator,
               bound_error: float) -> list[str]:
    seeds = r.groupby("mu").size()
    basis = (f"errors: standard errors over seeds ({seeds.min()}-{seeds.max()} packings per mu); peaks by a "
             f"bootstrap over seeds" if seeds.min() >= 2 else
             f"errors: one packing at {int((seeds < 2).sum())} mu value(s), so there the packing's own 95% interval "
             "(eta_3) stands in for an error over seeds")
    lines = [f"\n## {dim}D ({len(r)} packings)", f"note: {basis}"]
    z = s.set_index("mu")
    if 0.0 in z.index:
        excess, err = float(z.loc[0.0, "z_minus_z_iso_mean"]), float(z.loc[0.0, "z_minus_z_iso_sem"])
        lines.append(f"{VERDICT[excess < Z_EXCESS_LIMIT]}: rigid-grain limit, z(mu = 0) - 2d = {excess:.4f} +- {err:.4f} "
                     f"< {Z_EXCESS_LIMIT}")
    if 0.01 in z.index and 1.0 in z.index:
        drop = float(z.loc[0.01, "z_mean"] - z.loc[1.0, "z_mean"])
        err = float(np.hypot(z.loc[0.01, "z_sem"], z.loc[1.0, "z_sem"]))
        significant = drop > 0 and not drop <= 3 * err  # with one packing per mu (err NaN) the sign decides
        error = f"+- {err:.3f}" if np.isfinite(err) else "(one packing per mu: no error over seeds, the sign decides)"
        lines.append(f"{VERDICT[bool(significant)]}: z drops between mu = 0.01 and 1 by more than 3 standard errors: "
                     f"{z.loc[0.01, 'z_mean']:.3f} -> {z.loc[1.0, 'z_mean']:.3f} (drop {drop:.3f} {error}; "
                     f"z_iso {2 * dim} -> {dim + 1})")
    fall = steepest_fall(z["z_mean"])
    lines.append(f"note: z falls fastest at mu = {fall:g} (most negative dz / dlog10 mu of the seed means)")
    for name, meaning in PEAK_MEASURES.items():
        if f"{name}_mean" not in s:
            continue
        have = s.loc[np.isfinite(s[f"{name}_mean"]), "mu"].tolist()
        missing = [m for m in grid if m not in have]
        # a chain measure rests on the packings whose chains reached their targets only
        basis_rows = r[r["sampler_ok"].astype(bool)] if name.startswith("eta_") and "sampler_ok" in r else r
        peak, fall_at, share = _mechanism(basis_rows, name, grid, rng)
        if not np.isfinite(peak):
            lines.append(f"DOES NOT HOLD: {name} peaks within one grid step of the steepest fall of z: fewer than 3 mu "
                         f"values have a {meaning}")
            continue
        value = float(z.loc[peak, f"{name}_mean"])
        gaps = f"; no value at mu = {', '.join(f'{m:g}' for m in missing)}" if missing else ""
        chains = f"; {_chains_note(r[r['mu'] == peak])}{_short_chains(r)}" if name.startswith("eta_") else ""
        lines.append(f"{VERDICT[_grid_step(grid, peak, fall_at) <= 1]}: {name} ({meaning}) peaks within one grid step "
                     f"of the steepest fall of z: maximum {value:.4g} at mu = {peak:g}, z falls fastest at "
                     f"mu = {fall_at:g} (in {share:.0%} of {BOOTSTRAP} bootstrap resamples over seeds{chains}{gaps}; "
                     f"{_rests_on(basis_rows, name)})")
        inside = PEAK_RANGE[0] <= peak <= PEAK_RANGE[1]
        lines.append(f"{VERDICT[inside]}: {name} peaks near mu ~ 0.1 (the literature's value): maximum at mu = {peak:g} "
                     f"(asked: {PEAK_RANGE[0]:g} <= mu <= {PEAK_RANGE[1]:g})")
        for end, label in ((min(grid), "small"), (max(grid), "large")):
            at = float(z.loc[end, f"{name}_mean"]) if end in z.index else float("nan")
            small = np.isfinite(at) and at < VANISH_FRACTION * value
            lines.append(f"{VERDICT[bool(small)]}: {name} tends to 0 at {label} mu: {at:.4g} at mu = {end:g} = "
                         f"{at / value:.3f} of the peak (asked: < {VANISH_FRACTION:g})")
    lines += _inputs(r, bound_error)
    return lines


def _inputs(r: pd.DataFrame, bound_error: float) -> list[str]:
    """Whether the bounds and the chains behind the numbers reached what they were asked."""
    lines = []
    if "eta3_status" in r:
        bad = r[r["eta3_status"] != "certified"]
        detail = "; ".join(f"{row.key}: {row.eta3_status}, widest {row.eta3_worst_width:.2g} <f> (its eta_3 95% "
                           f"half-width {row.eta3_all_ci:.2g})" for row in bad.itertuples())
        lines.append(f"{VERDICT[bad.empty]}: every eta_3 comes from bounds certified to {bound_error:g} <f> "
                     f"({len(r) - len(bad)} of {len(r)} packings" + (f"; averaged in, flagged here: {detail})" if detail
                                                                      else ")"))
    if "sampler_ok" in r:
        not_ok = r[~r["sampler_ok"].astype(bool)]
        pending = not_ok["sampler"].fillna("").str.startswith(NOT_RUN_YET)
        short = not_ok[~pending]
        where = ", ".join(f"{m:g}" for m in sorted(short["mu"].unique()))
        ess = pd.to_numeric(short["sampler_min_ess"], errors="coerce")
        reached = (f"; short at mu = {where}: min ESS {ess.min():.0f}-{ess.max():.0f}, dimension "
                   f"{int(short['sampler_dim'].min())}-{int(short['sampler_dim'].max())}; left out of the chain "
                   "measures" if len(short) else "")
        if pending.any():
            waiting = ", ".join(f"{m:g}" for m in sorted(not_ok.loc[pending, "mu"].unique()))
            reached += f"; no chains yet at these targets: {int(pending.sum())} packings at mu = {waiting}"
        lines.append(f"{VERDICT[not_ok.empty]}: chains reached bulk and folded ESS >= {TARGET_ESS:g} and R-hat < {TARGET_RHAT:g} "
                     "in every force variable in "
                     f"every packing ({len(r) - len(not_ok)} of {len(r)}{reached})")
    return lines


def _series(series: pd.DataFrame) -> list[str]:
    """Reach and power-law fit of eta_3 against z - z_iso at each series mu."""
    import scipy.stats

    if series.empty:
        return []
    pressures = sorted(series["pressure"].unique(), reverse=True)
    lines = [f"\n## isostatic ends: 2D pressure series (p = {', '.join(f'{p:g}' for p in pressures)}; "
             f"{series.groupby(['mu', 'pressure']).size().max()} seed(s) each)",
             "note: errors of the exponent from the least-squares fit of log eta_3 on log(z - z_iso) over every "
             "packing of the series (t interval, 95%)"]
    for mu, g in series.groupby("mu"):
        x = pd.to_numeric(g["z_minus_z_iso"], errors="coerce").to_numpy()
        y = pd.to_numeric(g["eta3_all"], errors="coerce").to_numpy()
        lowest = float(np.nanmin(x))
        at = g.iloc[int(np.nanargmin(x))]
        lines.append(f"{VERDICT[lowest <= SERIES_REACH]}: at mu = {mu:g} the series reaches z - z_iso <= {SERIES_REACH:g}: "
                     f"lowest {lowest:.4g} (p = {at['pressure']:g}, seed {int(at['seed'])})")
        at_p = [(p, (g["pressure"] == p).to_numpy()) for p in pressures if (g["pressure"] == p).any()]
        points = ", ".join(f"p = {p:g}: z - z_iso {np.mean(x[m]):.4g}, eta_3 {np.mean(y[m]):.4g}" for p, m in at_p)
        lines.append(f"note: mu = {mu:g} means per pressure: {points}")
        keep = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
        if keep.sum() < 3:
            lines.append(f"DOES NOT HOLD: eta_3 vanishes as a power of z - z_iso at mu = {mu:g}: {int(keep.sum())} "
                         "packings with z > z_iso and eta_3 > 0, a fit needs 3")
            continue
        fit = scipy.stats.linregress(np.log(x[keep]), np.log(y[keep]))
        half = scipy.stats.t.ppf(0.975, keep.sum() - 2) * fit.stderr if keep.sum() > 2 else np.inf
        lo, hi = fit.slope - half, fit.slope + half
        lines.append(f"{VERDICT[bool(lo > 0)]}: eta_3 vanishes as a power of z - z_iso at mu = {mu:g}: eta_3 = "
                     f"{np.exp(fit.intercept):.3g} (z - z_iso)^beta, beta = {fit.slope:.3f} +- {fit.stderr:.3f} "
                     f"(95% interval [{lo:.3f}, {hi:.3f}] above 0; {int(keep.sum())} packings, r = {fit.rvalue:.3f})")
    return lines


def claims(summary: pd.DataFrame, runs: pd.DataFrame, grid: Sequence[float], *, series: pd.DataFrame,
           bound_error: float) -> str:
    """The claims file: per dimension of the mu grid (``summary`` / ``runs``), then the series."""
    lines = ["# eta_vs_mu claims (generated by studies/eta_vs_mu.py from eta_vs_mu.csv, eta_vs_pressure.csv and "
             "eta_vs_mu_runs.csv)"]
    ok = ok_rows(runs)
    rng = np.random.default_rng(0)
    for dim in sorted(summary["dim"].unique()):
        lines += _dimension(summary[summary["dim"] == dim].sort_values("mu"), ok[ok["dim"] == dim], int(dim),
                            sorted(set(grid) & set(ok.loc[ok["dim"] == dim, "mu"])) or list(grid), rng, bound_error)
    lines += _series(ok_rows(series))
    lines += _failures(pd.concat([runs, series]).drop_duplicates("key") if "key" in runs else runs)
    return "\n".join(lines) + "\n"


def _failures(runs: pd.DataFrame) -> list[str]:
    """The packings left out of every claim above, each with its error (a packing LAMMPS left unbalanced,
    one no force network balances, is data about the protocol, not a hole in the table)."""
    if "error" not in runs:
        return []
    failed = runs[runs["error"].fillna("") != ""]
    if not len(failed):
        return []
    lines = ["", f"## failed packings ({len(failed)}, left out of every claim above)"]
    lines += [f"note: {row['key']}: {row['error']}" for _, row in failed.sort_values("key").iterrows()]
    return lines
