"""``fneopt yield``: the largest shear tau_m a network carries at fixed pressure (fneopt.shear)."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from fneopt.commands.common import add_model_options, check_cone, finite_float, load, positive_int, print_json
from fneopt.errors import ModelError
from fneopt.io.files import atomic_open


def register(subparsers: Any) -> None:
    """Add the ``yield`` subcommand to the ``fneopt`` parser."""
    p = subparsers.add_parser(
        "yield", help="largest shear tau_m at fixed pressure along a principal direction, or a scan over directions",
        description="tau_m: the largest tau for which a balanced force network carries sigma = p (I + tau D), "
                    "D the unit shear whose major principal axis is at --angle degrees from x "
                    "(45: sigma_xx = sigma_yy = p, sigma_xy = tau p).")
    add_model_options(p)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--angle", type=finite_float, default=None, help="angle of the major principal axis from x, degrees "
                   "(default 45)")
    g.add_argument("--scan", type=positive_int, default=None, metavar="K", help="tau_m at K equally spaced angles in [0, 180) "
                   "(warm-started), with their minimum and mean")
    p.add_argument("--frame", default=None, help="principal frame: d x d numbers, row by row, whose columns are the "
                   "axes; the shear acts in the plane of the first two (default identity)")
    p.add_argument("--method", choices=["warm", "cold"], default="warm", help="--scan: one warm HiGHS session "
                   "(default) or a cold solve per angle")
    p.add_argument("--out", default=None, help="single angle: write the maximising force network as CSV "
                   "(contact, i, j, fn, ft...)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_yield)


def _frame(text: str | None, dim: int) -> np.ndarray | None:
    if text is None:
        return None
    try:
        values = [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        raise ModelError(f"--frame takes {dim * dim} numbers separated by commas, got {text!r}") from None
    if len(values) != dim * dim:
        raise ModelError(f"--frame needs {dim * dim} numbers in {dim}D, got {len(values)}")
    return np.array(values).reshape(dim, dim)


def cmd_yield(args: argparse.Namespace) -> int:
    from fneopt.shear import build_shear_model, friction_label, max_shear, shear_scan

    if args.stress is not None:
        raise ModelError("yield imposes sigma = p (I + tau D): give --pressure (or nothing), not --stress")
    if args.gravity is not None or args.density is not None or args.thickness is not None:
        raise ModelError("yield imposes a stress on a periodic cell, and --gravity / --density / --thickness load the "
                         "grains of an open box: the yield of a walled or vertical frame is not computed; drop them")
    net = load(args.network)
    model = build_shear_model(net, mu=args.mu, pressure=args.pressure, cone=check_cone(args.cone, net, args.mu))
    frame = _frame(args.frame, net.dim)
    context = {"contacts": model.input_contacts, "load_bearing_contacts": model.n_contacts,
               "pruning": str(model.prune_report)}
    if args.scan is not None:
        if args.out:
            raise ModelError("--out writes the network of one angle: use it with --angle, not --scan")
        scan = shear_scan(model, args.scan, frame=frame, solver=args.solver, method=args.method)
        summary = {**scan.as_dict(), **context}
        if args.json:
            print_json(summary)
        else:
            print(f"{net.source}: {model.n_contacts} load-bearing contacts ({model.prune_report}); "
                  f"{friction_label(model.mu)}, p = {scan.results[0].pressure:.6g}")
            for phi, tau in zip(scan.angles, scan.tau_m):
                print(f"  angle {phi:8.3f} deg: tau_m = {tau:.10g}")
            print(f"  min {scan.tau_min:.10g} at {scan.min_angle:g} deg, mean {scan.tau_mean:.10g}, max "
                  f"{scan.tau_max:.10g}; {scan.method} {scan.backend}, {scan.seconds:.2f} s, worst residual "
                  f"{scan.residuals.max if scan.residuals else float('nan'):.1e}")
        return 0
    angle = 45.0 if args.angle is None else args.angle
    result = max_shear(model, angle_deg=angle, frame=frame, solver=args.solver)
    if args.out and result.status == "optimal":
        with atomic_open(args.out, "w") as fh:
            result.forces().to_csv(fh, index=False, float_format="%.12g")
    summary = {**result.as_dict(), **context}
    if args.json:
        print_json(summary)
    else:
        res = result.residuals.max if result.residuals else float("nan")
        print(f"{net.source}: tau_m = {result.tau_m:.10g} at angle {angle:g} deg ({result.status}); "
              f"p = {result.pressure:.6g}, {friction_label(model.mu)}, "
              f"{model.n_contacts} load-bearing contacts; {result.backend}, worst residual {res:.1e}")
        if args.out and result.status == "optimal":
            print(f"  wrote {args.out}")
    return 0
