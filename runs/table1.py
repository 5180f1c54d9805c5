#!/usr/bin/env python
"""Table 1 of Lauga & Brenner (2004): contacts, independent forces and modes of critical packings.

For N = 4..29 (``--ns``):

- reference: the best-known Tammes packings shipped in ``omm_colloid/data/tammes`` (contacts:
  angle within ``PACKING_ANGLE_TOLERANCE`` = 1e-9 relative of the minimal one);
- simulated: the critical packing of one drying run per N (``DryingSettings(seed=S,
  stop_at_critical=True)``, 90 deg), contacts by ``contact_pairs`` at 1 % of d0
  (``CONTACT_TOLERANCE``) and, as a sensitivity check, at 0.2 %; each simulated packing is
  compared with the reference one by ``omm_colloid.comparison.compare_packings`` (directions
  from the droplet centre), with and without the reference's mobile circles (rattlers);
- the paper's numbers, only as the labelled reference column.

Writes ``OUT/table1.md``, ``OUT/table1.csv``, ``OUT/table1.json`` (atomic).
Usage: python runs/table1.py [--out runs/out/table1] [--ns 4-29] [--seed 0] [--workers 2]
"""
from __future__ import annotations

import argparse
import csv
import io
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from omm_colloid.cli_analysis import parse_range
from omm_colloid.comparison import compare_packings
from omm_colloid.output import atomic_write_text, write_json
from omm_colloid.packing import CONTACT_TOLERANCE, contact_pairs, load_reference_packing
from omm_colloid.protocol import DryingSettings, dry
from omm_colloid.rigidity import rigidity
from omm_colloid.system import Colloids

#: The paper's Table 1 (N: n_c, n_f, n_m), reference column only (15a and 15b are equal).
PAPER_TABLE1 = {4: (6, 1, 1), 5: (6, 1, 3), 6: (12, 3, 1), 7: (12, 1, 1), 8: (16, 3, 1),
                9: (18, 3, 1), 10: (19, 2, 1), 11: (25, 6, 1), 12: (30, 9, 1), 13: (24, 1, 1),
                14: (28, 3, 1), 15: (30, 3, 1), 16: (32, 3, 1), 17: (34, 3, 1), 18: (34, 1, 1),
                19: (34, 1, 3), 20: (39, 6, 5), 21: (40, 1, 1), 22: (42, 1, 1), 23: (43, 2, 3),
                24: (60, 15, 1), 25: (48, 1, 1), 26: (46, 1, 5), 27: (52, 1, 1), 28: (52, 1, 3),
                29: (54, 1, 3)}

TIGHT = 0.002  # sensitivity: contacts within 0.2 % of d0


def _row(job):
    n, seed = job
    t0 = time.time()
    ref_pos = load_reference_packing(n)
    ref = rigidity(ref_pos)
    r = dry(Colloids.uniform(n, 90.0), DryingSettings(seed=seed, stop_at_critical=True))
    out = {"n": n, "seed": seed, "paper": PAPER_TABLE1.get(n), "reference": ref.summary()}
    if r.critical is None:
        out["simulated"] = None
        out["status"] = f"{r.status}: {r.end_reason}"
        return out
    pos = np.asarray(r.critical["positions"])
    sim = rigidity(pos, pairs=contact_pairs(pos, 1.0, CONTACT_TOLERANCE))
    tight = rigidity(pos, pairs=contact_pairs(pos, 1.0, TIGHT))
    cmp_all = compare_packings(ref_pos, pos, center=False)
    cmp_core = compare_packings(ref_pos, pos, center=False, exclude_a=ref.mobile)
    gaps = np.sort(np.linalg.norm(pos[:, None] - pos[None], axis=-1)[np.triu_indices(n, 1)]) / 2 - 1
    out.update(simulated=sim.summary(), simulated_tight=tight.summary(),
               compare=cmp_all.summary(), compare_without_mobile=cmp_core.summary(),
               critical_frame=r.critical["frame"], critical_volume=r.critical["volume"],
               largest_contact_gap=float(np.max(gaps[gaps < CONTACT_TOLERANCE], initial=-np.inf)),
               smallest_open_gap=float(np.min(gaps[gaps >= CONTACT_TOLERANCE], initial=np.inf)),
               critical_positions=pos.tolist(), status=r.status, wall_s=time.time() - t0)
    return out


def _triple(d):
    return f"{d['n_c']} {d['n_f']} {d['n_m']}"


def _mob(d):
    return ",".join(f"{i}({f})" for i, f in zip(d["mobile"], d["freedoms"])) or "-"


def render(rows):
    ref_agree = sum(tuple(r["reference"][k] for k in ("n_c", "n_f", "n_m")) == r["paper"]
                    for r in rows)
    sim_rows = [r for r in rows if r.get("simulated")]
    sim_agree = sum(tuple(r["simulated"][k] for k in ("n_c", "n_f", "n_m")) == r["paper"]
                    for r in sim_rows)
    same = sum(r["compare"]["same"] for r in sim_rows)
    both = sum(r["compare"]["same"] and tuple(r["simulated"][k] for k in ("n_c", "n_f", "n_m"))
               == r["paper"] for r in sim_rows)
    md = io.StringIO()
    md.write("# Table 1: critical packings, contacts n_c, independent forces n_f, modes n_m\n\n")
    md.write("n_m = 2N - 2 + n_f - n_c; n_d = continuous freedoms of the contact graph on the "
             "sphere (2N - 3 - rank of its rigidity matrix); 'mobile' = circles that move "
             "with respect to the rigid backbone, with their freedoms (2 free, 1 in a slot).\n\n")
    md.write(f"## Reference (best-known Tammes packings): {ref_agree}/{len(rows)} rows equal "
             "the paper's\n\n")
    md.write("| N | n_c n_f n_m (ours) | n_c n_f n_m (paper, reference) | n_s | n_d | "
             "n_m = 1 + n_d | min angle (deg) | mobile (freedoms) | rattlers |\n")
    md.write("|---|---|---|---|---|---|---|---|---|\n")
    for r in rows:
        d, p = r["reference"], r["paper"]
        md.write(f"| {r['n']} | {_triple(d)} | {' '.join(map(str, p))} | {d['n_s']} | {d['n_d']} "
                 f"| {'yes' if d['check'] else 'no'} | {d['min_angle_deg']:.6f} | {_mob(d)} | "
                 f"{','.join(map(str, d['rattlers'])) or '-'} |\n")
    md.write(f"\n## Simulated (critical frame of one drying run per N, seed "
             f"{rows[0]['seed']}, 90 deg): {sim_agree}/{len(sim_rows)} rows equal the paper's; "
             f"{same}/{len(sim_rows)} packings are the reference one (rmsd <= "
             f"{sim_rows[0]['compare']['tol'] if sim_rows else ''}); both: {both}\n\n")
    md.write("| N | n_c n_f n_m (1 %) | n_c n_f n_m (0.2 %) | paper (reference) | n_d | "
             "n_m = 1 + n_d | min angle (deg) | ref. min angle | rmsd to ref. | "
             "rmsd w/o ref. mobile | same packing | counts = paper | mobile (freedoms) | "
             "largest contact gap / smallest open gap (d0) |\n")
    md.write("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    for r in rows:
        s = r.get("simulated")
        if not s:
            md.write(f"| {r['n']} | {r['status']} |\n")
            continue
        c, cc = r["compare"], r["compare_without_mobile"]
        md.write(f"| {r['n']} | {_triple(s)} | {_triple(r['simulated_tight'])} | "
                 f"{' '.join(map(str, r['paper']))} | {s['n_d']} | "
                 f"{'yes' if s['check'] else 'no'} | {s['min_angle_deg']:.4f} | "
                 f"{r['reference']['min_angle_deg']:.4f} | {c['rmsd']:.3f} | {cc['rmsd']:.3f} | "
                 f"{'yes' if c['same'] else ('yes, but mobile' if cc['same'] else 'no')} | "
                 f"{'yes' if tuple(s[k] for k in ('n_c', 'n_f', 'n_m')) == r['paper'] else 'no'} | "
                 f"{_mob(s)} | "
                 f"{r['largest_contact_gap']:.1e} / {r['smallest_open_gap']:.1e} |\n")
    return md.getvalue()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "out", "table1"))
    ap.add_argument("--ns", default="4-29")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    ns = parse_range(a.ns)
    os.makedirs(a.out, exist_ok=True)
    t0 = time.time()
    with ProcessPoolExecutor(max_workers=a.workers) as ex:
        rows = list(ex.map(_row, [(n, a.seed) for n in ns]))
    md = render(rows)
    atomic_write_text(os.path.join(a.out, "table1.md"), md)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["n", "ref_n_c", "ref_n_f", "ref_n_m", "ref_n_d", "ref_min_angle_deg",
                "paper_n_c", "paper_n_f", "paper_n_m", "sim_n_c", "sim_n_f", "sim_n_m",
                "sim_n_d", "sim_min_angle_deg", "sim_tight_n_c", "sim_tight_n_f",
                "sim_tight_n_m", "rmsd_to_reference", "rmsd_without_mobile", "same_packing"])
    for r in rows:
        d, s, t = r["reference"], r.get("simulated") or {}, r.get("simulated_tight") or {}
        w.writerow([r["n"], d["n_c"], d["n_f"], d["n_m"], d["n_d"], f"{d['min_angle_deg']:.9f}",
                    *r["paper"], s.get("n_c"), s.get("n_f"), s.get("n_m"), s.get("n_d"),
                    f"{s['min_angle_deg']:.6f}" if s else "", t.get("n_c"), t.get("n_f"),
                    t.get("n_m"), r.get("compare", {}).get("rmsd"),
                    r.get("compare_without_mobile", {}).get("rmsd"),
                    r.get("compare", {}).get("same")])
    atomic_write_text(os.path.join(a.out, "table1.csv"), buf.getvalue())
    write_json(os.path.join(a.out, "table1.json"),
               {"rows": rows, "contact_tolerance": CONTACT_TOLERANCE, "tight_tolerance": TIGHT,
                "wall_s": time.time() - t0, "note": "'paper' = Lauga & Brenner (2004) Table 1, "
                "reference column only"})
    sys.stdout.write(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
