#!/usr/bin/env python
"""Cost of a drying per volume step: OpenMM engine against the dense NumPy engine.

Usage::

    python benchmarks/bench_drying.py --quick --json bench-quick.json
    python benchmarks/bench_drying.py --json bench-full.json [--time-limit 900]

``--quick`` (a few minutes): for each case, a drying of N identical spheres at 90 degrees
(seed 0, default parameters, files written to a temporary folder) is timed over a fixed window
of ``--steps`` volume steps (default 20) around the critical volume: the ``steps/2`` steps just
before the critical step and the ``steps/2`` steps from it on (the critical step is the first
with ``max_i |u_i| > critical_tol``, as in :func:`omm_colloid.protocol.dry`); the run is cut
after the window. Cases: OpenMM at N = 100, 1000, 10000 and NumPy at N = 100, 1000.
Without ``--quick``: complete dryings with the OpenMM engine at N = 100, 1000, 10000; a run
longer than ``--time-limit`` seconds is cut and recorded with ``"completed": false``.

Every case runs in its own child process, one after the other in the same invocation, so
the ratios are measured on the same machine state and ``peak_rss_mb`` (``ru_maxrss`` of the
child) belongs to that case alone. The step time is wall time from one volume step to the
next: relaxation, analysis (contacts, overlap, angles, shape) and the DCD/CSV writes.

Output (``--json OUT``): a list of records ``{"engine", "platform", "n",
"seconds_per_volume_step", "volume_steps", "wall_s", "peak_rss_mb", ...}``; ``wall_s`` is the
whole child run (set-up and steps before the window included). A table goes to stdout.
"""
from __future__ import annotations

import argparse
import json
import os
import platform as _platform
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

QUICK_CASES = [("openmm", 100), ("openmm", 1000), ("openmm", 10000),
               ("numpy", 100), ("numpy", 1000)]
FULL_CASES = [("openmm", 100), ("openmm", 1000), ("openmm", 10000)]


class _Stop(Exception):
    """Raised by the timing proxy to cut a run after its window."""


class TimedBackend:
    """Proxy of a backend recording the wall time of every volume step.

    A step begins at ``set_droplet`` and ends at the next one (or when the run stops).
    ``window``: after the critical step plus ``after`` steps the next step raises _Stop.
    """

    def __init__(self, inner, critical_tol, after=None, time_limit=None):
        self.inner = inner
        self.topology = inner.topology
        self.critical_tol = critical_tol
        self.after = after
        self.time_limit = time_limit
        self.t0 = time.perf_counter()
        self.starts = []
        self.critical_step = None
        self.state = None
        self.stopped = None

    def set_positions(self, pos):
        self.inner.set_positions(pos)

    def set_droplet(self, state):
        now = time.perf_counter()
        if self.after is not None and self.critical_step is not None and \
                len(self.starts) >= self.critical_step + self.after:
            self.starts.append(now)
            self.stopped = "window done"
            raise _Stop
        if self.time_limit is not None and now - self.t0 > self.time_limit:
            self.starts.append(now)
            self.stopped = "time limit"
            raise _Stop
        self.starts.append(now)
        self.state = state
        self.inner.set_droplet(state)

    def relax(self):
        out = self.inner.relax()
        if self.critical_step is None:
            u = np.linalg.norm(out[0], axis=1) - self.state.d
            if np.max(np.abs(u)) > self.critical_tol:
                self.critical_step = len(self.starts) - 1
        return out

    def step_times(self):
        return np.diff(self.starts)


def run_case(engine, n, quick, steps, time_limit):
    """One case in this process; returns its record."""
    from omm_colloid import protocol
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.system import Colloids

    settings = DryingSettings(seed=0, engine=engine)
    holder = {}
    make = protocol.make_backend

    def make_timed(colloids, s):
        holder["b"] = TimedBackend(make(colloids, s), s.critical_tol,
                                   after=steps - steps // 2 if quick else None,
                                   time_limit=None if quick else time_limit)
        return holder["b"]

    protocol.make_backend = make_timed
    t0 = time.perf_counter()
    result = None
    with tempfile.TemporaryDirectory() as out:
        try:
            result = dry(Colloids.uniform(n, 90.0), settings, out_dir=out)
        except _Stop:
            pass
        wall = time.perf_counter() - t0
    b = holder["b"]
    inner = b.inner
    dt = b.step_times()
    rec = {"engine": engine, "platform": getattr(inner, "platform", "numpy (float64)"),
           "n": n, "mode": "quick" if quick else "full"}
    if quick:
        c = b.critical_step
        if c is None:
            raise RuntimeError(f"{engine} N={n}: critical volume not reached")
        lo = max(0, c - steps // 2)
        window = dt[lo:c + steps - steps // 2]
        rec.update(seconds_per_volume_step=float(np.mean(window)), volume_steps=int(len(window)),
                   window_first_step=int(lo), critical_step=int(c))
    else:
        rec.update(seconds_per_volume_step=float(np.mean(dt)), volume_steps=int(len(dt)),
                   completed=b.stopped is None,
                   status=result.status if result else "cut at time limit",
                   end_reason=result.end_reason if result else b.stopped,
                   second_moment=result.second_moment if result else None,
                   critical_step=b.critical_step)
    rec["wall_s"] = wall
    rec["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return rec


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="a fixed window of steps per case")
    ap.add_argument("--json", required=True, help="output file (list of records)")
    ap.add_argument("--steps", type=int, default=20, help="window of --quick (default 20)")
    ap.add_argument("--time-limit", type=float, default=1800.0,
                    help="cut a complete drying after this many seconds (default 1800)")
    ap.add_argument("--only", default=None, help="comma-separated engine:n cases to run")
    ap.add_argument("--case", default=None, help=argparse.SUPPRESS)  # engine:n:quick (child)
    a = ap.parse_args(argv)
    if a.case:
        engine, n, quick = a.case.split(":")
        rec = run_case(engine, int(n), quick == "1", a.steps, a.time_limit)
        with open(a.json, "w") as fh:
            json.dump(rec, fh)
        return 0
    cases = QUICK_CASES if a.quick else FULL_CASES
    if a.only:
        want = {tuple(x.split(":")) for x in a.only.split(",")}
        cases = [c for c in cases if (c[0], str(c[1])) in want]
    records = []
    for engine, n in cases:
        with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as tmp:
            path = tmp.name
        cmd = [sys.executable, os.path.abspath(__file__), "--json", path, "--steps",
               str(a.steps), "--time-limit", str(a.time_limit),
               "--case", f"{engine}:{n}:{int(a.quick)}"]
        p = subprocess.run(cmd)
        if p.returncode != 0:
            records.append({"engine": engine, "n": n, "error": f"exit {p.returncode}"})
        else:
            with open(path) as fh:
                records.append(json.load(fh))
        os.unlink(path)
        r = records[-1]
        print(json.dumps(r), flush=True)
        with open(a.json, "w") as fh:  # after every case, so a cut benchmark keeps its records
            json.dump(records, fh, indent=1)
    meta = {"machine": f"{_platform.machine()}, {os.cpu_count()} cores, "
                       f"{_platform.python_implementation()} {_platform.python_version()}"}
    print(f"\n{meta['machine']}\n| engine | platform | N | s / volume step | steps | wall s | "
          "peak RSS MB |\n|---|---|---|---|---|---|---|")
    for r in records:
        if "error" in r:
            print(f"| {r['engine']} | - | {r['n']} | {r['error']} | | | |")
            continue
        print(f"| {r['engine']} | {r['platform']} | {r['n']} | "
              f"{r['seconds_per_volume_step']:.4g} | {r['volume_steps']} | {r['wall_s']:.1f} | "
              f"{r['peak_rss_mb']:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
