#!/usr/bin/env python
"""Table 1 of Lauga & Brenner (2004): contacts, independent forces and modes of critical packings.

A thin wrapper around :func:`omm_colloid.paper.table1`. For N = 4..29 (``--ns``):

- reference: the best-known Tammes packings shipped in ``omm_colloid/data/tammes`` (contacts:
  angle within ``PACKING_ANGLE_TOLERANCE`` = 1e-9 relative of the minimal one);
- simulated: the critical packing of one drying run per N (``DryingSettings(seed=S,
  stop_at_critical=True)``, 90 deg; each run written under ``OUT/runs/``), contacts by
  ``contact_pairs`` at 1 % of d0 (``CONTACT_TOLERANCE``) and, as a sensitivity check, at
  0.2 %; each simulated packing is compared with the reference one by
  ``omm_colloid.comparison.compare_packings`` (directions from the droplet centre), with and
  without the reference's mobile circles (rattlers);
- the paper's numbers, only as the labelled reference column.

Writes ``OUT/table1.md``, ``OUT/table1.csv``, ``OUT/table1.json`` (atomic).
Usage: python runs/table1.py [--out runs/out/table1] [--ns 4-29] [--seed 0] [--workers 2]
"""
from __future__ import annotations

import os
import sys

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    from omm_colloid.paper import table1
    from omm_colloid.script_options import check_out_dir, integer, spheres


def main(argv=None):
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "out", "table1"))
    ap.add_argument("--ns", type=spheres(4, 29, "range"), default="4-29",
                    help="N of the rows, within Table 1's 4..29 (default 4-29)")
    ap.add_argument("--seed", type=integer(0), default=0)
    ap.add_argument("--workers", type=integer(1), default=2,
                    help="worker processes, at least 1 (default 2)")
    a = ap.parse_args(argv)
    check_out_dir(ap, a.out)
    sys.stdout.write(table1(a.out, a.ns, a.seed, a.workers))
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main, resumes=True))
