"""The bounds table: one row per (contact, component), its certified intervals, eta and status.

Conventions (force units): ``min`` and ``max`` are attained by verified force networks; the exact
min lies in ``[min_lower, min]``, the exact max in ``[max, max_upper]``; ``width`` is the wider of
the two intervals. eta is computed from ``min`` and ``max`` and its certified interval
``[eta_lower, eta_upper]`` from the four ends (it contains the eta of the exact bounds).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from fneopt.errors import ModelError
from fneopt.model import ForceModel

#: columns of the table (after the index ``contact``, ``component``), in the order of ``bounds.csv``
COLUMNS = ("i", "j", "min", "max", "eta", "min_lower", "max_upper", "width", "eta_lower", "eta_upper", "status",
           "path_min", "path_max")
#: midranges at most this fraction of the mean normal force give an undefined (NaN) eta
ETA_FLOOR = 1e-9
NORMALISATIONS = ("auto", "midrange", "mean-normal")


def check_normalisation(normalisation: str | float) -> str | float:
    """``auto``, ``midrange``, ``mean-normal`` or a positive scale (force units).

    Raises
    ------
    ModelError
        Anything else.
    """
    if isinstance(normalisation, str) and normalisation in NORMALISATIONS:
        return normalisation
    try:
        value = float(normalisation)
    except (TypeError, ValueError):
        raise ModelError(f"normalisation must be 'auto', 'midrange', 'mean-normal' or a positive number, "
                         f"got {normalisation!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise ModelError(f"an eta scale must be a positive number, got {value}")
    return value


def bounds_table(model: ForceModel, names: tuple[str, ...], rows: np.ndarray, ends: dict[str, np.ndarray],
                 paths: dict[str, np.ndarray], error: float, rattlers: np.ndarray | None) -> pd.DataFrame:
    """The table of model ``rows`` and components ``names``, with a zero row per listed rattler.

    Parameters
    ----------
    ends
        Per variable (scaled): ``min_lower``, ``min``, ``max``, ``max_upper``.
    paths
        Per variable: ``min`` and ``max``, the label of the path behind each bound.
    error
        Certified error per bound (force units): a row is ``certified`` when its width is at most it.
    rattlers
        Input ids of pruned contacts to list (None: every one).
    """
    net, scale = model.network, model.force_scale
    frames = []
    for comp in names:
        cols = model.columns(comp)[rows]
        frame = {"contact": net.contact_id[rows], "component": comp,
                 "i": net.grain_id[net.i[rows]], "j": net.grain_id[net.j[rows]]}
        frame |= {key: ends[key][cols] * scale for key in ("min", "max", "min_lower", "max_upper")}
        frame |= {"path_min": paths["min"][cols], "path_max": paths["max"][cols]}
        frames.append(pd.DataFrame(frame))
    table = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=["contact", "component"])
    with np.errstate(invalid="ignore"):
        width = np.maximum(table["max_upper"] - table["max"], table["min"] - table["min_lower"]).to_numpy(float)
    unbounded = ~np.isfinite(table[["min", "max"]].to_numpy(float)).all(axis=1) if len(table) else np.zeros(0, bool)
    status = np.where(width <= error * (1 + 1e-9), "certified", "uncertified")  # NaN widths are never certified
    table = table.assign(width=width, status=np.where(unbounded, "unbounded", status))
    pruned = np.asarray(model.prune_report.contacts, dtype=np.int64)
    ij = np.asarray(model.prune_report.contact_grains, dtype=np.int64).reshape(-1, 2)
    if rattlers is not None:
        keep = np.isin(pruned, rattlers)
        pruned, ij = pruned[keep], ij[keep]
    if pruned.size:
        zero = dict.fromkeys(("min", "max", "min_lower", "max_upper", "width"), 0.0)
        table = pd.concat([table] + [pd.DataFrame({"contact": pruned, "component": comp, "i": ij[:, 0], "j": ij[:, 1],
                                                   **zero, "status": "rattler", "path_min": "rattler",
                                                   "path_max": "rattler"}) for comp in names], ignore_index=True)
    order = {c: k for k, c in enumerate(model.component_names)}
    table = table.assign(_o=table["component"].map(order)).sort_values(["contact", "_o"], kind="stable")
    return table.drop(columns="_o").set_index(["contact", "component"])


def eta(minimum: np.ndarray, maximum: np.ndarray, scale: np.ndarray | float | None = None,
        floor: float = 0.0) -> np.ndarray:
    """Indeterminacy (max - min) / scale, scale = midrange (max + min) / 2 unless given.

    Entries whose scale is at most ``floor`` (or infinite bounds) are NaN.
    """
    minimum = np.asarray(minimum, dtype=float)
    maximum = np.asarray(maximum, dtype=float)
    denom = 0.5 * (maximum + minimum) if scale is None else np.broadcast_to(np.asarray(scale, dtype=float),
                                                                            minimum.shape)
    out = np.full(minimum.shape, np.nan)
    ok = np.isfinite(minimum) & np.isfinite(maximum) & (np.abs(denom) > floor)
    out[ok] = (maximum[ok] - minimum[ok]) / np.abs(denom[ok])
    return out


def add_eta(table: pd.DataFrame, normalisation: str | float) -> tuple[pd.DataFrame, dict[str, float], int, str]:
    """``table`` with ``eta``, ``eta_lower`` and ``eta_upper``; the mean per component, the undefined count, the name.

    ``midrange``: eta = (max - min) / ((max + min) / 2); ``mean-normal``: divided by the mean
    normal-force midrange; ``auto``: midrange for normal forces, mean-normal for tangential ones
    (whose midrange is ~0 by symmetry); a number: divided by it. The interval uses the certified
    ends: the numerator lies in ``[max - min, max_upper - min_lower]``, the scale in its own interval
    (an interval that reaches 0 gives ``eta_upper = inf``).
    """
    normalisation = check_normalisation(normalisation)
    live = (table["status"] != "rattler").to_numpy()
    normal = (table.index.get_level_values("component") == "n")
    lo, hi = table["min"].to_numpy(float), table["max"].to_numpy(float)
    m_lo, M_hi = table["min_lower"].to_numpy(float), table["max_upper"].to_numpy(float)
    sel = live & normal
    with np.errstate(invalid="ignore"):  # unbounded rows: inf + inf is inf, -inf + inf is NaN (said below)
        mean_normal = float(np.mean(0.5 * (lo + hi)[sel])) if sel.any() else float("nan")
    floor = ETA_FLOOR * mean_normal if np.isfinite(mean_normal) and mean_normal > 0 else 0.0
    with np.errstate(invalid="ignore", divide="ignore"):
        num_lo, num_hi = np.maximum(hi - lo, 0.0), M_hi - m_lo  # max >= min at the exact bounds too
        if sel.any():
            s_lo, s_hi = float(np.mean(0.5 * (m_lo + hi)[sel])), float(np.mean(0.5 * (lo + M_hi)[sel]))
        else:
            s_lo = s_hi = float("nan")
        # midrange: |max + min| / 2 over the certified ends, an interval that must stay clear of 0
        d_a, d_b = 0.5 * (m_lo + hi), 0.5 * (lo + M_hi)
        d_lo = np.where(d_a > floor, d_a, np.where(d_b < -floor, -d_b, 0.0))
        d_hi = np.maximum(np.abs(d_a), np.abs(d_b))
        mid = (eta(lo, hi, None, floor), num_lo / d_hi, np.where(d_lo > 0, num_hi / d_lo, np.inf))
        by_mean = (eta(lo, hi, mean_normal, floor), num_lo / s_hi, np.where(s_lo > 0, num_hi / s_lo, np.inf))
    if normalisation == "midrange":
        values, name = mid, "midrange"
    elif normalisation == "mean-normal":
        values, name = by_mean, "mean-normal"
    elif normalisation == "auto":
        values = tuple(np.where(normal, a, b) for a, b in zip(mid, by_mean))
        name = "auto (normal: midrange, tangential: mean-normal)"
    else:
        scale = float(normalisation)
        values = (eta(lo, hi, scale), num_lo / scale, num_hi / scale)
        name = f"scale={scale:g}"
    point, e_lo, e_hi = (np.where(live & np.isfinite(values[0]), v, np.nan) for v in values)
    table = table.assign(eta=point, eta_lower=e_lo, eta_upper=e_hi)
    comps = table.index.get_level_values("component")
    by = {}
    for comp in dict.fromkeys(comps):
        vals = point[(comps == comp) & live]
        by[comp] = float(np.nanmean(vals)) if np.isfinite(vals).any() else float("nan")
    undefined = int(np.sum(live & ~np.isfinite(point)))
    return table, by, undefined, name
