"""Critical packings of N identical spheres against the best-known Tammes packings.

Runs :func:`omm_colloid.critical.critical_packing` with its default settings (one parameter
set for every N: dv = 0.01, shake = 0.02 a, start coverage 0.3, at least 3 seeds, stop when
the densest jam was found by 2 seeds, at most 40 seeds, no new seed after 120 s; then
annealing at V_c, kicks of 0.15 contact angles until 15 kicks in a row bring nothing or 60 s
are spent) at a 90 degree contact angle (the critical packing does not depend on theta) and
writes ``runs/out/critical/table.{md,csv,json}`` (one JSON per N under ``per_n/``, reused on
rerun, so the table is rebuilt instantly).

Columns: "reached" is the final critical packing; "drying frame" the protocol's own critical
frame of the best seed (compressed by the finite volume step); "seeds-only" the best seed after
the dv -> 0 refinement but before the annealing. Best-known angles: the shipped
``omm_colloid/data/tammes`` (N = 4..60) and, for N = 61..100,
``runs/data/tammes_angles_N061-100.txt`` (same source, Lai et al. 2023); Table 1 of the paper
(n_c n_f n_m) is the labelled comparison column of the counts. Both are used for reporting
only. "first seed <= 0.3 %" counts the seeds dried until the first whose refined angle is
within 0.3 % of the best-known one, before annealing (post hoc; the search does not know it).

Usage: ``python runs/critical_table.py [--ns 4-30,40] [--workers 2]``. Wall times are on a
shared 2-core machine (load average 6-10 from other jobs) and include that load.
"""
from __future__ import annotations

import csv
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "out", "critical")
DEFAULT_NS = "4-30,40,50,60,70,80,90,100"

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    from omm_colloid.reference import PAPER_TABLE1  # reference column only
    from omm_colloid.paper import pool_map
    from omm_colloid.script_options import integer, spheres


def best_known(n):
    from omm_colloid.packing import reference_angle_deg
    ref = reference_angle_deg(n)
    if ref is not None:
        return ref
    with open(os.path.join(HERE, "data", "tammes_angles_N061-100.txt")) as fh:
        for line in fh:
            if line.strip() and not line.startswith("#"):
                k, a = line.split()[:2]
                if int(k) == n:
                    return float(a)
    return None


def run_one(n):
    from omm_colloid.critical import critical_packing
    from omm_colloid.system import Colloids
    path = os.path.join(OUT, "per_n", f"N{n:03d}.json")
    if os.path.isfile(path):
        with open(path) as fh:
            return json.load(fh)
    t0 = time.time()
    res = critical_packing(Colloids.uniform(n, 90.0))
    res["wall_s"] = time.time() - t0
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(res, fh)
    os.replace(tmp, path)
    return res


def row_of(res):
    n = res["n"]
    ref = best_known(n)
    got = res["min_angle_deg"]
    deficit = None if (ref is None or got is None) else round(100.0 * (1.0 - got / ref), 7) + 0.0
    first = None
    if ref is not None:
        for k, r in enumerate(res["restarts"]):
            if r.get("ok") and 100.0 * (1.0 - r["min_angle_deg"] / ref) <= 0.3:
                first = k + 1
                break
    raw = res["drying"]["min_angle_deg"] if res.get("drying") else None
    seeds_only = res.get("min_angle_deg_seeds")
    ann = res.get("annealing") or {}
    t1 = PAPER_TABLE1.get(n)
    return {
        "N": n, "reached_deg": got, "best_known_deg": ref, "deficit_pct": deficit,
        "within_0.3pct": None if deficit is None else deficit <= 0.3,
        "drying_frame_deficit_pct": None if (ref is None or raw is None) else 100 * (1 - raw / ref),
        "seeds_only_deficit_pct": (None if (ref is None or seeds_only is None)
                                   else 100 * (1 - seeds_only / ref)),
        "anneal_kicks": ann.get("kicks"), "anneal_accepted": ann.get("accepted"),
        "seeds_run": res["seeds_run"], "best_seed": res.get("best_seed"),
        "times_found": res.get("times_found"), "first_seed_within_0.3pct": first,
        "n_c": res.get("n_c"), "n_f": res.get("n_f"), "n_m": res.get("n_m"),
        "paper_n_c_n_f_n_m": None if t1 is None else "%d %d %d" % t1,
        "refine_shift_deg": (res.get("refinement") or {}).get("rms_shift_deg"),
        "wall_s": res["wall_s"],
    }


def fmt(v, spec):
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    return format(v, spec)


def main(argv=None):
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("--ns", type=spheres(3, 1000, "range"), default=DEFAULT_NS,
                   help=f"N, in 3..1000 (two spheres never jam; default {DEFAULT_NS})")
    p.add_argument("--workers", type=integer(1), default=2,
                   help="worker processes, at least 1; at most 2 are used (default 2)")
    a = p.parse_args(argv)
    ns = a.ns
    os.makedirs(os.path.join(OUT, "per_n"), exist_ok=True)
    t0 = time.time()
    results = {}

    def done(i, n, res):
        results[res["n"]] = res
        r = row_of(res)
        print(f"N={r['N']:3d} reached {fmt(r['reached_deg'], '.5f')} best-known "
              f"{fmt(r['best_known_deg'], '.5f')} deficit {fmt(r['deficit_pct'], '.4f')} % "
              f"seeds {r['seeds_run']} ({r['wall_s']:.0f} s)", flush=True)

    pool_map(run_one, sorted(ns, reverse=True), min(a.workers, 2), done)   # at most 2 (shared)
    # the table holds every N computed so far in OUT, not only this call's --ns (the README
    # makes it in parts: --ns 4-14, then --ns 15-30)
    import glob
    for path in glob.glob(os.path.join(OUT, "per_n", "N*.json")):
        with open(path) as fh:
            res = json.load(fh)
        results.setdefault(res["n"], res)
    rows = [row_of(results[n]) for n in sorted(results)]
    with open(os.path.join(OUT, "table.json"), "w") as fh:
        json.dump({"rows": rows, "settings": results[ns[0]]["settings"],
                   "total_wall_s": time.time() - t0}, fh, indent=1)
    with open(os.path.join(OUT, "table.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = ["| N | reached (deg) | best-known (deg) [ref] | deficit % | <= 0.3 % | drying frame "
             "deficit % | seeds-only deficit % | seeds run | first seed <= 0.3 % | found by | "
             "kicks (accepted) | n_c n_f n_m | paper Table 1 [ref] | time (s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        counts = " ".join(fmt(r[k], "d") for k in ("n_c", "n_f", "n_m"))
        lines.append(
            f"| {r['N']} | {fmt(r['reached_deg'], '.5f')} | {fmt(r['best_known_deg'], '.5f')} | "
            f"{fmt(r['deficit_pct'], '.4f')} | {fmt(r['within_0.3pct'], '')} | "
            f"{fmt(r['drying_frame_deficit_pct'], '.3f')} | "
            f"{fmt(r['seeds_only_deficit_pct'], '.4f')} | {r['seeds_run']} | "
            f"{fmt(r['first_seed_within_0.3pct'], 'd')} | {fmt(r['times_found'], 'd')} | "
            f"{fmt(r['anneal_kicks'], 'd')} ({fmt(r['anneal_accepted'], 'd')}) | "
            f"{counts} | {r['paper_n_c_n_f_n_m'] or '-'} | {r['wall_s']:.0f} |")
    with open(os.path.join(OUT, "table.md"), "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main, resumes=True))
