"""Cutting-plane LP "sandwich" against Clarabel SOCP for per-contact normal-force bounds in 3D.

For max (or min) c.x over {A_eq x = b_eq, fn >= 0, ||ft|| <= mu fn} (the exact cone model of
``lmp3d500``):

- outer LP: each cone replaced by a circumscribed k-facet pyramid (plus the model's proven
  variable box as column bounds), solved by HiGHS dual simplex in ONE Highs instance kept warm
  across rounds and objectives; contacts whose cone is violated at the LP optimum get the tangent
  cut ``(ft/|ft|) . ft <= mu fn``; re-solve warm; repeat until the certified width is below the
  target (or a round limit). Cuts stay in the LP for later objectives (they are valid for the cone).
- upper bound: weak duality. Cut rows ``G x <= 0`` hold on the SOCP set, so for their LP duals
  ``z >= 0``, ``max c.x <= max (c - G^T z).x <= fneopt.solve.duality.upper_bound(model, c - G^T z, y)``
  (the per-contact exact-cone support with the trace-row box and shift: finite whenever the box is).
- lower bound: ``Certifier.repair`` of the LP point (projection onto A x = b, then the smallest
  blend with the interior point that restores every cone; verified), optionally after a
  per-contact radial shrink + projection (``polish_primal``); the better of the two.

Baselines in the same run: a direct Clarabel SOCP per objective (certified the same way from its
multipliers and its repaired point), ``fneopt.sweep.bounds(..., components=("n",), workers=1)``
on the same contacts, and a plain circumscribed k=8 pyramid LP with no cuts.

Run: ``OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/cone_cuts.py --contacts 2 --verbose``
(K maxima and K // 2 minima on random contacts, seed 0; about 4 minutes at K = 2: each cut-loop
objective takes 13-60 s). Single-threaded throughout. Variants ``kN[aP][near][purge][sE]``
(``--variants``, see ``--help``). HiGHS tolerances 1e-10 (``--tol``): at 1e-9 the final cone
violation stalls at ~2e-9, the interior-point blend then costs ~1e-6 <f> and widths stay at 2e-6.
Warm simplex runs on minima can stall (>100 s seen): a primal run past PRIMAL_LIMIT is finished by
dual simplex, a dual run past RUN_LIMIT stops the refinement and keeps the last certified interval.

Measured (2026-12-21, 2 cores shared with another job, seed 0, K = 2 and K = 4): Clarabel 0.47 s
per objective (its own multipliers + repair: width ~1.2e-5 <f>; fneopt.sweep.bounds 0.45 s per
bound, certified 5e-7); pyramid k=8 LP without cuts 6.4 s cold, ~1.1-1.4 s warm, width ~3 <f>;
cut loop k4: 13-24 s per maximum (14-16 rounds, ~160 sliding contacts cut per round), widths
2.7e-7..6.4e-7 <f>, certificate finite; the minimum stalled (width 0.096 <f> after 20 s). k8a3:
fewer rounds (7-8) but 30-62 s per maximum.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bounds import make_case  # noqa: E402

from fneopt.solve import get_backend  # noqa: E402
from fneopt.solve.highs_backend import _new_quiet_highs  # noqa: E402
from fneopt.sweep.repair import Certifier  # noqa: E402

VERBOSE = False
#: seconds a warm primal simplex run may take before dual simplex takes over
PRIMAL_LIMIT = 10.0
#: seconds any other simplex run may take before the objective is given up (its last certified interval kept)
RUN_LIMIT = 20.0


class Stalled(RuntimeError):
    pass


@dataclass
class Answer:
    seconds: float
    lower: float  # scaled units of c.x
    upper: float
    rounds: int = 0
    cuts: int = 0
    iters: int = 0
    max_viol: float = float("nan")
    theta: float = float("nan")


class CutLP:
    """Outer polyhedral approximation of the cone model in one warm HiGHS instance."""

    def __init__(self, model, cert: Certifier, facets: int, dual_tol: float = 1e-9, near: float = 0.0,
                 max_rounds: int = 40, target: float = 1e-6, fscale: float = 1.0, cuts: bool = True,
                 arc: int = 0, purge: bool = False, shrink: float = 0.0):
        import highspy

        self.model, self.cert = model, cert
        self.m = m = model.n_contacts
        self.mu = model.mu
        self.near, self.max_rounds, self.target, self.fscale, self.use_cuts = near, max_rounds, target, fscale, cuts
        self.arc, self.purge = arc, purge
        self.primal_tol = dual_tol
        self.shrink = shrink  # added cuts enter the LP as (ft/|ft|).ft <= mu (1 - shrink) fn
        self.n_initial = m * facets
        self.n_eq = model.A_eq.shape[0]
        # cut rows: (contact, cos, sin): cos*t1 + sin*t2 - mu fn <= 0
        th = 2 * np.pi * np.arange(facets) / facets
        self.rc = np.repeat(np.arange(m), facets)
        self.rcos = np.tile(np.cos(th), m)
        self.rsin = np.tile(np.sin(th), m)
        G = self._rows(self.rc, self.rcos, self.rsin)
        A = sp.vstack([model.A_eq, G], format="csc")
        box = cert.box
        h = _new_quiet_highs()
        h.setOptionValue("threads", 1)
        h.setOptionValue("dual_feasibility_tolerance", dual_tol)
        h.setOptionValue("primal_feasibility_tolerance", dual_tol)
        lp = highspy.HighsLp()
        lp.num_col_ = model.n_vars
        lp.num_row_ = A.shape[0]
        lp.col_cost_ = np.zeros(model.n_vars)
        inf = highspy.kHighsInf
        lp.col_lower_ = np.where(np.isfinite(box.lower), box.lower, -inf)
        lp.col_upper_ = np.where(np.isfinite(box.upper), box.upper, inf)
        lp.row_lower_ = np.concatenate([model.b_eq, np.full(G.shape[0], -inf)])
        lp.row_upper_ = np.concatenate([model.b_eq, np.zeros(G.shape[0])])
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = A.indptr.astype(np.int32)
        lp.a_matrix_.index_ = A.indices.astype(np.int32)
        lp.a_matrix_.value_ = A.data.astype(float)
        h.passModel(lp)
        self.h, self.inf = h, inf
        self.solved_once = False
        self.fallbacks = 0
        self.stalls = 0

    def _rows(self, c, co, si, shrink: float = 0.0):
        m, k = self.m, len(c)
        r = np.repeat(np.arange(k), 3)
        cols = np.column_stack([m + c, 2 * m + c, c]).ravel()
        vals = np.column_stack([co, si, np.full(k, -self.mu * (1.0 - shrink))]).ravel()
        return sp.csr_matrix((vals, (r, cols)), shape=(k, self.model.n_vars))

    def add_cuts(self, c, co, si):
        G = self._rows(c, co, si, self.shrink).tocsr()
        k = G.shape[0]
        self.h.addRows(k, np.full(k, -self.inf), np.zeros(k), G.nnz, G.indptr[:-1].astype(np.int32),
                       G.indices.astype(np.int32), G.data.astype(float))
        self.rc = np.concatenate([self.rc, c])
        self.rcos = np.concatenate([self.rcos, co])
        self.rsin = np.concatenate([self.rsin, si])

    def phi(self, x):
        m = self.m
        return np.hypot(x[m:2 * m], x[2 * m:]) - self.mu * x[:m]

    def _run(self, strategy: int = 1):
        """4: primal (after a cost change the basis stays primal feasible), 1: dual (after cuts).

        A warm primal run that has not finished in PRIMAL_LIMIT seconds (seen on minima: degenerate
        stalling) is continued by dual simplex from where it stopped (counted in ``fallbacks``); a
        dual run past RUN_LIMIT seconds raises :class:`Stalled` (seen on minima: > 100 s).
        """
        h = self.h
        if self.solved_once:
            h.setOptionValue("simplex_strategy", strategy)
        # HiGHS's time_limit is checked against its run clock; set it relative to the clock's reading
        h.setOptionValue("time_limit", h.getRunTime() + (PRIMAL_LIMIT if strategy == 4 else RUN_LIMIT))
        h.run()
        iters = int(h.getInfo().simplex_iteration_count)
        if h.getModelStatus().name == "kTimeLimit" and strategy == 4:
            self.fallbacks += 1
            h.setOptionValue("simplex_strategy", 1)
            h.setOptionValue("time_limit", h.getRunTime() + RUN_LIMIT)
            h.run()
            iters += int(h.getInfo().simplex_iteration_count)
        self.solved_once = True
        st = h.getModelStatus().name
        if st == "kTimeLimit":
            self.stalls += 1
            raise Stalled(st)
        if st != "kOptimal":
            raise RuntimeError(f"HiGHS: {st}")
        return iters

    def certify(self, c, polish: int):
        sol = self.h.getSolution()
        x = np.array(sol.col_value)
        duals = -np.asarray(sol.row_dual, dtype=float)  # multipliers of max c.x
        y, z = duals[: self.n_eq], np.maximum(duals[self.n_eq:], 0.0)
        # the valid rows (mu, not the shrunken ones): max c.x <= max (c - G^T z).x over the cone set
        G = self._rows(self.rc, self.rcos, self.rsin)
        upper = float(self.cert.upper_bound(c - G.T @ z, y))
        rep = self.cert.repair(x)
        lower, theta = float(c @ rep.x), rep.theta
        if polish:
            rep2 = self.cert.repair(self.cert.polish_primal(x[None, :], polish)[0])
            if c @ rep2.x > lower:
                lower, theta = float(c @ rep2.x), rep2.theta
        return x, upper, lower, theta

    def maximize(self, c, polish: int = 1) -> Answer:
        n = self.model.n_vars
        start = time.perf_counter()
        self.h.changeColsCost(n, np.arange(n, dtype=np.int32), -np.asarray(c, dtype=float))
        try:
            iters = self._run(4)
        except Stalled:  # start this objective cold instead
            self.h.clearSolver()
            self.solved_once = False
            self.h.setOptionValue("time_limit", float("inf"))
            self.h.run()
            iters = int(self.h.getInfo().simplex_iteration_count)
        rounds = cuts = 0
        last = np.inf
        while True:
            x, upper, lower, theta = self.certify(c, polish)
            ph = self.phi(x)
            if VERBOSE:
                print(f"    round {rounds}: width {(upper - lower) / self.fscale:.2e} <f>, max violation {ph.max():.2e}, "
                      f"{self.rc.size} rows of cuts, {time.perf_counter() - start:.1f} s", file=sys.stderr, flush=True)
            if (upper - lower) <= self.target * self.fscale or rounds >= self.max_rounds or not self.use_cuts:
                break
            if ph.max() < 100 * self.primal_tol and ph.max() > 0.5 * last:
                break  # stalled: what is left is at HiGHS's primal feasibility tolerance
            last = ph.max()
            add = np.flatnonzero(ph > (self.near if self.near != 0 else 2 * self.primal_tol))
            if add.size == 0:
                break
            t1, t2 = x[self.m + add], x[2 * self.m + add]
            nrm = np.hypot(t1, t2)
            ok = nrm > 0
            add, t1, t2, nrm = add[ok], t1[ok], t2[ok], nrm[ok]
            ang = np.arctan2(t2, t1)
            cc, aa = [add], [ang]
            if self.arc:
                # the LP point sits where two cuts meet, at angular half-gap delta = arccos(mu fn / |ft|) from
                # each: cut at 2 * arc more angles spread over (-delta, delta), shrinking the gap (arc + 1)-fold
                ratio = np.clip(self.mu * x[add] / nrm, -1.0, 1.0)
                delta = np.arccos(ratio)
                wide = delta > 1e-12
                for j in range(1, self.arc + 1):
                    off = delta[wide] * j / (self.arc + 1)
                    cc += [add[wide], add[wide]]
                    aa += [ang[wide] + off, ang[wide] - off]
            add = np.concatenate(cc)
            ang = np.concatenate(aa)
            self.add_cuts(add, np.cos(ang), np.sin(ang))
            cuts += add.size
            rounds += 1
            try:
                iters += self._run(1)
            except Stalled:  # keep the last certified interval (valid bounds), stop refining
                self.h.clearSolver()  # the next objective starts cold
                self.solved_once = False
                break
        seconds = time.perf_counter() - start
        if self.purge:
            self.drop_slack_cuts(x)
        return Answer(seconds, lower, upper, rounds, cuts, iters, float(max(0.0, np.max(ph))), theta)

    def drop_slack_cuts(self, x):
        """Between objectives: delete added cuts whose row is basic (inactive) at the last optimum."""
        import highspy

        basis = self.h.getBasis()
        status = np.array([int(v) for v in basis.row_status[self.n_eq:]])
        basic = int(highspy.HighsBasisStatus.kBasic)
        drop = np.flatnonzero(status == basic)
        drop = drop[drop >= self.n_initial]
        if drop.size:
            self.h.deleteRows(drop.size, (self.n_eq + drop).astype(np.int32))
            keep = np.ones(self.rc.size, dtype=bool)
            keep[drop] = False
            self.rc, self.rcos, self.rsin = self.rc[keep], self.rcos[keep], self.rsin[keep]


def clarabel_answers(model, cert, objectives):
    session = get_backend("clarabel").open(model)
    out = []
    for c in objectives:
        start = time.perf_counter()
        o = session.minimize(-c)  # max c.x
        upper = float(cert.upper_bound(c, o.dual_eq, o.dual_ineq))
        rep = cert.repair(o.x)
        out.append(Answer(time.perf_counter() - start, float(c @ rep.x), upper, iters=o.iterations, theta=rep.theta))
    return out


def summarise(name, answers, fs, ref_seconds=None):
    t = np.array([a.seconds for a in answers])
    w = np.array([(a.upper - a.lower) / fs for a in answers])
    rounds = np.array([a.rounds for a in answers])
    cuts = np.array([a.cuts for a in answers])
    ok = np.sum(np.isfinite(w) & (w <= 1e-6))
    ratio = f"{np.mean(t) / ref_seconds:6.3f}" if ref_seconds else "   -  "
    print(f"{name:34s} {t[0]:7.3f} {np.mean(t[1:]) if len(t) > 1 else t[0]:8.3f} {np.mean(t):8.3f} {ratio} "
          f"{np.median(w):9.1e} {np.max(w):9.1e} {ok:3d}/{len(w):<3d} {np.mean(rounds):6.1f} {np.max(rounds):4d} "
          f"{np.mean(cuts):7.0f}", flush=True)
    return float(np.mean(t))


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--contacts", type=int, default=2, help="K random contacts: K maxima, K // 2 minima")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-rounds", type=int, default=40)
    p.add_argument("--skip-plain", action="store_true", help="skip the k=8 pyramid LP")
    p.add_argument("--skip-engine", action="store_true", help="skip fneopt.sweep.bounds")
    p.add_argument("--variants", default="k4,k8a3",
                   help="comma-separated kN[aP][near][purge]: N initial facets; aP 2P more cuts per violated cone "
                   "over its angular gap; near: also cut contacts within 1e-3 inside; purge: drop inactive cuts "
                   "between objectives; sE: added cuts enter the LP with mu (1 - E) (the certificate keeps mu)")
    p.add_argument("--tol", type=float, default=1e-10, help="HiGHS primal and dual feasibility tolerance")
    p.add_argument("--verbose", action="store_true", help="every cut round on stderr")
    args = p.parse_args()
    global VERBOSE
    VERBOSE = args.verbose

    t0 = time.perf_counter()
    model = make_case("lmp3d500")
    cert = Certifier(model)
    setup = time.perf_counter() - t0
    m = model.n_contacts
    fs = float(np.mean(cert.interior.x[:m]))  # <f> in scaled units (the engine's unit)
    print(f"lmp3d500: {m} contacts, {model.n_vars} variables, {model.A_eq.shape[0]} equality rows, mu = {model.mu}; "
          f"box: {cert.box.source} (finite: {cert.box.finite}); interior min slack {cert.interior.min_slack:.3g}; "
          f"setup {setup:.1f} s", flush=True)
    rng = np.random.default_rng(args.seed)
    rows = rng.choice(m, size=min(args.contacts, m), replace=False)
    ids = model.network.contact_id[rows]
    cols = model.columns("n")[rows]
    objectives = []
    for col in cols:
        c = np.zeros(model.n_vars)
        c[col] = 1.0
        objectives.append(c)
    for col in cols[: max(1, len(cols) // 2)]:
        c = np.zeros(model.n_vars)
        c[col] = -1.0  # min fn = -max(-fn)
        objectives.append(c)
    print(f"{len(cols)} maxima + {max(1, len(cols) // 2)} minima of normal forces (seed {args.seed}); widths in <f>\n")
    hdr = (f"{'design':34s} {'cold s':>7s} {'warm s':>8s} {'mean s':>8s} {'/clar':>6s} {'med w':>9s} {'max w':>9s} "
           f"{'<=1e-6':>7s} {'rounds':>6s} {'max':>4s} {'cuts':>7s}")
    print(hdr)
    print("-" * len(hdr), flush=True)

    clar = clarabel_answers(model, cert, objectives)
    t_ref = summarise("Clarabel SOCP (+cert, repair)", clar, fs)
    t_ref = float(np.mean([a.seconds for a in clar]))

    if not args.skip_plain:
        plain = CutLP(model, cert, 8, cuts=False, fscale=fs)
        pl = [plain.maximize(c, polish=0) for c in objectives]
        summarise("pyramid k=8 LP, no cuts", pl, fs, t_ref)
        del plain

    results = {}
    for v in args.variants.split(","):
        # kN[aP][near][purge]: N initial facets; aP: 2P extra cuts per violated cone spread over the
        # angular gap; near: also cut contacts within 1e-3 inside the cone; purge: drop inactive cuts
        import re

        mt = re.fullmatch(r"k(\d+)(?:a(\d+))?(near)?(purge)?(?:s([0-9.e-]+))?", v)
        if not mt:
            raise SystemExit(f"bad variant {v!r}")
        k, arc = int(mt.group(1)), int(mt.group(2) or 0)
        near = -1e-3 if mt.group(3) else 0.0
        lp = CutLP(model, cert, k, dual_tol=args.tol, near=near, max_rounds=args.max_rounds, fscale=fs, arc=arc,
                   purge=bool(mt.group(4)), shrink=float(mt.group(5) or 0.0))
        ans = [lp.maximize(c) for c in objectives]
        results[v] = ans
        summarise(f"cuts {v} (warm, cuts kept)", ans, fs, t_ref)
        if lp.fallbacks or lp.stalls:
            print(f"    ({lp.fallbacks} warm primal runs hit {PRIMAL_LIMIT:.0f} s and were finished by dual simplex; "
                  f"{lp.stalls} dual runs hit {RUN_LIMIT:.0f} s: refinement stopped, last certified interval kept)")
        del lp

    if not args.skip_engine:
        from fneopt.sweep import bounds

        start = time.perf_counter()
        res = bounds(model, error=1e-6, contacts=ids, components=("n",), workers=1, certifier=cert)
        t_eng = time.perf_counter() - start
        n_obj = len(cols) * 2
        print(f"{'fneopt.sweep.bounds (n, workers=1)':34s} total {t_eng:.2f} s for {len(cols)} contacts (max+min) = "
              f"{t_eng / n_obj:.3f} s per bound ({res.total_solves} solves {dict(res.n_solves)}, "
              f"{res.mins_proven} mins proven), status {res.status}, worst width "
              f"{res.worst_width / res.mean_force:.1e} <f>", flush=True)

    # agreement: every interval must overlap the Clarabel one
    print("\nconsistency (intervals of each design against Clarabel's, scaled / <f>):")
    for v, ans in results.items():
        gap = max(max(a.lower - b.upper, b.lower - a.upper) for a, b in zip(ans, clar)) / fs
        print(f"  {v}: largest separation {gap:.1e} (<= 0: all overlap); max final violation "
              f"{max(a.max_viol for a in ans):.1e}; max theta {max(a.theta for a in ans):.1e}; "
              f"simplex iters mean {np.mean([a.iters for a in ans]):.0f}")
    print(f"  clarabel: max theta {max(a.theta for a in clar):.1e}, iterations mean {np.mean([a.iters for a in clar]):.1f}")
    print(f"\nper-objective Clarabel {t_ref:.3f} s; 944 contacts x 2 objectives at that rate = "
          f"{2 * m * t_ref / 60:.1f} min on one core")
    for v, ans in results.items():
        t = float(np.mean([a.seconds for a in ans]))
        print(f"  {v}: {t:.3f} s per objective -> {2 * m * t / 60:.1f} min on one core, "
              f"{m * t / 60:.1f} min on 2 (if it splits)")


if __name__ == "__main__":
    main()
