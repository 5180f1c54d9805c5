#!/usr/bin/env python
"""Spheres off the droplet: where the linear law is extrapolated, and whether it shapes the cluster.

The linear law holds each sphere by a spring at the undeformed droplet's surface; once a
sphere's surface no longer meets the droplet's (frames.csv ``off_droplet`` > 0: pushed beyond
``R + a`` by its jammed neighbours, or wholly inside the liquid) the law is extrapolated, and
the full surface (the Surface Evolver engine) lets go of such a sphere instead. For each
contact angle and N (identical spheres, seed 0, default settings) one drying; the table gives
its critical frame, the last frame at which the packing changed (the last anchor of the
protocol's end test, :func:`omm_colloid.protocol.replay_end_test`, replayed on the stored
frames: also for runs that ended "liquid gone" before the test fired), the first frame with a
sphere off the droplet, and whether that came before the last change, i.e. whether the final
cluster was shaped with the law extrapolated. Writes ``OUT/off_droplet.{md,json}`` and each
run under ``OUT/runs/`` (read back on a rerun). Each drying's progress bar and one line per
case go to stderr (``--quiet``: none).

Usage: python runs/off_droplet.py [--ns 4-14] [--angles 90,120,150,170] [--out runs/out/off_droplet]
"""
from __future__ import annotations

import os
import sys
import time
import warnings

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    import numpy as np

    from omm_colloid.analysis import load_run
    from omm_colloid.output import atomic_write_text, read_final, write_json
    from omm_colloid.protocol import (DryingSettings, dry_or_stop, off_droplet_summary,
                                      read_frames, replay_end_test)
    from omm_colloid.script_options import check_out_dir, float_list, spheres
    from omm_colloid.system import Colloids


def one_case(n, theta, out, progress=False):
    """The record of one drying (dried into ``out``, or read back where it completed)."""
    s = DryingSettings(seed=0)
    fin = read_final(out)
    if fin is None or fin.get("status") != "completed":
        dry_or_stop(Colloids.uniform(n, theta), s, out_dir=out, progress=progress)
        fin = read_final(out)
    frames = read_frames(out)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u = load_run(out, fin)
    pos = np.array([ts.positions / 10.0 for ts in u.trajectory])    # Angstrom -> a
    vol = np.array([f["volume"] for f in frames])
    crit = fin["critical"]["frame"] if fin.get("critical") else None
    last = None
    if crit is not None:
        last = replay_end_test(pos, vol, crit, s.end_tol, s.end_volume_ratio)["anchors"][-1][0]
    off = off_droplet_summary(frames)
    return {"n": n, "contact_angle": theta, "status": fin["status"], "end_reason": fin["end_reason"],
            "second_moment": fin["second_moment"], "critical_frame": crit,
            "last_change_frame": last, "first_off_frame": off["first_frame"],
            "off_frames": off["frames"], "max_off": off["max"], "n_frames": len(frames),
            "shaped_off_droplet": (off["first_frame"] is not None and last is not None
                                   and off["first_frame"] < last)}


def main(argv=None):
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ns", type=spheres(3, 60, "range"), default="4-14", help="N (default 4-14)")
    ap.add_argument("--angles", type=float_list(gt=0.0, lt=180.0), default="90,120,150,170",
                    help="contact angles, deg (default 90,120,150,170)")
    ap.add_argument("--out", default="runs/out/off_droplet")
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    a = ap.parse_args(argv)
    check_out_dir(ap, a.out)
    t0, rows = time.time(), []
    total = len(a.ns) * len(a.angles)
    for theta in a.angles:
        for n in a.ns:
            r = one_case(n, theta, os.path.join(a.out, "runs", f"{theta:g}-N{n}"),
                         progress=not a.quiet)
            rows.append(r)
            if not a.quiet:
                print(f"[{len(rows)}/{total} {time.time() - t0:5.0f} s] {theta:g} deg N = {n}: "
                      f"M = {r['second_moment']:.4f}, first off {r['first_off_frame']}, "
                      f"last change {r['last_change_frame']}", file=sys.stderr, flush=True)
    L = ["Spheres off the droplet (frames.csv off_droplet > 0), identical spheres, seed 0, "
         "default settings. 'shaped': a sphere was off the droplet before the packing's last "
         "change, so the final cluster was shaped with the linear law extrapolated.", "",
         "| contact angle (deg) | N | M (a^2) | end | critical frame | last change | first off "
         "| frames off | largest off (a) | shaped |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        mx = "-" if r["max_off"] is None else f"{r['max_off']:.3f}"
        L.append(f"| {r['contact_angle']:g} | {r['n']} | {r['second_moment']:.4f} | "
                 f"{r['end_reason'].split(' since')[0]} | {r['critical_frame']} | "
                 f"{r['last_change_frame']} | {r['first_off_frame'] or '-'} | {r['off_frames']} | "
                 f"{mx} | {'yes' if r['shaped_off_droplet'] else 'no'} |")
    for theta in a.angles:
        mine = [r for r in rows if r["contact_angle"] == theta]
        shaped = [r["n"] for r in mine if r["shaped_off_droplet"]]
        L.append("")
        L.append(f"{theta:g} deg: {len(shaped)} of {len(mine)} clusters shaped off the droplet"
                 + (f" (N = {', '.join(map(str, shaped))})" if shaped else ""))
    text = "\n".join(L) + "\n"
    write_json(os.path.join(a.out, "off_droplet.json"), rows)
    atomic_write_text(os.path.join(a.out, "off_droplet.md"), text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
