"""Cost and accuracy of the Surface Evolver engine's relaxation settings, side by side.

Runs the same drying (N, contact angle, seed) with several engine settings for the first
``--steps`` volume steps (or to the end: ``--steps 0``) and writes, per setting, the wall time
per volume step (the start's relaxation, frame 0, included in the time, not in the steps), the Evolver iterations, and M(V); then the largest |M - M_ref| / M_ref over
the common volumes against the first (reference) setting. Each drying's progress bar goes to
stderr (``--quiet``: none).

    python runs/evolver_speed.py --n 4 --angle 90 --steps 20 --out runs/out/evolver_speed
"""
import json
import os
import sys
import time

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    from omm_colloid import evolver
    from omm_colloid.protocol import DryingSettings, stop_if_interrupted
    from omm_colloid.system import Colloids
    from omm_colloid.script_options import angle, check_out_dir, integer, need_evolver, spheres

SETTINGS = {   # explicit, so a setting means the same whatever the engine's defaults
    # the engine's first scheme (the reference); 12-point lines, the mesh of the measurements
    "joint": {"line_points": 12, "scheme": "joint", "etol": 1e-6},
    "split": {"line_points": 12, "scheme": "split", "etol": 1e-6, "mesh_upkeep": "u; V"},
    "split-bare": {"line_points": 12, "scheme": "split", "etol": 1e-6, "mesh_upkeep": ""},
    "split-e5-bare": {"line_points": 12, "scheme": "split", "etol": 1e-5, "mesh_upkeep": ""},
    "newton": {"line_points": 12, "scheme": "newton", "etol": 1e-5, "mesh_upkeep": "u; V"},
    "newton-e6": {"line_points": 12, "scheme": "newton", "etol": 1e-6, "mesh_upkeep": "u; V"},
    "newton-bare": {"line_points": 12, "scheme": "newton", "etol": 1e-5, "mesh_upkeep": ""},
    "newton-fine": {"scheme": "newton", "etol": 1e-6, "line_points": 16,
                    "mesh_upkeep": "u; V"},
    "newton-16": {"scheme": "newton", "etol": 1e-5, "line_points": 16,
                  "mesh_upkeep": "u; V"},
    # session 4: the mesh and centres moved to the new volume before relaxing
    "newton-16-predict": {"scheme": "newton", "etol": 1e-5, "line_points": 16,
                          "mesh_upkeep": "u; V", "predict": True},
    # ... and the start near the first contact (start_gap): the engine's defaults
    "newton-16-gap": {"scheme": "newton", "etol": 1e-5, "line_points": 16,
                      "mesh_upkeep": "u; V", "start_gap": 0.05},
    "newton-16-gap-predict": {"scheme": "newton", "etol": 1e-5, "line_points": 16,
                              "mesh_upkeep": "u; V", "start_gap": 0.05, "predict": True},
    # session 5: the fresh mesh relaxed with the centres fixed before the first Newton step
    "newton-16-settle": {"scheme": "newton", "etol": 1e-5, "line_points": 16,
                         "mesh_upkeep": "u; V", "start_gap": 0.05, "predict": True,
                         "settle": 400},
    # session 6: a round whose Newton step gains < newton_tol ends the volume step
    "newton-16-ntest": {"scheme": "newton", "etol": 1e-5, "line_points": 16,
                        "mesh_upkeep": "u; V", "start_gap": 0.05, "predict": True,
                        "settle": 400, "newton_tol": 1e-5},
    "newton-16-ntest7": {"scheme": "newton", "etol": 1e-5, "line_points": 16,
                         "mesh_upkeep": "u; V", "start_gap": 0.05, "predict": True,
                         "settle": 400, "newton_tol": 1e-7},
}
# settings measured before "predict" and "start_gap" existed: without them
for _v in SETTINGS.values():
    _v.setdefault("predict", False)
    _v.setdefault("start_gap", None)
    _v.setdefault("settle", 0)
    _v.setdefault("newton_tol", 0.0)


def main():
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=spheres(), default=4)
    p.add_argument("--angle", type=angle, default=90.0)
    p.add_argument("--seed", type=integer(0), default=0)
    p.add_argument("--steps", type=integer(0), default=20, help="volume steps (0: to the end)")
    p.add_argument("--settings", default="joint,split",
                   help="comma-separated names of SETTINGS (default joint,split)")
    p.add_argument("--out", default="runs/out/evolver_speed")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    a = p.parse_args()
    names = a.settings.split(",")
    bad = [name for name in names if name not in SETTINGS]
    if bad:
        p.error(f"--settings: {bad[0]!r} is not one of {', '.join(SETTINGS)}")
    twice = [name for k, name in enumerate(names) if name in names[:k]]
    if twice:   # each setting's drying has one folder
        p.error(f"--settings: {twice[0]!r} given twice in {a.settings!r}")
    need_evolver(p)
    check_out_dir(p, a.out)
    col = Colloids.uniform(a.n, a.angle)
    rows = {}
    for name in names:
        opts = dict(SETTINGS[name], max_steps=a.steps or None)
        d = os.path.join(a.out, f"N{a.n}-{a.angle:g}-s{a.seed}-{name}")
        t = time.time()
        r = stop_if_interrupted(evolver.dry(col, DryingSettings(engine="evolver", seed=a.seed),
                                            out_dir=d, options=opts, progress=not a.quiet))
        wall = time.time() - t
        ex = getattr(r, "evolver", {})
        steps = max(1, r.volume_steps)
        rows[name] = {"options": opts, "wall_s": wall, "steps": steps,
                      "s_per_step": wall / steps, "status": r.status,
                      "end": r.end_reason, "M_final": r.second_moment,
                      "iterations": ex.get("iterations"),
                      "unconverged_steps": ex.get("unconverged_steps"),
                      "critical": None if r.critical is None else
                      {k: r.critical[k] for k in ("frame", "volume", "second_moment")},
                      "MV": [(f["volume"], f["second_moment"]) for f in r.frames]}
        ref = rows[next(iter(rows))]["MV"]
        k = min(len(ref), len(rows[name]["MV"]))
        dev = max(abs(m - m0) / m0 for (_, m0), (_, m) in zip(ref[:k], rows[name]["MV"][:k]))
        rows[name]["max_rel_dM_vs_ref"] = dev
        print(f"{name:12s} steps {steps:4d} wall {wall:8.1f} s  {wall / steps:7.3f}"
              f" s/step  iters {ex.get('iterations')}  unconv {ex.get('unconverged_steps')}"
              f"  M_final {r.second_moment:.4f}  max|dM|/M vs ref {dev:.2e}  {r.end_reason}",
              flush=True)
        with open(os.path.join(a.out, f"N{a.n}-{a.angle:g}-s{a.seed}.json"), "w") as fh:
            json.dump(rows, fh, indent=1)


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
