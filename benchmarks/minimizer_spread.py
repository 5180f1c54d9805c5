#!/usr/bin/env python
"""Final packings of the two minimizers beside the spread of small changes to either.

Usage::

    python benchmarks/minimizer_spread.py -n 60 --json spread-n60.json

Dries N identical spheres at ``--angle`` degrees (seed 0, the OpenMM engine, no files) six
times: with ``minimizer`` = ``lbfgs`` and ``newton``, each with the default settings, with
``force_tol`` halved and with the saddle kick at 2/3 of its size. Past the critical volume
every relaxation may end in another local minimum of the same energy, so at N >~ 30 the
final packing depends on such details; the question is whether the newton minimizer's
packing lies inside the spread that L-BFGS shows under them. Prints one row per run: final
M, contacts, end, frames, wall time, and the energy at frames 240-360 every 40.
"""
from __future__ import annotations

import json
import sys
import time

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    from omm_colloid.protocol import DryingSettings, dry_or_stop as dry   # a stop ends the loop
    from omm_colloid.system import Colloids
    from omm_colloid.script_options import angle, out_file, spheres


VARIANTS = [("default", {}), ("force_tol 5e-5", {"force_tol": 5e-5}),
            ("saddle_kick 2e-4", {"saddle_kick": 2e-4})]


def main(argv=None):
    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("-n", type=spheres(), default=60)
    ap.add_argument("--angle", type=angle, default=90.0)
    ap.add_argument("--json", type=out_file)
    a = ap.parse_args(argv)
    if a.n < 2 or not 0.0 < a.angle < 180.0:
        ap.error(f"need -n >= 2 and --angle in (0, 180), got {a.n}, {a.angle}")
    colloids = Colloids.uniform(a.n, a.angle)
    rows = []
    print("| minimizer | variant | M | contacts | end | frames | wall s | energy at frames "
          "240, 280, 320, 360 |\n|---|---|---|---|---|---|---|---|", flush=True)
    for minimizer in ("lbfgs", "newton"):
        for name, kw in VARIANTS:
            t = time.perf_counter()
            r = dry(colloids, DryingSettings(minimizer=minimizer, **kw))
            wall = time.perf_counter() - t
            e = [round(r.frames[k]["energy"], 2) for k in (240, 280, 320, 360)
                 if k < len(r.frames)]
            rows.append({"minimizer": minimizer, "variant": name, "second_moment":
                         r.second_moment, "n_contacts": r.n_contacts, "end": r.end_reason,
                         "frames": len(r.frames), "wall_s": wall, "energies": e})
            print(f"| {minimizer} | {name} | {r.second_moment:.3f} | {r.n_contacts} "
                  f"| {r.end_reason} | {len(r.frames)} | {wall:.1f} | {e} |", flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"n": a.n, "angle": a.angle, "runs": rows}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
