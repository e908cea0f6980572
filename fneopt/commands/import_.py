"""``fneopt import {lammps,liggghts,mercury}`` (DEM output -> network file) and ``fneopt scene-lammps``.

::

    fneopt import lammps --grains grains.dump --contacts contacts.dump --out net.json
    fneopt import liggghts --grains grains.dump --contacts pairs.dump --out net.json
    fneopt import mercury run.fstat [--data run.data] [--periodic] --out net.json
    fneopt import photoelastic --particles P --contacts C [--frame K] [--layout multiframe|perframe] --mu MU --out net.json
    fneopt scene-lammps --n 500 --dim 2 --mu 0.5 --pressure 0.1 --seed 1 --out net.json

The network file keeps the DEM's contact forces (``contacts.force``: the force that i exerts on
j) and the lever arms ``R - delta/2`` of overlapping grains.
"""

from __future__ import annotations

import argparse

from fneopt.commands.common import nonnegative_float, nonnegative_int, positive_float, positive_int
from fneopt.io.lammps import parse_column_mapping


def cmd_import(args: argparse.Namespace) -> int:
    from fneopt.io import save_network

    if args.engine == "mercury":
        from fneopt.io.dem import read_mercury

        net = read_mercury(args.fstat, args.data, periodic=args.periodic, snapshot=args.snapshot, dim=args.dim)
    else:
        grain_cols = parse_column_mapping(args.grain_columns, "--grain-columns")
        contact_cols = parse_column_mapping(args.contact_columns, "--contact-columns")
        if args.engine == "lammps":
            from fneopt.io.lammps import read_lammps as reader
        else:
            from fneopt.io.dem import read_liggghts as reader
        net = reader(args.grains, args.contacts, timestep=args.timestep, dim=args.dim, grain_columns=grain_cols,
                     contact_columns=contact_cols)
    save_network(net, args.out)
    forces = "with recorded forces" if net.recorded_force is not None else "without forces"
    print(f"wrote {args.out}: {net.n_grains} grains, {net.n_contacts} contacts ({net.dim}D, "
          f"{'periodic' if net.periodic else 'open'}, {forces}), z = {net.coordination():.4g}")
    return 0


def cmd_import_photoelastic(args: argparse.Namespace) -> int:
    from fneopt.io import save_network
    from fneopt.io.photoelastic import read_photoelastic

    net = read_photoelastic(args.particles, args.contacts, frame=args.frame, layout=args.layout,
                            particle_columns=parse_column_mapping(args.particle_columns, "--particle-columns"),
                            contact_columns=parse_column_mapping(args.contact_columns, "--contact-columns"),
                            mu=args.mu, pixel_size=args.pixel_size, walls=args.walls, force_on=args.force_on,
                            tangent_sign=args.tangent_sign)
    save_network(net, args.out)
    meta = net.metadata["photoelastic"]
    twice = sum(1 for c in meta["measurements"] if c > 1)
    print(f"wrote {args.out}: {meta['disks']} disks, {net.n_contacts} contacts ({meta['wall_contacts']} with walls, "
          f"walls {meta['walls']}; {twice} measured twice), frame {meta['frame']}, layout {meta['layout']}"
          f"{' (detected)' if args.layout == 'auto' else ''}")
    for found in meta.get("walls_found", []):
        print(f"  wall {found['wall_id']}, {found['side']} side: {found['contacts']} contacts, total normal force "
              f"{found['normal_force']:.4g}")
    check = meta.get("convention_check", {})
    if check:
        print(f"  rms imbalance / <|fn|>: force {check['force']:.3g}, torque {check['torque']:.3g}; force with the "
              f"tangential sign flipped: {check['force_flipped']:.3g}")
        if check["force_flipped"] < 0.5 * check["force"]:
            print("  note: the opposite tangential sign balances the forces much better: check --tangent-sign")
    return 0


def cmd_scene_lammps(args: argparse.Namespace) -> int:
    from fneopt.io import save_network
    from fneopt.scenes.lammps_packing import lammps_packing

    net = lammps_packing(args.n, args.dim, mu=args.mu, pressure=args.pressure, seed=args.seed, ke=args.ke,
                         timeout=args.timeout, workdir=args.workdir)
    save_network(net, args.out)
    meta = net.metadata
    print(f"wrote {args.out}: {net.n_grains} grains, {net.n_contacts} contacts, z = {net.coordination():.4g}; "
          f"phi = {meta['phi']:.4f}, P = {meta['pressure']:.4g}, {meta['cycles_run']} cycles, "
          f"LAMMPS {meta['lammps_seconds']:.1f} s")
    return 0


def _dump_options(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--grains", required=True, help="dump custom file of the grains (id, x, y, z, radius)")
    p.add_argument("--contacts", required=True, help=f"dump local file of the contacts ({what})")
    p.add_argument("--timestep", type=nonnegative_int, default=None, help="snapshot to read (default: the last)")
    p.add_argument("--dim", type=int, choices=(2, 3), default=None, help="2 or 3 (default: 2 when every z is equal)")
    p.add_argument("--grain-columns", default=None, help="map names to header columns: id=ID,radius=c_r,...")
    p.add_argument("--contact-columns", default=None, help="map names to header columns: patom1=c_a[1],...")
    p.add_argument("--out", required=True, help="output network file (.json, or a folder for the CSV pair)")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("import", help="read DEM output (LAMMPS, LIGGGHTS, MercuryDPM) or photoelastic "
                              "measurements into a network file")
    engines = p.add_subparsers(dest="engine", required=True)
    q = engines.add_parser("lammps", help="dump custom (grains) + dump local of property/local and pair/local")
    _dump_options(q, "patom1 patom2 dist force fx fy fz p1 p2 p3 p4 p10 p11 p12")
    q.set_defaults(func=cmd_import)
    q = engines.add_parser("liggghts", help="dump custom (grains) + dump local of compute pair/gran/local")
    _dump_options(q, "pos id force force_normal force_tangential delta contactPoint")
    q.set_defaults(func=cmd_import)
    q = engines.add_parser("mercury", help="MercuryDPM .fstat + .data")
    q.add_argument("fstat", help="the .fstat file")
    q.add_argument("--data", default=None, help="the .data file (default: the .fstat name with .data)")
    q.add_argument("--periodic", action="store_true", help="the .data domain is a periodic cell")
    q.add_argument("--snapshot", type=int, default=-1, help="time step index in the .fstat (default: -1, the last)")
    q.add_argument("--dim", type=int, choices=(2, 3), default=None, help="2 or 3 (default: from the .data header)")
    q.add_argument("--out", required=True, help="output network file")
    q.set_defaults(func=cmd_import)
    q = engines.add_parser("photoelastic", help="photoelastic measurements: particle list + contact list with fn, ft")
    q.add_argument("--particles", required=True, help="particle table (frame, id, x, y, radius, boundary_flag / x y r)")
    q.add_argument("--contacts", required=True, help="contact table (frame, i, j, ft, fn / i j 0 ft fn)")
    q.add_argument("--frame", type=int, default=None, help="frame to read (default: the only one)")
    q.add_argument("--layout", choices=("auto", "multiframe", "perframe"), default="auto",
                   help="auto (default): by content, commas or whitespace; multiframe: comma separated, frames, "
                        "contacts listed twice; perframe: whitespace, one frame")
    q.add_argument("--particle-columns", default=None, help="map names to columns: x=xpos,radius=3,...")
    q.add_argument("--contact-columns", default=None, help="map names to columns: fn=Fn,ft=4,...")
    q.add_argument("--mu", type=float, default=None, help="friction coefficient of the disks (kept in the file)")
    q.add_argument("--pixel-size", type=float, default=1.0, help="length units per pixel (default 1: pixels)")
    q.add_argument("--walls", choices=("fixed", "drop"), default="fixed",
                   help="fixed: wall contacts against fixed wall grains (default); drop: remove them, boundary "
                        "disks fixed")
    q.add_argument("--force-on", choices=("i", "j"), default="i",
                   help="which disk of a contact row the force acts on (default i: the fit of disk i)")
    q.add_argument("--tangent-sign", type=int, choices=(1, -1), default=1,
                   help="+1: ft > 0 turns disk i counter-clockwise (with --force-on i); -1: clockwise")
    q.add_argument("--out", required=True, help="output network file")
    q.set_defaults(func=cmd_import_photoelastic)

    p = subparsers.add_parser("scene-lammps", help="make a frictional packing with LAMMPS (needs fneopt[lammps])")
    p.add_argument("--n", type=positive_int, default=500, help="number of grains")
    p.add_argument("--dim", type=int, choices=(2, 3), default=2)
    p.add_argument("--mu", type=nonnegative_float, default=0.5, help="DEM friction coefficient")
    p.add_argument("--pressure", type=positive_float, default=0.1, help="target pressure (LAMMPS lj units, k_n = 1000)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="random seed")
    p.add_argument("--ke", type=positive_float, default=1e-16, help="kinetic energy per grain that counts as rest")
    p.add_argument("--timeout", type=positive_float, default=900.0, help="seconds before LAMMPS is stopped")
    p.add_argument("--workdir", default=None, help="keep the LAMMPS files in this folder")
    p.add_argument("--out", required=True, help="output network file")
    p.set_defaults(func=cmd_scene_lammps)
