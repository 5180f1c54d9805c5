"""Replay the Evolver engine's critical-volume tests on the frames of finished runs.

For each run folder given (anything holding ``final.json``, ``frames.csv``, ``topology.pdb``
and ``trajectory.dcd``; folders are searched recursively), both V_c tests of
:meth:`omm_colloid.evolver.Backend.is_critical` are applied frame by frame, each needing
``critical_steps`` = 3 frames in a row:

- jam: :func:`omm_colloid.rigidity.jam_residual` < ``JAM_TOLERANCE`` (the default since
  session 11), with the centroid and, as a check, the origin as the droplet centre;
- force: the largest contact force of U_R above 0.1 gamma_D a (the test of sessions 5-10),
  with the Evolver run's own ``eps`` and ``p`` (the engine's defaults for other engines' runs:
  the test the Evolver engine would have applied to their frames).

Volumes are printed as fractions of the theoretical V_c (MODEL.md: the Tammes angle at the
contact angle of the run). Writes ``OUT.csv`` and ``OUT.md``.

    python runs/evolver_critical.py runs/out --out runs/out/s11_critical_replay
"""
import csv
import json
import os
import sys

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    import numpy as np

    from omm_colloid.analysis import load_run
    from omm_colloid.evolver import EVOLVER_DEFAULTS, contact_forces
    from omm_colloid.geometry import critical_volume
    from omm_colloid.packing import reference_angle_deg
    from omm_colloid.rigidity import JAM_TOLERANCE, jam_residual
    from omm_colloid.script_options import existing_dir, out_prefix

FORCE_LIMIT = 0.1   # the sessions 5-10 default of ``critical_force``
STEPS = EVOLVER_DEFAULTS["critical_steps"]


def run_folders(roots):
    for root in roots:
        for d, _, files in sorted(os.walk(root)):
            if {"final.json", "frames.csv", "topology.pdb", "trajectory.dcd"} <= set(files):
                yield d


def first_run(flags, volumes):
    """Volume of the frame where ``flags`` has been true ``STEPS`` times in a row, or None."""
    k = 0
    for f, v in zip(flags, volumes):
        k = k + 1 if f else 0
        if k >= STEPS:
            return v
    return None


def replay(d):
    fj = json.load(open(os.path.join(d, "final.json")))
    n, th = fj["n_particles"], fj["contact_angles_deg"]
    if len(set(th)) > 1:
        return None   # the theoretical V_c is for identical spheres
    radii = np.asarray(fj["radii"], float)
    rows = list(csv.DictReader(open(os.path.join(d, "frames.csv"))))
    u = load_run(d)
    # the Evolver engine's U_R as the run had it (a p = 3000 run replayed with p = 3000: every
    # option it used is in final.json); other engines' frames with the Evolver's defaults
    used = {**EVOLVER_DEFAULTS, **(fj["parameters"].get("engine_options") or {}),
            **((fj.get("evolver") or {}).get("options") or {})}
    eps, p_wall = used["eps"], used["p"]
    vol, jam, jam0, force, res = [], [], [], [], []
    for _, row in zip(u.trajectory, rows):
        p = u.atoms.positions.astype(float) / 10.0   # DCD Angstrom -> a
        r = jam_residual(p, radii)
        vol.append(float(row["volume"]))
        res.append(r)
        jam.append(r < JAM_TOLERANCE)
        jam0.append(jam_residual(p, radii, centre=np.zeros(3)) < JAM_TOLERANCE)
        f = contact_forces(p, radii, eps, p_wall)
        force.append(float(f.max()) > FORCE_LIMIT)
    ref = reference_angle_deg(n)     # None outside the shipped Tammes packings (4..60)
    vc = (float(critical_volume(ref, n, 1.0, th[0])) if np.ptp(radii) == 0 and ref is not None
          else float("nan"))
    frac = lambda v: None if v is None else v / vc   # noqa: E731
    engine = fj["parameters"].get("engine", "openmm")
    return {"run": d, "engine": engine, "n": n, "angle": th[0], "Vc_theory": vc,
            "jam": frac(first_run(jam, vol)), "jam_origin": frac(first_run(jam0, vol)),
            "force": frac(first_run(force, vol)), "recorded": frac((fj.get("critical") or {})
                                                                    .get("volume")),
            "end": frac(vol[-1]), "min_residual": min(res), "status": fj["status"],
            "end_reason": fj["end_reason"]}


def main():
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("folders", nargs="+", type=existing_dir)
    p.add_argument("--out", required=True, type=out_prefix, help="output path without extension")
    a = p.parse_args()
    recs = []
    for d in run_folders(a.folders):
        try:
            r = replay(d)
        except (OSError, ValueError, KeyError) as e:
            print(f"skipped {d}: {e}", file=sys.stderr)
            continue
        if r:
            recs.append(r)
            print(f"{r['engine']:8s} N={r['n']} {r['angle']:g} deg  jam {r['jam']}  "
                  f"force {r['force']}  ({d})", file=sys.stderr)
        else:
            print(f"skipped {d}: its contact angles differ (the theoretical V_c is for one)",
                  file=sys.stderr)
    if not recs:   # no table of nothing
        p.error(f"no run to replay in {', '.join(a.folders)}")
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    keys = list(recs[0])
    with open(a.out + ".csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, keys)
        w.writeheader()
        w.writerows(recs)
    f = lambda v: "-" if v is None else f"{v:.3f}"   # noqa: E731
    with open(a.out + ".md", "w") as fh:
        fh.write("| run | engine | N | theta | V_c jam | (origin) | V_c force | recorded | "
                 "end | min residual | status |\n|---|---|---|---|---|---|---|---|---|---|---|\n")
        for r in recs:
            fh.write(f"| {os.path.relpath(r['run'])} | {r['engine']} | {r['n']} | {r['angle']:g} "
                     f"| {f(r['jam'])} | {f(r['jam_origin'])} | {f(r['force'])} | "
                     f"{f(r['recorded'])} | {f(r['end'])} | {r['min_residual']:.1e} | "
                     f"{r['status']} |\n")
    print(f"{len(recs)} runs -> {a.out}.md, {a.out}.csv")


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
