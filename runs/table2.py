#!/usr/bin/env python
"""Table 2 of Lauga & Brenner (2004): final second moments for N = 3..14, ours beside theirs.

Runs ``omm_colloid.dry`` for every N (seeds 0..S-1, contact angle 90 deg, the default
parameters), writes each run (DCD, frames.csv, final.json) under ``OUT/runs/``, and writes
``OUT/table2.csv``, ``OUT/table2.json`` and ``OUT/table2.md``:

- the main table: our modal final M beside M_exp, M_m, M_2 with relative errors, and the
  mean |M - M_exp| / M_exp against the paper's own 0.80 %;
- sensitivity: the same N with the regularisation delta = 0.01, 0.2, the MODEL.md capillary law
  and the power-law repulsion (seed 0), to show what the modelling choices change;
- uniqueness: seeds x contact angles 30, 90, 150 deg; the fraction of runs whose final M is
  within 0.2 % of the modal one.

Usage: python runs/table2.py [--out DIR] [--seeds 4] [--workers 2] [--quick]
(--quick: seed 0 only and no sensitivity or uniqueness sections.)
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor

from omm_colloid.output import atomic_write_text, write_json
from omm_colloid.protocol import DryingSettings, dry
from omm_colloid.reference import PAPER_TABLE2, paper_model_mean_error
from omm_colloid.system import Colloids

NS = list(range(3, 15))
SAME = 2e-3  # two runs give the same packing when their final M agree to 0.2 %


def _run(job):
    n, angle, seed, variant, out = job
    kw = dict(VARIANTS[variant])
    settings = DryingSettings(seed=seed, **kw)
    os.makedirs(out, exist_ok=True)
    r = dry(Colloids.uniform(n, angle), settings, out_dir=out)
    return {"n": n, "contact_angle": angle, "seed": seed, "variant": variant,
            "second_moment": r.second_moment, "status": r.status, "end_reason": r.end_reason,
            "max_overlap_run": max(f["max_overlap"] for f in r.frames),
            "critical_min_angle_deg": r.critical["min_angle_deg"] if r.critical else None,
            "n_frames": len(r.frames), "wall_s": r.wall_s}


VARIANTS = {
    "default": {},
    "delta=0.01": {"regularization": 0.01},
    "delta=0.2": {"regularization": 0.2},
    "law=volume": {"law": "volume"},
    "potential=power": {"potential": "power"},
}


def modal(values):
    """The value shared (to SAME) by most runs, and the fraction of runs that share it."""
    best, count = None, 0
    for v in values:
        c = sum(abs(w - v) / v < SAME for w in values)
        if c > count:
            best, count = v, c
    return best, count / len(values)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="runs/out/table2")
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    seeds = [0] if args.quick else list(range(args.seeds))
    angles = [90.0] if args.quick else [30.0, 90.0, 150.0]
    jobs = []
    for n in NS:
        for angle in angles:
            for seed in seeds:
                jobs.append((n, angle, seed, "default"))
        if not args.quick:
            for v in VARIANTS:
                if v != "default":
                    jobs.append((n, 90.0, 0, v))
    jobs = [(n, a, s, v, os.path.join(args.out, "runs", f"N{n:02d}_theta{a:g}_seed{s}_{v}"))
            for n, a, s, v in jobs]
    t0 = time.time()
    rows = []
    with ProcessPoolExecutor(max_workers=args.workers) as ex:
        for i, row in enumerate(ex.map(_run, jobs), 1):
            rows.append(row)
            print(f"[{i}/{len(jobs)}] N={row['n']} theta={row['contact_angle']:g} "
                  f"seed={row['seed']} {row['variant']}: M={row['second_moment']:.4f} "
                  f"({row['wall_s']:.1f} s)", file=sys.stderr, flush=True)

    def pick(n, angle=90.0, variant="default"):
        return [r for r in rows if r["n"] == n and r["contact_angle"] == angle
                and r["variant"] == variant]

    table, errs_exp = [], []
    for n in NS:
        m, frac = modal([r["second_moment"] for r in pick(n)])
        e, mm_, m2 = PAPER_TABLE2[n]
        errs_exp.append(abs(m - e) / e)
        table.append({"n": n, "M": m, "seed_fraction": frac, "M_exp": e, "M_m": mm_, "M_2": m2,
                      "err_exp": (m - e) / e, "err_m": (m - mm_) / mm_, "err_2": (m - m2) / m2,
                      "max_overlap": max(r["max_overlap_run"] for r in pick(n))})
    mean_err = sum(errs_exp) / len(errs_exp)
    within = sum(abs(t["err_m"]) < 5e-3 for t in table)

    lines = ["| N | M (ours) | M_exp | M_m | M_2 | (M-M_exp)/M_exp | (M-M_m)/M_m | (M-M_2)/M_2 |"
             " seeds agreeing | max overlap |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for t in table:
        lines.append(f"| {t['n']} | {t['M']:.3f} | {t['M_exp']:.3f} | {t['M_m']:.3f} | "
                     f"{t['M_2']:.3f} | {100 * t['err_exp']:+.2f} % | {100 * t['err_m']:+.2f} % | "
                     f"{100 * t['err_2']:+.2f} % | {100 * t['seed_fraction']:.0f} % | "
                     f"{100 * t['max_overlap']:.3f} % |")
    lines.append("")
    lines.append(f"Mean |M - M_exp| / M_exp over N = 3..14: ours {100 * mean_err:.2f} %, "
                 f"the paper's model {100 * paper_model_mean_error():.2f} %. "
                 f"N within 0.5 % of M_m: {within} of {len(table)}.")
    summary = {"table": table, "mean_err_exp": mean_err,
               "paper_model_mean_err_exp": paper_model_mean_error(), "within_0.5pct_of_M_m": within}

    if not args.quick:
        lines += ["", "Sensitivity (seed 0, 90 deg): final M for each modelling choice", "",
                  "| N | " + " | ".join(VARIANTS) + " |", "|---" * (len(VARIANTS) + 1) + "|"]
        sens = {}
        for n in NS:
            vals = {v: (pick(n, 90.0, v) or [None])[0] for v in VARIANTS}
            vals["default"] = [r for r in pick(n) if r["seed"] == 0][0]
            sens[n] = {v: r["second_moment"] for v, r in vals.items()}
            lines.append(f"| {n} | " + " | ".join(f"{sens[n][v]:.3f}" for v in VARIANTS) + " |")
        summary["sensitivity"] = sens
        lines += ["", "Uniqueness: fraction of seeds giving the modal packing (M within 0.2 %)", "",
                  "| N | " + " | ".join(f"{a:g} deg" for a in angles) + " | all angles |",
                  "|---" * (len(angles) + 2) + "|"]
        uniq, n_same, n_all = {}, 0, 0
        for n in NS:
            cells, allm = [], []
            for a in angles:
                ms = [r["second_moment"] for r in pick(n, a)]
                allm += ms
                cells.append(modal(ms))
            m_all, f_all = modal(allm)
            n_same += round(f_all * len(allm))
            n_all += len(allm)
            uniq[n] = {f"{a:g}": {"M": c[0], "fraction": c[1]} for a, c in zip(angles, cells)}
            uniq[n]["all"] = {"M": m_all, "fraction": f_all}
            lines.append(f"| {n} | " + " | ".join(f"{100 * c[1]:.0f} % (M={c[0]:.3f})" for c in cells)
                         + f" | {100 * f_all:.0f} % |")
        lines.append("")
        lines.append(f"Runs giving their N's modal packing over all seeds and angles: "
                     f"{n_same} of {n_all} ({100 * n_same / n_all:.0f} %).")
        summary["uniqueness"] = uniq
    lines.append("")
    lines.append(f"{len(rows)} runs in {time.time() - t0:.0f} s with {args.workers} workers.")
    md = "\n".join(lines) + "\n"
    os.makedirs(args.out, exist_ok=True)
    atomic_write_text(os.path.join(args.out, "table2.md"), md)
    write_json(os.path.join(args.out, "table2.json"), {"summary": summary, "runs": rows})
    keys = list(rows[0])
    atomic_write_text(os.path.join(args.out, "table2.csv"),
                      ",".join(keys) + "\n" + "".join(",".join(str(r[k]) for k in keys) + "\n"
                                                      for r in rows))
    print(md)


if __name__ == "__main__":
    main()
