#!/usr/bin/env python
"""The relaxation rounds at large N: does lowering the minimiser's RMS target pay?

Usage::

    python benchmarks/relax_rounds.py -n 2000 --every 20 --after 20 --json rounds-n2000.json

OpenMM's minimiser stops when the RMS of the particles' forces is below its tolerance;
``OpenMMBackend.relax`` asks for ``0.1 force_tol`` and checks the largest force, which from
N = 101 on can stay above ``force_tol`` with the RMS met. Before ``TIGHTEN_RMS`` the further
rounds were called with the same target; now the target is lowered
(``OpenMMBackend.relax``). This script dries N identical spheres at 90 degrees with the
OpenMM engine (seed 0, default parameters, no files written) and relaxes each compared
step twice from the same start in the same Context: first by the rule before
(``TIGHTEN_RMS = False``), then by the shipped rule, with which the drying goes on. Compared
are every ``--every``-th step before the critical volume and the ``--after`` steps after the
critical step.

Prints a Markdown table, one row per compared step: wall time, L-BFGS iterations (counted by
a ``MinimizationReporter``), minimiser calls, the largest force against the step's tolerance
for each rule, how often the shipped rule lowered its target, and the scale-free shape
distance between the two relaxed states; then totals by phase. ``--json`` writes the records
(also during the run, so a killed run keeps what it compared). The run is cut after
``--time-limit`` seconds.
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
    from omm_colloid.script_options import integer, number, out_file, spheres
    from omm_colloid.system import Colloids

    from profile_drying import CountIterations


class _Done(Exception):
    """Raised once the last step to compare has been compared (or at the time limit)."""


class TwoRuleBackend(OpenMMBackend):
    """The OpenMM backend; compared steps are relaxed by the old rule first, from the same start."""

    def __init__(self, colloids, settings, every, after, time_limit, save):
        super().__init__(colloids, settings)
        self.every, self.after, self.save = every, after, save
        self.deadline = time.perf_counter() + time_limit
        self.reporter = CountIterations()
        self.records, self.critical_step, self.step = [], None, 0

    def _timed(self, tighten):
        self.TIGHTEN_RMS = tighten
        n0, t = self.reporter.n, time.perf_counter()
        pos, energy, fmax = super().relax()
        return pos, {"s": time.perf_counter() - t, "iterations": self.reporter.n - n0,
                     "rounds": self.rounds, "tightened": self.tightened, "max_force": fmax,
                     "tolerance": self.tolerance, "met": bool(fmax < self.tolerance),
                     "energy": energy}

    def relax(self):
        if time.perf_counter() > self.deadline:
            raise _Done
        self.step += 1
        compare = (self.critical_step is not None
                   or (self.step - 1) % self.every == 0)
        old_pos = old = None
        if compare:
            start = self._positions(self.context.getState(getPositions=True))
            old_pos, old = self._timed(False)
            self.set_positions(start)
        pos, new = self._timed(True)
        u = np.max(np.abs(np.linalg.norm(pos, axis=1) - self.state.d))
        if self.critical_step is None and u > self.settings.critical_tol:
            self.critical_step = self.step
        if compare:
            phase = "before" if self.critical_step is None else "after"
            self.records.append({"step": self.step, "phase": phase, "old": old, "new": new,
                                 "shape_distance": float(shape_distance(pos, old_pos))})
            self.save(self)
        if self.critical_step is not None and self.step - self.critical_step >= self.after:
            raise _Done
        return pos, new["energy"], new["max_force"]


def summary(records):
    """Totals by phase: {phase: {rule: {s, iterations, met, steps}}}."""
    out = {}
    for ph in ("before", "after"):
        r = [x for x in records if x["phase"] == ph]
        if r:
            out[ph] = {rule: {"steps": len(r), "s": sum(x[rule]["s"] for x in r),
                              "iterations": sum(x[rule]["iterations"] for x in r),
                              "met": sum(x[rule]["met"] for x in r)}
                       for rule in ("old", "new")}
    return out


def main(argv=None):
    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("-n", type=spheres(), default=2000)
    ap.add_argument("--every", type=integer(1), default=20,
                    help="compare every K-th step before the critical volume")
    ap.add_argument("--after", type=integer(1), default=20,
                    help="steps compared after the critical step")
    ap.add_argument("--time-limit", type=number(gt=0.0), default=3600.0)
    ap.add_argument("--json", type=out_file)
    a = ap.parse_args(argv)
    colloids = Colloids.uniform(a.n, 90.0)
    s = DryingSettings()
    t0 = time.perf_counter()

    def save(b):
        if a.json:
            with open(a.json, "w") as fh:
                json.dump({"n": a.n, "platform": b.platform, "critical_step": b.critical_step,
                           "wall_s": time.perf_counter() - t0, "steps": b.records,
                           "summary": summary(b.records)}, fh, indent=1)

    b = TwoRuleBackend(colloids, s, a.every, a.after, a.time_limit, save)
    try:
        dry(colloids, s, backend=b)
    except _Done:
        pass
    save(b)
    print(f"N = {a.n}, platform {b.platform}, critical step {b.critical_step}, "
          f"{time.perf_counter() - t0:.0f} s in all")
    print("| step | s old | s new | iterations old | iterations new | calls old | calls new "
          "| largest force / tolerance old | new | lowered | shape distance |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for x in b.records:
        o, n = x["old"], x["new"]
        print(f"| {x['step']}{'' if x['phase'] == 'before' else ' (after V_c)'} "
              f"| {o['s']:.2f} | {n['s']:.2f} | {o['iterations']} | {n['iterations']} "
              f"| {o['rounds']} | {n['rounds']} | {o['max_force']:.3g} / {o['tolerance']:.3g} "
              f"| {n['max_force']:.3g} / {n['tolerance']:.3g} | {n['tightened']} "
              f"| {x['shape_distance']:.2g} |")
    for ph, d in summary(b.records).items():
        o, n = d["old"], d["new"]
        print(f"{ph} V_c, {o['steps']} steps: old {o['s']:.1f} s, {o['iterations']} "
              f"iterations, {o['met']} met the tolerance; new {n['s']:.1f} s, "
              f"{n['iterations']} iterations, {n['met']} met")
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
