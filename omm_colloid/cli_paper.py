"""Subcommand ``paper``: every reproduction of Lauga & Brenner (2004) in one command.

``omm-colloid paper --out DIR [--workers K] [--quick] [--overwrite]`` runs Table 1, Table 2,
Figure 3, Figure 5, the uniqueness grid and the minimal-moment clusters
(:func:`omm_colloid.paper.reproduce`) and writes ``DIR/REPORT.md``, ``DIR/summary.json``, the
PNG figures and every drying run (``DIR/runs/``). Progress goes to stderr. An existing
non-empty ``--out`` is refused unless ``--overwrite``, or it holds an earlier reproduction
(``paper-run.json``): then the same command goes on, reading its finished runs back.
"""
from __future__ import annotations

import os
import sys

from .ranges import parse_list, parse_range

__all__ = ["register"]


def _ints(text, flag, parser):
    try:
        return tuple(parse_range(text))
    except ValueError as e:
        parser.error(f"{flag}: {e}")


def _floats(text, flag, parser):
    try:
        vals = tuple(parse_list(text))
    except ValueError as e:
        parser.error(f"{flag}: {e}")
    if not all(0.0 < v < 180.0 for v in vals):
        parser.error(f"{flag}: need contact angles in (0, 180) degrees, got {text!r}")
    vals = tuple(dict.fromkeys(vals))   # an angle given twice is one column
    seen = {}
    for v in vals + (90.0,):   # (90 is always in the grid) the tables name angles by %g
        if seen.setdefault(f"{v:g}", v) != v:
            parser.error(f"{flag}: {seen[f'{v:g}']!r} and {v!r} are the same angle to 6 "
                         "digits, which the tables print")
    return vals


def register(sub):
    """Add ``paper`` to the ``omm-colloid`` subparsers."""
    p = sub.add_parser(
        "paper", help="reproduce every table and figure of Lauga & Brenner (2004)",
        description="Run Table 1, Table 2, Figure 3, Figure 5, the uniqueness grid and the "
                    "minimal-moment clusters; write DIR/REPORT.md (ours beside the paper's), "
                    "DIR/summary.json, PNG figures and every run (DIR/runs/). 2-3 min on 2 free "
                    "cores (README, 'Reproducing the paper'); --quick: a tiny grid in 10-30 s "
                    "(not the paper's numbers).")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--workers", default=None,
                   help="worker processes (default: os.cpu_count())")
    p.add_argument("--quick", action="store_true",
                   help="tiny grid (N = 3, 4, 2 seeds, 2 angles; Table 1 N = 4, 5; one Figure 5 "
                        "seed with dv = 0.1): a smoke test, not the paper's numbers")
    p.add_argument("--overwrite", action="store_true",
                   help="allow a non-empty --out that is not an earlier reproduction's (one "
                        "is taken up without it: its finished runs are read back, interrupted "
                        "ones resumed)")
    p.add_argument("--seeds", default=None,
                   help="seeds of Table 2 and the uniqueness grid, e.g. 0-2 (default 0-2)")
    p.add_argument("--angles", default=None,
                   help="contact angles of the uniqueness grid (default 10,50,90,130,170)")
    p.add_argument("--table1-ns", default=None, help="N of Table 1 (default 4-29)")
    p.add_argument("--fig5-seeds", default=None, help="seeds of Figure 5 (default 0-1)")
    p.add_argument("--fig5-engine", default="openmm",
                   help="engine of the Figure 5 runs: openmm (default, the linear law), "
                        "evolver (Surface Evolver, the full surface energy; slow) or another "
                        "engine of omm_colloid.protocol.ENGINES")
    p.add_argument("--no-minmoment", action="store_true",
                   help="skip the minimal-moment clusters (Figure 2 then shows ours only)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(handler=_cmd_paper, parser=p, resumes=True)


def _cmd_paper(args, parser):
    from dataclasses import replace
    from .output import FolderBusy, FolderLock, check_out_dir, out_busy_problem, own_folder_problem
    from .paper import PAPER_MARKER, PaperConfig, reproduce
    from .protocol import ENGINES

    from .cli import workers_option
    args.workers = workers_option(args.workers, parser)
    engines = ["openmm", *ENGINES]
    if args.fig5_engine not in engines:
        parser.error(f"--fig5-engine: {args.fig5_engine!r} is not available "
                     f"(available: {', '.join(engines)})")
    if args.fig5_engine == "evolver":
        from . import evolver
        try:
            evolver.find_evolver()
        except evolver.EvolverNotFound as e:
            parser.error(f"--fig5-engine evolver: {e}")
    c = PaperConfig.quick() if args.quick else PaperConfig()
    # (is not None: an empty value is refused, not taken for the default)
    if args.seeds is not None:
        c = replace(c, seeds=_ints(args.seeds, "--seeds", parser))
    if args.angles is not None:
        c = replace(c, angles=_floats(args.angles, "--angles", parser))
    if args.table1_ns is not None:
        ns = _ints(args.table1_ns, "--table1-ns", parser)
        if ns[0] < 4 or ns[-1] > 29:
            parser.error(f"--table1-ns: Table 1 covers N = 4..29, got {args.table1_ns}")
        c = replace(c, table1_ns=ns)
    if args.fig5_seeds is not None:
        c = replace(c, fig5_seeds=_ints(args.fig5_seeds, "--fig5-seeds", parser))
    if 90.0 not in c.angles:
        c = replace(c, angles=tuple(sorted(set(c.angles) | {90.0})))
    c = replace(c, fig5_engine=args.fig5_engine, minmoment=not args.no_minmoment)
    problem = own_folder_problem(args.out)
    if problem:
        parser.error(problem)
    again = os.path.isfile(os.path.join(args.out, PAPER_MARKER))   # an earlier reproduction
    try:
        check_out_dir(args.out, args.overwrite or again)
    except ValueError as e:
        parser.error(str(e))
    with FolderLock() as lock:   # a second paper (or a sweep) into args.out: one line, exit 2
        try:
            lock.hold(args.out)
        except FolderBusy:
            parser.error(out_busy_problem(args.out))
        summary = reproduce(args.out, c, workers=args.workers or os.cpu_count() or 1,
                            progress=not args.quiet)
    f3, f5 = summary["fig3"], summary["fig5"]
    print(f"omm-colloid paper: {summary['n_jobs']} jobs in {summary['wall_s']:.0f} s "
          f"({summary['workers']} worker{'s' if summary['workers'] != 1 else ''}) -> {os.path.join(args.out, 'REPORT.md')}\n"
          f"Table 2 (90 deg): " + ", ".join(f"N={n}: {m:.3f}" for n, m in
                                             summary["table2"].items()) + "\n"
          f"Figure 3: M_critical = {f3['M_critical']:.4f}, M_final = {f3['M_final']:.4f}\n"
          f"Figure 5: " + ", ".join(f"{{{k}}}: {m:.3f}" for k, m in f5.items()))
    return 0


if __name__ == "__main__":  # pragma: no cover
    from .cli import main
    sys.exit(main(["paper", *sys.argv[1:]]))
