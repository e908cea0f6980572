"""Summary table, figure and claims of the eta-vs-mu study (from its per-packing rows)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

#: the three measures, with the normalisation written on the figure's axis
MEASURES = {
    "eta3_all": "eta_3 = <(max - min)> / <f_n>  (bounds, all components)",
    "eta_1": "eta_1 = sqrt(sum Var f_k) / ||<F>||  (samples)",
    "eta_2": "eta_2 = <||F_a - F_b||> / ||<F>||  (samples)",
}
#: a measure "tends to 0" at an end of the mu range when its value there is below this fraction of its peak
VANISH_FRACTION = 0.2
#: where the published peak lies (mu ~ 0.1): the grid neighbours of 0.1
PEAK_RANGE = (0.03, 0.3)
#: rigid-grain limit asked of the mu = 0 packings
Z_EXCESS_LIMIT = 0.05
#: x position standing for mu = 0 on the log axis
MU0_POSITION = 2e-4
#: figures averaged over seeds
COLUMNS = ("z", "z_all", "z_minus_z_iso", "n_w", "n_w_counting", "eta3_n", "eta3_t", "eta3_all", "eta3_n_midrange",
           "eta3_all_ci", "eta_1", "eta_2", "sampler_min_ess", "sampler_max_rhat", "sampler_ok", "eta3_worst_width",
           "max_violation", "ensemble_distance", "outside", "phi", "pressure", "lammps_seconds", "seconds")


def ok_rows(runs: pd.DataFrame) -> pd.DataFrame:
    return runs[runs["error"].fillna("") == ""] if "error" in runs else runs


def summarise(runs: pd.DataFrame) -> pd.DataFrame:
    """Mean and standard error over seeds per (dim, mu). ``sampler_ok_mean`` is the fraction of
    packings whose chains met the ESS and R-hat targets: eta_1 / eta_2 means include the others,
    whose values are estimates from chains that had not mixed (drawn hollow in the figure)."""
    ok = ok_rows(runs).copy()
    if "sampler_ok" in ok:
        ok["sampler_ok"] = ok["sampler_ok"].astype(float)
    cols = [c for c in COLUMNS if c in ok]
    for c in cols:
        ok[c] = pd.to_numeric(ok[c], errors="coerce")
    g = ok.groupby(["dim", "mu"])[cols]
    out = g.mean().add_suffix("_mean").join(g.sem().add_suffix("_sem")).join(g.count().add_suffix("_count"))
    return out.assign(packings=g.size()).reset_index()


def _x(mu: np.ndarray) -> np.ndarray:
    return np.where(mu > 0, mu, MU0_POSITION)


def plot(summary: pd.DataFrame, runs: pd.DataFrame, path: Path, *, pressure: float, sizes: Mapping[int, int],
         seeds: int) -> None:
    """The three measures against mu (log x; mu = 0 drawn at the left edge) and z(mu), one row per dim."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    dims = sorted(summary["dim"].unique()) if len(summary) else [2]
    fig = Figure(figsize=(10.0, 3.6 * len(dims)))
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(dims), 2, squeeze=False)
    ok = ok_rows(runs)
    styles = {"eta3_all": ("o-", "C0"), "eta_1": ("s--", "C1"), "eta_2": ("^:", "C2")}
    for row, dim in zip(axes, dims):
        ax_eta, ax_z = row
        s = summary[summary["dim"] == dim].sort_values("mu")
        r = ok[ok["dim"] == dim]
        x = _x(s["mu"].to_numpy(float))
        for name, label in MEASURES.items():
            if f"{name}_mean" not in s or not np.isfinite(s[f"{name}_mean"]).any():
                continue
            fmt, color = styles[name]
            values = pd.to_numeric(r[name], errors="coerce")
            sampled = name != "eta3_all"
            mixed = r["sampler_ok"].astype(bool).to_numpy() if sampled else np.ones(len(r), bool)
            for keep, face in ((mixed, color), (~mixed, "none")):
                ax_eta.plot(_x(r["mu"].to_numpy(float))[keep], values[keep], fmt[0], mfc=face, color=color,
                            alpha=0.5, ms=3)
            ax_eta.errorbar(x, s[f"{name}_mean"], yerr=s[f"{name}_sem"], fmt=fmt[1:], color=color, capsize=2,
                            label=label)
            all_mixed = (s["sampler_ok_mean"].to_numpy() >= 1.0) if sampled else np.ones(len(s), bool)
            for keep, face in ((all_mixed, color), (~all_mixed, "white")):
                ax_eta.plot(x[keep], s[f"{name}_mean"].to_numpy()[keep], fmt[0], mfc=face, color=color, ms=6)
        ax_z.plot(_x(r["mu"].to_numpy(float)), r["z"], ".", color="0.6", ms=4)
        ax_z.errorbar(x, s["z_mean"], yerr=s["z_sem"], fmt="o-", color="k", ms=4, capsize=2,
                      label="z (load-bearing, rattlers pruned)")
        ax_z.axhline(2 * dim, ls=":", color="C3", lw=0.9, label=f"2d = {2 * dim}")
        ax_z.axhline(dim + 1, ls="--", color="C3", lw=0.9, label=f"d + 1 = {dim + 1}")
        for ax in row:
            ax.set_xscale("log")
            ticks = [MU0_POSITION, 1e-3, 1e-2, 1e-1, 1, 10]
            ax.set_xticks(ticks, ["0", "1e-3", "0.01", "0.1", "1", "10"])
            ax.set_xlabel("friction coefficient mu  (mu = 0 at the left edge)")
            ax.legend(fontsize=7)
        ax_eta.set_ylabel("eta_3: / <f_n>;  eta_1, eta_2: / ||<F>||\n(hollow: chains short of ESS 200 / R-hat 1.05)",
                          fontsize=8)
        ax_eta.set_title(f"{dim}D, N = {sizes[dim]}: indeterminacy", fontsize=9)
        ax_z.set_ylabel("contact number z")
        ax_z.set_title(f"{dim}D, N = {sizes[dim]}: contact number", fontsize=9)
    per_point = summary["packings"] if len(summary) else pd.Series([0])
    count = f"{per_point.min()}" if per_point.min() == per_point.max() else f"{per_point.min()}-{per_point.max()}"
    fig.suptitle(f"LAMMPS bidisperse packings at p = {pressure:g} (lj units), {count} of {seeds} seed(s) per mu; "
                 "means over seeds with standard errors, dots: packings", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)


def _peak(s: pd.DataFrame, name: str, rng: np.random.Generator, runs: pd.DataFrame) -> tuple[float, float]:
    """mu at the largest seed mean, and how often a bootstrap over seeds puts the peak at the same mu."""
    means = s.set_index("mu")[f"{name}_mean"].dropna()
    if means.empty:
        return float("nan"), float("nan")
    best = float(means.idxmax())
    per_mu = {mu: pd.to_numeric(g[name], errors="coerce").dropna().to_numpy() for mu, g in runs.groupby("mu")}
    per_mu = {mu: v for mu, v in per_mu.items() if len(v)}
    hits = 0
    for _ in range(1000):
        boot = {mu: rng.choice(v, len(v)).mean() for mu, v in per_mu.items()}
        hits += max(boot, key=boot.get) == best
    return best, hits / 1000


def claims(summary: pd.DataFrame, runs: pd.DataFrame, grid: Sequence[float]) -> str:
    """HOLDS / DOES NOT HOLD lines, with their numbers, for each dimension (NOT TESTED where the
    packings finished so far do not cover the mu ``grid`` asked for)."""
    lines = ["# eta_vs_mu claims (generated by studies/eta_vs_mu.py from eta_vs_mu.csv / eta_vs_mu_runs.csv)"]
    ok = ok_rows(runs).copy()
    rng = np.random.default_rng(0)
    verdict = {True: "HOLDS", False: "DOES NOT HOLD"}
    for dim in sorted(summary["dim"].unique()):
        s = summary[summary["dim"] == dim].sort_values("mu")
        r = ok[ok["dim"] == dim]
        lines.append(f"\n## {dim}D ({int(s['packings'].sum())} packings)")
        zero = s[s["mu"] == 0]
        if len(zero):
            excess = float(zero["z_minus_z_iso_mean"].iloc[0])
            lines.append(f"{verdict[excess < Z_EXCESS_LIMIT]}: rigid-grain limit, z(mu = 0) - 2d = {excess:.4f} "
                         f"+- {float(zero['z_minus_z_iso_sem'].iloc[0]):.4f} < {Z_EXCESS_LIMIT}")
        z = s.set_index("mu")
        if 0.01 in z.index and 1.0 in z.index:
            drop = float(z.loc[0.01, "z_mean"] - z.loc[1.0, "z_mean"])
            err = float(np.hypot(z.loc[0.01, "z_sem"], z.loc[1.0, "z_sem"]))
            # with one packing per mu there is no seed error: the sign of the drop decides alone
            significant = drop > 0 and not drop <= 3 * err
            error = f"+- {err:.3f}" if np.isfinite(err) else "(one packing per mu: no error over seeds)"
            lines.append(f"{verdict[bool(significant)]}: z drops between mu = 0.01 and 1: "
                         f"{z.loc[0.01, 'z_mean']:.3f} -> {z.loc[1.0, 'z_mean']:.3f} (drop {drop:.3f} {error}; "
                         f"z_iso {2 * dim} -> {dim + 1})")
        else:
            lines.append("NOT TESTED: z drops between mu = 0.01 and 1 (no packings at both)")
        for name in MEASURES:
            have = s.loc[np.isfinite(s[f"{name}_mean"]), "mu"].tolist() if f"{name}_mean" in s else []
            ends = [m for m in (min(grid), max(grid)) if m not in have]
            if len(have) < 3 or ends:
                lines.append(f"NOT TESTED: {name} against mu: values at mu = {', '.join(f'{m:g}' for m in have) or 'none'}"
                             f" of the grid's {', '.join(f'{m:g}' for m in grid)} (a peak and both ends need the ends "
                             "and at least 3 values)")
                continue
            best, share = _peak(s, name, rng, r)
            peak = float(z.loc[best, f"{name}_mean"])
            inside = PEAK_RANGE[0] <= best <= PEAK_RANGE[1]
            gaps = [m for m in grid if m not in have]
            coverage = f"; no value at mu = {', '.join(f'{m:g}' for m in gaps)}" if gaps else ""
            backing = ""
            if name != "eta3_all":
                at = r[r["mu"] == best]
                backing = f"; chains mixed in {int(at['sampler_ok'].astype(bool).sum())} of {len(at)} packings there"
            lines.append(f"{verdict[inside]}: {name} peaks near mu ~ 0.1: maximum {peak:.4g} at mu = {best:g} "
                         f"(in {share:.0%} of 1000 bootstrap resamples over seeds; asked: {PEAK_RANGE[0]:g} <= mu <= "
                         f"{PEAK_RANGE[1]:g}{backing}{coverage})")
            for end, label in ((min(grid), "small"), (max(grid), "large")):
                value = float(z.loc[end, f"{name}_mean"]) if end in z.index else float("nan")
                small = np.isfinite(value) and value < VANISH_FRACTION * peak
                lines.append(f"{verdict[bool(small)]}: {name} tends to 0 at {label} mu: {value:.4g} at mu = {end:g} "
                             f"= {value / peak:.3f} of the peak (asked: < {VANISH_FRACTION:g})")
        kinds = r["sampler"].fillna("").astype(str).str.split(":").str[0].str.split(" \\(").str[0]
        counts = ", ".join(f"{k or 'off'}: {v}" for k, v in kinds.value_counts().items())
        lines.append(f"note: eta_1 / eta_2 chains per packing ({counts}); 'ok' and 'single point' met ESS >= 200 and "
                     "R-hat < 1.05 in every force variable (eta_vs_mu_runs.csv, column sampler, gives the rest)")
        if "eta3_status" in r:
            certified = int((r["eta3_status"] == "certified").sum())
            lines.append(f"note: eta_3 bounds certified to 1e-6 <f> in {certified} of {len(r)} packings; "
                         f"largest 95% half-width of eta_3 {pd.to_numeric(r['eta3_all_ci']).max():.3g}")
    return "\n".join(lines) + "\n"
