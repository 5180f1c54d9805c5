#!/usr/bin/env python
"""Figure 3 of Lauga & Brenner (2004): N = 9, second moment against droplet volume.

A thin wrapper around :func:`omm_colloid.paper.fig3`: one drying run (N = 9, 90 deg, seed S),
written to ``OUT/runs/`` (DCD, frames.csv, final.json); ``OUT/fig3_evolution.png`` (M against V
with the critical M = 27 and minimal-moment 25.899 reference lines and snapshots read back from
the DCD), ``OUT/fig3.md`` and ``OUT/fig3.json`` (M at the critical packing and at the end).

Usage: python runs/fig3_evolution.py [--out runs/out/fig3] [--seed 0]
"""
from __future__ import annotations

import os
import sys

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    from omm_colloid.paper import fig3
    from omm_colloid.script_options import check_out_dir, integer


def main(argv=None):
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "out", "fig3"))
    ap.add_argument("--seed", type=integer(0), default=0)
    a = ap.parse_args(argv)
    check_out_dir(ap, a.out)
    s = fig3(a.out, a.seed, workers=1)
    print(f"M_critical = {s['M_critical']:.4f} (paper, reference: 27), M_final = "
          f"{s['M_final']:.4f} (paper, reference: 25.899 theory, 25.946 simulation); "
          f"V_c = {s['V_critical']:.4f} a^3; files in {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main, resumes=True))
