"""``fneopt response --lattice square --width W --height H --F F [--mu MU] --n N --seed S [--out G.csv] [--json]``.

G(x, z) of a lattice with a free top under a point force (:mod:`fneopt.response`). The CSV has one
row per free grain: ``grain, z, depth, x, w0, w0_err, w, w_err, G, G_err`` (and ``w_min, w_max,
G_min, G_max`` with the LP envelope).
"""

from __future__ import annotations

import argparse

from fneopt.commands.common import (
    finite_float,
    nonnegative_float,
    nonnegative_int,
    positive_float,
    positive_int,
    print_json,
    solver_name,
)
from fneopt.io.files import atomic_open


def cmd_response(args: argparse.Namespace) -> int:
    from fneopt.response import point_response

    r = point_response(args.lattice, args.width, args.height, F=args.F, mu=args.mu, pressure=args.pressure,
                       n_samples=args.n, seed=args.seed, chains=args.chains, thin=args.thin,
                       reference=args.reference, envelope=args.envelope, solver=args.solver)
    if args.out:
        with atomic_open(args.out, "w") as fh:
            r.table.to_csv(fh, index=False)
    out = {"status": "ok", "n_solves": None, "residuals": None,
           "lattice": r.lattice, "mu": r.mu, "F": r.F, "force": r.force, "pressure": r.pressure,
           "dimension": r.loaded.dimension, "exact": r.loaded.exact, "samples": r.loaded.samples,
           "min_ess": float(min(r.loaded.ess)), "seconds": r.loaded.seconds,
           "conservation": r.conservation.to_dict(orient="list"), "out": args.out}
    if args.json:
        print_json(out, {"n_solves": "not counted", "residuals": "per-sample residuals are not kept"})
        return 0
    print(f"{r.lattice} {args.width} x {args.height}, mu = {r.mu:g}, F = {r.F:g}: polytope dimension "
          f"{r.loaded.dimension}, {r.loaded.samples} samples, min ESS {out['min_ess']:.0f}")
    dev = float(abs(r.conservation.sum_G - 1.0).max())
    print(f"  sum_x G(x, z) - 1: at most {dev:.1e} over {len(r.conservation)} depths" +
          (f"; wrote {args.out}" if args.out else ""))
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("response", help="response G(x, z) of a lattice with a free top to a point force")
    p.add_argument("--lattice", choices=["square", "triangular"], default="square")
    p.add_argument("--width", type=positive_int, default=16, help="grains per row (x-periodic)")
    p.add_argument("--height", type=positive_int, default=12, help="free rows above the supports")
    p.add_argument("--F", type=finite_float, required=True, help="point force over the load of one top grain, f / (p a)")
    p.add_argument("--mu", type=nonnegative_float, default=None, help="Coulomb friction coefficient (absent: frictionless)")
    p.add_argument("--pressure", type=positive_float, default=1.0, help="top pressure p")
    p.add_argument("--n", type=positive_int, default=4000, help="samples over all chains")
    p.add_argument("--seed", type=nonnegative_int, required=True, help="random seed")
    p.add_argument("--chains", type=positive_int, default=4, help="independent chains")
    p.add_argument("--thin", type=positive_int, default=None, help="hit-and-run steps per sample (default: the dimension)")
    p.add_argument("--reference", choices=["symmetry", "sampled"], default="symmetry",
                   help="<W>_0 = p a by translation symmetry, or sampled")
    p.add_argument("--envelope", action=argparse.BooleanOptionalAction, default=True, help="LP min/max of W per grain")
    p.add_argument("--solver", type=solver_name, default="highs", help="backend of the LP envelope and the hull")
    p.add_argument("--out", default=None, help="CSV of G per grain")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_response)
