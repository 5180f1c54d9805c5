"""Hand frames of a Surface Evolver run to the OpenMM engine and dry on from each (issue 8).

Where the two engines end in different clusters, this tells whether the difference is made
on the way (the Evolver frame, dried on under the linear law, ends where the Evolver run
ended) or by the two force models at the end (it ends in the OpenMM engine's own cluster).
For every chosen frame k of the Evolver run EVOLVER, the OpenMM engine (its defaults, the
Evolver run's seed) dries from that frame's sphere centres and droplet radius
(``protocol.dry(start=...)``) into OUT/frame-k; OUT/openmm is the OpenMM engine's own run
of the case from its random start. OUT/handoff.csv (and .json) has one row per frame:

- ``evolver_height_spread``, ``first_height_spread``: the largest minus the least distance of
  a sphere centre from the origin (the droplet's centre; the Evolver's best-fit one; a) in the Evolver
  frame and after the first OpenMM relaxation: how unequally the liquid holds the spheres;
- ``first_relax_rmsd``: how far the first OpenMM relaxation (its frame 0, at the Evolver
  frame's own droplet radius) moved the Evolver frame (a; after the best rotation);
- the OpenMM run's status, end, final M and M with its contacts closed;
- ``rmsd_to_openmm``, ``rmsd_to_evolver``: its final cluster against the OpenMM engine's own
  final cluster and against the Evolver run's last frame (scale-free RMSD,
  :func:`omm_colloid.comparison.compare_packings`; below 0.01: the same packing).

Each drying's progress bar goes to stderr (``--quiet``: none).

    python runs/evolver_handoff.py runs/out/s13_n7_90_seed1 --frames 150,210,250,289 \\
        --out runs/out/s14_handoff_n7_90
"""
import csv
import json
import os
import sys

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    import numpy as np

    from omm_colloid.analysis import _positions_a, load_run_frames
    from omm_colloid.comparison import compare_packings
    from omm_colloid.output import write_json
    from omm_colloid.protocol import DryingSettings, dry_or_stop as dry   # a stop ends the loop
    from omm_colloid.system import Colloids
    from omm_colloid.script_options import check_out_dir, int_list, run_dir

COLUMNS = ["frame", "volume", "droplet_radius", "evolver_second_moment", "evolver_height_spread",
           "first_height_spread", "first_relax_rmsd",
           "status", "end_reason", "second_moment", "second_moment_at_contact",
           "n_contacts", "rmsd_to_openmm", "rmsd_to_evolver", "wall_s"]


def frames_of(run_dir):
    """(frames.csv rows, DCD positions in a per frame) of a run folder."""
    rows, u = load_run_frames(run_dir)
    return rows, [_positions_a(u.atoms).copy() for _ in u.trajectory]


def main():
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("evolver", type=run_dir,
                   help="an Evolver run folder (omm-colloid dry --engine evolver)")
    p.add_argument("--frames", required=True, type=int_list(),
                   help="comma-separated frame numbers of that run (-1: its last frame)")
    p.add_argument("--out", required=True, help="folder for the OpenMM runs and the table")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    args = p.parse_args()
    try:
        fin = json.load(open(os.path.join(args.evolver, "final.json")))
        rows, traj = frames_of(args.evolver)
    except (OSError, ValueError, KeyError) as e:
        p.error(f"{args.evolver}: not a finished run folder ({e})")
    picks = args.frames
    n_frames = min(len(rows), len(traj))
    bad = [k for k in picks if not -n_frames <= k < n_frames]
    if bad:
        p.error(f"--frames {bad[0]}: the run has frames 0..{n_frames - 1}")
    check_out_dir(p, args.out)
    colloids = Colloids(tuple(fin["radii"]), tuple(fin["contact_angles_deg"]))
    s = DryingSettings(seed=int(fin["parameters"]["seed"]))
    own = dry(colloids, s, out_dir=os.path.join(args.out, "openmm"), progress=not args.quiet)
    evo_last = traj[n_frames - 1]
    print(f"OpenMM engine's own run: {own.status}, M = {own.second_moment:.4f}; Evolver run: "
          f"{fin['status']}, M = {fin['second_moment']:.4f} (rmsd "
          f"{compare_packings(own.positions, evo_last).rmsd:.4f})")
    table = []
    for k in picks:
        k %= n_frames
        R = float(rows[k]["droplet_radius"])
        out = os.path.join(args.out, f"frame-{k}")
        r = dry(colloids, s, out_dir=out, start=(traj[k], R), progress=not args.quiet)
        first = frames_of(out)[1][0]
        row = {"frame": k, "volume": float(rows[k]["volume"]), "droplet_radius": R,
               "evolver_second_moment": float(rows[k]["second_moment"]),
               "evolver_height_spread": np.ptp(np.linalg.norm(traj[k], axis=1)),
               "first_height_spread": np.ptp(np.linalg.norm(first, axis=1)),
               "first_relax_rmsd": compare_packings(traj[k], first, scale_free=False).rmsd,
               "status": r.status, "end_reason": r.end_reason,
               "second_moment": r.second_moment,
               "second_moment_at_contact": r.to_json()["second_moment_at_contact"],
               "n_contacts": r.n_contacts,
               "rmsd_to_openmm": compare_packings(r.positions, own.positions).rmsd,
               "rmsd_to_evolver": compare_packings(r.positions, evo_last).rmsd,
               "wall_s": r.wall_s}
        table.append(row)
        print(f"frame {k:4d} V = {row['volume']:.4f}: heights spread "
              f"{row['evolver_height_spread']:.3f} a (OpenMM {row['first_height_spread']:.3f}), "
              f"the first relaxation moved it {row['first_relax_rmsd']:.4f} a; {r.status}, M = {r.second_moment:.4f}, "
              f"{r.n_contacts} contacts; rmsd to OpenMM's own {row['rmsd_to_openmm']:.4f}, "
              f"to the Evolver's last frame {row['rmsd_to_evolver']:.4f}", flush=True)
    with open(os.path.join(args.out, "handoff.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(table)
    write_json(os.path.join(args.out, "handoff.json"),
               {"evolver_run": os.path.abspath(args.evolver), "openmm_own": {
                   "status": own.status, "second_moment": own.second_moment}, "rows": table})
    print(f"-> {os.path.join(args.out, 'handoff.csv')}")


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
