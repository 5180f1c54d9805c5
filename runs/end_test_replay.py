"""Replay the end test of the drying (packing unchanged while the volume falls) on stored runs.

For each run folder (``final.json``, ``frames.csv``, ``topology.pdb``, ``trajectory.dcd``),
:func:`omm_colloid.protocol.replay_end_test` applies the protocol's end test frame by frame from
the run's critical frame, with the run's own ``end_tol``, volume ratio (the Evolver engine's
``end_volume_ratio`` option, else the settings') and shape comparison (with the contacts
closed where the run's Evolver options say ``end_closed_contacts``; runs before session 19 do
not) and rigidity rule (the test fires only on a rigid packing where the options say
``end_rigid``; runs before session 20 do not) unless ``--tol`` / ``--ratio`` / ``--closed`` /
``--raw`` / ``--rigid`` / ``--any-packing`` are given.
Prints the anchors (frames at which the packing counted as changed, with the scale-free shape
distance that made it so), the frame at which the test fires or "never", and the volume factor
reached since the last anchor. ``--json OUT`` writes the same. A folder given that is not a
run, or a damaged one: one line on stderr naming each (``end_test_replay.py: error: ...``),
exit 2, before anything is printed or written.

    python runs/end_test_replay.py runs/out/s16_n5_30_from2vc [--tol 1e-3] [--ratio 2] [--closed]
        [--rigid]
"""
import json
import os
import sys

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    import numpy as np

    from omm_colloid.analysis import _quiet_failed_readers, load_run
    from omm_colloid.output import UNENDED, read_final
    from omm_colloid.protocol import read_frames, replay_end_test
    from omm_colloid.script_options import existing_dir, integer, number, out_file


def replay(run_dir, tol=None, ratio=None, closed=None, rigid=None):
    """The replay of one run folder as a dict; ValueError (one line, naming the file) for a
    folder that is not a run, a damaged file, or frames that stop before the critical one."""
    fin = read_final(run_dir, strict=True)
    if fin is None:
        raise ValueError(f"{run_dir}: not a run folder (no final.json)")
    if not fin.get("critical"):   # a run, but one the end test never applied to
        return {"run": run_dir, "status": fin.get("status"), "end_reason": fin.get("end_reason"),
                "note": "no critical volume: the end test never applied"}
    par = fin["parameters"]
    ev_opt = (fin.get("evolver") or {}).get("options", {})
    tol = par["end_tol"] if tol is None else tol
    ratio = (ev_opt.get("end_volume_ratio") or par["end_volume_ratio"]) if ratio is None else ratio
    closed = bool(ev_opt.get("end_closed_contacts", False)) if closed is None else closed
    rigid = bool(ev_opt.get("end_rigid", False)) if rigid is None else rigid
    rows, u = read_frames(run_dir), load_run(run_dir, fin)
    n = min(len(rows), len(u.trajectory))
    k_c = fin["critical"]["frame"]
    if fin.get("status") not in UNENDED and len(rows) != fin.get("n_frames"):
        raise ValueError(f"{os.path.join(run_dir, 'frames.csv')} holds {len(rows)} frames, "
                         f"final.json records {fin.get('n_frames')}")   # (the DCD: load_run)
    if not n > k_c:
        raise ValueError(f"{run_dir}: its frames.csv and trajectory.dcd hold {len(rows)} "
                         f"and {len(u.trajectory)} frames, which stop before the critical "
                         f"frame {k_c}")
    pos = np.array([ts.positions / 10.0 for ts in u.trajectory[:n]])   # Angstrom -> a
    vol = np.array([r["volume"] for r in rows[:n]])
    radii = np.asarray(fin["radii"], float)
    res = replay_end_test(pos, vol, k_c, tol, ratio,
                          radii if closed else None, radii if rigid else None)
    return {"run": run_dir, "status": fin["status"], "end_reason": fin["end_reason"],
            "end_tol": tol, "end_volume_ratio": ratio, "closed_contacts": closed,
            "rigid_only": rigid,
            "critical_frame": k_c,
            "frames": n, **res}


def main(argv=None):
    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", type=existing_dir, help="run folders")
    ap.add_argument("--tol", type=number(gt=0.0), help="end_tol (default: the run's)")
    ap.add_argument("--ratio", type=number(gt=1.0), help="volume ratio (default: the run's)")
    shape = ap.add_mutually_exclusive_group()
    shape.add_argument("--closed", action="store_true", default=None,
                       help="compare the shapes with their contacts closed")
    shape.add_argument("--raw", dest="closed", action="store_false",
                       help="compare the raw scale-free shapes")
    rule = ap.add_mutually_exclusive_group()
    rule.add_argument("--rigid", action="store_true", default=None,
                      help="fire only on a rigid packing (packing.is_rigid)")
    rule.add_argument("--any-packing", dest="rigid", action="store_false",
                      help="fire on any unchanged packing, floppy or rigid")
    ap.add_argument("--last", type=integer(1), default=5,
                    help="anchors printed per run (default 5)")
    ap.add_argument("--json", type=out_file, help="write the results here")
    a = ap.parse_args(argv)
    out, errors = [], []
    for d in a.runs:
        with _quiet_failed_readers():   # no MDAnalysis __del__ traceback after a damaged DCD
            try:
                out.append(replay(d, a.tol, a.ratio, a.closed, a.rigid))
            except (OSError, ValueError) as e:   # the readers' errors name the file
                errors.append(str(e))
            except (KeyError, TypeError) as e:   # a final.json without a field a run has
                errors.append(f"{os.path.join(d, 'final.json')}: not a run's "
                              f"({type(e).__name__}: {e})")
    if errors:
        ap.error("; ".join(errors))
    for r in out:
        d = r["run"]
        if "note" in r:
            print(f"{d}: {r['note']}")
            continue
        fired = ("never" if r["ended_at"] is None else
                 f"at frame {r['ended_at']} (V = {r['volume']:.5g})")
        print(f"{d}: {r['status']} ({r['end_reason']}); critical frame {r['critical_frame']}, "
              f"{r['frames']} frames, end_tol {r['end_tol']:g}, ratio {r['end_volume_ratio']:g}, "
              f"{'contacts closed' if r['closed_contacts'] else 'raw shapes'}"
              f"{', rigid packings only' if r['rigid_only'] else ''}")
        print(f"  {len(r['anchors'])} anchors; the test fires {fired}; volume factor since the "
              f"last anchor {r['factor']:.4f}")
        for k, v, dist in r["anchors"][-a.last:]:
            why = "first frame after V_c" if dist is None else f"shape moved {dist:.6g}"
            print(f"    anchor frame {k}, V = {v:.5g}: {why}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
