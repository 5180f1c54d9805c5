"""What a kept Surface Evolver surface shows: a letting-go or a crumpled mesh (issue 8).

Reads a datafile dumped by the Evolver engine (``evolver_end.fe`` or ``evolver_failure.fe`` in a run folder) and
prints, per sphere, its contact-line radius (:func:`omm_colloid.evolver.line_radii`) and
the distance of its centre from the free surface's vertex centroid; then the degenerate
facets (area below 1e-6 a^2), the free area, and how deep free vertices reach into the
wetted cores (:func:`omm_colloid.evolver.penetration`). One collapsed line on an otherwise
sound mesh is the liquid letting go of that sphere; degenerate facets everywhere, every line
small and vertices inside the spheres is a crumpled mesh.

    python runs/evolver_surface.py runs/out/s7_n6_90_sh05/N6-90-s0/evolver/evolver_failure.fe
"""
import re
import sys

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    import numpy as np

    from omm_colloid.evolver import line_radii, penetration
    from omm_colloid.script_options import existing_file

TINY_FACET = 1e-6   # a^2


def _section(text, name, following):
    start = re.search(rf"^{name}\b", text, re.M)
    end = re.search(rf"^{following}\b", text, re.M)
    if start is None or end is None:
        raise ValueError(f"no '{name}' section: not an Evolver dump")
    return text[start.end():end.start()]


def read_dump(path):
    """``(centres (N, 3), wetted radii (N,), vertices (M, 3), constraint of each vertex (M,),
    facet areas)`` of an Evolver engine dump (constraint 0: a free vertex)."""
    text = open(path).read()
    names = sorted({int(i) for i in re.findall(r"\bcx(\d+) = ", text)})
    if not names:
        raise ValueError("no sphere centres cx1, cx2, ...: not an Evolver engine dump")
    centres = np.array([[float(re.search(rf"\bc{ax}{i} = (\S+)", text).group(1))
                         for ax in "xyz"] for i in names])
    radii = np.array([float(m.group(1)) if (m := re.search(rf"\bra{i} = (\S+)", text))
                      else 1.0 for i in names])
    verts, cons = [], []
    for line in _section(text, "vertices", "edges").splitlines()[1:]:
        p = line.split()
        if len(p) < 4 or "fixed" in p:     # the isolated vertex carrying U_R
            continue
        verts.append([float(x) for x in p[1:4]])
        m = re.search(r"constraints? (\d+)", line)
        cons.append(int(m.group(1)) if m else 0)
    areas = [float(x) for x in re.findall(r"area ([0-9.eE+-]+)",
                                          _section(text, "faces", "bodies"))]
    return centres, radii, np.array(verts), np.array(cons), np.array(areas)


def main(argv=None):
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("dump", type=existing_file)
    args = ap.parse_args(argv)
    try:
        centres, radii, verts, cons, areas = read_dump(args.dump)
    except (OSError, ValueError) as e:
        ap.error(f"{args.dump}: {e}")
    n = len(centres)
    free = verts[cons == 0]
    if len(free) == 0:
        ap.error(f"{args.dump}: no free-surface vertex (every vertex lies on a contact line): "
                 "nothing to measure")
    on_line = cons > 0
    rho = line_radii(cons[on_line] - 1, verts[on_line], n)
    middle = free.mean(axis=0)
    print(f"{n} spheres, {len(verts)} vertices ({len(free)} free), {len(areas)} facets")
    print("sphere  line radius (a)  centre from free-vertex centroid (a)")
    for i in range(n):
        print(f"{i + 1:6d}  {rho[i]:15.4f}  {np.linalg.norm(centres[i] - middle):10.3f}")
    print(f"degenerate facets (< {TINY_FACET:g} a^2): {int(np.sum(areas < TINY_FACET))}; "
          f"free area {areas.sum():.4f} a^2")
    print(f"deepest free vertex inside a wetted core: {penetration(free, centres, radii):.4f} a "
          "(negative: all outside)")


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
