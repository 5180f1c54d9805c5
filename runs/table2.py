#!/usr/bin/env python
"""Table 2 of Lauga & Brenner (2004): final second moments for N = 3..14, ours beside theirs.

A thin wrapper around :func:`omm_colloid.paper.table2`. Runs ``omm_colloid.dry`` for every N
(seeds 0..S-1, contact angle 90 deg, the default parameters), writes each run (DCD,
frames.csv, final.json) under ``OUT/runs/``, and writes ``OUT/table2.csv``, ``OUT/table2.json``
and ``OUT/table2.md``:

- the main table (the default): our modal final M beside M_exp, M_m, M_2 with relative
  errors, and the mean |M - M_exp| / M_exp against the paper's own 0.80 %;
- with ``--full``, also sensitivity: the same N with the regularisation delta = 0.01, 0.2, the MODEL.md capillary law
  and the power-law repulsion (seed 0), to show what the modelling choices change;
- and uniqueness: seeds x contact angles 30, 90, 150 deg; the fraction of runs whose final M
  is within 0.2 % of the modal one.

Usage: python runs/table2.py [--out DIR] [--seeds 4] [--workers K (default: the CPU count)]
       [--full | --quick]
(default: the main table, all seeds at 90 deg, 48 runs; --full: with the sensitivity and
uniqueness sections, 192 runs; --quick: the main table with seed 0 only.)
"""
from __future__ import annotations

import os
import sys

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    from omm_colloid.paper import NS_TABLE2, table2
    from omm_colloid.script_options import WORKERS_HELP, check_out_dir, integer


def main(argv=None):
    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="runs/out/table2")
    ap.add_argument("--seeds", type=integer(1), default=4,
                    help="seeds 0..S-1 per N, S at least 1 (default 4)")
    ap.add_argument("--workers", type=integer(1), default=os.cpu_count() or 1, help=WORKERS_HELP)
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--full", action="store_true",
                   help="add the sensitivity and uniqueness sections (192 runs)")
    g.add_argument("--main-only", action="store_true",
                   help="the main table only (the default; kept for old command lines)")
    g.add_argument("--quick", action="store_true", help="the main table with seed 0 only")
    args = ap.parse_args(argv)
    check_out_dir(ap, args.out)
    seeds = [0] if args.quick else list(range(args.seeds))
    extras = args.full
    angles = [30.0, 90.0, 150.0] if extras else [90.0]
    print(table2(args.out, NS_TABLE2, seeds, angles, sensitivity=extras, workers=args.workers))


if __name__ == "__main__":
    sys.exit(quiet_pipe(main, resumes=True))
