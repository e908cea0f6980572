"""Sampler designs from dimension ~100 to ~1500: effective samples per second of the whole process, against peers.

Every fneopt design runs as a user runs it, ``fneopt sample NET --ess E --time-limit B --stats-only --json``
in its own process (start-up, hull, centre, rounding, sampling, diagnostics and output all counted),
with its wall time and peak resident memory (``ru_maxrss``). Designs:

- ``default``: no ``--method`` or ``--rounding``: the billiard walk with rounding while sampling;
- ``local``: coordinate hit-and-run along a sparse basis of local self-stress states, overrelaxed;
- ``dense-*``: hit-and-run along an orthonormal basis of the hull, ``--rounding none`` / ``dikin`` / ``covariance``.

Per design: the condition number of the set in hull coordinates (``condition_w`` of the rounding,
when there is one), set-up seconds (hull, centre, rounding or adapting phases), ns per chain step
(a hit-and-run chord, or a whole billiard trajectory), steps per effective sample (all chains' kept
steps over the smallest bulk ESS, and over the smallest folded ESS, of any force component), min
ESS (the smaller of bulk and folded), max R-hat, ESS/s of the whole process and peak memory. Peers,
on fneopt's dense reduced polytope ``G w <= h`` from the Chebyshev centre, get the wall time of
fneopt's default run (at least ``--peer-min-seconds``; ``benchmarks/peers.py``): hopsy's coordinate
hit-and-run (``hopsy.round`` only up to ``--round-max-dim``: PolyRound took 240 s at dimension 98
here), hopsy's billiard walk, an MMCS-style sampler built on hopsy's billiard walk (rounding while
sampling), and polytopewalk's Dikin walk, all scored by the same bulk and folded ESS. The ratio lines
compare ESS/s measured in the same run.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/sampler_high_dim.py [--budget 600] [--ess 200]
        [--cases lmp1000-mu0.3,jam1000,...] [--designs default,local,...] [--no-peers]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKINGS = ROOT / "studies" / "results" / "eta_vs_mu" / "packings"

#: case name -> (description, network source, model options for the CLI)
CASES = {
    "lmp1000-mu1": ("LAMMPS 2D N=1000, mu=1", PACKINGS / "d2-n1000-p0.04-mu1-s1.json",
                    ["--mu", "1", "--stress", "balanced"]),
    "lmp1000-mu0.1": ("LAMMPS 2D N=1000, mu=0.1", PACKINGS / "d2-n1000-p0.04-mu0.1-s1.json",
                      ["--mu", "0.1", "--stress", "balanced"]),
    "jam692": ("jammed 2D N=692, mu=0.3", ("scene", "--n", "692", "--pressure", "1e-2", "--seed", "1"),
               ["--mu", "0.3", "--pressure", "1e-2"]),
    "jam1000": ("jammed 2D N=1000, mu=0.3", ("scene", "--n", "1000", "--pressure", "1e-2", "--seed", "1"),
                ["--mu", "0.3", "--pressure", "1e-2"]),
    "lmp1000-mu0.3": ("LAMMPS 2D N=1000, mu=0.3", PACKINGS / "d2-n1000-p0.04-mu0.3-s1.json",
                      ["--mu", "0.3", "--stress", "balanced"]),
    "lmp1000-mu0.01": ("LAMMPS 2D N=1000, mu=0.01", PACKINGS / "d2-n1000-p0.04-mu0.01-s1.json",
                       ["--mu", "0.01", "--stress", "balanced"]),
    "lmp3d500-mu0.1": ("LAMMPS 3D N=500, mu=0.1", PACKINGS / "d3-n500-p0.04-mu0.1-s1.json",
                       ["--mu", "0.1", "--stress", "balanced"]),
    "jam5000": ("jammed 2D N=5000, frictionless", ("scene", "--n", "5000", "--pressure", "1e-2", "--seed", "1"),
                ["--pressure", "1e-2"]),
}
#: cases run to a different ESS target than ``--ess`` (the 5000-disk row of the sampler's targets asks for 100)
CASE_ESS = {"jam5000": 100.0}
#: design name -> extra CLI options
DESIGNS = {
    "default": [],
    "local": ["--method", "local"],
    "local-plain": ["--method", "local", "--overrelax", "0"],
    "dense-none": ["--method", "dense", "--rounding", "none"],
    "dense-dikin": ["--method", "dense", "--rounding", "dikin"],
    "dense-covariance": ["--method", "dense", "--rounding", "covariance"],
}


def network_file(source, tmp: Path, name: str) -> Path:
    """The case's network JSON: a study packing as stored, or a fresh ``fneopt scene jammed``."""
    if isinstance(source, Path):
        return source
    out = tmp / f"{name}.json"
    subprocess.run([sys.executable, "-m", "fneopt", "scene", "jammed", *source[1:], "--out", str(out)], check=True,
                   capture_output=True)
    return out


def run_design(net: Path, model_opts: list[str], design: list[str], ess: float, budget: float, seed: int,
               tmp: Path) -> dict:
    """One ``fneopt sample`` process: its JSON summary plus wall seconds and peak memory."""
    cmd = [sys.executable, "-m", "fneopt", "sample", str(net), *model_opts, *design, "--ess", str(ess),
           "--time-limit", str(budget), "--seed", str(seed), "--stats-only", "--no-progress", "--json",
           "--out", str(tmp / "s.npz")]
    with open(tmp / "s.json", "w+") as log:
        start = time.perf_counter()
        # the child's own peak memory from GNU time: a child's ru_maxrss from wait4 can count the parent's
        # pages (this process holds the peers' arrays) and read 10.8 GB for a run /usr/bin/time put at 0.57
        timed = ["/usr/bin/time", "-f", "maxrss_kib=%M", *cmd] if Path("/usr/bin/time").exists() else cmd
        with open(tmp / "s.err", "w+") as err:
            proc = subprocess.Popen(timed, stdout=log, stderr=err)
            _, status, usage = os.wait4(proc.pid, 0)
            err.seek(0)
            marks = [line for line in err.read().splitlines() if line.startswith("maxrss_kib=")]
        peak_kib = float(marks[-1].split("=")[1]) if marks else float(usage.ru_maxrss)
        wall = time.perf_counter() - start
        log.seek(0)
        text = log.read()
    if status:
        return {"error": text.strip()[-300:] or f"exit {status}", "wall": wall}
    s = json.loads(text)
    t = s["timings"]
    chains = s["chains"]
    walk = s.get("walk") or {}
    rounding = s.get("rounding") or {}
    if walk:        # billiard: the kept trajectories (the last adapting phase's included); sampling times the rest
        kept = walk["trajectories"]
        after_phases = kept - chains * s["rounding_choice"]["phases"][-1]["trajectories"]
        ns_per_step = 1e9 * t["sampling"] / after_phases if after_phases > 0 else float("nan")
    else:
        kept = chains * s["steps_per_chain"]
        all_steps = kept + chains * (s["burn_in"] + (rounding.get("pilot_steps") or 0))
        ns_per_step = 1e9 * t["sampling"] / max(all_steps, 1)
    return {"dim": s["dimension"], "wall": wall, "setup": t["reduce"] + t["centre"] + t["rounding"],
            "condition": rounding.get("condition_w", float("nan")), "ns_per_step": ns_per_step,
            "steps_per_ess_bulk": kept / max(s["min_ess_bulk"], 1e-300),
            "steps_per_ess_folded": kept / max(s["min_ess_folded"], 1e-300),
            "min_ess": s["min_ess"], "max_rhat": s["max_rhat"], "ess_per_s": s["min_ess"] / wall,
            "peak_gib": peak_kib / 2 ** 20, "residual": s["max_residual"], "status": s["status"],
            "reflections": walk.get("reflections_per_trajectory"), "local": (s.get("local_basis") or {})}


#: the peers ``--peers`` picks from (all by default)
PEERS = ("hopsy", "hopsy-round", "hopsy-billiard", "mmcs-hopsy", "polytopewalk")


def run_peers(net: Path, model_opts: list[str], seconds: float, seed: int, round_max_dim: int,
              peers: tuple[str, ...] = PEERS) -> list[dict]:
    """hopsy CHR (plain; rounded up to ``round_max_dim``), hopsy billiard, MMCS on hopsy and polytopewalk Dikin
    on the same polytope and wall time."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import argparse as _ap

    from peers import run_hopsy, run_hopsy_mmcs, run_polytopewalk

    from fneopt.center import chebyshev_center
    from fneopt.commands.common import add_model_options, load, model_from_args
    from fneopt.polytope import reduce

    parser = _ap.ArgumentParser()
    add_model_options(parser)
    args = parser.parse_args([str(net), *model_opts])
    model = model_from_args(args, load(str(net)))
    poly = reduce(model)
    if len(poly.cones):
        return [{"sampler": "peers", "note": "second-order cones: hopsy and polytopewalk sample polytopes only"}]
    centre = chebyshev_center(model, reduced=poly)
    start, radius = centre.w, centre.radius_scaled
    rows = []
    table = {"hopsy": ("hopsy", run_hopsy, {}), "hopsy-round": ("hopsy + round", run_hopsy, {"rounded": True}),
             "hopsy-billiard": ("hopsy billiard", run_hopsy, {"billiard_radius": radius}),
             "mmcs-hopsy": ("MMCS on hopsy", run_hopsy_mmcs, {"radius": radius}),
             "polytopewalk": ("polytopewalk dikin", run_polytopewalk, {"walk": "dikin"})}
    for label, fn, kw in (table[name] for name in peers):
        if kw.get("rounded") and poly.dim > round_max_dim:
            rows.append({"sampler": label, "note": f"skipped above dimension {round_max_dim}"})
            continue
        try:
            rows.append(fn(poly, start, seconds, seed, **kw))
        except Exception as exc:  # one failing peer must not stop the table
            rows.append({"sampler": label, "note": f"failed: {type(exc).__name__}: {exc}"})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--budget", type=float, default=900.0, help="--time-limit of every fneopt run (seconds)")
    ap.add_argument("--ess", type=float, default=200.0, help="ESS target (default 200)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, from {', '.join(CASES)}")
    ap.add_argument("--designs", default="default", help=f"comma-separated, from {', '.join(DESIGNS)}")
    ap.add_argument("--no-peers", action="store_true", help="fneopt designs only")
    ap.add_argument("--peers", default=",".join(PEERS),
                    help=f"comma-separated, from {', '.join(PEERS)} (mmcs-hopsy: hopsy's billiard steps took 4-100 ms "
                         "and its set-up a GLPK Chebyshev centre per phase here)")
    ap.add_argument("--round-max-dim", type=int, default=100, help="hopsy.round only up to this dimension")
    ap.add_argument("--peer-seconds", type=float, default=None,
                    help="peers' wall time when no fneopt design runs (--designs '')")
    ap.add_argument("--peer-min-seconds", type=float, default=60.0,
                    help="peers get at least this much wall time (default 60)")
    args = ap.parse_args()
    print(f"fneopt: whole process to ESS {args.ess:g} / R-hat 1.01 or --time-limit {args.budget:g} s; "
          f"peers: the wall time of fneopt's default run (at least {args.peer_min_seconds:g} s); ESS = min of bulk "
          "and folded over every force component", flush=True)
    head = (f"{'case':28s} {'dim':>5s} {'design':22s} {'cond':>8s} {'setup s':>8s} {'ns/step':>9s} "
            f"{'steps/ESS b,f':>14s} {'min ESS':>8s} {'R-hat':>6s} {'wall s':>7s} {'ESS/s':>8s} {'GiB':>5s}")
    print(head, flush=True)
    with tempfile.TemporaryDirectory() as tmpdir:
        tmp = Path(tmpdir)
        for name in args.cases.split(","):
            label, source, model_opts = CASES[name]
            net = network_file(source, tmp, name)
            results = {}
            for design in filter(None, args.designs.split(",")):
                r = run_design(net, model_opts, DESIGNS[design], CASE_ESS.get(name, args.ess), args.budget, args.seed,
                               tmp)
                results[design] = r
                if "error" in r:
                    print(f"{label:28s} {'':>5s} {design:22s} failed after {r['wall']:.0f} s: {r['error']}", flush=True)
                    continue
                print(f"{label:28s} {r['dim']:5d} {design:22s} {r['condition']:8.2g} {r['setup']:8.1f} "
                      f"{r['ns_per_step']:9.3g} {r['steps_per_ess_bulk']:6.3g},{r['steps_per_ess_folded']:<7.3g} "
                      f"{r['min_ess']:8.1f} {r['max_rhat']:6.3f} {r['wall']:7.1f} {r['ess_per_s']:8.3f} "
                      f"{r['peak_gib']:5.2f}  {r['status']}"
                      + (f", {r['reflections']:.0f} reflections/trajectory" if r["reflections"] else ""), flush=True)
                if r["local"]:
                    b = r["local"]
                    print(f"{'':28s} {'':5s}   local basis: {b['local']} local states + {b['remainder']} remainder, "
                          f"mean support {b['mean_support']:.0f}, condition {b['condition']:.3g}, "
                          f"{b['seconds']:.1f} s", flush=True)
            ok = {d: r for d, r in results.items() if "error" not in r}
            if args.no_peers or not (ok or args.peer_seconds):
                continue
            best = "default" if "default" in ok else (max(ok, key=lambda d: ok[d]["ess_per_s"]) if ok else None)
            seconds = max(ok[best]["wall"], args.peer_min_seconds) if ok else args.peer_seconds
            for p in run_peers(net, model_opts, seconds, args.seed, args.round_max_dim,
                               tuple(filter(None, args.peers.split(",")))):
                if "note" in p and "min_ess" not in p:
                    print(f"{label:28s} {'':>5s} {p['sampler']:22s} {p['note']}", flush=True)
                    continue
                line = (f"{label:28s} {p['dim']:5d} {p['sampler']:22s} {'':>8s} {p['setup_s']:8.1f} "
                        f"{p['ns_per_step']:9.3g} {'':>14s} {p['min_ess']:8.1f} {p['max_rhat']:6.3f} "
                        f"{p['setup_s'] + p['seconds']:7.1f} {p['ess_per_s']:8.3f}")
                if best is not None:
                    ratio = ok[best]["ess_per_s"] / p["ess_per_s"] if p["ess_per_s"] > 0 else float("inf")
                    line += f"        fneopt {best} / this: {ratio:.1f}x"
                print(line + (f"  ({p['note']})" if "note" in p else ""), flush=True)


if __name__ == "__main__":
    main()
