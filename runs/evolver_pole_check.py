#!/usr/bin/env python
"""How far each sphere's reference pole sits from the centre of its contact line, in stored
Surface Evolver surfaces.

The engine's line integrals are accurate only with each pole well inside its line
(:func:`omm_colloid.evolver.centred_poles`; since session 25 a pole off its line's centre by
more than ``POLE_MARGIN`` of the line's angular radius is moved back). For every surface file
given (``checkpoint_evolver.fe``, ``evolver_end.fe``, ``evolver_failure.fe`` of a run folder,
or a dump), Evolver loads it and this prints, per sphere, the pole's angle from its line's
centre, the line's angular radius (both in degrees) and their ratio, then the largest ratio.

A file that is not such a surface, or that Evolver cannot load, is refused in one line (exit
2) before anything is printed.

Usage: python runs/evolver_pole_check.py FILE.fe [FILE.fe ...]
"""
from __future__ import annotations

import re
import sys

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    import numpy as np

    from omm_colloid import evolver as ev
    from omm_colloid.script_options import existing_file, need_evolver


def spheres_in(path):
    """The spheres of the engine's surface file ``path`` (its ``cx<i>`` parameters); 0 for
    another file."""
    try:
        with open(path) as fh:
            return len(re.findall(r"^(?:OPTIMIZING_)?PARAMETER cx\d+ ", fh.read(), flags=re.M))
    except (OSError, UnicodeDecodeError):
        return 0


def check(path, n):
    """``(off_deg (N,), radius_deg (N,))`` of the surface of ``n`` spheres in ``path``."""
    s = ev.EvolverSession(path)
    try:
        names = [f"{v}{ax}{i}" for i in range(1, n + 1) for v in "cq" for ax in "xyz"]
        v = np.array(s.values(names)).reshape(n, 2, 3)
        which, points = ev.line_points(s)
    finally:
        s.close()
    _, radius, off = ev.pole_offsets(v[:, 0], v[:, 1], which, points)
    return np.degrees(off), np.degrees(radius)


def main(argv=None):
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+", metavar="FILE.fe", type=existing_file)
    args = ap.parse_args(argv)
    ns = [spheres_in(path) for path in args.files]
    for path, n in zip(args.files, ns):
        if not n:
            ap.error(f"FILE.fe {path}: not a surface of the Evolver engine (no sphere "
                     "parameters cx1, ...)")
    need_evolver(ap)
    results = []                  # every file read before any is printed
    for path, n in zip(args.files, ns):
        try:
            results.append(check(path, n))
        except (OSError, ev.EngineStop) as e:
            ap.error(f"FILE.fe {path}: not read ({str(e).splitlines()[0]})")
    for path, (off, radius) in zip(args.files, results):
        cells = "  ".join(f"{i + 1}: {o:.2f}/{r:.2f}" for i, (o, r) in enumerate(zip(off, radius)))
        print(f"{path}\n  pole off / line radius (deg) per sphere: {cells}\n"
              f"  largest ratio {np.nanmax(off / radius):.3f} (POLE_MARGIN {ev.POLE_MARGIN})")
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
