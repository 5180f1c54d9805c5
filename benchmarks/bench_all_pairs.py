#!/usr/bin/env python
"""The Reference platform's two forms of the excluded volume in whole dryings (``ALL_PAIRS_MAX``).

Usage::

    python benchmarks/bench_all_pairs.py --json results-all-pairs.json [--n 150,200] [--repeat 2]
                                         [--caps 200,110]

For each N: identical spheres at 90 deg, seed 0, start coverage 0.45, the default protocol on
the Reference platform, dried to 6 volume steps past the critical volume, once for each value of
:data:`omm_colloid.forces.ALL_PAIRS_MAX` in ``--caps`` (the all-pairs ``CustomBondForce`` up to
that N, the neighbour-listed ``CustomNonbondedForce`` above it), alternately, ``--repeat``
times, in this process. Records ``{"n", "all_pairs_max", "rep", "frames", "critical_frame",
"wall_s", "second_moment", "critical_second_moment"}``; a table of the best times goes to
stdout. ``benchmarks/bench_small.py --pairs`` times one evaluation of each form alone.
"""
from __future__ import annotations

import json
import sys
import time

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    import omm_colloid.protocol as protocol
    from omm_colloid.system import Colloids
    from omm_colloid.script_options import int_list, integer, out_file, spheres


def main(argv=None):
    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", required=True, type=out_file)
    ap.add_argument("--n", type=spheres(form="list"), default="150,200")
    ap.add_argument("--repeat", type=integer(1), default=2)
    ap.add_argument("--caps", type=int_list(0), default="200,110",
                    help="values of ALL_PAIRS_MAX to compare")
    args = ap.parse_args(argv)
    caps = args.caps
    shipped = protocol.ALL_PAIRS_MAX
    recs = []
    try:
        for n in args.n:
            col = Colloids.uniform(n, 90.0)
            first = protocol.dry_or_stop(col, protocol.DryingSettings(stop_at_critical=True,
                                                              start_coverage=0.45))
            steps = first.critical["frame"] + 6
            for rep in range(args.repeat):
                for cap in caps:
                    protocol.ALL_PAIRS_MAX = cap   # read by OpenMMBackend when it builds
                    t0 = time.perf_counter()
                    r = protocol.dry_or_stop(col, protocol.DryingSettings(max_steps=steps,
                                                                  start_coverage=0.45))
                    rec = {"n": n, "all_pairs_max": cap, "rep": rep, "frames": len(r.frames),
                           "critical_frame": r.critical["frame"] if r.critical else None,
                           "wall_s": round(time.perf_counter() - t0, 2),
                           "second_moment": r.second_moment,
                           "critical_second_moment": (r.critical["second_moment"]
                                                      if r.critical else None)}
                    recs.append(rec)
                    print(json.dumps(rec), file=sys.stderr, flush=True)
    finally:
        protocol.ALL_PAIRS_MAX = shipped
        with open(args.json, "w") as fh:
            json.dump({"shipped_all_pairs_max": shipped, "records": recs}, fh, indent=2)
    print("| N | ALL_PAIRS_MAX | form | frames | critical frame | best wall s | M at the end |")
    print("|---|---|---|---|---|---|---|")
    for n in dict.fromkeys(r["n"] for r in recs):
        for cap in caps:
            rs = [r for r in recs if r["n"] == n and r["all_pairs_max"] == cap]
            if rs:
                b = min(rs, key=lambda r: r["wall_s"])
                form = "all pairs" if n <= cap else "neighbour list"
                print(f"| {n} | {cap} | {form} | {b['frames']} | {b['critical_frame']} | "
                      f"{b['wall_s']:.2f} | {b['second_moment']:.6f} |")


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
