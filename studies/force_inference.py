"""Force inference on synthetic measurements: how close to the truth the nearest balanced network gets.

Truth: the contact forces of 2D frictional LAMMPS packings (N = 500 bidisperse disks, mu = 0.3,
periodic; :func:`fneopt.scenes.lammps_packing.lammps_packing`), balanced by the DEM to its rest
criterion. Measurements: the truth plus noise at 5, 10 and 20% of <fn>, Gaussian (every force
component gets ``level <fn> xi``) or multiplicative (every component multiplied by ``1 + level
xi``), ``xi`` standard normal, several realisations per level (seeded). Each measurement is
inferred (:func:`fneopt.inference.infer_forces`, stress free, ``sigma = level <fn>``) by the OSQP
fast path and by Clarabel, and compared with the truth: the rms error per contact of the
measurement, of the inferred network and of the Chebyshev centre of the ensemble (what force
balance alone gives, with the stress of the balanced DEM forces; :mod:`fneopt.center`). Finally
the ensemble bounds (min, max of fn and ft over every balanced network, each certified to 1e-6
<f>; :func:`fneopt.bounds`) of the first packing, for every ``--stride``-th contact: how much a
measurement pins down compared with balance alone.

Outputs in ``--out`` (default ``studies/results/force_inference``): ``force_inference.csv``
(one row per inference), ``force_inference_summary.csv`` (means per noise kind and level),
``force_inference_bounds.csv`` (bounds per contact and component: the engine's table, its
``width`` column the range ``(max - min) / <fn>`` and ``certified_width`` the engine's certified
error of the bounds, force units), ``force_inference.png`` and
``claims.txt`` (the issue's must-hold figures, HOLDS / DOES NOT HOLD with numbers).

Usage::

    python studies/force_inference.py                       # 2 packings, 3 realisations: a few minutes
    python studies/force_inference.py --quick --out /tmp/fi # 1 packing, 1 realisation, coarse bounds
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

LEVELS = (0.05, 0.10, 0.20)
KINDS = ("gaussian", "multiplicative")
MU = 0.3


def rms(a: np.ndarray, b: np.ndarray, scale: float) -> float:
    """Root mean square over contacts of |a - b| (force vectors), relative to ``scale``."""
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1)))) / scale


def noisy(truth: np.ndarray, kind: str, level: float, mean_fn: float, rng: np.random.Generator) -> np.ndarray:
    xi = rng.standard_normal(truth.shape)
    return truth + level * mean_fn * xi if kind == "gaussian" else truth * (1 + level * xi)


def packing(seed: int, n: int, cache: Path):
    from fneopt.io import load_network, save_network
    from fneopt.scenes.lammps_packing import lammps_packing

    path = cache / f"lammps_n{n}_mu{MU}_seed{seed}.json"
    if path.exists():
        return load_network(path)
    net = lammps_packing(n, 2, mu=MU, pressure=0.1, seed=seed)
    save_network(net, path)
    return net


def run(args: argparse.Namespace) -> int:
    from fneopt.center import chebyshev_center
    from fneopt.check import balanced_stress
    from fneopt.inference import infer_forces
    from fneopt.model import build_model
    from fneopt.sweep import bounds

    out = Path(args.out)
    (out / "networks").mkdir(parents=True, exist_ok=True)
    rows, bounds_table = [], None
    for seed in args.seeds:
        net = packing(seed, args.n, out / "networks")
        truth = net.recorded_force
        fn_truth = np.einsum("md,md->m", truth, net.normal)
        mean_fn = float(fn_truth.mean())
        model = build_model(net, mu=MU, stress=balanced_stress(net, mu=MU))
        centre = chebyshev_center(model)
        f_centre = centre.fn[:, None] * net.normal + centre.ft[:, :1] * net.tangent_basis()[:, 0]
        err_centre = rms(f_centre, truth, mean_fn)
        print(f"packing seed {seed}: {net.n_grains} disks, {net.n_contacts} contacts, <fn> = {mean_fn:.4g}; "
              f"centre error {err_centre:.3f} <fn>", flush=True)
        rng = np.random.default_rng(1000 + seed)
        for kind in KINDS:
            for level in LEVELS:
                for rep in range(args.realisations):
                    measured = dataclasses.replace(net, recorded_force=noisy(truth, kind, level, mean_fn, rng))
                    sigma = level * mean_fn
                    t0 = time.perf_counter()
                    fast = infer_forces(measured, sigma_n=sigma, sigma_t=sigma, mu=MU, solver="osqp")
                    t_fast = time.perf_counter() - t0
                    t0 = time.perf_counter()
                    accurate = infer_forces(measured, sigma_n=sigma, sigma_t=sigma, mu=MU, solver="clarabel")
                    t_acc = time.perf_counter() - t0
                    err_meas = rms(measured.recorded_force, truth, mean_fn)
                    err_inf = rms(fast.forces, truth, mean_fn)
                    after = fast.residuals_after
                    rows.append({
                        "seed": seed, "grains": net.n_grains, "contacts": net.n_contacts, "kind": kind, "level": level,
                        "realisation": rep, "error_measured": err_meas, "error_inferred": err_inf,
                        "ratio": err_inf / err_meas, "error_centre": err_centre,
                        "inferred_vs_centre": err_inf / err_centre,
                        "balance_after": max(after["force_balance"], after["torque_balance"]),
                        "balance_before": max(fast.residuals_before["force_balance"],
                                              fast.residuals_before["torque_balance"]),
                        "coulomb_violations_before": fast.residuals_before["coulomb_violations"],
                        "negative_fn_before": fast.residuals_before["negative_fn"],
                        "chi2_per_dof": fast.chi2_per_dof, "at_coulomb": fast.at_coulomb, "at_zero": fast.at_zero,
                        "osqp_seconds": t_fast, "osqp_polished": fast.polished, "clarabel_seconds": t_acc,
                        "clarabel_polished": accurate.polished,
                        "osqp_vs_clarabel": float(np.max(np.abs(fast.forces - accurate.forces))) / mean_fn,
                    })
                    r = rows[-1]
                    print(f"  {kind:14s} {level:4.2f} #{rep}: error {err_meas:.4f} -> {err_inf:.4f} (ratio "
                          f"{r['ratio']:.3f}); balance {r['balance_after']:.1e}; OSQP {t_fast:.2f} s; "
                          f"|OSQP - Clarabel| {r['osqp_vs_clarabel']:.1e} <fn>", flush=True)
        if bounds_table is None:
            t0 = time.perf_counter()
            ids = model.network.contact_id[::args.stride]
            b = bounds(model, contacts=ids, workers=args.threads)
            table = b.table.reset_index().rename(columns={"width": "certified_width"})
            table = table[table["status"] != "rattler"] if "status" in table else table
            comp = table["component"].to_numpy()
            cid = table["contact"].to_numpy()
            ft_truth = np.einsum("md,md->m", truth, net.tangent_basis()[:, 0])
            table["truth"] = np.where(comp == "n", fn_truth[cid], ft_truth[cid])
            table["width"] = (table["max"] - table["min"]) / mean_fn
            table["seed"] = seed
            bounds_table = table
            print(f"  bounds of {len(ids)} contacts: {b.total_solves} solves in {time.perf_counter() - t0:.1f} s, status "
                  f"{b.status} (certified to {b.worst_width / b.mean_force:.1e} <f>); median width "
                  f"{table['width'].median():.3f} <fn>", flush=True)
    frame = pd.DataFrame(rows)
    frame.to_csv(out / "force_inference.csv", index=False, float_format="%.6g")
    summary = frame.groupby(["kind", "level"]).agg(
        error_measured=("error_measured", "mean"), error_inferred=("error_inferred", "mean"), ratio=("ratio", "mean"),
        ratio_max=("ratio", "max"), error_centre=("error_centre", "mean"), chi2_per_dof=("chi2_per_dof", "mean"),
        runs=("ratio", "size")).reset_index()
    summary.to_csv(out / "force_inference_summary.csv", index=False, float_format="%.6g")
    bounds_table.to_csv(out / "force_inference_bounds.csv", index=False, float_format="%.6g")
    _plot(frame, bounds_table, out / "force_inference.png")
    claims = _claims(frame, summary, bounds_table)
    (out / "claims.txt").write_text(claims)
    print(claims)
    return 0


def _plot(frame: pd.DataFrame, bounds: pd.DataFrame, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2))
    FigureCanvasAgg(fig)
    ax, bx = fig.subplots(1, 2)
    for kind, marker in zip(KINDS, ("o", "s")):
        part = frame[frame["kind"] == kind].groupby("level").mean(numeric_only=True)
        ax.plot(part.index * 100, part["error_measured"], marker=marker, ls="--", color="tab:gray",
                label=f"measurement ({kind})")
        ax.plot(part.index * 100, part["error_inferred"], marker=marker, color="tab:blue", label=f"inferred ({kind})")
    ax.axhline(frame["error_centre"].mean(), color="tab:red", ls=":", label="Chebyshev centre (balance alone)")
    ax.set_xlabel("noise level, % of <fn>")
    ax.set_ylabel("rms error per contact / <fn>")
    ax.set_title(f"2D LAMMPS packings, N = {frame['grains'].iloc[0]}, mu = {MU}")
    ax.legend(fontsize=7)
    for comp, color in (("n", "tab:blue"), ("t", "tab:orange")):
        w = bounds.loc[bounds["component"] == comp, "width"].to_numpy()
        bx.hist(w, bins=40, range=(0, float(np.quantile(bounds["width"], 0.98))), alpha=0.6, color=color,
                label=f"f{comp}: max - min over the ensemble")
    for level in LEVELS:
        bx.axvline(2 * level, color="k", ls=":", lw=1)
    bx.set_xlabel("width / <fn>  (dotted: 2 x noise level 5, 10, 20%)")
    bx.set_ylabel("contacts")
    bx.set_title("what force balance alone leaves open")
    bx.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def _claims(frame: pd.DataFrame, summary: pd.DataFrame, bounds: pd.DataFrame) -> str:
    def verdict(ok: bool) -> str:
        return "HOLDS" if ok else "DOES NOT HOLD"

    lines = ["Force inference on synthetic measurements (studies/force_inference.py)", ""]
    worst = float(frame["balance_after"].max())
    lines.append(f"1. Inferred forces balanced to 1e-9 <fn>: {verdict(worst <= 1e-9)}: worst force/torque residual "
                 f"{worst:.2e} <fn> over {len(frame)} inferences (measurements: median "
                 f"{frame['balance_before'].median():.3f} <fn>).")
    closer = bool((frame["ratio"] < 1).all())
    per = "; ".join(f"{r.kind} {r.level:.0%}: {r.ratio:.3f} (max {r.ratio_max:.3f})" for r in summary.itertuples())
    lines.append(f"2. Inferred closer to the truth than the measurement at every level: {verdict(closer)}: error ratio "
                 f"inferred / measured, mean over runs: {per}.")
    ten = summary[summary["level"] == 0.10]["ratio_max"].max()
    lines.append(f"3. Well below 1 at 10% (< 0.5): {verdict(ten < 0.5)}: largest ratio at 10% {ten:.3f}.")
    slow = float(frame["osqp_seconds"].max())
    lines.append(f"4. A {frame['grains'].iloc[0]}-disk frame infers in under 5 s (OSQP path, model build included): "
                 f"{verdict(slow < 5)}: largest {slow:.2f} s, median {frame['osqp_seconds'].median():.2f} s "
                 f"(Clarabel median {frame['clarabel_seconds'].median():.2f} s); {os.cpu_count()} CPUs, shared.")
    diff = float(frame["osqp_vs_clarabel"].max())
    lines.append(f"5. OSQP agrees with Clarabel within 1e-4 <fn>: {verdict(diff <= 1e-4)}: largest difference "
                 f"{diff:.2e} <fn> (polish: OSQP {', '.join(sorted(set(frame['osqp_polished'])))}; Clarabel "
                 f"{', '.join(sorted(set(frame['clarabel_polished'])))}).")
    beat = bool((frame["inferred_vs_centre"] < 1).all())
    lines.append(f"6. A measurement pins the forces down better than balance alone (inferred error below the Chebyshev "
                 f"centre's, {frame['error_centre'].mean():.3f} <fn>) at every level: {verdict(beat)}: largest ratio "
                 f"{frame['inferred_vs_centre'].max():.3f}.")
    med = {c: float(bounds.loc[bounds['component'] == c, 'width'].median()) for c in ("n", "t")}
    inside = float(np.mean((bounds["truth"] >= bounds["min"] - 1e-6) & (bounds["truth"] <= bounds["max"] + 1e-6)))
    lines.append(f"7. Ensemble bounds of the real-size network ({bounds['contact'].nunique()} contacts): median width "
                 f"max - min = {med['n']:.3f} <fn> (fn), {med['t']:.3f} <fn> (ft); DEM truth inside its bounds for "
                 f"{inside:.1%} of the components (info: the measurement's 2 sigma band at 10% is 0.2 <fn>).")
    mean_chi = summary[summary["kind"] == "gaussian"]["chi2_per_dof"].mean()
    lines.append(f"8. Gaussian noise with the right sigma gives chi2/dof near 1: {verdict(0.7 < mean_chi < 1.3)}: mean "
                 f"{mean_chi:.3f}.")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "force_inference"))
    p.add_argument("--n", type=int, default=500, help="disks per packing")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2], help="LAMMPS seeds of the packings")
    p.add_argument("--realisations", type=int, default=3, help="noise realisations per kind and level")
    p.add_argument("--stride", type=int, default=4, help="bounds for every stride-th contact of the first packing")
    p.add_argument("--threads", type=int, default=2, help="workers of the bounds sweep")
    p.add_argument("--quick", action="store_true", help="1 packing, 1 realisation, bounds of every 20th contact")
    args = p.parse_args(argv)
    if args.quick:
        args.seeds, args.realisations, args.stride = args.seeds[:1], 1, 20
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
