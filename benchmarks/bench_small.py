#!/usr/bin/env python
"""Complete small dryings: the OpenMM engine against the NumPy engine (issue 9).

Usage::

    python benchmarks/bench_small.py --json bench-small.json [--n 4,9,14,30] [--repeat 1]

For every N: one complete drying of N identical spheres at 90 degrees, seed 0, default
parameters (adaptive volume schedule), with each engine, one after the other in this process
(so the ratios are measured on the same machine state), no files written (``out_dir=None``,
as a sweep's inner loop would run). ``--fixed`` also times the fixed 1 % schedule
(``adaptive=False``) for the OpenMM engine, the protocol of issue 2.

Records (``--json OUT``): ``{"engine", "schedule", "n", "wall_s", "volume_steps",
"final_second_moment"}``; ``wall_s`` is the best of ``--repeat`` runs, set-up (System,
Context) included. A table goes to stdout.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

from omm_colloid.protocol import DryingSettings, dry
from omm_colloid.system import Colloids


def one(n, engine, adaptive, repeat):
    best = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        r = dry(Colloids.uniform(n, 90.0), DryingSettings(seed=0, engine=engine,
                                                          adaptive=adaptive))
        wall = time.perf_counter() - t0
        if best is None or wall < best[0]:
            best = (wall, r)
    wall, r = best
    return {"engine": engine, "schedule": "adaptive" if adaptive else "fixed 1 %", "n": n,
            "wall_s": round(wall, 3), "volume_steps": len(r.frames),
            "final_second_moment": r.second_moment, "status": r.status}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", required=True)
    ap.add_argument("--n", default="4,9,14,30")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--fixed", action="store_true")
    args = ap.parse_args(argv)
    ns = [int(x) for x in args.n.split(",")]
    dry(Colloids.uniform(3, 90.0))  # warm-up: imports, OpenMM plugin loading
    recs = []
    for n in ns:
        cases = [("openmm", True), ("numpy", True)] + ([("openmm", False)] if args.fixed else [])
        for engine, adaptive in cases:
            rec = one(n, engine, adaptive, args.repeat)
            recs.append(rec)
            print(f"N={n:3d} {engine:7s} {rec['schedule']:9s} {rec['wall_s']:8.2f} s "
                  f"{rec['volume_steps']:5d} steps  M={rec['final_second_moment']:.4f}",
                  file=sys.stderr, flush=True)
    with open(args.json, "w") as fh:
        json.dump({"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                               "processor": platform.processor() or platform.machine()},
                   "records": recs}, fh, indent=2)
    print("| N | engine | schedule | wall (s) | volume steps | final M |")
    print("|---|---|---|---|---|---|")
    for r in recs:
        print(f"| {r['n']} | {r['engine']} | {r['schedule']} | {r['wall_s']:.2f} | "
              f"{r['volume_steps']} | {r['final_second_moment']:.4f} |")


if __name__ == "__main__":
    main()
