#!/usr/bin/env python
"""The linear capillary laws against the exact expansion of the undeformed interface.

Both laws of the OpenMM engine (``--law fd``, the paper's eq. (fd), and ``--law volume``,
MODEL.md's) are quadratic forms in the radial displacements ``u_i`` of the spheres from the
droplet of radius R. The surface energy of the paper's eq. (1) with the droplet kept a sphere
whose radius the volume sets (:func:`omm_colloid.geometry.interface_energy`) has an exact
quadratic form there (:func:`omm_colloid.geometry.spherical_hessian`); this prints both laws'
(:func:`omm_colloid.forces.capillary_hessian`, no regularisation) beside it, for N identical
spheres at droplet radii of 1.2, 2 and 5 times the critical radius R_c of the Tammes packing:

- ``k``: the diagonal spring constant of both laws, 2 pi gamma_D cos(beta) (exactly the
  curvature at fixed R and pressure; ``tests/test_geometry.py``);
- ``exact k_ii, k_ij``: the exact diagonal and pair entries at fixed volume;
- ``fd k_ij``, ``volume k_ij``: the laws' pair entries, and their ratios to the exact one.

Writes ``OUT/linear_law_check.csv`` and ``.md`` and prints the table (a second; no
simulation). Usage: ``python runs/linear_law_check.py [--ns 4,9,12] [--angles 30,90,150]
[--out runs/out/linear_law]``.
"""
from __future__ import annotations

import csv
import os
import sys

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    import numpy as np

    from omm_colloid.forces import capillary_hessian
    from omm_colloid.geometry import DropletState, critical_radius, spherical_hessian
    from omm_colloid.packing import reference_angle_deg
    from omm_colloid.script_options import angle_list, check_out_dir, spheres

HERE = os.path.dirname(os.path.abspath(__file__))
RATIOS = (1.2, 2.0, 5.0)


def rows(ns, angles):
    for n in ns:
        ang = reference_angle_deg(n)
        for th in angles:
            Rc = critical_radius(ang, 1.0, th)
            for x in RATIOS:
                R = x * Rc
                a, t = np.ones(n), np.full(n, th)
                st = DropletState(R, a, t)
                ex = spherical_hessian(R, a, t)
                fd, vol = capillary_hessian(st, "fd"), capillary_hessian(st, "volume")
                yield {"n": n, "contact_angle": th, "R_over_Rc": x, "R": round(R, 4),
                       "k": st.stiffness[0], "exact_kii": ex[0, 0], "exact_kij": ex[0, 1],
                       "fd_kij": fd[0, 1], "volume_kij": vol[0, 1],
                       "fd_over_exact": fd[0, 1] / ex[0, 1],
                       "volume_over_exact": vol[0, 1] / ex[0, 1]}


def main(argv=None):
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ns", type=spheres(form="list"), default="4,9,12", help="comma-separated N (4..60)")
    ap.add_argument("--angles", type=angle_list, default="30,90,150",
                    help="comma-separated contact angles (deg)")
    ap.add_argument("--out", default=os.path.join(HERE, "out", "linear_law"))
    a = ap.parse_args(argv)
    ns, angles = a.ns, a.angles
    bad = [n for n in ns if reference_angle_deg(n) is None]
    if bad:
        ap.error(f"--ns {bad[0]}: no Tammes packing shipped (4..60)")
    check_out_dir(ap, a.out)
    table = list(rows(ns, angles))
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "linear_law_check.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(table[0]))
        w.writeheader()
        w.writerows(table)
    head = ("| N | theta | R/R_c | k | exact k_ii | exact k_ij | fd k_ij | volume k_ij "
            "| fd / exact | volume / exact |")
    lines = [head, "|" + "---|" * 10]
    for r in table:
        lines.append(f"| {r['n']} | {r['contact_angle']:g} | {r['R_over_Rc']:g} | {r['k']:.4f} "
                     f"| {r['exact_kii']:.4f} | {r['exact_kij']:.4f} | {r['fd_kij']:.4f} "
                     f"| {r['volume_kij']:.4f} | {r['fd_over_exact']:.3f} "
                     f"| {r['volume_over_exact']:.3f} |")
    text = "\n".join(lines) + "\n"
    with open(os.path.join(a.out, "linear_law_check.md"), "w") as fh:
        fh.write(text)
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
