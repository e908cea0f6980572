"""Speed against error of the per-contact bounds: exact simplex, interior point, first-order, pyramids.

Every method is one call of :func:`fneopt.bounds` (one worker), so every reported bound carries a
certified interval (its ``width``). Three cases, each a jammed packing
(:func:`fneopt.scenes.jammed.jammed`, pressure 1e-2, seed 1) with its bounds computed on a fixed,
seeded random subset of contacts (every component):

- ``2d-frictionless`` (``--n`` disks) and ``2d-frictional`` (the same contacts, mu = 0.5): the
  reference is ``bounds(exact=True, backend="highs")`` (simplex vertices, exact to rounding).
  Methods: HiGHS itself; Clarabel at tolerance 1e-4, 1e-6, 1e-8 and OSQP (ADMM) at eps 1e-3,
  1e-4, 1e-5, each a loose solver measured alone: ``bounds(error=1.0, backend=...,
  options=SolverOptions(tolerance=tol))``, an error so loose that no answer goes on to a tighter
  path (``escalated`` counts any that did); and the fast mode, ``bounds(error=1e-3,
  backend="osqp")`` at its default tolerances (ADMM; what it leaves wider than the error goes on
  to Clarabel, then to the crossover).
- ``3d-frictional`` (``--n3`` spheres, mu = 0.5): the reference is Clarabel at 1e-10 on the exact
  cone, asked for 1e-8 <f> (its row's certified_bound says what it reached: 5.2e-7 at 500 spheres).
  Methods: Clarabel at 1e-4, 1e-6, 1e-8 (alone, as above); the
  fast mode, ``bounds(error=1e-3)`` (Clarabel: OSQP takes no cones); and inscribed k-facet
  pyramids (k = 4, 8, 16, 32), LPs solved by Clarabel at 1e-10 (warm dual simplex took 200 s for
  k = 4 here), whose error is that of the approximation.

The errors are those of the bounds a method's solver computed: a minimum of a normal force that
the engine proves without its own solve (some verified network has ``fn <= error``: at
``error=1.0`` most of them, with an interval as wide as 1 <f>) is the error's, not the solver's,
and is left out (``mins_proven`` counts them). The loose solvers are measured at ``error=1.0``
because the error decides escalation: a tight one would send their answers on to the crossover.

Columns of ``speed_vs_error.csv``: case, method, tolerance (the first path's solver tolerance; NaN
for simplex), facets (pyramids, else 0), seconds, n_lps (every solver call,
``BoundsResult.total_solves``), max_eta_error (max |eta - eta_ref| over components whose two
ends were solved; normal: midrange, tangential: the reference's mean normal midrange),
max_bound_error_over_f (max |bound - bound_ref| / <f> over the solved bounds, <f> =
``BoundsResult.mean_force`` of the reference), certified_bound (the largest certified width of
those bounds, / <f>: a proven bound of their error; NaN for pyramids, whose certificate is of the
pyramid LP, not of the cone), error (the requested certified error, <f>), escalated (solves on the
paths after the first), mins_proven. ``speed_vs_error.png``: time against error, log-log, one
panel per case.

With ``--samples K1,K2,...`` the 2D frictionless case also measures the sampled <eta> (``bounds(sample=K,
seed=...)``, one worker, the default certified error) as time against the half-width of its 95% interval,
against the <eta> of a full sweep of the same packing (the population value the interval should cover).
Columns of ``sampled_eta.csv``: case, sample, seconds, estimate, half_width, relative_half_width, population_eta,
full_seconds, covered; ``sampled_eta.png``: seconds against relative half-width.

Usage::

    python studies/speed_vs_error.py --out OUT            # default sizes (several minutes, one core)
    python studies/speed_vs_error.py --quick --out OUT    # a small version, well under a minute
    python studies/speed_vs_error.py --n 1000 --cases 2d-frictionless,2d-frictional --samples 10,20,50,100 --out OUT
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

COLUMNS = ["case", "method", "tolerance", "facets", "seconds", "n_lps", "max_eta_error", "max_bound_error_over_f",
           "certified_bound", "error", "escalated", "mins_proven"]
CLARABEL_TOLS = (1e-4, 1e-6, 1e-8)
OSQP_TOLS = (1e-3, 1e-4, 1e-5)
FACETS = (4, 8, 16, 32)
CASES = ("2d-frictionless", "2d-frictional", "3d-frictional")
SAMPLED_COLUMNS = ["case", "sample", "seconds", "estimate", "half_width", "relative_half_width", "population_eta",
                   "full_seconds", "covered"]
MU = 0.5
#: the error of the loose-solver rows: wider than any of their intervals, so no answer is escalated
ALONE_ERROR = 1.0
#: the fast mode's certified error (<f>)
FAST_ERROR = 1e-3
#: the error of the 3D reference (Clarabel at 1e-10 on the cone)
REFERENCE_ERROR = 1e-8
#: midranges at most this fraction of the reference's mean normal midrange give no eta
ETA_FLOOR = 1e-9


def _solved(table: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Which mins and which maxes of ``table`` a solver computed (not proven by a network at ~0, not rattlers)."""
    live = (table["status"] != "rattler").to_numpy()
    return live & (table["path_min"] != "proven").to_numpy(), live


def _eta(table: pd.DataFrame, scale: float) -> np.ndarray:
    """eta from ``min`` and ``max``: normal components by their midrange, tangential ones by ``scale``."""
    lo, hi = table["min"].to_numpy(float), table["max"].to_numpy(float)
    normal = table.index.get_level_values("component") == "n"
    denom = np.where(normal, 0.5 * (lo + hi), scale)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(np.abs(denom) > ETA_FLOOR * scale, (hi - lo) / np.abs(denom), np.nan)


def measure(res, ref, f: float, *, certified: bool = True) -> dict[str, float]:
    """Errors of ``res`` against ``ref`` over the bounds ``res``'s solver computed, and their certified width, / ``f``."""
    table, R = res.table, ref.table.loc[res.table.index]
    mins, maxes = _solved(table)
    normal = (R.index.get_level_values("component") == "n") & (R["status"] != "rattler").to_numpy()
    scale = float(np.mean(0.5 * (R["min"] + R["max"]).to_numpy(float)[normal]))
    err_min = np.abs(table["min"] - R["min"]).to_numpy(float)[mins]
    err_max = np.abs(table["max"] - R["max"]).to_numpy(float)[maxes]
    bound = float(np.nanmax(np.concatenate([err_min, err_max]), initial=0.0))
    eta = np.abs(_eta(table, scale) - _eta(R, scale))[mins]
    width_min = (table["min"] - table["min_lower"]).to_numpy(float)[mins]
    width_max = (table["max_upper"] - table["max"]).to_numpy(float)[maxes]
    width = np.concatenate([width_min, width_max])
    width = float(np.max(np.where(np.isnan(width), np.inf, width), initial=0.0))
    return dict(max_eta_error=float(np.nanmax(eta)) if np.isfinite(eta).any() else float("nan"),
                max_bound_error_over_f=bound / f, certified_bound=width / f if certified else float("nan"))


def _row(case: str, method: str, tol: float, facets: int, res, errors: dict[str, float]) -> dict[str, Any]:
    first = res.paths[0]
    escalated = sum(v for k, v in res.n_solves.items() if k not in (first, "aggregate"))
    return dict(case=case, method=method, tolerance=tol, facets=facets, seconds=res.seconds, n_lps=res.total_solves,
                **errors, error=res.error, escalated=int(escalated), mins_proven=res.mins_proven)


def _first_tolerance(res, model) -> float:
    """The solver tolerance the first path of ``res`` ran at, with the engine's defaults."""
    from fneopt.sweep.paths import ADMM_TOLERANCE, ipm_tolerance

    if res.paths[0] == "admm":
        return ADMM_TOLERANCE
    if res.paths[0] == "ipm":
        return ipm_tolerance(res.error * res.mean_force / model.force_scale)
    return float("nan")


def run_case(case: str, model, ids: np.ndarray, reference: str, log) -> tuple[list[dict[str, Any]], Any]:
    """All methods of one case (2D cases: HiGHS reference; 3D: Clarabel 1e-10 on the cone)."""
    from fneopt.solve import SolverOptions
    from fneopt.sweep import bounds

    rows: list[dict[str, Any]] = []
    if reference == "highs":
        ref = bounds(model, exact=True, backend="highs", contacts=ids, workers=1)
    else:
        ref = bounds(model, error=REFERENCE_ERROR, backend="clarabel", options=SolverOptions(tolerance=1e-10),
                     contacts=ids, workers=1)
    f = ref.mean_force
    log(f"{case}: reference {reference} {ref.seconds:.1f} s, {ref.total_solves} solves, status {ref.status}, "
        f"certified width {ref.worst_width / f:.1e} <f>")
    zero = dict(max_eta_error=0.0, max_bound_error_over_f=0.0, certified_bound=measure(ref, ref, f)["certified_bound"])
    rows.append(_row(case, reference, float("nan") if reference == "highs" else 1e-10, 0, ref, zero))
    alone = [("clarabel", tol) for tol in CLARABEL_TOLS]
    if not model.has_cones:
        alone += [("osqp", tol) for tol in OSQP_TOLS]
    for backend, tol in alone:
        res = bounds(model, error=ALONE_ERROR, backend=backend, options=SolverOptions(tolerance=tol), contacts=ids,
                     workers=1)
        rows.append(_row(case, backend, tol, 0, res, measure(res, ref, f)))
        r = rows[-1]
        log(f"{case}: {backend} {tol:g} {res.seconds:.1f} s, error {r['max_bound_error_over_f']:.2e} <= certified "
            f"{r['certified_bound']:.2e}, {r['escalated']} escalated")
    backend = "clarabel" if model.has_cones else "osqp"
    res = bounds(model, error=FAST_ERROR, backend=backend, contacts=ids, workers=1)
    rows.append(_row(case, "fast", _first_tolerance(res, model), 0, res, measure(res, ref, f)))
    r = rows[-1]
    log(f"{case}: fast ({backend}, error {FAST_ERROR:g}) {res.seconds:.1f} s, error {r['max_bound_error_over_f']:.2e} "
        f"<= certified {r['certified_bound']:.2e}, {r['escalated']} escalated")
    return rows, ref


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    _pyplot().close(fig)


def run_sampled(case: str, model, samples: Sequence[int], seed: int, log) -> list[dict[str, Any]]:
    """Sampled <eta> for each sample size, against the <eta> of a full sweep (one worker each)."""
    from fneopt.sweep import bounds

    full = bounds(model, workers=1)
    log(f"{case}: full sweep {full.seconds:.1f} s, <eta> = {full.eta_mean:.6f}, status {full.status}")
    rows = []
    for k in samples:
        res = bounds(model, sample=int(k), seed=seed, workers=1)
        est, half = res.sampled.estimate["all"], res.sampled.half_width["all"]
        rows.append(dict(case=case, sample=int(k), seconds=res.seconds, estimate=est, half_width=half,
                         relative_half_width=half / abs(est), population_eta=full.eta_mean,
                         full_seconds=full.seconds, covered=bool(abs(est - full.eta_mean) <= half)))
        log(f"{case}: sample {k}: {res.seconds:.1f} s, <eta> = {est:.5f} +- {half:.5f} (full {full.eta_mean:.5f})")
    return rows


def plot_sampled(df: pd.DataFrame, path: Path) -> None:
    fig, ax = _pyplot().subplots(figsize=(5.2, 4.4))
    for case, grp in df.groupby("case", sort=False):
        ax.loglog(grp["seconds"], grp["relative_half_width"], "o-", label=f"{case}, sampled")
        for _, r in grp.iterrows():
            ax.annotate(f"K={int(r['sample'])}", (r["seconds"], r["relative_half_width"]), fontsize=7,
                        xytext=(3, 3), textcoords="offset points")
        actual = np.abs(grp["estimate"] - grp["population_eta"]) / np.abs(grp["population_eta"])
        ax.loglog(grp["seconds"], np.maximum(actual, 1e-16), "x--", label=f"{case}, |estimate - full| / full")
        ax.axvline(float(grp["full_seconds"].iloc[0]), color="grey", ls=":", label=f"{case}, full sweep")
    ax.set_xlabel("seconds")
    ax.set_ylabel("relative 95% half-width of <eta> (o), actual error (x)")
    ax.legend(fontsize=7)
    _save(fig, path)


def _list(text: str, kind=str) -> list:
    return [kind(v) for v in text.split(",") if v.strip()]


def run_pyramids(case: str, net, ids: np.ndarray, ref, log, facets: Sequence[int] = FACETS) -> list[dict[str, Any]]:
    """Inscribed k-facet pyramids (LPs, solved by Clarabel at 1e-10), against the exact-cone reference."""
    from fneopt.model import ConeApproximation, build_model
    from fneopt.solve import SolverOptions
    from fneopt.sweep import bounds

    rows = []
    for k in facets:
        model = build_model(net, mu=MU, cone=ConeApproximation("inscribed", k))
        # an interior point at 1e-10: the warm dual simplex took 200 s for k = 4 on 150 spheres here
        res = bounds(model, backend="clarabel", options=SolverOptions(tolerance=1e-10), contacts=ids, workers=1)
        rows.append(_row(case, "pyramid-clarabel", float("nan"), k, res,
                         measure(res, ref, ref.mean_force, certified=False)))
        log(f"{case}: pyramid k = {k} {res.seconds:.1f} s")
    return rows


def subset(model, count: int, seed: int) -> np.ndarray:
    """A fixed, seeded random subset of the model's contact ids (all when count <= 0 or too large)."""
    ids = model.network.contact_id
    if count <= 0 or count >= ids.size:
        return np.sort(ids)
    return np.sort(np.random.default_rng(seed).choice(ids, count, replace=False))


def plot(df: pd.DataFrame, path: Path) -> None:
    cases = list(dict.fromkeys(df["case"]))
    fig, axes = _pyplot().subplots(1, len(cases), figsize=(5.2 * len(cases), 4.4), squeeze=False)
    floor = 1e-16
    for ax, case in zip(axes[0], cases):
        sub = df[df["case"] == case]
        for method, grp in sub.groupby("method", sort=False):
            err = np.maximum(grp["max_bound_error_over_f"].to_numpy(), floor)
            ax.loglog(grp["seconds"], err, "o-", label=method)
            for (_, r), e in zip(grp.iterrows(), err):
                tag = f"k={int(r['facets'])}" if r["facets"] else (f"{r['tolerance']:.0e}" if np.isfinite(r["tolerance"]) else "")
                ax.annotate(tag, (r["seconds"], e), fontsize=7, xytext=(3, 3), textcoords="offset points")
            cert = grp["certified_bound"].to_numpy()
            if np.isfinite(cert).any():
                ax.loglog(grp["seconds"], np.maximum(cert, floor), "x:", color="grey")
        ax.set_title(case)
        ax.set_xlabel("seconds")
        ax.set_ylabel("max |bound error| / <f> (x: certified bound)")
        ax.legend(fontsize=7)
    _save(fig, path)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=300, help="disks of the 2D packing")
    p.add_argument("--n3", type=int, default=150, help="spheres of the 3D packing")
    p.add_argument("--contacts", type=int, default=40, help="random contacts bounded in 2D (0: all)")
    p.add_argument("--contacts3d", type=int, default=12, help="random contacts bounded in 3D (0: all)")
    p.add_argument("--seed", type=int, default=1, help="packing seed and subset seed")
    p.add_argument("--cases", default=",".join(CASES), help=f"comma-separated cases among {', '.join(CASES)}")
    p.add_argument("--facets", default=",".join(map(str, FACETS)), help="pyramid facet counts of the 3D case")
    p.add_argument("--samples", default="", help="sample sizes K for the sampled <eta> of the 2D frictionless case")
    p.add_argument("--quick", action="store_true", help="small sizes (well under a minute)")
    p.add_argument("--out", type=Path, default=Path("studies/output/speed_vs_error"))
    args = p.parse_args(argv)
    cases, facets, samples = _list(args.cases), _list(args.facets, int), _list(args.samples, int)
    unknown = sorted(set(cases) - set(CASES))
    if unknown or not cases:
        p.error(f"--cases: unknown {unknown}; choose among {', '.join(CASES)}")
    if any(k < 2 for k in samples) or any(k < 3 for k in facets):
        p.error("--samples need at least 2 contacts each, --facets at least 3")
    if args.quick:
        args.n, args.n3, args.contacts, args.contacts3d = 40, 24, 5, 3
    from fneopt.model import build_model
    from fneopt.scenes.jammed import jammed

    args.out.mkdir(parents=True, exist_ok=True)

    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    rows: list[dict[str, Any]] = []

    def save() -> pd.DataFrame:
        frame = pd.DataFrame(rows, columns=COLUMNS)
        frame.to_csv(args.out / "speed_vs_error.csv", index=False)
        return frame

    net2 = jammed(args.n, 2, pressure=1e-2, seed=args.seed) if {"2d-frictionless", "2d-frictional"} & set(cases) else None
    if net2 is not None:
        free = build_model(net2)
        ids2 = subset(free, args.contacts, args.seed)
    if "2d-frictionless" in cases:
        rows += run_case("2d-frictionless", free, ids2, "highs", log)[0]
        save()
    if "2d-frictional" in cases:
        fric = build_model(net2, mu=MU)
        rows += run_case("2d-frictional", fric, ids2[np.isin(ids2, fric.network.contact_id)], "highs", log)[0]
        save()
    if "3d-frictional" in cases:
        net3 = jammed(args.n3, 3, pressure=1e-2, seed=args.seed)
        cone = build_model(net3, mu=MU)
        ids3 = subset(cone, args.contacts3d, args.seed)
        case_rows, ref3 = run_case("3d-frictional", cone, ids3, "clarabel", log)
        rows += case_rows
        rows += run_pyramids("3d-frictional", net3, ids3, ref3, log, facets)
    df = save()
    plot(df, args.out / "speed_vs_error.png")
    if samples:
        if net2 is None:
            net2 = jammed(args.n, 2, pressure=1e-2, seed=args.seed)
            free = build_model(net2)
        sampled = pd.DataFrame(run_sampled("2d-frictionless", free, samples, args.seed, log), columns=SAMPLED_COLUMNS)
        sampled.to_csv(args.out / "sampled_eta.csv", index=False)
        plot_sampled(sampled, args.out / "sampled_eta.png")
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(df.to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
