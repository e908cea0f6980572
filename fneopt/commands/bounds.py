"""``fneopt bounds NETWORK [model options] [--error E | --exact] [--contacts ... | --region ... | --sample K --seed S]``.

The min and max of every force component and the indeterminacy eta. By default every bound is
certified to ``--error`` (1e-6 <f>) by the sweep of :mod:`fneopt.sweep` on every core; ``--exact``
gives vertex-exact bounds; ``--solver NAME`` runs the sweep of :mod:`fneopt.bounds` on one
backend; ``--fast SOLVER`` gives loose bounds, each with a certified interval.
"""

from __future__ import annotations

import argparse
import math
import sys

from fneopt.commands.common import (
    add_model_options,
    load,
    model_from_args,
    nonnegative_int,
    positive_float,
    positive_int,
    print_json,
)
from fneopt.errors import ModelError


def cmd_bounds(args: argparse.Namespace) -> int:
    from fneopt.solve import SolverOptions

    net = load(args.network)
    norm = _normalisation(args.normalisation)
    selection = _selection(args)
    model = model_from_args(args, net)
    show_progress = args.progress if args.progress is not None else sys.stderr.isatty()
    options = SolverOptions(tolerance=args.tolerance, max_iter=args.max_iter, time_limit=args.time_limit)
    if args.fast:
        return _fast_bounds(args, net, model, options)
    if args.solver != "auto":
        return _solver_bounds(args, net, model, options, norm, show_progress)
    if args.sample is not None:
        return _sampled_bounds(args, net, model, norm, show_progress)
    from fneopt.sweep import certified_bounds

    result = certified_bounds(model, error=None if args.exact else args.error, selection=selection,
                              normalisation=norm, workers=args.workers, scheduler=args.scheduler, dask=args.dask,
                              checkpoint=args.checkpoint, progress=show_progress)
    if args.out:
        result.table.reset_index()[CERTIFIED_COLUMNS].to_csv(args.out, index=False, float_format="%.12g")
    summary = {**result.as_dict(), "contacts": model.input_contacts, "load_bearing_contacts": model.n_contacts,
               "pruning": str(model.prune_report)}
    if args.json:
        print_json(summary)
    else:
        _print_certified(net, model, result, args.out)
    return 0


#: columns of bounds.csv from the certified sweep
CERTIFIED_COLUMNS = ["contact", "i", "j", "component", "min", "max", "eta", "min_lower", "max_upper", "width",
                     "path_min", "path_max"]


def _normalisation(text: str) -> str | float:
    """--normalisation, checked before any solve."""
    if text in ("auto", "midrange", "mean-normal"):
        return text
    try:
        value = float(text)
    except ValueError:
        raise ModelError(f"--normalisation must be auto, midrange, mean-normal or a positive number, got {text!r}") from None
    if not value > 0:
        raise ModelError(f"--normalisation: an eta scale must be positive, got {value:g}")
    return value


def _selection(args: argparse.Namespace):
    from fneopt.sweep import Selection, parse_region

    contacts = None
    if args.contacts is not None:
        try:
            contacts = tuple(int(v) for v in args.contacts.replace(" ", "").split(",") if v != "")
        except ValueError:
            raise ModelError(f"--contacts takes contact ids separated by commas, got {args.contacts!r}") from None
        if not contacts:
            raise ModelError("--contacts needs at least one contact id")
    components = None
    if args.components is not None:
        components = tuple(c for c in args.components.replace(" ", "").split(",") if c)
        if not components or any(c not in ("n", "t", "t1", "t2") for c in components):
            raise ModelError(f"--components takes n, t (2D), t1, t2 (3D) separated by commas, got {args.components!r}")
    if args.error is not None and not (math.isfinite(args.error) and args.error > 0):
        raise ModelError(f"--error must be a positive number (units of <f>), got {args.error:g}")
    if args.workers is not None and args.workers < 1:
        raise ModelError(f"--workers must be at least 1, got {args.workers}")
    if args.sample is not None and args.sample < 2:
        raise ModelError(f"--sample needs at least 2 contacts, got {args.sample}")
    if args.sample is not None and args.seed is None:
        raise ModelError("--sample needs --seed S (the draw of contacts is random)")
    if args.eta_error is not None and args.sample is None:
        raise ModelError("--eta-error needs --sample K (the batch size)")
    if args.exact and args.fast:
        raise ModelError("--exact and --fast exclude each other")
    region = parse_region(args.region) if args.region is not None else None
    return Selection(contacts=contacts, region=region, components=components)


def _solver_bounds(args, net, model, options, norm, show_progress) -> int:
    """``--solver NAME``: the sweep on one named backend (vertex-exact with HiGHS)."""
    from fneopt.bounds import contact_bounds

    threads = args.workers or 2
    result = contact_bounds(model, solver=args.solver, options=options, normalisation=norm, threads=threads,
                            progress=show_progress)
    if args.out:
        result.table.reset_index()[["contact", "i", "j", "component", "min", "max", "eta"]].to_csv(
            args.out, index=False, float_format="%.12g")
    status = "unbounded" if (result.table["status"] == "unbounded").any() else "optimal"
    summary = {"status": status, **result.as_dict(), "contacts": model.input_contacts,
               "load_bearing_contacts": model.n_contacts, "pruning": str(model.prune_report)}
    if args.json:
        print_json(summary)
    else:
        _print_bounds_summary(net, model, result, args.out)
    return 0


def _sampled_bounds(args, net, model, norm, show_progress) -> int:
    """``--sample K --seed S [--eta-error X]``: <eta> with a 95% confidence interval from K random contacts."""
    from fneopt.sweep import sampled_eta

    components = tuple(args.components.split(",")) if args.components else None
    result = sampled_eta(model, args.sample, args.seed, eta_error=args.eta_error,
                         error=None if args.exact else args.error, components=components, normalisation=norm,
                         workers=args.workers, progress=show_progress)
    if args.out:
        result.bounds.table.reset_index()[CERTIFIED_COLUMNS].to_csv(args.out, index=False, float_format="%.12g")
    summary = {"status": result.bounds.status, "sampled_eta": {k: v for k, v in result.as_dict().items() if k != "bounds"},
               **result.bounds.as_dict(), "contacts": model.input_contacts, "load_bearing_contacts": model.n_contacts}
    if args.json:
        print_json(summary)
        return 0
    print(f"{net.source}: {result.sampled} of {result.population} load-bearing contacts sampled (seed {args.seed})")
    for comp, value in result.estimate.items():
        print(f"  <eta> {comp}: {value:.6g} +- {result.half_width[comp]:.3g} (95% confidence)")
    print(f"  {sum(result.bounds.n_solves.values())} optimisations, {result.bounds.seconds:.2f} s; every bound "
          f"certified to {result.bounds.worst_width / result.bounds.mean_force:.2g} <f>")
    if args.out:
        print(f"  wrote {args.out} (the sampled contacts)")
    return 0


def _print_components(net, model, result) -> None:
    """The header line and one line per component (its <eta> and the range of its bounds)."""
    t = result.table
    live = t[t["status"] != "rattler"]
    mu_text = f"mu = {model.mu:g}" if model.frictional else "frictionless"
    print(f"{net.source}: {model.input_contacts} contacts, {model.n_contacts} load-bearing "
          f"({model.prune_report}); {mu_text}")
    for comp, val in result.eta_mean_by_component.items():
        rows = live.xs(comp, level="component")
        if len(rows):
            print(f"  component {comp}: <eta> = {val:.6g}; min in [{rows['min'].min():.6g}, {rows['min'].max():.6g}], "
                  f"max in [{rows['max'].min():.6g}, {rows['max'].max():.6g}]")


def _print_certified(net, model, result, out) -> None:
    _print_components(net, model, result)
    print(f"  global <eta> = {result.eta_mean:.6g} ({result.normalisation}; {result.undefined_eta} undefined)")
    solves = ", ".join(f"{k} {v}" for k, v in result.n_solves.items() if v)
    print(f"  optimisations: {solves}; {result.mins_proven} mins proven without one; {result.seconds:.2f} s on "
          f"{result.workers} workers ({result.scheduler})")
    what = "vertex-exact" if result.error is None else f"certified to {result.error:g} <f>"
    print(f"  {what}: widest certified interval {result.worst_width:.2e} force units "
          f"({result.worst_width / result.mean_force:.2e} <f>, <f> = {result.mean_force:.6g}); "
          f"worst residual {result.residuals.max:.2e}")
    if out:
        print(f"  wrote {out}")


def _fast_bounds(args: argparse.Namespace, net, model, options) -> int:
    """``bounds --fast SOLVER``: loose bounds, each with a certified interval and a proven error bound."""
    from fneopt.fast_bounds import fast_contact_bounds

    if args.normalisation != "auto":
        raise ModelError("--fast reports eta with the auto normalisation only; drop --normalisation")
    result = fast_contact_bounds(model, solver=args.fast, options=options)
    columns = ["contact", "i", "j", "component", "min", "max", "eta",
               "min_lower", "min_upper", "max_lower", "max_upper", "eta_lower", "eta_upper"]
    if args.out:
        result.table.reset_index()[columns].to_csv(args.out, index=False, float_format="%.12g")
    status = "unbounded" if not math.isfinite(result.error_bound) else "certified"
    summary = {"status": status, **result.as_dict(), "contacts": model.input_contacts,
               "load_bearing_contacts": model.n_contacts, "pruning": str(model.prune_report)}
    if args.json:
        print_json(summary)
        return 0
    print(f"{net.source}: {model.input_contacts} contacts, {model.n_contacts} load-bearing ({model.prune_report})")
    print(f"  fast mode ({result.backend}): <eta> = {result.eta_mean:.6g}; every bound within "
          f"{result.error_bound:.3g} force units ({result.error_bound_over_f:.3g} <f>) of the exact one, proven; "
          f"eta within {result.eta_error_bound:.3g}")
    print(f"  {result.n_solves} solves, {result.seconds:.2f} s")
    if args.out:
        print(f"  wrote {args.out} (with the certified intervals)")
    return 0


def _print_bounds_summary(net, model, result, out) -> None:
    _print_components(net, model, result)
    print(f"  global <eta> = {result.eta_mean:.6g} ({result.normalisation}; {result.undefined_eta} undefined)")
    print(f"  {result.lps_solved} optimisations with {result.backend}, {result.lps_skipped} mins proven without one, "
          f"{result.seconds:.2f} s")
    print(f"  worst residual of any force network behind a bound: {result.residuals.max:.2e} (relative)")
    if math.isfinite(result.duality_gap):
        print(f"  every solved bound proven by its duals to within {result.duality_gap:.2e} force units")
    if out:
        print(f"  wrote {out}")


def register(subparsers) -> None:
    p = subparsers.add_parser("bounds", help="min/max of every force component and the indeterminacy eta")
    add_model_options(p)
    p.add_argument("--out", default=None, help="write bounds.csv (contact, i, j, component, min, max, eta)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--error", type=positive_float, default=1e-6,
                   help="certified error per bound in units of <f> (default 1e-6)")
    p.add_argument("--exact", action="store_true", help="vertex-exact bounds (HiGHS; LPs only)")
    p.add_argument("--workers", "--threads", dest="workers", type=positive_int, default=None,
                   help="parallel workers (default: every core)")
    p.add_argument("--scheduler", default=None, help="run on the dask.distributed scheduler at this address")
    p.add_argument("--dask", action="store_true", help="run on a local dask cluster of --workers processes")
    p.add_argument("--checkpoint", default=None, help="folder for finished chunks: a rerun resumes from it")
    p.add_argument("--contacts", default=None, help="only these contact ids (comma-separated)")
    p.add_argument("--region", default=None,
                   help="only contacts whose contact point lies in this box: x0,x1,y0,y1[,z0,z1] (cell coordinates "
                        "0..1 in a periodic cell, length units otherwise)")
    p.add_argument("--components", default=None, help="only these components: n, t (2D), t1, t2 (3D)")
    p.add_argument("--sample", type=positive_int, default=None, help="bounds of K random contacts and <eta> with a 95%% interval")
    p.add_argument("--seed", type=nonnegative_int, default=None, help="seed of --sample")
    p.add_argument("--eta-error", type=positive_float, default=None,
                   help="with --sample: draw until the 95%% half-width of <eta> is at most this fraction of it")
    p.add_argument("--tolerance", type=float, default=None,
                   help="solver tolerance (interior point / ADMM); default: the backend's (Clarabel 1e-8, OSQP 1e-5)")
    p.add_argument("--max-iter", type=int, default=0, help="iteration cap per solve (interior point / ADMM; 0: default)")
    p.add_argument("--time-limit", type=float, default=float("inf"), help="seconds per solve")
    p.add_argument("--normalisation", default="auto",
                   help="eta normalisation: auto (midrange for n, mean normal force for t), midrange, mean-normal or a number")
    p.add_argument("--fast", choices=("osqp", "clarabel"), default=None,
                   help="low-accuracy mode on this solver: every bound comes with a certified interval and the "
                        "result with a proven error bound (see studies/speed_vs_error.py for when it pays)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: when stderr is a terminal)")
    p.set_defaults(func=cmd_bounds)
