"""An experiment, not adopted: relaxing the Surface Evolver engine without letting Evolver
optimise the sphere centres (issue 8; README "Where an Evolver step's time goes").

Evolver's Newton step over optimising parameters fills their Hessian rows by finite
differences, ~2 P (P - 1) energy evaluations for P = 3 (N - 1) centre coordinates, which is
65-85 % of an Evolver step (``runs/evolver_profile.py``). This scheme keeps the centres fixed
in Evolver and moves them from Python. Each round:

1. the surface relaxed with the centres fixed (CG, mesh upkeep, Evolver's Newton step of the
   surface alone, whose Hessian is analytic and cheap);
2. the reduced gradient ``G = dU/dc - p dV/dc`` over the centres of spheres 2..N by central
   differences (step ``h``), each sphere moved with its contact line, ``p`` the droplet's
   pressure (the volume constraint's multiplier), so that ``G`` is the derivative of the
   energy minimised over the surface (envelope theorem);
3. the step ``-K^-1 G`` with ``K`` = the analytic Hessian of U_R plus a BFGS estimate of the
   capillary part (started at ``2 pi gamma_D``), its eigenvalues floored at a tenth of that,
   each sphere's move capped at ``max_move``.

The step ends when ``max |G| < gtol`` and the round changed U by < ``etol``. With
``--polish`` the centres are then freed and Evolver's own Newton step over the surface and the
centres together (``hessian_seek``) is repeated until it lowers U by < ``etol`` (at most
``max_polish`` times): the reduced rounds do the large moves cheaply, the exact Hessian the
soft tangential modes that BFGS converges slowly. The same protocol, guards and outputs as the
engine (``Backend._check_step``). The script runs the case with this scheme and with the
engine's own, one after the other, and prints both.

    python runs/evolver_reduced.py --n 9 --angle 90 --steps 6 --options '{"steric_shell": 0.05}'
    python runs/evolver_reduced.py --n 9 --angle 90 --steps 6 --polish --gtol 1e-2 \
        --options '{"steric_shell": 0.05}'
"""
import argparse
import json
import math
import os
import sys
import time

import numpy as np

from omm_colloid import evolver
from omm_colloid.cli import quiet_pipe
from omm_colloid.protocol import DryingSettings, EngineStop
from omm_colloid.protocol import dry as protocol_dry
from omm_colloid.system import Colloids


def repulsion_hessian(c, radii, eps, p):
    """Hessian (3N x 3N, gamma_D) of ``U_R = eps sum exp(p (1 - r/d0))``, d0 = a_i + a_j."""
    n = len(c)
    H = np.zeros((3 * n, 3 * n))
    for i in range(n):
        for j in range(i + 1, n):
            d = c[i] - c[j]
            r = np.linalg.norm(d)
            d0 = radii[i] + radii[j]
            u = eps * math.exp(p * (1.0 - r / d0))
            e = np.outer(d, d) / r ** 2
            B = (p / d0) ** 2 * u * e - p / d0 * u / r * (np.eye(3) - e)
            for k, m, sign in ((i, i, 1), (j, j, 1), (i, j, -1), (j, i, -1)):
                H[3 * k:3 * k + 3, 3 * m:3 * m + 3] += sign * B
    return H


class ReducedBackend(evolver.Backend):
    """The engine's Backend with the rounds above instead of Evolver's joint Newton step."""

    h = 1e-5          # finite-difference step of the reduced gradient (a)
    gtol = 1e-3       # largest reduced force left at the end of a step (gamma_D a)
    k0 = 2 * math.pi  # the capillary stiffness the BFGS estimate starts from (gamma_D)
    max_move = 0.05   # largest centre move per round (a)
    polish = False    # end each step with Evolver's joint Newton steps (--polish)
    max_polish = 5    # at most this many of them

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.polish_steps = []   # joint Newton steps per volume step (--polish)

    def reduced_gradient(self):
        n, h = self.colloids.n, self.h
        cmd = []
        for i in range(2, n + 1):
            for ax in "xyz":
                for step in (h, -2 * h, h):     # +h, -h, back
                    cmd.append(f"c{ax}{i} := c{ax}{i} + ({step:.17g}); foreach vertex ommv "
                               f"where on_constraint {i} do ommv.{ax} := ommv.{ax} + "
                               f"({step:.17g}); recalc; "
                               'printf "@G %.17g %.17g\\n", total_energy, body[1].volume')
        out = self.session.run("; ".join(cmd))
        v = np.array([[float(x) for x in l.split()[1:3]] for l in out if l.startswith("@G")])
        v = v.reshape(-1, 3, 2)
        pressure = self.session.values(["body[1].pressure"])[0]
        return ((v[:, 0, 0] - v[:, 1, 0]) - pressure * (v[:, 0, 1] - v[:, 1, 1])) / (2 * h)

    def _relax(self):
        o, n = self.opt, self.colloids.n
        t0 = time.time()
        fix, unfix = evolver._fix_commands(n)
        e_old = self.session.values(["total_energy"])[0]
        if not self.rounds and o["settle"]:
            e_old = self._settle(e_old)
        self.session.run(fix)
        radii = np.broadcast_to(np.asarray(self.a, float), (n,))
        if not hasattr(self, "B"):
            self.B = self.k0 * np.eye(3 * (n - 1))
        G_prev = s_prev = None
        self.converged = False
        for k in range(o["max_rounds"]):
            self.session.run(f"conj_grad on; g {o['surface_iters']}; {o['mesh_upkeep']}; g 5; "
                             "hessian_seek; conj_grad off")
            e = self.session.values(["total_energy"])[0]
            if not math.isfinite(e):
                raise EngineStop("Surface Evolver: non-finite energy")
            c = self._read_centres()
            G = self.reduced_gradient()
            H_R = repulsion_hessian(c, radii, o["eps"], o["p"])[3:, 3:]
            if G_prev is not None:   # BFGS on the capillary part: y less the U_R part
                y = G - G_prev - H_R @ s_prev
                sy = s_prev @ y
                if sy > 1e-12 * (s_prev @ s_prev):
                    Bs = self.B @ s_prev
                    self.B += np.outer(y, y) / sy - np.outer(Bs, Bs) / (s_prev @ Bs)
            if np.max(np.abs(G)) < self.gtol and abs(e - e_old) < o["etol"]:
                self.converged = True
                break
            e_old = e
            w, V = np.linalg.eigh(0.5 * (H_R + self.B + (H_R + self.B).T))
            step = -(V @ ((V.T @ G) / np.maximum(w, 0.1 * self.k0))).reshape(-1, 3)
            longest = np.max(np.linalg.norm(step, axis=1))
            if longest > self.max_move:
                step *= self.max_move / longest
            self._move(np.vstack([np.zeros(3), step]))
            G_prev, s_prev = G, step.ravel()
        self.session.run(unfix)
        self.n_rounds = k + 1
        self.n_polish = 0
        if self.polish:
            e, _, self.n_polish, ok = self._repeat("hessian_seek", self.max_polish, e)
            self.converged = self.converged and ok
        self.polish_steps.append(self.n_polish)
        self.n_iterations = 0
        self.rounds.append(self.n_rounds)
        self.unconverged_steps += not self.converged
        self.wall_evolver += time.time() - t0
        return self._check_step(e)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=9)
    ap.add_argument("--angle", type=float, default=90.0)
    ap.add_argument("--steps", type=int, default=6, help="volume steps (0: to the end)")
    ap.add_argument("--gtol", type=float, default=ReducedBackend.gtol)
    ap.add_argument("--polish", action="store_true",
                    help="end each step with Evolver's joint Newton steps (see above)")
    ap.add_argument("--only", choices=["reduced", "engine"], default=None,
                    help="run one of the two schemes only")
    ap.add_argument("--options", default="{}", help="engine options, JSON")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "out",
                                                  "evolver_reduced"))
    a = ap.parse_args(argv)
    col = Colloids.uniform(a.n, a.angle)
    s = DryingSettings(engine="evolver", seed=0)
    opts = {**json.loads(a.options), "max_steps": a.steps or None}
    ReducedBackend.gtol, ReducedBackend.polish = a.gtol, a.polish
    for name, cls in (("reduced", ReducedBackend), ("engine", evolver.Backend)):
        if a.only and name != a.only:
            continue
        b = cls(col, s, opts)
        t = time.time()
        r = protocol_dry(col, s, out_dir=os.path.join(a.out, name), backend=b)
        last = r.frames[-1]
        print(f"{name:8s} {time.time() - t:7.1f} s  {len(r.frames) - 1} steps  "
              f"{sum(b.rounds)} rounds  {b.unconverged_steps} unconverged  "
              f"{sum(getattr(b, 'polish_steps', []))} polishing Newton steps  "
              f"U = {last['energy']:.7f}  M = {last['second_moment']:.5f}  "
              f"{r.status}: {r.end_reason}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
