#!/usr/bin/env python
"""Apply the Surface Evolver engine's folded-surface test to the frames of stored runs.

For every frame of every Evolver run folder given, the wetting energy
``W = U - |D| - U_R`` (frames.csv's ``energy`` and ``free_area``; ``U_R`` from the DCD centres
and the run's ``eps``, ``p``) is tested with :func:`omm_colloid.evolver.folded`, the test the
engine applies to every step since session 24. Prints one line per run: its contact angle, its
frames, the range of W and the frames the test would have ended. The DCD holds float32
centres, so at 90 deg (W = 0 exactly) W shows ~1e-7 of their rounding.

A folder that is not an Evolver run, or a damaged one, is refused in one line (exit 2)
before the table; a run without frames is skipped (exit 1 when every run is).

Usage: python runs/evolver_fold_check.py RUN_DIR [RUN_DIR ...]
"""
from __future__ import annotations

import os
import sys
import warnings

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    import numpy as np

    from omm_colloid import evolver as ev
    from omm_colloid.analysis import NoFrames, load_run_frames
    from omm_colloid.script_options import existing_dir, run_final


def check_run(run_dir, fin):
    """``(angle_deg, n_frames, W_min, W_max, frames_failing)`` of one Evolver run (``fin``:
    its final.json), or None when it has no frames."""
    opt = {**ev.EVOLVER_DEFAULTS, **fin["parameters"].get("engine_options", {})}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rows, u = load_run_frames(run_dir)
    except NoFrames:        # a run that failed before its first frame
        return None
    a = np.asarray(fin["radii"], float)
    cth = np.cos(np.deg2rad(np.asarray(fin["contact_angles_deg"], float)))
    a_wet = a * (1.0 - opt["steric_shell"])
    w, bad = [], []
    for row, _ in zip(rows, u.trajectory):
        x = u.atoms.positions.astype(float) / 10.0      # Angstrom -> a
        ur = ev.repulsion_energy(x, a, opt["eps"], opt["p"])
        e, area = float(row["energy"]), float(row["free_area"])
        w.append(e - area - ur)
        if ev.folded(e, area, ur, a_wet, cth):
            bad.append(int(row["frame"]))
    angles = sorted(set(fin["contact_angles_deg"]))
    return angles, len(w), min(w), max(w), bad


def main(argv=None):
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", metavar="RUN_DIR", type=existing_dir)
    args = ap.parse_args(argv)
    results = []                  # every run checked before the table: a bad one refused
    for d in args.runs:
        fin = run_final(ap, "RUN_DIR", d, "evolver")
        try:
            results.append(check_run(d, fin))
        except (OSError, ValueError, KeyError, TypeError) as e:   # the readers name the file
            ap.error(f"RUN_DIR {d}: {e}" if isinstance(e, (OSError, ValueError)) else
                     f"RUN_DIR {d}: final.json is not a run's ({type(e).__name__}: {e})")
    print("| run | contact angles (deg) | frames | W min | W max | frames the test ends |")
    print("|---|---|---|---|---|---|")
    skipped = 0
    for d, r in zip(args.runs, results):
        if r is None:
            print(f"skipped {d}: not a Surface Evolver engine run with frames", file=sys.stderr)
            skipped += 1
            continue
        angles, n, lo, hi, bad = r
        shown = ", ".join(map(str, bad[:5])) + (" ..." if len(bad) > 5 else "") or "none"
        print(f"| {os.path.basename(os.path.normpath(d))} | {', '.join(f'{t:g}' for t in angles)}"
              f" | {n} | {lo:.4g} | {hi:.4g} | {shown} |")
    return 1 if skipped == len(args.runs) else 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
