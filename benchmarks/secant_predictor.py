#!/usr/bin/env python
"""A secant predictor for the jammed volume steps (issue 6, tried): fewer L-BFGS iterations?

Usage::

    python benchmarks/secant_predictor.py -n 1000 --after 12 --json predictor-n1000.json

Dries N identical spheres at 90 degrees with the OpenMM engine (seed 0, default parameters,
no files). Each step is relaxed by the engine's own ``relax()`` from the engine's start (the
last relaxed positions, kicked on every ``saddle_kick_every``-th step), and the drying goes
on with that result. On the ``--after`` steps past the critical volume, the same step is
relaxed first in a second Context of the same System and platform from the predicted start
``start + f (x_{k-1} - x_{k-2})`` (``f`` = ``--factor``; the two last relaxed states), the
continuation method's secant predictor, which costs nothing where the cluster moves smoothly
from step to step. Both relaxations meet the same per-step tolerance rule (the noise floor
of the single-precision platforms, ``OpenMMBackend.relax``).

Prints a Markdown table, one row per compared step: iterations (counted by a
``MinimizationReporter``) and wall time of each start, the largest displacement of the
previous step (how far the secant reaches), and the scale-free shape distance between the
two relaxed states; then the totals and their ratio.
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
    import openmm as mm

    from omm_colloid.packing import shape_distance
    from omm_colloid.protocol import DryingSettings, OpenMMBackend, _platform_for, dry
    from omm_colloid.script_options import integer, number, out_file, spheres
    from omm_colloid.system import Colloids

    from profile_drying import CountIterations


class _Done(Exception):
    """Raised once the last step to compare has been compared."""


class PredictorBackend(OpenMMBackend):
    """The OpenMM backend; the steps past V_c are relaxed once more from the secant start."""

    def __init__(self, colloids, settings, after, factor):
        super().__init__(colloids, settings)
        self.after, self.factor = after, factor
        self.reporter = CountIterations()
        plat, props = _platform_for(settings.platform, colloids.n, settings.minimizer,
                                    settings.threads)
        self.own = self.context
        self.other = mm.Context(self.system, mm.VerletIntegrator(1e-3), plat, props)
        self.last, self.records, self.critical_step, self.step = [], [], None, 0

    def set_droplet(self, state):
        for c in (self.other, self.own):   # the parent's set_droplet acts on self.context
            self.context = c
            super().set_droplet(state)

    def _timed_relax(self):
        n0, t = self.reporter.n, time.perf_counter()
        pos, energy, fmax = super().relax()
        return pos, energy, fmax, self.reporter.n - n0, time.perf_counter() - t

    def relax(self):
        self.step += 1
        rec = None
        if self.critical_step is not None and len(self.last) == 2:
            start = self._positions(self.context.getState(getPositions=True))
            jump = self.last[1] - self.last[0]
            self.context = self.other
            self.set_positions(start + self.factor * jump)
            ppos, penergy, pfmax, pit, ps = self._timed_relax()
            self.context = self.own
            rec = {"step": self.step, "predicted_iterations": pit, "predicted_s": ps,
                   "predicted_energy": penergy, "predicted_max_force": pfmax,
                   "previous_step_max_move": float(np.max(np.linalg.norm(jump, axis=1)))}
        pos, energy, fmax, it, s = self._timed_relax()
        if rec is not None:
            rec.update(iterations=it, s=s, energy=energy, max_force=fmax,
                       tolerance=self.tolerance,
                       shape_distance=float(shape_distance(pos, ppos)))
            self.records.append(rec)
        u = np.max(np.abs(np.linalg.norm(pos, axis=1) - self.state.d))
        if self.critical_step is None and u > self.settings.critical_tol:
            self.critical_step = self.step
        self.last = (self.last + [np.array(pos)])[-2:]
        if self.critical_step is not None and self.step - self.critical_step >= self.after:
            raise _Done
        return pos, energy, fmax


def main(argv=None):
    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("-n", type=spheres(), default=1000)
    ap.add_argument("--after", type=integer(1), default=12, help="steps compared past V_c")
    ap.add_argument("--factor", type=number(), default=1.0,
                    help="secant factor f (1: the last step's move again)")
    ap.add_argument("--json", type=out_file)
    a = ap.parse_args(argv)
    colloids = Colloids.uniform(a.n, 90.0)
    s = DryingSettings()
    t0 = time.perf_counter()
    b = PredictorBackend(colloids, s, a.after, a.factor)
    try:
        dry(colloids, s, backend=b)
    except _Done:
        pass
    wall = time.perf_counter() - t0
    r = b.records
    print(f"N = {a.n}, platform {b.platform}, critical step {b.critical_step}, "
          f"secant factor {a.factor:g}, {wall:.0f} s in all")
    print("| step | iterations (engine start) | iterations (secant start) | s (engine) "
          "| s (secant) | previous step's largest move (a) | shape distance |")
    print("|---|---|---|---|---|---|---|")
    for x in r:
        print(f"| {x['step']} | {x['iterations']} | {x['predicted_iterations']} "
              f"| {x['s']:.2f} | {x['predicted_s']:.2f} | {x['previous_step_max_move']:.3f} "
              f"| {x['shape_distance']:.2g} |")
    it, pit = sum(x["iterations"] for x in r), sum(x["predicted_iterations"] for x in r)
    ts, ps = sum(x["s"] for x in r), sum(x["predicted_s"] for x in r)
    if r:
        print(f"| all {len(r)} | {it} | {pit} | {ts:.1f} | {ps:.1f} | | |")
        print(f"secant / engine start: iterations {pit / it:.2f}, wall {ps / ts:.2f}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"n": a.n, "platform": b.platform, "critical_step": b.critical_step,
                       "factor": a.factor, "wall_s": wall, "steps": r}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
