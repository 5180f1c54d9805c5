#!/usr/bin/env python
"""Where L-BFGS on the CPU platform (single precision) stops above its tolerance: does a
double-precision polish on the Reference platform finish the step, and at what cost?

Usage::

    python benchmarks/reference_polish.py -n 300 --after 30 --json polish-n300.json

Dries N identical spheres at 90 degrees with the OpenMM engine on the CPU platform (seed 0,
default parameters, no files written). On each of the ``--after`` steps after the critical
step whose relaxation ended with the largest force above the step's tolerance (the
single-precision noise floor, ``OpenMMBackend.relax``), the relaxed positions are copied
into a Reference Context of the same System and relaxed there by the same rounds
(``OpenMMBackend.relax`` with ``force_tol``, the double-precision rule); the drying goes on
with the CPU result. Prints, per such step, the CPU relaxation's wall time and largest force
against its tolerance, and the polish's wall time, L-BFGS iterations, minimiser calls,
largest force and its shape distance from the CPU state. Nothing of this is in the engine.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

sys.path.insert(0, str(Path(__file__).resolve().parent))

with script_imports():   # a Ctrl-C in them: one line, exit 130
    import numpy as np

    from omm_colloid.packing import shape_distance
    from omm_colloid.protocol import DryingSettings, OpenMMBackend, dry
    from omm_colloid.script_options import integer, out_file, spheres
    from omm_colloid.system import Colloids

    from profile_drying import CountIterations


class _Done(Exception):
    """Raised after the last compared step."""


class PolishedBackend(OpenMMBackend):
    def __init__(self, colloids, settings, after):
        super().__init__(colloids, settings)
        from dataclasses import replace
        self.ref = OpenMMBackend(colloids, replace(settings, platform="Reference"))
        self.ref.reporter = CountIterations()
        self.after, self.records, self.critical_step, self.step = after, [], None, 0

    def set_droplet(self, state):
        super().set_droplet(state)
        self.ref.set_droplet(state)

    def relax(self):
        self.step += 1
        t = time.perf_counter()
        pos, energy, fmax = super().relax()
        cpu_s = time.perf_counter() - t
        u = np.max(np.abs(np.linalg.norm(pos, axis=1) - self.state.d))
        if self.critical_step is None and u > self.settings.critical_tol:
            self.critical_step = self.step
        if self.critical_step is not None and self.step > self.critical_step:
            rec = {"step": self.step, "cpu_s": cpu_s, "cpu_max_force": fmax,
                   "cpu_tolerance": self.tolerance, "cpu_met": bool(fmax < self.tolerance)}
            if not rec["cpu_met"]:
                self.ref.set_positions(pos)
                n0, t = self.ref.reporter.n, time.perf_counter()
                rpos, _, rf = self.ref.relax()
                rec.update(polish_s=time.perf_counter() - t,
                           polish_iterations=self.ref.reporter.n - n0,
                           polish_rounds=self.ref.rounds, polish_max_force=rf,
                           polish_met=bool(rf < self.ref.tolerance),
                           shape_distance=float(shape_distance(pos, rpos)))
            self.records.append(rec)
            if self.step - self.critical_step >= self.after:
                raise _Done
        return pos, energy, fmax


def main(argv=None):
    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("-n", type=spheres(), default=300)
    ap.add_argument("--after", type=integer(1), default=30, help="steps after the critical step")
    ap.add_argument("--json", type=out_file)
    a = ap.parse_args(argv)
    colloids = Colloids.uniform(a.n, 90.0)
    s = DryingSettings(platform="CPU")
    t0 = time.perf_counter()
    b = PolishedBackend(colloids, s, a.after)
    try:
        dry(colloids, s, backend=b)
    except _Done:
        pass
    r = b.records
    print(f"N = {a.n}, critical step {b.critical_step}, {time.perf_counter() - t0:.0f} s in all")
    print("| step | CPU s | CPU largest force / tolerance | polish s | iterations | calls "
          "| polish largest force | shape distance |")
    print("|---|---|---|---|---|---|---|---|")
    for x in r:
        if x["cpu_met"]:
            continue
        print(f"| {x['step']} | {x['cpu_s']:.2f} | {x['cpu_max_force']:.3g} / "
              f"{x['cpu_tolerance']:.3g} | {x['polish_s']:.2f} | {x['polish_iterations']} "
              f"| {x['polish_rounds']} | {x['polish_max_force']:.3g} | {x['shape_distance']:.2g} |")
    bad = [x for x in r if not x["cpu_met"]]
    if bad:
        print(f"{len(bad)} of {len(r)} steps above their tolerance on CPU "
              f"({sum(x['cpu_s'] for x in r):.1f} s for all {len(r)}); the polish met 1e-4 on "
              f"{sum(x['polish_met'] for x in bad)}, in {sum(x['polish_s'] for x in bad):.1f} s")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"n": a.n, "critical_step": b.critical_step, "steps": r}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
