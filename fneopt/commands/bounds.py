"""``fneopt bounds NETWORK [model options] [--error E | --exact] [--solver NAME | --fast NAME] [selection] [--sample K]``.

The min and max of every force component and the indeterminacy eta, each bound certified to
``--error`` (1e-6 <f>) by :func:`fneopt.bounds` on every core. Every option reaches that one
engine: ``--exact`` asks for vertices, ``--solver`` picks the backend, ``--fast`` is a loose error
(1e-3 unless ``--error`` says otherwise) on ``osqp`` or ``clarabel``; the selection options narrow
the contacts in every mode.
"""

from __future__ import annotations

import argparse
import sys

from fneopt.commands.common import (
    add_model_options,
    load,
    model_from_args,
    nonnegative_int,
    normalisation,
    positive_float,
    positive_int,
    print_json,
    seconds_limit,
    wall_load_lines,
    wall_load_report,
)
from fneopt.errors import ModelError
from fneopt.io.files import atomic_open
from fneopt.solve.base import FORMULATIONS

#: the certified error of ``--fast`` unless ``--error`` is given (units of <f>)
FAST_ERROR = 1e-3


def cmd_bounds(args: argparse.Namespace) -> int:
    from fneopt.solve import SolverOptions
    from fneopt.sweep import bounds
    from fneopt.sweep.table import COLUMNS

    contacts, region, components = _selection(args)
    if args.exact and args.fast:
        raise ModelError("--exact and --fast exclude each other")
    if args.fast and args.solver != "auto":
        raise ModelError("--fast names its solver; drop --solver")
    if args.eta_error is not None and args.sample is None:
        raise ModelError("--eta-error needs --sample K (the pilot size)")
    if args.sample is not None and args.seed is None:
        raise ModelError("--sample needs --seed S (the draw of contacts is random)")
    if args.seed is not None and args.sample is None:
        raise ModelError("--seed draws the contacts of --sample; give --sample K or drop --seed")
    error = args.error if args.error is not None else (FAST_ERROR if args.fast else 1e-6)
    backend = args.fast or (None if args.solver == "auto" else args.solver)
    net = load(args.network)
    model = model_from_args(args, net)
    result = bounds(model, error=error, exact=args.exact, backend=backend, contacts=contacts, region=region,
                    components=components, sample=args.sample, seed=args.seed, eta_error=args.eta_error,
                    normalisation=args.normalisation,
                    options=SolverOptions(tolerance=args.tolerance, max_iter=args.max_iter, time_limit=args.time_limit,
                                          formulation=args.formulation),
                    workers=args.workers, scheduler=args.scheduler, dask=args.dask, checkpoint=args.checkpoint,
                    progress=args.progress if args.progress is not None else sys.stderr.isatty())
    if args.out:
        with atomic_open(args.out, "w") as fh:  # a failed write leaves an older table whole
            result.table.reset_index()[["contact", "component", *COLUMNS]].to_csv(fh, index=False,
                                                                              float_format="%.12g")
    if args.json:
        message = "" if result.status in ("exact", "certified") else (
            f"{result.uncertified} bounds wider than {result.error:g} <f> (widest {result.worst_width / result.mean_force:.3g} "
            f"<f>; box: {result.box})" if result.status == "uncertified" else "some bounds are infinite")
        print_json({**result.as_dict(), "message": message, "contacts": model.input_contacts,
                    "load_bearing_contacts": model.n_contacts, "pruning": str(model.prune_report),
                    "wall_loads": wall_load_report(model), "max_imbalance": model.imposed.get("max_imbalance")})
    else:
        _print_summary(net, model, result, args.out)
    return 0


def _selection(args: argparse.Namespace):
    """``--contacts``, ``--region``, ``--components`` parsed before any solve."""
    from fneopt.sweep import parse_region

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
    region = parse_region(args.region) if args.region is not None else None
    return contacts, region, components


def _print_summary(net, model, result, out) -> None:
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
    print(f"  global <eta> = {result.eta_mean:.6g} ({result.normalisation}; {result.undefined_eta} undefined)")
    if result.sampled is not None:
        s = result.sampled
        print(f"  sampled {s.sampled} of {s.population} load-bearing contacts ({s.method}); <eta> = "
              f"{s.estimate['all']:.6g} +- {s.half_width['all']:.3g} (95% confidence)")
    solves = ", ".join(f"{k} {v}" for k, v in result.n_solves.items() if v)
    print(f"  solves: {solves}; {result.mins_proven} mins proven without one; {result.seconds:.2f} s on "
          f"{result.workers} workers ({result.scheduler})")
    f = result.mean_force
    if result.status in ("certified", "exact"):
        what = "vertex-exact, " if result.status == "exact" else ""
        print(f"  {result.status}: {what}every bound within {result.error:g} <f> (widest interval "
              f"{result.worst_width / f:.2e} <f>, <f> = {f:.6g}); worst residual {result.residuals.max:.2e}")
    else:
        print(f"  {result.status.upper()}: {result.uncertified} bounds wider than {result.error:g} <f> (widest "
              f"{result.worst_width / f:.3g} <f>; box: {result.box}); worst residual {result.residuals.max:.2e}")
    for line in wall_load_lines(model):
        print(line)
    if out:
        print(f"  wrote {out}")


def register(subparsers) -> None:
    p = subparsers.add_parser("bounds", help="min/max of every force component and the indeterminacy eta")
    add_model_options(p)
    p.add_argument("--out", default=None, help="write bounds.csv (one row per contact and component)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--error", type=positive_float, default=None,
                   help="certified error per bound in units of <f> (default 1e-6; 1e-3 with --fast)")
    p.add_argument("--exact", action="store_true", help="vertex-exact bounds (LPs only)")
    p.add_argument("--fast", type=str.lower, choices=("osqp", "clarabel"), default=None,
                   help="a loose error (1e-3 <f> unless --error) on this solver; every bound still certified")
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
    p.add_argument("--sample", type=positive_int, default=None,
                   help="bounds of K random contacts and <eta> with a 95%% interval")
    p.add_argument("--seed", type=nonnegative_int, default=None, help="seed of --sample")
    p.add_argument("--eta-error", type=positive_float, default=None,
                   help="with --sample K: a two-stage sample (K is the pilot) whose 95%% half-width is about this "
                        "fraction of <eta>")
    p.add_argument("--tolerance", type=positive_float, default=None,
                   help="tolerance of the first solver path (default: from --error; OSQP 1e-4)")
    p.add_argument("--max-iter", type=nonnegative_int, default=0, help="iteration cap per solve (0: the solver's)")
    p.add_argument("--time-limit", type=seconds_limit, default=float("inf"), help="seconds per solve")
    p.add_argument("--formulation", choices=FORMULATIONS, default="auto",
                   help="2D friction on Clarabel: split (p, q = (fn +- ft/mu)/2 >= 0, no Coulomb rows), standard "
                        "(fn, ft and Coulomb rows) or auto (split for 1e-4 <= mu <= 100)")
    p.add_argument("--normalisation", type=normalisation, default="auto",
                   help="eta normalisation: auto (midrange for n, mean normal force for t), midrange, mean-normal or a number")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: when stderr is a terminal)")
    p.set_defaults(func=cmd_bounds)
