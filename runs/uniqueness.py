#!/usr/bin/env python
"""Uniqueness of the final packings (Lauga & Brenner 2004: unique for 10 <= theta <= 170 deg).

A thin wrapper around :func:`omm_colloid.paper.uniqueness`: N x contact angle x seed drying
runs (written to ``OUT/runs/``), the fraction of seeds giving the modal packing per (N, angle)
(``compare_packings`` of the final clusters), ``OUT/uniqueness.md``, ``OUT/uniqueness.json`` and
the heat map ``OUT/uniqueness.png``.

Usage: python runs/uniqueness.py [--out runs/out/uniqueness] [--ns 3-14]
       [--angles 10,50,90,130,170] [--seeds 3] [--workers 2]
"""
from __future__ import annotations

import os
import sys

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    from omm_colloid.paper import uniqueness
    from omm_colloid.script_options import (WORKERS_HELP, angle_list, check_out_dir, integer,
                                            spheres)


def main(argv=None):
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "out", "uniqueness"))
    ap.add_argument("--ns", type=spheres(form="range"), default="3-14", help="N, at least 2 (default 3-14)")
    ap.add_argument("--angles", type=angle_list, default="10,50,90,130,170",
                    help="contact angles, degrees in (0, 180) (default 10,50,90,130,170)")
    ap.add_argument("--seeds", type=integer(1), default=3,
                    help="seeds 0..S-1 per cell, S at least 1 (default 3)")
    ap.add_argument("--workers", type=integer(1), default=os.cpu_count() or 1, help=WORKERS_HELP)
    a = ap.parse_args(argv)
    check_out_dir(ap, a.out)
    uniqueness(a.out, a.ns, a.angles, tuple(range(a.seeds)), a.workers)
    with open(os.path.join(a.out, "uniqueness.md")) as fh:
        sys.stdout.write(fh.read())
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main, resumes=True))
