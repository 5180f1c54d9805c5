#!/usr/bin/env python
"""Complete small dryings: the OpenMM engine against the NumPy engine (issue 9).

Usage::

    python benchmarks/bench_small.py --json bench-small.json [--n 4,9,14,30] [--repeat 1]
                                     [--pairs | --pairs-only] [--quiet]

For every N: one complete drying of N identical spheres at 90 degrees, seed 0, the default
parameters (fixed 1 % volume steps, saddle kick), with the OpenMM engine and then the NumPy
engine, in this process (so the ratio is measured on the same machine state), no files
written (``out_dir=None``, as a sweep's inner loop runs), one thread each (BLAS/OpenMP
threads limited to 1 before NumPy is imported; OpenMM's Reference platform is serial). ``wall_s`` is the best of
``--repeat`` runs, set-up (System, Context) and the final Hessian check included.

``--pairs`` also times one force evaluation of the excluded volume alone on the Reference
platform, neighbour-listed ``CustomNonbondedForce`` against the all-pairs ``CustomBondForce``
(:func:`omm_colloid.forces.all_pairs_repulsion`), N = 9 .. 400, at a random start and at the
critical volume (median of 3): the measurement behind ``forces.ALL_PAIRS_MAX``.
``--pairs-only`` skips the dryings.

Records (``--json OUT``): ``{"engine", "n", "wall_s", "volume_steps", "final_second_moment",
"status"}`` (and ``pairs``: ``{"n", "nonbonded_start_us", "all_pairs_start_us",
"nonbonded_critical_us", "all_pairs_critical_us"}``). Tables go to stdout; one line per
drying and per ``--pairs`` N to stderr as each ends (``--quiet``: none).
"""
from __future__ import annotations

import os

# one core, as the target says: no BLAS/OpenMP threads for the NumPy engine either
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import json
import platform
import sys
import time

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    import numpy as np
    import openmm as mm

    from omm_colloid.forces import all_pairs_repulsion, make_repulsion_force
    from omm_colloid.geometry import DropletState, radius_for_coverage
    from omm_colloid.protocol import DryingSettings, dry_or_stop as dry   # a stop ends the loop
    from omm_colloid.system import Colloids, random_start
    from omm_colloid.script_options import integer, out_file, spheres


def one(n, engine, repeat):
    best = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        r = dry(Colloids.uniform(n, 90.0), DryingSettings(seed=0, engine=engine))
        wall = time.perf_counter() - t0
        if best is None or wall < best[0]:
            best = (wall, r)
    wall, r = best
    return {"engine": engine, "n": n, "wall_s": round(wall, 3),
            "volume_steps": max(1, r.volume_steps),
            "final_second_moment": r.second_moment, "status": r.status}


#: N of the ``--pairs`` table
PAIR_N = (9, 14, 30, 60, 100, 110, 120, 150, 200, 400)


def _time_evaluations(ctx, pos, k):
    """Microseconds per force-and-energy evaluation of ``ctx`` at ``pos`` (median of 3)."""
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(k):
            ctx.setPositions(pos)
            ctx.getState(getForces=True, getEnergy=True)
        times.append((time.perf_counter() - t0) / k * 1e6)
    return round(float(np.median(times)), 1)


def pair_cost(n):
    """Microseconds per evaluation of the excluded volume alone, both forms (Reference), at a
    random start (coverage 0.4: few pairs within the cutoff) and at the critical volume of a
    drying (seed 0, 90 deg, start coverage 0.45: the jammed shell, where a drying's steps cost)."""
    col = Colloids.uniform(n)
    st = DropletState(radius_for_coverage(0.4, col.a, col.theta_deg), col.a, col.theta_deg)
    states = {"start": random_start(col, st.d, st.psi, np.random.default_rng(0)),
              "critical": np.asarray(dry(col, DryingSettings(stop_at_critical=True,
                                                              start_coverage=0.45)).positions)}
    out = {"n": n}
    nb = make_repulsion_force(col.a)
    for key, force in (("nonbonded_us", nb), ("all_pairs_us", all_pairs_repulsion(nb))):
        s = mm.System()
        for _ in range(n):
            s.addParticle(1.0)
        s.addForce(force)
        ctx = mm.Context(s, mm.VerletIntegrator(1e-3), mm.Platform.getPlatformByName("Reference"))
        k = max(20, 20000 // n)
        for state, pos in states.items():
            ctx.setPositions(pos)
            ctx.getState(getForces=True, getEnergy=True)     # warm-up
            out[f"{key[:-3]}_{state}_us"] = _time_evaluations(ctx, pos, k)
    return out


def main(argv=None):
    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", required=True, type=out_file)
    ap.add_argument("--n", type=spheres(form="list"), default="4,9,14,30")
    ap.add_argument("--repeat", type=integer(1), default=1)
    ap.add_argument("--pairs", action="store_true")
    ap.add_argument("--pairs-only", action="store_true", help="only the --pairs table")
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    args = ap.parse_args(argv)
    ns = [] if args.pairs_only else args.n
    dry(Colloids.uniform(3, 90.0))  # warm-up: imports, OpenMM plugin loading
    recs = []
    for n in ns:
        for engine in ("openmm", "numpy"):
            rec = one(n, engine, args.repeat)
            recs.append(rec)
            if not args.quiet:
                print(f"N={n:3d} {engine:7s} {rec['wall_s']:8.2f} s {rec['volume_steps']:5d} "
                      f"steps M={rec['final_second_moment']:.4f}", file=sys.stderr, flush=True)
    pairs = []
    for n in PAIR_N if args.pairs or args.pairs_only else ():
        t0 = time.perf_counter()
        pairs.append(pair_cost(n))
        if not args.quiet:
            p = pairs[-1]
            print(f"pairs N={n:3d} {time.perf_counter() - t0:8.2f} s critical: neighbour list "
                  f"{p['nonbonded_critical_us']} us, all pairs {p['all_pairs_critical_us']} us",
                  file=sys.stderr, flush=True)
    with open(args.json, "w") as fh:
        json.dump({"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                               "processor": platform.processor() or platform.machine(),
                               "openmm": mm.version.full_version,
                               "load_average": os.getloadavg()},
                   "records": recs, "pairs": pairs}, fh, indent=2)
    if recs:
        print("| N | engine | wall (s) | volume steps | final M | NumPy / OpenMM |")
        print("|---|---|---|---|---|---|")
    by = {(r["n"], r["engine"]): r for r in recs}
    for r in recs:
        ratio = by[(r["n"], "numpy")]["wall_s"] / by[(r["n"], "openmm")]["wall_s"]
        print(f"| {r['n']} | {r['engine']} | {r['wall_s']:.2f} | {r['volume_steps']} | "
              f"{r['final_second_moment']:.4f} | {ratio:.1f}x |")
    if pairs:
        print("\n| N | start: neighbour list (us) | start: all pairs (us) | critical: neighbour "
              "list (us) | critical: all pairs (us) | critical: all pairs / neighbour list |")
        print("|---|---|---|---|---|---|")
        for p in pairs:
            print(f"| {p['n']} | {p['nonbonded_start_us']} | {p['all_pairs_start_us']} | "
                  f"{p['nonbonded_critical_us']} | {p['all_pairs_critical_us']} | "
                  f"{p['all_pairs_critical_us'] / p['nonbonded_critical_us']:.2f} |")


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
