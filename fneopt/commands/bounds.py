"""``fneopt bounds NETWORK [--mu MU] [--pressure P | --stress S] [--solver S] [--out bounds.csv]``.

The min and max of every force component and the indeterminacy eta; ``--fast SOLVER`` gives loose
bounds, each with a certified interval and a proven error bound.
"""

from __future__ import annotations

import argparse
import math
import sys

from fneopt.commands.common import add_model_options, load, model_from_args, print_json
from fneopt.errors import ModelError


def cmd_bounds(args: argparse.Namespace) -> int:
    from fneopt.bounds import contact_bounds
    from fneopt.solve import SolverOptions

    net = load(args.network)
    model = model_from_args(args, net)
    show_progress = args.progress if args.progress is not None else sys.stderr.isatty()
    norm: str | float = args.normalisation
    try:
        norm = float(norm)
    except ValueError:
        pass
    options = SolverOptions(tolerance=args.tolerance, max_iter=args.max_iter, time_limit=args.time_limit)
    if args.fast:
        return _fast_bounds(args, net, model, options)
    result = contact_bounds(model, solver=args.solver, options=options,
                            normalisation=norm, threads=args.threads, progress=show_progress)
    if args.out:
        result.table.reset_index()[["contact", "i", "j", "component", "min", "max", "eta"]].to_csv(
            args.out, index=False, float_format="%.12g")
    summary = {"status": "optimal", **result.summary(), "contacts": model.input_contacts,
               "load_bearing_contacts": model.n_contacts, "pruning": str(model.prune_report)}
    if args.json:
        print_json(summary)
    else:
        _print_bounds_summary(net, model, result, args.out)
    return 0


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
    summary = {"status": "certified", **result.summary(), "contacts": model.input_contacts,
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
    t = result.table
    live = t[t["status"] != "rattler"]
    mu_text = f"mu = {model.mu:g}" if model.frictional else "frictionless"
    print(f"{net.source}: {model.input_contacts} contacts, {model.n_contacts} load-bearing "
          f"({model.prune_report}); {mu_text}")
    for comp, val in result.eta_mean_by_component.items():
        rows = live.xs(comp, level="component")
        print(f"  component {comp}: <eta> = {val:.6g}; min in [{rows['min'].min():.6g}, {rows['min'].max():.6g}], "
              f"max in [{rows['max'].min():.6g}, {rows['max'].max():.6g}]")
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
    p.add_argument("--threads", type=int, default=2, help="parallel solver sessions")
    p.add_argument("--tolerance", type=float, default=None,
                   help="solver tolerance (interior point / ADMM); default: the backend's (Clarabel 1e-8, OSQP 1e-6)")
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
