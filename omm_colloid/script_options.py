"""Option checks shared by the scripts of runs/ and benchmarks/.

Bad input to a script gets what it gets from ``omm-colloid``: one line, ``prog: error: ...``
naming the bad value, exit 2, before any work starts or any file is written. The scripts
build their parser with :class:`omm_colloid.cli.OneLineParser` and check with these: the
``type=`` functions raise ``argparse.ArgumentTypeError``, which the parser reports as
``argument --opt: message``; :func:`check_out_dir` and :func:`need_evolver` take the parser
and call its ``error``.
"""
from __future__ import annotations

import argparse
import json
import math
import os

from omm_colloid.ranges import parse_float, parse_int, parse_list, parse_range

__all__ = ["integer", "number", "int_range", "int_list", "float_list", "angle", "angle_list",
           "spheres", "setting", "setting_range", "json_object", "evolver_options", "existing_dir",
           "run_dir", "existing_file", "out_file", "out_prefix", "check", "check_out_dir",
           "run_final", "need_evolver", "WORKERS_HELP"]

#: Help of a ``--workers`` option whose default is ``os.cpu_count()``.
WORKERS_HELP = "worker processes, at least 1 (default: os.cpu_count())"


def _bad(msg):
    raise argparse.ArgumentTypeError(msg)


def _bounds(lo, hi):
    if lo is not None and hi is not None:
        return f"in {lo}..{hi}"
    return f">= {lo}" if lo is not None else f"<= {hi}"


def integer(lo=None, hi=None):
    """``type=``: an integer within ``lo..hi`` (either bound optional)."""
    def conv(text):
        try:
            v = parse_int(text)
        except ValueError:
            _bad(f"not an integer: {text!r}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            _bad(f"need an integer {_bounds(lo, hi)}, got {v}")
        return v
    conv.__name__ = "integer"
    return conv


def _interval(gt, ge, lt, le):
    left = f"> {gt:g}" if gt is not None else f">= {ge:g}" if ge is not None else ""
    right = f"< {lt:g}" if lt is not None else f"<= {le:g}" if le is not None else ""
    return " and ".join(x for x in (left, right) if x)


def _check_number(v, text, gt, ge, lt, le):
    if not math.isfinite(v) or (gt is not None and not v > gt) or (ge is not None and v < ge) \
            or (lt is not None and not v < lt) or (le is not None and v > le):
        bounds = _interval(gt, ge, lt, le)
        _bad(f"need a finite number{' ' + bounds if bounds else ''}, got {text!r}")
    return v


def number(gt=None, ge=None, lt=None, le=None):
    """``type=``: a finite number; ``gt``/``ge``/``lt``/``le``: the bounds it must keep."""
    def conv(text):
        try:
            v = parse_float(text)
        except ValueError:
            _bad(f"not a number: {text!r}")
        return _check_number(v, text, gt, ge, lt, le)
    conv.__name__ = "number"
    return conv


#: ``type=``: a contact angle, degrees in (0, 180).
angle = number(gt=0.0, lt=180.0)


def int_range(lo=None, hi=None):
    """``type=``: integers and inclusive ranges, ``3-14``, ``5``, ``3,5,10-12``
    (:func:`omm_colloid.ranges.parse_range`) -> sorted list, every value within ``lo..hi``."""
    def conv(text):
        try:
            vals = parse_range(text, lo, hi) if lo is not None and hi is not None \
                else parse_range(text)
        except ValueError as e:
            _bad(str(e))
        if (lo is not None and vals[0] < lo) or (hi is not None and vals[-1] > hi):
            _bad(f"need values {_bounds(lo, hi)}, got {text!r}")
        return vals
    conv.__name__ = "range"
    return conv


def spheres(lo=2, hi=None, form="one"):
    """``type=``: sphere counts N within ``lo..hi``, ``hi`` at most
    :data:`omm_colloid.system.MAX_SPHERES` (the most a system takes), the one check of every
    script's N: ``form`` ``"one"`` (:func:`integer`), ``"list"`` (:func:`int_list`) or
    ``"range"`` (:func:`int_range`)."""
    from omm_colloid.system import MAX_SPHERES
    hi = MAX_SPHERES if hi is None else min(hi, MAX_SPHERES)
    return {"one": integer, "list": int_list, "range": int_range}[form](lo, hi)


def setting(key):
    """``type=``: a value of the :class:`omm_colloid.protocol.DryingSettings` field ``key``
    (``"dv"``, ...) in its range, checked by :func:`omm_colloid.protocol.check_setting`."""
    from omm_colloid.protocol import SETTINGS_RANGES, check_setting

    def conv(text):
        try:   # plain digits (no 1_0, +5: the review)
            v = (parse_float if SETTINGS_RANGES[key][0] is float else parse_int)(text)
        except ValueError:
            v = text
        try:
            return check_setting(key, v, key)
        except ValueError as e:
            _bad(str(e).split(": ", 1)[1])
    conv.__name__ = SETTINGS_RANGES[key][0].__name__
    return conv


def setting_range(key):
    """The range of the settings field ``key`` as text, ``[1e-09, 0.1]`` (for a ``--help``)."""
    from omm_colloid.protocol import SETTINGS_RANGES
    from omm_colloid.ranges import _range_text
    return _range_text(*SETTINGS_RANGES[key][1:])


def _items(text, kind, what):
    try:
        return parse_list(text, kind, what)
    except ValueError as e:
        _bad(str(e))


def int_list(lo=None, hi=None):
    """``type=``: comma-separated integers within ``lo..hi``, in the order given (plain
    digits: :func:`omm_colloid.ranges.parse_int`), each once (a value given twice is one, as
    in ``sweep``: ``--n 7,7`` had dried N = 7 twice into the same folders)."""
    def conv(text):
        vals = _items(text, parse_int, "an integer")
        bad = [v for v in vals if (lo is not None and v < lo) or (hi is not None and v > hi)]
        if bad:
            _bad(f"need integers {_bounds(lo, hi)}, got {bad[0]} in {text!r}")
        return list(dict.fromkeys(vals))
    conv.__name__ = "list"
    return conv


def float_list(gt=None, ge=None, lt=None, le=None):
    """``type=``: comma-separated finite numbers within the bounds, in the order given, each
    once (``90,90.0`` is one value)."""
    def conv(text):
        vals = _items(text, parse_float, "a number")
        for v in vals:
            try:
                _check_number(v, text, gt, ge, lt, le)
            except argparse.ArgumentTypeError:
                bounds = _interval(gt, ge, lt, le)
                _bad(f"need finite numbers{' ' + bounds if bounds else ''}, got {v:g} in "
                     f"{text!r}")
        return list(dict.fromkeys(vals))
    conv.__name__ = "list"
    return conv


#: ``type=``: comma-separated contact angles, degrees in (0, 180).
angle_list = float_list(gt=0.0, lt=180.0)


def json_object(text):
    """``type=``: a JSON object (``{"key": value, ...}``) -> dict."""
    try:
        v = json.loads(text)
    except ValueError:
        v = None
    if not isinstance(v, dict):
        _bad(f"not a JSON object like {{\"key\": 1}}: {text!r}")
    return v


def evolver_options(text):
    """``type=``: Surface Evolver engine options, a JSON object checked by
    :func:`omm_colloid.evolver.check_options` (known keys, values of the right kind)."""
    from omm_colloid.evolver import check_options
    opts = json_object(text)
    try:
        return check_options(opts)
    except ValueError as e:
        _bad(str(e))


def existing_dir(text):
    """``type=``: an existing folder."""
    if not os.path.isdir(text):
        _bad(f"{'not a folder' if os.path.exists(text) else 'no such folder'}: {text!r}")
    return text


def run_dir(text):
    """``type=``: a run folder (``omm-colloid dry --out``: it holds final.json and
    frames.csv)."""
    existing_dir(text)
    for name in ("final.json", "frames.csv"):
        if not os.path.isfile(os.path.join(text, name)):
            _bad(f"not a run folder (no {name}): {text!r}")
    return text


def existing_file(text):
    """``type=``: an existing regular file."""
    if not os.path.isfile(text):
        _bad(f"{'not a file' if os.path.exists(text) else 'no such file'}: {text!r}")
    return text


def _writable_folder(folder, text, make):
    """``folder`` exists as a writable folder, or (``make``) can be made: its nearest existing
    ancestor is a writable folder."""
    folder = folder or "."
    if make:
        while not os.path.exists(folder):
            folder = os.path.dirname(folder)
    if not os.path.isdir(folder):
        _bad(f"{folder} is not a folder: {text!r}" if os.path.exists(folder)
             else f"no such folder {folder}: {text!r}")
    if not os.access(folder, os.W_OK):
        _bad(f"folder {folder} is not writable: {text!r}")


def out_file(text):
    """``type=``: a file to write (e.g. ``--json``): not a folder, a file name at its end
    (not ``''`` or ``dir/``), in an existing folder."""
    if os.path.isdir(text):
        _bad(f"is a folder, not a file: {text!r}")
    if os.path.basename(text) in ("", ".", ".."):
        _bad(f"need a path ending in a file name: {text!r}")
    _writable_folder(os.path.dirname(os.path.abspath(text)), text, make=False)
    return text


def out_prefix(text):
    """``type=``: a path without extension for files the script writes (``PREFIX.csv``, ...;
    it makes the missing folders): not a folder, a file name at its end (not ``''`` or
    ``dir/``: hidden ``.csv`` files), and its folder can be made."""
    if os.path.isdir(text):
        _bad(f"is a folder, not a path without extension: {text!r}")
    if os.path.basename(text) in ("", ".", ".."):
        _bad(f"need a path ending in a file name, e.g. dir/name (for dir/name.csv): {text!r}")
    _writable_folder(os.path.dirname(os.path.abspath(text)), text, make=True)
    return text


def check(parser, what, conv, value):
    """``conv(value)`` for one of the ``type=`` functions here applied after parsing (to a
    value made from the options), its error reported through ``parser.error`` as
    ``what: message``."""
    try:
        return conv(value)
    except argparse.ArgumentTypeError as e:
        parser.error(f"{what}: {e}")


def check_out_dir(parser, path):
    """The output folder ``path`` (``--out``): refused in one line through ``parser.error``
    when it is empty, a file, a folder that cannot be made, or the folder of a drying run
    (:func:`omm_colloid.output.own_folder_problem`), else made
    (:func:`omm_colloid.output.check_out_dir`; an existing folder's files are kept: the
    scripts resume or overwrite their own). Call it after every other check."""
    from omm_colloid.output import check_out_dir as make_out_dir, own_folder_problem
    problem = own_folder_problem(path)
    if problem:
        parser.error(problem)
    try:
        make_out_dir(path, overwrite=True)
    except ValueError as e:
        parser.error(str(e))


def run_final(parser, what, path, engine=None):
    """The final.json of the run folder ``path`` as a dict, refused in one line through
    ``parser.error`` (``what``: the option or argument that gave it) where there is none or
    it is not a readable run's JSON, or (``engine``: "openmm", "evolver", ...) the run is
    of another engine (a run without an engine recorded: openmm's)."""
    from omm_colloid.output import read_final
    try:
        fin = read_final(path, strict=True)
    except ValueError as e:
        parser.error(f"{what}: {e}")
    if fin is None:
        parser.error(f"{what}: not a run folder (no final.json): {path!r}")
    par = fin.get("parameters")
    got = par.get("engine", "openmm") if isinstance(par, dict) else None
    if engine is not None and got != engine:
        parser.error(f"{what} {path}: not a run of the {engine} engine (final.json: {got})")
    return fin


def need_evolver(parser, binary=None):
    """Refuse in one line when the Surface Evolver binary cannot be found."""
    from omm_colloid.evolver import EvolverNotFound, find_evolver
    try:
        find_evolver(binary)
    except EvolverNotFound as e:
        parser.error(f"Surface Evolver: {e}")
