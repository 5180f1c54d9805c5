"""Minimal-second-moment clusters of N = 3..32 touching unit spheres, computed here.

Runs :func:`omm_colloid.minmoment.min_moment_cluster` with its default settings (one set for
every N but the starts: 4 random starts up to N = 14 and 16 beyond, x 40 basin-hopping
steps, OpenMM penalty compressions, SLSQP polish
of the 4 best distinct minima) and writes ``runs/out/min_moment/table.{md,csv,json}`` plus one
``N<n>.xyz`` per cluster. Results come from and go to the package cache (``$OMM_COLLOID_CACHE``
or ``~/.cache/omm-colloid``), so a rerun is instant.

Reference column (labelled, comparison only): the paper's Table 2 ``M_2`` (Sloane, Hardin,
Duff & Conway 1995) for N = 3..14. Structure descriptors of each cluster: contacts (pairs at
2 a to 1e-5), the contact-number histogram, the radius of gyration ``sqrt(M / N)`` and the
largest distance from the centroid (units of a), and whether a sphere sits at the centre
(within 0.5 a of the centroid).

One line per finished N goes to stderr (``--quiet``: none).

Usage: ``python runs/min_moment_table.py [--ns 3-32] [--workers 2] [--quiet]``.
"""
from __future__ import annotations

import csv
import json
import os
import sys
import time
from collections import Counter

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    import numpy as np
    from omm_colloid.paper import pool_map
    from omm_colloid.script_options import integer, spheres

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "out", "min_moment")


def run_one(n):
    from omm_colloid.minmoment import min_moment_cluster
    return min_moment_cluster(n)


def describe(res):
    x = np.asarray(res["positions"])
    n = len(x)
    iu, ju = np.triu_indices(n, 1)
    d = np.linalg.norm(x[iu] - x[ju], axis=1)
    con = d < 2.0 * (1.0 + 1e-5)
    deg = np.bincount(np.concatenate([iu[con], ju[con]]), minlength=n)
    r = np.linalg.norm(x - x.mean(0), axis=1)
    hist = Counter(int(k) for k in deg)
    return {"contacts": int(con.sum()),
            "coordination": " ".join(f"{k}:{hist[k]}" for k in sorted(hist)),
            "r_gyr": float(np.sqrt(res["second_moment"] / n)), "r_max": float(r.max()),
            "central_sphere": bool(r.min() < 0.5)}


def main(argv=None):
    from omm_colloid.reference import PAPER_TABLE2
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("--ns", type=spheres(2, 32, "range"), default="3-32",
                   help="N, in 2..32 (default 3-32)")
    p.add_argument("--workers", type=integer(1), default=2,
                   help="worker processes, at least 1; at most 2 are used (default 2)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    a = p.parse_args(argv)
    ns = a.ns
    os.makedirs(OUT, exist_ok=True)
    t0 = time.time()
    res = {}

    def done(i, n, r):
        res[r["n"]] = r
        if not a.quiet:   # as runs/min_moment_budget.py's
            print(f"[{i}/{len(ns)} {time.time() - t0:6.0f} s] N = {r['n']}: M_2 = "
                  f"{r['second_moment']:.4f} ({r['wall_s']:.0f} s"
                  f"{', cached' if r['cached'] else ''})", file=sys.stderr, flush=True)

    pool_map(run_one, sorted(ns, reverse=True), min(a.workers, 2), done)   # at most 2 (shared)
    rows = []
    for n in sorted(res):
        r = res[n]
        ref = PAPER_TABLE2.get(n, (None, None, None))[2]
        row = {"N": n, "M_2_found": r["second_moment"], "M_2_table2_ref": ref,
               "difference": None if ref is None else r["second_moment"] - ref,
               **describe(r), "local_minimisations": r["local_minimisations"],
               "wall_s": r["wall_s"], "cached": r["cached"]}
        rows.append(row)
        with open(os.path.join(OUT, f"N{n:02d}.xyz"), "w") as fh:
            fh.write(f"{n}\nminimal-second-moment cluster N={n} M={r['second_moment']:.6f} a^2 "
                     "(units of a)\n")
            for q in r["positions"]:
                fh.write("X %.10f %.10f %.10f\n" % tuple(q))
    with open(os.path.join(OUT, "table.json"), "w") as fh:
        json.dump({"rows": rows, "clusters": [res[n] for n in sorted(res)],
                   "total_wall_s": time.time() - t0}, fh, indent=1)
    with open(os.path.join(OUT, "table.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)

    def f(v, spec):
        return "-" if v is None else format(v, spec)

    lines = ["| N | M_2 found (a^2) | Table 2 M_2 [ref] | found - ref | contacts | coordination "
             "(k:count) | R_g (a) | r_max (a) | centre sphere | minimisations | time (s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['N']} | {r['M_2_found']:.4f} | {f(r['M_2_table2_ref'], '.3f')} | "
                     f"{f(r['difference'], '+.4f')} | {r['contacts']} | {r['coordination']} | "
                     f"{r['r_gyr']:.4f} | {r['r_max']:.4f} | {'yes' if r['central_sphere'] else 'no'} | "
                     f"{r['local_minimisations']} | {r['wall_s']:.0f} |")
    with open(os.path.join(OUT, "table.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
