"""Subcommands ``critical`` and ``reference`` of ``omm-colloid`` (known packings, computed).

- ``omm-colloid critical -n N [--contact-angle DEG | --contact-angles LIST] [--radii LIST]
  [--seed S] [--budget SECONDS] [--max-seeds K] [--json]``: the critical packing
  (:func:`omm_colloid.critical.critical_packing`).
- ``omm-colloid reference tammes -n N [--json]``: the best-known Tammes packing shipped with the
  package (N = 4..60).
- ``omm-colloid reference min-moment -n RANGE [--json]``: minimal-second-moment clusters
  (:func:`omm_colloid.minmoment.min_moment_cluster`), RANGE like ``3-14``, ``5`` or
  ``3,5,10-12``, N in 2..32; cached on disk (``$OMM_COLLOID_CACHE``).

Every input error goes through ``parser.error``: one line on stderr, exit 2, before any work.
"""
from __future__ import annotations

import argparse
import math
import sys

from .cli import _float_list, add_sphere_options, name_choices
from .ranges import parse_float, parse_int, parse_range

__all__ = ["register", "parse_range"]


def register(sub):
    """Add ``critical`` and ``reference`` (with ``tammes`` and ``min-moment``) to ``sub``."""
    c = sub.add_parser("critical", help="critical packing of N spheres (dry down to V_c)",
                       description="Dry down to the critical volume only, from several seeds "
                                   "with tangential shaking, refine the critical frame to the "
                                   "continuous ramp, anneal the densest jam at V_c (kicks and "
                                   "exact recompression) and report it with every restart.")
    c.add_argument("-n", "--n", dest="n", required=True, help="number of spheres, at least 3")
    add_sphere_options(c)
    c.add_argument("--seed", default="0",
                   help="first seed (seeds S, S+1, ... are tried; default 0)")
    c.add_argument("--budget", default=None,
                   help="seconds after which no new seed is started (default 120)")
    c.add_argument("--max-seeds", dest="max_seeds", default=None,
                   help="largest number of seeds (default 40)")
    c.add_argument("--json", action="store_true", help="print the result as JSON")
    c.set_defaults(handler=_cmd_critical, parser=c)

    r = sub.add_parser("reference", help="reference packings: best-known Tammes, minimal moment",
                       description="Reference packings: the shipped best-known Tammes packings "
                                   "and minimal-second-moment clusters computed here.")
    rs = r.add_subparsers(dest="reference_kind", required=True)
    t = rs.add_parser("tammes", help="best-known packing of N circles on the sphere (N = 4..60)")
    t.add_argument("-n", "--n", dest="n", required=True, help="number of circles, 4..60")
    t.add_argument("--json", action="store_true", help="print JSON")
    t.set_defaults(handler=_cmd_tammes, parser=t)
    m = rs.add_parser("min-moment", help="minimal-second-moment clusters of N unit spheres",
                      description="Clusters of N touching unit spheres with the smallest second "
                                  "moment, by basin hopping (cached on disk: $OMM_COLLOID_CACHE, "
                                  "else $XDG_CACHE_HOME/omm-colloid or ~/.cache/omm-colloid).")
    m.add_argument("-n", "--n", dest="n", required=True,
                   help="N or a range: 3-14, 5, 3,5,10-12 (N in 2..32)")
    m.add_argument("--json", action="store_true", help="print JSON")
    m.set_defaults(handler=_cmd_min_moment, parser=m)
    name_choices(rs)


def _int(text, what, parser, lo=None, hi=None):
    """``text`` as an int within ``lo..hi`` (:func:`~omm_colloid.ranges.parse_int`), else
    ``parser.error`` naming the option ``what``."""
    try:
        v = parse_int(text)
    except (TypeError, ValueError):
        parser.error(f"{what}: not an integer: {text!r}")
    if lo is not None and v < lo:
        parser.error(f"{what}: must be at least {lo}, got {v}")
    if hi is not None and v > hi:
        parser.error(f"{what}: must be at most {hi}, got {v}")
    return v


def _parse_critical(args, parser):
    from .critical import CriticalSettings
    from .system import MAX_SPHERES, Colloids

    n = _int(args.n, "-n", parser, lo=3, hi=MAX_SPHERES)   # two never jam: no critical volume
    seed = _int(args.seed, "--seed", parser, lo=0)
    try:
        if args.contact_angles is not None:
            angles = _float_list(args.contact_angles, "--contact-angles")
            if len(angles) != n:
                parser.error(f"--contact-angles: expected {n} values (one per sphere), "
                             f"got {len(angles)}")
        else:
            text = "90" if args.contact_angle is None else args.contact_angle
            angles = _float_list(text, "--contact-angle")
            if len(angles) != 1:
                parser.error(f"--contact-angle: expected one value, got {text!r}")
            angles = angles * n
        radii = [1.0] * n
        if args.radii is not None:
            radii = _float_list(args.radii, "--radii")
            if len(radii) != n:
                parser.error(f"--radii: expected {n} values (one per sphere), got {len(radii)}")
    except argparse.ArgumentTypeError as e:
        parser.error(str(e))
    opt = "--contact-angles" if args.contact_angles is not None else "--contact-angle"
    for t in angles:
        if not (math.isfinite(t) and 0.0 < t < 180.0):
            parser.error(f"{opt}: {t} is outside the open interval (0, 180) degrees")
    for r in radii:
        if not (math.isfinite(r) and r > 0.0):
            parser.error(f"--radii: {r} is not a positive radius")
    cs = CriticalSettings()
    if args.budget is not None:
        try:
            b = parse_float(args.budget)
        except ValueError:
            parser.error(f"--budget: not a number: {args.budget!r}")
        if not (math.isfinite(b) and b >= 0):
            parser.error(f"--budget: must be a non-negative number of seconds, got {args.budget}")
        cs.budget_s = b
    if args.max_seeds is not None:
        cs.max_seeds = _int(args.max_seeds, "--max-seeds", parser, lo=1)
        cs.min_seeds = min(cs.min_seeds, cs.max_seeds)
    from .protocol import check_start_size
    try:
        colloids = Colloids(tuple(radii), tuple(angles))
        check_start_size(colloids, cs.start_coverage)   # (as dry's: each seed's had raised it)
    except ValueError as e:   # (angles are checked above) radii out of range
        parser.error(f"--radii: {e}")
    return colloids, cs, seed


def _cmd_critical(args, parser):
    from .critical import critical_packing

    colloids, cs, seed = _parse_critical(args, parser)

    def progress(rec):
        if not args.json:
            ang = rec.get("min_angle_deg")
            print(f"  seed {rec['seed']}: "
                  + (f"min angle {ang:.6f} deg, R_c {rec['R_c']:.6f} a" if rec["ok"]
                     else f"no critical volume ({rec['end_reason']})")
                  + f" ({rec['wall_s']:.1f} s)", file=sys.stderr)

    # Ctrl-C or SIGTERM: KeyboardInterrupt (dry_or_stop), one line and 128 + it (quiet_pipe)
    out = critical_packing(colloids, cs, seed=seed, progress=progress)
    if out.get("refined") is False:    # (the JSON says it too: refined, refinement.failed)
        from .packing import CONTACT_TOLERANCE
        print(f"omm-colloid critical: the refinement to dv -> 0 of seed {out['best_seed']}'s "
              f"critical frame failed ({out['refinement']['failed']}): reported is that "
              f"frame as dried (dv = {cs.dv:g}: compressed by up to ~dv/3, contacts within "
              f"{100 * CONTACT_TOLERANCE:g} % of d0)", file=sys.stderr)
    if args.json:
        from .output import json_text
        print(json_text(out))
    elif out["min_angle_deg"] is None:
        print(f"N = {colloids.n}: no seed reached the critical volume")
    else:
        ref = out["reference_angle_deg"]
        ann = out.get("annealing") or {}
        deficit = round(100 * out["relative_deficit"], 6) + 0.0 if ref is not None else None
        refs = (f" (best-known {ref:.6f} deg, deficit {deficit:.4f} %)"
                if ref is not None else "")
        print(f"N = {out['n']}: critical packing, min angular separation "
              f"{out['min_angle_deg']:.6f} deg{refs}\n"
              f"V_c = {out['volume']:.6g} a^3, R_c = {out['droplet_radius']:.6f} a"
              f"{'' if out['refined'] else ' (the drying frame, not refined)'}; "
              f"n_c = {out['n_c']}, n_f = {out['n_f']}, n_m = {out['n_m']}\n"
              f"best: seed {out['best_seed']} ({out['seeds_run']} seeds run) "
              f"(found by {out['times_found']}; "
              + (f"{out['min_angle_deg_seeds']:.6f} deg before annealing: "
                 f"{ann.get('kicks', 0)} kicks, {ann.get('accepted', 0)} accepted"
                 if out["refined"] else "no annealing, which needs the refinement")
              + f"), {out['wall_s']:.1f} s")
    return 0 if out["min_angle_deg"] is not None else 1


def _cmd_tammes(args, parser):
    import numpy as np
    from .packing import load_reference_packing, min_angle_deg, reference_angle_deg

    n = _int(args.n, "-n", parser)
    if not 4 <= n <= 60:
        parser.error(f"-n: best-known packings are shipped for N = 4..60, got {n}")
    e = load_reference_packing(n)
    out = {"n": n, "min_angle_deg": min_angle_deg(e), "reference_angle_deg": reference_angle_deg(n),
           "positions": np.asarray(e).tolist(),
           "units": "unit vectors (directions from the droplet centre)",
           "source": ("Lai, Yue, Hao, Glover & Lv, Comput. Oper. Res. 151, 106121 (2023)"
                      if n >= 6 else "Hardin, Sloane & Smith, Tables of spherical codes")}
    if args.json:
        from .output import json_text
        print(json_text(out))
    else:
        print(f"N = {n}: best-known Tammes packing, min angular separation "
              f"{out['min_angle_deg']:.9f} deg ({out['source']})")
        for x, y, z in out["positions"]:
            print(f"{x: .12f} {y: .12f} {z: .12f}")
    return 0


def _cmd_min_moment(args, parser):
    from .minmoment import MAX_N, min_moment_clusters

    try:
        ns = parse_range(args.n, 2, MAX_N)
    except ValueError as e:
        parser.error(f"-n: {e}")
    try:
        res = min_moment_clusters(ns)
    except KeyboardInterrupt as e:      # Ctrl-C or SIGTERM (quiet_pipe's interrupt_once)
        from .signals import interrupt_signal
        print("omm-colloid: interrupted (finished N are cached)", file=sys.stderr)
        return 128 + interrupt_signal(e)
    if args.json:
        from .output import json_text
        print(json_text([{"n": r["n"], "second_moment": r["second_moment"],
                          "positions": r["positions"], "n_contacts": r["n_contacts"],
                          "cached": r["cached"]} for r in res]))
    else:
        print("   N   M_2 (a^2)  contacts  cached")
        for r in res:
            print(f"{r['n']:4d} {r['second_moment']:11.4f} {r['n_contacts']:9d}  "
                  f"{'yes' if r['cached'] else 'no'}")
    return 0
