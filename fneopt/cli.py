"""The ``fneopt`` command line (docs/cli.md).

Every command that builds a model takes ``--mu``, ``--pressure`` or ``--stress`` and ``--solver``.
Errors print one line ``fneopt: error: ...`` on stderr and exit with status 2 (bad input or
options), 3 (infeasible) or 4 (solver or verification failure); never a traceback. Output into a
pipe that closed early (``fneopt bounds ... | head -1``) ends quietly with status 141 (128 + SIGPIPE,
what a shell reports for a command killed by it), as Python's own tools do.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
from collections.abc import Sequence

from fneopt.commands.common import (
    ArgumentParser,
    add_model_options,
    load,
    model_from_args,
    nonnegative_int,
    positive_float,
    positive_int,
    print_json,
    wall_load_lines,
)
from fneopt.errors import FneoptError, InfeasibleError, ModelError, NetworkError, SolverError, VerificationError

#: modules under fneopt/commands/ that add a subcommand through ``register(subparsers)``
COMMAND_MODULES: tuple[str, ...] = ("bounds", "import_", "check", "yield_", "center", "sample", "export", "study", "response",
                                    "infer")

EXIT_INPUT, EXIT_INFEASIBLE, EXIT_SOLVER = 2, 3, 4
#: stdout was a pipe whose reader left: 128 + SIGPIPE, no message
EXIT_PIPE = 128 + int(getattr(signal, "SIGPIPE", 13))


# ---------------------------------------------------------------------------- commands
def cmd_scene(args: argparse.Namespace) -> int:
    from fneopt import scenes
    from fneopt.io import save_network

    name = args.name
    if name == "triangular":
        net = scenes.triangular(args.L)
    elif name == "square":
        net = scenes.square(args.L)
    elif name == "fcc":
        net = scenes.fcc(args.L)
    elif name == "simple-cubic":
        net = scenes.simple_cubic(args.L)
    elif name == "groove":
        net = scenes.groove(args.opening, args.weight)
    else:
        from fneopt.scenes.jammed import jammed

        net = jammed(args.n, args.dim, pressure=args.pressure, phi=args.phi, seed=args.seed)
    save_network(net, args.out)
    print(f"wrote {args.out}: {net.n_grains} grains, {net.n_contacts} contacts, z = {net.coordination():.4g}")
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from fneopt.space import force_space

    net = load(args.network)
    model = model_from_args(args, net)
    fs = force_space(model, solver=args.solver)
    info = {"status": "ok", "n_solves": None, **fs.as_dict()}
    info["pruning"] = str(model.prune_report)
    info["model"] = model.summary()
    info["wall_loads"] = model.imposed.get("wall_load_fit")
    if args.json:
        print_json(info, {"n_solves": "not counted", "residuals": "no force network is computed"})
    else:
        print(f"{net.source}: {fs.grains} grains, {fs.contacts} contacts ({'periodic' if net.periodic else 'open'}, "
              f"d = {net.dim})")
        print(f"  {model.prune_report}")
        print(f"  load-bearing: {fs.load_bearing_grains} grains, {fs.load_bearing_contacts} contacts, "
              f"z = {fs.z:.4f} (z_iso = {fs.z_iso:g})")
        print(f"  force space: N_w = {fs.n_w} (rank, {fs.n_w_method}), counting estimate {fs.n_w_counting:.1f}")
        print(f"  contacts that can only carry zero force: {len(fs.implicit_zero_contacts)}")
        for line in wall_load_lines(model):
            print(line)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """The main job on built-in scenes: a triangular lattice and a jammed packing."""
    from fneopt.model import build_model
    from fneopt.scenes import triangular
    from fneopt.scenes.jammed import jammed
    from fneopt.space import force_space
    from fneopt.sweep import bounds

    print("fneopt demo: per-contact force bounds and indeterminacy on built-in scenes\n")
    lattice = triangular(args.L)
    model = build_model(lattice)
    fs = force_space(model)
    res = bounds(model, exact=True, backend="highs")
    t = res.table
    print(f"1. {lattice.source}, frictionless, isotropic stress with <f> = 1")
    print(f"   N_w = {fs.n_w} (N - 1 = {lattice.n_grains - 1}); every contact: min {t['min'].min():.3g}.."
          f"{t['min'].max():.3g}, max {t['max'].min():.6g}..{t['max'].max():.6g} (exact: 0 and L = {args.L})")
    print(f"   <eta> = {res.eta_mean:.6g}; {res.status}: {res.total_solves} LPs in {res.seconds:.2f} s; "
          f"worst residual {res.residuals.max:.1e}\n")
    for k, (mu, n) in enumerate(((None, args.n), (0.5, args.n_frictional))):
        net = jammed(n, 2, pressure=args.pressure, seed=args.seed)
        model = build_model(net, mu=mu)
        fs = force_space(model, implicit=False)
        res = bounds(model, workers=2)
        label = "frictionless" if mu is None else f"mu = {mu}"
        print(f"{2 + k}. {net.source}, {label}")
        print(f"   {model.prune_report}; z = {fs.z:.3f} (z_iso = {fs.z_iso:g}); N_w = {fs.n_w}")
        by = ", ".join(f"<eta_{c}> = {v:.4g}" for c, v in res.eta_mean_by_component.items())
        print(f"   {by}; {res.status} to {res.error:g} <f> (widest interval {res.worst_width / res.mean_force:.1e} <f>): "
              f"{res.total_solves} solves in {res.seconds:.2f} s; worst residual {res.residuals.max:.1e}\n")
    print("Next: `fneopt scene jammed --n 1000 --out net.json && fneopt bounds net.json --out bounds.csv`")
    return 0


# ---------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(prog="fneopt", description="Force network ensembles as convex optimisation.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("demo", help="run the main job on built-in scenes and print a summary")
    p.add_argument("--L", type=positive_int, default=10, help="triangular lattice size")
    p.add_argument("--n", type=positive_int, default=300, help="grains of the frictionless jammed packing")
    p.add_argument("--n-frictional", type=positive_int, default=80, help="grains of the frictional jammed packing")
    p.add_argument("--pressure", type=positive_float, default=1e-2, help="pressure of the jammed packings")
    p.add_argument("--seed", type=nonnegative_int, default=1, help="random seed of the jammed packings")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("scene", help="write a built-in scene to a network file")
    p.add_argument("name", choices=["triangular", "square", "fcc", "simple-cubic", "groove", "jammed"])
    p.add_argument("--L", type=positive_int, default=10, help="lattice size")
    p.add_argument("--n", type=positive_int, default=500, help="jammed: number of grains")
    p.add_argument("--dim", type=int, choices=(2, 3, 4), default=2, help="jammed: dimension (2, 3, 4)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--pressure", type=positive_float, default=None, help="jammed: target pressure")
    g.add_argument("--phi", type=positive_float, default=None, help="jammed: packing fraction")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="jammed: random seed")
    p.add_argument("--opening", type=positive_float, default=90.0, help="groove: opening angle between the walls, degrees")
    p.add_argument("--weight", type=positive_float, default=1.0, help="groove: weight of the ball")
    p.add_argument("--out", required=True, help="output file (.json, or a folder for the CSV pair)")
    p.set_defaults(func=cmd_scene)

    p = sub.add_parser("info", help="grains, contacts, z, rattlers and the size of the force space")
    add_model_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_info)

    for name in COMMAND_MODULES:
        importlib.import_module(f"fneopt.commands.{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = int(args.func(args))
        sys.stdout.flush()  # a reader that left shows here, not as an error at exit
        return code
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_PIPE
    except (NetworkError, ModelError) as exc:
        _error(exc)
        return EXIT_INPUT
    except InfeasibleError as exc:
        _error(exc)
        return EXIT_INFEASIBLE
    except (SolverError, VerificationError) as exc:
        _error(exc)
        return EXIT_SOLVER
    except FneoptError as exc:
        _error(exc)
        return EXIT_INPUT
    except OSError as exc:
        _error(f"{exc.filename or ''}: {exc.strerror or exc}")
        return EXIT_INPUT
    except KeyboardInterrupt:
        _error("interrupted")
        return 130


def _silence_stdout() -> None:
    """Point stdout at the null device, so that the interpreter's last flush of a closed pipe stays quiet
    (the recipe of Python's documentation on SIGPIPE)."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (AttributeError, OSError, ValueError):  # no file descriptor (a replaced stdout): replace it
        sys.stdout = os.fdopen(devnull, "w")
        return
    os.close(devnull)


def _error(exc: object) -> None:
    print(f"fneopt: error: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
