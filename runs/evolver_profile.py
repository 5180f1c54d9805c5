"""Where the Surface Evolver engine's time goes (issue 8: the cost of each engine).

Runs the first ``--steps`` volume steps of one drying with the Evolver engine, timing every
command sent to Evolver by kind (the surface part of a relaxation round, ``hessian_seek``,
the first relaxation with the centres fixed, the reads of the state). Then, on the surface
reached (dumped and reloaded, so every measurement starts from the same state): the cost of
one energy evaluation (``recalc``), and of one ``hessian_seek`` with the sphere centres
optimising (as in the engine's rounds) and with them fixed.

Why the two differ: Evolver fills the Hessian rows of optimising parameters by finite
differences (``optparamhess`` in its hessian.c): two gradient evaluations per parameter,
and four energy evaluations for every pair of parameters, so P = 3 (N - 1) centre
coordinates cost about 2 P (P - 1) energy evaluations per Newton step, growing as N^2 while
the surface's own Hessian is analytic and sparse.

The drying's progress bar goes to stderr (``--quiet``: none).

    python runs/evolver_profile.py --n 6 --angle 30 --steps 8 --out runs/out/evolver_profile
"""
import json
import os
import sys
import time
from collections import defaultdict

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    from omm_colloid import evolver
    from omm_colloid.protocol import DryingSettings
    from omm_colloid.protocol import dry as protocol_dry
    from omm_colloid.system import Colloids
    from omm_colloid.script_options import (angle, check_out_dir, evolver_options, integer,
                                            need_evolver, spheres)


def kind(cmd, fixed=False):
    """The kind of an Evolver command string sent by the engine; ``fixed``: whether the
    sphere centres are fixed when it runs (the reduced scheme's rounds fix them and move
    them from Python, so their ``hessian_seek`` is the surface's alone)."""
    if "hessian_seek" in cmd:
        return f"hessian_seek (centres {'fixed' if fixed else 'optimising'})"
    if "conj_grad on; g" in cmd:
        return "surface part of a round (CG, mesh upkeep)"
    if cmd.startswith("g "):
        return "first relaxation, centres fixed (settle)"
    if cmd.startswith(("printf", "foreach")):
        return "reading the state"
    return "other (setting volume, centres, directions)"


def fixed_after(cmd, fixed):
    """Whether the centres are fixed after ``cmd`` (its ``fix``/``unfix`` commands, in order)."""
    for part in cmd.split(";"):
        part = part.strip()
        if part.startswith("fix "):
            fixed = True
        elif part.startswith("unfix "):
            fixed = False
    return fixed


class TimedSession(evolver.EvolverSession):
    """An EvolverSession that adds each command's wall time to ``TimedSession.seconds``."""
    seconds = defaultdict(float)
    calls = defaultdict(int)
    fixed = False   # whether the centres are fixed (fix/unfix commands seen so far)

    def run(self, commands):
        # a round is sent as one string: time its surface part and its Newton step apart
        if "conj_grad on; g" in commands and "; hessian_seek" in commands:
            head, tail = commands.split("; hessian_seek", 1)
            self.run(head)
            return self.run("hessian_seek" + tail)
        k = kind(commands, fixed_after(commands.split("hessian_seek")[0], self.fixed))
        t = time.perf_counter()
        out = super().run(commands)
        TimedSession.seconds[k] += time.perf_counter() - t
        TimedSession.calls[k] += 1
        self.fixed = fixed_after(commands, self.fixed)
        return out


class DumpingBackend(evolver.Backend):
    """The engine's Backend, dumping its surface to ``dump_path`` before it closes."""
    dump_path = None

    def close(self):
        if self.session is not None and self.dump_path:
            self.session.run(f'dump "{self.dump_path}"')
        super().close()


def state_costs(path, n, repeat=100):
    """Seconds per energy evaluation and per hessian_seek (centres optimising / fixed) on
    the dumped surface ``path``, each seek from the reloaded state."""
    s = evolver.EvolverSession(path)
    s.run("conj_grad off; g 1")   # Evolver sets the pressures only in an iteration
    counts = s.values(["vertex_count", "facet_count"])
    t = time.perf_counter()
    s.run(f"for (inx := 1; inx <= {repeat}; inx += 1) recalc")
    per_eval = (time.perf_counter() - t) / repeat
    fix, _ = evolver._fix_commands(n)
    seek = {}
    for label, setup in (("optimising", ""), ("fixed", fix)):
        s.run(f'replace_load "{path}"')
        s.run("conj_grad off; g 1" + (f"; {setup}" if setup else ""))
        t = time.perf_counter()
        s.run("hessian_seek")
        seek[label] = time.perf_counter() - t
    s.close()
    p = 3 * (n - 1)
    return {"vertices": int(counts[0]), "facets": int(counts[1]),
            "energy_evaluation_s": per_eval, "hessian_seek_centres_optimising_s":
            seek["optimising"], "hessian_seek_centres_fixed_s": seek["fixed"],
            "centre_parameters": p, "parameter_pair_evaluations": 2 * p * (p - 1)}


def main(argv=None):
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=spheres(), default=6)
    ap.add_argument("--angle", type=angle, default=30.0)
    ap.add_argument("--steps", type=integer(0), default=8)
    ap.add_argument("--seed", type=integer(0), default=0)
    ap.add_argument("--options", type=evolver_options, default="{}", help="engine options, JSON")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "out",
                                                  "evolver_profile"))
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    a = ap.parse_args(argv)
    if a.steps < 1:
        ap.error(f"--steps {a.steps}: must be at least 1")
    need_evolver(ap, a.options.get("binary"))
    check_out_dir(ap, a.out)
    col = Colloids.uniform(a.n, a.angle)
    s = DryingSettings(engine="evolver", seed=a.seed)
    backend = DumpingBackend(col, s, {**a.options, "max_steps": a.steps})
    backend.dump_path = os.path.abspath(os.path.join(a.out, "last_state.fe"))
    evolver.EvolverSession = TimedSession   # the backend opens its session on the 1st step
    t = time.perf_counter()
    try:
        r = protocol_dry(col, s, out_dir=os.path.join(a.out, "run"), backend=backend,
                         progress=not a.quiet)
    finally:
        evolver.EvolverSession = TimedSession.__mro__[1]
    wall = time.perf_counter() - t
    costs = state_costs(backend.dump_path, a.n)
    rec = {"n": a.n, "angle": a.angle, "seed": a.seed, "steps": r.volume_steps,
           "rounds": sum(backend.rounds), "wall_s": wall,
           "seconds_by_kind": dict(TimedSession.seconds),
           "calls_by_kind": dict(TimedSession.calls), "on_the_last_state": costs}
    with open(os.path.join(a.out, "profile.json"), "w") as fh:
        json.dump(rec, fh, indent=2)
    print(f"N = {a.n}, {a.angle:g} deg: {rec['steps']} volume steps, {rec['rounds']} rounds, "
          f"{wall:.1f} s")
    for k, v in sorted(TimedSession.seconds.items(), key=lambda kv: -kv[1]):
        print(f"  {v:8.2f} s  {100 * v / wall:5.1f} %  {TimedSession.calls[k]:5d} calls  {k}")
    c = costs
    print(f"on the last state ({c['vertices']} vertices, {c['facets']} facets): one energy "
          f"evaluation {1e3 * c['energy_evaluation_s']:.2f} ms; hessian_seek "
          f"{c['hessian_seek_centres_optimising_s']:.2f} s with the {c['centre_parameters']} "
          f"centre coordinates optimising, {c['hessian_seek_centres_fixed_s']:.2f} s with them "
          f"fixed; the parameter pairs alone need {c['parameter_pair_evaluations']} energy "
          f"evaluations")
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
