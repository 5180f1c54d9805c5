"""Command line ``omm-colloid``: a thin layer over the Python API.

Each subcommand lives in a module that defines ``register(subparsers)``; ``register`` adds
the subparser and sets ``handler=f(args, parser) -> exit code`` with ``set_defaults``. Input
errors go through ``parser.error`` (one line, exit 2: :class:`OneLineParser`) before any work
starts.
"""
from __future__ import annotations

import argparse
import contextlib
import copy
import importlib
import json
import math
import os
import re
import shlex
import sys

__all__ = ["main", "build_parser", "COMMAND_MODULES", "OneLineParser", "script_imports"]

#: Modules providing subcommands (``register(subparsers)``), in the order of ``--help``.
COMMAND_MODULES = ["omm_colloid.cli", "omm_colloid.cli_analysis", "omm_colloid.cli_packings",
                   "omm_colloid.sweep", "omm_colloid.cli_paper"]


def _float_list(text, what):
    """``"30,90"`` -> ``[30.0, 90.0]`` (:func:`omm_colloid.ranges.parse_list`); errors name ``what``."""
    from .ranges import parse_list
    try:
        return parse_list(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{what}: {e}") from None


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line, ``prog: error: message``, and exit 2:
    the usage block that argparse prints first is left to ``--help``. The subcommands'
    parsers are of this class too (``add_subparsers`` takes the parent's class).

    A parser with a positional of ``nargs="+"`` or ``"*"`` (``compare DIR...``, the run
    scripts' folders) takes its options between the positionals too, as users type them
    (``compare A --json B``: argparse's ``parse_known_intermixed_args``); plain parsing had
    ended the positionals at the first option ("unrecognized arguments: B"). Arguments with
    ``--`` (``compare --json -- -dir``) are parsed plainly, as before. An unknown option
    among the positionals is named alone ("unrecognized arguments: --bogus" for ``compare A
    --bogus B``; argparse had named the positionals after it too).

    An argument that reads as a negative number or a list of numbers (``-1,1``, ``-30,90``,
    ``-1e3``, ``-inf``) is a value, never an option: ``--radii -1,1`` reaches the option's own
    check, which names the bad radius (argparse takes only ``-1`` and ``-.5`` so, and had
    said "expected one argument")."""

    _intermixing = False

    #: arguments that are values though they begin with "-" (:meth:`_parse_optional`)
    _NUMBER_LIKE = re.compile(r"-(\.?[0-9]|(inf|infinity|nan)(,|$))", re.IGNORECASE)

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def _parse_optional(self, arg_string):
        # (argparse's test of a negative number comes after its matching of option prefixes:
        # "-nan" had been dry's "-n an")
        if (self._NUMBER_LIKE.match(arg_string)
                and arg_string not in self._option_string_actions):
            return None
        return super()._parse_optional(arg_string)

    def parse_known_args(self, args=None, namespace=None):
        args = sys.argv[1:] if args is None else list(args)
        # ("--": argparse's intermixed parse loses it, and "-- -dir" read -dir as an option)
        if self._intermixing or not self._takes_many() or "--" in args:
            return super().parse_known_args(args, namespace)
        self._intermixing = True   # (the intermixed parse calls this method twice)
        try:
            fresh = copy.copy(namespace)   # (the first parse fills namespace)
            namespace, extras = self.parse_known_intermixed_args(args, namespace)
            unknown = [a for a in extras if self._parse_optional(a) is not None]
            if unknown and len(unknown) < len(extras):
                # argparse ends the positionals at an unknown option and leaves those after
                # it over too: parsed again without the unknown options, they are all
                rest = list(args)
                for a in unknown:
                    rest.remove(a)
                namespace, extras = self.parse_known_intermixed_args(rest, fresh)
                extras = unknown + extras
            return namespace, extras
        finally:
            self._intermixing = False

    def _takes_many(self):
        """A positional takes several values, and none makes intermixing impossible (a
        subcommand, REMAINDER, a mutually exclusive group)."""
        many = [a for a in self._get_positional_actions()
                if a.nargs in (argparse.ONE_OR_MORE, argparse.ZERO_OR_MORE)]
        blocked = any(a.nargs in (argparse.PARSER, argparse.REMAINDER)
                      for a in self._get_positional_actions()) or any(
            not a.option_strings for g in self._mutually_exclusive_groups
            for a in g._group_actions)
        return bool(many) and not blocked


def workers_option(text, parser):
    """``--workers K`` of ``sweep`` and ``paper`` as an int (None where not given): plain
    digits (:func:`~omm_colloid.ranges.parse_int`; Python's ``int`` had read ``1_0`` as 10),
    at least 1; else ``parser.error`` (one line, exit 2)."""
    from .ranges import parse_int
    if text is None:
        return None
    try:
        workers = parse_int(text)
    except ValueError:
        parser.error(f"--workers: not an integer: {text!r}")
    if workers < 1:
        parser.error(f"--workers: need at least 1, got {workers}")
    return workers


def version_line():
    """``omm-colloid X (OpenMM Y, NumPy Z, Python W)``: what ``omm-colloid --version`` prints,
    the versions a bug report needs (final.json records them for each run too)."""
    import platform
    import numpy
    import openmm
    from . import __version__
    return (f"omm-colloid {__version__} (OpenMM {openmm.__version__}, NumPy {numpy.__version__}, "
            f"Python {platform.python_version()})")


def build_parser():
    p = OneLineParser(
        prog="omm-colloid",
        description="Evaporation-driven assembly of colloidal spheres on a droplet (OpenMM).")
    p.add_argument("--version", action="version", version=version_line())
    sub = p.add_subparsers(dest="command", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    name_choices(sub)
    return p


def name_choices(sub):
    """Let argparse name the subcommands ``sub`` (an ``add_subparsers`` action) offers where
    none is given: "required: {dry,sweep,...}" instead of its internal dest ("command")."""
    sub.metavar = "{" + ",".join(sub.choices) + "}"


#: Options of ``dry`` that a TOML config may set (same names, dashes or underscores), defaults.
DRY_DEFAULTS = {"n": 9, "contact_angle": None, "contact_angles": None, "radii": None, "seed": 0,
                "dv": 0.01, "potential": "exp", "law": "fd", "regularization": 0.05,
                "platform": "auto", "engine": "openmm", "out": None, "repulsion": None,
                "shake": 0.0, "saddle_kick": 3e-4, "engine_options": None, "minimizer": "lbfgs",
                "threads": 1, "max_steps": 20000, "adaptive": False, "dv_max": 0.1}


#: the options of ``dry`` that a config may give as a TOML list (one value per sphere)
CONFIG_LISTS = ("contact_angles", "radii")

#: the flag (or --config key) of each DryingSettings field that ``dry`` takes
DRY_FLAGS = {"dv": "--dv", "regularization": "--regularization", "saddle_kick": "--saddle-kick",
             "seed": "--seed", "threads": "--threads", "potential": "--potential",
             "law": "--law", "engine": "--engine", "platform": "--platform",
             "minimizer": "--minimizer", "shake": "shake", "max_steps": "--max-steps",
             "adaptive": "--adaptive", "dv_max": "--dv-max"}


def add_sphere_options(parser):
    """``--contact-angle DEG`` | ``--contact-angles LIST`` and ``--radii LIST``: the spheres of
    a run (``dry``, ``critical``), read back by the same validation."""
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--contact-angle", dest="contact_angle", default=None,
                   help="contact angle of every sphere, degrees in (0, 180) (default 90)")
    g.add_argument("--contact-angles", dest="contact_angles", default=None,
                   help="N comma-separated contact angles, degrees")
    parser.add_argument("--radii", default=None,
                        help="N comma-separated radii, units of a (default 1)")


def register(sub):
    """The ``dry`` subcommand."""
    d = sub.add_parser("dry", help="dry one droplet carrying N spheres",
                       description="Dry one droplet: volume ramp, relaxation at every step, "
                                   "DCD trajectory, frames.csv and final.json in --out. "
                                   "Options override those of --config.")
    d.add_argument("-n", "--n", dest="n", default=None, help="number of spheres (default 9)")
    add_sphere_options(d)
    d.add_argument("--seed", default=None, help="random seed of the start (default 0)")
    d.add_argument("--dv", default=None,
                   help="relative volume step: V -> V (1 - DV) each step, in [1e-9, 0.1] "
                        "(default 0.01)")
    d.add_argument("--adaptive", action="store_true", default=None,
                   help="larger volume steps above the critical volume where the circles of "
                        "influence are apart (up to --dv-max), DV wherever they touch and "
                        "below it: fewer steps, and a path that differs above the critical "
                        "volume (V_c and the critical packing move within one step)")
    d.add_argument("--dv-max", dest="dv_max", default=None, metavar="X",
                   help="largest relative volume step of --adaptive, in [DV, 1) (default 0.1; "
                        "an engine's own largest step caps it: the Surface Evolver's 1 %%)")
    d.add_argument("--potential", choices=["exp", "power"], default=None,
                   help="excluded-volume form (default exp)")
    d.add_argument("--law", choices=["fd", "volume"], default=None,
                   help="capillary law: fd = paper eq. (fd), volume = MODEL.md energy (default fd)")
    d.add_argument("--regularization", default=None,
                   help="floor of the free area D as a fraction of 4 pi R^2 (default 0.05)")
    d.add_argument("--max-steps", dest="max_steps", default=None, metavar="K",
                   help="cap on the volume steps (default 20000); a run that reaches it before "
                        "its end test fired is \"failed\"")
    d.add_argument("--saddle-kick", dest="saddle_kick", default=None, metavar="A",
                   help="RMS random tangential displacement (a) every 10th step that lets the "
                        "minimiser leave symmetric saddles; 0 switches it off (default 3e-4)")
    d.add_argument("--platform", default=None,
                   help="OpenMM platform: Reference, CPU, CUDA, OpenCL, in any case "
                        "(default auto)")
    d.add_argument("--threads", default=None, metavar="K",
                   help="threads of the CPU platform (default 1): 2 made one N = 1000 run 1.5 "
                        "times faster, but a run with more than one thread does not give "
                        "the same result twice")
    d.add_argument("--minimizer", default=None,
                   help="relaxation of each volume step (OpenMM engine): lbfgs (OpenMM's, "
                        "default) or newton (damped Newton on the sparse Hessian, double "
                        "precision on the Reference platform; faster than lbfgs from N ~ 30 "
                        "to ~200-300)")
    d.add_argument("--engine", default=None,
                   help="engine: openmm (default), numpy (the dense NumPy/SciPy model) or "
                        "evolver (the full surface energy in Surface Evolver, when its "
                        "evolver binary is installed)")
    d.add_argument("--engine-option", dest="engine_option", action="append", default=None,
                   metavar="KEY=VALUE",
                   help="an option of the engine, repeatable; VALUE is read as JSON (a number, "
                        "true, null) or else as a string (evolver: e.g. steric_shell=0.05, "
                        "end_volume_ratio=10; the keys: omm_colloid.evolver.EVOLVER_DEFAULTS; "
                        "a config's [engine_options] table sets them too)")
    d.add_argument("--config", default=None, help="TOML file with any of these options")
    d.add_argument("--resume", default=None, metavar="DIR",
                   help="continue the interrupted run in DIR, with its own settings (no other "
                        "run option may be given)")
    d.add_argument("--start-from", dest="start_from", default=None, metavar="DIR[:FRAME]",
                   help="begin at frame FRAME (default: the last; negative: from the end) of "
                        "the run in DIR, its sphere centres and droplet radius, instead of the "
                        "random start (e.g. an OpenMM run, then --engine evolver)")
    d.add_argument("--start-above-critical", dest="start_above_critical", default=None,
                   metavar="X", help="with --start-from DIR: begin at the last frame of DIR "
                                     "whose volume is at least X times DIR's critical volume")
    d.add_argument("--out", default=None, help="output folder (default dry-N<n>-seed<seed>)")
    d.add_argument("--overwrite", action="store_true", help="allow a non-empty --out")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    d.add_argument("--json", action="store_true", help="print final.json on stdout")
    d.set_defaults(handler=_cmd_dry, parser=d)


def _load_config(path, fail):
    try:
        import tomllib
    except ModuleNotFoundError:  # Python < 3.11
        import tomli as tomllib
    try:
        with open(path, "rb") as fh:
            cfg = tomllib.load(fh)
    except OSError as e:
        fail(f"--config: cannot read {path}: {e.strerror}")
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:   # (TOML is UTF-8)
        fail(f"--config: {path} is not valid TOML: {e}")
    out = {}
    for k, v in cfg.items():
        key = k.replace("-", "_")
        if key not in DRY_DEFAULTS:
            fail(f"--config: unknown option {k!r} in {path} "
                 f"(known: {', '.join(sorted(DRY_DEFAULTS))})")
        if isinstance(v, list):
            if key not in CONFIG_LISTS:   # (joined, [4] had been read as 4, ["a", "b"] as "a,b")
                fail(f"--config: {k} takes one value, not a list: {v!r}")
            v = ",".join(str(x) for x in v)
        out[key] = v
    if out.get("repulsion") is not None and not isinstance(out["repulsion"], dict):
        fail("--config: repulsion must be a table like {eps = 0.001, p = 10000}")
    if out.get("engine_options") is not None and not isinstance(out["engine_options"], dict):
        fail("--config: engine_options must be a table like {steric_shell = 0.05}")
    return out


def _parse_dry(args, parser):
    """Merge defaults < config < command line; validate everything before any work (exit 2)."""
    from .protocol import (DryingSettings, check_dv_max_needs_adaptive, check_engine_options,
                           check_settings)
    from .forces import check_repulsion
    from .output import out_dir_problem, read_final
    from .system import Colloids

    def fail(msg):
        parser.error(msg)

    opts = dict(DRY_DEFAULTS)
    config = _load_config(args.config, fail) if args.config else {}
    opts.update(config)
    for k in DRY_DEFAULTS:
        v = getattr(args, k, None)
        if v is not None:
            opts[k] = v
    if args.contact_angle is not None:
        opts["contact_angles"] = None
    if args.contact_angles is not None:
        opts["contact_angle"] = None
    if opts["contact_angle"] is not None and opts["contact_angles"] is not None:
        fail("--config: give contact-angle or contact-angles, not both")

    def src(key, flag):   # the option, and the config file when its value comes from there
        from_config = key in config and getattr(args, key, None) is None
        return f"{flag} (in {args.config})" if from_config else flag

    def number(key, kind, flag):
        from .ranges import parse_float, parse_int
        try:
            v = parse_float(opts[key]) if kind is float else parse_int(opts[key])
        except (TypeError, ValueError):
            fail(f"{src(key, flag)}: not {'a number' if kind is float else 'an integer'}: "
                 f"{opts[key]!r}")
        return v

    n = number("n", int, "-n")
    if n < 2:
        fail(f"{src('n', '-n')}: need at least 2 spheres, got {n}")
    from .system import MAX_SPHERES
    if n > MAX_SPHERES:
        fail(f"{src('n', '-n')}: need at most {MAX_SPHERES} spheres, got {n}")
    seed = number("seed", int, "--seed")
    threads = number("threads", int, "--threads")
    dv = number("dv", float, "--dv")
    reg = number("regularization", float, "--regularization")
    shake = number("shake", float, "shake")
    kick = number("saddle_kick", float, "--saddle-kick")
    max_steps = number("max_steps", int, "--max-steps")
    dv_max = number("dv_max", float, "--dv-max")
    try:
        if opts["contact_angles"] is not None:
            opt = src("contact_angles", "--contact-angles")
            angles = _float_list(str(opts["contact_angles"]), opt)
            if len(angles) != n:
                fail(f"{opt}: expected {n} values (one per sphere), got {len(angles)}")
        else:
            opt = src("contact_angle", "--contact-angle")
            text = "90" if opts["contact_angle"] is None else str(opts["contact_angle"])
            angles = _float_list(text, opt)
            if len(angles) != 1:
                fail(f"{opt}: expected one value, got {text!r}")
            angles = angles * n
        radii = [1.0] * n
        if opts["radii"] is not None:
            radii = _float_list(str(opts["radii"]), src("radii", "--radii"))
            if len(radii) != n:
                fail(f"{src('radii', '--radii')}: expected {n} values (one per sphere), got "
                     f"{len(radii)}")
    except argparse.ArgumentTypeError as e:
        fail(str(e))
    for t in angles:
        if not (math.isfinite(t) and 0.0 < t < 180.0):
            fail(f"{opt}: {t} is outside the open interval (0, 180) degrees")
    for r in radii:
        if not (math.isfinite(r) and r > 0.0):
            fail(f"{src('radii', '--radii')}: {r} is not a positive radius")
    try:
        rep = check_repulsion(opts["repulsion"] or {})
    except ValueError as e:
        fail(f"--config: {e}")
    eopts = dict(opts["engine_options"] or {})
    given = set()          # the keys the command line sets (it overrides the config's)
    for item in args.engine_option or []:
        key, eq, text = item.partition("=")
        if not eq or not key.strip():
            fail(f"--engine-option: {item!r} is not KEY=VALUE")
        given.add(key.strip())
        try:
            eopts[key.strip()] = json.loads(text)
        except ValueError:
            eopts[key.strip()] = text
    for key, value in eopts.items():   # each option is checked on its own: name its source
        try:
            check_engine_options(opts["engine"], {key: value})
        except ValueError as e:
            fail(f"{'--engine-option' if key in given else '--config [engine_options]'}: {e}")
    out = opts["out"]
    if out is None:
        out = f"dry-N{n}-seed{seed}"
    elif not isinstance(out, str):          # from a config: out = 5
        fail(f"--config: out must be a folder name (a string), got {out!r}")
    elif not out.strip():
        fail(f"--out: {out!r} is no folder name")
    elif "\0" in out:   # (a config's; making it had been "error: embedded null byte" alone)
        fail(f"--config: out {out!r} holds a NUL byte, which no path may")
    problem = out_dir_problem(out, args.overwrite)
    # the run there, read once for both hints below (None where unreadable)
    fin = read_final(out) if problem and os.path.isdir(out) else None
    capped = None if args.overwrite else _capped_run(out, fin)
    if problem and capped is None:
        fail(problem + _resumable_note(out, fin))
    try:
        colloids = Colloids(tuple(radii), tuple(angles))
    except ValueError as e:   # (angles are checked above) radii out of range
        fail(f"{src('radii', '--radii')}: {e}")
    settings = DryingSettings(dv=dv, potential=opts["potential"], law=opts["law"],
                              regularization=reg, platform=opts["platform"], seed=seed,
                              engine=opts["engine"], repulsion=dict(rep), shake=shake,
                              saddle_kick=kick, engine_options=eopts,
                              minimizer=opts["minimizer"], threads=threads,
                              max_steps=max_steps, adaptive=opts["adaptive"], dv_max=dv_max)
    if args.dv_max is not None or "dv_max" in config:
        # (check_settings sees a value only where it is not the default; given, it is refused)
        try:
            check_dv_max_needs_adaptive(opts["dv_max"], opts["adaptive"],
                                        src("dv_max", "--dv-max"), "--adaptive")
        except ValueError as e:
            fail(str(e))
    try:   # ranges and choices: dv, seed, engine, platform, minimizer, threads, ...
        check_settings(settings, colloids, names={k: src(k, f) for k, f in DRY_FLAGS.items()})
    except ValueError as e:
        fail(str(e))
    if capped is not None:   # the same run again: a larger --max-steps continues it
        from .protocol import other_run, recorded_cap
        cap, frames = recorded_cap(capped), capped.get("n_frames")
        # another run first: the advice to raise --max-steps is for this run's own command
        # (its engine options too: a new one had gone on in the run without a word)
        mismatch = other_run(capped, colloids, settings, same_options=True)
        if mismatch:
            fail(f"{problem}; the run there, stopped at its step cap, is another ({mismatch})")
        if settings.max_steps <= cap:
            fail(f"--out {out}: the run there already stopped at its cap of {cap} volume "
                 f"steps (--max-steps {cap}) after {frames} frames"
                 + ("" if settings.max_steps == cap else
                    f", and --max-steps {settings.max_steps} is below it")
                 + ": the same command with a larger --max-steps continues it, --overwrite "
                 "starts it again")
    return colloids, settings, out, capped


def _resumable_note(out, fin):
    """``"; it holds an interrupted run: ..."`` where the folder ``out``, whose final.json
    is read as ``fin`` (None: none readable), holds a run that ``dry --resume`` continues
    (:func:`omm_colloid.protocol.resume_problem` finds nothing in its way), else ``""``: the
    hint for the same command given again after a stop."""
    from .protocol import ended_at_cap, resume_problem
    if (not isinstance(fin, dict) or fin.get("status") not in ("interrupted", "running")
            or ended_at_cap(fin) or resume_problem(out, fin) is not None):
        return ""
    return (f"; it holds an interrupted run, which omm-colloid dry --resume {shlex.quote(out)} "
            "continues")


def _capped_run(out, fin):
    """``fin``, the final.json of the run in ``out`` (None: none readable), where that run
    stopped at its step cap with its checkpoint kept
    (:func:`omm_colloid.protocol.ended_at_cap`), which the same command with a larger
    ``--max-steps`` continues; else None."""
    from .protocol import CHECKPOINT_JSON, ended_at_cap, recorded_cap
    if (ended_at_cap(fin) and recorded_cap(fin) is not None
            and os.path.isfile(os.path.join(out, CHECKPOINT_JSON))):
        return fin
    return None


def _parse_resume(args, parser):
    """Colloids and settings of the interrupted (or killed) run in ``args.resume`` (from its final.json)."""
    from .output import read_final
    from .protocol import (CHECKPOINT_JSON, KILLED_BEFORE_CHECKPOINT, damage_reason,
                           resume_problem)
    out = args.resume
    if not os.path.isdir(out):   # (it had said "holds no readable final.json" of these too)
        parser.error(f"--resume: {out}: " + ("not a folder (a run's folder holds its final.json)"
                                             if os.path.exists(out) else "no such folder"))
    try:
        fin = read_final(out, strict=True)
    except ValueError as e:   # there, but not readable
        if os.path.isfile(os.path.join(out, CHECKPOINT_JSON)):   # not a run killed before it
            parser.error(f"--resume: {e}: it holds the run's settings, which the "
                         f"checkpoint does not; the frames are readable (analyze)")
        fin = None
    if fin is None:
        if os.path.isfile(os.path.join(out, "frames.csv")):
            parser.error(f"--resume: {out} has frames but no readable final.json: the run is "
                         f"still going, or was {KILLED_BEFORE_CHECKPOINT}")
        parser.error(f"--resume: {out} holds no readable final.json (not a run folder?)")
    raising = args.max_steps is not None   # --max-steps K: a larger cap (cap_mismatch)
    problem = None if raising and _capped_run(out, fin) is not None else resume_problem(out, fin)
    if problem:
        parser.error(f"--resume: {problem}")
    try:
        colloids, settings = _settings_of_run(fin)
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        parser.error(f"--resume: {os.path.join(out, 'final.json')} is damaged "
                     f"({damage_reason(e)})")
    if raising:
        from dataclasses import replace
        from .protocol import check_setting, recorded_cap
        from .ranges import parse_int
        try:
            k = check_setting("max_steps", parse_int(args.max_steps), "--max-steps")
        except (TypeError, ValueError) as e:
            parser.error(str(e) if str(e).startswith("--max-steps")
                         else f"--max-steps: not an integer: {args.max_steps!r}")
        cap = recorded_cap(fin)
        if cap is not None and k <= cap:
            from .protocol import ended_at_cap
            alone = ("" if ended_at_cap(fin) else
                     f", or leave it out: --resume {shlex.quote(out)} goes on with its own cap")
            parser.error(f"--max-steps {k}: the run in {out} has the cap {cap} (--max-steps "
                         f"{cap}); with --resume, --max-steps raises it: give more than "
                         f"{cap}{alone}")
        settings = replace(settings, max_steps=k)
    return colloids, settings, out


def _settings_of_run(fin):
    """(colloids, settings) of the run whose final.json is ``fin`` (for ``--resume``)."""
    from dataclasses import fields
    from .protocol import DryingSettings
    from .system import Colloids
    names = {f.name for f in fields(DryingSettings)}
    params = {k: v for k, v in fin["parameters"].items() if k in names}
    if params.get("engine") == "evolver":
        # the options the run used (its evolver block holds every one) where they differ from
        # today's defaults, so a default changed since (critical_force in session 11) does not
        # change a resumed run; runs from before engine_options were settings have only these
        from .evolver import EVOLVER_DEFAULTS, EVOLVER_OFF_BEFORE
        used = (fin.get("evolver") or {}).get("options") or {}
        used = {**EVOLVER_OFF_BEFORE, **used} if used else used
        params["engine_options"] = {**{k: v for k, v in used.items()
                                       if k in EVOLVER_DEFAULTS and v != EVOLVER_DEFAULTS[k]},
                                    **(params.get("engine_options") or {})}
    settings = DryingSettings(**params)
    return Colloids(tuple(fin["radii"]), tuple(fin["contact_angles_deg"])), settings


def _parse_start(args, colloids, settings, parser):
    """``dry(start=)`` from --start-from DIR[:FRAME] / --start-above-critical X, or None
    (the random start, whose size is checked here, before any file is written)."""
    from .analysis import StartError, start_from_run
    from .protocol import check_start_size, check_start_volume
    above = args.start_above_critical
    if not args.start_from:
        if above is not None:
            parser.error("--start-above-critical: needs --start-from DIR")
        try:
            check_start_size(colloids, settings.start_coverage)
        except ValueError as e:
            parser.error(f"--radii: {e}")
        return None
    run_dir, frame = args.start_from, None
    head, sep, tail = run_dir.rpartition(":")
    if sep and head and re.fullmatch(r"-?[0-9]+", tail):   # (str.isdigit took "\u00b2")
        run_dir, frame = head, int(tail)
    try:
        pos, R, info = start_from_run(run_dir, colloids.n, frame, above, colloids.radii,
                                      colloids.contact_angles_deg)
    except StartError as e:
        parser.error(f"--{e.option}: {e.message}")
    try:
        check_start_volume(R, colloids)
    except ValueError as e:
        parser.error(f"--start-from {args.start_from}: {e}")
    return pos, R, info


def _how_to_go_on(out):
    """What the user can do with the interrupted run in ``out``: resume it from its
    checkpoint, or, where none was written (no step done), start it again."""
    from .output import read_final
    from .protocol import CHECKPOINT_JSON, ended_at_cap, recorded_cap
    fin = read_final(out) or {}
    if os.path.exists(os.path.join(out, CHECKPOINT_JSON)):
        if ended_at_cap(fin):   # stopped as it began to go on past its cap: still at it
            cap = recorded_cap(fin)   # (--resume DIR alone is refused there)
            return (f"the run there still stops at its cap of {cap} volume steps: the same "
                    f"command again, or omm-colloid dry --resume {shlex.quote(out)} "
                    f"--max-steps K with K above {cap}, continues it")
        return f"continue with: omm-colloid dry --resume {shlex.quote(out)}"
    if fin.get("status") in ("completed", "failed"):
        return ("the run had ended (final.json), only its final Hessian check was cut "
                "short (stability: null)")
    return ("no step was checkpointed, so there is nothing to resume: the same command with "
            "--overwrite starts it again")


def _final_text(out):
    """The text of ``out``'s final.json, or None where there is none readable."""
    try:
        with open(os.path.join(out, "final.json"), "rb") as fh:
            return fh.read()
    except OSError:
        return None


def _nothing_kept(out, made):
    """The rest of the line for a new run stopped before its first frame, which ``dry``
    leaves none of its files of; the folders in ``made`` (the ones the command made) are
    removed again where empty."""
    from .output import remove_made_folders
    remove_made_folders(made)
    where = (f"{out} removed again" if made and not os.path.exists(out)
             else f"no file of it in {out}")
    return (f"before the first frame: nothing to keep ({where}); the same command starts "
            "the run again")


#: the options of ``dry`` that a resume takes (the rest are the run's, from its final.json)
RESUME_OPTIONS = ("resume", "quiet", "json", "start_from", "start_above_critical")
#: (and ``--max-steps`` above the run's own: a larger cap, :func:`omm_colloid.protocol.cap_mismatch`)


def _run_options_given(args, parser):
    """The run options of ``dry`` (``--dv``, ``-n``, ...) given other than at their defaults,
    by their first flags."""
    return [a.option_strings[0] for a in parser._actions
            if a.option_strings and a.dest not in RESUME_OPTIONS and a.dest != "help"
            and getattr(args, a.dest, a.default) != a.default]


def moment_text(x):
    """A second moment (or length) for a table: 4 decimals, or 6 significant digits for
    spheres far from 1 a, whose M scales as the radius squared."""
    return f"{x:.4f}" if 1e-2 <= abs(x) < 1e7 else f"{x:.6g}"


def _cmd_dry(args, parser):
    import signal
    _loading(["omm_colloid.protocol"])   # (SciPy)
    from .protocol import dry, off_droplet_summary

    from .protocol import recorded_cap
    start, resuming = None, bool(args.resume)
    for flag in ("resume", "config", "start_from"):   # --resume= had started a new run
        v = getattr(args, flag)
        if v is not None and not v.strip():
            parser.error(f"--{flag.replace('_', '-')}: {v!r} is no path")
    if args.resume:
        if args.start_from or args.start_above_critical is not None:
            given = "--start-from" if args.start_from else "--start-above-critical"
            parser.error(f"{given}: a resumed run goes on from its checkpoint, not a start")
        given = [g for g in _run_options_given(args, parser) if g != "--max-steps"]
        if given:   # they had been ignored without a word
            parser.error(f"--resume: {', '.join(given)} given: a resumed run goes on with "
                         f"its own settings ({os.path.join(args.resume, 'final.json')}); give "
                         "--resume DIR alone (with --quiet, --json, or a larger --max-steps)")
        colloids, settings, out = _parse_resume(args, parser)
    else:
        colloids, settings, out, capped = _parse_dry(args, parser)
        start = _parse_start(args, colloids, settings, parser)
        if capped is not None:   # the run stopped at its cap goes on: from its own start
            from .protocol import start_key
            if start_key(capped.get("start")) != start_key(start):
                parser.error(f"--out {out}: folder exists and is not empty (use --overwrite); "
                             "the run there, stopped at its step cap, began at another start")
            print(f"omm-colloid: note: the run in {out} stopped at its cap of "
                  f"{recorded_cap(capped)} volume steps after {capped.get('n_frames')} frames; "
                  f"it goes on from there to --max-steps {settings.max_steps}", file=sys.stderr)
            start, resuming = None, True
    if settings.engine == "evolver":   # a missing binary: one line, exit 2, before any file
        from . import evolver
        try:
            evolver.find_evolver(settings.engine_options.get("binary"))
        except evolver.EvolverNotFound as e:
            parser.error(f"--engine evolver: {e}")
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    if cpus and settings.threads > cpus:   # allowed (a config may be for another machine)
        print(f"omm-colloid: note: --threads {settings.threads} is more than the {cpus} CPUs "
              f"this process may use; the run goes on, slower than --threads {cpus}",
              file=sys.stderr)
    made = []   # the folders this command makes, removed again while empty if dry refuses
    if not resuming:
        try:
            from .output import check_out_dir, folders_to_make
            made = folders_to_make(out)
            check_out_dir(out, overwrite=True)   # checked in _parse_dry; made here
        except ValueError as e:
            parser.error(str(e))
    earlier = None if resuming else _final_text(out)   # (an earlier run's, --overwrite)
    try:
        result = dry(colloids, settings, out_dir=out, progress=not args.quiet,
                     resume=resuming, start=start)
    except KeyboardInterrupt as e:   # a second Ctrl-C inside a step, or one during start-up
        from .signals import interrupt_signal
        signum = interrupt_signal(e)
        name = signal.Signals(signum).name
        if not resuming and _final_text(out) in (None, earlier):   # none of this run's files
            print(f"omm-colloid: interrupted ({name}) {_nothing_kept(out, made)}",
                  file=sys.stderr)
        else:
            print(f"omm-colloid: interrupted ({name}); the frames so far are kept in {out}; "
                  f"{_how_to_go_on(out)}", file=sys.stderr)
        return 128 + signum
    except ValueError as e:   # a resumed folder whose checkpoint or DCD is damaged: bad input
        from .output import remove_made_folders
        from .protocol import CheckpointDamaged
        remove_made_folders(made)   # (a random start too crowded had left the empty --out)
        advice = ""
        if isinstance(e, CheckpointDamaged):   # (analyze reads topology.pdb and the DCD)
            readable = all(os.path.isfile(os.path.join(out, f))
                           for f in ("topology.pdb", "trajectory.dcd"))
            advice = (("; the frames are readable (analyze), and" if readable else ";")
                      + " --overwrite starts the run again")
        from .protocol import RunRefused
        where = "" if isinstance(e, RunRefused) else f"{out}: "   # (the run's, not the folder's)
        parser.error(f"{'--resume: ' if args.resume else ''}{where}{e}{advice}")
    if result.status == "interrupted" and not resuming and not result.frames:
        name = f"({signal.Signals(result.signal).name}) " if result.signal else ""
        print(f"omm-colloid: interrupted {name}{_nothing_kept(out, made)}", file=sys.stderr)
        return 143 if result.signal == signal.SIGTERM else 130
    if result.status == "interrupted":
        print(f"omm-colloid: interrupted after {len(result.frames)} frames; all kept in {out}; "
              f"{_how_to_go_on(out)}", file=sys.stderr)
        return 143 if result.signal == signal.SIGTERM else 130
    if args.json:
        with open(result.paths["final"]) as fh:
            sys.stdout.write(fh.read())
    else:
        c = result.critical
        crit = (f"critical volume {c['volume']:.4g} a^3 (frame {c['frame']}, "
                f"M = {moment_text(c['second_moment'])}, min angle {c['min_angle_deg']:.3f} deg)"
                if c else "critical volume not in this run: its start is already jammed, below "
                "it (the run it came from has it)" if getattr(result, "start_below_critical", False)
                else "critical volume not reached")
        st = result.stability
        if st is not None:
            from .protocol import NEGATIVE_CURVATURE
            zero = (f", zero within the Hessian's error: a saddle has one below "
                    f"-{NEGATIVE_CURVATURE:g}" if st["lowest_eigenvalue"] < 0 else "")
            crit += (f"\nfinal packing: a minimum (lowest Hessian eigenvalue "
                     f"{st['lowest_eigenvalue']:.3g} gamma_D{zero})" if st["minimum"] else
                     f"\nfinal packing: a SADDLE ({st['n_negative']} negative Hessian "
                     f"eigenvalues, lowest {st['lowest_eigenvalue']:.3g} gamma_D)")
        ev = getattr(result, "evolver", None) or {}
        if ev.get("unconverged_steps"):
            crit += (f"\n{ev['unconverged_steps']} relaxations (a step redone in halves counts "
                     "each try) ended at the Evolver's round limit without converging "
                     "(final.json evolver.unconverged_steps)")
        off = off_droplet_summary(result.frames)
        if off and off["frames"]:
            crit += (f"\nin {off['frames']} of {len(result.frames)} frames (from frame "
                     f"{off['first_frame']}) a sphere no longer met the spherical droplet's "
                     f"surface (up to {off['max']:.3g} a off it), where the linear law is "
                     "extrapolated (frames.csv off_droplet)")
        rx = result.relaxation
        omm = getattr(result, "openmm", None)
        if rx is not None and not rx["met"]:
            crit += (f"\nfinal state NOT relaxed: largest force {rx['max_force']:.3g} gamma_D a, "
                     f"tolerance {rx['tolerance']:.3g} (frames.csv max_force)")
            if omm and omm["precision"] != "double" and settings.minimizer == "lbfgs":
                crit += ("; L-BFGS stops at the floor that single-precision energies set: "
                         "--platform Reference or --minimizer newton relax in double precision")
        where = ""
        if omm:   # the platform auto picked, or the one named
            from .protocol import AUTO_CPU_ABOVE
            threads = omm["threads"]
            where = (f", OpenMM {omm['platform']} platform ({omm['precision']} precision"
                     + (f", {threads} thread{'' if threads == 1 else 's'}" if threads else "")
                     + (f"; auto: N {'>' if omm['platform'] == 'CPU' else '<='}"
                        f" {AUTO_CPU_ABOVE}" if settings.platform == "auto"
                        and settings.minimizer == "lbfgs" else "") + ")")
        print(f"N = {colloids.n}: {result.status} ({result.end_reason}) after "
              f"{len(result.frames)} frames, {result.wall_s:.1f} s{where}\n"
              f"final second moment M = {moment_text(result.second_moment)} a^2, "
              f"{result.n_contacts} contact{'' if result.n_contacts == 1 else 's'}, max overlap {100 * result.max_overlap:.3f} % of d0\n"
              f"{crit}\nfiles in {out}: topology.pdb trajectory.dcd frames.csv final.json")
    if result.status == "failed":
        from .protocol import CHECKPOINT_JSON, ended_at_cap
        more = ""
        if (ended_at_cap({"status": result.status, "end_reason": result.end_reason})
                and os.path.isfile(os.path.join(out, CHECKPOINT_JSON))):
            more = (f"; its checkpoint is kept: the same command with a larger --max-steps "
                    f"(or omm-colloid dry --resume {shlex.quote(out)} --max-steps K) continues it")
        print(f"omm-colloid: run failed: {result.message}{more}", file=sys.stderr)
        return 1
    return 0


#: what an interrupted command that keeps its runs, and goes on from them when run again,
#: adds to its "interrupted" line (``omm-colloid paper`` and ``sweep``, the pool scripts)
RESUMES_NOTE = ("the runs finished or interrupted so far are kept in their folders, and the "
                "same command goes on from them")


def quiet_pipe(func, *args, resumes=None):
    """``func(*args)``'s return value, or 141 when its reader closed stdout (``omm-colloid
    dry | head``, ``python runs/table2.py | head``): the files are written; end quietly as
    Unix tools do, without a traceback at exit. Ctrl-C or SIGTERM (both raise
    KeyboardInterrupt here, once per request: :class:`omm_colloid.signals.interrupt_once`; a
    drying in progress stops cleanly first) end it with one line and 128 + the signal
    number; ``resumes`` (default: the command's ``resumes`` attribute, set by ``paper`` and
    ``sweep``) adds that running it again goes on (:data:`RESUMES_NOTE`). An OSError (stdout
    on a full disk) is one line and 1; a run refused before it starts
    (:class:`~omm_colloid.protocol.RunRefused`) one line and 2. The command line and the run
    scripts end through this."""
    from .signals import WorkerLost, interrupt_once, interrupt_signal
    if resumes is None:
        resumes = bool(args) and getattr(args[0], "resumes", False)
    try:
        with interrupt_once():
            return func(*args)
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as e:   # e.g. stdout on a full disk (> /dev/full): one line, not a traceback
        if e.filename is None:   # a write to stdout: Python would fail again at exit
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        where = f" ({e.filename})" if e.filename else ""
        print(f"{os.path.basename(sys.argv[0])}: cannot go on: {e.strerror or e}{where}",
              file=sys.stderr)
        return 1
    except WorkerLost as e:
        print(f"{os.path.basename(sys.argv[0])}: {e}" + (f"; {RESUMES_NOTE}" if resumes else ""),
              file=sys.stderr)
        return 1
    except ValueError as e:   # a run refused before it starts (a run script's spheres or options)
        from .protocol import RunRefused
        if not isinstance(e, RunRefused):
            raise
        print(f"{os.path.basename(sys.argv[0])}: error: {e}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ImportError) as e:
        # (a signal inside an extension module's initialisation, e.g. SciPy's when dry
        # imports it, comes as ImportError("initialization failed") from the interrupt)
        if isinstance(e, ImportError):
            if not isinstance(e.__cause__, KeyboardInterrupt):
                raise
            e = e.__cause__
        import signal
        signum = interrupt_signal(e)
        print(f"{os.path.basename(sys.argv[0])}: interrupted ({signal.Signals(signum).name})"
              + (f"; {RESUMES_NOTE}" if resumes else ""), file=sys.stderr)
        return 128 + signum


@contextlib.contextmanager
def _imports_then_interrupt():
    """Context manager around imports: SIGINT and SIGTERM are noted inside, not acted on,
    and KeyboardInterrupt(signal) is raised after the block for the one noted, if any:
    raised inside an import, the interrupt could be lost (in a weakref callback of the
    import machinery: "Exception ignored", and the command went on) or come as ImportError
    (an extension's initialisation). A second Ctrl-C later still stops at once
    (:class:`~omm_colloid.signals.deferred_signals`)."""
    from .signals import deferred_signals
    with deferred_signals() as loading:
        yield
    if loading.signum is not None:
        raise KeyboardInterrupt(loading.signum)


def _loading(names):
    """Import the modules ``names`` (:func:`_imports_then_interrupt`)."""
    with _imports_then_interrupt():
        for name in names:
            importlib.import_module(name)


class script_imports:
    """``with script_imports():`` around a run script's module-level imports (NumPy, OpenMM,
    the package's modules; ``omm_colloid.cli`` itself is light): a Ctrl-C or SIGTERM during
    them ends the script as :func:`quiet_pipe` ends its ``main``, with one line and 128 + the
    signal (130 for Ctrl-C), not a traceback; the signal is acted on after the imports
    (:func:`_imports_then_interrupt`, as the command line's :func:`_loading`). Any other
    error of the imports goes on as it came."""

    def __enter__(self):
        self._block = _imports_then_interrupt()
        self._block.__enter__()
        return self

    def __exit__(self, typ, value, tb):
        def end():
            self._block.__exit__(typ, value, tb)   # KeyboardInterrupt for a signal noted
            if value is not None:
                raise value

        code = quiet_pipe(end)   # (an error that is no interrupt is raised again there)
        if code is not None:
            sys.exit(code)
        return False


def _parse_args(argv):
    _loading(COMMAND_MODULES)   # (NumPy, OpenMM)
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:   # named by the subcommand's parser: "omm-colloid dry: error: ..."
        args.parser.error(f"unrecognized arguments: {' '.join(extra)}")
    return args


def main(argv=None):
    # the parser imports the commands' modules (NumPy, OpenMM: a few tenths of a second), so
    # a Ctrl-C or SIGTERM there is one line and 128 + it too, not a traceback
    args = quiet_pipe(_parse_args, argv)
    if isinstance(args, int):
        return args
    return quiet_pipe(args.handler, args, args.parser)


if __name__ == "__main__":
    sys.exit(main())
