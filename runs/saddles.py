#!/usr/bin/env python
"""Saddle points of the drying: final packings with and without the saddle kick.

For each N (default 7, 8; identical spheres at 90 deg): seeds 0..S-1 x force tolerances
(0.8, 1, 1.25) x 1e-4 gamma_D a, dried with ``saddle_kick = 0`` and with the default kick.
For each case the final second moments found (how many runs each) and how many runs ended on a
saddle (a negative Hessian eigenvalue, ``DryingResult.stability``). Without the kick the outcome
of N = 8 is decided by rounding (the tolerance, the seed) and some runs end on the square
antiprism, a saddle; with it every run ends on one minimum. Writes ``OUT/saddles.json`` and
``OUT/saddles.md`` and prints the table (no trajectories: ``out_dir=None``).

Usage: python runs/saddles.py [--n 7,8] [--seeds 8] [--out runs/out/saddles]
"""
from __future__ import annotations

import collections
import os
import sys
import time

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    from omm_colloid.output import atomic_write_text, write_json
    from omm_colloid.protocol import DryingSettings, dry_or_stop as dry   # a stop ends the loop
    from omm_colloid.system import Colloids
    from omm_colloid.script_options import check_out_dir, integer, spheres

TOLERANCES = (0.8e-4, 1e-4, 1.25e-4)


def main(argv=None):
    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=spheres(form="list"), default="7,8")
    ap.add_argument("--seeds", type=integer(1), default=8)
    ap.add_argument("--out", default="runs/out/saddles")
    args = ap.parse_args(argv)
    check_out_dir(ap, args.out)
    t0 = time.time()
    rows = []
    for n in args.n:
        for kick in (0.0, DryingSettings().saddle_kick):
            found, saddles, runs = collections.Counter(), 0, 0
            for tol in TOLERANCES:
                for seed in range(args.seeds):
                    r = dry(Colloids.uniform(n, 90.0),
                            DryingSettings(seed=seed, force_tol=tol, saddle_kick=kick))
                    found[f"{r.second_moment:.3f}"] += 1
                    saddles += bool(r.stability and not r.stability["minimum"])
                    runs += 1
            rows.append({"n": n, "saddle_kick": kick, "runs": runs, "final_M": dict(found),
                         "saddle_end_states": saddles})
            print(f"N = {n}, kick {kick:g}: {dict(found)}, {saddles}/{runs} on a saddle",
                  flush=True)
    md = ["| N | saddle kick (a) | runs | final M (runs) | ended on a saddle |",
          "|---|---|---|---|---|"]
    for r in rows:
        ms = ", ".join(f"{m} ({k})" for m, k in sorted(r["final_M"].items()))
        md.append(f"| {r['n']} | {r['saddle_kick']:g} | {r['runs']} | {ms} | "
                  f"{r['saddle_end_states']} |")
    md.append(f"\n{sum(r['runs'] for r in rows)} runs in {time.time() - t0:.0f} s "
              f"(seeds 0-{args.seeds - 1} x force_tol {', '.join(f'{t:g}' for t in TOLERANCES)}).")
    os.makedirs(args.out, exist_ok=True)
    write_json(os.path.join(args.out, "saddles.json"), rows)
    atomic_write_text(os.path.join(args.out, "saddles.md"), "\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
