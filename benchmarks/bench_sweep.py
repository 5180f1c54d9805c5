#!/usr/bin/env python
"""A sweep of 64 small runs on 2 Dask workers against the same 64 runs in series.

Grid: N = 3..6 x contact angles 60, 90, 120, 150 deg x seeds 0..3 (64 runs, OpenMM engine,
default parameters). In series: :func:`omm_colloid.sweep.run_one` in a loop in this process.
On Dask: :func:`omm_colloid.sweep.run_sweep` on a ``LocalCluster`` of ``--workers``
single-threaded workers (cluster start-up included), into a fresh folder. Both write every
run's files. The workers start as :func:`omm_colloid.sweep.start_method` says (``fork`` on
Linux; ``OMM_COLLOID_START_METHOD=spawn`` for Dask's default). Prints and writes (``--json
OUT``) the two wall times and their ratio, and checks that both give the same second moments.

Progress on stderr (``--quiet``: none): a bar over the series' runs, then
:func:`~omm_colloid.sweep.run_sweep`'s own.

Usage: python benchmarks/bench_sweep.py --json bench-sweep.json [--workers 2] [--quiet]
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
import time

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    from tqdm import tqdm

    from omm_colloid.sweep import make_jobs, run_one, run_sweep, start_method
    from omm_colloid.script_options import integer, out_file


def main(argv=None):
    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", required=True, type=out_file)
    ap.add_argument("--workers", type=integer(1), default=2)
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    a = ap.parse_args(argv)
    jobs = make_jobs([3, 4, 5, 6], [60.0, 90.0, 120.0, 150.0], [0, 1, 2, 3])
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        series = {j["key"]: run_one(j, os.path.join(tmp, "series", j["key"]))
                  for j in tqdm(jobs, unit="run", file=sys.stderr, desc="series",
                                disable=a.quiet)}   # as run_sweep's bar
        t_series = time.perf_counter() - t
        t = time.perf_counter()
        rows = run_sweep(jobs, os.path.join(tmp, "dask"), workers=a.workers,
                         progress=not a.quiet)
        t_dask = time.perf_counter() - t
    same = all(abs(float(r["second_moment"]) - series[r["key"]]["second_moment"])
               <= 1e-9 * series[r["key"]]["second_moment"] for r in rows)
    rec = {"runs": len(jobs), "workers": a.workers, "start_method": start_method(),
           "series_s": t_series, "dask_s": t_dask,
           "ratio": t_dask / t_series, "same_results": same,
           "completed": sum(r["status"] == "completed" for r in rows),
           "cpu_count": os.cpu_count(), "load_average_end": os.getloadavg()[0]}
    with open(a.json, "w") as fh:
        json.dump(rec, fh, indent=1)
    print(json.dumps(rec))
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
