"""``fneopt center NETWORK [--mu MU] [--json]``: the Chebyshev centre of the force polytope."""

from __future__ import annotations

import argparse

from fneopt.commands.common import (
    add_model_options,
    load,
    model_from_args,
    print_json,
    status_of,
    wall_load_lines,
    wall_load_report,
)


def cmd_center(args: argparse.Namespace) -> int:
    from fneopt.center import chebyshev_center

    net = load(args.network)
    model = model_from_args(args, net)
    c = chebyshev_center(model, solver=args.solver)
    out = {"status": status_of(c.radius), "n_solves": None, **c.as_dict(points=args.points), "contacts": model.input_contacts,
           "load_bearing_contacts": model.n_contacts, "pruning": str(model.prune_report),
           "force_scale": model.force_scale, "wall_loads": wall_load_report(model),
           "max_imbalance": model.imposed.get("max_imbalance")}
    if args.json:
        print_json(out, {"n_solves": "the reduction and the centre take a varying number of solves (not counted)"})
        return 0
    mu_text = f"mu = {model.mu:g}" if model.frictional else "frictionless"
    print(f"{net.source}: {model.input_contacts} contacts, {model.n_contacts} load-bearing ({model.prune_report}); {mu_text}")
    print(f"  Chebyshev radius {c.radius:.6g} (force units; {c.radius_scaled:.6g} x force scale {model.force_scale:.6g})"
          f"{' (conservative: cones)' if c.conservative else ''}")
    print(f"  in a {c.dimension}-dimensional hull; {len(c.implicit_equalities)} implicit equalities, "
          f"{len(c.implicit_zero_contacts)} contacts that can only carry zero force")
    print(f"  centre: fn from {out['fn_min']:.6g} to {out['fn_max']:.6g}, mean {out['fn_mean']:.6g}; "
          f"worst residual {c.residuals.max:.1e}; {c.backend}, {c.seconds:.2f} s")
    for line in wall_load_lines(model):
        print(line)
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("center", help="Chebyshev centre and radius of the force polytope within its affine hull")
    add_model_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--points", action=argparse.BooleanOptionalAction, default=True,
                   help="include the centre's forces (fn, ft per input contact) in the JSON")
    p.set_defaults(func=cmd_center)
