"""``fneopt sample NETWORK (--n N | --ess E) --seed S [--mu MU] [--chains C] [--thin T] --out samples.npz``.

Output sized for the job. By default the npz holds ``fn`` (n_samples x M, normal forces of the M
load-bearing contacts, float32 unless ``--float64``), ``contact`` (their input ids: column k of
``fn`` is contact ``contact[k]``; contacts pruned as rattlers carry no force and are left out),
``ft`` (n_samples x M x (d-1), frictional only), ``chain`` (chain id per row; rows of each chain in
draw order, chains one after the other), per-contact diagnostics ``ess_fn`` / ``rhat_fn`` (and
``ess_ft`` / ``rhat_ft``), and the scalars ``min_ess``, ``max_rhat``, ``seconds``, ``seed``,
``thin``, ``center_radius``. ``--reduced`` writes the hull coordinates ``w`` (n_samples x D) with
``x0`` and ``basis`` instead of the forces (``f = force_scale * (x0 + basis @ w)`` in the model's
variable order: fn of every load-bearing contact, then each tangential component); with the local
method the basis is sparse and stored as ``basis_data``, ``basis_indices``, ``basis_indptr``,
``basis_shape`` (``scipy.sparse.csc_matrix((data, indices, indptr), shape)``).
``--method auto|billiard|local|dense`` picks the walk (``auto``, the default: the billiard walk with
rounding while sampling wherever its Gram matrix fits; ``local``: coordinate hit-and-run along a
sparse basis of local self-stress states, ``--overrelax R`` its overrelaxation cycle; ``dense``:
hit-and-run on an orthonormal hull basis with ``--rounding``). ``--stats-only``
writes no draws: per-contact means and standard deviations (``fn_mean``, ``fn_std``, ...), the
P(f) histogram of ``fn / <fn>`` (``pf_edges``, ``pf_density``, ``pf_error``) and the diagnostics.
``--ess E`` runs until every force component has bulk and folded ESS >= E and R-hat < 1.01. With fewer than
``MIN_DRAWS`` (8) draws per chain (``--n`` below 8 times ``--chains``) the draws are written but the
ESS and R-hat are unavailable: NaN in the npz, ``null`` in the JSON (with the reason in
``null_reasons``), ``status`` ``not_mixed`` and a warning saying why.
A progress bar goes to stderr when it is a terminal (``--progress`` / ``--no-progress``).
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np
import scipy.sparse as sp

from fneopt.commands.common import (
    add_model_options,
    load,
    model_from_args,
    nonnegative_int,
    positive_float,
    positive_int,
    print_json,
    wall_load_lines,
    wall_load_report,
)
from fneopt.errors import ModelError


def cmd_sample(args: argparse.Namespace) -> int:
    import sys
    import time

    from threadpoolctl import threadpool_limits

    from fneopt.sampling.diagnostics import MIN_DRAWS, MixingWarning
    from fneopt.sampling.sampler import sample

    t_start = time.perf_counter()
    if not str(args.out).endswith(".npz"):
        raise ModelError(f"--out must name a .npz file, got {args.out!r}")
    if args.n is None and args.ess is None:
        raise ModelError("give --n (number of samples) or --ess (effective samples to reach)")
    if args.ess is None and (args.max_samples is not None or args.time_limit is not None):
        raise ModelError("--max-samples and --time-limit bound a run to --ess: give --ess, or --n alone")
    distributed = args.dask or args.scheduler is not None
    _check_distributed_options(args, distributed)
    net = load(args.network)
    model = model_from_args(args, net)
    show = (sys.stderr.isatty() if args.progress is None else args.progress) and not distributed
    bar = _ProgressBar() if show else None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", MixingWarning)
        try:
            # one BLAS thread: the sampler's own threads use the cores (two OpenBLAS threads made the
            # dense hull of a 5000-disk packing 14x slower on 2 cores)
            with threadpool_limits(limits=1, user_api="blas"):
                if distributed:
                    from fneopt.sampling.distributed import sample_on_dask

                    result = sample_on_dask(model, args.n, seed=args.seed, chains=args.chains, ess=args.ess,
                                            scheduler=args.scheduler, workers=args.workers or 2, method=args.method,
                                            solver=args.solver, time_limit=args.time_limit,
                                            max_samples=args.max_samples)
                else:
                    result = sample(model, args.n, seed=args.seed, chains=args.chains, thin=args.thin,
                                    burn_in=args.burn_in, direction=args.direction, rounding=args.rounding,
                                    method=args.method, overrelax=args.overrelax, solver=args.solver, ess=args.ess,
                                    max_samples=args.max_samples, time_limit=args.time_limit, threads=args.threads,
                                    progress=None if bar is None else bar.update)
        finally:
            if bar is not None:
                bar.close()
    diag = result.diagnostics
    mixing = [str(w.message) for w in caught if issubclass(w.category, MixingWarning)]
    reasons = {"n_solves": "the hull and the centre take a varying number of solves (not counted)"}
    if not diag.enough_draws:
        # the sampler's warning names its own argument; on the command line it is --n
        api, cli = diag.unavailable_reason("n_samples"), diag.unavailable_reason("--n")
        mixing = [cli if text == api else text for text in mixing]
        reasons.update(dict.fromkeys(("min_ess", "max_rhat", "ess_per_second"), cli))
    t_out = time.perf_counter()
    arrays = _arrays(args, model, result)
    summary = result.summary()
    arrays.update(min_ess=np.float64(diag.min_ess), max_rhat=np.float64(diag.max_rhat),
                  seconds=np.float64(result.seconds), seed=np.int64(args.seed), thin=np.int64(result.thin),
                  center_radius=np.float64(summary.get("center_radius", np.nan)))
    from fneopt.io import atomic_open

    # uncompressed: float draws hardly compress and zlib costs seconds; atomic: a failed write keeps the old file
    with atomic_open(args.out) as fh:
        np.savez(fh, **arrays)
    summary["timings"]["output"] = time.perf_counter() - t_out
    summary["timings"]["process"] = time.perf_counter() - t_start
    m = model.n_contacts
    rows = result.w.shape[0]
    summary.update(out=args.out, mixed=diag.enough_draws and not mixing, warnings=mixing)
    if args.json:
        violations = summary.pop("max_violation")
        print_json({"status": "ok" if summary["mixed"] else "not_mixed", "message": "; ".join(mixing),
                    "n_solves": None, "samples": summary.pop("rows"), **summary, "residuals": violations,
                    "max_residual": max(violations.values(), default=0.0), "wall_loads": wall_load_report(model),
                    "max_imbalance": model.imposed.get("max_imbalance")}, reasons)
    else:
        print(f"{net.source}: {rows} samples of {m} load-bearing contacts ({result.n_chains} chains, "
              f"thin {result.thin}, dimension {result.poly.dim}) in {result.seconds:.2f} s")
        if diag.enough_draws:
            print(f"  min ESS {diag.min_ess:.1f} (bulk {diag.min_ess_bulk:.1f}, folded {diag.min_ess_folded:.1f}), "
                  f"max R-hat {diag.max_rhat:.4f}, {result.method} walk, "
                  f"{summary['ess_per_second']:.1f} ESS/s; wrote {args.out}")
        else:
            print(f"  ESS and R-hat not available (fewer than {MIN_DRAWS} draws per chain); wrote {args.out}")
        for text in mixing:
            print(f"  warning: {text}")
        for line in wall_load_lines(model):
            print(line)
    return 0


def _check_distributed_options(args: argparse.Namespace, distributed: bool) -> None:
    """Refuse, in one line, options that do not reach the chosen path (Dask tasks or one process)."""
    if not distributed:
        if args.workers is not None:
            raise ModelError("--workers sets the worker processes of --dask: give --dask (or --scheduler), or "
                             "--threads for the sampler's threads in this process")
        return
    if args.dask and args.scheduler is not None:
        raise ModelError("give --dask (a local cluster) or --scheduler ADDRESS, not both")
    given = [name for name, value, default in (("--threads", args.threads, None), ("--thin", args.thin, None),
                                               ("--burn-in", args.burn_in, None), ("--overrelax", args.overrelax, None),
                                               ("--direction", args.direction, "coordinate"),
                                               ("--rounding", args.rounding, "auto")) if value != default]
    if given:
        raise ModelError(f"{', '.join(given)} do not apply to chains on Dask (each task runs the default walk of "
                         "its method on one thread): leave them out or run without --dask/--scheduler")


def _arrays(args: argparse.Namespace, model, result) -> dict[str, np.ndarray]:
    """The npz arrays: forces (default), hull coordinates (``--reduced``) or statistics (``--stats-only``)."""
    from fneopt.sampling.statistics import force_distribution

    m, nt = model.n_contacts, model.n_tangential
    dtype = np.float64 if args.float64 else np.float32
    ess, rhat = result.diagnostics.ess, result.diagnostics.rhat
    arrays: dict[str, np.ndarray] = {"contact": np.asarray(model.network.contact_id, dtype=np.int64),
                                     "ess_fn": ess[:m], "rhat_fn": rhat[:m]}
    if nt:
        arrays.update(ess_ft=ess[m:(nt + 1) * m].reshape(nt, m).T.copy(),
                      rhat_ft=rhat[m:(nt + 1) * m].reshape(nt, m).T.copy())
    if args.reduced:
        poly = result.poly
        arrays.update(w=result.w.astype(dtype, copy=False), x0=poly.x0, force_scale=np.float64(model.force_scale),
                      chain=result.chain)
        if sp.issparse(poly.basis):
            # the local basis as CSC arrays: scipy.sparse.csc_matrix((data, indices, indptr), shape)
            B = sp.csc_matrix(poly.basis)
            arrays.update(basis_data=B.data, basis_indices=B.indices, basis_indptr=B.indptr,
                          basis_shape=np.asarray(B.shape, dtype=np.int64))
        else:
            arrays["basis"] = poly.basis
        return arrays
    fn, ft = result.load_bearing_forces(np.float64 if args.stats_only else dtype)
    if not args.stats_only:
        arrays.update(fn=fn, chain=result.chain)
        if ft is not None:
            arrays["ft"] = ft
        return arrays
    arrays.update(fn_mean=fn.mean(axis=0), fn_std=_std(fn), rows=np.int64(fn.shape[0]))
    if ft is not None:
        arrays.update(ft_mean=ft.mean(axis=0), ft_std=_std(ft))
    live = np.flatnonzero(fn.max(axis=0) > 0)
    if live.size:
        hist = force_distribution(fn, result.chain, contacts=live)
        arrays.update(pf_edges=hist.edges, pf_density=hist.density, pf_error=hist.error,
                      pf_scale=np.float64(hist.scale))
    return arrays


def _std(values: np.ndarray) -> np.ndarray:
    """Sample standard deviation over the rows (axis 0); NaN, without a warning, from a single row."""
    if values.shape[0] < 2:
        return np.full(values.shape[1:], np.nan)
    return values.std(axis=0, ddof=1)


class _ProgressBar:
    """A one-line progress bar on stderr (tqdm when installed)."""

    def __init__(self) -> None:
        try:
            from tqdm import tqdm
            self._bar = tqdm(total=1000, unit="", bar_format="{l_bar}{bar}| {elapsed} {postfix}", leave=False)
        except ImportError:  # pragma: no cover - tqdm is a dependency of dask
            self._bar = None

    def update(self, fraction: float, text: str) -> None:
        import sys

        if self._bar is None:
            print(f"\r{100 * fraction:5.1f}% {text}", end="", file=sys.stderr, flush=True)
            return
        self._bar.n = int(1000 * min(max(fraction, 0.0), 1.0))
        self._bar.set_postfix_str(text, refresh=False)
        self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def register(subparsers) -> None:
    p = subparsers.add_parser("sample", help="uniform (flat-measure) samples of the force polytope by hit-and-run")
    add_model_options(p)
    p.add_argument("--n", type=positive_int, default=None,
                   help="number of samples (rows), over all chains (or use --ess)")
    p.add_argument("--ess", type=positive_float, default=None,
                   help="run until every force component has bulk and folded ESS >= this and R-hat < 1.01")
    p.add_argument("--max-samples", type=positive_int, default=None,
                   help="with --ess: cap on the draws walked (default 2e6 at the starting thinning)")
    p.add_argument("--time-limit", type=positive_float, default=None,
                   help="with --ess: start no new round after this many seconds (reports what was reached)")
    p.add_argument("--seed", type=nonnegative_int, required=True, help="random seed")
    p.add_argument("--chains", type=positive_int, default=4, help="independent chains (run as one batch)")
    p.add_argument("--thin", type=positive_int, default=None,
                   help="steps per sample (default: one billiard trajectory; hit-and-run: the dimension)")
    p.add_argument("--burn-in", type=nonnegative_int, default=None, help="steps per chain discarded first")
    p.add_argument("--direction", choices=["coordinate", "random"], default="coordinate")
    p.add_argument("--rounding", choices=["auto", "dikin", "covariance", "none"], default="auto",
                   help="dense hit-and-run: auto is dikin unless its predicted cost exceeds half the run (the "
                        "billiard walk rounds while it samples; dikin/covariance select --method dense)")
    p.add_argument("--method", choices=["auto", "billiard", "local", "dense"], default="auto",
                   help="billiard: billiard walk with rounding while sampling; local: coordinate steps along a "
                        "sparse basis of local self-stress states; dense: hit-and-run on an orthonormal hull basis "
                        "with --rounding; auto: billiard where its Gram matrix fits (4 GB), else local from 1000 "
                        "force variables on, else dense")
    p.add_argument("--overrelax", type=nonnegative_int, default=None,
                   help="local method: sweeps per overrelaxation cycle (all but the last reflect about the chord "
                        "midpoint; default 16, 0 = plain hit-and-run)")
    p.add_argument("--threads", type=positive_int, default=None, help="sampler threads (default: the cores available)")
    p.add_argument("--dask", action="store_true", help="run the chains as tasks on a local dask cluster of --workers processes")
    p.add_argument("--scheduler", default=None, help="run the chains as tasks on the dask.distributed scheduler at this address")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="with --dask: worker processes, and tasks sharing the chains (default 2)")
    p.add_argument("--float64", action="store_true", help="write forces in float64 (default float32)")
    out_kind = p.add_mutually_exclusive_group()
    out_kind.add_argument("--reduced", action="store_true",
                          help="write the hull coordinates w with x0 and the basis instead of the forces")
    out_kind.add_argument("--stats-only", action="store_true",
                          help="write means, standard deviations, P(f) and diagnostics, no draws")
    prog = p.add_mutually_exclusive_group()
    prog.add_argument("--progress", dest="progress", action="store_true", default=None, help="show a progress bar")
    prog.add_argument("--no-progress", dest="progress", action="store_false")
    p.add_argument("--out", required=True, help="output .npz")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_sample)
