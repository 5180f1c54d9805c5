"""Command line ``omm-colloid``: a thin layer over the Python API.

Each subcommand lives in a module that defines ``register(subparsers)``; ``register`` adds
the subparser and sets ``handler=f(args, parser) -> exit code`` with ``set_defaults``. Input
errors go through ``parser.error`` (one line, exit 2) before any work starts.
"""
from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import sys

__all__ = ["main", "build_parser", "COMMAND_MODULES"]

#: Modules providing subcommands (``register(subparsers)``), in the order of ``--help``.
COMMAND_MODULES = ["omm_colloid.cli", "omm_colloid.cli_analysis"]


def _float_list(text, what):
    try:
        vals = [float(x) for x in text.split(",") if x.strip() != ""]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what}: not a comma-separated list of numbers: {text!r}")
    if not vals:
        raise argparse.ArgumentTypeError(f"{what}: empty list")
    return vals


def build_parser():
    p = argparse.ArgumentParser(
        prog="omm-colloid",
        description="Evaporation-driven assembly of colloidal spheres on a droplet (OpenMM).")
    sub = p.add_subparsers(dest="command", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return p


def register(sub):
    """The ``dry`` subcommand."""
    d = sub.add_parser("dry", help="dry one droplet carrying N spheres",
                       description="Dry one droplet: volume ramp, relaxation at every step, "
                                   "DCD trajectory, frames.csv and final.json in --out.")
    d.add_argument("-n", "--n", dest="n", default="9",
                   help="number of spheres (default 9)")
    g = d.add_mutually_exclusive_group()
    g.add_argument("--contact-angle", dest="contact_angle", default=None,
                   help="contact angle of every sphere, degrees in (0, 180) (default 90)")
    g.add_argument("--contact-angles", dest="contact_angles", default=None,
                   help="N comma-separated contact angles, degrees")
    d.add_argument("--radii", default=None, help="N comma-separated radii, units of a (default 1)")
    d.add_argument("--seed", default="0", help="random seed of the start (default 0)")
    d.add_argument("--dv", default="0.01", help="relative volume step, in (0, 0.1] (default 0.01)")
    d.add_argument("--potential", choices=["exp", "power"], default="exp",
                   help="excluded-volume form (default exp)")
    d.add_argument("--law", choices=["fd", "volume"], default="fd",
                   help="capillary law: fd = paper eq. (fd), volume = MODEL.md energy (default fd)")
    d.add_argument("--regularization", default="0.05",
                   help="floor of the free area D as a fraction of 4 pi R^2 (default 0.05)")
    d.add_argument("--platform", default="auto",
                   help="OpenMM platform: Reference, CPU, CUDA, OpenCL (default auto = Reference)")
    d.add_argument("--out", default=None, help="output folder (default dry-N<n>-seed<seed>)")
    d.add_argument("--overwrite", action="store_true", help="allow a non-empty --out")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    d.add_argument("--json", action="store_true", help="print final.json on stdout")
    d.set_defaults(handler=_cmd_dry, parser=d)


def _parse_dry(args, parser):
    """Validate every input before any work; errors go through parser.error (exit 2)."""
    from .protocol import DryingSettings, available_platforms
    from .system import Colloids

    def fail(msg):
        parser.error(msg)

    try:
        n = int(args.n)
    except ValueError:
        fail(f"-n: not an integer: {args.n!r}")
    if n < 2:
        fail(f"-n: need at least 2 spheres, got {n}")
    try:
        seed = int(args.seed)
    except ValueError:
        fail(f"--seed: not an integer: {args.seed!r}")
    try:
        dv = float(args.dv)
    except ValueError:
        fail(f"--dv: not a number: {args.dv!r}")
    if not (math.isfinite(dv) and 0.0 < dv <= 0.1):
        fail(f"--dv: must lie in (0, 0.1], got {args.dv}")
    try:
        reg = float(args.regularization)
    except ValueError:
        fail(f"--regularization: not a number: {args.regularization!r}")
    if not (math.isfinite(reg) and 0.0 < reg < 1.0):
        fail(f"--regularization: must lie in (0, 1), got {args.regularization}")
    try:
        if args.contact_angles is not None:
            angles = _float_list(args.contact_angles, "--contact-angles")
            if len(angles) != n:
                fail(f"--contact-angles: expected {n} values (one per sphere), got {len(angles)}")
        else:
            text = "90" if args.contact_angle is None else args.contact_angle
            angles = _float_list(text, "--contact-angle")
            if len(angles) != 1:
                fail(f"--contact-angle: expected one value, got {text!r}")
            angles = angles * n
        radii = [1.0] * n
        if args.radii is not None:
            radii = _float_list(args.radii, "--radii")
            if len(radii) != n:
                fail(f"--radii: expected {n} values (one per sphere), got {len(radii)}")
    except argparse.ArgumentTypeError as e:
        fail(str(e))
    opt = "--contact-angles" if args.contact_angles is not None else "--contact-angle"
    for t in angles:
        if not (math.isfinite(t) and 0.0 < t < 180.0):
            fail(f"{opt}: {t} is outside the open interval (0, 180) degrees")
    for r in radii:
        if not (math.isfinite(r) and r > 0.0):
            fail(f"--radii: {r} is not a positive radius")
    plats = available_platforms()
    if args.platform != "auto" and args.platform not in plats:
        fail(f"--platform: {args.platform!r} is not available (available: {', '.join(plats)})")
    out = args.out or f"dry-N{n}-seed{seed}"
    if os.path.exists(out) and (not os.path.isdir(out) or (os.listdir(out) and not args.overwrite)):
        fail(f"--out: {out} exists and is not empty (use --overwrite)")
    colloids = Colloids(tuple(radii), tuple(angles))
    settings = DryingSettings(dv=dv, potential=args.potential, law=args.law,
                              regularization=reg, platform=args.platform, seed=seed)
    return colloids, settings, out


def _cmd_dry(args, parser):
    from .protocol import dry

    colloids, settings, out = _parse_dry(args, parser)
    os.makedirs(out, exist_ok=True)
    try:
        result = dry(colloids, settings, out_dir=out, progress=not args.quiet)
    except KeyboardInterrupt:
        print(f"omm-colloid: interrupted; frames so far kept in {out}", file=sys.stderr)
        return 130
    if args.json:
        with open(result.paths["final"]) as fh:
            sys.stdout.write(fh.read())
    else:
        c = result.critical
        crit = (f"critical volume {c['volume']:.4g} a^3 (frame {c['frame']}, "
                f"M = {c['second_moment']:.4f}, min angle {c['min_angle_deg']:.3f} deg)"
                if c else "critical volume not reached")
        print(f"N = {colloids.n}: {result.status} ({result.end_reason}) after "
              f"{len(result.frames)} frames, {result.wall_s:.1f} s\n"
              f"final second moment M = {result.second_moment:.4f} a^2, "
              f"{result.n_contacts} contacts, max overlap {100 * result.max_overlap:.3f} % of d0\n"
              f"{crit}\nfiles in {out}: topology.pdb trajectory.dcd frames.csv final.json")
    if result.status == "failed":
        print(f"omm-colloid: run failed: {result.message}", file=sys.stderr)
        return 1
    return 0


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    return args.handler(args, args.parser)


if __name__ == "__main__":
    sys.exit(main())
