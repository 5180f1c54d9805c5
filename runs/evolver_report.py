"""One table from one or more ``runs/evolver_table.py`` campaigns (issue 8's comparison).

Reads ``evolver_table.json`` from each folder given, sorts the cases by contact angle and N,
and writes ``OUT/evolver_report.md`` and ``OUT/evolver_report.csv``: per case the final M of
each engine against the minimal second moment M_2 (reference), whether the Evolver's is within
0.5 % of it (issue 8's criterion), the packing distance between the engines' clusters, the
critical volumes, and the cost of each engine (wall time, per volume step, their ratio).

    python runs/evolver_report.py runs/out/s4_ev90 runs/out/s4_ev3150 --out runs/out/evolver_report
"""
import csv
import json
import os
import sys
from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    from omm_colloid.script_options import check_out_dir, existing_dir

COLS = [("n", "N", "{}"), ("angle", "theta", "{:g}"), ("M_min_ref", "M_2 (ref.)", "{}"),
        ("M_evolver", "M Evolver", "{:.4f}"), ("dev_evolver_pct", "dev. %", "{:+.3f}"),
        ("within", "within 0.5 %", "{}"), ("M_openmm", "M OpenMM", "{:.4f}"),
        ("dev_openmm_pct", "dev. %", "{:+.3f}"), ("packing_rmsd", "RMSD(a)", "{:.3f}"),
        ("evolver_end", "Evolver end", "{}"), ("Vc_evolver", "V_c Ev.", "{:.3f}"),
        ("Vc_openmm", "V_c OMM", "{:.3f}"), ("evolver_steps", "steps Ev.", "{}"),
        ("wall_evolver_s", "wall Ev. (s)", "{:.0f}"), ("wall_openmm_s", "wall OMM (s)", "{:.2f}"),
        ("cost_ratio_per_step", "ratio/step", "{:.0f}"), ("cost_ratio_total", "ratio/run",
                                                           "{:.0f}")]


def fmt(v, f):
    if v is None or v == "":
        return "-"
    try:
        return f.format(v)
    except (ValueError, TypeError):
        return str(v)


def main():
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("folders", nargs="+", type=existing_dir)
    p.add_argument("--out", default="runs/out/evolver_report")
    a = p.parse_args()
    rows = []
    for d in a.folders:
        path = os.path.join(d, "evolver_table.json")
        if not os.path.isfile(path):
            p.error(f"{d}: not a runs/evolver_table.py folder (no evolver_table.json)")
        try:
            with open(path) as fh:
                rows += json.load(fh)
        except (OSError, ValueError) as e:
            p.error(f"{path}: not readable ({e})")
    check_out_dir(p, a.out)
    rows.sort(key=lambda r: (r["angle"], r["n"], r["seed"]))
    for r in rows:
        r["within"] = "yes" if abs(r["dev_evolver_pct"]) <= 0.5 else "NO"
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "evolver_report.csv"), "w", newline="") as fh:
        w = csv.DictWriter(fh, [c[0] for c in COLS] + ["seed", "options"], extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({**r, "options": json.dumps(r.get("options", {}))})
    L = ["# Surface Evolver engine against the OpenMM engine (runs/evolver_table.py)", "",
         "M_2: minimal second moment (Sloane et al., the paper's Table 2), reference only. "
         f"Seeds: {', '.join(str(s) for s in sorted({r.get('seed', 0) for r in rows}))} "
         "(one per case), the same random start for both engines.", "",
         "| " + " | ".join(c[1] for c in COLS) + " |",
         "|" + "---|" * len(COLS)]
    for r in rows:
        L.append("| " + " | ".join(fmt(r.get(k), f) for k, _, f in COLS) + " |")
    n_ok = sum(r["within"] == "yes" for r in rows)
    L += ["", f"{n_ok} of {len(rows)} cases within 0.5 % of M_2."]
    opts = {json.dumps(r.get("options", {})) for r in rows}
    L.append("Engine options other than the defaults: " + ", ".join(sorted(opts)))
    text = "\n".join(L) + "\n"
    with open(os.path.join(a.out, "evolver_report.md"), "w") as fh:
        fh.write(text)
    print(text)


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
