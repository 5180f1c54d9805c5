#!/usr/bin/env python
"""The capillary spring of the full surface (Surface Evolver) against the linear laws.

Identical spheres sit on a droplet of radius R at Young's angle, two of them on opposite
poles (``--cluster pair``) or six on the vertices of an octahedron (``--cluster
octahedron``, the default: the four on the equator hold the droplet sideways); the liquid
volume is fixed. Sphere 2 is pulled outward along the axis in steps of ``h`` (sphere 1, on
the opposite pole, is the engine's fixed gauge, and the droplet, free to move, centres itself
between them), so each of the two is ``u = delta / 2`` further from the droplet's centre than
Young's distance. At each step the free surface is relaxed with the centres fixed, and the
restoring force on each sphere is the derivative of the relaxed energy, the engine's reduced
gradient ``G``
(:meth:`omm_colloid.evolver.Backend.reduced_gradient`, the envelope theorem). The pull goes on
until the liquid lets go of the spheres (contact-line radius below ``detach_radius``) or
``--max-delta``.

Beside it, the force ``(H_11 + H_12) u`` of the same displacement under

- ``fd``, ``volume``: the OpenMM engine's laws (:func:`omm_colloid.forces.capillary_hessian`),
- ``rigid``: the exact expansion of the surface energy with the droplet held a sphere
  (:func:`omm_colloid.geometry.spherical_hessian`).

The full surface may deform near the spheres; the laws hold it spherical. A triangulated
surface has its equilibrium slightly off Young's distance, so the summary measures from the
mesh's own equilibrium ``u0`` (where ``G`` changes sign): the stiffness ``dG/du`` over the
first ``0.05 a`` beyond it, the largest restoring force and the displacement at which the
liquid let go.

Writes ``OUT/spring_<cluster>_<theta>_<R>_<points>.csv`` per case (``_s<spacing>_d<max
delta>`` added when those are not the defaults; resumable: a finished case is read back), and ``OUT/spring_<cluster>_<R>.md``, ``.json`` and ``.png``.

Usage: python runs/evolver_spring.py [--cluster octahedron|pair] [--angles 90,150] [--R 2]
       [--line-points 12,16] [--max-delta D] [--out runs/out/evolver_spring] [--quiet]

The table goes to stdout; one line per pull step goes to stderr (``--quiet``: none). Where
Surface Evolver fails before a case's first pull (building or settling the start mesh) or at
it: exit 1 with one line naming the case, no table, no file of that case (its ``.part`` is
removed); the cases finished before it keep their files, and ``--out`` folders this run made
are removed again where they are still empty.
"""
from __future__ import annotations

import csv
import json
import math
import os
import sys
import time

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    import numpy as np

    from omm_colloid.output import folders_to_make, remove_made_folders
    from omm_colloid.script_options import check_out_dir, float_list, int_list, number

HERE = os.path.dirname(os.path.abspath(__file__))
#: pull step in delta (a) and the largest pull, per contact angle: the liquid lets go of a
#: sphere after a retreat of about a (1 + cos theta) (0.13 a at 150 deg)
STEP = {30.0: 0.1, 90.0: 0.05, 150.0: 0.02}
FIELDS = ["delta", "u", "energy", "force", "line_radius", "vertices", "wall_s"]


#: sphere directions: 1 (the engine's fixed gauge) and 2 (pulled) on the z axis, and for the
#: octahedron four more on the equator, which hold the droplet sideways (with two spheres
#: its sideways drift costs energy only at fourth order, and at 150 deg the surface wandered
#: off: contact lines of 0.2-0.8 a where Young's gives 0.28 a, forces of -2.4 to +3.1)
CLUSTERS = {"pair": [[0, 0, -1.0], [0, 0, 1.0]],
            "octahedron": [[0, 0, -1.0], [0, 0, 1.0], [1.0, 0, 0], [-1.0, 0, 0],
                           [0, 1.0, 0], [0, -1.0, 0]]}


def law_stiffness(R, theta, n):
    """Per-sphere stiffness ``H_11 + H_12`` (gamma_D) of the symmetric pull of spheres 1 and
    2 (the others where they are), per law."""
    from omm_colloid.forces import capillary_hessian
    from omm_colloid.geometry import DropletState, spherical_hessian
    a, t = np.ones(n), np.full(n, theta)
    st = DropletState(R, a, t)
    out = {law: capillary_hessian(st, law) for law in ("fd", "volume")}
    out["rigid"] = spherical_hessian(R, a, t)
    return {k: float(H[0, 0] + H[0, 1]) for k, H in out.items()}


def pull(theta, R, points, spacing, h, max_delta, path, progress=True, cluster="octahedron"):
    """Run one case, appending rows to ``path + ".part"`` as they come, renamed ``path`` at the
    end; returns the rows. EngineStop where the case has no result: Evolver failed before
    the first pull (building or settling the start mesh) or at it (delta 0, nothing to
    summarise); then, as on any other exception, the ``.part`` file it wrote is removed."""
    from omm_colloid import evolver as ev
    from omm_colloid.geometry import DropletState
    from omm_colloid.protocol import DryingSettings, EngineStop
    from omm_colloid.system import Colloids
    dirs = np.array(CLUSTERS[cluster])
    n = len(dirs)
    col = Colloids.uniform(n, theta)
    # (a static pull, not a drying: its mesh is bounded by main's check of --spacing, not
    # by the engine's max_vertices)
    opts = {"line_points": points, "max_vertices": ev.MAX_MESH_VERTICES}
    if spacing:
        opts["spacing"] = spacing
    b = ev.Backend(col, DryingSettings(), opts)
    fix, _ = ev._fix_commands(n)
    detach = ev.EVOLVER_DEFAULTS["detach_radius"]

    def relaxed():
        # the mesh upkeep once, then CG and Newton steps of the surface to |dU| < 1e-9
        b.session.run(f"{fix}; conj_grad on; g 50; u; V; g 20; conj_grad off")
        return b._repeat(f"{fix}; conj_grad on; g 20; conj_grad off; hessian_seek; "
                         "hessian_seek", 40, math.inf, tol=1e-9)[0]

    rows, t0 = [], time.time()
    part, done = path + ".part", False
    try:
        st = DropletState(R, col.a, col.theta_deg)
        b.set_positions(dirs * st.d[:, None])
        b.set_droplet(st)
        # the engine's first-step settling of the fresh mesh (CG, centres fixed)
        b._settle(b.session.values(["total_energy"])[0])
        with open(part, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=FIELDS)
            w.writeheader()
            delta = 0.0
            while delta <= max_delta + 1e-12:
                try:
                    relaxed()
                    b._recentre_poles(0.0, always=True)   # the lines moved with the pull
                    e = relaxed()
                    force = float(b.reduced_gradient()[2])    # sphere 2's z
                    radius = float(ev.line_radii(*ev.line_points(b.session), n).min())
                    nv = int(b.session.values(["vertex_count"])[0])
                except EngineStop as exc:
                    # the mesh failed (a shrinking contact line): a last row without a
                    # surface (nan) records where, and the pull ends
                    if not rows:   # at the first pull: no curve, no result
                        raise EngineStop("the surface failed at the first pull (delta 0): "
                                         f"{str(exc).splitlines()[0]}") from None
                    e = force = radius = math.nan
                    nv = rows[-1]["vertices"] if rows else 0
                    if progress:
                        print(f"  theta {theta:g} R {R:g} points {points}: delta {delta:.3f}:"
                              f" the surface failed ({str(exc).splitlines()[0]})",
                              file=sys.stderr, flush=True)
                row = {"delta": delta, "u": delta / 2, "energy": e, "force": force,
                       "line_radius": radius, "vertices": nv,
                       "wall_s": round(time.time() - t0, 1)}
                w.writerow(row)
                fh.flush()
                rows.append(row)
                if math.isnan(radius):
                    break
                if progress:
                    print(f"  theta {theta:g} R {R:g} points {points}: delta {delta:.3f} "
                          f"G {force:+.5f} line {radius:.4f} ({row['wall_s']:.0f} s)",
                          file=sys.stderr, flush=True)
                if radius < detach:
                    break
                step = np.zeros((n, 3))
                step[1, 2] = h
                b._move(step)
                delta += h
        done = True
    finally:
        b.close()
        if not done and os.path.exists(part):   # (the file this call wrote)
            os.unlink(part)
    os.replace(part, path)
    return rows


def read_rows(path):
    with open(path, newline="") as fh:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def summary(rows, laws, detach):
    """Mesh equilibrium u0, stiffness dG/du over 0.05 a beyond it, largest force, let-go u.
    Where G > 0 already at u = 0 (the mesh's equilibrium is inside Young's distance), u0 is
    extrapolated from the first two points and the stiffness taken from u = 0 on."""
    failed = math.isnan(rows[-1]["line_radius"])     # the surface failed at the last pull
    end = rows[-1]
    rows = rows[:-1] if failed else rows
    if not rows:
        raise ValueError("the surface failed at the first pull: nothing to summarise")
    u = np.array([r["u"] for r in rows])
    G = np.array([r["force"] for r in rows])
    s = {"u0": float("nan"), "stiffness": float("nan")}
    k = np.nonzero((G[:-1] <= 0) & (G[1:] > 0))[0]
    if len(k) or (len(G) > 1 and G[0] > 0):
        i = k[0] if len(k) else 0
        u0 = u[i] - G[i] * (u[i + 1] - u[i]) / (G[i + 1] - G[i])
        lo = max(u0, u[0])
        near = (u >= lo - 1e-12) & (u <= lo + 0.05 + 1e-9)
        if near.sum() < 2:
            near = np.zeros(len(u), bool)
            near[i:i + 2] = True
        s = {"u0": float(u0), "stiffness": float(np.polyfit(u[near], G[near], 1)[0])}
    last = rows[-1]
    s.update({"max_force": float(G.max()), "u_at_max_force": float(u[np.argmax(G)]),
              "let_go_u": float(last["u"]) if last["line_radius"] < detach else None,
              "surface_failed_u": float(end["u"]) if failed else None,
              "last_u": float(last["u"]), "last_line_radius": float(last["line_radius"]),
              "vertices": int(rows[0]["vertices"]), "wall_s": float(last["wall_s"]),
              **{f"k_{law}": v for law, v in laws.items()}})
    s["full_over_fd"] = s["stiffness"] / laws["fd"]
    s["full_over_rigid"] = s["stiffness"] / laws["rigid"]
    return s


def plot(cases, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    angles = sorted({c["theta"] for c in cases})
    fig, axes = plt.subplots(1, len(angles), figsize=(4.2 * len(angles), 3.6), squeeze=False)
    for ax, th in zip(axes[0], angles):
        for c in (c for c in cases if c["theta"] == th):
            u = np.array([r["u"] for r in c["rows"]])
            G = np.array([r["force"] for r in c["rows"]])
            ax.plot(u, G, "o-", ms=3, label=f"full surface, {c['points']}-point lines")
        c = next(c for c in cases if c["theta"] == th)
        uu = np.linspace(0, max(r["u"] for r in c["rows"]), 50)
        for law, style in (("fd", "--"), ("volume", ":"), ("rigid", "-.")):
            ax.plot(uu, c["summary"][f"k_{law}"] * uu, style, label=f"linear: {law}")
        top = max(np.nanmax([r["force"] for r in c["rows"]]) for c in cases
                  if c["theta"] == th)
        ax.set_ylim(min(-0.05, ax.get_ylim()[0]), 1.3 * max(top, 0.05))
        ax.set_xlabel("pull u (a)")
        ax.set_ylabel("restoring force (gamma_D a)")
        ax.set_title(f"theta = {th:g} deg, R = {c['R']:g} a")
        ax.axhline(0, color="0.6", lw=0.5)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None):
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cluster", default="octahedron", choices=sorted(CLUSTERS))
    ap.add_argument("--angles", type=float_list(), default="90,150",
                    help="contact angles (deg; default 90,150: at 30 deg the octahedron's "
                         "spheres overlap on R = 2 a, take --cluster pair)")
    ap.add_argument("--R", type=number(gt=1.2, le=100.0), default=2.0,
                    help="droplet radius (a), in (1.2, 100]")
    ap.add_argument("--line-points", type=int_list(), default="12,16")
    ap.add_argument("--spacing", type=number(gt=0.0), default=0.3,
                    help="free-surface edge length at the start (a; the 150 deg lines are "
                         "short, and their spacing would need ~4000 vertices)")
    ap.add_argument("--max-delta", type=number(), default=None,
                    help="largest pull delta (a); default 40 steps")
    ap.add_argument("--out", default=os.path.join(HERE, "out", "evolver_spring"))
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    a = ap.parse_args(argv)
    angles, points = a.angles, a.line_points
    for t in angles:
        if t not in STEP:
            ap.error(f"--angles {t:g}: one of {', '.join(f'{k:g}' for k in STEP)}")
    from omm_colloid import evolver as ev
    from omm_colloid.protocol import EngineStop
    for p in points:
        if p < 6:
            ap.error(f"--line-points {p}: need at least 6")
        try:
            ev.check_options({"line_points": p})   # (the spacing: below, named as such)
        except ValueError as e:
            ap.error(f"--line-points: {e}")
    try:                           # the start mesh's size, before any mesh is built
        ev.check_options({"spacing": a.spacing})
        ev.check_mesh_size(a.R, a.spacing)
    except (ValueError, EngineStop) as e:
        ap.error(f"--spacing: {e}")
    from scipy.spatial.distance import pdist

    from omm_colloid.geometry import center_distance
    dirs = np.array(CLUSTERS[a.cluster])
    n = len(dirs)
    for t in angles:
        # at Young's distance the spheres must not overlap (octahedron: d > sqrt(2) a)
        gap = float(pdist(dirs * center_distance(a.R, [1.0], [t])[0]).min())
        if gap < 2.0:
            ap.error(f"--angles {t:g}: the {a.cluster}'s spheres overlap on a droplet of "
                     f"R = {a.R:g} a (centres {gap:.3f} a apart); take a larger --R or "
                     "--cluster pair")
    if a.max_delta is not None and not a.max_delta >= 0:
        ap.error(f"--max-delta {a.max_delta:g}: need a pull of 0 a or more")

    # a case's file names every setting of its pull (the defaults' names are those of before)
    extra = ("" if a.spacing == 0.3 and a.max_delta is None else
             f"_s{a.spacing:g}" + ("" if a.max_delta is None else f"_d{a.max_delta:g}"))

    def path_of(th, p):
        return os.path.join(a.out, f"spring_{a.cluster}_{th:g}_{a.R:g}_{p}{extra}.csv")
    if not all(os.path.exists(path_of(th, p)) for th in angles for p in points):
        try:                       # a case to compute (finished ones are only read back)
            ev.find_evolver()
        except ev.EvolverNotFound as e:
            ap.error(f"Surface Evolver: {e}")
    made = folders_to_make(a.out)   # removed again, where still empty, if a case fails
    check_out_dir(ap, a.out)
    cases = []
    try:
        for th in angles:
            laws = law_stiffness(a.R, th, n)
            for p in points:
                path = path_of(th, p)
                if os.path.exists(path):
                    try:   # (one that an earlier version wrote with no curve, or damaged)
                        rows = read_rows(path)
                        s = summary(rows, laws, ev.EVOLVER_DEFAULTS["detach_radius"])
                    except (OSError, ValueError, KeyError, IndexError) as e:
                        print(f"evolver_spring.py: {path}: {e} (remove it to compute the "
                              "case again)", file=sys.stderr)
                        return 1
                else:
                    h = STEP[th]
                    rows = pull(th, a.R, p, a.spacing, h, a.max_delta or 40 * h, path,
                                progress=not a.quiet, cluster=a.cluster)
                    s = summary(rows, laws, ev.EVOLVER_DEFAULTS["detach_radius"])
                cases.append({"cluster": a.cluster, "theta": th, "R": a.R, "points": p,
                              "summary": s, "rows": rows})
    except EngineStop as e:   # no table: the finished cases' files stay, to be read back
        remove_made_folders(made)
        kept = ("nothing written" if not os.path.isdir(a.out) else
                f"no table written; the finished cases' files in {a.out} are kept and read "
                "back by a rerun")
        print(f"evolver_spring.py: theta {th:g}, {p}-point lines: Surface Evolver failed: "
              f"{str(e).splitlines()[0]} ({kept})", file=sys.stderr)
        return 1
    except BaseException:
        remove_made_folders(made)
        raise
    head = ("| theta | line points | vertices | mesh u0 (a) | full dG/du | fd | volume | rigid "
            "| full / fd | full / rigid | largest force (u) | let go at u | wall s |")
    lines = [head, "|" + "---|" * 13]
    for c in cases:
        s = c["summary"]
        go = (f"{s['let_go_u']:.3f}" if s["let_go_u"] is not None else
              f"> {s['last_u']:.3f} (the surface failed at {s['surface_failed_u']:.3f})"
              if s["surface_failed_u"] is not None else f"> {s['last_u']:.3f}")
        lines.append(f"| {c['theta']:g} | {c['points']} | {s['vertices']} | {s['u0']:.4f} "
                     f"| {s['stiffness']:.3f} | {s['k_fd']:.3f} | {s['k_volume']:.3f} "
                     f"| {s['k_rigid']:.3f} | {s['full_over_fd']:.2f} "
                     f"| {s['full_over_rigid']:.2f} "
                     f"| {s['max_force']:.3f} ({s['u_at_max_force']:.3f}) | {go} "
                     f"| {s['wall_s']:.0f} |")
    text = (f"Droplet radius R = {a.R:g} a, {a.cluster} ({n} spheres), "
            "two opposite spheres pulled apart (u per sphere); "
            "stiffnesses in gamma_D, forces in gamma_D a.\n\n" + "\n".join(lines) + "\n")
    with open(os.path.join(a.out, f"spring_{a.cluster}_{a.R:g}.md"), "w") as fh:
        fh.write(text)
    with open(os.path.join(a.out, f"spring_{a.cluster}_{a.R:g}.json"), "w") as fh:
        json.dump([{k: c[k] for k in ("cluster", "theta", "R", "points", "summary")}
                   for c in cases], fh, indent=1)
    try:
        plot(cases, os.path.join(a.out, f"spring_{a.cluster}_{a.R:g}.png"))
    except ImportError:
        print(f"matplotlib not installed: no spring_{a.cluster}_{a.R:g}.png", file=sys.stderr)
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
