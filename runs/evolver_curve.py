"""M against droplet volume for one case of ``runs/evolver_table.py``: both engines on one plot.

Reads ``CASE/openmm/frames.csv`` and ``CASE/evolver/frames.csv`` (and their final.json for
the critical volumes) and writes ``CASE/curve.png`` and ``CASE/curve.csv`` (the Evolver
engine's M at every volume beside the OpenMM engine's M interpolated in log V). Reference
lines: the minimal second moment M_2 (Sloane et al., the paper's Table 2) and, for N = 9, the
paper's critical M = 27 and final 25.946 of its Figure 3 (reference values only).

    python runs/evolver_curve.py runs/out/s4_ev90/N9-90-s0

Runs of the command line (``omm-colloid dry --engine evolver --out E``, and an OpenMM run
of the same case in O) are given by folder instead; the files go to E:

    python runs/evolver_curve.py --evolver E --openmm O

Runs that are damaged, of the other engine, or of different spheres (N, contact angles) are
refused in one line, before any file is written.
"""
import csv
import os
import sys

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    import numpy as np

    from omm_colloid.output import read_frame_rows
    from omm_colloid.reference import PAPER_TABLE2
    from omm_colloid.script_options import check, existing_dir, run_dir, run_final


def load(p, what, d, engine):
    """``(V, M, final.json)`` of the run in ``d``, refused in one line through ``p`` when
    damaged or of another engine."""
    fin = run_final(p, what, d, engine)
    try:
        rows = read_frame_rows(d)
        V = np.array([float(r["volume"]) for r in rows])
        M = np.array([float(r["second_moment"]) for r in rows])
    except (ValueError, KeyError, TypeError) as e:
        p.error(f"{what}: {d}/frames.csv is not readable ({type(e).__name__}: {e})")
    if len(V) == 0:
        p.error(f"{what} {d}: the run has no frames (it failed or stopped before its first)")
    return V, M, fin


def main():
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("case", nargs="?", type=existing_dir,
                   help="a case folder of runs/evolver_table.py (holds openmm/, evolver/)")
    p.add_argument("--evolver", type=run_dir,
                   help="an Evolver run folder (instead of CASE/evolver)")
    p.add_argument("--openmm", type=run_dir,
                   help="an OpenMM run folder of the same case (CASE/openmm)")
    a = p.parse_args()
    if a.case:
        ev_dir, om_dir, out = (os.path.join(a.case, "evolver"), os.path.join(a.case, "openmm"),
                               a.case)
        for d in (ev_dir, om_dir):
            check(p, f"CASE {a.case}", run_dir, d)
        ev_what = om_what = f"CASE {a.case}"
    elif a.evolver and a.openmm:
        ev_dir, om_dir, out = a.evolver, a.openmm, a.evolver
        ev_what, om_what = "--evolver", "--openmm"
    else:
        p.error("give CASE, or both --evolver and --openmm")
    Vo, Mo, fo = load(p, om_what, om_dir, "openmm")
    Ve, Me, fe = load(p, ev_what, ev_dir, "evolver")
    for key in ("n_particles", "contact_angles_deg"):   # one case: the same spheres
        if fo.get(key) != fe.get(key):
            p.error(f"{ev_dir} and {om_dir} are not runs of one case ({key} "
                    f"{fe.get(key)} and {fo.get(key)})")
    n = fe["n_particles"]
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(Vo, Mo, "-", color="0.4", label="OpenMM engine (linear law)")
    ax.plot(Ve, Me, ".", ms=3, color="C0", label="Surface Evolver engine (eq. 1)")
    for f, c, name in ((fo, "0.4", "OpenMM"), (fe, "C0", "Evolver")):
        if f.get("critical"):
            ax.axvline(f["critical"]["volume"], color=c, ls=":", lw=1)
            ax.annotate(f"V_c {name}", (f["critical"]["volume"], ax.get_ylim()[1]),
                        rotation=90, va="top", ha="right", fontsize=7, color=c)
    if n in PAPER_TABLE2:
        ax.axhline(PAPER_TABLE2[n][2], color="k", lw=0.8, ls="--",
                   label=f"minimal moment {PAPER_TABLE2[n][2]} (reference)")
    if n == 9:
        ax.axhline(27.0, color="C3", lw=0.8, ls="--", label="paper: critical M = 27 (reference)")
        ax.axhline(25.946, color="C2", lw=0.8, ls=":", label="paper: final 25.946 (reference)")
    ax.set_xscale("log")
    ax.set_xlabel("liquid volume V (a^3)")
    ax.set_ylabel("second moment M (a^2)")
    ax.set_title(f"N = {n}: M against volume, both engines")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "curve.png"), dpi=130)
    # the Evolver's M beside OpenMM's at the same volume (OpenMM interpolated in log V)
    order = np.argsort(Vo)
    inside = (Ve >= Vo.min()) & (Ve <= Vo.max())
    Mo_at = np.full_like(Me, np.nan)
    Mo_at[inside] = np.interp(np.log(Ve[inside]), np.log(Vo[order]), Mo[order])
    with open(os.path.join(out, "curve.csv"), "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["volume", "M_evolver", "M_openmm_interpolated", "rel_diff"])
        for v, me, mo in zip(Ve, Me, Mo_at):
            w.writerow([v, me, mo, (me - mo) / mo if np.isfinite(mo) else ""])
    dev = np.nanmax(np.abs(Me - Mo_at) / Mo_at) if np.any(inside) else float("nan")
    print(f"N = {n}: Evolver {len(Ve)} frames, final M {Me[-1]:.4f}; OpenMM {len(Vo)} frames, "
          f"final M {Mo[-1]:.4f}; largest |dM|/M at common volumes {dev:.3%}; "
          f"{os.path.join(out, 'curve.png')}")


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
