"""``fneopt export NETWORK --format npz|hopsy|mps --out FILE``: the reduced polytope for other samplers."""

from __future__ import annotations

from fneopt.commands.common import add_model_options, load, model_from_args, print_json


def cmd_export(args) -> int:
    from fneopt.sampling.export import export_polytope

    net = load(args.network)
    model = model_from_args(args, net)
    summary = export_polytope(model, args.out, args.format, solver=args.solver)
    if args.json:
        out = dict(summary)
        out["n_implicit_equalities"] = out.pop("implicit_equalities")
        print_json({"status": "ok", "n_solves": None, "residuals": None, **out},
                   {"n_solves": "not counted", "residuals": "the export has no force network to verify"})
    else:
        print(f"wrote {args.out} ({args.format}): {summary['rows']} inequalities in {summary['dimension']} hull "
              f"coordinates ({summary['variables']} force variables, {summary['cones']} cones)")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("export", help="write the polytope in reduced inequality form with a start point")
    add_model_options(p)
    p.add_argument("--format", choices=["npz", "hopsy", "mps"], default="npz")
    p.add_argument("--out", required=True, help="output file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_export)
