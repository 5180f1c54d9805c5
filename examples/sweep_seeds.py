"""A small sweep: dry the same droplet from a few random starts and compare the clusters.

    python examples/sweep_seeds.py                 # N = 7, seeds 0..4 -> sweep_seeds/sweep.csv
    python examples/sweep_seeds.py -n 5 --seeds 3

A plain loop over seeds (no files per run): for each, the final second moment, the critical
one, and whether the final cluster is the same packing as seed 0's
(``omm_colloid.compare_packings``: up to rotation, reflection and relabelling). The paper's
claim is that the final cluster does not depend on the start; a kinetic trap above V_c would
show as a different packing. About 3 s per seed for N = 7. For large sweeps see the CLI.
"""
import csv
import os

import omm_colloid as oc
from omm_colloid.cli import OneLineParser   # errors in one line, exit 2
from omm_colloid.system import MAX_SPHERES   # (more had been a traceback)
from omm_colloid.script_options import angle, check_out_dir, integer   # one-line errors


def main(argv=None):
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("-n", type=integer(2, MAX_SPHERES), default=7)
    p.add_argument("--contact-angle", type=angle, default=90.0)
    p.add_argument("--seeds", type=integer(1), default=5, help="seeds 0 .. SEEDS-1 (default 5)")
    p.add_argument("--out", default="sweep_seeds")
    args = p.parse_args(argv)
    check_out_dir(p, args.out)   # made; a file given as --out: one line, exit 2

    colloids = oc.Colloids.uniform(args.n, args.contact_angle)
    rows, first = [], None
    for seed in range(args.seeds):
        res = oc.dry(colloids, oc.DryingSettings(seed=seed))
        if first is None:
            first = res.positions
        cmp = oc.compare_packings(first, res.positions)
        rows.append({"seed": seed, "status": res.status, "frames": len(res.frames),
                     "critical_second_moment": res.critical["second_moment"],
                     "final_second_moment": res.second_moment, "n_contacts": res.n_contacts,
                     "same_as_seed0": cmp.same, "rmsd_to_seed0": cmp.rmsd})
        print(f"seed {seed}: M = {res.second_moment:.4f} a^2, critical M = "
              f"{res.critical['second_moment']:.4f}, same packing as seed 0: {cmp.same}")
    path = os.path.join(args.out, "sweep.csv")
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    n_same = sum(r["same_as_seed0"] for r in rows)
    print(f"{n_same} of {len(rows)} seeds give seed 0's cluster; wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
