"""Response of a force network ensemble to a point force: G(x, z) and the LP envelope of W.

Setup (:mod:`fneopt.scenes.response`): a lattice periodic in x with a free top surface loaded by
the pressure p (each top grain carries ``p a`` downward, ``a`` the spacing within a row), supports
below, and an extra downward point force ``f`` on the top grain at ``x = 0``. Following Ostojic
& Panja (2005, 2006):

- **W(g)**, the vertical force grain g carries: the downward (-y) component of the total force
  that g exerts on the grains directly below it (neighbours whose centre is lower). For a contact
  c with the lower grain j, ``W += -f_c,y`` (``f_c`` is the force i exerts on j); with the lower
  grain i, ``W += +f_c,y``. Horizontal contacts add nothing. Because every grain above a row is
  balanced, ``sum_x W(x, z) = W_row p a + f`` exactly at every depth (the load above the cut).
- **G(x, z)** = ``(<W(x, z)>_F - <W(x, z)>_0) / f``, averages over the flat-measure ensemble with
  and without the point force, ``F = f / (p a)``. With W in units of ``p a`` this is the issue's
  ``(<W>_F - <W>_0) / F``. Sum rule: ``sum_x G(x, z) = 1`` at every depth, for every sample.
- ``<W>_0``: the unloaded lattice is invariant under translations by ``a`` along x (periodic rows),
  so ``<W>_0 = p a`` exactly for every grain (``reference="symmetry"``, the default); or it is
  sampled too (``reference="sampled"``).
- Statistical errors: ``std(W) / sqrt(ESS)`` with the ESS of the mean from several chains
  (:func:`fneopt.sampling.diagnostics.ess_mean`); an ensemble that is a single point (the
  frictionless square lattice is isostatic) is solved exactly, error 0.
- LP envelope: W is linear in the forces, so its min and max per grain are LPs on the model,
  solved with the verified solve :func:`fneopt.solve.minimize`.

Coordinates: ``x`` (length units, 0 at the loaded grain, within one period centred on it) and
``z`` the row index below the top (0 = top row); ``depth = z dz`` in length units.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pandas as pd
import scipy.sparse as sp

from fneopt.errors import ModelError, VerificationError
from fneopt.model import ForceModel, build_model
from fneopt.network import Network
from fneopt.polytope import reduce
from fneopt.sampling.diagnostics import MixingWarning, ess_mean
from fneopt.scenes.response import response_lattice
from fneopt.solve import SolverOptions, VerifyTolerance, get_backend, minimize
from fneopt.solve.scaled import open_session

#: residual accepted on the extra (horizontal-pressure) equality rows, scaled units
EXTRA_ROW_TOL = 1e-7


def _meta(net: Network, key: str) -> Any:
    if key not in net.metadata:
        raise ModelError(f"{net.source}: not a response scene (metadata has no {key!r}); "
                         "build it with fneopt.scenes.response")
    return net.metadata[key]


def grain_rows(net: Network) -> np.ndarray:
    """Row index of every grain of ``net`` (0 = top), from the scene metadata by grain id."""
    rows = np.asarray(_meta(net, "row"), dtype=np.int64)
    return rows[net.grain_id]


def response_model(net: Network, *, mu: float | None = None) -> ForceModel:
    """The force model of a response scene, with the horizontal-pressure rows it needs.

    For lattices with horizontal bonds (``metadata["horizontal_bond_force"]`` not None), one
    equality per free row: the sum of the normal forces of that row's horizontal bonds equals
    their number times ``horizontal_bond_force`` (``p / sqrt(3)``, the isotropic lattice at
    pressure p). Without these rows the uniform compression of a periodic row is a free,
    unbounded direction. The rows are labelled ``horizontal pressure row k``.

    Raises
    ------
    ModelError
        Not a response scene, or the square lattice with ``mu >= 1`` (self-locking: unbounded).
    """
    if _meta(net, "lattice") == "square" and mu is not None and mu >= 1.0:
        raise ModelError(f"mu = {mu:g} >= 1 = tan(45 deg): on the 45-degree square lattice a contact can then carry a "
                         "purely horizontal force, a uniform horizontal compression of every row strip balances all "
                         "grains and the ensemble is unbounded (self-locking); use mu < 1")
    model = build_model(net, mu=mu)
    f_h = _meta(net, "horizontal_bond_force")
    if f_h is None:
        return model
    mnet = model.network
    rows = grain_rows(mnet)
    flat = np.abs(mnet.branch[:, 1]) <= 1e-12 * mnet.branch_length
    both_free = ~mnet.fixed[mnet.i] & ~mnet.fixed[mnet.j]
    extra, rhs, labels = [], [], []
    for k in np.unique(rows[~mnet.fixed]):
        cols = np.flatnonzero(flat & both_free & (rows[mnet.i] == k))
        if cols.size == 0:
            continue
        row = np.zeros(model.n_vars)
        row[cols] = 1.0
        extra.append(row)
        rhs.append(cols.size * float(f_h) / model.force_scale)
        labels.append(f"horizontal pressure row {k}")
    if not extra:
        return model
    A = sp.vstack([model.A_eq, sp.csr_matrix(np.array(extra))], format="csr")
    imposed = dict(model.imposed, horizontal_bond_force=float(f_h))
    return replace(model, A_eq=A, b_eq=np.concatenate([model.b_eq, rhs]), eq_labels=model.eq_labels + tuple(labels),
                   imposed=imposed)


def transmission_matrix(model: ForceModel) -> sp.csr_matrix:
    """Sparse T (N_model_grains x n_vars) with ``W = force_scale * T @ x`` (module docstring; fixed grains' rows 0).

    Sign: W is positive when a grain pushes down on the grains below it.
    """
    net = model.network
    m = net.n_contacts
    blocks = [net.normal[:, 1]]
    if model.n_tangential:
        blocks.append(net.tangent_basis()[:, 0, 1])
    data, rows, cols = [], [], []
    down = net.branch[:, 1] < -1e-12 * net.branch_length       # j below i
    up = net.branch[:, 1] > 1e-12 * net.branch_length          # i below j
    for k, fy in enumerate(blocks):
        col = np.arange(m) + k * m
        for mask, grain, sign in ((down, net.i, -1.0), (up, net.j, 1.0)):
            keep = mask & ~net.fixed[grain]
            data.append(sign * fy[keep])
            rows.append(grain[keep])
            cols.append(col[keep])
    return sp.csr_matrix((np.concatenate(data), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(net.n_grains, model.n_vars))


def _check_extra_rows(model: ForceModel, x: np.ndarray) -> None:
    extra = [k for k, lab in enumerate(model.eq_labels) if lab.startswith("horizontal pressure")]
    if not extra:
        return
    res = np.abs(model.A_eq[extra] @ np.atleast_2d(x).T - model.b_eq[extra][:, None])
    worst = float(res.max(initial=0.0))
    if worst > EXTRA_ROW_TOL * max(1.0, float(np.max(np.abs(model.b_eq[extra])))):
        raise VerificationError(f"horizontal-pressure rows violated by {worst:.3g} (scaled)")


@dataclass(frozen=True)
class WEnsemble:
    """Ensemble average of W per free grain.

    Attributes
    ----------
    grain
        Input grain ids (free grains), shape (G,).
    mean, error
        ``<W>`` and its one-sigma statistical error, force units.
    ess
        ESS of the mean per grain (inf where W is constant or the ensemble is a point).
    samples
        Draws used (0 for an exact single-point ensemble).
    exact
        True when the ensemble is a single force network (polytope of dimension 0).
    dimension
        Dimension of the force polytope.
    row_deviation
        Largest ``|sum_row W - (row load)| / max(f, p a)`` over rows and draws: the sum rule per sample.
    seconds
        Wall time.
    """

    grain: np.ndarray
    mean: np.ndarray
    error: np.ndarray
    ess: np.ndarray
    samples: int
    exact: bool
    dimension: int
    row_deviation: float
    seconds: float


def _row_deviation(net_in: Network, model: ForceModel, w: np.ndarray, grains: np.ndarray) -> float:
    rows = grain_rows(model.network)[grains]
    p_a = float(_meta(net_in, "pressure")) * float(_meta(net_in, "spacing"))
    f = float(_meta(net_in, "force"))
    expected = int(_meta(net_in, "width")) * p_a + f
    worst = 0.0
    for k in np.unique(rows):
        s = w[:, rows == k].sum(axis=1)
        worst = max(worst, float(np.max(np.abs(s - expected))))
    return worst / max(f, p_a)


def sample_w(model: ForceModel, n_samples: int, *, seed: int | np.random.Generator, chains: int = 4,
             thin: int | None = None, solver: str = "highs") -> WEnsemble:
    """``<W>`` per free grain over the flat-measure ensemble of a response model (module docstring).

    Parameters
    ----------
    model
        From :func:`response_model`.
    n_samples
        Draws over all chains.
    seed
        Integer seed or Generator (explicit: runs are reproducible).
    chains, thin
        Hit-and-run chains (for the errors) and steps per draw (default: the dimension).
    solver
        For the affine hull, the centre and the single-point case.
    """
    from fneopt.sampling.sampler import sample

    start = time.perf_counter()
    T = transmission_matrix(model)
    net = model.network
    grains = np.flatnonzero(~net.fixed)
    poly = reduce(model, solver)
    if poly.dim == 0:
        x = poly.x0[None, :]
        res = model.verify(x[0])
        if res.max > 1e-9:
            raise VerificationError(f"the single force network has residuals {res.as_dict()}")
        _check_extra_rows(model, x)
        w = (model.force_scale * (T @ x[0]))[grains]
        return WEnsemble(net.grain_id[grains], w, np.zeros_like(w), np.full(w.shape, np.inf), 0, True, 0,
                         _row_deviation(model.network, model, w[None, :], grains), time.perf_counter() - start)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", MixingWarning)   # the errors below come from the ESS anyway
        result = sample(model, n_samples, seed=seed, chains=chains, thin=thin, solver=solver, reduced=poly)
    _check_extra_rows(model, result.x)
    draws = result.draws()                                         # (chains, draws, n_vars)
    w = model.force_scale * np.einsum("gv,cdv->cdg", T[grains].toarray(), draws)
    flat = w.reshape(-1, len(grains))
    mean = flat.mean(axis=0)
    ess = ess_mean(w)
    std = flat.std(axis=0, ddof=1)
    error = np.where(np.isfinite(ess), std / np.sqrt(np.where(np.isfinite(ess), ess, 1.0)), 0.0)
    ess = np.where(np.isfinite(ess), ess, np.inf)
    return WEnsemble(net.grain_id[grains], mean, error, ess, int(flat.shape[0]), False, poly.dim,
                     _row_deviation(model.network, model, flat, grains), time.perf_counter() - start)


def w_envelope(model: ForceModel, *, solver: str = "highs", options: SolverOptions | None = None) -> pd.DataFrame:
    """Min and max of W for every free grain: two verified LPs each (``fneopt.solve.minimize``).

    Returns
    -------
    DataFrame
        Columns ``grain`` (input id), ``w_min``, ``w_max`` (force units).
    """
    T = transmission_matrix(model)
    net = model.network
    backend = get_backend(solver, model)
    # small friction: solved in ft / mu, verified in the model's units (a HiGHS vertex at mu = 1e-3 broke
    # |ft| <= mu fn by 1.5e-5 mu <f> unscaled: the simplex's feasibility tolerance against a slab mu fn wide)
    session = open_session(backend, model, options or SolverOptions())
    tol = VerifyTolerance(backend.default_verify, backend.default_verify)
    out = []
    for g in np.flatnonzero(~net.fixed):
        c = np.asarray(T[g].toarray()).ravel()
        lo = minimize(session, c, tol)
        hi = minimize(session, -c, tol)
        if lo.x is None or hi.x is None:
            raise ModelError(f"W of grain {net.grain_id[g]} is unbounded: the ensemble is not bounded")
        _check_extra_rows(model, lo.x)
        _check_extra_rows(model, hi.x)
        out.append((int(net.grain_id[g]), model.force_scale * lo.objective, -model.force_scale * hi.objective))
    return pd.DataFrame(out, columns=["grain", "w_min", "w_max"])


@dataclass(frozen=True, eq=False)
class ResponseResult:
    """G(x, z) of one lattice, mu and F.

    Attributes
    ----------
    table
        One row per free grain: ``grain, z, depth, x, w0, w0_err, w, w_err, G, G_err`` and, with
        the envelope, ``w_min, w_max, G_min, G_max`` (``(w_min - w0) / f``, ...). Force units for W.
    conservation
        One row per depth z: ``sum_G`` (sum over x of G), ``sum_G_err`` (errors added in
        quadrature, an upper bound: W of one row are anti-correlated), ``sample_deviation``
        (largest per-draw deviation of the row sum from the load above, relative to f).
    lattice, mu, F, force, pressure, spacing
        Parameters: ``F = f / (p a)``.
    loaded, reference
        The ensembles with the point force and (``reference="sampled"``) without it.
    """

    table: pd.DataFrame
    conservation: pd.DataFrame
    lattice: str
    mu: float
    F: float
    force: float
    pressure: float
    spacing: float
    loaded: WEnsemble
    reference: WEnsemble | None

    def at_depth(self, z: int) -> pd.DataFrame:
        """Rows of :attr:`table` at depth z, sorted by x."""
        return self.table[self.table["z"] == z].sort_values("x").reset_index(drop=True)


def point_response(
    lattice: str,
    width: int,
    height: int,
    *,
    F: float,
    mu: float | None = None,
    pressure: float = 1.0,
    n_samples: int = 4000,
    seed: int = 0,
    chains: int = 4,
    thin: int | None = None,
    reference: str = "symmetry",
    envelope: bool = True,
    solver: str = "highs",
) -> ResponseResult:
    """G(x, z) for a point force ``f = F p a`` on the top grain at x = 0 (module docstring).

    Parameters
    ----------
    lattice, width, height
        The scene (:func:`fneopt.scenes.response.response_lattice`).
    F
        Point force over the load of one top grain, > 0.
    mu
        Friction coefficient (None or 0: frictionless).
    pressure
        Top pressure p (force per unit length).
    n_samples, seed, chains, thin
        Sampling (the unloaded run, if any, uses ``seed + 1``).
    reference
        ``symmetry`` (``<W>_0 = p a``, exact by translation invariance) or ``sampled``.
    envelope
        Also compute the LP min/max of W per grain under the load.
    solver
        Backend for the hull, single points and the envelope.

    Returns
    -------
    ResponseResult
        G(x, z) per free grain with errors, the sum-rule check and (``envelope``) the LP envelope.
    """
    if not np.isfinite(F) or F <= 0:
        raise ModelError(f"F = f / (p a) must be finite and > 0, got {F!r}")
    if reference not in ("symmetry", "sampled"):
        raise ModelError(f"reference must be 'symmetry' or 'sampled', got {reference!r}")
    base = response_lattice(lattice, width, height, pressure=pressure)
    a = float(base.metadata["spacing"])
    f = float(F) * pressure * a
    loaded_net = response_lattice(lattice, width, height, pressure=pressure, force=f)
    model = response_model(loaded_net, mu=mu)
    loaded = sample_w(model, n_samples, seed=seed, chains=chains, thin=thin, solver=solver)
    ref = None
    if reference == "sampled":
        ref = sample_w(response_model(base, mu=mu), n_samples, seed=seed + 1, chains=chains, thin=thin, solver=solver)
        if not np.array_equal(ref.grain, loaded.grain):
            raise ModelError("loaded and unloaded lattices have different free grains")
        w0, w0_err = ref.mean, ref.error
    else:
        w0, w0_err = np.full(loaded.mean.shape, pressure * a), np.zeros(loaded.mean.shape)
    rows = np.asarray(loaded_net.metadata["row"])[loaded.grain]
    period = float(loaded_net.metadata["period"])
    x = loaded_net.position[loaded.grain, 0]
    x = x - period * np.round(x / period)
    table = pd.DataFrame({
        "grain": loaded.grain, "z": rows, "depth": rows * float(loaded_net.metadata["layer"]), "x": x,
        "w0": w0, "w0_err": w0_err, "w": loaded.mean, "w_err": loaded.error,
        "G": (loaded.mean - w0) / f, "G_err": np.hypot(loaded.error, w0_err) / f,
    })
    if envelope:
        env = w_envelope(model, solver=solver).set_index("grain").loc[loaded.grain]
        table["w_min"] = env["w_min"].to_numpy()
        table["w_max"] = env["w_max"].to_numpy()
        table["G_min"] = (table["w_min"] - table["w0"]) / f
        table["G_max"] = (table["w_max"] - table["w0"]) / f
    cons = table.groupby("z").agg(sum_G=("G", "sum"), sum_G_err=("G_err", lambda e: float(np.sqrt(np.sum(e ** 2)))))
    cons = cons.reset_index()
    cons["sample_deviation"] = loaded.row_deviation * max(f, pressure * a) / f
    return ResponseResult(table.sort_values(["z", "x"]).reset_index(drop=True), cons, lattice,
                          float(mu or 0.0), float(F), f, float(pressure), a, loaded, ref)
