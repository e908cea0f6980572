"""Tails of the force distribution P(f) of the force network ensemble, by umbrella sampling.

For frictionless packings under isotropic stress, the flat-measure P(f) of one contact force is
sampled in overlapping windows over the force's whole range and stitched into log P(f)
(:func:`fneopt.sampling.umbrella.umbrella`); the tail ``P(f) ~ exp(-c f^b)`` is fitted between
``--fit-min`` and ``--fit-max`` times <f> (below the finite-size cutoff at the force's largest
value). Claim checked: van Eerd, Ellenbroek, van Hecke, Snoeijer and Vlugt, PRE 75, 060302 (2007),
found b ~ 2.0 in 2D and b ~ 1.7 in 3D (faster than exponential). Systems:

- ``triangular``: the periodic L x L triangular lattice (2D);
- ``fcc``: the periodic fcc crystal of L^3 cells (3D);
- ``jammed4d``: a jammed 4D soft-sphere packing (:func:`fneopt.scenes.jammed.jammed`); its
  contacts differ, so the one whose largest force is the most multiples of its mean is used.
  ``--z4d Z`` compresses it to the contact number ``Z`` (the pressure found by bisection in
  log p); the published 4D exponent, b = 1.4(1), is for z ~ 20.9 (van Eerd et al. 2007), and the
  claim compares with it only for a packing within :data:`LITERATURE_Z_WINDOW` of that z.

Each system is run for ``--seeds`` independent seeds; b is reported as mean +- standard error
over seeds (the fit's own error is also given). Outputs in OUT: ``pf_tails.csv`` (log P per
bin, system and seed), ``pf_tails.json`` (fits), ``pf_tails_fits.csv`` (one row per system and
seed), ``pf_tails.png`` (log P against f / <f>, and ``-log P / f^b`` against f, which is flat
where the fitted form holds) and ``claims.txt`` (b +- error per system against the literature).

Usage::

    python studies/pf_tails.py --out studies/results/pf_tails   # L = 10 (2D), L = 2 (3D), n = 128 (4D): ~10 min
    python studies/pf_tails.py --quick --out /tmp/pf_quick      # about a minute
    python studies/pf_tails.py --systems jammed4d --z4d 20.9 --out studies/results/pf_tails_4d_z21
    python studies/pf_tails.py --report-only --out OUT          # claims.txt, fits CSV and PNG from OUT/pf_tails.json
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from fneopt.errors import ModelError
from fneopt.model import build_model
from fneopt.sampling.statistics import fit_tail_arrays
from fneopt.sampling.umbrella import contact_functional, functional_range, umbrella
from fneopt.scenes import fcc, triangular
from fneopt.scenes.jammed import jammed

#: the 4D packing's pressure (in units of the stiffness) when no contact number is asked for
PRESSURE_4D = 1e-2
#: bisection of the 4D pressure: bracket (z grows with p: 14.9 at 0.1, 29.2 at 1 for n = 128) and tolerance in z
PRESSURE_BRACKET_4D = (1e-3, 1.0)
Z_TOLERANCE = 0.1


def contact_number(net) -> float:
    """Mean contacts per grain, 2 M / N (every grain counted, rattlers included)."""
    return 2.0 * net.n_contacts / net.n_grains


def jammed_at_z(n: int, dim: int, z_target: float, seed: int = 1, max_steps: int = 30):
    """A jammed packing whose contact number is within :data:`Z_TOLERANCE` of ``z_target``.

    Bisection on log p over :data:`PRESSURE_BRACKET_4D`; z(p) is a step function (one contact
    moves z by 2 / n), so the closest packing found is returned when no pressure hits the
    tolerance. Returns the network and its pressure.
    """
    lo, hi = (np.log(p) for p in PRESSURE_BRACKET_4D)
    best = None
    for _ in range(max_steps):
        p = float(np.exp(0.5 * (lo + hi)))
        net = jammed(n, dim, pressure=p, seed=seed)
        z = contact_number(net)
        if best is None or abs(z - z_target) < abs(contact_number(best[0]) - z_target):
            best = (net, p)
        if abs(z - z_target) <= Z_TOLERANCE:
            break
        lo, hi = (np.log(p), hi) if z < z_target else (lo, np.log(p))
    return best


def systems(quick: bool, which: list[str], fcc_cells: int = 2, z4d: float | None = None):
    if "triangular" in which:
        yield "triangular", 2, build_model(triangular(6 if quick else 10))
    if "fcc" in which:
        yield "fcc", 3, build_model(fcc(fcc_cells))
    if "jammed4d" in which:
        n = 64 if quick else 128
        if z4d is None:
            net = jammed(n, 4, pressure=PRESSURE_4D, seed=1)
        else:
            net, p = jammed_at_z(n, 4, z4d)
            print(f"jammed4d: pressure {p:.4g} gives z = {contact_number(net):.3f} (asked {z4d:g})", flush=True)
        yield "jammed4d", 4, build_model(net)


def widest_contact(model, candidates: int = 6) -> int:
    """A contact whose largest force is the most multiples of its mean (the longest tail to sample).

    Lattice contacts are all equivalent; in disordered packings single contacts differ, so a short
    plain sampling run ranks them by relative spread and two LPs per candidate decide.
    """
    import warnings

    from fneopt.sampling.sampler import sample

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fn = sample(model, 400, seed=0, chains=4).x[:, :model.n_contacts]
    order = np.argsort(-(fn.std(axis=0) / np.maximum(fn.mean(axis=0), 1e-300)))[:candidates]
    best, ratio = int(order[0]), -1.0
    for k in order:
        cid = int(model.network.contact_id[k])
        y_max = functional_range(model, contact_functional(model, cid))[1]
        if y_max / (fn[:, k].mean() * model.force_scale) > ratio:
            best, ratio = cid, y_max / (fn[:, k].mean() * model.force_scale)
    return best


def run_system(name: str, model, seeds: int, windows: int, draws: int, fit_min: float, fit_max: float) -> tuple[dict, list]:
    contact = int(model.network.contact_id[0]) if name in ("triangular", "fcc") else widest_contact(model)
    g = contact_functional(model, contact)
    fits, rows = [], []
    for seed in range(seeds):
        t0 = time.perf_counter()
        # stop the windows at 0.6 of the largest force: beyond it the finite-size cutoff bends log P
        y_max = functional_range(model, g)[1]
        res = umbrella(model, g, windows=windows, draws=draws, seed=seed, stop=0.6 * y_max)
        cut = min(fit_max, 0.6 * res.y_max / res.mean)
        try:
            fit = fit_tail_arrays(res.centers, res.log_density, res.log_error, fit_min, cut)
            b, b_err, c = fit.b, fit.b_error, fit.c
        except (ModelError, RuntimeError) as exc:  # too few tail points, or no convergence
            b = b_err = c = float("nan")
            print(f"  {name} seed {seed}: no tail fit ({exc})")
        fits.append({"seed": seed, "b": b, "b_fit_error": b_err, "c": c, "fit_range": [fit_min, cut],
                     "windows": len(res.windows), "seconds": time.perf_counter() - t0,
                     "min_log10_p": float(np.nanmin(res.log_density) / np.log(10))})
        rows += [(name, seed, c, lp, le) for c, lp, le in zip(res.centers, res.log_density, res.log_error)]
        print(f"  {name} seed {seed}: b = {b:.3f} +- {b_err:.3f} (fit), log10 P down to "
              f"{fits[-1]['min_log10_p']:.1f} in {len(res.windows)} windows, {fits[-1]['seconds']:.1f} s", flush=True)
    b = np.array([f["b"] for f in fits])
    b = b[np.isfinite(b)]
    summary = {"system": name, "contact": contact, "variables": int(model.n_vars),
               "z": contact_number(model.network),
               "b_mean": float(b.mean()) if b.size else float("nan"),
               "b_sem": float(b.std(ddof=1) / np.sqrt(len(b))) if len(b) > 1 else float(fits[0]["b_fit_error"]),
               "fits": fits}
    return summary, rows


def plot(rows: list, summaries: list, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    for s in summaries:
        data = np.array([(c, lp) for name, seed, c, lp, _ in rows if name == s["system"] and seed == 0])
        ax1.plot(data[:, 0], data[:, 1] / np.log(10), ".-", label=f"{s['system']} (b = {s['b_mean']:.2f})")
        ok = data[:, 0] > 0.5
        ax2.plot(data[ok, 0], -data[ok, 1] / data[ok, 0] ** s["b_mean"], ".-", label=s["system"])
    ax1.set_xlabel("f / <f>")
    ax1.set_ylabel("log10 P(f)")
    ax1.legend()
    ax2.set_xlabel("f / <f>")
    ax2.set_ylabel("-ln P(f) / f^b")
    fig.tight_layout()
    fig.savefig(path, dpi=120)


#: literature tail exponents (van Eerd et al. 2007) by dimension: b, its quoted error (0 where none is
#: quoted), and the contact number it was found at (None: any)
LITERATURE_B = {2: (2.0, 0.0, None), 3: (1.7, 0.0, None), 4: (1.4, 0.1, 20.9)}
#: a packing is compared with a z-specific literature exponent only this close to its z
LITERATURE_Z_WINDOW = 0.5
#: a fitted b "agrees" with the literature when within this many standard errors (over seeds)
AGREE_SIGMAS = 2.0
DIMENSIONS = {"triangular": 2, "fcc": 3, "jammed4d": 4}


def write_fits_csv(summaries: list, path: str) -> None:
    with open(path, "w") as fh:
        fh.write("system,dim,contact,variables,seed,b,b_fit_error,c,fit_min,fit_max,windows,min_log10_p,seconds\n")
        for s in summaries:
            for f in s["fits"]:
                fh.write(f"{s['system']},{DIMENSIONS.get(s['system'], '')},{s['contact']},{s['variables']},{f['seed']},"
                         f"{f['b']:.6g},{f['b_fit_error']:.6g},{f['c']:.6g},{f['fit_range'][0]:.4g},"
                         f"{f['fit_range'][1]:.4g},{f['windows']},{f['min_log10_p']:.4g},{f['seconds']:.4g}\n")


def claims_text(summaries: list, config: str) -> str:
    """claims.txt: fitted b +- standard error per system against van Eerd et al. 2007 (b ~ 2.0 in 2D, ~1.7 in 3D)."""
    lines = ["Claim (van Eerd, Ellenbroek, van Hecke, Snoeijer, Vlugt, PRE 75, 060302, 2007): in the force network",
             "ensemble P(f) ~ exp(-c f^b) with b ~ 2.0 in 2D, b ~ 1.7 in 3D and b = 1.4(1) in 4D at z ~ 20.9",
             "(faster than exponential).",
             f"Run: {config}; umbrella sampling {sum(f['seconds'] for s in summaries for f in s['fits']):.0f} s in all",
             f"b: mean +- standard error over seeds (fit errors per seed in pf_tails_fits.csv); agreement = within "
             f"{AGREE_SIGMAS:g} standard errors."]
    for s in summaries:
        dim = DIMENSIONS.get(s["system"])
        b, err = s["b_mean"], s["b_sem"]
        per_seed = ", ".join(f"{f['b']:.3f}" for f in s["fits"])
        fit_max = max(f["fit_range"][1] for f in s["fits"])
        z = s.get("z")
        at_z = f", z = {z:.2f}" if z is not None else ""
        head = (f"  {s['system']} ({dim}D{at_z}, {s['variables']} variables, contact {s['contact']}): b = {b:.3f} +- {err:.3f} "
                f"(seeds: {per_seed}; fit over f/<f> in [{s['fits'][0]['fit_range'][0]:g}, {fit_max:.3g}])")
        lines.append(head)
        ref, ref_err, ref_z = LITERATURE_B.get(dim, (None, 0.0, None))
        if ref is not None and ref_z is not None and (z is None or abs(z - ref_z) > LITERATURE_Z_WINDOW):
            lines.append(f"    the literature's {dim}D value (b = {ref:g}) is for z ~ {ref_z:g}, not this z: no comparison")
            ref = None
        if ref is None:
            lines.append(f"    b > 1: {'faster than exponential' if b - AGREE_SIGMAS * err > 1 else 'NOT resolved above 1'}")
        else:
            # both errors count where the literature quotes one
            both = float(np.hypot(err, ref_err))
            dev = (b - ref) / both if both > 0 else float("inf")
            verdict = "AGREES" if abs(dev) <= AGREE_SIGMAS else "DOES NOT AGREE"
            quoted = f"{ref:g} +- {ref_err:g}" if ref_err else f"~ {ref:g}"
            lines.append(f"    literature b {quoted}: {verdict} ({dev:+.1f} standard errors)")
    return "\n".join(lines) + "\n"


def report(out: str, config: str) -> None:
    """Fits CSV, claims.txt and the PNG from OUT/pf_tails.json and OUT/pf_tails.csv."""
    with open(os.path.join(out, "pf_tails.json")) as fh:
        summaries = json.load(fh)
    rows = []
    with open(os.path.join(out, "pf_tails.csv")) as fh:
        next(fh)
        for line in fh:
            name, seed, c, lp, le = line.strip().split(",")
            rows.append((name, int(seed), float(c), float(lp), float(le)))
    write_fits_csv(summaries, os.path.join(out, "pf_tails_fits.csv"))
    with open(os.path.join(out, "claims.txt"), "w") as fh:
        fh.write(claims_text(summaries, config))
    plot(rows, summaries, os.path.join(out, "pf_tails.png"))


def main() -> None:
    ap = argparse.ArgumentParser(description="P(f) tails by umbrella sampling")
    ap.add_argument("--out", default="studies/output/pf_tails")
    ap.add_argument("--quick", action="store_true", help="small systems, few windows and draws")
    ap.add_argument("--systems", default="triangular,fcc,jammed4d")
    ap.add_argument("--fcc-cells", type=int, default=2, help="fcc crystal of L^3 cubic cells, 4 L^3 grains (default 2)")
    ap.add_argument("--z4d", type=float, default=None,
                    help=f"contact number of the 4D packing (pressure by bisection; default pressure {PRESSURE_4D:g})")
    ap.add_argument("--seeds", type=int, default=None, help="independent runs per system (default 3; quick 2)")
    ap.add_argument("--windows", type=int, default=None, help="umbrella windows (default 20; quick 10)")
    ap.add_argument("--draws", type=int, default=None, help="draws per window (default 4000; quick 1000)")
    ap.add_argument("--fit-min", type=float, default=1.5, help="tail fit from this f / <f>")
    ap.add_argument("--fit-max", type=float, default=8.0, help="tail fit up to this f / <f> (and 0.6 f_max)")
    ap.add_argument("--report-only", action="store_true",
                    help="no sampling: rewrite claims.txt, pf_tails_fits.csv and the PNG from OUT/pf_tails.json")
    args = ap.parse_args()
    seeds = args.seeds or (2 if args.quick else 3)
    windows = args.windows or (10 if args.quick else 20)
    draws = args.draws or (1000 if args.quick else 4000)
    config = (f"{'quick' if args.quick else 'full'}: triangular L = {6 if args.quick else 10}, fcc L = {args.fcc_cells}, "
              f"jammed 4D n = {64 if args.quick else 128}"
              f"{f' at z = {args.z4d:g}' if args.z4d is not None else ''}; {seeds} seeds, {windows} widest windows, "
              f"{draws} draws per window; fit from f/<f> = {args.fit_min:g} to min({args.fit_max:g}, 0.6 f_max/<f>)")
    if args.report_only:
        report(args.out, config)
        return
    os.makedirs(args.out, exist_ok=True)
    start = time.perf_counter()
    summaries, rows = [], []
    for name, dim, model in systems(args.quick, args.systems.split(","), args.fcc_cells, args.z4d):
        print(f"{name} ({dim}D): {model.n_contacts} contacts", flush=True)
        s, r = run_system(name, model, seeds, windows, draws, args.fit_min, args.fit_max)
        summaries.append(s)
        rows += r
    with open(os.path.join(args.out, "pf_tails.csv"), "w") as fh:
        fh.write("system,seed,f,log_p,log_p_error\n")
        for name, seed, c, lp, le in rows:
            fh.write(f"{name},{seed},{c:.6g},{lp:.6g},{le:.6g}\n")
    with open(os.path.join(args.out, "pf_tails.json"), "w") as fh:
        json.dump(summaries, fh, indent=2)
    report(args.out, config)
    print(f"wrote {args.out}: pf_tails.csv, pf_tails.json, pf_tails_fits.csv, pf_tails.png, claims.txt "
          f"({time.perf_counter() - start:.0f} s)")
    print("\ntail exponents b (P ~ exp(-c f^b); van Eerd et al. 2007: ~2.0 in 2D, ~1.7 in 3D):")
    for s in summaries:
        print(f"  {s['system']:12s} b = {s['b_mean']:.3f} +- {s['b_sem']:.3f}")


if __name__ == "__main__":
    main()
