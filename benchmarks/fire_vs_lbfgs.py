#!/usr/bin/env python
"""FIRE against OpenMM's L-BFGS on the same volume steps of one drying (issue 6, tried).

Usage::

    python benchmarks/fire_vs_lbfgs.py -n 1000 --after 3 --json fire-n1000.json

Dries N identical spheres at 90 degrees with the OpenMM engine (seed 0, default parameters,
no files). Every step is relaxed by the engine's own minimiser (L-BFGS, ``relax()``), whose
result the drying goes on with. On the ``--after`` steps from the critical volume on (and on
every ``--before``-th step before it, if given) the same start is relaxed a second time, in a
second Context of the same System and platform, by FIRE (Bitzek et al., PRL 97, 170201
(2006), in the form of Guenole et al., Comput. Mater. Sci. 175, 109584 (2020): semi-implicit
Euler, unit masses) written as an OpenMM ``CustomIntegrator``, so one FIRE step is one force
evaluation with no Python in the loop. FIRE stops when the largest force on any particle is
below the tolerance L-BFGS met on that step (``force_tol``, raised by the single-precision
noise on the CPU platform) or after ``--max-fire`` steps. Each step and each velocity
component's move are capped at ``--maxmove`` (a): without the cap a trial step into a deep
overlap (the excluded volume is ~1e5 gamma_D a at 0.1 % overlap) throws particles away.

Prints one JSON record per compared step: wall time and iterations (L-BFGS, counted by a
``MinimizationReporter``) or steps (FIRE), the largest force and energy each reached, and
the scale-free shape distance and largest displacement between the two relaxed states.
"""
from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

sys.path.insert(0, str(Path(__file__).resolve().parent))

with script_imports():   # a Ctrl-C in them: one line, exit 130
    import numpy as np
    import openmm as mm

    from omm_colloid.forces import set_capillary_state
    from omm_colloid.packing import shape_distance
    from omm_colloid.protocol import DryingSettings, OpenMMBackend, dry
    from omm_colloid.system import Colloids
    from omm_colloid.script_options import integer, number, out_file, spheres

    from profile_drying import CountIterations


class _Done(Exception):
    """Raised once the last step to compare has been compared."""


#: FIRE 2.0's mixing parameter at the start and after every uphill step
ALPHA0 = 0.1


def fire_integrator(dt0, dtmax, maxmove, ndelay=5, finc=1.1, fdec=0.5, alpha0=ALPHA0,
                    falpha=0.99):
    """FIRE 2.0 as a CustomIntegrator; global ``nabove`` counts force components > ``tolc``."""
    it = mm.CustomIntegrator(dt0)
    for name, val in [("alpha", alpha0), ("npos", 0), ("P", 0), ("vn", 0), ("fn", 0),
                      ("nabove", 1), ("tolc", 0), ("dtmax", dtmax), ("dtmin", 0.02 * dt0),
                      ("maxmove", maxmove), ("up", 0)]:
        it.addGlobalVariable(name, val)
    it.addComputeSum("nabove", "step(abs(f) - tolc)")     # forces at the current positions
    it.addComputeSum("P", "f*v")
    it.addComputeGlobal("up", "1 - step(-P)")             # 1 while going downhill (P > 0)
    it.addComputeGlobal("npos", "up*(npos + 1)")
    grow = f"step(npos - {ndelay} - 0.5)"
    it.addComputeGlobal("dt", f"up*select({grow}, min(dt*{finc}, dtmax), dt)"
                              f" + (1 - up)*max(dt*{fdec}, dtmin)")
    it.addComputeGlobal("alpha", f"up*select({grow}, alpha*{falpha}, alpha) + (1 - up)*{alpha0}")
    it.beginIfBlock("up < 0.5")                            # uphill: half a step back, stop
    it.addComputePerDof("x", "x - max(-maxmove, min(maxmove, 0.5*dt*v))")
    it.addComputePerDof("v", "0")
    it.endBlock()
    it.addComputePerDof("v", "max(-maxmove/dt, min(maxmove/dt, v + dt*f/m))")
    it.addComputeSum("vn", "v*v")
    it.addComputeSum("fn", "f*f")
    it.addComputePerDof("v", "(1 - alpha)*v + alpha*f*sqrt(vn/max(fn, 1e-300))")
    it.addComputePerDof("x", "x + max(-maxmove, min(maxmove, dt*v))")
    return it


def _fmax(state):
    f = state.getForces(asNumpy=True)._value
    return float(np.sqrt(np.max(np.einsum("ij,ij->i", f, f))))


class CompareBackend(OpenMMBackend):
    """The OpenMM backend; chosen steps are relaxed once more by FIRE from the same start."""

    def __init__(self, colloids, settings, args):
        super().__init__(colloids, settings)
        self.args, self.reporter = args, CountIterations()
        self.fire = fire_integrator(args.dt0, args.dtmax, args.maxmove)
        self.fire_context = mm.Context(self.system, self.fire, self.context.getPlatform())
        self.records, self.critical_step, self.step = [], None, 0

    def set_droplet(self, state):
        self.state = state
        super().set_droplet(state)
        set_capillary_state(self.fire_context, self.capillary, state, self.settings.regularization)

    def fire_relax(self, start, tol):
        c, it = self.fire_context, self.fire
        c.setPositions(start)
        c.setVelocities(np.zeros_like(start))
        it.setStepSize(self.args.dt0)
        it.setGlobalVariableByName("alpha", ALPHA0)
        it.setGlobalVariableByName("npos", 0)
        it.setGlobalVariableByName("tolc", tol / math.sqrt(3.0))
        steps = 0
        while steps < self.args.max_fire:
            it.step(self.args.chunk)
            steps += self.args.chunk
            if it.getGlobalVariableByName("nabove") == 0 and \
                    _fmax(c.getState(getForces=True)) < tol:
                break
        st = c.getState(getPositions=True, getForces=True, getEnergy=True)
        return st.getPositions(asNumpy=True)._value, st.getPotentialEnergy()._value, _fmax(st), steps

    def relax(self):
        self.step += 1
        start = self.context.getState(getPositions=True).getPositions(asNumpy=True)._value
        n0, t = self.reporter.n, time.perf_counter()
        pos, energy, fmax = super().relax()
        t_lbfgs, iters = time.perf_counter() - t, self.reporter.n - n0
        u = np.max(np.abs(np.linalg.norm(pos, axis=1) - self.state.d))
        if self.critical_step is None and u > self.settings.critical_tol:
            self.critical_step = self.step
        after = self.critical_step is not None
        if (after and self.step - self.critical_step < self.args.after) or \
                (not after and self.args.before and self.step % self.args.before == 0):
            t = time.perf_counter()
            fpos, fenergy, ffmax, fsteps = self.fire_relax(start, max(self.tolerance, fmax))
            rec = {"step": self.step, "after_critical": after, "tolerance": self.tolerance,
                   "lbfgs_s": t_lbfgs,
                   "lbfgs_iterations": iters, "lbfgs_max_force": fmax, "lbfgs_energy": energy,
                   "fire_s": time.perf_counter() - t, "fire_steps": fsteps,
                   "fire_max_force": ffmax, "fire_energy": fenergy,
                   "shape_distance": float(shape_distance(pos, fpos)),
                   "max_displacement": float(np.max(np.linalg.norm(pos - fpos, axis=1)))}
            self.records.append(rec)
            print(json.dumps(rec), flush=True)
        if after and self.step - self.critical_step >= self.args.after - 1:
            raise _Done   # the last step to compare (--after 0: none past V_c) is done
        return pos, energy, fmax


def main(argv=None):
    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("-n", type=spheres(), default=1000)
    ap.add_argument("--after", type=integer(0), default=3, help="steps compared from V_c on")
    ap.add_argument("--before", type=integer(0), default=0,
                    help="compare every K-th step before V_c (0: none)")
    ap.add_argument("--dt0", type=number(gt=0.0), default=0.002, help="FIRE's first time step")
    ap.add_argument("--dtmax", type=number(gt=0.0), default=0.02,
                    help="FIRE's largest time step")
    ap.add_argument("--maxmove", type=number(gt=0.0), default=1e-3, help="cap on one move (a)")
    ap.add_argument("--chunk", type=integer(1), default=20, help="FIRE steps between checks")
    ap.add_argument("--max-fire", type=integer(1), default=30000,
                    help="FIRE steps per relaxation")
    ap.add_argument("--json", type=out_file)
    a = ap.parse_args(argv)
    if a.after == 0 and a.before == 0:
        ap.error("--after 0 with --before 0: no step to compare")
    if a.dtmax < a.dt0:
        ap.error(f"--dtmax {a.dtmax:g}: below --dt0 {a.dt0:g}")
    colloids = Colloids.uniform(a.n, 90.0)
    s = DryingSettings()
    b = CompareBackend(colloids, s, a)
    try:
        dry(colloids, s, backend=b)
    except _Done:
        pass
    print(f"N = {a.n}, platform {b.platform}, critical step {b.critical_step}")
    print("| step | L-BFGS s | iterations | FIRE s | FIRE steps | FIRE / L-BFGS wall | "
          "energy L-BFGS / FIRE | max force L-BFGS / FIRE / tolerance | shape distance |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in b.records:
        print(f"| {r['step']}{'' if r['after_critical'] else ' (before V_c)'} "
              f"| {r['lbfgs_s']:.2f} | {r['lbfgs_iterations']} | {r['fire_s']:.2f} "
              f"| {r['fire_steps']} | {r['fire_s'] / r['lbfgs_s']:.1f} "
              f"| {r['lbfgs_energy']:.4g} / {r['fire_energy']:.4g} "
              f"| {r['lbfgs_max_force']:.2g} / {r['fire_max_force']:.2g} / {r['tolerance']:.2g} "
              f"| {r['shape_distance']:.2g} |")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"n": a.n, "platform": b.platform, "critical_step": b.critical_step,
                       "settings": vars(a), "steps": b.records}, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
