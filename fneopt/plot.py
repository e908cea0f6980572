"""Figures: the force network (FNE review Fig. 1 style), the force distribution P(f) and per-contact
intervals against measured forces.

matplotlib is imported lazily (the ``plot`` extra) and figures are drawn on
:class:`matplotlib.figure.Figure` objects with the Agg canvas, never through ``pyplot``, so the
functions work headless, in threads and beside any interactive backend.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from fneopt.check import SLIDING_RTOL, at_coulomb_limit
from fneopt.errors import ModelError
from fneopt.network import Network

PathLike = str | os.PathLike[str]


def _figure(size: tuple[float, float]) -> Any:
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise ModelError("plots need matplotlib: pip install 'fneopt[plot]'") from None
    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    return fig


def _components(net: Network, forces: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    f = net.recorded_force if forces is None else np.asarray(forces, dtype=float)
    if f is None:
        raise ModelError(f"{net.source}: no forces to draw (the network has no recorded forces; pass forces=)")
    if f.shape != (net.n_contacts, net.dim):
        raise ModelError(f"forces must have shape {(net.n_contacts, net.dim)}, got {f.shape}")
    fn = np.einsum("md,md->m", f, net.normal)
    ft = f - fn[:, None] * net.normal
    return fn, np.linalg.norm(ft, axis=1)


def plot_force_network(
    net: Network,
    forces: np.ndarray | None = None,
    *,
    mu: float | None = None,
    ax: Any = None,
    max_width: float = 4.0,
    color: str = "black",
    sliding_color: str = "tab:red",
    grains: bool = True,
    title: str | None = None,
) -> Any:
    """Draw contact forces as lines between grain centres, width proportional to the normal force.

    Parameters
    ----------
    net
        The network (2D; a 3D network is drawn projected on the x-y plane).
    forces
        Force that i exerts on j per contact, shape (M, d); default ``net.recorded_force``.
    mu
        Friction coefficient: contacts at the Coulomb limit, ``|ft| >= (1 - 1e-6) mu fn``, are
        drawn in ``sliding_color``. ``None``: none are.
    ax
        A matplotlib Axes to draw into; default a new figure.
    max_width
        Line width (points) of the largest normal force; tensile (fn < 0) contacts get none.
    color, sliding_color
        Colours of the lines.
    grains
        Draw the grain outlines (thin grey circles).
    title
        Axes title.

    Returns
    -------
    matplotlib.figure.Figure
        The figure (``ax.figure`` when ``ax`` was given). Periodic cells: each contact is the
        minimum-image segment from centre i (it may cross the cell edge); the cell is outlined.
    """
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Circle, Polygon

    fn, ftn = _components(net, forces)
    if ax is None:
        fig = _figure((6.0, 6.0))
        ax = fig.add_subplot(1, 1, 1)
    start = net.position[net.i][:, :2]
    end = start + net.branch[:, :2]
    scale = float(np.max(fn, initial=0.0))
    widths = max_width * np.clip(fn, 0.0, None) / scale if scale > 0 else np.zeros(len(fn))
    sliding = at_coulomb_limit(fn, ftn, float(mu or 0.0), SLIDING_RTOL)
    colors = np.where(sliding, sliding_color, color)
    if grains:
        for p, r in zip(net.position[:, :2], net.radius):
            ax.add_patch(Circle(tuple(p), r, fill=False, lw=0.3, ec="0.7"))
    segments = np.stack([start, end], axis=1)
    ax.add_collection(LineCollection(segments, linewidths=widths, colors=list(colors), capstyle="round"))
    if net.box is not None:
        b = net.box[:2, :2]
        corners = np.array([[0, 0], b[0], b[0] + b[1], b[1]])
        ax.add_patch(Polygon(corners, closed=True, fill=False, lw=0.8, ls="--", ec="0.4"))
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xticks([])
    ax.set_yticks([])
    n_slide = int(sliding.sum())
    ax.set_title(title if title is not None else
                 f"{net.source}: {net.n_contacts} contacts" + (f", {n_slide} at the Coulomb limit" if mu else ""),
                 fontsize=9)
    return ax.figure


def plot_force_distribution(
    normal_forces: np.ndarray | Mapping[str, np.ndarray],
    *,
    ax: Any = None,
    bins: int = 30,
    title: str | None = None,
) -> Any:
    """P(f) of normal forces scaled by their mean, ``f = fn / <fn>``, on a semi-log axis.

    Parameters
    ----------
    normal_forces
        One array of normal forces, or a mapping label -> array (one curve each).
    ax
        Axes to draw into; default a new figure.
    bins
        Histogram bins between 0 and the largest scaled force.
    title
        Axes title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    series = dict(normal_forces) if isinstance(normal_forces, Mapping) else {"": normal_forces}
    if ax is None:
        fig = _figure((5.0, 4.0))
        ax = fig.add_subplot(1, 1, 1)
    for label, values in series.items():
        f = np.asarray(values, dtype=float).ravel()
        f = f[np.isfinite(f)]
        mean = float(np.mean(f)) if f.size else 0.0
        if not mean > 0:
            raise ModelError(f"P(f) needs forces with a positive mean{f' ({label})' if label else ''}")
        x = f / mean
        density, edges = np.histogram(x, bins=bins, range=(0.0, max(float(x.max()), 1e-12)), density=True)
        centres = 0.5 * (edges[1:] + edges[:-1])
        keep = density > 0
        ax.semilogy(centres[keep], density[keep], "o-", ms=3, lw=1, label=label or None)
    ax.set_xlabel("f / <f>")
    ax.set_ylabel("P(f)")
    if any(series):
        ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=9)
    return ax.figure


def plot_intervals(
    table: Any,
    measured: Mapping[int, float] | None = None,
    *,
    component: str = "n",
    ax: Any = None,
    title: str | None = None,
    label: str = "ensemble interval",
) -> Any:
    """Per-contact intervals ``[min, max]`` of one force component against the measured values.

    Contacts are sorted by their measured value (by the interval's midpoint without one); each
    interval is a vertical bar, each measured value a dot, red where it lies outside its interval.

    Parameters
    ----------
    table
        A bounds table (``fneopt bounds --out`` read back, or ``BoundsResult.table``): columns
        ``contact``, ``component``, ``min``, ``max`` (or a (contact, component) index), force units.
    measured
        Contact id -> measured value of ``component`` (force units), or None.
    component
        ``n`` (normal, compression positive), ``t``, ``t1``, ``t2``.
    ax, title, label
        Axes to draw into (default a new figure), its title, the intervals' legend label.

    Returns
    -------
    matplotlib.figure.Figure
    """
    t = table.reset_index() if "contact" not in getattr(table, "columns", ()) else table
    rows = t[(t["component"] == component) & np.isfinite(t["min"]) & np.isfinite(t["max"])]
    if rows.empty:
        raise ModelError(f"no finite intervals of component {component!r} to plot")
    contacts = rows["contact"].to_numpy(dtype=np.int64)
    lo, hi = rows["min"].to_numpy(dtype=float), rows["max"].to_numpy(dtype=float)
    values = None if measured is None else np.array([measured.get(int(c), np.nan) for c in contacts], dtype=float)
    key = 0.5 * (lo + hi) if values is None else np.where(np.isfinite(values), values, 0.5 * (lo + hi))
    order = np.argsort(key, kind="stable")
    x = np.arange(order.size)
    if ax is None:
        fig = _figure((7.0, 4.0))
        ax = fig.add_subplot(1, 1, 1)
    ax.vlines(x, lo[order], hi[order], color="0.6", lw=0.8, label=label)
    if values is not None:
        v = values[order]
        inside = (v >= lo[order]) & (v <= hi[order])
        ax.plot(x[inside], v[inside], ".", ms=2.5, color="C0", label=f"measured, inside ({int(inside.sum())})")
        out = np.isfinite(v) & ~inside
        if out.any():
            ax.plot(x[out], v[out], ".", ms=3, color="C3", label=f"measured, outside ({int(out.sum())})")
        ax.legend(fontsize=8, loc="upper left")
    ax.set_xlabel("contacts, sorted by the measured force" if values is not None else "contacts")
    ax.set_ylabel({"n": "normal force fn"}.get(component, f"tangential force f{component}"))
    if title:
        ax.set_title(title, fontsize=9)
    return ax.figure


def save_figure(fig: Any, path: PathLike, dpi: int = 150) -> None:
    """Write a figure (format from the suffix: .png, .pdf, .svg)."""
    fig.savefig(os.fspath(path), dpi=dpi, bbox_inches="tight")
