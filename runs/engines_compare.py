#!/usr/bin/env python
"""The two engines side by side: OpenMM and the dense NumPy/SciPy engine, N = 3..14.

Each N (identical spheres, 90 degrees, seed 0, default parameters) is dried once with each
engine; the final second moments must agree within 0.2 % (the same packing). Writes
``OUT/engines_compare.json`` and ``OUT/engines_compare.md`` (the table) and prints the table.

Usage: python runs/engines_compare.py [--out runs/out/engines_compare] [--workers 2]
       [--n 3-14] [--seed 0]
"""
from __future__ import annotations

import os

# one thread per process: two worker processes with multi-threaded BLAS oversubscribe the
# cores (measured: the NumPy engine's N = 3 drying took 53 s instead of 1.6 s)
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import sys

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    from omm_colloid.output import atomic_write_text, write_json
    from omm_colloid.paper import pool_map
    from omm_colloid.protocol import DryingSettings, dry_or_stop as dry   # a stop ends the loop
    from omm_colloid.reference import PAPER_TABLE2
    from omm_colloid.system import Colloids
    from omm_colloid.script_options import check_out_dir, integer, spheres

SAME = 2e-3


def _run(job):
    n, engine, seed = job
    r = dry(Colloids.uniform(n, 90.0), DryingSettings(seed=seed, engine=engine))
    return {"n": n, "engine": engine, "status": r.status, "end_reason": r.end_reason,
            "second_moment": r.second_moment, "n_contacts": r.n_contacts,
            "n_frames": len(r.frames), "wall_s": r.wall_s,
            "critical_min_angle_deg": r.critical["min_angle_deg"] if r.critical else None}


def main(argv=None):
    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="runs/out/engines_compare")
    ap.add_argument("--workers", type=integer(1), default=2)
    ap.add_argument("--n", type=spheres(form="range"), default="3-14")
    ap.add_argument("--seed", type=integer(0), default=0)
    a = ap.parse_args(argv)
    check_out_dir(ap, a.out)
    ns = a.n
    jobs = [(n, e, a.seed) for n in ns for e in ("openmm", "numpy")]
    # a stop signal stops the workers too (their dryings end after the step) and the script
    res = []

    def done(i, job, r):
        res.append(r)
        print(f"[{i}/{len(jobs)}] N = {r['n']} {r['engine']}: M = {r['second_moment']:.4f} "
              f"({r['wall_s']:.1f} s)", file=sys.stderr, flush=True)

    pool_map(_run, jobs, a.workers, done)
    by = {(r["n"], r["engine"]): r for r in res}
    rows = []
    for n in ns:
        o, p = by[(n, "openmm")], by[(n, "numpy")]
        rel = abs(p["second_moment"] - o["second_moment"]) / o["second_moment"]
        rows.append({"n": n, "M_openmm": o["second_moment"], "M_numpy": p["second_moment"],
                     "rel_diff": rel, "same": rel <= SAME,
                     "contacts_openmm": o["n_contacts"], "contacts_numpy": p["n_contacts"],
                     "frames_openmm": o["n_frames"], "frames_numpy": p["n_frames"],
                     "wall_openmm_s": o["wall_s"], "wall_numpy_s": p["wall_s"],
                     "M_paper_model": PAPER_TABLE2[n][1] if n in PAPER_TABLE2 else None})
    lines = [f"Engines compared: N identical spheres at 90 deg, seed {a.seed}, default "
             "parameters; same packing = final M within 0.2 %.", "",
             "| N | M OpenMM (a^2) | M NumPy (a^2) | rel. diff | same | contacts O/N | "
             "frames O/N | wall O/N (s) | M_m paper |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['n']} | {r['M_openmm']:.4f} | {r['M_numpy']:.4f} | "
                     f"{r['rel_diff']:.1e} | {'yes' if r['same'] else 'NO'} | "
                     f"{r['contacts_openmm']}/{r['contacts_numpy']} | "
                     f"{r['frames_openmm']}/{r['frames_numpy']} | "
                     f"{r['wall_openmm_s']:.1f}/{r['wall_numpy_s']:.1f} | "
                     f"{r['M_paper_model'] if r['M_paper_model'] is not None else ''} |")
    n_same = sum(r["same"] for r in rows)
    lines += ["", f"{n_same} of {len(rows)} N give the same packing with both engines."]
    text = "\n".join(lines) + "\n"
    os.makedirs(a.out, exist_ok=True)
    write_json(os.path.join(a.out, "engines_compare.json"), {"rows": rows, "runs": res})
    atomic_write_text(os.path.join(a.out, "engines_compare.md"), text)
    print(text)
    return 0 if n_same == len(rows) else 1


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
