"""The Surface Evolver engine's ``"reduced"`` scheme (the default since session 11) beside its
``"newton"`` scheme (issue 8; runs/EVOLVER_RECORD.md, "Where an Evolver step's time goes").

Evolver's Newton step over optimising parameters fills their Hessian rows by finite
differences, ~2 P (P - 1) energy evaluations for P = 3 (N - 1) centre coordinates, which is
65-85 % of an Evolver step (``runs/evolver_profile.py``). The ``"reduced"`` scheme
(``omm_colloid.evolver.Backend``, option ``scheme``) keeps the centres fixed in Evolver during
its rounds and moves them from Python with the reduced gradient and a BFGS estimate of the
capillary Hessian, then polishes each step with at most ``polish`` joint Newton steps. This
script runs one case with both schemes, one after the other, in one process (so their wall
times are comparable), and prints both; each drying's progress bar goes to stderr
(``--quiet``: none).

    python runs/evolver_reduced.py --n 9 --angle 90 --steps 6 --options '{"steric_shell": 0.05}'
    python runs/evolver_reduced.py --n 4 --steps 0            # the whole drying
    python runs/evolver_reduced.py --n 9 --steps 6 --polish 0 --gtol 1e-3   # session 9's form
"""
import os
import sys
import time

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    from omm_colloid import evolver
    from omm_colloid.protocol import DryingSettings, stop_if_interrupted
    from omm_colloid.system import Colloids
    from omm_colloid.script_options import (angle, check_out_dir, evolver_options, integer,
                                            need_evolver, number, spheres)


def main(argv=None):
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=spheres(), default=9)
    ap.add_argument("--angle", type=angle, default=90.0)
    ap.add_argument("--steps", type=integer(0), default=6, help="volume steps (0: to the end)")
    ap.add_argument("--gtol", type=number(gt=0.0),
                    default=evolver.EVOLVER_DEFAULTS["reduced_gtol"],
                    help="reduced_gtol of the reduced scheme (gamma_D a)")
    ap.add_argument("--polish", type=integer(0), default=evolver.EVOLVER_DEFAULTS["polish"],
                    help="at most this many joint Newton steps ending each reduced step")
    ap.add_argument("--only", choices=["reduced", "newton"], default=None,
                    help="run one of the two schemes only")
    ap.add_argument("--options", type=evolver_options, default="{}",
                    help="engine options of both runs, JSON")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "out",
                                                  "evolver_reduced"))
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    a = ap.parse_args(argv)
    need_evolver(ap, a.options.get("binary"))
    check_out_dir(ap, a.out)
    col = Colloids.uniform(a.n, a.angle)
    s = DryingSettings(engine="evolver", seed=0)
    base = {**a.options, "max_steps": a.steps or None}
    schemes = {"reduced": {"scheme": "reduced", "reduced_gtol": a.gtol, "polish": a.polish},
               "newton": {"scheme": "newton"}}
    for name, extra in schemes.items():
        if a.only and name != a.only:
            continue
        t = time.time()
        r = stop_if_interrupted(evolver.dry(col, s, out_dir=os.path.join(a.out, name),
                                            options={**base, **extra}, progress=not a.quiet))
        ex, last = r.evolver, r.frames[-1]
        print(f"{name:8s} {time.time() - t:7.1f} s  {r.volume_steps} steps  "
              f"{sum(ex['rounds_per_step'])} rounds  {ex['unconverged_steps']} unconverged  "
              f"{sum(ex['polish_steps_per_step'])} polishing Newton steps  "
              f"U = {last['energy']:.7f}  M = {last['second_moment']:.5f}  "
              f"{r.status}: {r.end_reason}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
