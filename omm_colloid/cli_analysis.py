"""Subcommands ``analyze`` (a run's DCD through MDAnalysis), ``compare`` (runs against the
known packings) and ``rigidity`` (Table 1).

``omm-colloid analyze DIR [--json]``: per-frame second moment (a^2), radius of gyration (a),
contacts, minimal angle and circle gap of the run in DIR; writes ``DIR/analysis.csv``.

``omm-colloid compare DIR... [--json]``: each run's final cluster against the minimal-moment
cluster of its N and its critical packing against the best-known Tammes packing
(:func:`omm_colloid.comparison.compare_run`).

``omm-colloid rigidity -n RANGE --source reference|simulated [--json]``: contacts n_c,
independent capillary forces n_f, modes n_m = 2N - 2 + n_f - n_c, continuous freedoms n_d and
rattlers of the critical packings (see :mod:`omm_colloid.rigidity`). ``reference``: the
best-known Tammes packings shipped in ``omm_colloid/data/tammes``; ``simulated``: the critical
frame of a drying run (``DryingSettings(stop_at_critical=True)``), contacts by
:func:`omm_colloid.packing.contact_pairs` (1 % of d0).
"""
from __future__ import annotations

import csv
import io
import os
import sys

from .ranges import parse_float, parse_int, parse_range

__all__ = ["register", "parse_range", "rigidity_rows"]


def register(sub):
    """Add ``analyze``, ``compare`` and ``rigidity`` to the ``omm-colloid`` subparsers."""
    a = sub.add_parser("analyze", help="analyse a run folder's trajectory with MDAnalysis",
                       description="Read DIR/topology.pdb and DIR/trajectory.dcd with MDAnalysis; "
                                   "print the second moment of every frame (units of a^2) and "
                                   "write DIR/analysis.csv.")
    a.add_argument("dir", metavar="DIR", help="folder written by omm-colloid dry")
    a.add_argument("--json", action="store_true",
                   help='print {"second_moment": [...], "radius_of_gyration": [...], ...}')
    a.set_defaults(handler=_cmd_analyze, parser=a)

    c = sub.add_parser("compare", help="compare runs' clusters with the known packings",
                       description="For each run folder: the final cluster against the "
                                   "minimal-second-moment cluster of its N (M / M_2 - 1, same "
                                   "packing, N <= 32; computed once and cached) and the critical "
                                   "packing against the best-known Tammes packing (angle "
                                   "deficit, same packing, N = 4..60). Identical spheres only.")
    c.add_argument("dirs", nargs="+", metavar="DIR", help="folders written by omm-colloid dry")
    c.add_argument("--json", action="store_true", help="print a JSON list, one object per run")
    c.set_defaults(handler=_cmd_compare, parser=c)

    r = sub.add_parser("rigidity", help="contacts, forces and modes of critical packings (Table 1)",
                       description="Table 1 of Lauga & Brenner (2004): n_c, n_f, "
                                   "n_m = 2N - 2 + n_f - n_c, n_d and rattlers of critical packings.")
    r.add_argument("-n", "--n", dest="n", default="4-29",
                   help="numbers of spheres: a range 4-29 or a list 4,9,12 (default 4-29)")
    r.add_argument("--source", choices=["reference", "simulated"], default="reference",
                   help="best-known Tammes packings (the default), or the critical frame of a "
                        "drying run")
    r.add_argument("--seed", default=None,
                   help="seed of the simulated runs (default 0; --source simulated only)")
    r.add_argument("--contact-angle", dest="contact_angle", default=None,
                   help="contact angle of the simulated runs, degrees (default 90; --source "
                        "simulated only)")
    r.add_argument("--json", action="store_true", help="print a JSON list of rows")
    r.set_defaults(handler=_cmd_rigidity, parser=r)


def _cmd_analyze(args, parser):
    from .analysis import ANALYSIS_COLUMNS, _quiet_failed_readers, analyze_run
    from .output import atomic_write_text

    d = args.dir
    if not d.strip():   # (it had been "DIR:  is not a folder")
        parser.error(f"DIR: {d!r} is no path")
    if not os.path.isdir(d):
        parser.error(f"DIR: {d} is not a folder")
    error = None
    with _quiet_failed_readers():
        try:
            res = analyze_run(d)
        except (FileNotFoundError, ValueError) as e:   # the files' errors name them
            error = str(e)
        except Exception as e:  # unreadable DCD/PDB: one line, exit 2
            error = " ".join(f"{d}: cannot read the run ({type(e).__name__}: {e})".split())
    if error is not None:
        parser.error(error)
    from .analysis import RADII_SOURCES
    if res["radii_source"] != RADII_SOURCES[0]:
        print(f"omm-colloid analyze: {d} has no final.json with the radii: " + (
            "radii from topology.pdb's B-factor column (rounded by at most 0.1 %)"
            if res["radii_source"] == RADII_SOURCES[1] else
            "every sphere taken to have radius 1 a (contacts and circles of influence; its PDB "
            "holds none precise to 0.1 %)"), file=sys.stderr)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(ANALYSIS_COLUMNS)
    for row in zip(*(res[c] for c in ANALYSIS_COLUMNS)):
        w.writerow([f"{x:.10g}" if isinstance(x, float) else x for x in row])
    out = os.path.join(d, "analysis.csv")
    try:
        atomic_write_text(out, buf.getvalue())
    except OSError as e:
        print(f"omm-colloid analyze: cannot write {out}: {e.strerror or e}", file=sys.stderr)
        return 1
    if args.json:
        res["n_frames"] = len(res["frame"])
        res["units"] = {"second_moment": "a^2", "radius_of_gyration": "a",
                        "min_angle_deg": "deg", "min_circle_gap_deg": "deg",
                        "coverage": "fraction of the sphere"}
        from .output import json_text
        print(json_text(res))
    else:
        print("frame second_moment(a^2)")
        for k, m in zip(res["frame"], res["second_moment"]):   # 6 digits for small spheres too
            print(f"{k} {m:.6f}" if abs(m) >= 1.0 else f"{k} {m:#.6g}")
        print(f"{len(res['frame'])} frames; written {out}")
    return 0


def _simulated_positions(n, seed, angle):
    from .protocol import DryingSettings, dry_or_stop
    from .system import Colloids

    r = dry_or_stop(Colloids.uniform(n, angle), DryingSettings(seed=seed, stop_at_critical=True))
    if r.critical is None:
        raise RuntimeError(f"N={n}: the run ended ({r.end_reason}) before the critical volume")
    return r.critical["positions"]


def _cmd_compare(args, parser):
    from .comparison import compare_run
    from .minmoment import min_moment_cluster

    for d in args.dirs:
        if not d.strip():
            parser.error(f"DIR: {d!r} is no path")
        if not os.path.isfile(os.path.join(d, "final.json")):
            parser.error(f"DIR: {d} is not a drying run (no final.json)")
    seen = set()

    def min_moment(n):   # the search takes seconds to a minute the first time for each N
        res = min_moment_cluster(n)
        if not res["cached"] and n not in seen:
            print(f"omm-colloid compare: computed the minimal-moment cluster of N = {n} in "
                  f"{res['wall_s']:.0f} s"
                  + (" (cached from now on)" if res["cache_file"] else ""), file=sys.stderr)
        seen.add(n)
        return res

    rows = []
    for d in args.dirs:
        try:
            rows.append(compare_run(d, min_moment))
        except ValueError as e:
            parser.error(str(e))
    if args.json:
        from .output import json_text
        print(json_text(rows))
        return 0

    from .cli import moment_text

    def cell(v, fmt):
        return ("-" if v is None else ("yes" if v else "no") if isinstance(v, bool) else
                moment_text(v) if fmt == "M" else fmt % v)

    def pct(v, fmt):
        return cell(None if v is None else 100 * v, fmt)

    # (header, alignment, least width, cell): each column as wide as its widest cell, so
    # that a long one (6 significant digits for small spheres) does not shift the rest
    cols = [("run", "<", 3, lambda r: r["run"]), ("N", ">", 4, lambda r: str(r["n"])),
            ("status", "<", 11, lambda r: str(r["status"])),
            ("M", ">", 10, lambda r: cell(r["second_moment"], "M")),
            ("M contact", ">", 10, lambda r: cell(r["second_moment_at_contact"], "M")),
            ("M_2", ">", 10, lambda r: cell(r["min_moment"], "M")),
            ("M/M_2-1", ">", 9, lambda r: pct(r["moment_excess"], "%+.3f%%")),
            ("contact", ">", 9, lambda r: pct(r["moment_excess_at_contact"], "%+.3f%%")),
            ("same", ">", 4, lambda r: cell(r["same_as_min_moment"], "%s")),
            (" crit angle", ">", 11, lambda r: cell(r["critical_min_angle_deg"], "%.4f")),
            ("Tammes", ">", 9, lambda r: cell(r["tammes_angle_deg"], "%.4f")),
            ("deficit", ">", 8, lambda r: pct(r["angle_deficit"], "%.3f%%")),
            ("same", ">", 4, lambda r: cell(r["same_as_tammes"], "%s"))]
    table = [[head for head, _, _, _ in cols]] + [[f(r) for _, _, _, f in cols] for r in rows]
    widths = [max(least, *(len(line[j]) for line in table))
              for j, (_, _, least, _) in enumerate(cols)]
    for line, r in zip(table, [None] + rows):
        text = " ".join(f"{c:{al}{w}}" for c, (_, al, _, _), w in zip(line, cols, widths))
        print(text + (f"  ({r['note']})" if r is not None and r["note"] else ""))
    print("M contact: the final cluster with its soft contacts closed; M_2: minimal second "
          "moment of N touching spheres (this package's search, omm-colloid reference "
          "min-moment); contact: M contact / M_2 - 1; Tammes: best-known packing (package data); "
          "same: compare_packings, rmsd <= 0.02")
    return 0


def rigidity_rows(ns, source="reference", seed=0, contact_angle=90.0):
    """One :meth:`omm_colloid.rigidity.Rigidity.summary` dict per N (plus ``"n"`` first)."""
    import numpy as np

    from .packing import CONTACT_TOLERANCE, contact_pairs, load_reference_packing
    from .rigidity import rigidity

    rows = []
    for n in ns:   # a Ctrl-C during a simulated row: KeyboardInterrupt (dry_or_stop)
        if source == "reference":
            res = rigidity(load_reference_packing(n))
        else:
            pos = np.asarray(_simulated_positions(n, seed, contact_angle))
            res = rigidity(pos, pairs=contact_pairs(pos, 1.0, CONTACT_TOLERANCE))
        rows.append(res.summary())
    return rows


def _cmd_rigidity(args, parser):
    try:
        ns = parse_range(args.n)
    except ValueError as e:
        parser.error(f"-n: {e}")
    lo = 4 if args.source == "reference" else 3
    hi = 60 if args.source == "reference" else 1000
    bad = [n for n in ns if not lo <= n <= hi]
    if bad:
        parser.error(f"-n: {bad[0]} is outside {lo}..{hi} for --source {args.source}")
    given = [f for f, v in (("--seed", args.seed), ("--contact-angle", args.contact_angle))
             if v is not None]
    if given and args.source == "reference":   # (they had been ignored without a word)
        parser.error(f"{', '.join(given)}: only --source simulated dries runs; the reference "
                     "packings have neither")
    args.seed = "0" if args.seed is None else args.seed
    args.contact_angle = "90" if args.contact_angle is None else args.contact_angle
    try:
        seed = parse_int(args.seed)
    except ValueError:
        parser.error(f"--seed: not an integer: {args.seed!r}")
    if seed < 0:
        parser.error(f"--seed: must be a non-negative integer, got {seed}")
    try:
        angle = parse_float(args.contact_angle)
    except ValueError:
        parser.error(f"--contact-angle: not a number: {args.contact_angle!r}")
    if not 0.0 < angle < 180.0:
        parser.error(f"--contact-angle: {angle} is outside the open interval (0, 180) degrees")
    try:
        rows = rigidity_rows(ns, args.source, seed, angle)
    except RuntimeError as e:
        print(f"omm-colloid: {e}", file=sys.stderr)
        return 1
    if args.json:
        from .output import json_text
        print(json_text(rows))
        return 0
    print(f"{'N':>3} {'n_c':>4} {'n_f':>4} {'n_m':>4} {'n_d':>4} {'1+n_d=n_m':>9}  "
          f"{'min angle':>11}  rattlers / mobile(freedoms)")
    for r in rows:
        mob = ",".join(f"{i}({f})" for i, f in zip(r["mobile"], r["freedoms"])) or "-"
        rat = ",".join(str(i) for i in r["rattlers"]) or "-"
        print(f"{r['n']:>3} {r['n_c']:>4} {r['n_f']:>4} {r['n_m']:>4} {r['n_d']:>4} "
              f"{'yes' if r['check'] else 'NO':>9}  {r['min_angle_deg']:11.6f}  {rat} / {mob}")
    return 0
