"""Complete dryings with the Surface Evolver engine beside the OpenMM engine (issue 8).

For each contact angle and N (in that order: all N at the first angle first), one drying per
engine at the same seed; final M of each against the minimal second moment M_2 (Sloane et al.,
the paper's Table 2: reference column only), the packing distance between the two final
clusters (scale-free RMSD, labels kept: same seed, same start) and the wall time of each
engine, total and per volume step (the start's relaxation, frame 0, is in the time, not in
the steps). Results are appended case by case to
``evolver_table.csv`` / ``.json`` in ``--out``; cases already there are skipped, so a killed
campaign resumes where it stopped. One process, one case at a time; a line at the start and
the end of each case and each drying's progress bar go to stderr (``--quiet``: none).

    python runs/evolver_table.py --n 4-9 --angles 90,30,150 --out runs/out/evolver_table
"""
import csv
import json
import os
import sys
import time

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    from omm_colloid import evolver
    from omm_colloid.packing import shape_distance
    from omm_colloid.protocol import DryingSettings, stop_if_interrupted
    from omm_colloid.protocol import dry_or_stop as dry   # a stop signal ends the loop
    from omm_colloid.reference import PAPER_TABLE2
    from omm_colloid.system import Colloids
    from omm_colloid.script_options import angle_list, check_out_dir, evolver_options, integer, \
        need_evolver, spheres

FIELDS = ["n", "angle", "seed", "M_min_ref", "M_evolver", "M_openmm", "dev_evolver_pct",
          "dev_openmm_pct", "evolver_vs_openmm_pct", "packing_rmsd", "evolver_status",
          "evolver_end", "evolver_steps", "openmm_steps", "Vc_evolver", "Vc_openmm",
          "M_crit_evolver", "M_crit_openmm", "max_overlap_evolver", "unconverged_steps",
          "wall_evolver_s", "wall_openmm_s", "s_per_step_evolver", "s_per_step_openmm",
          "cost_ratio_per_step", "cost_ratio_total"]


def run_case(n, angle, seed, out, options, progress=False):
    col = Colloids.uniform(n, angle)
    m2 = PAPER_TABLE2[n][2]
    t = time.time()
    r1 = dry(col, DryingSettings(seed=seed), out_dir=os.path.join(out, "openmm"),
             progress=progress)
    w1 = time.time() - t
    t = time.time()
    r2 = stop_if_interrupted(evolver.dry(col, DryingSettings(engine="evolver", seed=seed),
                                         out_dir=os.path.join(out, "evolver"), options=options,
                                         progress=progress))
    w2 = time.time() - t
    ex = getattr(r2, "evolver", {})
    n1, n2 = max(1, r1.volume_steps), max(1, r2.volume_steps)
    pct = lambda m, ref: 100.0 * (m - ref) / ref  # noqa: E731
    crit = lambda r, k: None if r.critical is None else r.critical[k]  # noqa: E731
    return {"n": n, "angle": angle, "seed": seed, "M_min_ref": m2,
            "M_evolver": r2.second_moment, "M_openmm": r1.second_moment,
            "dev_evolver_pct": pct(r2.second_moment, m2),
            "dev_openmm_pct": pct(r1.second_moment, m2),
            "evolver_vs_openmm_pct": pct(r2.second_moment, r1.second_moment),
            "packing_rmsd": shape_distance(r1.positions, r2.positions),
            "evolver_status": r2.status, "evolver_end": r2.end_reason,
            "evolver_steps": n2, "openmm_steps": n1,
            "Vc_evolver": crit(r2, "volume"), "Vc_openmm": crit(r1, "volume"),
            "M_crit_evolver": crit(r2, "second_moment"),
            "M_crit_openmm": crit(r1, "second_moment"),
            "max_overlap_evolver": r2.max_overlap,
            "unconverged_steps": ex.get("unconverged_steps"),
            "wall_evolver_s": w2, "wall_openmm_s": w1,
            "s_per_step_evolver": w2 / n2, "s_per_step_openmm": w1 / n1,
            "cost_ratio_per_step": (w2 / n2) / (w1 / n1),
            "cost_ratio_total": w2 / w1}


def main():
    p = OneLineParser(description=__doc__.splitlines()[0])
    ns = sorted(PAPER_TABLE2)
    p.add_argument("--n", type=spheres(ns[0], ns[-1], "range"), default="4-9",
                   help=f"N, within Table 2's {ns[0]}..{ns[-1]} (default 4-9)")
    p.add_argument("--angles", type=angle_list, default="90,30,150")
    p.add_argument("--seed", type=integer(0), default=0)
    p.add_argument("--options", type=evolver_options, default="{}",
                   help="Evolver engine options (JSON)")
    p.add_argument("--out", default="runs/out/evolver_table")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    a = p.parse_args()
    options = a.options
    need_evolver(p, options.get("binary"))
    check_out_dir(p, a.out)
    jpath = os.path.join(a.out, "evolver_table.json")
    rows = json.load(open(jpath)) if os.path.exists(jpath) else []
    other = [r for r in rows if r.get("options") != options]
    if other:   # its case folders would be dried again with these options, its rows kept
        p.error(f"--out {a.out} holds a campaign with --options "
                f"{json.dumps(other[0].get('options'))}, not {json.dumps(options)}: "
                "give another --out")
    # a case ends in the table only when both engines finished it (an interrupted drying
    # stops the script first: stop_if_interrupted), so a rerun dries the rest
    done = {(r["n"], r["angle"], r["seed"]) for r in rows}
    for angle in a.angles:
        for n in a.n:
            if (n, angle, a.seed) in done:
                continue
            if not a.quiet:
                print(f"{time.strftime('%H:%M:%S')} start N={n} angle={angle:g}",
                      file=sys.stderr, flush=True)
            row = run_case(n, angle, a.seed, os.path.join(a.out, f"N{n}-{angle:g}-s{a.seed}"),
                           options, progress=not a.quiet)
            row["options"] = options
            rows.append(row)
            with open(jpath, "w") as fh:
                json.dump(rows, fh, indent=1)
            with open(os.path.join(a.out, "evolver_table.csv"), "w", newline="") as fh:
                w = csv.DictWriter(fh, FIELDS, extrasaction="ignore")
                w.writeheader()
                w.writerows(rows)
            if not a.quiet:
                print(f"{time.strftime('%H:%M:%S')} N={n} angle={angle:g} "
                      f"M_ev={row['M_evolver']:.4f} M_omm={row['M_openmm']:.4f} "
                      f"M_2={row['M_min_ref']} ({row['dev_evolver_pct']:+.3f} %) "
                      f"{row['evolver_end']} {row['wall_evolver_s']:.0f} s",
                      file=sys.stderr, flush=True)


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
