"""Dry one droplet of N = 9 spheres and plot the second moment against the liquid volume.

    python examples/dry_droplet.py                 # N = 9, 90 degrees, seed 0 -> dry_droplet/
    python examples/dry_droplet.py -n 6 --out six

Writes the run (``topology.pdb``, ``trajectory.dcd``, ``frames.csv``, ``final.json``) into
``OUT/run``, reads the trajectory back with MDAnalysis (``omm_colloid.SecondMoment``) and
plots M (a^2) against V / V_c to ``OUT/m_vs_volume.png``. About 3 s.
"""
import os

import numpy as np

import omm_colloid as oc
from omm_colloid.cli import OneLineParser   # errors in one line, exit 2
from omm_colloid.system import MAX_SPHERES   # (more had been a traceback)
from omm_colloid.script_options import angle, check_out_dir, integer   # one-line errors


def main(argv=None):
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("-n", type=integer(2, MAX_SPHERES), default=9,
                   help="number of spheres (default 9)")
    p.add_argument("--contact-angle", type=angle, default=90.0, help="degrees (default 90)")
    p.add_argument("--seed", type=integer(0), default=0)
    p.add_argument("--out", default="dry_droplet", help="output folder (default dry_droplet)")
    args = p.parse_args(argv)
    check_out_dir(p, args.out)   # a file given as --out: one line, exit 2

    colloids = oc.Colloids.uniform(args.n, args.contact_angle)
    run_dir = os.path.join(args.out, "run")
    os.makedirs(run_dir, exist_ok=True)
    result = oc.dry(colloids, oc.DryingSettings(seed=args.seed), out_dir=run_dir)
    print(f"N = {args.n}: {result.status} ({result.end_reason}), {len(result.frames)} frames")
    print(f"critical packing: V_c = {result.critical['volume']:.4f} a^3, "
          f"M = {result.critical['second_moment']:.4f} a^2")
    print(f"final second moment M = {result.second_moment:.4f} a^2")

    # read the trajectory back with MDAnalysis (the DCD is in Angstrom, 1 a = 10 A)
    u = oc.load_run(run_dir)
    M = oc.SecondMoment(u.atoms).run().results.second_moment
    assert np.allclose(M, [row["second_moment"] for row in result.frames], rtol=1e-5)
    volume = np.array([row["volume"] for row in result.frames])

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.semilogx(volume / result.critical["volume"], M, "-", lw=1.5)
    ax.axvline(1.0, color="0.6", ls="--", lw=1, label="critical volume")
    ax.set_xlabel(r"$V / V_c$")
    ax.set_ylabel(r"second moment $\mathcal{M}$ ($a^2$)")
    ax.set_title(f"N = {args.n}, contact angle {args.contact_angle:g} deg")
    ax.invert_xaxis()
    ax.legend(frameon=False)
    fig.tight_layout()
    png = os.path.join(args.out, "m_vs_volume.png")
    fig.savefig(png, dpi=120)
    print(f"wrote {png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
