"""Summary tables and figures of the eta-vs-mu study (from its per-packing rows; claims: :mod:`_eta_claims`)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd
from _eta_measures import TARGET_ESS, TARGET_RHAT

#: what a hollow marker means
SHORT = f"chains short of ESS {TARGET_ESS:g} / R-hat {TARGET_RHAT:g}"

#: the three measures, with the normalisation written on the figure's axis
MEASURES = {
    "eta3_all": "eta_3 = <(max - min)> / <f_n>  (bounds, all components)",
    "eta_1": "eta_1 = sqrt(sum Var f_k) / ||<F>||  (samples)",
    "eta_2": "eta_2 = <||F_a - F_b||> / ||<F>||  (samples)",
}
#: measures from the chains: they count only where the chains met their targets
CHAIN_MEASURES = ("eta_1", "eta_1_se", "eta_2")
#: x position standing for mu = 0 on the log axis
MU0_POSITION = 2e-4
#: figures averaged over seeds
COLUMNS = ("z", "z_all", "z_minus_z_iso", "n_w", "n_w_counting", "eta3_n", "eta3_t", "eta3_all", "eta3_n_midrange",
           "eta3_all_midrange", "eta3_all_ci", "eta_1", "eta_1_se", "eta_2", "sampler_min_ess", "sampler_max_rhat",
           "sampler_ok", "eta3_worst_width", "max_violation", "ensemble_distance", "outside", "phi",
           "measured_pressure", "lammps_seconds", "seconds")


def ok_rows(runs: pd.DataFrame) -> pd.DataFrame:
    return runs[runs["error"].fillna("") == ""] if "error" in runs else runs


def summarise(runs: pd.DataFrame, by: tuple[str, ...] = ("dim", "mu")) -> pd.DataFrame:
    """Mean and standard error over seeds per (dim, mu). ``sampler_ok_mean`` is the fraction of
    packings whose chains met the ESS and R-hat targets; the chain measures (:data:`CHAIN_MEASURES`)
    are averaged over those packings only (``*_count`` says how many), never over chains that had
    not mixed (a mu where some packings lack them is drawn hollow in the figure)."""
    ok = ok_rows(runs).copy()
    cols = [c for c in COLUMNS if c in ok]
    for c in cols:
        ok[c] = pd.to_numeric(ok[c], errors="coerce")
    if "sampler_ok" in ok:
        ok["sampler_ok"] = ok["sampler_ok"].astype(bool).astype(float)
        for c in CHAIN_MEASURES:
            if c in ok:
                ok.loc[ok["sampler_ok"] < 1, c] = np.nan
    g = ok.groupby(list(by))[cols]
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
        ax_eta.set_ylabel(f"eta_3: / <f_n>;  eta_1, eta_2: / ||<F>||\n(hollow: {SHORT})",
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


def summarise_series(series: pd.DataFrame) -> pd.DataFrame:
    """The pressure series' rows: means and standard errors per (mu, pressure)."""
    if series.empty:
        return pd.DataFrame(columns=["mu", "pressure", "packings"])
    return summarise(series, by=("mu", "pressure"))


def plot_against_z(runs: pd.DataFrame, path: Path) -> None:
    """Every measure against z - z_iso (log-log), one panel per measure: both dimensions (marker),
    every mu (colour), the pressure series drawn with black edges; hollow: chains short of the targets."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    ok = ok_rows(runs)
    fig = Figure(figsize=(13.0, 4.0))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(MEASURES), squeeze=False)[0]
    mus = sorted(ok["mu"].unique()) if len(ok) else []
    colors = {mu: f"C{k % 10}" for k, mu in enumerate(mus)}
    for ax, (name, label) in zip(axes, MEASURES.items()):
        for (dim, mu), g in ok.groupby(["dim", "mu"]):
            x = pd.to_numeric(g["z_minus_z_iso"], errors="coerce").to_numpy()
            y = pd.to_numeric(g[name], errors="coerce").to_numpy()
            mixed = g["sampler_ok"].astype(bool).to_numpy() if name != "eta3_all" else np.ones(len(g), bool)
            in_series = g["series"].astype(bool).to_numpy() if "series" in g else np.zeros(len(g), bool)
            keep = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
            for mask, face in ((keep & mixed, colors[mu]), (keep & ~mixed, "none")):
                ax.scatter(x[mask], y[mask], marker="o" if dim == 2 else "^", facecolors=face, s=22,
                           edgecolors=np.where(in_series[mask], "k", colors[mu]).tolist(),
                           label=f"{dim}D, mu = {mu:g}" if face != "none" and mask.any() else None)
        if not ax.collections or not any(len(c.get_offsets()) for c in ax.collections):
            ax.text(0.5, 0.5, "no positive values yet", ha="center", transform=ax.transAxes)
        else:
            ax.set_xscale("log")
            ax.set_yscale("log")
        ax.set_xlabel("z - z_iso  (z_iso = 2d at mu = 0, d + 1 with friction)")
        ax.set_title(label, fontsize=8)
    axes[0].legend(fontsize=6, ncol=2)
    fig.suptitle("indeterminacy against distance from isostaticity: circles 2D, triangles 3D, black edge: "
                 f"pressure series, hollow: {SHORT}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
