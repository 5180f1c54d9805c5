#!/usr/bin/env python
"""Where one drying spends its time: every volume step's relaxation, timed and counted.

Usage::

    python benchmarks/profile_drying.py -n 1000 --time-limit 600 --json profile-n1000.json

Dries N identical spheres at 90 degrees with the OpenMM engine (seed 0, default parameters,
``--start-coverage`` as given, no files written) and records, for every volume step, the
wall time of the relaxation (s), the L-BFGS iterations of OpenMM's minimiser (counted by a
``MinimizationReporter``; its Python callback costs < 2 % at N = 1000), the minimiser calls
(rounds, at most ``max_relax_rounds``), the largest force after it and the tolerance it met
(raised above ``force_tol`` by the measured single-precision noise on the CPU platform), the
largest offset from the interface ``max_offset`` (a; the critical volume is passed where it
exceeds ``critical_tol``) and the step's second moment. The run is cut after
``--time-limit`` seconds. Prints a summary by phase (before the critical volume, the critical
step and the three after it, the rest) and writes the records (``--json``; also during the
run, at most every ``SAVE_EVERY_S`` seconds, so a killed run keeps the steps it timed).
The drying's progress bar goes to stderr (``--quiet``: none).
"""
from __future__ import annotations

import json
import sys
import time

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    import numpy as np
    import openmm as mm

    from omm_colloid.packing import second_moment
    from omm_colloid.protocol import DryingSettings, OpenMMBackend, dry
    from omm_colloid.system import Colloids
    from omm_colloid.script_options import number, out_file, spheres


#: seconds of wall time between two saves of the records during the run
SAVE_EVERY_S = 60.0


class _Cut(Exception):
    """Raised to end the run at the time limit."""


class CountIterations(mm.MinimizationReporter):
    """Counts the minimiser's iterations; never stops it."""

    def __init__(self):
        super().__init__()
        self.n = 0

    def report(self, iteration, x, grad, args):
        self.n += 1
        return False


class ProfiledBackend(OpenMMBackend):
    """The OpenMM backend, recording each relaxation (and cutting the run at a time limit)."""

    def __init__(self, colloids, settings, time_limit, save=None):
        super().__init__(colloids, settings)
        self.reporter = CountIterations()
        self.records, self.t0, self.time_limit = [], time.perf_counter(), time_limit
        self.save, self.saved_at = save, self.t0   # save(records, status): during the run
        self.R, self.d = None, None

    def set_droplet(self, state):
        self.R, self.d = float(state.R), state.d
        super().set_droplet(state)

    def relax(self):
        if time.perf_counter() - self.t0 > self.time_limit:
            raise _Cut
        n0, t = self.reporter.n, time.perf_counter()
        pos, energy, fmax = super().relax()
        u = np.abs(np.linalg.norm(pos, axis=1) - self.d)
        self.records.append({"seconds": time.perf_counter() - t, "iterations": self.reporter.n - n0,
                             "rounds": self.rounds, "tightened": self.tightened,
                             "max_force": fmax, "tolerance": self.tolerance,
                             "droplet_radius": self.R, "max_offset": float(np.max(u)),
                             "second_moment": float(second_moment(pos))})
        if self.save and time.perf_counter() - self.saved_at > SAVE_EVERY_S:
            self.save(self.records, "running")
            self.saved_at = time.perf_counter()
        return pos, energy, fmax


def main(argv=None):
    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("-n", type=spheres(), default=1000)
    ap.add_argument("--start-coverage", type=number(gt=0.0, lt=1.0), default=0.3)
    ap.add_argument("--time-limit", type=number(gt=0.0), default=600.0)
    ap.add_argument("--json", type=out_file)
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    a = ap.parse_args(argv)
    colloids = Colloids.uniform(a.n, 90.0)
    s = DryingSettings(start_coverage=a.start_coverage)
    t = time.perf_counter()

    def critical_step(rec):
        return next((k for k, x in enumerate(rec) if x["max_offset"] > s.critical_tol), None)

    def save(rec, status, wall=None):
        with open(a.json, "w") as fh:
            json.dump({"n": a.n, "platform": b.platform,
                       "wall_s": time.perf_counter() - t if wall is None else wall,
                       "status": status, "critical_step": critical_step(rec), "steps": rec},
                      fh, indent=1)

    b = ProfiledBackend(colloids, s, a.time_limit, save if a.json else None)
    status = "cut at the time limit"
    try:
        r = dry(colloids, s, backend=b, progress=not a.quiet)
        status = f"{r.status}: {r.end_reason}"
    except _Cut:
        pass
    wall = time.perf_counter() - t
    rec = b.records
    crit = critical_step(rec)
    phases = ([("before V_c", 0, crit), ("critical step + 3", crit, crit + 4),
               ("after", crit + 4, len(rec))] if crit is not None else [("before V_c", 0, len(rec))])
    print(f"N = {a.n}, platform {b.platform}: {len(rec)} volume steps in {wall:.1f} s ({status}); "
          f"critical step {crit}")
    print("| phase | steps | s | s / step | iterations / step | steps at the round limit |")
    print("|---|---|---|---|---|---|")
    for name, lo, hi in phases:
        part = rec[lo:hi]
        if not part:
            continue
        sec = sum(x["seconds"] for x in part)
        it = sum(x["iterations"] for x in part)
        lim = sum(x["rounds"] == s.max_relax_rounds for x in part)
        print(f"| {name} | {len(part)} | {sec:.1f} | {sec / len(part):.3g} | {it / len(part):.0f} "
              f"| {lim} |")
    if a.json:
        save(rec, status, wall)
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
