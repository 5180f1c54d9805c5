"""How the putative minimal-second-moment clusters depend on the search budget and seed.

For N > 14 :func:`omm_colloid.minmoment.min_moment_cluster` gives putative minima that depend
on the search path (README, "Measured: minimal second moment"): this script runs it for each
N with each seed and number of random starts (``MinMomentSettings(starts=K, seed=S)``, the
other settings the defaults: 40 basin-hopping steps per start, the 4 best distinct minima
polished) and reports every M_2, the lowest one per N, and which budgets reached it (to 1e-4).
Results come from and go to the package cache (keyed by the settings), so a rerun is instant.
Writes ``runs/out/min_moment_budget/budget.{csv,json}``; prints a Markdown table.

Usage: ``python runs/min_moment_budget.py [--ns 20,23,25,27-30,32] [--starts 4,16]
[--seeds 0,1] [--workers 2]``.
"""
from __future__ import annotations

import csv
import json
import os
import sys
import time

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    from omm_colloid.paper import pool_map
    from omm_colloid.script_options import check_out_dir, int_list, integer, spheres

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "out", "min_moment_budget")


def run_one(case):
    from omm_colloid.minmoment import MinMomentSettings, min_moment_cluster
    n, starts, seed = case
    r = min_moment_cluster(n, MinMomentSettings(starts=starts, seed=seed))
    return {"n": n, "starts": starts, "seed": seed, "second_moment": r["second_moment"],
            "n_contacts": r["n_contacts"], "local_minimisations": r["local_minimisations"],
            "wall_s": r["wall_s"], "cached": r["cached"]}


def main(argv=None):
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("--ns", type=spheres(3, 32, "range"), default="20,23,25,27-30,32",
                   help="N, in 3..32 (default 20,23,25,27-30,32)")
    p.add_argument("--starts", type=int_list(1), default="4,16",
                   help="numbers of random starts (default 4,16; the package's default is "
                        "minmoment.starts_for(N): 4 up to N = 14, 16 beyond)")
    p.add_argument("--seeds", type=int_list(0), default="0,1", help="seeds (default 0,1)")
    p.add_argument("--workers", type=integer(1), default=2,
                   help="worker processes, at least 1 (default 2)")
    a = p.parse_args(argv)
    check_out_dir(p, OUT)   # before the search: a folder it cannot write loses no table
    cases = sorted(((n, k, sd) for n in a.ns for k in a.starts for sd in a.seeds),
                   key=lambda c: -c[0] * c[1])   # the longest first
    t0 = time.time()
    rows = []

    def done(i, case, r):
        rows.append(r)
        print(f"[{i}/{len(cases)} {time.time() - t0:6.0f} s] N = {r['n']}, starts "
              f"{r['starts']}, seed {r['seed']}: M_2 = {r['second_moment']:.4f} "
              f"({r['wall_s']:.0f} s{', cached' if r['cached'] else ''})",
              file=sys.stderr, flush=True)

    pool_map(run_one, cases, min(a.workers, len(cases)), done)
    rows.sort(key=lambda r: (r["n"], r["starts"], r["seed"]))
    with open(os.path.join(OUT, "budget.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    with open(os.path.join(OUT, "budget.json"), "w") as fh:
        json.dump(rows, fh, indent=1)
    combos = [(k, sd) for k in a.starts for sd in a.seeds]
    head = " | ".join(f"starts {k}, seed {sd}" for k, sd in combos)
    print(f"| N | {head} | lowest | reached by |")
    print("|---|" + "---|" * len(combos) + "---|---|")
    for n in a.ns:
        by = {(r["starts"], r["seed"]): r["second_moment"] for r in rows if r["n"] == n}
        low = min(by.values())
        hit = [f"{k}/{sd}" for k, sd in combos if by[(k, sd)] - low < 1e-4]
        print(f"| {n} | " + " | ".join(f"{by[c]:.4f}" for c in combos)
              + f" | {low:.4f} | {', '.join(hit)} |")
    print(f"\n(wall {time.time() - t0:.0f} s; starts/seed per cell; files in {OUT})")
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
