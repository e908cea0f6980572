"""Per-grain imbalance of measured forces: how far from mechanical equilibrium a measurement is.

:func:`grain_imbalance` gives the net force and torque on every free grain relative to <fn>
(torques divided by the grain radius), :func:`plot_imbalance` its map (``fneopt check --per-grain
--plot``), :func:`imbalance_summary` its quantiles.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import pandas as pd

from fneopt.errors import ModelError
from fneopt.network import Network


def grain_imbalance(net: Network, forces: np.ndarray | None = None) -> pd.DataFrame:
    """Net force and torque on every grain from the recorded (or given) contact forces.

    Parameters
    ----------
    net
        The network (2D or 3D).
    forces
        Force that i exerts on j per contact, shape (M, d); default ``net.recorded_force``.

    Returns
    -------
    pandas.DataFrame
        Indexed by ``grain`` id: ``x, y`` (centre), ``radius``, ``fixed``, ``contacts``,
        ``force_x, force_y[, force_z]`` (net force, force units), ``force`` (|F| / <fn>),
        ``torque`` (|T| / (radius <fn>)); NaN force and torque for fixed grains. ``<fn>`` is
        the mean normal force of the contacts (``DataFrame.attrs["mean_normal_force"]``).

    Raises
    ------
    ModelError
        No forces, or a mean normal force <= 0.
    """
    f = net.recorded_force if forces is None else np.asarray(forces, dtype=float)
    if f is None:
        raise ModelError(f"{net.source}: the network has no recorded contact forces (contacts.force)")
    if f.shape != (net.n_contacts, net.dim):
        raise ModelError(f"forces must have shape {(net.n_contacts, net.dim)}, got {f.shape}")
    fn = np.einsum("md,md->m", f, net.normal)
    mean_fn = float(np.mean(fn)) if fn.size else 0.0
    if not mean_fn > 0:
        raise ModelError(f"{net.source}: the mean normal force is {mean_fn:g}; nothing to compare with")
    total = net.load.astype(float).copy()
    np.add.at(total, net.j, f)
    np.add.at(total, net.i, -f)
    n = net.normal
    cross = n[:, 0] * f[:, 1] - n[:, 1] * f[:, 0] if net.dim == 2 else np.cross(n, f)
    torque = np.zeros((net.n_grains,) + cross.shape[1:])
    shape = (-1,) + (1,) * (cross.ndim - 1)
    np.add.at(torque, net.i, -net.arm_i.reshape(shape) * cross)
    np.add.at(torque, net.j, -net.arm_j.reshape(shape) * cross)
    t_mag = np.abs(torque) if torque.ndim == 1 else np.linalg.norm(torque, axis=1)
    axes = "xyzw"[:net.dim]
    data: dict[str, Any] = {a: net.position[:, k] for k, a in enumerate(axes[:2])}
    data.update(radius=net.radius, fixed=net.fixed, contacts=net.contacts_per_grain())
    for k, a in enumerate(axes):
        data[f"force_{a}"] = np.where(net.fixed, np.nan, total[:, k])
    data["force"] = np.where(net.fixed, np.nan, np.linalg.norm(total, axis=1) / mean_fn)
    data["torque"] = np.where(net.fixed, np.nan, t_mag / (net.radius * mean_fn))
    table = pd.DataFrame(data, index=pd.Index(net.grain_id, name="grain"))
    table.attrs["mean_normal_force"] = mean_fn
    return table


def plot_imbalance(net: Network, table: pd.DataFrame, path: str | os.PathLike[str] | None = None,
                   title: str | None = None) -> Any:
    """Map of the per-grain imbalance over a 2D packing: force (left) and torque (right) as disk colours.

    Returns the matplotlib Figure (drawn with the Agg canvas); writes it to ``path`` if given.
    """
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import PatchCollection
        from matplotlib.figure import Figure
        from matplotlib.patches import Circle
    except ImportError:
        raise ModelError("plots need matplotlib: pip install 'fneopt[plot]'") from None
    if net.dim != 2:
        raise ModelError("the imbalance map is drawn for 2D packings")
    fig = Figure(figsize=(11, 5))
    FigureCanvasAgg(fig)
    free = ~table["fixed"].to_numpy()
    for ax, column, label in zip(fig.subplots(1, 2), ("force", "torque"), ("|net force| / <fn>",
                                                                          "|net torque| / (R <fn>)")):
        circles = [Circle((x, y), r) for x, y, r in zip(table["x"][free], table["y"][free], table["radius"][free])]
        coll = PatchCollection(circles, cmap="viridis", edgecolor="none")
        coll.set_array(table[column].to_numpy()[free])
        ax.add_collection(coll)
        walls = [Circle((x, y), r) for x, y, r in zip(table["x"][~free], table["y"][~free], table["radius"][~free])]
        ax.add_collection(PatchCollection(walls, facecolor="lightgray", edgecolor="gray"))
        ax.set_xlim(float((table["x"] - table["radius"]).min()), float((table["x"] + table["radius"]).max()))
        ax.set_ylim(float((table["y"] - table["radius"]).min()), float((table["y"] + table["radius"]).max()))
        ax.set_aspect("equal")
        fig.colorbar(coll, ax=ax, shrink=0.8, label=label)
        ax.set_title(f"{column} imbalance: median {np.nanmedian(table[column]):.3g}, max {np.nanmax(table[column]):.3g}")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig


def imbalance_summary(net: Network, table: pd.DataFrame, mu: float | None = None) -> dict[str, Any]:
    """Median, 90th percentile and max of the per-grain figures, and the contacts outside the Coulomb cone.

    ``coulomb_violations`` counts contacts with ``|ft| > mu fn`` (``mu`` None or 0: not counted),
    ``negative_fn`` those with ``fn < 0``.
    """
    out: dict[str, Any] = {"mean_normal_force": table.attrs.get("mean_normal_force")}
    for column in ("force", "torque"):
        v = table[column].to_numpy()
        v = v[np.isfinite(v)]
        out[column] = {"median": float(np.median(v)) if v.size else 0.0,
                       "p90": float(np.quantile(v, 0.9)) if v.size else 0.0,
                       "max": float(np.max(v, initial=0.0))}
    f = net.recorded_force
    fn = np.einsum("md,md->m", f, net.normal)
    ft = np.linalg.norm(f - fn[:, None] * net.normal, axis=1)
    out["negative_fn"] = int(np.sum(fn < 0))
    out["coulomb_violations"] = int(np.sum(ft > mu * fn)) if mu else None
    return out
