"""``fneopt check NETWORK --mu MU [--pressure P | --stress S] [--json]``: recorded forces against the model.

Without ``--pressure``/``--stress`` a periodic network is checked against the measured stress of
its recorded forces; ``--stress balanced`` imposes the stress of their nearest exactly balanced
network at ``--mu`` (near-isostatic packings). The figures are relative to the mean normal force (see
:class:`fneopt.check.CheckResult`); ``ensemble_distance`` is the max-norm distance from the
recorded forces to the nearest member of the ensemble (``--no-distance`` skips that solve).
``--wall-load``, ``--gravity`` and ``--max-imbalance S`` check against the model they build (as
for bounds); ``--max-imbalance auto`` reports the smallest allowance at which every recorded
component lies within its soft-ensemble interval (:func:`fneopt.frames.smallest_imbalance`).
"""

from __future__ import annotations

import argparse

from fneopt.commands.common import (
    add_model_options,
    check_cone,
    gravity_option,
    load,
    max_imbalance_option,
    print_json,
    stress_option,
    wall_load_lines,
    wall_load_option,
)
from fneopt.io.files import atomic_open


def cmd_check(args: argparse.Namespace) -> int:
    from fneopt.check import check_forces

    net = load(args.network)
    cone = check_cone(args.cone, net, args.mu)
    stress = stress_option(args.stress, net, args.mu, wall_load=False)
    net = gravity_option(args, net)
    auto = str(args.max_imbalance or "").strip().lower() == "auto"
    allowance = None if auto else max_imbalance_option(args, net)
    walls = wall_load_option(args.wall_load, net, args.mu, cone, allowance)
    loads = None if walls is None else dict(walls)
    result = check_forces(net, mu=args.mu, pressure=args.pressure, stress=stress, cone=cone, distance=args.distance,
                          solver=args.solver, wall_loads=loads, max_imbalance=allowance)
    out = {"status": "ok", "n_solves": int(result.ensemble_distance is not None), "network": net.source,
           **result.as_dict(), "wall_loads": None if walls is None or walls.fit is None else walls.fit.as_dict(),
           "max_imbalance": allowance if allowance is None or isinstance(allowance, float) else float(max(allowance))}
    smallest = None
    if auto:
        from fneopt.frames import smallest_imbalance

        smallest = smallest_imbalance(net, mu=args.mu, wall_loads=loads, cone=cone)
        out["smallest_imbalance"] = smallest.as_dict()
        out["n_solves"] += smallest.n_solves
    per_grain = _per_grain(net, args) if (args.per_grain or args.plot) else None
    if per_grain is not None:
        out["per_grain"] = per_grain
    if args.json:
        print_json(out)
        return 0
    mu_text = f"mu = {result.mu:g}" if result.mu > 0 else "frictionless"
    print(f"{net.source}: {result.contacts} contacts, {result.load_bearing_contacts} load-bearing, "
          f"{result.rattlers} rattlers; {mu_text}; <fn> = {result.mean_normal_force:.6g}")
    for kind, value in result.residuals.items():
        where = f"  (worst: {result.worst[kind]})" if kind in result.worst else ""
        print(f"  {kind:15s} {value:.3e}{where}")
    print(f"  max_violation   {result.max_violation:.3e} (relative to <fn>; stress relative to its largest component)")
    if result.mu > 0:
        print(f"  contacts at the Coulomb limit: {result.sliding_contacts}")
    if result.ensemble_distance is not None:
        print(f"  distance to the nearest member of the ensemble: {result.ensemble_distance:.3e} (max norm, relative "
              f"to <fn>): every recorded component lies within it of its [min, max] bounds")
    else:
        print(f"  ensemble: {result.ensemble}")
    if result.balance is not None and result.balance.balanceable:
        print(f"  {result.balance.message()}")
    if walls is not None and walls.fit is not None:
        for line in wall_load_lines(walls.fit.as_dict()):
            print(line)
    if smallest is not None:
        d = smallest.as_dict()
        print(f"  smallest allowance (--max-imbalance) at which every recorded component lies in its soft-ensemble "
              f"interval: {d['interval']:.6g} ({d['interval_percent']:.3g}% of <|fn|>; set by {d['worst']}); "
              f"{len(d['outside'])} components outside at every allowance; {d['n_solves']} LPs in {d['seconds']:.1f} s")
        print(f"  the recorded network itself satisfies every grain's balance within {d['member']:.6g} "
              f"({d['member_percent']:.3g}% of <|fn|>); it breaks fn >= 0 or Coulomb at {d['member_violations']} "
              "contacts")
    if per_grain is not None:
        f, t = per_grain["force"], per_grain["torque"]
        print(f"  per grain / <fn>: force imbalance median {f['median']:.3g}, 90% {f['p90']:.3g}, max {f['max']:.3g}; "
              f"torque median {t['median']:.3g}, 90% {t['p90']:.3g}, max {t['max']:.3g}")
        if per_grain["coulomb_violations"] is not None:
            print(f"  contacts outside the Coulomb cone: {per_grain['coulomb_violations']}; with fn < 0: "
                  f"{per_grain['negative_fn']}")
        for path in (args.per_grain, args.plot):
            if path:
                print(f"  wrote {path}")
    return 0


def _per_grain(net, args: argparse.Namespace) -> dict:
    """--per-grain CSV / --plot PNG: the per-grain imbalance table and map (fneopt.inference)."""
    from fneopt.inference import grain_imbalance, imbalance_summary, plot_imbalance

    table = grain_imbalance(net)
    if args.per_grain:
        with atomic_open(args.per_grain, "w") as fh:
            table.to_csv(fh, float_format="%.9g")
    if args.plot:
        plot_imbalance(net, table, args.plot, title=f"{net.source}: imbalance of the recorded forces")
    return imbalance_summary(net, table, args.mu)


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("check", help="how well the recorded (DEM) forces satisfy the model")
    add_model_options(p, wall_load=True)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--distance", action=argparse.BooleanOptionalAction, default=True,
                   help="also compute the distance to the nearest member of the ensemble (one LP/SOCP)")
    p.add_argument("--per-grain", default=None, help="write the per-grain force and torque imbalance (CSV)")
    p.add_argument("--plot", default=None, help="draw the per-grain imbalance over the packing (PNG, 2D)")
    p.set_defaults(func=cmd_check)
