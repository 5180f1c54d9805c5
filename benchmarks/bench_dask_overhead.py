#!/usr/bin/env python
"""What a Dask worker adds to the same runs: CPU time inside and around each task.

Usage: python benchmarks/bench_dask_overhead.py [--workers 1] [--json OUT]

The 64 runs of ``bench_sweep.py`` (N = 3..6 x 60, 90, 120, 150 deg x seeds 0..3), first in a
loop in this process, then as tasks on a ``LocalCluster`` of ``--workers`` single-threaded
workers (``omm_colloid.sweep.local_cluster``, as ``omm-colloid sweep`` starts it). Every
run records its wall time, the CPU time of the thread that ran it (``time.thread_time``) and
of its whole process (``time.process_time``: with Dask, also the worker's event loop and
monitors). With one worker nothing runs side by side, so the differences are Dask's own cost,
not the two vCPUs' contention that ``bench_sweep.py`` also contains.
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
import time

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    from omm_colloid.sweep import local_cluster, make_jobs, run_one, start_method
    from omm_colloid.script_options import integer, out_file


def timed_run(job, out):
    """``run_one`` with (wall s, this thread's CPU s, this process's CPU s)."""
    t, c, p = time.perf_counter(), time.thread_time(), time.process_time()
    run_one(job, out)
    return time.perf_counter() - t, time.thread_time() - c, time.process_time() - p


def main(argv=None):
    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("--workers", type=integer(1), default=1)
    ap.add_argument("--json", type=out_file)
    a = ap.parse_args(argv)
    from distributed import Client
    jobs = make_jobs([3, 4, 5, 6], [60.0, 90.0, 120.0, 150.0], [0, 1, 2, 3])
    with tempfile.TemporaryDirectory() as tmp:
        series = [timed_run(j, os.path.join(tmp, "series", j["key"])) for j in jobs]
        t = time.perf_counter()
        cluster = local_cluster(a.workers)
        client = Client(cluster)
        up = time.perf_counter() - t
        futs = [client.submit(timed_run, j, os.path.join(tmp, "dask", j["key"]), pure=False)
                for j in jobs]
        dask = client.gather(futs)
        done = time.perf_counter() - t
        client.close()
        cluster.close()
        total = time.perf_counter() - t
    col = lambda rows, i: sum(r[i] for r in rows)  # noqa: E731
    rec = {"workers": a.workers, "runs": len(jobs), "start_method": start_method(),
           "series": {"wall_s": col(series, 0), "thread_cpu_s": col(series, 1),
                      "process_cpu_s": col(series, 2)},
           "dask": {"wall_s": col(dask, 0), "thread_cpu_s": col(dask, 1),
                    "process_cpu_s": col(dask, 2), "cluster_up_s": up,
                    "until_all_results_s": done, "with_close_s": total},
           "load_average_end": os.getloadavg()[0]}
    print(json.dumps(rec, indent=1))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rec, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
