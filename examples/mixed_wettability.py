"""A droplet carrying spheres of two wettabilities (the paper's Fig. 5 setting).

    python examples/mixed_wettability.py                    # N = 9: 2 spheres at 160, 7 at 20 deg
    python examples/mixed_wettability.py --n1 4 --angle1 160 --angle2 20
    python examples/mixed_wettability.py -n 6 --n1 2        # quicker

n1 spheres have contact angle ``--angle1`` (degrees through the liquid: 160 is hydrophobic,
sitting mostly outside the droplet), the other N - n1 ``--angle2``; ``--n1 0`` or ``--n1 N``
is the single-wettability run to compare with (its summary's psi of the other kind is null).
The critical packing is a
circle packing of unequal circles of influence psi_i = asin(a / d_i(R)); the final cluster
differs from the single-wettability one. Writes ``OUT/run`` and ``OUT/summary.json`` (final and
critical second moments, the paper's full-simulation value for N = 9 where it gives one).
N = 9 takes about 20 s.
"""
import json
import os

import numpy as np

import omm_colloid as oc
from omm_colloid.cli import OneLineParser   # errors in one line, exit 2
from omm_colloid.system import MAX_SPHERES   # (more had been a traceback)
from omm_colloid.script_options import angle, check_out_dir, integer   # one-line errors
#: Lauga & Brenner (2004) Fig. 5 (reference): {"n1,n2": final M of their full simulation}
from omm_colloid.reference import PAPER_FIG5


def main(argv=None):
    p = OneLineParser(description=__doc__.splitlines()[0])
    p.add_argument("-n", type=integer(2, MAX_SPHERES), default=9)
    p.add_argument("--n1", type=integer(0), default=2, help="spheres at --angle1 (default 2)")
    p.add_argument("--angle1", type=angle, default=160.0)
    p.add_argument("--angle2", type=angle, default=20.0)
    p.add_argument("--seed", type=integer(0), default=0)
    p.add_argument("--out", default="mixed_wettability")
    args = p.parse_args(argv)
    if not 0 <= args.n1 <= args.n:   # (it had not named the value)
        p.error(f"--n1: {args.n1} spheres at --angle1 is more than the {args.n} of -n "
                f"(give 0 to {args.n})")
    check_out_dir(p, args.out)   # a file given as --out: one line, exit 2

    angles = (args.angle1,) * args.n1 + (args.angle2,) * (args.n - args.n1)
    colloids = oc.Colloids((1.0,) * args.n, angles)
    os.makedirs(os.path.join(args.out, "run"), exist_ok=True)
    res = oc.dry(colloids, oc.DryingSettings(seed=args.seed),
                 out_dir=os.path.join(args.out, "run"))

    if res.critical is None:
        raise SystemExit(f"mixed_wettability.py: the run ended before the critical volume "
                         f"({res.status}: {res.end_reason})")
    # the circles of influence at the critical volume: larger for the wetting spheres
    Rc = res.critical["droplet_radius"]
    psi = np.rad2deg(oc.DropletState(Rc, colloids.a, colloids.theta_deg).psi)
    summary = {
        "n": args.n, "n1": args.n1, "angles_deg": list(angles), "status": res.status,
        "end_reason": res.end_reason, "final_second_moment": res.second_moment,
        "critical_second_moment": res.critical["second_moment"],
        "critical_volume": res.critical["volume"], "critical_radius": Rc,
        "psi_deg_at_critical": {f"{args.angle1:g}": float(psi[0]) if args.n1 else None,
                                f"{args.angle2:g}": float(psi[-1]) if args.n1 < args.n else None},
        "paper_fig5_final_second_moment": (PAPER_FIG5.get(f"{args.n1},{args.n - args.n1}") if
                                           (args.n, args.angle1, args.angle2) == (9, 160.0, 20.0)
                                           else None),
    }
    with open(os.path.join(args.out, "summary.json"), "w") as fh:
        json.dump(summary, fh, indent=2)
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
