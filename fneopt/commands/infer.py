"""``fneopt infer NETWORK --sigma-n S --sigma-t S [--mu MU] [--stress free|measured] --out inferred.json``.

The balanced force network nearest to the measured one in weighted least squares
(:func:`fneopt.inference.infer_forces`). ``S`` is in force units, or a percentage of the mean
measured normal force (``10%``). ``--mu`` defaults to the ``mu`` stored by ``fneopt import
photoelastic``. ``--solver osqp`` (default, fast, polished) or ``clarabel`` (accurate path).
For data that cannot balance exactly: ``--sigma-balance S`` (soft balance), ``--candidates GAP``
(unlisted pairs closer than GAP mean radii as unmeasured contacts), ``--gravity G`` (weights as
loads, masses from ``--density`` / ``--thickness`` or the metadata).
"""

from __future__ import annotations

import argparse

from fneopt.commands.common import load, nonnegative_float, positive_float, print_json
from fneopt.errors import ModelError
from fneopt.io.files import atomic_open


def parse_sigma(text: str, mean_fn: float, option: str) -> float:
    """``"0.05"`` (force units) or ``"10%"`` (of the mean measured normal force) -> force units."""
    raw = text.strip()
    try:
        value = float(raw[:-1]) / 100.0 * mean_fn if raw.endswith("%") else float(raw)
    except ValueError:
        raise ModelError(f"{option} takes a number (force units) or a percentage of <fn> such as 10%; got {text!r}") \
            from None
    if not value > 0 or value == float("inf"):
        raise ModelError(f"{option} must be > 0, got {text!r}")
    return value


def cmd_infer(args: argparse.Namespace) -> int:
    import numpy as np

    from fneopt.inference import infer_forces, measured_components
    from fneopt.io import save_network

    if args.gravity is None and (args.density is not None or args.thickness is not None):
        given = " and ".join(o for o, v in (("--density", args.density), ("--thickness", args.thickness)) if v is not None)
        raise ModelError(f"{given} sets the grains' masses for --gravity; without --gravity it has no effect: "
                         "give --gravity G or drop it")
    net = load(args.network)
    fn, _ = measured_components(net)
    mean_fn = float(np.mean(fn)) if fn.size else 0.0
    sigma_n = parse_sigma(args.sigma_n, mean_fn, "--sigma-n")
    sigma_t = parse_sigma(args.sigma_t if args.sigma_t is not None else args.sigma_n, mean_fn, "--sigma-t")
    sigma_balance = None if args.sigma_balance is None else parse_sigma(args.sigma_balance, mean_fn,
                                                                        "--sigma-balance")
    result = infer_forces(net, sigma_n=sigma_n, sigma_t=sigma_t, mu=args.mu, stress=args.stress, solver=args.solver,
                          tolerance=args.tolerance, sigma_balance=sigma_balance, candidates=args.candidates,
                          gravity=args.gravity, density=args.density, thickness=args.thickness)
    if args.out:
        save_network(result.network(net), args.out)
    if args.changes:
        with atomic_open(args.changes, "w") as fh:
            result.table.to_csv(fh, float_format="%.12g")
    if args.json:
        print_json({"network": net.source, **result.as_dict(), "out": args.out, "changes": args.changes})
        return 0
    before, after = result.residuals_before, result.residuals_after
    mu_text = f"mu = {result.mu:g}" if result.mu > 0 else "frictionless"
    balance = "exact balance" if result.sigma_balance is None else f"soft balance sigma = {result.sigma_balance:.4g}"
    print(f"{net.source}: {net.n_contacts} contacts; {mu_text}; stress {result.stress}; {balance}; <fn> = "
          f"{result.mean_normal_force:.6g}; sigma_n = {result.sigma_n:.4g}, sigma_t = {result.sigma_t:.4g}"
          + (f"; gravity {result.gravity:g}" if result.gravity is not None else ""))
    if args.candidates is not None:
        print(f"  candidates: {result.candidates_tried} unlisted pairs closer than {args.candidates:g} radii tried, "
              f"{result.candidates_used} carry force")
    print(f"  {result.backend} {result.raw_status} (polish: {result.polished}), {result.iterations} iterations, "
          f"{result.seconds:.3f} s")
    print(f"  chi2 = {result.chi2:.6g} over {result.dof} constraints: chi2/dof = {result.chi2_per_dof:.4g}"
          + (f"; repeated measurements disagree by chi2 = {result.pair_chi2:.6g} over {result.pair_dof}"
             if result.pair_dof else ""))
    parts = result.chi2_parts
    if result.sigma_balance is not None:
        print(f"  chi2 by part: data {parts['data']:.6g}, force balance {parts['force_balance']:.6g}, "
              f"torque balance {parts['torque_balance']:.6g}")
    print(f"  change per contact |f - f_meas| / <fn>: rms {result.rms_change:.4g}, max {result.max_change:.4g}; "
          f"||F - F_meas|| / ||F_meas|| = {result.relative_change:.4g}")
    print(f"  inferred: {result.at_zero} contacts at zero force, {result.at_coulomb} at the Coulomb limit, "
          f"{int(result.table['rattler'].sum())} on rattlers (zero)")
    print("  residuals / <fn>        measured     inferred")
    for key in ("force_balance", "torque_balance", "force_balance_rms", "torque_balance_rms", "min_fn", "coulomb",
                "negative_fn", "coulomb_violations", "stress"):
        if key in before:
            fmt = "{:>12d}" if isinstance(before[key], int) else "{:12.3e}"
            print(f"  {key:22s}{fmt.format(before[key])} {fmt.format(after[key])}")
    if args.out:
        print(f"  wrote {args.out}")
    if args.changes:
        print(f"  wrote {args.changes}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("infer", help="nearest balanced force network to measured forces (weighted least squares)")
    p.add_argument("network", help="network file with measured forces (contacts.force)")
    p.add_argument("--sigma-n", required=True, help="error of measured normal forces: force units, or 10%% of <fn>")
    p.add_argument("--sigma-t", default=None, help="error of measured tangential forces (default: --sigma-n)")
    p.add_argument("--mu", type=nonnegative_float, default=None,
                   help="Coulomb coefficient (default: the file's metadata mu, else frictionless)")
    p.add_argument("--stress", choices=("free", "measured"), default="free",
                   help="free: balance only; measured: also impose the stress of the measured forces")
    p.add_argument("--solver", choices=("osqp", "clarabel"), default="osqp",
                   help="osqp (fast, polished) or clarabel (accurate; 3D cones)")
    p.add_argument("--sigma-balance", default=None,
                   help="soft balance: allowance for each grain's net force and torque / radius (force units or 10%%"
                        " of <fn>), fitted with the data; default exact balance")
    p.add_argument("--candidates", type=nonnegative_float, default=None, metavar="GAP",
                   help="add unlisted pairs of disks closer than GAP mean radii (surface gap) as unmeasured contacts")
    p.add_argument("--gravity", type=positive_float, default=None,
                   help="gravity as a load along -y (2D) / -z (3D): acceleration, in units with mass x gravity = force")
    p.add_argument("--density", type=positive_float, default=None,
                   help="grain density for --gravity (default: the metadata's 'density')")
    p.add_argument("--thickness", type=positive_float, default=None,
                   help="2D: disk thickness for --gravity (default: the metadata's 'thickness')")
    p.add_argument("--tolerance", type=positive_float, default=None, help="solver tolerance (OSQP 1e-7, Clarabel 1e-10)")
    p.add_argument("--out", default=None, help="write the network with the inferred forces (.json or CSV folder)")
    p.add_argument("--changes", default=None, help="write the per-contact table (CSV, indexed by contact)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_infer)
