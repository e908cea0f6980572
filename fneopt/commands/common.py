"""Pieces shared by the command-line commands: the parser, loading networks, the common model options,
option validators and the one JSON printer.

Errors in options print one line ``fneopt: error: CMD: ...`` on stderr and exit 2, before any solve.
``--json`` output is strict JSON (``json.loads`` of any parser): infinite and undefined (NaN) numbers
are written as ``null`` and explained under ``null_reasons``; every object carries the shared keys
:data:`SHARED_KEYS` (docs/cli.md).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

import numpy as np

from fneopt.errors import ModelError
from fneopt.network import Network

#: keys every ``--json`` object has (``null`` where a command has no such figure; see ``null_reasons``)
SHARED_KEYS: tuple[str, ...] = ("status", "message", "seconds", "n_solves", "residuals", "null_reasons")

#: ``--solver`` names (fneopt.solve.BACKEND_NAMES; repeated here so parsing needs no solver import)
SOLVER_NAMES: tuple[str, ...] = ("auto", "highs", "clarabel", "crossover", "osqp", "cvxpy", "cvxpy-highs")

#: ``--normalisation`` names (fneopt.bounds.add_eta), besides a positive number
NORMALISATIONS: tuple[str, ...] = ("auto", "midrange", "mean-normal")


# ---------------------------------------------------------------------------- the parser
class ArgumentParser(argparse.ArgumentParser):
    """argparse whose errors are one line on stderr, exit status 2, no usage block.

    ``fneopt: error: bounds: argument --mu: ... (see fneopt bounds --help)``: the same prefix as the
    errors raised while running a command (:func:`fneopt.cli.main`).
    """

    def error(self, message: str):  # type: ignore[override]
        first = message.splitlines()[0] if message else "bad arguments"
        command = self.prog.partition(" ")[2]
        self.exit(2, f"fneopt: error: {command + ': ' if command else ''}{first} (see {self.prog} --help)\n")


# ---------------------------------------------------------------------------- option types
def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"{what}, got {text!r}") from None
    if math.isnan(value):
        raise argparse.ArgumentTypeError(f"{what}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        value = int(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"takes a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"takes a whole number >= 1, got {text!r}")
    return value


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    try:
        value = int(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"takes a whole number >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"takes a whole number >= 0, got {text!r}")
    return value


def finite_float(text: str) -> float:
    """argparse type: a finite number."""
    value = _number(text, "takes a finite number")
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"takes a finite number, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    value = _number(text, "takes a number > 0")
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"takes a finite number > 0, got {text!r}")
    return value


def nonnegative_float(text: str) -> float:
    """argparse type: a finite number >= 0 (friction coefficients)."""
    value = _number(text, "takes a number >= 0")
    if not (value >= 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"takes a finite number >= 0, got {text!r}")
    return value


def seconds_limit(text: str) -> float:
    """argparse type: seconds > 0, ``inf`` allowed (no limit)."""
    value = _number(text, "takes seconds > 0 (or inf)")
    if not value > 0:
        raise argparse.ArgumentTypeError(f"takes seconds > 0 (or inf), got {text!r}")
    return value


def solver_name(text: str) -> str:
    """argparse type: one of :data:`SOLVER_NAMES` (case-insensitive)."""
    key = str(text).strip().lower()
    if key not in SOLVER_NAMES:
        raise argparse.ArgumentTypeError(f"unknown solver {text!r}; choose one of {', '.join(SOLVER_NAMES)}")
    return key


def normalisation(text: str) -> str | float:
    """argparse type of ``--normalisation``: auto, midrange, mean-normal or a positive number."""
    key = str(text).strip().lower()
    if key in NORMALISATIONS:
        return key
    try:
        value = float(key)
    except ValueError:
        value = float("nan")
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"takes {', '.join(NORMALISATIONS)} or a number > 0, got {text!r}")
    return value


def parse_cone(text: str | None):
    """``--cone``: ``exact``, ``inscribed-K`` or ``circumscribed-K`` (K >= 3 facets) -> ConeApproximation.

    The one parser of this option (argparse type and library use); a bad value raises
    :class:`argparse.ArgumentTypeError` with a one-line message.
    """
    from fneopt.model import ConeApproximation

    if text is None:
        return None
    key = str(text).strip().lower()
    if key == "exact":
        return ConeApproximation()
    kind, sep, k = key.partition("-")
    if kind in ("inscribed", "circumscribed") and sep and k.isdigit() and int(k) >= 3:
        return ConeApproximation(kind, int(k))
    raise argparse.ArgumentTypeError(f"takes exact, inscribed-K or circumscribed-K (K >= 3 facets), got {text!r}")


def check_cone(cone, net: Network, mu: float | None):
    """Reject ``--cone`` where it would be ignored: 2D networks and frictionless models."""
    if cone is None:
        return None
    if net.dim != 3:
        raise ModelError(f"--cone chooses how the 3D Coulomb cone is modelled; this network is {net.dim}D "
                         "(2D friction is linear): drop --cone")
    if not mu:
        raise ModelError("--cone needs friction (--mu > 0); a frictionless model has no cone")
    return cone


# ---------------------------------------------------------------------------- networks and models
def load(path: str) -> Network:
    from fneopt.io import load_network

    return load_network(path)


def stress_option(text: str | None, net: Network, mu: float | None = None, wall_load: bool = True) -> Any:
    """--stress: components, ``measured`` (stress of the recorded forces) or ``balanced``.

    ``balanced`` imposes the stress of the least-squares balanced correction of the recorded
    forces (fneopt.check.balanced_stress) at friction ``mu`` (tangential forces take part when
    ``mu`` > 0): near-isostatic DEM packings may have a measured stress that no exactly balanced
    network carries. ``wall_load``: the command takes ``--wall-load`` (only then does the refusal of
    ``measured`` on an open box point to it).
    """
    if text is None:
        return None
    if text.strip().lower() == "balanced":
        if net.recorded_force is None or not net.periodic:
            raise ModelError("--stress balanced needs recorded contact forces (contacts.force) and a periodic box")
        from fneopt.check import balanced_stress

        return balanced_stress(net, mu=mu)
    if text.strip().lower() == "measured":
        if net.recorded_force is None:
            raise ModelError("--stress measured needs recorded contact forces (contacts.force) in the network file")
        if not net.periodic:
            hint = ("; an open box packing loads its walls: --wall-load measured (info, bounds, center, sample, "
                    "export)" if wall_load else "; an open box packing loads its walls, and this command imposes "
                    "no wall loads") if _walled(net) else ""
            raise ModelError(f"--stress measured needs a periodic box{hint}")
        sigma = np.einsum("ma,mb->ab", net.recorded_force, net.branch) / net.volume
        return 0.5 * (sigma + sigma.T)
    try:
        values = [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        raise ModelError(f"--stress takes numbers separated by commas, 'measured' or 'balanced'; got {text!r}") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise ModelError(f"--stress takes finite numbers separated by commas, 'measured' or 'balanced'; got {text!r}")
    return values


def wall_load_option(text: str | None, net: Network, mu: float | None = None, cone: Any = None,
                     max_imbalance: Any = None) -> dict[str, Any] | None:
    """--wall-load: ``measured`` (the total normal force on each wall side), ``contacts`` (each wall
    contact) or ``balanced`` (the totals nearest to the measured ones that a balanced network carries).

    The loads are the recorded normal forces of the contacts between fixed and free grains
    (:func:`fneopt.walls.measured_wall_loads`, ``per="side"`` or ``per="contact"``); ``balanced``
    moves the per-side totals to the nearest ones some member of the ensemble at ``mu`` (with the
    network's grain loads, e.g. gravity, and ``max_imbalance``) carries
    (:func:`fneopt.frames.balanced_wall_loads`). The one place the CLI decides wall loads.

    Returns
    -------
    WallLoads or None
        Wall name -> WallLoad, with the balanced fit's report as ``fit`` (None unless ``balanced``).

    Raises
    ------
    ModelError
        A periodic network, no recorded forces, or no fixed grain touching a free grain.
    """
    if text is None:
        return None
    from fneopt.walls import measured_wall_loads

    option = f"--wall-load {text}"
    if net.periodic:
        raise ModelError(f"{option} loads the walls of a box; this network is periodic (impose --pressure or --stress)")
    if net.recorded_force is None:
        raise ModelError(f"{option} needs recorded contact forces (contacts.force) in the network file")
    if not _walled(net):
        raise ModelError(f"{option} needs fixed grains (walls) in contact with free grains; this network has "
                         f"{int(net.fixed.sum())} fixed grains and none touches a free grain")
    loads = measured_wall_loads(net, per="contact" if text == "contacts" else "side")
    if text != "balanced":
        return WallLoads(loads)
    from fneopt.frames import balanced_wall_loads

    used, fit = balanced_wall_loads(net, loads, mu=mu, cone=cone, max_imbalance=max_imbalance)
    return WallLoads(used, fit)


class WallLoads(dict):
    """Wall name -> WallLoad, with the report of a balanced fit (``fit``: fneopt.frames.WallLoadFit or None)."""

    def __init__(self, loads: dict[str, Any], fit: Any = None):
        super().__init__(loads)
        self.fit = fit


def wall_load_report(model) -> dict[str, Any] | None:
    """The balanced wall loads' report of a model built by :func:`model_from_args` (None otherwise)."""
    return model.imposed.get("wall_load_fit")


def wall_load_lines(model) -> list[str]:
    """Text lines of :func:`wall_load_report` of a model (or of that report itself), for a command's summary."""
    fit = model if isinstance(model, dict) else wall_load_report(model)
    if fit is None:
        return []
    head = ("wall loads: the measured totals balance (used as measured)" if fit["exact"] else
            "wall loads: the nearest totals a balanced network carries (weighted least squares)")
    out = [f"  {head}"]
    for k, measured in fit["measured"].items():
        out.append(f"    {k:8s} measured {measured:.6g}, used {fit['used'][k]:.6g}, imbalance "
                   f"{fit['imbalance'][k]:+.4g} ({fit['imbalance_percent'][k]:+.3g}% of the measured load)")
    return out


def gravity_option(args: argparse.Namespace, net: Network) -> Network:
    """--gravity G (with --density, --thickness): ``net`` with every free grain's weight as its load.

    Masses from the disks' areas (2D: density x pi r^2 x thickness) or the spheres' volumes, with
    density and thickness from the options or the metadata (fneopt.inference.with_gravity).
    """
    gravity = getattr(args, "gravity", None)
    if gravity is None:
        if getattr(args, "density", None) is not None or getattr(args, "thickness", None) is not None:
            raise ModelError("--density and --thickness set the grains' masses for --gravity (or --max-imbalance "
                             "base:K); give one of them or drop them")
        return net
    if net.periodic:
        raise ModelError("--gravity loads the grains of an open box whose fixed grains (walls) carry the weight; "
                         "this network is periodic")
    from fneopt.inference import with_gravity

    return with_gravity(net, gravity, args.density, args.thickness)


def _masses(args: argparse.Namespace, net: Network) -> np.ndarray:
    meta = net.metadata if isinstance(net.metadata, dict) else {}
    density = args.density if args.density is not None else meta.get("density")
    thickness = args.thickness if args.thickness is not None else meta.get("thickness")
    if density is None or (net.dim == 2 and thickness is None):
        raise ModelError("--max-imbalance base:K needs the grains' masses: give --density"
                         + (" and --thickness (2D disks)" if net.dim == 2 else ""))
    r = net.radius
    return float(density) * (np.pi * r ** 2 * float(thickness) if net.dim == 2 else 4.0 / 3.0 * np.pi * r ** 3)


def max_imbalance_option(args: argparse.Namespace, net: Network) -> Any:
    """--max-imbalance: ``S`` (force units), ``P%`` (of the mean recorded normal force) or ``base:K``.

    ``base:K`` allows each grain ``K m_g`` with ``K = mu_base g`` (base friction of disks lying on a
    table, ``m_g`` from --density and --thickness). Returns None (exact balance), a number, or one
    allowance per grain (force units) for :func:`fneopt.model.build_model`.
    """
    text = getattr(args, "max_imbalance", None)
    if text is None:
        return None
    raw = str(text).strip().lower()
    if raw == "auto":
        raise ModelError("--max-imbalance auto (the smallest allowance at which the recorded forces lie in the soft "
                         "ensemble) is reported by fneopt check; give a number, a percentage of <fn> or base:K here")
    if raw.startswith("base:"):
        k = _allowance_number(raw[5:], text)
        return k * _masses(args, net)
    if raw.endswith("%"):
        if net.recorded_force is None:
            raise ModelError(f"--max-imbalance {text} is a percentage of the mean recorded normal force: this network "
                             "records no forces (give force units)")
        mean_fn = float(np.mean(np.abs(np.einsum("md,md->m", net.recorded_force, net.normal))))
        return _allowance_number(raw[:-1], text) / 100.0 * mean_fn
    return _allowance_number(raw, text)


def _allowance_number(raw: str, text: str) -> float:
    try:
        value = float(raw)
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and value >= 0):
        raise ModelError(f"--max-imbalance takes a number >= 0 (force units), a percentage of <fn> such as 10%, or "
                         f"base:K (K = mu_base g, per unit mass); got {text!r}")
    return value


def _walled(net: Network) -> bool:
    """True when some fixed grain (a wall) touches a free grain."""
    return bool(np.any(net.fixed[net.i] != net.fixed[net.j]))


def model_from_args(args: argparse.Namespace, net: Network):
    """Build the ForceModel from --mu, --pressure / --stress, --wall-load, --gravity, --max-imbalance and --cone."""
    import dataclasses

    from fneopt.model import build_model

    cone = check_cone(getattr(args, "cone", None), net, args.mu)
    net = gravity_option(args, net)
    allowance = max_imbalance_option(args, net)
    walls = wall_load_option(getattr(args, "wall_load", None), net, args.mu, cone, allowance)
    if (walls is None and hasattr(args, "wall_load") and args.pressure is None and args.stress is None and not net.periodic
            and not np.any(net.load != 0) and net.recorded_force is not None and _walled(net)):
        raise ModelError("nothing is imposed on this box packing (no grain loads): give --wall-load measured (the "
                         "recorded total normal force on each wall) or --wall-load contacts (on each wall contact)")
    model = build_model(net, mu=args.mu, pressure=args.pressure, stress=stress_option(args.stress, net, args.mu),
                        cone=cone, wall_loads=None if walls is None else dict(walls), max_imbalance=allowance)
    if walls is not None and walls.fit is not None:
        model = dataclasses.replace(model, imposed={**model.imposed, "wall_load_fit": walls.fit.as_dict()})
    return model


#: commands whose model is built by :func:`model_from_args`: only they take ``--wall-load``
WALL_LOAD_COMMANDS: tuple[str, ...] = ("info", "bounds", "center", "sample", "export")


def add_model_options(p: argparse.ArgumentParser, wall_load: bool | None = None) -> None:
    """The network argument and the model options every model-building command takes.

    ``wall_load``: add ``--wall-load``; ``None`` (default): for the commands of
    :data:`WALL_LOAD_COMMANDS` (those building their model through :func:`model_from_args`, so
    that no other command accepts an option it would ignore).
    """
    p.add_argument("network", help="network file (.json) or folder / grains.csv of a CSV pair")
    p.add_argument("--mu", type=nonnegative_float, default=None,
                   help="Coulomb friction coefficient (absent: frictionless)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--pressure", type=positive_float, default=None, help="impose sigma = P * identity (periodic cells)")
    g.add_argument("--stress", default=None,
                   help="impose the stress: xx,yy,xy (2D) or xx,yy,zz,xy,xz,yz (3D), 'measured' (of the recorded "
                        "forces) or 'balanced' (of their nearest balanced network at --mu)")
    if wall_load if wall_load is not None else p.prog.rpartition(" ")[2] in WALL_LOAD_COMMANDS:
        p.add_argument("--wall-load", choices=("measured", "contacts", "balanced"), default=None,
                       help="open box packings: impose the recorded normal force on the walls (fixed grains), "
                            "'measured' as the total on each wall side, 'contacts' on each wall contact, "
                            "'balanced' the totals nearest to the measured ones that a balanced network carries")
        p.add_argument("--max-imbalance", default=None, metavar="S",
                       help="soft ensemble: each free grain's net force (each component) and torque / radius "
                            "within S (force units, P%% of <fn>, or base:K for K m_g with K = mu_base g); 0: exact")
    p.add_argument("--gravity", type=positive_float, default=None,
                   help="weight of every free grain as its load, along -y (2D) / -z (3D): acceleration, in units with "
                        "mass x gravity = force (masses from --density, --thickness or the metadata)")
    p.add_argument("--density", type=positive_float, default=None, help="grain density for --gravity / base:K")
    p.add_argument("--thickness", type=positive_float, default=None, help="2D disk thickness for --gravity / base:K")
    p.add_argument("--solver", type=solver_name, default="auto", help=f"one of {', '.join(SOLVER_NAMES)}")
    p.add_argument("--cone", type=parse_cone, default=None,
                   help="3D friction only: exact (default), inscribed-K or circumscribed-K (K >= 3 facets)")


# ---------------------------------------------------------------------------- JSON
def status_of(*values: Any) -> str:
    """``unbounded`` when any of the figures is infinite, else ``optimal`` (for commands whose figures are optima)."""
    for v in values:
        arr = np.asarray(v, dtype=float) if v is not None else np.zeros(0)
        if arr.size and np.any(np.isinf(arr)):
            return "unbounded"
    return "optimal"


def _reason(value: float) -> str:
    if math.isnan(value):
        return "undefined (NaN)"
    return "infinite (+inf)" if value > 0 else "infinite (-inf)"


def jsonable(obj: Any, reasons: dict[str, str] | None = None, path: str = "") -> Any:
    """``obj`` with numpy values as Python ones and every non-finite number as None.

    Each replaced number's path (``a.b``, ``a.b[]`` for entries of a list) goes into ``reasons``
    with why (``undefined (NaN)``, ``infinite (+inf)``) unless ``reasons`` already explains it.
    """
    reasons = {} if reasons is None else reasons
    if isinstance(obj, dict):
        return {str(k): jsonable(v, reasons, f"{path}.{k}" if path else str(k)) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        item = f"{path}[]"
        return [jsonable(v, reasons, item) for v in (obj.tolist() if isinstance(obj, np.ndarray) else obj)]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        reasons.setdefault(path, _reason(obj))
        return None
    if obj is None or isinstance(obj, (str, int, float, bool)):
        return obj
    return str(obj)


def json_object(obj: dict[str, Any], reasons: dict[str, str] | None = None) -> dict[str, Any]:
    """The strict-JSON form of one command's result: :func:`jsonable`, the shared keys filled in.

    A shared key the result lacks is ``null`` with the reason "not reported by this command".
    ``reasons`` gives specific reasons for figures known to be null or non-finite (keyed by path).
    """
    given = dict(reasons or {})
    out = jsonable(obj, given)
    for key in SHARED_KEYS:
        if key == "null_reasons":
            continue
        if key not in out:
            out[key] = None
            given.setdefault(key, "not reported by this command")
        elif out[key] is None and key in ("status", "seconds", "n_solves", "residuals"):
            given.setdefault(key, "not available")
    if out.get("message") is None:
        out["message"] = ""
        given.pop("message", None)
    out["null_reasons"] = {k: v for k, v in given.items() if _is_null(out, k)}
    return out


def _is_null(out: dict[str, Any], path: str) -> bool:
    node: Any = out
    for part in path.replace("[]", "").split("."):
        if not isinstance(node, dict) or part not in node:
            return path.endswith("[]")  # list entries: reported once for the list
        node = node[part]
    return node is None or path.endswith("[]")


def print_json(obj: dict[str, Any], reasons: dict[str, str] | None = None) -> None:
    """Print one result as strict JSON (:func:`json_object`; no NaN or Infinity tokens)."""
    print(json.dumps(json_object(obj, reasons), indent=2, allow_nan=False))


def json_default(o: Any) -> Any:
    """``json.dumps(default=...)`` for numpy values (kept for callers outside the CLI)."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)
