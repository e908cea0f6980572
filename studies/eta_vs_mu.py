"""Indeterminacy against friction for LAMMPS packings: eta_1, eta_2, eta_3 and z(mu), 2D and 3D.

For each dimension, friction coefficient mu (a log grid from 1e-3 to 10, and 0) and seed, LAMMPS
makes a periodic bidisperse packing at that mu and a low pressure (``fneopt scene-lammps``:
compress, then relax to rest; :mod:`_eta_packings` stores each one, so a rerun never remakes
it). fneopt then takes the force network ensemble of its contact network under the stress of
the DEM's own forces (made exactly balanced by :func:`fneopt.check.balanced_forces`:
near-isostatic packings have a stress fixed by their geometry, which the DEM's rounding misses)
and measures how indeterminate the forces are (:mod:`_eta_measures`):

- ``eta3_*``: <(max - min)> / <f_n> of certified bounds (1e-6 <f>) of K random contacts, by
  component (``n``, ``t``, ``all``), with a 95% interval (finite-population t);
- ``eta3_*_midrange``: the force-network literature's normalisation, per component (max - min) / ((max + min) / 2),
  averaged;
- ``eta_1``, ``eta_2``: relative fluctuation of the force vector and mean distance between two
  uniform samples, over ||<F>||, from chains run to bulk and folded ESS >= 200 and rank R-hat
  < 1.01 in every force variable (the time per packing follows from its measured ESS rate; a cap
  stops a chain that cannot get there: ``sampler`` says which criterion failed and
  what was reached; ``eta_1_se`` is eta_1's standard error from its own trace);
- ``z`` (load-bearing: rattlers pruned), ``z_iso`` (2d frictionless, d + 1 frictional),
  ``n_w`` (force variables - rank of the balance rows) against ``n_w_counting`` =
  (1/2)(z - z_iso) d_f N; the DEM forces against the model (``max_violation``,
  ``ensemble_distance``, ``outside``: largest excess of a DEM force over its bounds, / <f_n>).

The FNE review's result (Unger, Kertesz, Wolf, PRL 94, 178001, 2005; Shaebani, Unger, Kertesz,
PRE 79, 052302, 2009): z falls as mu grows, while indeterminacy first rises (the Coulomb cone
opens) and then falls (fewer contacts), peaking near mu ~ 0.1, and vanishes where packings are
isostatic (mu -> 0 at low pressure; mu -> infinity with z -> d + 1).

The isostatic ends are tested by a pressure series (2D, mu = 0 and 10, pressures a decade apart,
2 seeds): eta_3 against z - z_iso as z - z_iso -> 0, fitted by a power law.

Outputs (OUT): ``eta_vs_mu_runs.csv`` (one row per packing, grid and series), ``eta_vs_mu.csv``
(mean and standard error over seeds per dim and mu), ``eta_vs_pressure.csv`` (the series, per mu
and pressure), ``eta_vs_mu.png``, ``eta_vs_z.png`` (every measure against z - z_iso),
``claims.txt``, ``run.json`` (command and wall time of every invocation, written by this
script); ``tasks/`` and ``packings/`` make reruns resume.

Usage::

    python studies/eta_vs_mu.py --out studies/results/eta_vs_mu     # full: 2D n = 1000, 3D n = 500
    python studies/eta_vs_mu.py --quick --out /tmp/eta_quick          # test size: about a minute
    python studies/eta_vs_mu.py --chains-only ...                     # rerun the chains; keep packings and eta_3
    python studies/eta_vs_mu.py --no-series ...                       # the mu grid only
    python studies/eta_vs_mu.py --dims 2 --mu 0,0.1,1 --seeds 1 ...   # a part of the grid
"""

from __future__ import annotations

import argparse
import functools
import json
import platform
import signal
import sys
import time
import traceback
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))  # the study's own modules, beside this file

from _eta_claims import claims  # noqa: E402
from _eta_measures import NOT_RUN_YET, NOT_SAMPLED, TARGET_ESS, TARGET_RHAT, eta3_from_bounds, sampler_measures  # noqa: E402
from _eta_packings import load_or_make, packing_key, packing_path  # noqa: E402
from _eta_report import plot, plot_against_z, summarise, summarise_series  # noqa: E402

MU_VALUES: tuple[float, ...] = (0.0, 1e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0, 10.0)
QUICK_MU: tuple[float, ...] = (0.0, 0.1, 1.0)
#: grains per packing: (full, quick) per dimension
SIZES = {2: (1000, 48), 3: (500, 24)}
#: contacts bounded per packing for eta_3 (full, quick)
SAMPLE = {2: (24, 12), 3: (16, 8)}
#: target pressure (LAMMPS lj units), full and quick; the full one is low enough that z(mu = 0) - 2d < 0.05
PRESSURE = (0.04, 0.1)
#: the pressure series at the isostatic ends (2D): friction coefficients, pressures (full, quick), seeds
SERIES_MU = (0.0, 10.0)
SERIES_PRESSURES = ((0.04, 0.004, 0.0004), (0.1, 0.01))
SERIES_SEEDS = (2, 1)
#: sampler targets: bulk and folded ESS and rank R-hat over every force variable. A chain runs until it
#: reaches them (the sampler extends each run by the draws its measured ESS rate says are missing), so
#: the time per packing follows from that packing's rate; CHAIN_CAP (seconds, full and quick) only
#: stops a chain that cannot get there, and its row then says so
ESS, RHAT = TARGET_ESS, TARGET_RHAT
CHAIN_CAP = (3600.0, 60.0)
#: certified error of every bound, in units of <f>
BOUND_ERROR = 1e-6
#: a packing whose balanced stress has a trace below this fraction of the measured one is unjammed
UNJAMMED_STRESS = 1e-6


# ============================================================================ one packing
def run_packing(task: Mapping[str, Any], packings: str | Path, bounds_from: Mapping[str, Any] | None = None
                ) -> dict[str, Any]:
    """Check, bound and sample one packing (made, or read from ``packings``); one CSV row.

    ``bounds_from``: the row of an earlier run of the same packing and contact sample (other chain
    targets): its check and eta_3 are kept and only the chains run (``--chains-only``).
    """
    from fneopt.check import balanced_forces, balanced_stress, check_forces, measured_stress, recorded_components
    from fneopt.errors import ModelError
    from fneopt.model import build_model
    from fneopt.space import force_space

    mu = float(task["mu"])
    t0 = time.perf_counter()
    net, stored = load_or_make(task, packings)
    t1 = time.perf_counter()
    model_mu = mu if mu > 0 else None
    _, correction = balanced_forces(net, mu=model_mu)
    stress = balanced_stress(net, mu=model_mu)
    measured = measured_stress(net)
    if abs(np.trace(stress)) <= UNJAMMED_STRESS * abs(np.trace(measured)):
        # the only balanced networks carry (almost) no stress: the packing came out unjammed, LAMMPS's
        # rest criterion met by forces that do not balance; no ensemble to bound or sample
        raise ModelError(f"unjammed: no balanced force network carries its stress (trace "
                         f"{np.trace(stress):.3g} of the balanced fit vs {np.trace(measured):.3g} measured; "
                         f"balancing the recorded forces moves a component by {correction:.3g} <f_n>)")
    model = build_model(net, mu=model_mu, stress=stress)
    if bounds_from is not None:
        t2 = time.perf_counter()
        sampled = sampler_measures(model, int(task["seed"]), ess=float(task["ess"]), rhat=float(task["rhat"]),
                                   time_limit=float(task["chain_seconds"]))
        kept = {k: v for k, v in bounds_from.items() if k not in sampled and k not in ("error", "traceback")}
        sampling = time.perf_counter() - t2
        return {**kept, **sampled, "bounds_from": bounds_from["key"], "sampling_seconds": sampling,
                "seconds": float(kept["seconds"]) - float(kept["sampling_seconds"]) + sampling}
    check = check_forces(net, mu=model_mu, stress=stress)
    space = force_space(model)
    mean_fn = check.mean_normal_force
    t2 = time.perf_counter()
    eta3, table = eta3_from_bounds(model, int(task["sample"]), int(task["seed"]), mean_fn, error=BOUND_ERROR)
    t3 = time.perf_counter()
    outside = _outside(model, net, table, recorded_components(net)) / mean_fn
    sampled = sampler_measures(model, int(task["seed"]), ess=float(task["ess"]), rhat=float(task["rhat"]),
                               time_limit=float(task["chain_seconds"]))
    t4 = time.perf_counter()
    meta = net.metadata
    return {  # task fields (key, mu, seed, ...) are added by the scan
        "z": space.z, "z_all": net.coordination(), "z_iso": space.z_iso, "z_minus_z_iso": space.z - space.z_iso,
        "grains": net.n_grains, "contacts": net.n_contacts, "load_bearing_grains": space.load_bearing_grains,
        "load_bearing_contacts": space.load_bearing_contacts, "rattlers": space.rattlers,
        "n_w": space.n_w, "n_w_counting": space.n_w_counting, "n_w_method": space.n_w_method,
        "implicit_zero_contacts": len(space.implicit_zero_contacts),
        "phi": meta.get("phi"), "measured_pressure": meta.get("pressure"), "lammps_cycles": meta.get("cycles_run"),
        "max_violation": check.max_violation, "balance_correction": correction,
        "ensemble_distance": check.ensemble_distance, "outside": outside,
        "sliding_contacts": check.sliding_contacts, "mean_fn": mean_fn,
        **eta3, **sampled, "bounds_from": "",
        "packing_stored": stored, "lammps_seconds": meta.get("lammps_seconds"), "setup_seconds": t2 - t1,
        "bounds_seconds": t3 - t2, "sampling_seconds": t4 - t3, "seconds": t4 - t0,
    }


def _outside(model: Any, net: Any, table: pd.DataFrame, recorded: tuple[np.ndarray, np.ndarray | None]) -> float:
    """Largest excess of a DEM force component over its bounds (force units; <= 0: every one inside)."""
    fn, ft = recorded
    live = table[table["status"].isin(("certified", "uncertified"))]
    position = {int(c): k for k, c in enumerate(net.contact_id)}
    worst = -np.inf
    for k, comp in enumerate(model.component_names):
        if comp not in live.index.get_level_values("component"):
            continue
        rows = live.xs(comp, level="component")
        idx = np.array([position[int(c)] for c in rows.index], dtype=int)
        vals = (fn if comp == "n" else ft.reshape(len(fn), -1)[:, k - 1])[idx]
        worst = max(worst, float(np.max(rows["min"].to_numpy() - vals, initial=-np.inf)),
                    float(np.max(vals - rows["max"].to_numpy(), initial=-np.inf)))
    return worst


def run_task(task: Mapping[str, Any], packings: str, tasks_dir: str | None = None) -> dict[str, Any]:
    """:func:`run_packing`, with a failed packing (LAMMPS not converging, a solver failure) stored as
    a row with its ``error`` instead of failing the scan: such failures are deterministic, so a
    rerun would only repeat them. With ``tasks_dir`` (``--chains-only``), a packing that an earlier
    run bounded (:func:`bounds_source`) keeps that run's eta_3 and runs only its chains."""
    try:
        source = bounds_source(task, tasks_dir) if tasks_dir else None
        return {**run_packing(task, packings, source), "error": ""}
    except Exception as exc:  # noqa: BLE001 - recorded in the row
        return {"error": f"{type(exc).__name__}: {exc}".splitlines()[0][:500],
                "traceback": traceback.format_exc()[-2000:]}


def bounds_source(task: Mapping[str, Any], tasks_dir: str | Path) -> dict[str, Any] | None:
    """The result row (with its ``key``) of an earlier task on the same packing and contact sample
    that finished without error, or None: eta_3 and the checks depend on those alone, not on the
    chains' targets. The newest such file is taken."""
    prefix = task["key"][:task["key"].index(f"-K{task['sample']}-") + len(f"-K{task['sample']}-")]
    best: tuple[float, dict[str, Any]] | None = None
    for path in Path(tasks_dir).glob(f"{prefix}*.json"):
        record = json.loads(path.read_text(encoding="utf-8"))
        if record["key"] == task["key"] or record["task"].get("quick") != task.get("quick"):
            continue
        result = record["result"]
        if result.get("error") or result.get("eta3_status") is None:
            continue
        if best is None or path.stat().st_mtime > best[0]:
            best = (path.stat().st_mtime, {**result, "key": record["key"]})
    return None if best is None else best[1]


# ============================================================================ scan
def make_tasks(mus: Sequence[float], seeds: Sequence[int], dims: Sequence[int], *, quick: bool,
               sizes: Mapping[int, int], pressure: float, series: bool = True, ess: float = ESS
               ) -> list[dict[str, Any]]:
    """One task per (dim, mu, seed) of the grid and per packing of the pressure series (2D, mu in
    :data:`SERIES_MU`, at pressures other than the grid's). The first seed over the whole grid, then
    the series, then the other seeds, each seed in order of mu: a run stopped early has covered
    every mu and both isostatic ends. Keys name every parameter, so a changed option is a new task."""
    q = 1 if quick else 0
    seconds = CHAIN_CAP[q]

    def task(dim: int, mu: float, seed: int, p: float, in_series: bool) -> dict[str, Any]:
        n, sample = int(sizes[dim]), SAMPLE[dim][q]
        key = (f"{packing_key(dim, n, p, mu, seed)}-K{sample}-ess{ess:g}-r{RHAT:g}-cap{seconds:g}"
               + ("-q" if quick else ""))
        return {"key": key, "dim": dim, "n": n, "pressure": p, "mu": float(mu), "seed": int(seed), "quick": quick,
                "sample": sample, "ess": float(ess), "rhat": RHAT, "chain_seconds": seconds, "series": in_series}

    wanted = ({(mu, seed, p) for p in SERIES_PRESSURES[q] for seed in range(1, 1 + SERIES_SEEDS[q])
               for mu in SERIES_MU} if series and 2 in dims else set())
    tasks = [task(dim, mu, seed, pressure, dim == 2 and (mu, seed, pressure) in wanted)
             for seed in seeds for mu in sorted(mus) for dim in dims]
    have = {(t["mu"], t["seed"], t["pressure"]) for t in tasks if t["dim"] == 2}
    series_only = [task(2, mu, seed, p, True) for mu, seed, p in sorted(wanted - have, key=lambda v: (-v[2], v[1], v[0]))]
    first = [t for t in tasks if t["seed"] == min(seeds)] if tasks else []
    return first + series_only + [t for t in tasks if t["seed"] != min(seeds)]


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="studies/output/eta_vs_mu",
                   help="output folder (tasks/ and packings/ inside it make reruns resume)")
    p.add_argument("--quick", action="store_true", help="test size: 2D n = 48 and 3D n = 24, mu in 0, 0.1, 1, one seed")
    p.add_argument("--dims", default="2,3", help="comma-separated dimensions (default 2,3)")
    p.add_argument("--seeds", type=int, default=None, help="seeds per mu (default 3; quick 1)")
    p.add_argument("--mu", default=None, help="comma-separated friction coefficients (default 0 and 1e-3 ... 10)")
    p.add_argument("--n2", type=int, default=None, help="disks per 2D packing (default 1000; quick 48)")
    p.add_argument("--n3", type=int, default=None, help="spheres per 3D packing (default 500; quick 24)")
    p.add_argument("--no-series", action="store_true",
                   help="leave out the pressure series at mu = 0 and 10 (2D; pressures 0.04, 0.004, 0.0004, 2 seeds)")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (default: a local cluster)")
    p.add_argument("--workers", type=int, default=2, help="local Dask workers (one task each)")
    p.add_argument("--ess", type=float, default=ESS,
                   help=f"bulk and folded ESS the chains run to, in every force variable (default {ESS:g})")
    p.add_argument("--chains-only", action="store_true",
                   help="packings bounded by an earlier run (other chain targets, tasks/ of --out) keep their "
                        "checks and eta_3; only their chains run")
    p.add_argument("--report-only", action="store_true",
                   help="write the CSVs, figure and claims from the tasks finished so far; run nothing")
    args = p.parse_args(argv)
    try:
        dims = sorted({int(v) for v in args.dims.split(",")})
        mus = [float(v) for v in args.mu.split(",")] if args.mu else list(QUICK_MU if args.quick else MU_VALUES)
    except ValueError as exc:
        p.error(f"--dims/--mu: {exc}")
    if not set(dims) <= {2, 3} or any(not np.isfinite(m) or m < 0 for m in mus):
        p.error("--dims takes 2 and/or 3; --mu takes finite values >= 0")
    if not (np.isfinite(args.ess) and args.ess >= 10):
        p.error(f"--ess takes a finite number >= 10; got {args.ess:g}")
    q = 1 if args.quick else 0
    sizes = {2: args.n2 or SIZES[2][q], 3: args.n3 or SIZES[3][q]}
    seeds = range(1, 1 + (args.seeds or (1 if args.quick else 3)))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tasks = make_tasks(mus, seeds, dims, quick=args.quick, sizes=sizes, pressure=PRESSURE[q],
                       series=not args.no_series, ess=args.ess)
    from fneopt.scan import finished, run_scan

    packings = out / "packings"
    # packings still to make first: a LAMMPS run (5-60 min) is the longest task, and started last it
    # leaves the other worker idle behind it (stable order otherwise)
    tasks.sort(key=lambda t: packing_path(packings, t).exists())
    if args.chains_only:  # the widest ensembles first, so that no long chain starts last beside an idle worker
        sources = {t["key"]: bounds_source(t, out / "tasks") for t in tasks}
        tasks.sort(key=lambda t: -float((sources[t["key"]] or {}).get("sampler_dim") or 0.0))
    start = time.perf_counter()
    missing: list[str] = []
    resumed: set[str] = set()
    interrupted = False
    if args.report_only:
        runs, missing = finished(tasks, out)
    else:  # each task makes (or reads) its packing, then analyses it: results land as packings do
        resumed = set(finished(tasks, out)[0].get("key", pd.Series(dtype=str)))
        signal.signal(signal.SIGTERM, signal.default_int_handler)  # a kill stops the run like Ctrl-C
        try:
            work = functools.partial(run_task, packings=str(packings),
                                     tasks_dir=str(out / "tasks") if args.chains_only else None)
            runs = run_scan(tasks, work, out, scheduler=args.scheduler,
                            n_workers=args.workers, threads_per_worker=1, progress=True)
        except KeyboardInterrupt:  # stopped early: report what has finished, and say so in run.json
            interrupted = True
            runs, missing = finished(tasks, out)
            print(f"interrupted: {len(runs)} of {len(tasks)} tasks finished", file=sys.stderr)
    done = time.perf_counter()
    if not args.report_only:
        _write_run_info(out, argv, done - start, runs, resumed, interrupted=interrupted, tasks=len(tasks))
    carried = _earlier_bounds(tasks, missing, out / "tasks")
    if carried:  # packings whose chains have not run at these targets yet: their eta_3 counts, their chains do not
        runs = pd.concat([runs, pd.DataFrame(carried)], ignore_index=True)
    if runs.empty:
        print(f"no finished tasks in {out / 'tasks'}", file=sys.stderr)
        return 1
    failed = runs[runs["error"].fillna("") != ""] if "error" in runs else runs.iloc[:0]
    runs.drop(columns=[c for c in ("traceback",) if c in runs]).to_csv(out / "eta_vs_mu_runs.csv", index=False)
    grid_runs = runs[(runs["pressure"] == PRESSURE[q]) & runs["mu"].isin(mus)] if len(runs) else runs
    summary = summarise(grid_runs)
    summary.to_csv(out / "eta_vs_mu.csv", index=False)
    series_runs = runs[runs["series"].astype(bool)] if len(runs) else runs
    summarise_series(series_runs).to_csv(out / "eta_vs_pressure.csv", index=False)
    plot(summary, grid_runs, out / "eta_vs_mu.png", pressure=PRESSURE[q], sizes=sizes, seeds=len(seeds))
    plot_against_z(runs, out / "eta_vs_z.png")
    text = claims(summary, grid_runs, sorted(set(mus)), series=series_runs, bound_error=BOUND_ERROR)
    if missing:
        text += (f"\nPARTIAL: {len(missing)} of {len(tasks)} packings not run yet at these chain targets (rerun "
                 f"without --report-only to finish them; {len(carried)} of them count above with the eta_3 of an "
                 f"earlier run and no chain measure): {', '.join(missing)}\n")
    (out / "claims.txt").write_text(text, encoding="utf-8")
    cols = [c for c in ("dim", "mu", "packings", "z_mean", "eta3_all_mean", "eta_1_mean", "eta_2_mean",
                        "sampler_ok_mean") if c in summary]
    print(summary[cols].to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    print(text)
    print(f"{len(runs)} packings ({len(failed)} failed, {len(missing)} not run yet) in {done - start:.1f} s; "
          f"wrote {out / 'eta_vs_mu.csv'}, {out / 'eta_vs_pressure.csv'}, {out / 'eta_vs_mu_runs.csv'}, "
          f"{out / 'eta_vs_mu.png'}, {out / 'eta_vs_z.png'}, {out / 'claims.txt'}")
    for _, row in failed.iterrows():
        print(f"  failed {row['key']}: {row['error']}", file=sys.stderr)
    return 1 if len(failed) else 0


def _earlier_bounds(tasks: Sequence[Mapping[str, Any]], missing: Sequence[str], tasks_dir: Path) -> list[dict[str, Any]]:
    """Rows for the ``missing`` tasks that an earlier run bounded (:func:`bounds_source`): its checks
    and eta_3, with every chain measure blank and ``sampler_ok`` False (the claims on eta_1 / eta_2
    rest on chains at their targets only)."""
    rows = []
    for task in tasks:
        source = bounds_source(task, tasks_dir) if task["key"] in missing else None
        if source is not None:
            rows.append({**source, **NOT_SAMPLED, **task, "bounds_from": source["key"], "error": "",
                         "sampler": f"{NOT_RUN_YET} at ESS {task['ess']:g} / R-hat {task['rhat']:g}"})
    return rows


def _write_run_info(out: Path, argv: Sequence[str] | None, wall: float, runs: pd.DataFrame, resumed: set[str], *,
                    interrupted: bool, tasks: int) -> None:
    """``run.json``: this invocation's command and wall time, and the seconds of the tasks it ran itself
    (not those it resumed), beside every earlier invocation's."""
    path = out / "run.json"
    history = json.loads(path.read_text(encoding="utf-8")).get("runs", []) if path.exists() else []
    new = runs[~runs["key"].isin(resumed)] if len(runs) else runs
    made = new[~new["packing_stored"].fillna(True).astype(bool)] if "packing_stored" in new else new.iloc[:0]

    def total(frame: pd.DataFrame, column: str) -> float:
        return float(np.nansum(pd.to_numeric(frame[column], errors="coerce"))) if column in frame else 0.0

    history.append({
        "command": "python studies/eta_vs_mu.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "machine": f"{platform.machine()}, {_cores()} cores",
        "stopped": "interrupted" if interrupted else "complete", "wall_seconds": round(wall, 1),
        "tasks": tasks, "tasks_finished": int(len(runs)), "tasks_resumed": int(len(runs) - len(new)),
        "tasks_run": int(len(new)), "task_seconds_run": round(total(new, "seconds"), 1),
        "packings_made": int(len(made)), "lammps_seconds_made": round(total(made, "lammps_seconds"), 1),
    })
    path.write_text(json.dumps({"runs": history}, indent=1) + "\n", encoding="utf-8")


def _cores() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


if __name__ == "__main__":
    sys.exit(main())
