"""OpenMM (linear law) and Surface Evolver (full surface energy) side by side.

For each N and contact angle: final M of each engine, the minimal second moment M_2 (the
paper's Table 2, reference column), the packing distance between the two final clusters
(scale-free RMSD after best rotation/reflection) and the wall time of each engine.

    python runs/engines_evolver.py --n 4-12 --angles 30,90,150 --out runs/out/engines
    python runs/engines_evolver.py --figure5            # N = 9, n1 at 160 deg, 9 - n1 at 20 deg

Cost: the Evolver engine takes tens of seconds per volume step (see README); a full
N = 4..12 x 3 angles campaign is hours of CPU.
"""
import argparse
import json
import os
import time

from omm_colloid import evolver
from omm_colloid.packing import shape_distance
from omm_colloid.protocol import DryingSettings, dry
from omm_colloid.reference import PAPER_TABLE2
from omm_colloid.system import Colloids

PAPER_FIG5 = {2: 27.706, 4: 27.706, 6: 29.780, 8: 30.754}   # n1 -> M (paper, full simulation)


def _range(text):
    if "-" in text:
        lo, hi = text.split("-")
        return list(range(int(lo), int(hi) + 1))
    return [int(x) for x in text.split(",")]


def compare(colloids, seed, out, options):
    row = {"n": colloids.n, "angles": sorted(set(colloids.contact_angles_deg))}
    t = time.time()
    r1 = dry(colloids, DryingSettings(seed=seed))
    row.update(M_openmm=r1.second_moment, wall_openmm_s=time.time() - t)
    t = time.time()
    r2 = evolver.dry(colloids, DryingSettings(engine="evolver", seed=seed), out_dir=out,
                     options=options)
    row.update(M_evolver=r2.second_moment, wall_evolver_s=time.time() - t,
               evolver_status=r2.status, evolver_end=r2.end_reason,
               evolver_frames=len(r2.frames),
               packing_rmsd=shape_distance(r1.positions, r2.positions))
    row["cost_ratio"] = row["wall_evolver_s"] / row["wall_openmm_s"]
    return row


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", default="4-12")
    p.add_argument("--angles", default="30,90,150")
    p.add_argument("--figure5", action="store_true")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--line-points", type=int, default=16)
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--out", default="runs/out/engines_evolver")
    a = p.parse_args()
    os.makedirs(a.out, exist_ok=True)
    options = {"line_points": a.line_points, "max_steps": a.max_steps}
    cases = []
    if a.figure5:
        cases = [(Colloids((1.0,) * 9, (160.0,) * n1 + (20.0,) * (9 - n1)), PAPER_FIG5[n1])
                 for n1 in (2, 4, 6, 8)]
    else:
        cases = [(Colloids.uniform(n, th), PAPER_TABLE2.get(n, (None, None, None))[2])
                 for n in _range(a.n) for th in (float(x) for x in a.angles.split(","))]
    rows = []
    print("N  angles        M_openmm  M_evolver  reference  rmsd    wall_omm  wall_ev  ratio")
    for col, ref in cases:
        tag = f"N{col.n}-" + "-".join(f"{t:g}" for t in col.contact_angles_deg[:1]) + \
              ("-mix" if not col.identical else "")
        d = os.path.join(a.out, tag)
        os.makedirs(d, exist_ok=True)
        row = compare(col, a.seed, d, options)
        row["reference"] = ref
        rows.append(row)
        print(f"{row['n']:<2} {str(row['angles']):<13} {row['M_openmm']:9.4f} "
              f"{row['M_evolver']:9.4f}  {ref if ref else float('nan'):9.4f}  "
              f"{row['packing_rmsd']:.4f}  {row['wall_openmm_s']:8.1f} "
              f"{row['wall_evolver_s']:8.1f} {row['cost_ratio']:6.1f}  {row['evolver_end']}",
              flush=True)
        with open(os.path.join(a.out, "engines_evolver.json"), "w") as fh:
            json.dump(rows, fh, indent=2)


if __name__ == "__main__":
    main()
