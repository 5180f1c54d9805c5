#!/usr/bin/env python
"""What the excluded volume's exponent floor buys: the same dryings with and without it.

Usage::

    python benchmarks/bench_exponent_floor.py --json benchmarks/results-exponent-floor.json

``forces.repulsion_expression`` floors the pair exponent ``z`` at its cutoff value (session
30). Inside the cutoff that changes nothing, and beyond it the pair is zeroed anyway. But the
CPU platform evaluates the expression for every pair of its neighbour blocks, and without the
floor ``exp(z)`` of the far pairs (``z ~ -1e3`` with ``p = 1e4``) underflows through
subnormal floats. The Reference platform's all-pairs form (N <= forces.ALL_PAIRS_MAX = 110) evaluates every pair.

Here both expressions run in one process, alternately, ``--repeat`` times each: the shipped
backend, and the same backend with the floor taken out of its force
(``setEnergyFunction`` and ``Context.reinitialize``). The cases are:

- complete default dryings of N = 9 and 30 at 90 deg (Reference, all pairs);
- N = 1000 at 90 deg from start coverage 0.45 for ``--steps`` volume steps, which crosses
  the critical volume at step ~101 (CPU platform, one thread).

Printed for each: the wall time, the final second moment, and whether the two expressions
gave the same frames. The JSON holds a list of records {"case", "expression", "wall_s",
"second_moment", "frames"}.
"""
from __future__ import annotations

import json
import sys
import time

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    from omm_colloid.forces import REPULSION_NAME, find_force
    from omm_colloid.protocol import (DryingSettings, OpenMMBackend,
                                      dry_or_stop as dry)   # a stop ends the loop
    from omm_colloid.system import Colloids
    from omm_colloid.script_options import integer, out_file


FLOORS = ("max(p_rep*(1-x), p_rep*(1-cut_rep))", "max(-p_rep*log(x), -p_rep*log(cut_rep))")
UNFLOORED = ("p_rep*(1-x)", "-p_rep*log(x)")


class Unfloored(OpenMMBackend):
    """The OpenMM backend with the exponent floor taken out of its excluded-volume force."""

    def __init__(self, colloids, settings):
        super().__init__(colloids, settings)
        _, force = find_force(self.system, REPULSION_NAME)
        expr = force.getEnergyFunction()
        for floored, plain in zip(FLOORS, UNFLOORED):
            expr = expr.replace(floored, plain)
        if "max(" in expr:
            raise RuntimeError(f"the floor is not in the expression: {expr}")
        force.setEnergyFunction(expr)
        self.context.reinitialize(preserveState=True)


def run(case, n, settings, unfloored):
    col = Colloids.uniform(n, 90.0)
    backend = (Unfloored if unfloored else OpenMMBackend)(col, settings)
    t = time.perf_counter()
    r = dry(col, settings, backend=backend)
    return {"case": case, "expression": "without floor" if unfloored else "shipped",
            "platform": backend.platform, "wall_s": round(time.perf_counter() - t, 2),
            "second_moment": r.second_moment, "frames": len(r.frames), "status": r.status}


def main(argv=None):
    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("--json", required=True, type=out_file)
    ap.add_argument("--repeat", type=integer(1), default=2)
    ap.add_argument("--steps", type=integer(1), default=108,
                    help="volume steps of the N = 1000 case")
    a = ap.parse_args(argv)
    cases = [("N = 9, complete", 9, DryingSettings()),
             ("N = 30, complete", 30, DryingSettings()),
             (f"N = 1000, {a.steps} steps", 1000,
              DryingSettings(start_coverage=0.45, max_steps=a.steps))]
    recs = []
    print("| case | platform | shipped s | without floor s | ratio | M (shipped) | same M |")
    print("|---|---|---|---|---|---|---|")
    for case, n, s in cases:
        mine = []
        for _ in range(a.repeat):
            for unfloored in (True, False):
                rec = run(case, n, s, unfloored)
                print(f"  {case}, {rec['expression']}: {rec['wall_s']} s", file=sys.stderr)
                mine.append(rec)
        recs += mine
        new = [r for r in mine if r["expression"] == "shipped"]
        old = [r for r in mine if r["expression"] != "shipped"]
        t_new = sum(r["wall_s"] for r in new) / len(new)
        t_old = sum(r["wall_s"] for r in old) / len(old)
        same = len({(r["second_moment"], r["frames"]) for r in mine}) == 1
        print(f"| {case} | {new[0]['platform']} | {t_new:.2f} | {t_old:.2f} | "
              f"{t_old / t_new:.2f} | {new[0]['second_moment']:.6f} | {'yes' if same else 'NO'} |",
              flush=True)
    with open(a.json, "w") as fh:
        json.dump(recs, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
