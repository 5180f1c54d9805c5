#!/usr/bin/env python
"""Figure 5 of Lauga & Brenner (2004): N = 9 with n1 spheres at 160 deg and 9 - n1 at 20 deg.

A thin wrapper around :func:`omm_colloid.paper.fig5`: {n1, n2} = {2,7}, {4,5}, {6,3}, {8,1},
seeds 0..S-1, every run written to ``OUT/runs/`` (DCD, frames.csv, final.json);
``OUT/fig5.md`` (ours beside the paper's 27.706, 27.706, 29.780, 30.754, reference, and why they
differ), ``OUT/fig5.json``, ``OUT/fig5_wetting.png`` (the clusters coloured by contact angle).

With ``--engine evolver --start-above-critical X`` the OpenMM engine's runs come first and the
Surface Evolver runs begin at their frames at X times the critical volume (``--start-from``,
README "Surface Evolver engine"); ``--mixtures 8,1 2,7`` runs only those. A rerun reads back
the runs already finished under ``OUT/runs/`` and resumes interrupted ones.

Usage: python runs/fig5_wetting.py [--out runs/out/fig5] [--seeds 3] [--workers 2]
       [--engine openmm|evolver] [--dv 0.01] [--start-above-critical X]
       [--mixtures N1,N2 [N1,N2 ...]]
"""
from __future__ import annotations

import os
import sys

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    from omm_colloid.paper import FIG5_MIXTURES, fig5
    from omm_colloid.protocol import ENGINES
    from omm_colloid.script_options import (WORKERS_HELP, check_out_dir, integer, need_evolver,
                                            number, setting, setting_range)


def main(argv=None):
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "out", "fig5"))
    ap.add_argument("--seeds", type=integer(1), default=3,
                    help="seeds 0..S-1 per mixture, S at least 1 (default 3)")
    ap.add_argument("--workers", type=integer(1), default=os.cpu_count() or 1, help=WORKERS_HELP)
    ap.add_argument("--engine", default="openmm", choices=["openmm", *ENGINES])
    ap.add_argument("--dv", type=setting("dv"), default=None,
                    help=f"relative volume step, in {setting_range('dv')} (default 0.01)")
    ap.add_argument("--start-above-critical", type=number(gt=0.0), default=None, metavar="X",
                    help="engine other than openmm: begin at the OpenMM run's frame at X V_c")
    ap.add_argument("--mixtures", nargs="+", default=None, metavar="N1,N2",
                    help="only these of " + " ".join(f"{a},{b}" for a, b in FIG5_MIXTURES))
    a = ap.parse_args(argv)
    mixtures = FIG5_MIXTURES
    if a.mixtures:
        known = {f"{m1},{m2}": (m1, m2) for m1, m2 in FIG5_MIXTURES}
        bad = [m for m in a.mixtures if m.replace(" ", "") not in known]
        if bad:
            ap.error(f"--mixtures {bad[0]}: not one of {', '.join(known)}")
        mixtures = tuple(known[m.replace(" ", "")] for m in a.mixtures)
    x = a.start_above_critical
    if x is not None and not (x > 0 and x != float("inf")):
        ap.error(f"--start-above-critical {x}: need a positive number")
    if x is not None and a.engine == "openmm":
        ap.error("--start-above-critical: only with an engine other than openmm")
    if a.engine == "evolver":
        need_evolver(ap)
    check_out_dir(ap, a.out)
    settings = {"dv": a.dv} if a.dv else None
    s = fig5(a.out, tuple(range(a.seeds)), settings, a.engine, a.workers,
             start_above_critical=x, mixtures=mixtures)
    with open(os.path.join(a.out, "fig5.md")) as fh:
        sys.stdout.write(fh.read())
    return 0 if s else 1


if __name__ == "__main__":
    sys.exit(quiet_pipe(main, resumes=True))
