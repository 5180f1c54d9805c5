r"""The Surface Evolver engine: the paper's full surface-energy minimisation (its eq. 1).

Brakke's Surface Evolver (Debian package ``evolver-nox``) runs as a subprocess; this module
writes its datafile, drives it through a pipe and reads the sphere centres back.
"README" in the comments below means its "Surface Evolver engine" section and the record of runs
behind it, ``runs/EVOLVER_RECORD.md``, where the measurements quoted are.

Representation
--------------
Rigid spheres as level-set constraints with Young's-law contact angles (not, as in the paper,
spheres modelled as droplets of high surface tension). The droplet is one body with a volume
constraint; its free (liquid-gas) surface ``D`` is the only triangulated surface. Sphere ``i``
is the constraint :math:`|x - c_i| = a_i` whose centre coordinates :math:`c_i` are Evolver
``optimizing_parameter`` s; the contact-line vertices slide on it. The wetted cap ``DP_i``
is not meshed: its energy and its share of the droplet volume are line integrals over the
contact line (constraint ``energy`` and ``content`` integrands). Why: the paper's soft
droplet-spheres need a second, stiff mesh per sphere (tension 10-100 times gamma_D), which
makes the problem stiff and 10-20 times larger, and only approximates both the spherical shape
and Young's law; a rigid constraint is exact in both and costs one contact line per sphere.

Energy (units gamma_D a^2, gamma_D = 1), eq. (1) of the paper up to a constant, with Young's law
:math:`\gamma_P - \gamma_{DP} = \gamma_D \cos\theta_i`:

.. math::

    U = |D| - \sum_i \cos\theta_i\, |DP_i| + U_R,\qquad
    U_R = \epsilon \sum_{i<j} e^{p (1 - r_{ij}/d_{0,ij})},\ d_{0,ij} = a_i + a_j,

with :math:`\epsilon = 10^{-3}` and :math:`p = 10^3` by default (force :math:`\epsilon p/d_0`
= 0.5 gamma_D a at contact, e-folding per 0.1 % of overlap; it dominates once spheres overlap
by about 1 %, as in the paper's footnote). :math:`U_R` depends on the parameters only; it is
attached to one isolated fixed vertex as a ``vertex_scalar_integral``.

Wetted area as a line integral: with :math:`r = x - c_i`, a unit vector :math:`q_i` inside the
wetted cap (set to the inward radial direction at every volume step) and the contact line
oriented as the boundary of the outward-oriented free surface (counter-clockwise about the
outward sphere normal),

.. math::

    |DP_i| = \oint \frac{a_i (a_i - r\cdot q_i)}{|r|^2 - (r\cdot q_i)^2}\,(q_i\times r)\cdot dr ,

exact for any closed curve on the sphere that encircles :math:`q_i` but not :math:`-q_i`. The
volume uses Evolver's ``symmetric_content`` :math:`V = \tfrac13\oint x\cdot n\,dS`; the wetted
cap (outward normal :math:`-r/a_i`) adds

.. math::

    V_i = -\tfrac16 \oint (c_i\times r)\cdot dr - \tfrac{a_i}{3} |DP_i| .

Known limit: at 90 deg two touching spheres' contact lines meet (the touching point lies on
the spherical droplet, :func:`~omm_colloid.geometry.contact_line_clearance` is zero), so the
free surface between them must pinch to nothing as contacts form, which a mesh of fixed
topology cannot follow: N = 6 at 90 deg ended in a mesh failure with 9 contacts at V = 1.79,
before OpenMM's V_c = 1.26 (README). Touching spheres leave strips of ~0.3-0.45 a at 150 deg
and ~2 a at 30 deg over the drying. The option ``steric_shell`` s lets the liquid wet only a
core of radius (1 - s) a while the excluded volume still acts at contact of the radii a (a
steric layer, as on real stabilised colloids): the contact lines of touching spheres then stay
about s a apart at 90 deg.

Where the model ends: a sphere held away from the shrinking droplet by its jammed neighbours
keeps a smaller and smaller wetted cap, and the liquid can let go of it (its contact line
shrinks to a point within one volume step, a topology change the fixed mesh cannot make).
The drying then ends (option ``detach_radius``, :class:`~omm_colloid.protocol.EngineEnd`) on
the last state in which the liquid carried every sphere. With the shell at 90 deg this ended
N = 5 at V = 0.53 (an outer sphere's line went from 0.29 to 0.002 a in one step) and N = 6
at V = 1.00.

The droplet and sphere 1 would translate freely together: sphere 1's centre is held fixed
(a gauge choice; everything reported is translation invariant or measured from the droplet's
best-fit centre).
"""
from __future__ import annotations

import collections
import functools
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import weakref

import numpy as np

from .forces import repulsion_step_fraction
from .protocol import EngineEnd, EngineStop, RunRefused

__all__ = ["EvolverNotFound", "find_evolver", "contact_mesh", "datafile_text", "area_jump",
           "line_radii", "line_points", "pole_offsets", "centred_poles", "detached",
           "folded", "contact_forces", "repulsion_energy",
           "repulsion_hessian", "repulsion_step_fraction", "EvolverSession", "Backend",
           "EVOLVER_DEFAULTS", "check_options"]

#: Names tried for the Surface Evolver binary (Debian ``evolver-nox`` installs both).
EVOLVER_NAMES = ("evolver", "evolver-nox-d")

#: most free-surface vertices a start mesh may have, the highest ``max_vertices``
#: (:func:`check_mesh_size`). A spacing of 1e-3 a on the start droplet of N = 4 (radius
#: 1.2 a) asked for 2.1e7, and the mesh was built for more than 10 min in 5 GB.
MAX_MESH_VERTICES = 1_000_000

#: Engine parameters (all lengths in a, energies in gamma_D a^2).
EVOLVER_DEFAULTS = {
    "line_points": 16,      # vertices on each contact line at the start (12 was too coarse:
                            # N = 4 at 90 deg stopped at M = 6.64 with spheres pushed off the
                            # droplet; 16 ends at 5.993, README "Surface Evolver engine")
    "spacing": None,        # free-surface edge length at the start (a); None: the mean
                            # contact-line spacing (a fixed 0.3 a went wrong on the 150 deg
                            # droplet of radius 0.5-0.6 a: N = 4 flew apart, M 9 -> 26)
    "max_vertices": 10000,  # a start mesh of more free-surface vertices is refused before the
                            # run begins (Backend.check_start): the engine's runs had 2e2-4.4e3
                            # (runs/EVOLVER_RECORD.md); the contact lines' spacing, which sets
                            # the mesh, shrinks as sin(theta) toward 0 and 180 deg, and N = 4 at
                            # 5 deg (3e4 vertices) had not relaxed its first step in 12 min
    "steric_shell": 0.0,    # the liquid wets a core of radius (1 - steric_shell) a of each
                            # sphere; U_R still acts at contact of the radii a (a steric
                            # layer). Keeps touching spheres' contact lines ~steric_shell a
                            # apart at 90 deg, where they meet otherwise and the mesh pinches
                            # (module docstring); M and contacts stay in units of a, and
                            # V is the liquid volume (the droplet about the cores is then
                            # a little smaller than the protocol's R)
    "eps": 1e-3,            # excluded-volume amplitude (gamma_D a^2)
    "p": 1000.0,            # excluded-volume steepness (README: "Contact stiffness")
    "scheme": "reduced",    # "reduced" (default since session 11), "newton" (before), "split"
                            # or "joint": see Backend
    "etol": 1e-5,           # relaxed when |dE| over one block/round < etol (gamma_D a^2)
    "block": 10,            # joint: 'g' iterations per convergence check
    "max_blocks": 40,       # joint: blocks per volume step before giving up on etol
    "surface_iters": 20,    # newton/split: CG iterations per round, centres fixed
    "sphere_iters": 3,      # split: 'g' iterations per round with the centres optimised
    "max_rounds": 40,       # split/newton: rounds per volume step before giving up on etol
    "mesh_upkeep": "u; V",  # split/newton: equiangulate, average vertices each round
    "newton_tol": 0.0,      # newton: a round whose Newton step lowers U by less than this
                            # also ends the step, without a second round to confirm it (0:
                            # off). N = 4 at 90 deg: 1e-5 saved 35 % of the rounds, same final
                            # M, but V_c 0.858 instead of 0.358 (a gain g leaves a sphere
                            # ~sqrt(2 g / k) off, k ~ 2 pi gamma_D: 2e-3 a, the size of the
                            # offset test of V_c then); 1e-7 saved no round (README)
    "saddle_iters": 0,      # newton, after the critical volume: gradient iterations of the
                            # surface and the centres together ending each round (0: none;
                            # 10 broke N = 5's square pyramid by hand at V = 0.435, but made
                            # its steps 5x slower and N = 4 came apart at V = 0.12: README)
    "reduced_gtol": 1e-2,   # reduced: largest reduced force on a centre (gamma_D a) that
                            # ends the reduced rounds of a step
    "reduced_h": 1e-5,      # reduced: finite-difference step of the reduced gradient (a)
    "max_move": 0.05,       # reduced: largest centre move per round (a)
    "polish": 5,            # reduced: at most this many joint Newton steps (centres
                            # optimising) after the reduced rounds, until one gains < etol
    "settle": 400,          # first step only: up to this many CG iterations of the fresh
                            # surface with the centres fixed, before any centre moves (0: none)
    # protocol hooks (protocol.BACKEND_HOOKS): what a triangulated droplet needs
    "critical_force": None,  # V_c test. None: the contacts jam, rigidity.jam_residual below
                            # JAM_TOLERANCE (0.80-1.14 of the theoretical V_c on every run
                            # that jammed, 30, 90 and 150 deg; 1.69 for N = 4 with a steric
                            # shell; README); a number (gamma_D a):
                            # the test of sessions 5-10, the largest contact force of U_R
                            # above it (0.1 then; never fires at 150 deg, where loaded
                            # contacts carry < 0.003, and fired at 2.7-6.9 V_c where the mesh
                            # squeezes contacts at 90 deg, N = 6 and 8)
    "critical_steps": 3,    # ... on this many volume steps in a row (N = 6 at 30 deg: a 2-step
                            # transient of the force test at 2.9 V_c, three contacts loaded,
                            # released by a rearrangement)
    "start_gap": 0.05,      # begin where the closest pair is 5 % of d0 from contact (the
                            # spherical state above is exact: start_radius); None: coverage
    "predict": True,        # scale the mesh and the centres to each new volume before relaxing
    "kick": None,           # RMS tangential saddle kick (a) every 10 steps; None: no kicks
    "max_area_jump": 0.1,   # a relative change of the free area larger than this in one volume
                            # step ends the run as a mesh failure (a smooth drying changes it by
                            # ~0.7 % per 1 % step; N = 4 at 150 deg fell from 1.24 to 0.30)
    "max_penetration": 0.005,  # a free-surface vertex deeper than this inside a sphere (a)
                            # ends the run as a mesh failure (relaxed states: <= 0.003 a; a
                            # collapsing mesh below V_c: 0.011 a, its energy falling spuriously)
    "detach_radius": 0.02,  # a contact line whose radius (a) falls below this: the liquid
                            # let go of that sphere, and the drying ends there (EngineEnd; the
                            # step not recorded). At 90 deg with the shell, N = 5 and 6 lost
                            # an outer sphere this way (contact-line radius 0.2-0.5 -> 0.0006
                            # and 0.009 a in one step, the rest of the mesh sound), read as
                            # mesh failures before session 8 (README)
    "snap_fraction": 0.2,   # a contact line that shrinks below this fraction of its radius
                            # in one step while every other line keeps at least 1 - this of
                            # its own: the liquid snapped off that sphere (EngineEnd), also
                            # where the mesh did not survive the snap (the penetration guard
                            # fired: N = 8 at 90 deg, session 12, 0.371 -> 0.059 a, a vertex
                            # 0.012-0.50 a inside a sphere in each of three tries). A
                            # crumpling mesh (150 deg) shrinks several lines, so it stays a
                            # mesh failure; 0: off (the test is from session 12)
    "end_volume_ratio": 2.0,  # packing unchanged while V halves after V_c (the protocol's
                            # hundredfold is beyond the mesh: with 10, N = 4's tetrahedron came
                            # apart at V = 0.12 = 0.34 V_c; a floppy plateau may outlast a
                            # halving: end_rigid below)
    "end_closed_contacts": True,  # the end test compares the shapes with their contacts
                            # closed (packing.close_contacts): the loaded soft contacts close
                            # unevenly as V falls (overlap 1.1e-3 -> 1.6e-3 of d0 at 30 deg),
                            # a shape drift just over end_tol = 1e-3 that kept N = 5, 7, 8 at
                            # 30 deg (sessions 16, 18) from ever seeing a halving, the packing
                            # unchanged, until the mesh failed at 0.12-0.20 V_c; False: the
                            # raw scale-free shape, the engine's test before session 19
    "end_rigid": True,      # the end test fires only on a rigid packing (packing.is_rigid,
                            # its contacts closed): a floppy one (N = 5's square pyramid, on
                            # which N = 5 at 30 deg sits from V_c = 22 to ~0.5 V_c before it
                            # folds into the bipyramid) can change with every contact kept,
                            # so an unchanged stretch of it is no sign of the end; False: any
                            # packing (session 19's test)
    "retry_splits": 2,      # a volume step whose relaxation fails (the mesh checks above, an
                            # Evolver error) is undone (the surface reloaded from a dump taken
                            # before the step) and redone as two half steps in R, nested up to
                            # this many times; 0: the first failure ends the run (the default
                            # before session 13; 2 got N = 8 at 90 deg and N = 5 at 150 deg past
                            # failing steps to their end, and N = 9 at 90 deg past Evolver's
                            # deaths at step 214; it costs a dump per step)
    "fallback_newton": True,  # reduced: a step that fails after its retry_splits halves, or
                            # lets go of a sphere before the jam, is undone once more and
                            # redone with the newton scheme (its own halves included), then
                            # the reduced scheme goes on (session 23: N = 4 at 150 deg, seeds
                            # 1 and 3, failed in the first steps, which newton passes; README)
    "command_timeout": None,  # seconds one Evolver command may run; past it Evolver is
                            # killed as hung and the step fails (EngineStop: retry_splits
                            # redoes it on a new process, as after a crash). None: the
                            # generous bound of Backend.command_timeout_s, scaled with the
                            # mesh and N (a command that never ended had hung the run)
    "max_dv": 0.01,         # largest relative volume step (the paper: 1 % or less)
    "max_steps": None,      # cap on volume steps (None: the settings')
    "start_coverage": None,  # start coverage (None: the settings')
}

#: the options of :data:`EVOLVER_DEFAULTS` that are lengths (a) or forces (gamma_D a), 1, and
#: energies (gamma_D a^2), 2: set for spheres of radius 1 a, a run applies them times L and
#: L^2, L the smallest radius (``protocol.length_scale``), as ``protocol.scaled_settings`` the
#: settings', so that spheres of radius s dry as a copy of those of radius 1 scaled by s (taken
#: as given, spheres of 0.01 a were let go of at the start: a contact line of 0.007 a is below
#: detach_radius 0.02 a)
SCALED_OPTIONS = {"spacing": 1, "reduced_h": 1, "max_move": 1, "kick": 1, "max_penetration": 1,
                  "detach_radius": 1, "reduced_gtol": 1, "critical_force": 1,
                  "eps": 2, "etol": 2, "newton_tol": 2}

#: Options accepted besides EVOLVER_DEFAULTS: the binary's path (else find_evolver's search).
EVOLVER_EXTRA_OPTIONS = ("binary",)
#: Options that may be None (what None means: the comments above).
_NONE_OK = ("spacing", "start_gap", "kick", "max_steps", "start_coverage", "critical_force",
            "command_timeout")
SCHEMES = ("newton", "reduced", "split", "joint")
#: the range of each number among :data:`EVOLVER_DEFAULTS` (lowest, lowest included, highest,
#: highest included; None: unbounded): beyond it a run fails far from its cause or runs
#: nonsense (a negative start gap, a shell as thick as the sphere, a 1-point contact line;
#: contact lines of more than 256 points: meshes of millions of vertices, which Surface
#: Evolver builds for hours without answering a signal)
EVOLVER_RANGES = {
    "line_points": (3, True, 256, True), "spacing": (0.0, False, None, False),
    "max_vertices": (12, True, MAX_MESH_VERTICES, True),
    "command_timeout": (0.0, False, None, False),
    "steric_shell": (0.0, True, 0.5, False), "eps": (0.0, False, None, False),
    "p": (0.0, False, None, False), "etol": (0.0, False, None, False),
    "block": (1, True, None, False), "max_blocks": (1, True, None, False),
    "surface_iters": (1, True, None, False), "max_rounds": (1, True, None, False),
    "newton_tol": (0.0, True, None, False), "reduced_gtol": (0.0, False, None, False),
    "reduced_h": (0.0, False, None, False), "max_move": (0.0, False, None, False),
    "critical_force": (0.0, False, None, False), "critical_steps": (1, True, None, False),
    "start_gap": (0.0, False, None, False), "kick": (0.0, True, None, False),
    "max_area_jump": (0.0, False, None, False), "max_penetration": (0.0, False, None, False),
    "detach_radius": (0.0, True, None, False), "snap_fraction": (0.0, True, 1.0, False),
    "end_volume_ratio": (1.0, False, None, False), "max_dv": (0.0, False, 0.1, True),
    "max_steps": (1, True, None, False), "start_coverage": (0.0, False, 1.0, False),
}


def check_options(options):
    """Raise ValueError (one line, naming the key and the value) for an unknown Evolver option
    or a value of the wrong kind; the kind is that of the default in :data:`EVOLVER_DEFAULTS`
    (numbers finite, integers whole and non-negative, ``predict`` true or false, ``scheme``
    one of :data:`SCHEMES`), in the range of :data:`EVOLVER_RANGES`. Returns the options
    unchanged."""
    from .ranges import number_in
    for key, v in (options or {}).items():
        if key in EVOLVER_EXTRA_OPTIONS:
            if not isinstance(v, str):
                raise ValueError(f"Evolver option {key}: {v!r} is not a path")
            continue
        if key not in EVOLVER_DEFAULTS:
            raise ValueError(f"unknown Evolver option {key!r} "
                             f"(known: {', '.join(sorted(EVOLVER_DEFAULTS))}, binary)")
        default = EVOLVER_DEFAULTS[key]
        whole = isinstance(default, int) or key == "max_steps"   # bool: true or false below
        if v is None and key in _NONE_OK:
            continue
        if isinstance(default, bool):
            ok = isinstance(v, bool)
        elif isinstance(default, str):
            ok = isinstance(v, str) and (key != "scheme" or v in SCHEMES)
        else:
            ok = (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                  and (not whole or (v >= 0 and float(v).is_integer())))
        if not ok:
            kind = ("true or false" if isinstance(default, bool) else
                    f"one of {', '.join(SCHEMES)}" if key == "scheme" else
                    "a string" if isinstance(default, str) else
                    "a non-negative integer" if whole else "a finite number")
            raise ValueError(f"Evolver option {key}: {v!r} is not {kind}")
        if key in EVOLVER_RANGES:
            number_in(v, f"Evolver option {key}", int if whole else float, *EVOLVER_RANGES[key])
        if key == "mesh_upkeep":
            _check_upkeep(v)
    return options


def _scan(commands, comments=True):
    """Surface Evolver command text in pieces ``(i, piece, kind)``, ``piece`` being
    ``commands[i:i + len(piece)]``, in order and together the whole text. ``kind``:

    - ``"code"``: one character outside texts, character constants and comments;
    - ``"quote"``: a ``"`` that opens or closes a text;
    - ``"text"``: one character inside a text, or an escaped quote ``\\"`` in it (Evolver
      prints ``"a\\"b"`` as ``a"b``; a ``"`` right after a backslash never closes the text,
      so ``"a\\\\"`` stays open);
    - ``"char"``: a character constant ``'c'`` outside texts (``'"'`` is 34, ``'{'`` 123: no
      quote, no brace);
    - with ``comments``, outside texts: ``"comment"``, a ``/* ... */`` closed within
      ``commands``; ``"//"`` or ``"/*"``, a comment that runs to the end (the last piece).

    The one reading of quotes, escapes, character constants and comments for
    :func:`_check_upkeep` and :func:`_block_lines` (each had its own)."""
    i, quoted, n = 0, False, len(commands)
    while i < n:
        pair = commands[i:i + 2]
        if comments and not quoted and pair in ("//", "/*"):
            end = commands.find("*/", i + 2) if pair == "/*" else -1
            if end < 0:
                yield i, commands[i:], pair
                return
            yield i, commands[i:end + 2], "comment"
            i = end + 2
        elif quoted and pair == '\\"':
            yield i, pair, "text"
            i += 2
        elif not quoted and commands[i] == "'" and commands[i + 2:i + 3] == "'":
            yield i, commands[i:i + 3], "char"
            i += 3
        else:
            ch = commands[i]
            quoted ^= ch == '"'
            yield i, ch, "quote" if ch == '"' else "text" if quoted else "code"
            i += 1


def _check_upkeep(commands):
    """ValueError (one line) unless ``commands`` (the ``mesh_upkeep`` option) can go inside
    a round's command line: one line, its braces and double quotes closed, no comment
    outside quotes that runs past its end, no quit command (Evolver had exited on a stray
    brace at the first step, naming only the round's line; a ``//`` comment drops the rest of
    the round's line, its ``g 5; hessian_seek; conj_grad off``, and an unclosed ``/*`` one
    swallows the line after it too, the end mark the engine waits for: the run hung, deaf to
    SIGTERM). A ``/* ... */`` closed within it is taken, read as a space (a quit beside it
    is one: ``u; /* tidy */ q``)."""
    depth, quoted, comment, code = 0, False, None, []
    for _, piece, kind in _scan(commands):
        if kind == "code":
            depth += (piece == "{") - (piece == "}")
            code.append(piece)
            if depth < 0:
                break
        elif kind == "quote":
            quoted = not quoted
            code.append(piece)
        elif kind == "text":   # (text: no quit; an escaped quote, \" in it, had closed the
            code.append("x" * len(piece))   # text: 'print "a\"b"' refused)
        elif kind == "char":
            code.append("'x'")   # a character, '"' or '{' (34, 123): no quote, no brace
        else:                    # a comment, read as a space
            if kind != "comment":
                comment = kind   # ("//" or "/*": it runs to the end)
            code.append(" ")
    # the commands without their comments (a quit after a closed one had been taken) and
    # with the text in quotes blanked ('print "a;q;b"' had been refused as a quit)
    code = "".join(code)
    # a quit anywhere (Evolver's keywords are read in any case, q is one letter, and neither
    # can name a variable): 'exit', 'QUIT', 'quit 1' and 'if 1 then q' had been taken
    quits = re.search(r"(?<![\w.])(?:q|(?i:quit|bye|exit))(?!\w)", code)
    why = ("is more than one line" if "\n" in commands or "\r" in commands else
           f"has a comment ({comment}) that runs to the end of the line: it would cut the "
           "round's line" if comment else
           "has an unclosed double quote" if quoted else
           "has unbalanced braces" if depth else
           "quits Surface Evolver" if quits else None)
    if why:
        raise ValueError(f"Evolver option mesh_upkeep: {commands!r} {why} (it is Evolver "
                         "commands run inside each round, e.g. 'u; V')")


_MARK = "@@OMMC_DONE@@"
#: seconds Surface Evolver is given to load a datafile: one cut inside a ``{ ... }`` block
#: leaves it waiting for the rest, which swallows every command sent (the load had hung)
LOAD_TIMEOUT_S = 120.0

#: Command lines longer than this (characters) go to Evolver as one block over several lines.
#: Evolver 2.70 (Debian's evolver-nox) answers some long lines of several ``foreach`` blocks
#: with "syntax error" when they arrive through a pipe it is waiting on (with ``-x`` it then
#: exits): a 2370-character move of 8 spheres did, on the run's datafile as on a fresh one,
#: while the same line without any one of its blocks, or split over lines, did not. N = 9 at
#: 90 deg (session 12) lost its Evolver process 11 times in 279 steps; the last time, the one
#: logged, was this.
LINE_LIMIT = 1000


def _block_lines(commands, limit=LINE_LIMIT):
    """``commands`` with each line longer than ``limit`` made one brace block, ``{ a;\n b;\n
    ... }``, broken after its top-level ``;`` (not inside braces, texts or ``/* */``
    comments, which ``mesh_upkeep`` may hold: :func:`_check_upkeep`). Evolver parses
    the block whole, as it parses the line: the same vertices to the last digit, where one
    statement per line changes them (measured: M by ~1e-6 in a drying; likely because a
    parameter assigned on a line of its own is acted on before the next line is read)."""
    out = []
    for line in commands.split("\n"):
        if len(line) <= limit:
            out.append(line)
            continue
        depth, start, parts = 0, 0, []
        for i, ch, kind in _scan(line):   # (a ; or " in a /* */ comment is not code)
            if kind != "code":
                continue
            if ch in "{}":
                depth += 1 if ch == "{" else -1
            elif ch == ";" and depth == 0:
                parts.append(line[start:i].strip())
                start = i + 1
        parts.append(line[start:].strip())
        out.append("{ " + ";\n".join(p for p in parts if p) + " }")
    return "\n".join(out)


class EvolverNotFound(RuntimeError):
    """The Surface Evolver binary is not installed."""


def find_evolver(path=None):
    """Path of the Surface Evolver binary; raises :class:`EvolverNotFound` with a one-line hint.

    ``path`` or the environment variable ``OMM_COLLOID_EVOLVER`` override the search of
    :data:`EVOLVER_NAMES` on ``PATH``.
    """
    cand = path or os.environ.get("OMM_COLLOID_EVOLVER")
    if cand:
        found = shutil.which(cand)
        if found:
            return _is_evolver(found)
        raise EvolverNotFound(f"Surface Evolver binary {cand!r} not found")
    for name in EVOLVER_NAMES:
        found = shutil.which(name)
        if found:
            return _is_evolver(found)
    raise EvolverNotFound("Surface Evolver not found on PATH (install it: "
                          "apt-get install evolver-nox)")


@functools.lru_cache(maxsize=None)
def _is_evolver(binary):
    """``binary`` if ``binary -V`` prints Surface Evolver's banner, else EvolverNotFound: another
    program (``binary=/usr/bin/true``) had started and the run failed at its first step."""
    try:
        out = subprocess.run([binary, "-V"], stdin=subprocess.DEVNULL, capture_output=True,
                             timeout=30).stdout
    except (OSError, subprocess.SubprocessError) as e:
        raise EvolverNotFound(f"{binary!r} does not run as Surface Evolver ({e})") from None
    if b"Surface Evolver" not in out:
        raise EvolverNotFound(f"{binary!r} is not Surface Evolver ({binary} -V prints no "
                              "'Surface Evolver' banner)")
    return binary


def _round_up(x):
    """``x`` > 0 rounded up to two significant digits, as text (for a suggested option)."""
    scale = 10.0 ** (math.floor(math.log10(x)) - 1)
    return f"{math.ceil(x / scale - 1e-9) * scale:.2g}"


def _frame(e):
    """Two unit vectors completing the unit vector ``e`` to a right-handed frame."""
    t = np.array([1.0, 0.0, 0.0]) if abs(e[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(e, t)
    u /= np.linalg.norm(u)
    return u, np.cross(e, u)


def _fibonacci(n):
    """``n`` near-uniform unit vectors (a Fibonacci spiral)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    ph = np.pi * (1.0 + 5.0 ** 0.5) * k
    return np.column_stack([np.sqrt(1 - z * z) * np.cos(ph), np.sqrt(1 - z * z) * np.sin(ph), z])


def mesh_spacing(R, cos_beta, line_points, spacing=None):
    """Free-surface edge length (a) of :func:`contact_mesh`: ``spacing``, else the mean
    spacing of the contact lines' ``line_points`` vertices on the droplet of radius ``R``
    (their circles' cosines ``cos_beta``). The lines shrink as sin(theta) toward contact
    angles of 0 and 180 deg, and the mesh's vertices grow as 1 / spacing^2."""
    sb = np.sqrt(np.clip(1.0 - np.asarray(cos_beta, float) ** 2, 0.0, None))
    return spacing or float(np.mean(2.0 * np.pi * R * sb / line_points))


def mesh_vertices(R, h):
    """Free-surface vertices of a start mesh of edge length ``h`` (a) on a droplet of radius
    ``R`` (a): the points :func:`contact_mesh` spreads over the whole sphere before it cuts
    the holes."""
    return 4.0 * np.pi * R * R / (0.5 * math.sqrt(3.0) * h * h)


def check_mesh_size(R, h, what="spacing", limit=MAX_MESH_VERTICES):
    """:func:`mesh_vertices`; :class:`~omm_colloid.protocol.EngineStop` naming ``what`` (the
    option that set ``h``) where that is more than ``limit`` (option ``max_vertices``, at
    most :data:`MAX_MESH_VERTICES`). Callable before any mesh."""
    n_surface = mesh_vertices(R, h)
    if not n_surface <= limit:
        raise EngineStop(f"start mesh: an edge length of {h:.3g} a ({what}) on the droplet of "
                         f"radius {R:.4g} a needs {n_surface:.3g} vertices, more than "
                         f"{limit:.3g}"
                         + (": give a larger spacing" if limit >= MAX_MESH_VERTICES else
                            f" (engine option max_vertices): give a larger spacing or raise "
                            f"max_vertices, up to {MAX_MESH_VERTICES:.3g}"))
    return n_surface


def contact_mesh(R, dirs, cos_beta, line_points=12, spacing=None,
                 max_vertices=MAX_MESH_VERTICES):
    """Triangulation of a droplet sphere of radius ``R`` with one circular hole per sphere.

    Parameters
    ----------
    R : float
        Droplet radius (a), centre at the origin.
    dirs : (N, 3) array
        Unit vectors towards the sphere centres.
    cos_beta : (N,) array
        Cosine of the angular radius of each contact circle seen from the droplet centre.
    line_points : int
        Vertices on each contact line.
    spacing : float, optional
        Target edge length on the free surface (a); default the mean contact-line spacing
        (:func:`mesh_spacing`). One that asks for more than ``max_vertices`` free-surface
        vertices raises :class:`~omm_colloid.protocol.EngineStop` naming it.
    max_vertices : int
        At most :data:`MAX_MESH_VERTICES` (:func:`check_mesh_size`).

    Returns
    -------
    verts : (M, 3) array
        Vertex positions (a).
    tris : (T, 3) int array
        Free-surface triangles, counter-clockwise seen from outside (outward normal).
    on_line : (M,) int array
        Index of the contact line of each vertex, -1 for free-surface vertices.
    """
    dirs = np.asarray(dirs, float)
    cb = np.asarray(cos_beta, float)
    sb = np.sqrt(np.clip(1.0 - cb * cb, 0.0, None))
    pts, lab = [], []
    for i, (e, c, s) in enumerate(zip(dirs, cb, sb)):
        u, v = _frame(e)
        phi = 2.0 * np.pi * np.arange(line_points) / line_points
        ring = R * (c * e + s * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v))
        pts.append(ring)
        lab += [i] * line_points
    h = mesh_spacing(R, cb, line_points, spacing)
    n_surface = check_mesh_size(R, h, "spacing" if spacing else
                                "the contact lines' spacing, line_points", max_vertices)
    fib = _fibonacci(max(12, int(n_surface)))
    beta = np.arccos(np.clip(cb, -1, 1))
    ang = np.arccos(np.clip(fib @ dirs.T, -1.0, 1.0))
    keep = np.all(ang > beta[None, :] + 0.6 * h / R, axis=1)
    pts.append(R * fib[keep])
    lab += [-1] * int(keep.sum())
    verts = np.vstack(pts)
    on_line = np.asarray(lab)
    from scipy.spatial import ConvexHull
    hull = ConvexHull(verts)
    tris = []
    for t in hull.simplices:
        ll = on_line[t]
        if ll[0] >= 0 and ll[0] == ll[1] == ll[2]:
            continue  # inside hole ll[0]
        a, b, c = verts[t]
        if np.dot(np.cross(b - a, c - a), a + b + c) < 0:
            t = t[[0, 2, 1]]
        tris.append(t)
    return verts, np.asarray(tris, int), on_line


def start_contact_circles(R, dirs, r, a):
    r"""Contact circles of spheres at the given distances from the droplet centre, for a start
    mesh built around a frame whose spheres have left the interface (below V_c).

    Sphere ``i`` (radius ``a_i``, centre at ``r_i`` along the unit vector ``dirs[i]``) meets
    the droplet sphere of radius ``R`` in the circle of angular radius ``beta_i``,
    :math:`\cos\beta_i = (R^2 + r_i^2 - a_i^2) / (2 R r_i)`; the contact angle there is
    not Young's, the first relaxation brings it to that. Returns ``cos(beta)`` (N,).
    Raises :class:`~omm_colloid.protocol.EngineStop` naming the sphere when one does not meet
    the droplet sphere (``|r_i - R| >= a_i``) or the pair whose circles overlap (the angle
    between their directions below ``beta_i + beta_j``), where no such mesh exists."""
    dirs, r = np.asarray(dirs, float), np.asarray(r, float)
    a = np.broadcast_to(np.asarray(a, float), r.shape)
    out = np.flatnonzero(np.abs(r - R) >= a)
    if out.size:
        i = out[0]
        raise EngineStop(f"start mesh: sphere {i + 1} at {r[i]:.4g} a from the droplet centre "
                         f"does not meet the droplet sphere of radius {R:.4g} a")
    cb = (R * R + r * r - a * a) / (2.0 * R * r)
    beta = np.arccos(np.clip(cb, -1.0, 1.0))
    ang = np.arccos(np.clip(dirs @ dirs.T, -1.0, 1.0))
    np.fill_diagonal(ang, np.inf)
    i, j = np.unravel_index(np.argmin(ang - beta[:, None] - beta[None, :]), ang.shape)
    if ang[i, j] <= beta[i] + beta[j]:
        raise EngineStop(f"start mesh: the contact circles of spheres {min(i, j) + 1} and "
                         f"{max(i, j) + 1} overlap on the droplet sphere of radius {R:.4g} a")
    return cb


def start_mesh_radius(R, r, a, margin=0.02):
    """Radius of the start mesh's droplet sphere for spheres at distances ``r`` (a): ``R``
    (the frame's droplet radius) moved, where needed, into the range where every sphere
    meets it at least ``margin`` (a) deep, ``max(r - a) + margin .. min(r + a) - margin``.
    Below V_c a sphere pushed off a deformed droplet can lie beyond its best-fit sphere (N = 9
    at 150 deg: 1.76 a from the centre, R = 0.75 a); the volume constraint then restores
    the liquid volume in the first relaxation. ``R`` itself when no such range exists
    (:func:`start_contact_circles` then names the sphere out of reach)."""
    lo, hi = float(np.max(r - a)) + margin, float(np.min(r + a)) - margin
    return R if lo > hi else min(max(R, lo), hi)


def _edges(tris):
    """Unique edges and signed facet-edge lists (Evolver numbering from 1)."""
    index = {}
    edges = []
    fe = []
    for t in tris:
        row = []
        for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])):
            key = (min(a, b), max(a, b))
            if key not in index:
                edges.append((a, b))          # stored in its orientation in the first facet
                index[key] = len(edges)
            k = index[key]
            row.append(k if edges[k - 1] == (a, b) else -k)
        fe.append(row)
    return np.asarray(edges, int), fe


def _sphere_integrands(i):
    """Energy and content 1-forms of sphere ``i`` (1-based parameter names), as strings.

    ``wA`` gives the wetted area, ``wV`` the wetted cap's share of the symmetric content
    (see the module docstring).
    """
    cx, cy, cz, qx, qy, qz, a = (f"cx{i}", f"cy{i}", f"cz{i}", f"qx{i}", f"qy{i}", f"qz{i}",
                                 f"ra{i}")
    rx, ry, rz = f"(x-{cx})", f"(y-{cy})", f"(z-{cz})"
    rq = f"({rx}*{qx}+{ry}*{qy}+{rz}*{qz})"
    fac = f"({a}*({a}-{rq})/({rx}^2+{ry}^2+{rz}^2-{rq}^2))"
    qxr = (f"({qy}*{rz}-{qz}*{ry})", f"({qz}*{rx}-{qx}*{rz})", f"({qx}*{ry}-{qy}*{rx})")
    cxr = (f"({cy}*{rz}-{cz}*{ry})", f"({cz}*{rx}-{cx}*{rz})", f"({cx}*{ry}-{cy}*{rx})")
    wA = [f"{fac}*{c}" for c in qxr]
    wE = [f"-cth{i}*{w}" for w in wA]
    wV = [f"(-{c}/6-{a}/3*{w})" for c, w in zip(cxr, wA)]
    return wE, wV


def datafile_text(centres, radii, cos_theta, q, verts, tris, on_line, volume, eps=None, p=None,
                  optimize=False, steric_radii=None):
    """The Surface Evolver datafile of a droplet carrying rigid spheres.

    Parameters
    ----------
    centres : (N, 3) array
        Sphere centres (a); sphere 1's is held fixed, the others are optimising parameters.
    radii, cos_theta : (N,) arrays
        Sphere radii (a) and cosines of the contact angles (through the liquid).
    q : (N, 3) array
        Unit vectors pointing into each wetted cap (reference poles of the area 1-form).
    verts, tris, on_line
        Mesh from :func:`contact_mesh`.
    volume : float
        Target liquid volume (a^3).
    eps, p : float, optional
        Excluded-volume amplitude (gamma_D a^2) and steepness of a ``repulsion`` quantity in the
        datafile; None (default): no repulsion (:class:`Backend` passes its ``eps``, ``p``).
    optimize : bool
        Declare the centres of spheres 2..N ``optimizing_parameter`` (Evolver minimises over
        them with finite-difference gradients, 2 energy evaluations per parameter and
        iteration; :class:`Backend` does).
    steric_radii : (N,) array, optional
        Radii whose sums are the repulsion's contact distances ``d0`` (default ``radii``;
        larger with the ``steric_shell`` option, the liquid wetting ``radii``).
    """
    n = len(radii)
    touch = radii if steric_radii is None else steric_radii
    L = ["// omm-colloid: droplet with rigid spheres (Young's law), written by evolver.py",
         "symmetric_content", ""]
    for i in range(1, n + 1):
        c = centres[i - 1]
        kind = "parameter" if (i == 1 or not optimize) else "optimizing_parameter"
        for k, ax in enumerate("xyz"):
            L.append(f"{kind} c{ax}{i} = {c[k]:.17g}")
        for k, ax in enumerate("xyz"):
            L.append(f"parameter q{ax}{i} = {q[i - 1][k]:.17g}")
        L.append(f"parameter ra{i} = {radii[i - 1]:.17g}")
        L.append(f"parameter cth{i} = {cos_theta[i - 1]:.17g}")
    L.append("")
    terms = [] if eps is None else [""]
    if eps is not None:
        L += [f"parameter eps_rep = {eps:.17g}", f"parameter p_rep = {p:.17g}", ""]
    for i in range(1, n + 1 if eps is not None else 0):
        for j in range(i + 1, n + 1):
            d0 = touch[i - 1] + touch[j - 1]
            terms.append(f"exp(p_rep*(1-sqrt((cx{i}-cx{j})^2+(cy{i}-cy{j})^2+(cz{i}-cz{j})^2)"
                         f"/{d0:.17g}))")
    if eps is not None:
        L.append("quantity repulsion energy method vertex_scalar_integral")
        L.append("scalar_integrand: eps_rep*(" + (" + ".join(terms[1:]) or "0") + ")")
        L.append("")
    for i in range(1, n + 1):
        wE, wV = _sphere_integrands(i)
        L.append(f"constraint {i}")
        L.append(f"formula: (x-cx{i})^2+(y-cy{i})^2+(z-cz{i})^2 = ra{i}^2")
        L.append("energy:")
        L += [f"e{k + 1}: {w}" for k, w in enumerate(wE)]
        L.append("content:")
        L += [f"c{k + 1}: {w}" for k, w in enumerate(wV)]
        L.append("")
    edges, fe = _edges(tris)
    count = {}
    for row in fe:
        for k in row:
            count[abs(k)] = count.get(abs(k), 0) + 1
    L.append("vertices")
    off = 1
    if eps is not None:
        L.append(f"1 {1e3:.1f} 0 0 fixed repulsion")   # isolated carrier of U_R
        off = 2
    for k, (x, lab) in enumerate(zip(verts, on_line)):
        con = f" constraint {lab + 1}" if lab >= 0 else ""
        L.append(f"{k + off} {x[0]:.17g} {x[1]:.17g} {x[2]:.17g}{con}")
    L += ["", "edges"]
    for k, (a, b) in enumerate(edges):
        con = ""
        if on_line[a] >= 0 and on_line[a] == on_line[b] and count[k + 1] == 1:
            con = f" constraint {on_line[a] + 1}"
        L.append(f"{k + 1} {a + off} {b + off}{con}")
    L += ["", "faces"]
    for k, row in enumerate(fe):
        L.append(f"{k + 1} " + " ".join(str(x) for x in row))
    L += ["", "bodies", "1 " + " ".join(str(k + 1) for k in range(len(fe)))
          + f" volume {volume:.17g}", ""]
    return "\n".join(L)


def _shift_commands(i, dv):
    """Evolver commands translating sphere ``i`` (1-based) by ``dv`` (3,; a), its contact-line
    vertices with it; the nonzero components only (numbers in parentheses: Evolver reads
    "x - -0.1" as a syntax error)."""
    moves = [(ax, x) for ax, x in zip("xyz", dv) if x]
    return "; ".join([f"c{ax}{i} := c{ax}{i} + ({x:.17g})" for ax, x in moves]
                     + [f"foreach vertex ommv where on_constraint {i} do {{ "
                        + "; ".join(f"ommv.{ax} := ommv.{ax} + ({x:.17g})" for ax, x in moves)
                        + " }"])


def _fix_commands(n):
    """Evolver commands that fix / release the optimised centres of spheres 2..n (sphere 1
    is the fixed gauge)."""
    names = [f"c{ax}{i}" for i in range(2, n + 1) for ax in "xyz"]
    return ("; ".join(f"fix {p}" for p in names) or "recalc",
            "; ".join(f"unfix {p}" for p in names) or "recalc")


def centred_poles(centres, poles, sphere, points, margin=0.0):
    """Each sphere's reference pole (the ``q`` of its line integrals) moved to the centre of
    its contact line where it is off that centre by more than ``margin`` times the line's
    angular radius; returns ``(poles, moved)`` ((N, 3) unit vectors, (N,) bool).

    ``centres`` (N, 3; a), ``poles`` (N, 3) unit vectors, ``points`` (M, 3; a) the line
    vertices with ``sphere`` (M,) their 0-based sphere index; the line's centre and angular
    radius are :func:`pole_offsets`'. A sphere with fewer than 3 line vertices keeps its pole.

    Why: the line integrals are taken along the line's chords, which lie inside the sphere by
    ``eps`` ~ a (2 pi rho / n)^2 / 8; there the integrand's factor ``(a - r.q) / (|r|^2 -
    (r.q)^2)`` is off by ``eps / (a phi^2)``, ``phi`` the angle from the pole, which is small
    (2 % at 16 points) for a pole at the centre and unbounded for a chord that passes the pole.
    A small cap whose pole it left (150 deg, lines of ~6 deg) gives an energy error the
    relaxation runs into (session 25: N = 4 at 150 deg, poles 3-4.6 deg off the centres of
    6 deg lines, U 5e-4 to 1.1e-3 below its value with centred poles; one round later the
    lines of two spheres shrank to 1.7 and 3.6 deg around points beside their poles and the
    surface folded, U falling from 2.36 to 1.20). A pole inside the cap gives the same cap
    area in the continuum limit, so moving it changes U only by that discretisation error."""
    poles = np.array(poles, float)
    m, radius, off = pole_offsets(centres, poles, sphere, points)
    moved = np.isfinite(radius) & (off > margin * radius)
    poles[moved] = m[moved]
    return poles, moved


def pole_offsets(centres, poles, sphere, points):
    """Each sphere's contact-line centre (unit vector from the sphere centre), the line's
    angular radius and the pole's angle from that centre (radians): ``(m (N, 3), radius (N,),
    off (N,))``, nan for a sphere with fewer than 3 line vertices (arguments as
    :func:`centred_poles`).

    The centre is the axis of the line's vertex directions turned to the side of the current
    pole, i.e. of the wetted cap (the poles start inside it and only ever move to this
    centre): the directions' mean where its length, the cosine of the angular radius, is at
    least 0.5 (caps below 60 or above 120 deg), else the normal of their least-squares plane
    (a cap near a hemisphere, where the mean is short and noisy). The radius is the smallest
    angle between the vertices and the centre, above 90 deg for a cap larger than a
    hemisphere. Session 25 took the mean as it stands, which points to the dry side of a
    large cap: at 30 deg that moved every pole out of its cap at the first step."""
    centres, poles = np.asarray(centres, float), np.asarray(poles, float)
    sphere, points = np.asarray(sphere, int), np.asarray(points, float)
    n = len(centres)
    m, radius, off = np.full((n, 3), np.nan), np.full(n, np.nan), np.full(n, np.nan)
    for i in range(n):
        d = points[sphere == i] - centres[i]
        if len(d) < 3:
            continue
        d /= np.linalg.norm(d, axis=1)[:, None]
        mean = d.mean(0)
        length = np.linalg.norm(mean)
        if length >= 0.5:
            axis = mean / length
        else:
            axis = np.linalg.svd(d - mean)[2][-1]
        m[i] = axis if axis @ poles[i] >= 0.0 else -axis
        radius[i] = np.arccos(np.clip(d @ m[i], -1.0, 1.0)).min()
        off[i] = np.arccos(np.clip(poles[i] @ m[i], -1.0, 1.0))
    return m, radius, off


def penetration(points, centres, radii):
    """How deep ``points`` (M, 3) reach inside the spheres (``centres`` (N, 3), ``radii`` (N,),
    a): ``max_ij (a_j - |p_i - c_j|)`` where positive (some point inside a sphere); a
    negative value means every point is outside. cKDTree pairs within the largest radius,
    so the cost stays O(M + N) for the droplet's free-surface vertices."""
    from scipy.spatial import cKDTree
    radii = np.broadcast_to(np.asarray(radii, float), (len(centres),))
    tree = cKDTree(centres)
    d, j = tree.query(np.asarray(points, float), k=1)
    depth = float(np.max(radii[j] - d))
    # a point can be inside a larger sphere whose centre is not its nearest one
    pairs = cKDTree(points).sparse_distance_matrix(tree, float(radii.max()),
                                                   output_type="ndarray")
    if len(pairs):
        depth = max(depth, float(np.max(radii[pairs["j"]] - pairs["v"])))
    return depth


def contact_forces(pos, radii, eps, p):
    """Magnitudes of the pair forces of ``U_R`` (gamma_D a), ``eps p / d0 exp(p (1 - r/d0))``
    with ``d0 = a_i + a_j``, over all pairs i < j of the centres ``pos`` (N, 3; a)."""
    wall, d0 = _wall_terms(pos, radii, p)[:2]
    return eps * p / d0 * wall


def _wall_terms(pos, radii, p):
    """``(exp(p (1 - r/d0)), d0, i, j, r^2)`` over all pairs i < j of the centres ``pos``
    (N, 3; a), ``d0 = a_i + a_j``: the pair terms of ``U_R`` and the pairs they belong to."""
    from .packing import _all_pairs
    pos = np.asarray(pos, float)
    a = np.broadcast_to(np.asarray(radii, float), (len(pos),))
    i, j, r2 = _all_pairs(pos)
    d0 = a[i] + a[j]
    return np.exp(p * (1.0 - np.sqrt(r2) / d0)), d0, i, j, r2


def repulsion_hessian(pos, radii, eps, p):
    """Hessian (3N, 3N; gamma_D) of ``U_R = eps sum_{i<j} exp(p (1 - r_ij/d0))`` over the
    centres ``pos`` (N, 3; a), ``d0 = a_i + a_j``: for each pair the block
    ``u (p/d0)^2 e e^T - u p/(d0 r) (1 - e e^T)``, ``e`` the unit pair vector."""
    pos = np.asarray(pos, float)
    n = len(pos)
    wall, d0, i, j, r2 = _wall_terms(pos, radii, p)
    r, u = np.sqrt(r2), eps * wall
    e = (pos[i] - pos[j])[:, :, None] * (pos[i] - pos[j])[:, None, :] / r2[:, None, None]
    B = (((p / d0) ** 2 * u)[:, None, None] * e
         - (p / d0 * u / r)[:, None, None] * (np.eye(3) - e))
    H = np.zeros((n, n, 3, 3))
    # each pair adds +B to its two diagonal blocks and -B to its two off-diagonal ones
    np.add.at(H, (i, i), B)
    np.add.at(H, (j, j), B)
    np.add.at(H, (i, j), -B)
    np.add.at(H, (j, i), -B)
    return H.transpose(0, 2, 1, 3).reshape(3 * n, 3 * n)


def _number(text):
    """A number printed by Evolver's ``printf "%g"``. It writes a NaN as ``(NaN)`` (seen: the
    newton scheme with ``p`` = 3000 on a 6-point test mesh), which ``float`` does not read;
    it becomes nan, for the callers' finiteness checks to end the run as a mesh failure."""
    return float(text.replace("(", "").replace(")", ""))


def line_points(session):
    """The contact lines' vertices of the surface in an :class:`EvolverSession`: their
    0-based sphere index (M,) and positions (M, 3; a, Evolver's frame)."""
    lines = session.run('foreach vertex ommv where ommv.v_constraint_list[1] == 1 do '
                        'printf "@L %d %.15g %.15g %.15g\\n", '
                        'ommv.v_constraint_list[2], ommv.x, ommv.y, ommv.z')
    L = [l.split()[1:5] for l in lines if l.startswith("@L")]
    # the constraint number, without the flag Evolver keeps in its top bit
    which = np.array([(int(x[0]) & 0x7FFFFFFF) - 1 for x in L], int)
    return which, np.array(L, dtype=float).reshape(-1, 4)[:, 1:]


def line_radii(sphere, points, n):
    """Radius (a) of each sphere's contact line: the mean distance of its vertices ``points``
    (M, 3; ``sphere`` (M,) their 0-based sphere index) from their centroid; 0 for a sphere
    with no line vertex. A circle of radius rho gives rho exactly."""
    sphere = np.asarray(sphere, int)
    points = np.asarray(points, float)
    count = np.bincount(sphere, minlength=n).astype(float)
    centroid = np.stack([np.bincount(sphere, points[:, k], n) for k in range(3)], axis=1)
    centroid /= np.maximum(count, 1.0)[:, None]
    dist = np.linalg.norm(points - centroid[sphere], axis=1)
    return np.bincount(sphere, dist, n) / np.maximum(count, 1.0)


def detached(radii, limit, before=None):
    """The end message when some sphere's contact line (``radii``, a, from :func:`line_radii`)
    is below ``limit``: the liquid let go of it; else None. ``before``: the radii of the step
    before, quoted in the message."""
    radii = np.asarray(radii, float)
    k = int(np.argmin(radii))
    if radii[k] >= limit:
        return None
    was = "" if before is None else f" from {before[k]:.4f}"
    return (f"the liquid let go of sphere {k + 1}: its contact line shrank{was} to "
            f"{radii[k]:.4f} a (below detach_radius {limit:g} a)")


def snapped(radii, before, fraction):
    """The end message when one sphere's contact line (``radii``, a) fell below ``fraction``
    of its radius in ``before`` (the step before) while every other line kept at least
    ``1 - fraction`` of its own: the liquid snapped off that sphere; else None (also when
    ``before`` is None or ``fraction`` is 0)."""
    if before is None or not fraction:
        return None
    ratio = np.asarray(radii, float) / np.asarray(before, float)
    k = int(np.argmin(ratio))
    if ratio[k] >= fraction or np.any(np.delete(ratio, k) < 1.0 - fraction):
        return None
    return (f"the liquid let go of sphere {k + 1}: its contact line shrank from "
            f"{before[k]:.4f} to {radii[k]:.4f} a in one step (below snap_fraction "
            f"{fraction:g} of it; every other line kept {1.0 - fraction:g} of its own)")


def repulsion_energy(pos, radii, eps, p):
    """``U_R = eps sum_{i<j} exp(p (1 - r_ij/d0))`` (gamma_D a^2), ``d0 = a_i + a_j``, over
    the centres ``pos`` (N, 3; a): the datafile's ``repulsion`` quantity."""
    return float(eps * np.sum(_wall_terms(pos, radii, p)[0]))


def folded(energy, free_area, repulsion, wet_radii, cos_theta, rel_tol=1e-3):
    """The mesh-failure message when the surface's wetting energy is one no real wetting
    gives, else None.

    ``energy - free_area - repulsion`` is ``W = -sum_i cos(theta_i) |DP_i|`` (module
    docstring), and each wetted area lies in ``[0, 4 pi a_i^2]`` (``wet_radii`` a_i, a), so
    ``-sum_{cos > 0} cos 4 pi a^2 <= W <= sum_{cos < 0} |cos| 4 pi a^2``, up to
    ``rel_tol`` of ``sum |cos| 4 pi a^2``. A contact line that turns inside out (a folded
    surface) gives its cap's area with the wrong sign and breaks the bound: N = 4 at 150 deg,
    seed 1, whose first step ended with U = -6.94 on a free area of 0.027 a^2, where W is at
    least 0 at 150 deg (session 23; 0.01-1.18 in every sound stored frame, sessions 22-24:
    runs/evolver_fold_check.py). At 90 deg W is 0
    whatever the surface, and the test says nothing."""
    caps = -np.asarray(cos_theta, float) * 4.0 * math.pi * np.asarray(wet_radii, float) ** 2
    lo, hi = float(np.sum(np.minimum(caps, 0.0))), float(np.sum(np.maximum(caps, 0.0)))
    tol = rel_tol * float(np.sum(np.abs(caps))) + 1e-6 * (1.0 + abs(energy) + repulsion)
    w = energy - free_area - repulsion
    if not math.isfinite(w) or lo - tol <= w <= hi + tol:   # (nan: the finiteness checks')
        return None
    return (f"Surface Evolver mesh failure: the wetting energy -sum cos(theta) |DP| is "
            f"{w:.4g} gamma_D a^2, outside [{lo:.4g}, {hi:.4g}] that wetted areas between 0 "
            f"and the whole sphere allow (U = {energy:.4g}, free area {free_area:.4g} a^2): "
            f"a contact line turned inside out, the surface folded")


#: a pole is moved to its line's centre (at each volume step, and in each round of the
#: reduced scheme) once it is off that centre by this fraction of the line's angular radius
#: (:func:`centred_poles`)
POLE_MARGIN = 0.25

EVOLVER_OFF_BEFORE = {"snap_fraction": 0.0}
"""Options added after runs were stored, with the value that reproduces such a run: a
resumed run whose final.json lacks the key gets this value, not today's default."""


def area_jump(before, after, limit):
    """The mesh-failure message when the free area changed by more than the fraction ``limit``
    in one volume step (``before`` nan: the first step), else None."""
    if math.isfinite(before) and abs(after - before) > limit * before:
        return (f"Surface Evolver mesh failure: the free area went from {before:.4g} to "
                f"{after:.4g} a^2 in one volume step")
    return None


def _parent_death_signal():
    """A function for ``Popen(preexec_fn=)`` that makes the child (Evolver, before exec) get
    SIGKILL when the process that started it dies, also by a signal that skips Python's exit
    handlers (SIGTERM, SIGKILL: a killed script or Dask worker); None off Linux, where the
    finalizer of :class:`EvolverSession` still covers a normal exit. ``prctl`` is looked up
    here, in the parent: the child only calls it (no loading after a fork of a threaded
    process). Linux sends the signal when the starting thread exits: a session lives inside
    one drying, in one thread."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    import signal
    kill = int(signal.SIGKILL)
    return lambda: prctl(1, kill)   # PR_SET_PDEATHSIG


def _kill(proc):
    if proc.poll() is None:
        proc.kill()
        proc.wait()


class EvolverSession:
    """A running Surface Evolver process fed through a pipe.

    :meth:`run` sends commands and returns their printed output (up to a sentinel line);
    ``history`` keeps the last commands (``> ...``) and output lines, for a failure's log.
    ``timeout`` (seconds, None: none) bounds each :meth:`run`: Evolver still busy then is
    killed and the call raises :class:`~omm_colloid.protocol.EngineStop` (a command that
    never ends, e.g. a ``while`` loop in ``mesh_upkeep``, had hung the run for ever).
    """

    def __init__(self, datafile, binary=None, workdir=None, timeout=None):
        self.binary = find_evolver(binary)
        self.history = collections.deque(maxlen=400)
        self.timeout = timeout
        datafile = os.path.abspath(datafile)   # Evolver runs in workdir
        self.datafile = datafile
        self.proc = subprocess.Popen([self.binary, "-x", datafile], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, bufsize=1, cwd=workdir,
                                     preexec_fn=_parent_death_signal(),
                                     start_new_session=True)
        # its own session: a signal to the whole process group (Ctrl-C in a terminal,
        # `timeout`, `kill -- -PGID`) reaches only Python, which finishes the step and dumps
        # the surface (an interrupted run's checkpoint) before it closes this session;
        # an Evolver left behind spins on its closed stdin (orphans of crashed scripts were
        # found at 40-100 % of a core): kill it when this session is collected or Python
        # exits, and, on Linux, when Python is killed (_parent_death_signal; session 27 found
        # three orphans of SIGTERM'd scripts at 50-74 % of a core each)
        self._reaper = weakref.finalize(self, _kill, self.proc)
        self._timed_out = False
        self.run("", LOAD_TIMEOUT_S)  # wait until the datafile is loaded

    def run(self, commands, timeout=None):
        """Send ``commands`` (Evolver command language); return their output lines. After
        ``timeout`` seconds (default: the session's ``timeout``) Evolver is killed and
        EngineStop names the command."""
        import threading
        head = commands.split("\n")[0][:60] or "loading the datafile"
        self.history.append("> " + commands)
        if self.proc.poll() is not None:   # (dead before: the same line as dying on it, which
            raise self._exited(head, [])   # a kill's timing had decided between)
        timeout = self.timeout if timeout is None else timeout
        timer, lock, done = None, threading.Lock(), []

        def give_up():
            with lock:   # (not once the answer is in: the process is sound)
                if not done:
                    self._timed_out = True
                    _kill(self.proc)
        if timeout is not None:
            timer = threading.Timer(timeout, give_up)
            timer.daemon = True
            timer.start()
        out = []
        try:
            try:
                self.proc.stdin.write(_block_lines(commands) + f'\nprint "{_MARK}"\n')
                self.proc.stdin.flush()
            except OSError:   # (gone while the write waited: read the end below)
                pass
            while True:
                line = self.proc.stdout.readline()
                if not line:
                    break
                self.history.append(line.rstrip("\n"))
                if _MARK in line and "print" not in line:
                    return [l.replace("Enter command:", "").replace("more>", "").strip()
                            for l in out]
                out.append(line)
        finally:
            with lock:
                done.append(True)
            if timer is not None:
                timer.cancel()
        self.proc.wait()
        if self._timed_out and not commands:
            raise EngineStop(f"Surface Evolver did not load {self.datafile} in "
                             f"{timeout:g} s: it waits for more of it (cut or "
                             "damaged, e.g. inside a { ... } block)")
        if self._timed_out:
            raise EngineStop(f"Surface Evolver did not finish a command in {timeout:g} s "
                             f"(on: {head}): stopped as hung (Evolver option "
                             "command_timeout)")
        raise self._exited(head, out)

    def _exited(self, head, out):
        """The EngineStop of an Evolver that died on the command ``head`` (its last lines
        ``out``)."""
        return EngineStop(f"Surface Evolver exited unexpectedly (code {self.proc.returncode}, "
                          f"on: {head}):\n" + "".join(out[-20:]))

    def values(self, expr_list):
        """Evaluate a list of Evolver expressions; returns floats."""
        fmt = " ".join(["%.17g"] * len(expr_list))
        lines = self.run(f'printf "@V {fmt}\\n", ' + ", ".join(expr_list))
        for l in lines:
            if l.startswith("@V"):
                return [_number(x) for x in l.split()[1:]]
        raise EngineStop("no value from Surface Evolver: " + " | ".join(lines[-5:]))

    def close(self):
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write("quit\nq\n")
                self.proc.stdin.flush()
                self.proc.wait(timeout=5)
            except Exception:
                self.proc.kill()
                self.proc.wait()


class Backend:
    r"""Relaxation backend driving Surface Evolver (interface of ``protocol.OpenMMBackend``).

    ``set_positions(pos)`` places the sphere centres (a, droplet centre at the origin);
    ``set_droplet(state)`` sets the target liquid volume :math:`V = V(R)` of the
    :class:`~omm_colloid.geometry.DropletState` (the exact inverse of the protocol's
    ``radius_from_volume``; the first call writes the datafile: a spherical droplet of radius
    ``R`` with a circular contact line at Young's angle around every sphere, or, for a start
    below V_c, around the spheres where they are: ``_start``) and points the
    area 1-forms' poles :math:`q_i` inward; ``relax()`` minimises
    :math:`U = |D| - \sum_i \cos\theta_i |DP_i| + U_R` over the surface and the centres of
    spheres 2..N (Evolver ``optimizing_parameter`` s) and returns
    ``(positions (N, 3) in a about the droplet's best-fit centre, U in gamma_D a^2, nan)``:
    Evolver's parameter gradients are finite differences before the volume projection, so
    no constrained force is available; convergence is judged on the energy.

    Schemes (option ``scheme``), each repeated until one round lowers U by less than
    ``etol``. Evolver switches conjugate gradients off while any parameter optimises, and
    every gradient iteration with optimised centres costs 2 energy evaluations per parameter
    (finite differences: 80 % of an iteration at N = 4), so the surface, the slow part, is
    relaxed with the centres fixed:

    * ``"newton"`` (the default until session 11): a round is ``surface_iters``
      conjugate-gradient iterations of the surface with the centres fixed, the mesh upkeep
      ``mesh_upkeep`` (``u`` equiangulation, ``V`` vertex averaging: the mesh then lets a
      sphere slide along the droplet) with 5 more iterations, then one ``hessian_seek``
      (Newton step with line search in the vertices' normal motions and the centres
      together); with
      ``newton_tol`` > 0 a round whose Newton step alone gains less than that also ends the
      step (off by default: it moved N = 4's critical volume, README). Optionally
      (``saddle_iters``, off by default) each round after the critical volume ends with
      gradient iterations of the surface and the centres together: the Hessian is
      indefinite (Evolver reports index 4-5 at every step of N = 5, the gauge rotations
      among them) and ``hessian_seek`` hardly moves the centres off a saddle; N = 5's
      square pyramid (a critical packing with a rattler, M = 9.57) stayed from V = 1.1 to
      0.43 a^3, where the mesh failed, and with 10 gradient iterations per round it broke
      into the triangular bipyramid (M = 9.32, 9 contacts) within 55 rounds at V = 0.435.
    * ``"reduced"`` (session 10; the default since session 11, where it did as well or
      better on every case both schemes ran: N = 5, 6 at 90 deg the bipyramid and the
      octahedron instead of packings 0.2 % and 14.5 % off, N = 4 at 150 deg no crumpled
      mesh; README): Evolver never optimises the centres during the rounds,
      so no finite-difference parameter Hessian is built in them. Each round: the surface
      relaxed with the centres fixed (CG, mesh upkeep, Evolver's Newton step of the surface
      alone); the reduced gradient ``G = dU/dc - p dV/dc`` over the centres of spheres 2..N
      by central differences (``reduced_h``; each sphere moved with its contact line; ``p``
      the droplet pressure, the volume constraint's multiplier, so that ``G`` is the
      derivative of the energy minimised over the surface); then the step ``-K^-1 G``,
      ``K`` = :func:`repulsion_hessian` plus a BFGS estimate of the capillary part (kept
      across steps, started at ``2 pi gamma_D`` and again after a step that ended at its
      round limit, eigenvalues floored at a tenth of that),
      each sphere's move capped at ``max_move``. Each round first moves any sphere's
      reference pole that drifted off its contact line's centre back to it
      (:func:`centred_poles`, ``POLE_MARGIN``). Every round's surface gets the fold test
      (:func:`folded`): a fold ends the step there as a mesh failure, for ``retry_splits``
      and ``fallback_newton`` to redo, whose undo restores the BFGS estimate of the step
      before. The rounds end when ``max |G|`` <
      ``reduced_gtol`` and a round changed U by < ``etol``; then the centres are freed and
      Evolver's joint Newton step (``hessian_seek``) is repeated until it gains < ``etol``
      (at most ``polish`` times): the reduced rounds make the large moves, the exact
      Hessian converges the soft tangential modes that BFGS converges slowly (without the
      polish, N = 9 stopped 4e-5 higher in energy than the newton scheme). N = 4 at 90 deg,
      the whole drying: the same tetrahedron (M = 5.99342 against 5.99330), 400 s against
      545 s side by side; N = 9 at 90 deg (shell 0.05), the first 6 steps: 81 s against
      178 s (README).
    * ``"split"``: the same with ``sphere_iters`` gradient iterations instead of the Newton
      step. Below contact it stalls (1 % volume step from a state at V = 0.69 a^3,
      N = 4: U stops at 2.2268 where ``hessian_seek`` goes on to 2.181).
    * ``"joint"``: blocks of ``block`` gradient iterations of surface and centres together
      (the engine's first scheme; about 5 times slower per volume step at N = 4).
    """

    #: the full surface energy, not the linear law: its cos(beta) end test does not apply
    linear_law = False

    def __init__(self, colloids, settings, options=None):
        from .system import make_topology
        given = {**getattr(settings, "engine_options", {}), **(options or {})}
        self.opt = {**EVOLVER_DEFAULTS, **check_options(given)}
        self.options = dict(self.opt)   # as given, for final.json (and so for --resume)
        from .protocol import length_scale
        L = self.length = length_scale(colloids)
        for key, power in SCALED_OPTIONS.items():   # (the run's: SCALED_OPTIONS)
            if self.opt[key] is not None:
                self.opt[key] = self.opt[key] * L ** power
        self.critical_steps = self.opt["critical_steps"]
        self.end_volume_ratio = self.opt["end_volume_ratio"]
        self.end_closed_contacts = self.opt["end_closed_contacts"]
        self.end_rigid = self.opt["end_rigid"]
        self.max_dv = self.opt["max_dv"]
        self.max_steps = self.opt["max_steps"]
        self.start_coverage = self.opt["start_coverage"]
        # saddle kicks off by default: a kick drags the contact lines through the mesh
        self.kicks = self.opt["kick"] or False
        self.past_critical = False   # latched by is_critical: the rounds gain saddle_iters
        self._loaded = 0             # volume steps in a row with a loaded contact (is_critical)
        self._round = self._round_commands(colloids.n)
        self.binary = find_evolver(self.opt.get("binary"))
        self.colloids = colloids
        self.settings = settings
        self.topology = make_topology(colloids.n)
        self.a = colloids.a
        shell = float(self.opt["steric_shell"])   # in [0, 0.5): check_options
        self.a_wet = self.a * (1.0 - shell)   # the wetted core (Young's angle acts here)
        self.th = colloids.theta_deg
        self.cth = np.cos(np.deg2rad(self.th))
        self.centres = None
        self.offset = np.zeros(3)
        self.session = None
        self.state = None
        self.workdir = None          # the datafile's folder, made when Evolver first starts
        self.n_iterations = 0
        self.total_iterations = 0
        self.unconverged_steps = 0
        self.rounds = []
        self.fits = []
        self.converged = False
        self.surface_area = float("nan")
        self.fit_radius = float("nan")
        self.fit_residual = float("nan")
        self.penetration = float("nan")   # deepest free-surface vertex inside a sphere (a)
        self.line_radii = None       # contact-line radius of each sphere (a), last step
        self.line_radius_min = []    # the smallest of them, per step (final.json)
        self.wall_evolver = 0.0
        self.split_steps = 0         # failed steps redone in halves (retry_splits)
        self.fallback_steps = 0      # reduced steps redone with the newton scheme
        self._fresh = False          # the surface is the start mesh again: settle it first
        self.restarts = 0            # ... of them after Evolver itself died (a new process)
        self.polish_steps = []       # reduced scheme: joint Newton steps per volume step
        self._bfgs = None            # reduced scheme: BFGS estimate of the capillary Hessian
        self._poles = None           # the spheres' reference poles q (unit vectors)
        self._undo = None            # what set_droplet saved to undo the step (retry_splits)
        self._dumps = 0              # ... how many such dumps (they alternate between 2 files)
        self._pending = None         # an EngineStop of set_droplet after that dump, for relax
        self._proto_state = None     # the last DropletState the protocol (or a split) set

    # -- interface -------------------------------------------------------------------------
    def set_positions(self, pos):
        """Place the centres (a, about the droplet centre). Once Evolver runs (the protocol
        then calls this only for saddle kicks) the spheres move to the directions of ``pos``
        at their present radial distances, which the volume-step predictor has set."""
        new = np.asarray(pos, float)
        if self.session is not None:
            r = np.linalg.norm(self.centres - self.offset, axis=1)
            new = new / np.linalg.norm(new, axis=1)[:, None] * r[:, None] + self.offset
            self._move(new - self.centres)
        else:
            new = new + self.offset
        self.centres = new

    def set_droplet(self, state):
        self._pending = None
        if self.session is not None and self.opt["retry_splits"]:
            # two dump files in turn: the one before the previous step survives this dump
            self._dumps += 1
            path = os.path.join(self.workdir, f"before_step_{self._dumps % 2}.fe")
            before = self._undo
            self._undo = self._undo_record(path, self._proto_state)
            try:
                self.session.run(f'dump "{path}"')
            except EngineStop as e:
                # Evolver died in the dump (as session 11 read N = 9's death at step 214; the
                # one death logged since was a long line, see LINE_LIMIT): the last step's
                # surface is lost, so relax() goes back to the dump before that step and
                # redoes both steps
                if before is None or before["proto"] is None:
                    raise
                self._undo, self._proto_state, self._pending = before, state, e
                return
        self._proto_state = state
        fresh = self.session is None
        try:
            self._set_droplet(state)
        except EngineStop as e:
            if self._undo is None:
                raise
            self._pending = e    # Evolver died after the dump: relax() redoes the step
        if fresh and self.opt["retry_splits"] and self.opt["fallback_newton"]:
            # the start mesh, for fallback_newton's redo of the first step (no halves: there
            # is no step before it)
            path = os.path.join(self.workdir, "before_step_start.fe")
            self.session.run(f'dump "{path}"')
            self._undo = self._undo_record(path, None)

    def _undo_record(self, path, proto):
        """What :meth:`_restore` needs to go back to now: the dump at ``path`` (written by the
        caller), the protocol state of the step before (``proto``) and the bookkeeping."""
        return {"path": path, "proto": proto, "state": self.state,
                "centres": self.centres.copy(), "offset": self.offset.copy(),
                "area": self.surface_area, "lines": self.line_radii,
                "bfgs": None if self._bfgs is None else self._bfgs.copy()}

    def _wet_state(self, state):
        """``(liquid volume, droplet state)`` of the protocol's ``state``: the same volume
        about the wetted cores (``steric_shell``), a slightly smaller droplet."""
        from .geometry import DropletState, liquid_volume, radius_from_volume
        volume = liquid_volume(state.R, self.a, self.th)   # the protocol's volume
        if np.any(self.a_wet != self.a):
            R = radius_from_volume(volume, self.a_wet, self.th, state.R)
            if R is None:   # (a volume too small to tell from none: geometry)
                raise EngineStop(f"no droplet of volume {volume:.3g} a^3 about the "
                                 "wetted cores (the liquid is gone)")
            state = DropletState(R, self.a_wet, self.th)
        return volume, state

    def _set_droplet(self, state):
        from .geometry import contact_line_clearance
        self.volume, state = self._wet_state(state)
        self.clearance = float(np.min(contact_line_clearance(state.R, self.a_wet, self.th,
                                                             self.a)))
        if self.state is None:
            self.clearance_start = self.clearance
        old, self.state = self.state, state
        if self.session is None:
            self._start(state)
        else:
            if self.opt["predict"] and old is not None and old.R != state.R:
                self._predict(old, state)
            self.session.run(f"set body[1] target {self.volume:.17g}")
        # each pole towards the droplet's fitted centre, or at its contact line's centre
        # where that direction is off the line's centre by more than POLE_MARGIN of the
        # line's radius (since session 25: 3-4 deg off 6 deg lines in a squeezed droplet)
        q = -(self.centres - self.offset)
        self._poles = q / np.linalg.norm(q, axis=1)[:, None]
        self._recentre_poles(POLE_MARGIN, always=True)

    def _recentre_poles(self, margin, always=False, centres=None):
        """Move the poles that are off their lines' centres by more than ``margin`` times
        the lines' radii there (:func:`centred_poles`; all of them with ``always``);
        True if any moved. ``centres``: the sphere centres if the caller has them (else
        read from Evolver)."""
        which, points = line_points(self.session)
        if centres is None:
            centres = self._read_centres()
        q, moved = centred_poles(centres, self._poles, which, points, margin)
        if not (always or moved.any()):
            return False
        self._poles = q
        cmd = []
        for i, v in enumerate(q, start=1):
            cmd += [f"qx{i} := {v[0]:.17g}", f"qy{i} := {v[1]:.17g}", f"qz{i} := {v[2]:.17g}"]
        self.session.run("; ".join(cmd) + "; recalc")
        return bool(moved.any())

    def relax(self):
        """Relax the step (:meth:`_relax_or_split`); with ``fallback_newton``, a reduced step
        that fails even so, or in which the liquid lets go of a sphere before the packing has
        jammed (which ends the run "failed"), is undone (to a copy of the dump taken before
        it) and redone with the newton scheme, once."""
        depth, o = self.opt["retry_splits"], self.opt
        u = self._undo
        if not (o["fallback_newton"] and o["scheme"] == "reduced" and depth
                and u is not None and self._pending is None):
            return self._relax_or_split(depth)
        saved = dict(u, path=os.path.join(self.workdir, "before_step_fallback.fe"))
        shutil.copyfile(u["path"], saved["path"])
        target = self._proto_state
        try:
            return self._relax_or_split(depth)
        except EngineStop as e:
            first = e
        except EngineEnd as e:   # a letting-go before the jam ends the run "failed" anyway
            if self.past_critical:
                raise
            first = e
        self._restore(saved)
        self._fresh = saved["proto"] is None       # the first step: the start mesh again
        self.fallback_steps += 1
        o["scheme"] = "newton"
        try:
            self.set_droplet(target)
            return self._relax_or_split(depth)
        except EngineStop as e:
            raise EngineStop(f"{first}; redone with the newton scheme: {e}") from None
        finally:
            o["scheme"] = "reduced"

    def _relax_or_split(self, depth):
        """:meth:`_relax`; if it fails and ``depth`` > 0, undo the step (reload the dump of
        :meth:`set_droplet`) and go to the same droplet in two half steps in R, each allowed
        ``depth - 1`` further splits."""
        try:
            if self._pending is not None:
                e, self._pending = self._pending, None
                raise e
            return self._relax()
        except EngineStop:
            u = self._undo
            if depth <= 0 or u is None or u["proto"] is None:
                raise
        from .geometry import DropletState
        target = self._proto_state
        self._restore(u)
        self.split_steps += 1
        mid = DropletState(0.5 * (u["proto"].R + target.R), self.a, self.th)
        self.set_droplet(mid)
        self._relax_or_split(depth - 1)
        self.set_droplet(target)
        return self._relax_or_split(depth - 1)

    def _restore(self, u):
        """Back to the surface and bookkeeping of the undo record ``u`` (:meth:`set_droplet`):
        its dump reloaded, or loaded by a new Evolver process if this one died."""
        if self.session.proc.poll() is not None:
            # Evolver itself died (N = 9 at 90 deg, session 11: no message, at 1.1 V_c): a
            # new process on the dump taken before the step, as a resume starts on its dump
            self.session.close()
            try:
                self._open_session(lambda path: shutil.copyfile(u["path"], path))
            except EngineStop as e:
                raise EngineStop(f"retry_splits: a new Surface Evolver process died on the "
                                 f"dump before the step: {e}") from None
            self.restarts += 1
        else:
            self.session.run(f'replace_load "{u["path"]}"')
            self.session.run("conj_grad off")
        self.state, self.centres, self.offset = u["state"], u["centres"], u["offset"]
        self.surface_area, self._proto_state, self._undo = u["area"], u["proto"], None
        self.line_radii = u["lines"]
        # the curvature estimate too: rounds on a surface that then failed (folded) fill it
        # with nonsense (eigenvalues of 1e4-1e8 against k0 = 2 pi, session 25)
        self._bfgs = None if u.get("bfgs") is None else u["bfgs"].copy()

    def _relax(self):
        if self.opt["scheme"] == "reduced":
            return self._relax_reduced()
        o = self.opt
        t0 = time.time()
        cmd, last, limit, per_round = self._round
        e_old = self.session.values(["total_energy"])[0]
        e_old = self._settle_if_fresh(e_old)
        if self.past_critical and o["scheme"] == "newton" and o["saddle_iters"]:
            last = f"{last}; g {o['saddle_iters']}"
            per_round += o["saddle_iters"]
        last_tol = o["newton_tol"] if o["scheme"] == "newton" else 0
        if not last_tol:
            cmd, last = "; ".join(c for c in (cmd, last) if c), None
        e, e_old, self.n_rounds, self.converged = self._repeat(cmd, limit, e_old, last,
                                                               last_tol)
        self.last_change = abs(e - e_old)
        return self._end_step(e, per_round, t0)

    def _end_step(self, e, per_round, t0):
        """Count the step's rounds, iterations (``per_round`` each) and Evolver time (since
        ``t0``), then :meth:`_check_step`."""
        self.n_iterations = self.n_rounds * per_round
        self.total_iterations += self.n_iterations
        self.rounds.append(self.n_rounds)
        self.unconverged_steps += not self.converged
        self.wall_evolver += time.time() - t0
        return self._check_step(e)

    def _relax_reduced(self):
        """One volume step of the ``"reduced"`` scheme (class docstring)."""
        o, n = self.opt, self.colloids.n
        t0 = time.time()
        fix, unfix = _fix_commands(n)
        e_old = self.session.values(["total_energy"])[0]
        e_old = self._settle_if_fresh(e_old)
        self.session.run(fix)
        k0 = 2.0 * math.pi
        if getattr(self, "_bfgs", None) is None:
            self._bfgs = k0 * np.eye(3 * (n - 1))
        B = self._bfgs
        G_prev = s_prev = None
        converged = False
        e = e_old
        for k in range(o["max_rounds"]):
            # fixed through the round's surface relaxation, so read once
            centres = self._read_centres()
            if k and self._recentre_poles(POLE_MARGIN, centres=centres):   # lines slide
                e_old = self.session.values(["total_energy"])[0]
            self.session.run(f"conj_grad on; g {o['surface_iters']}; {o['mesh_upkeep']}; g 5; "
                             "hessian_seek; conj_grad off")
            e = self.session.values(["total_energy"])[0]
            if not math.isfinite(e):
                raise EngineStop("Surface Evolver: non-finite energy")
            # each round, not only the step's end: a surface that folded in a round gives
            # the rounds after it gradients of nothing (session 25: N = 4 at 150 deg, a
            # near-planar ring, U fell from 2.36 to -0.69 and the step used all its rounds)
            broken = folded(e, self.session.values(["total_area"])[0],
                            repulsion_energy(centres, self.a, o["eps"], o["p"]),
                            self.a_wet, self.cth)
            if broken:
                self.session.run(unfix)
                raise EngineStop(f"{broken} (in round {k + 1} of the reduced step)")
            G = self.reduced_gradient()
            H_R = repulsion_hessian(centres, self.a, o["eps"], o["p"])[3:, 3:]
            if G_prev is not None:   # BFGS on the capillary part: y less the U_R part
                y = G - G_prev - H_R @ s_prev
                sy = s_prev @ y
                if sy > 1e-12 * (s_prev @ s_prev):
                    Bs = B @ s_prev
                    B += np.outer(y, y) / sy - np.outer(Bs, Bs) / (s_prev @ Bs)
            if np.max(np.abs(G)) < o["reduced_gtol"] and abs(e - e_old) < o["etol"]:
                converged = True
                break
            e_old = e
            K = H_R + B
            w, V = np.linalg.eigh(0.5 * (K + K.T))
            step = -(V @ ((V.T @ G) / np.maximum(w, 0.1 * k0))).reshape(-1, 3)
            longest = np.max(np.linalg.norm(step, axis=1))
            if longest > o["max_move"]:
                step *= o["max_move"] / longest
            # not through the excluded-volume wall, whose Hessian models it only over ~d0/p
            step *= repulsion_step_fraction(centres, np.vstack([np.zeros(3), step]), self.a,
                                            o["p"])
            self._move(np.vstack([np.zeros(3), step]))
            G_prev, s_prev = G, step.ravel()
        self.session.run(unfix)
        self.n_rounds = k + 1
        if o["polish"]:
            e, _, polish, ok = self._repeat("hessian_seek", o["polish"], e)
            converged = converged and ok
            self.polish_steps.append(polish)
        self.converged = converged
        if not converged:
            # the next step starts from 2 pi again: an estimate that left this step at its
            # round limit may be what held it there (a resumed run of session 24, eigenvalues
            # up to 1.2e8 from rounds on folded surfaces: max |G| stayed at 0.25 for 40 rounds)
            self._bfgs = None
        return self._end_step(e, o["surface_iters"] + 5, t0)

    def reduced_gradient(self):
        """``dU/dc - p dV/dc`` (gamma_D a) over the centres of spheres 2..N, flattened, by
        central differences of step ``reduced_h``, each sphere moved with its contact line
        and moved back; ``p`` = the droplet pressure (Evolver's ``body[1].pressure``). At a
        surface relaxed with the centres fixed this is the gradient of the relaxed energy
        (envelope theorem; ``test_reduced_gradient_is_the_relaxed_energy_s_derivative``)."""
        n, h = self.colloids.n, self.opt["reduced_h"]
        cmd = []
        for i in range(2, n + 1):
            for e in np.eye(3):
                for step in (h, -2 * h, h):     # +h, -h, back
                    cmd.append(f"{_shift_commands(i, step * e)}; recalc; "
                               'printf "@G %.17g %.17g\\n", total_energy, body[1].volume')
        out = self.session.run("; ".join(cmd))
        v = np.array([[_number(x) for x in l.split()[1:3]] for l in out if l.startswith("@G")])
        v = v.reshape(-1, 3, 2)
        pressure = self.session.values(["body[1].pressure"])[0]
        return ((v[:, 0, 0] - v[:, 1, 0]) - pressure * (v[:, 0, 1] - v[:, 1, 1])) / (2 * h)

    def _check_step(self, e):
        """After a step's relaxation to energy ``e``: read the centres and the droplet, apply
        the mesh guards and the letting-go test (:meth:`_relax`'s order), and return what
        ``relax()`` returns."""
        o = self.opt
        area_before, lines_before = self.surface_area, self.line_radii
        self.centres = self._read_centres()
        self._fit_droplet()
        self.fits.append((self.fit_radius, self.fit_residual, self.penetration))
        self.line_radius_min.append(float(self.line_radii.min()))
        snap = snapped(self.line_radii, lines_before, o["snap_fraction"])
        if self.penetration > o["max_penetration"]:
            broken = (f"a free-surface vertex {self.penetration:.4f} a inside a sphere")
            if snap:   # the snap is the step's event; the mesh only failed to follow it
                raise EngineEnd(f"{snap}; the mesh did not survive it: {broken}")
            raise EngineStop(f"Surface Evolver mesh failure: {broken}")
        # before the letting-go tests: a folded surface's contact lines mean nothing
        broken = folded(e, self.surface_area,
                        repulsion_energy(self.centres, self.a, o["eps"], o["p"]),
                        self.a_wet, self.cth)
        if broken:
            raise EngineStop(broken)
        gone = detached(self.line_radii, o["detach_radius"], lines_before) or snap
        if gone:
            raise EngineEnd(gone)
        broken = area_jump(area_before, self.surface_area, o["max_area_jump"])
        if broken:
            raise EngineStop(broken)
        return self.centres - self.offset, float(e), float("nan")

    def _settle_if_fresh(self, e_old):
        """:meth:`_settle` (option ``settle``) when the surface is a fresh mesh: the first
        step, or the start mesh reloaded by ``fallback_newton``; returns U."""
        if (not self.rounds or self._fresh) and self.opt["settle"]:
            e_old = self._settle(e_old)
        self._fresh = False
        return e_old

    def _settle(self, e_old):
        """Relax the fresh mesh with the centres fixed (blocks of ``surface_iters`` CG
        iterations, at most ``settle`` in all, until a block lowers U by < ``etol``); returns
        U. The start mesh is far from its relaxed shape, and rounds with a Newton step over
        the centres cost much more than CG iterations of the surface alone: with this,
        the first 6 steps of N = 4 at 30 deg took 32 s instead of 90 s, N = 5 at 90 deg
        15 s instead of 20 s, M within 0.2 % (``runs/evolver_speed.py``, setting
        ``newton-16-settle``)."""
        o = self.opt
        fix, unfix = _fix_commands(self.colloids.n)
        block = max(1, o["surface_iters"])
        self.session.run(f"{fix}; conj_grad on")
        e = self._repeat(f"g {block}", max(1, o["settle"] // block), e_old)[0]
        self.session.run(f"conj_grad off; {unfix}")
        return e

    def _repeat(self, cmd, limit, e_old, last=None, last_tol=0.0, tol=None):
        """Run ``cmd`` (then ``last``, if given) up to ``limit`` times, until one run lowers U
        by < ``tol`` (default: the option ``etol``), or ``last`` alone by < ``last_tol``;
        returns ``(U, U before the last run, runs, converged)``. A non-finite U ends the
        run."""
        e, tol = e_old, self.opt["etol"] if tol is None else tol
        for it in range(limit):
            self.session.run(cmd)
            e = self.session.values(["total_energy"])[0]
            e_mid = e
            if last is not None and math.isfinite(e):
                self.session.run(last)
                e = self.session.values(["total_energy"])[0]
            if not math.isfinite(e):
                raise EngineStop("Surface Evolver: non-finite energy")
            if abs(e - e_old) < tol or (last is not None and abs(e - e_mid) < last_tol):
                return e, e_old, it + 1, True
            e_old = e
        return e, e_old, limit, False

    def _round_commands(self, n):
        """``(commands, last commands, round limit, gradient iterations)`` of one relaxation
        round of the option ``scheme`` for ``n`` spheres (see the class docstring): the surface
        part, then the step that moves the centres; a bad scheme is refused here, before
        Evolver starts."""
        o = self.opt
        if o["scheme"] == "joint":
            return f"g {o['block']}", "", o["max_blocks"], o["block"]
        if o["scheme"] not in ("split", "newton", "reduced"):
            raise ValueError(f"evolver scheme {o['scheme']!r}: not one of "
                             f"{', '.join(SCHEMES)}")
        fix, unfix = _fix_commands(n)
        split = o["scheme"] == "split"
        last = f"g {o['sphere_iters']}" if split else "hessian_seek"
        care = f"{o['mesh_upkeep']}; g 5; " if o["mesh_upkeep"] else ""
        cmd = f"{fix}; conj_grad on; g {o['surface_iters']}; {care}conj_grad off; {unfix}"
        return (cmd, last, o["max_rounds"],
                o["surface_iters"] + (o["sphere_iters"] if split else 1))

    def start_radius(self, pos, R):
        """Protocol hook: begin the drying where the closest pair of spheres is ``start_gap``
        (of d0) from contact (:func:`~omm_colloid.geometry.radius_for_gap`), not at the start
        coverage. Above that radius the spherical droplet with the spheres at Young's angle on
        the random start's directions is an exact equilibrium of the surface energy (no lateral
        capillary force on a sphere), so the steps skipped would only shrink it; the start is
        the same as the OpenMM engine's at that volume (same seed, same directions)."""
        from .geometry import radius_for_gap
        if self.opt["start_gap"] is None:
            return R
        return radius_for_gap(pos, self.opt["start_gap"], self.a, self.th, R)

    def is_critical(self, pos, state):
        """Critical volume: the packing jammed around the droplet, on ``critical_steps``
        volume steps in a row. Default (``critical_force`` None): its contacts can hold every
        sphere against a pull toward the centre, :func:`~omm_colloid.rigidity.jam_residual`
        below :data:`~omm_colloid.rigidity.JAM_TOLERANCE`. This is the OpenMM engine's V_c
        in statics (there: the first volume where the spheres cannot all reach their
        equilibrium distance, i.e. the contacts start to carry the pull), and it does not
        depend on how large the capillary forces are, so it works at 150 deg, where loaded
        contacts carry < 0.003 gamma_D a. Replayed on the frames of every Evolver run of
        sessions 5-10 (``runs/evolver_critical.py``): 0.80-1.14 of the theoretical V_c where
        the packing jammed (N = 4..8, 30, 90, 150 deg; 1.69 for N = 4 with a steric shell);
        the OpenMM runs' frames give 0.98-1.03.
        With ``critical_force`` a number, the earlier test: the largest pair force of the
        excluded volume, :func:`contact_forces`, above it (gamma_D a); it fired at 2-7 V_c
        where the mesh squeezes free contacts (90 deg, N = 6, 8) and never at 150 deg."""
        if self.opt["critical_force"] is None:
            from .rigidity import JAM_TOLERANCE, jam_residual
            loaded = jam_residual(pos, self.a) < JAM_TOLERANCE
        else:
            f = contact_forces(pos, self.a, self.opt["eps"], self.opt["p"])
            loaded = bool(f.size and f.max() > self.opt["critical_force"])
        self._loaded = self._loaded + 1 if loaded else 0
        crit = self._loaded >= self.opt["critical_steps"]
        self.past_critical = self.past_critical or crit
        return crit

    def free_area(self, state):
        """The evolved free-surface area (a^2), for frames.csv."""
        return self.surface_area

    def final_extras(self):
        """``{"evolver": ...}`` for final.json: options, binary, Evolver wall time, mesh size."""
        return {"evolver": {"options": dict(self.options), "binary": self.binary,
                            "wall_evolver_s": self.wall_evolver,
                            "iterations": self.total_iterations,
                            "unconverged_steps": self.unconverged_steps,
                            "split_steps": self.split_steps,
                            "fallback_steps": self.fallback_steps,
                            "evolver_restarts": self.restarts,
                            "polish_steps_per_step": list(self.polish_steps),
                            "rounds_per_step": list(self.rounds),
                            "fit_radius_residual_penetration_per_step":
                                [list(f) for f in self.fits],
                            # the smallest contact-line radius (a) per step (detach_radius)
                            "line_radius_min_per_step": list(self.line_radius_min),
                            "n_vertices_start": getattr(self, "n_vertices", None),
                            # geometry.contact_line_clearance (a), least over the spheres: 0 at
                            # 90 deg, where touching spheres' contact lines meet
                            "line_clearance_start": getattr(self, "clearance_start", None),
                            "line_clearance_last": getattr(self, "clearance", None)}}

    def save_failure(self, out_dir, kind="failure"):
        """After a stop, in ``out_dir``: the surface as Evolver holds it, as a datafile
        ``evolver_<kind>.fe`` (open it with ``evolver evolver_end.fe``, say); when Evolver is
        gone, the last dump taken before a step (``retry_splits``) as
        ``evolver_before_<kind>.fe`` instead; and ``evolver_<kind>.log``, the last commands
        sent and lines printed. ``kind`` is "failure" for a failed run and "end" for one
        completed by the liquid letting go (:class:`~omm_colloid.protocol.EngineEnd`).
        Returns ``{name: path}`` of the files written (names without ``.fe``)."""
        paths = {}
        if self.session is None:
            return paths
        path = os.path.abspath(os.path.join(out_dir, f"evolver_{kind}.fe"))
        try:
            self.session.run(f'dump "{path}"')
            dumped = os.path.exists(path)
        except (EngineStop, OSError):
            dumped = False
            if os.path.exists(path):
                os.unlink(path)               # a dump Evolver died in: not a datafile
        if dumped:
            paths[f"evolver_{kind}"] = path
        elif self._undo is not None and os.path.exists(self._undo["path"]):
            path = os.path.abspath(os.path.join(out_dir, f"evolver_before_{kind}.fe"))
            shutil.copyfile(self._undo["path"], path)
            paths[f"evolver_before_{kind}"] = path
        log = os.path.abspath(os.path.join(out_dir, f"evolver_{kind}.log"))
        with open(log, "w") as fh:
            fh.write("\n".join(self.session.history) + "\n")
        paths[f"evolver_{kind}_log"] = log
        return paths

    #: what save_state writes beside the protocol's checkpoint.json
    checkpoint_files = ("checkpoint_evolver.fe", "checkpoint_evolver.json")

    def save_state(self, out_dir):
        """Protocol hook, after a clean interruption: the relaxed surface of the last frame as
        a datafile (Evolver's ``dump``; the centres and q vectors are its parameters) and this
        backend's bookkeeping as JSON, so that a resumed run goes on from the same surface
        instead of a fresh mesh (a fresh mesh around a jammed packing cuts into the spheres:
        N = 8 at 90 deg, resumed at V = 3.07, stopped at once with a vertex 0.19 a inside
        one). Nothing is written when Evolver is not running."""
        from .output import write_json
        if self.session is None or self.session.proc.poll() is not None:
            return
        fe, js = (os.path.abspath(os.path.join(out_dir, f)) for f in self.checkpoint_files)
        self.session.run(f'dump "{fe}"')
        proto = self._proto_state
        write_json(js, {
            "centres": self.centres.tolist(), "offset": self.offset.tolist(),
            "R": self.state.R, "R_protocol": None if proto is None else proto.R,
            "volume": self.volume, "clearance_start": self.clearance_start,
            "past_critical": self.past_critical, "loaded": self._loaded,
            "surface_area": self.surface_area,
            "line_radii": None if self.line_radii is None else list(self.line_radii),
            "rounds": self.rounds, "fits": [list(f) for f in self.fits],
            "line_radius_min": self.line_radius_min,
            "total_iterations": self.total_iterations,
            "unconverged_steps": self.unconverged_steps, "split_steps": self.split_steps,
            "fallback_steps": self.fallback_steps, "restarts": self.restarts, "wall_evolver": self.wall_evolver,
            "n_vertices": getattr(self, "n_vertices", None),
            "polish_steps": self.polish_steps,
            "bfgs": None if self._bfgs is None else self._bfgs.tolist()})

    def load_state(self, out_dir):
        """Protocol hook, on resume: start Evolver on the surface :meth:`save_state` dumped and
        restore the bookkeeping; returns False (a fresh mesh will be built) when there is none,
        e.g. for a run interrupted inside a step or before this hook existed."""
        import json
        from .geometry import DropletState
        fe, js = (os.path.join(out_dir, f) for f in self.checkpoint_files)
        if not (os.path.exists(fe) and os.path.exists(js)):
            return False
        with open(js) as fh:
            d = json.load(fh)
        self.centres, self.offset = np.asarray(d["centres"]), np.asarray(d["offset"])
        self.state = DropletState(d["R"], self.a_wet, self.th)
        if d["R_protocol"] is not None:
            self._proto_state = DropletState(d["R_protocol"], self.a, self.th)
        self.volume, self.clearance_start = d["volume"], d["clearance_start"]
        self.past_critical, self._loaded = d["past_critical"], d["loaded"]
        self.surface_area = d["surface_area"]
        self.line_radii = None if d["line_radii"] is None else np.asarray(d["line_radii"])
        self.rounds, self.fits = list(d["rounds"]), [tuple(f) for f in d["fits"]]
        self.line_radius_min = list(d["line_radius_min"])
        self.total_iterations = d["total_iterations"]
        self.unconverged_steps = d["unconverged_steps"]
        self.split_steps, self.wall_evolver = d["split_steps"], d["wall_evolver"]
        self.restarts = d.get("restarts", 0)
        self.fallback_steps = d.get("fallback_steps", 0)
        self.n_vertices = d["n_vertices"]
        self.polish_steps = list(d.get("polish_steps", []))
        self._bfgs = None if d.get("bfgs") is None else np.asarray(d["bfgs"])
        self._open_session(lambda path: shutil.copyfile(fe, path))
        return True

    def close(self):
        if self.session is not None:
            self.session.close()
            self.session = None
        if self.workdir is not None:
            self._remove_workdir()
            self.workdir = None

    # -- internals -------------------------------------------------------------------------
    def _start_geometry(self, c, state):
        """``(R, directions, cos_beta, centres)`` of the start mesh for sphere centres ``c``
        (a, about the droplet centre) on the droplet ``state`` (about the wetted cores): its
        sphere's radius, the unit vectors to the spheres, the cosines of its holes' angular
        radii and where the spheres start (:meth:`_start`)."""
        r = np.linalg.norm(c, axis=1)
        e = c / r[:, None]
        if np.max(np.abs(r - state.d)) > self.settings.critical_tol:
            R = start_mesh_radius(state.R, r, self.a_wet)
            return R, e, start_contact_circles(R, e, r, self.a_wet), c
        return state.R, e, state.cos_beta, e * state.d[:, None]

    def check_start(self, pos, state):
        """Protocol hook, before a new run writes anything or starts Evolver: RunRefused (a
        ValueError, one line, naming the contact angles, the mesh size and the options that
        change it) when the start mesh for the centres ``pos`` (a) on the droplet ``state``
        would have more free-surface vertices than ``max_vertices``, a surface the engine
        does not relax in reasonable time. The contact lines' spacing, which sets the mesh, shrinks as
        sin(theta) toward 0 and 180 deg: N = 4 at 5 deg asks for 3e4 vertices, and had not
        relaxed its first step in 12 min (2e3 vertices at 20 deg: 36 s). A start that
        cannot be meshed at all is left to fail at its first step, naming the spheres
        (:func:`start_contact_circles`)."""
        o = self.opt
        try:
            _, wet = self._wet_state(state)
            R, _, cos_beta, _ = self._start_geometry(np.asarray(pos, float), wet)
        except EngineStop:
            return
        h = mesh_spacing(R, cos_beta, o["line_points"], o["spacing"])
        n, limit = mesh_vertices(R, h), o["max_vertices"]
        if n <= limit:
            return
        angles = sorted(set(np.atleast_1d(self.th).tolist()))
        angles = f"{'s' * (len(angles) > 1)} {', '.join(f'{x:g}' for x in angles)}"
        # what fits: the edge length grown by sqrt(n / limit) (not fewer points per line:
        # 12 were too coarse at 90 deg, EVOLVER_DEFAULTS)
        coarse = _round_up(h * math.sqrt(n / limit) / self.length)
        which = ("spacing" if o["spacing"] else
                 f"the spacing of the {o['line_points']}-point contact lines")
        raise RunRefused(
            f"Surface Evolver engine: contact angle{angles} deg: the start mesh needs "
            f"{n:.2g} free-surface vertices (edge length {h:.3g} a, {which}, on a droplet of "
            f"radius {R:.3g} a), more than max_vertices {limit:g}, a surface the engine "
            f"does not relax in reasonable time: give engine option spacing={coarse} or more "
            "(a coarser free surface, untried at such angles) or raise max_vertices")

    def command_timeout_s(self):
        """Seconds one Evolver command may run (option ``command_timeout``; None: scaled with
        the mesh): 600 s plus 0.1 ms per vertex for each of ``2 P^2 + 100 I`` energy
        evaluations, P = 3 (N - 1) centre coordinates (the finite-difference Hessian of a
        joint Newton step, Evolver's ``optparamhess``) and I the gradient iterations of one
        round's command. One energy evaluation took 4.2 us per vertex, two to four other
        processes beside it (runs/EVOLVER_RECORD.md), so the bound is 20 times the
        heaviest command's cost or more: it only stops a command that never ends."""
        o = self.opt
        if o["command_timeout"] is not None:
            return float(o["command_timeout"])
        P = 3 * (self.colloids.n - 1)
        iters = (o["surface_iters"] + o["block"] + o["sphere_iters"] + o["saddle_iters"]
                 + 5)
        return 600.0 + 1e-4 * (getattr(self, "n_vertices", None) or 0) * (2 * P * P
                                                                             + 100 * iters)

    def _start(self, state):
        """Write the datafile and start Evolver. The spheres sit on the spherical droplet at
        Young's angle (``state.d``) unless one of them is off that interface by more than
        ``critical_tol`` (a start from a frame below V_c, ``dry(start=)``): then every sphere
        keeps its distance, and the mesh's holes are where each meets the droplet sphere
        (:func:`start_mesh_radius`, :func:`start_contact_circles`); projecting a jammed
        frame onto the interface would push its spheres into one another."""
        o = self.opt
        R, e, cos_beta, self.centres = self._start_geometry(self.centres - self.offset, state)
        self.offset = np.zeros(3)
        verts, tris, on_line = contact_mesh(R, e, cos_beta, o["line_points"], o["spacing"],
                                            o["max_vertices"])
        text = datafile_text(self.centres, self.a_wet, self.cth, -e, verts, tris, on_line,
                             self.volume, o["eps"], o["p"], optimize=True,
                             steric_radii=self.a)
        def write(path):
            with open(path, "w") as fh:
                fh.write(text)
        self.n_vertices = len(verts)
        self._open_session(write)

    def _open_session(self, write):
        """Start Evolver on the datafile ``write(path)`` puts at ``workdir/droplet.fe``."""
        if self.workdir is None:
            self.workdir = tempfile.mkdtemp(prefix="omm-colloid-evolver-")
            # also at exit, for a script that dies without close() (a test's crash left
            # one folder in /tmp per run)
            self._remove_workdir = weakref.finalize(self, shutil.rmtree, self.workdir, True)
        path = os.path.join(self.workdir, "droplet.fe")
        write(path)
        self.session = EvolverSession(path, self.binary, self.workdir,
                                      timeout=self.command_timeout_s())
        self.session.run("conj_grad off")   # Evolver ignores CG while parameters optimise

    def _predict(self, old, new):
        """Move the surface towards the spherical state of the new volume before relaxing:
        free vertices scaled about the droplet's best-fit centre by ``R_new / R_old``, each
        sphere (with its contact line) moved radially by ``d_i(R_new) - d_i(R_old)``."""
        c = self.centres - self.offset
        e = c / np.linalg.norm(c, axis=1)[:, None]
        f = new.R / old.R
        o = self.offset
        # numbers in parentheses: Evolver reads "x - -0.1" as a syntax error
        self.session.run(
            "foreach vertex ommv where ommv.v_constraint_list[1] == 0 and id > 1 do { "
            + "; ".join(f"ommv.{ax} := ({c:.17g}) + (ommv.{ax} - ({c:.17g}))*{f:.17g}"
                        for ax, c in zip("xyz", o)) + " }")
        delta = e * (new.d - old.d)[:, None]
        self._move(delta)
        self.centres = self.centres + delta

    def _move(self, delta):
        """Translate sphere centres by ``delta`` (N, 3), their contact lines with them."""
        cmd = [_shift_commands(i, dv) for i, dv in enumerate(np.asarray(delta), start=1)
               if np.any(dv)]
        if cmd:
            self.session.run("; ".join(cmd) + "; recalc")

    def _read_centres(self):
        n = self.colloids.n
        v = self.session.values([f"c{ax}{i}" for i in range(1, n + 1) for ax in "xyz"])
        return np.asarray(v).reshape(n, 3)

    def _fit_droplet(self):
        """Best-fit sphere of the free-surface vertices off the contact lines (centre, radius,
        largest radial residual, all in a), how deep they reach into the spheres (a), the
        free-surface area (a^2) and each sphere's contact-line radius (:func:`line_radii`, a)."""
        lines = self.session.run('foreach vertex ommv where ommv.v_constraint_list[1] == 0 and id > 1 do '
                                 'printf "@P %.15g %.15g %.15g\\n", ommv.x, ommv.y, ommv.z')
        P = np.array([[_number(x) for x in l.split()[1:4]] for l in lines if l.startswith("@P")])
        if len(P) == 0:   # (1-3 give lstsq's minimum-norm fit, as coarse test meshes do)
            raise EngineStop("Surface Evolver mesh failure: no free-surface vertex off the "
                             "contact lines to fit the droplet to")
        A = np.column_stack([2.0 * P, np.ones(len(P))])
        sol = np.linalg.lstsq(A, (P * P).sum(1), rcond=None)[0]
        self.offset = sol[:3]
        self.fit_radius = float(np.sqrt(sol[3] + sol[:3] @ sol[:3]))
        self.fit_residual = float(np.max(np.abs(np.linalg.norm(P - self.offset, axis=1)
                                                - self.fit_radius)))
        self.penetration = penetration(P, self.centres, self.a_wet)
        self.surface_area = self.session.values(["total_area"])[0]
        self.line_radii = line_radii(*line_points(self.session), self.colloids.n)


def dry(colloids, settings=None, out_dir=None, progress=False, options=None):
    """Dry a droplet with the Surface Evolver engine: :func:`protocol.dry` with this Backend.

    ``options``: :data:`EVOLVER_DEFAULTS` to override (mesh, tolerances, and the protocol
    hooks: ``critical_force``, ``end_volume_ratio``, ``max_dv``, ``max_steps``,
    ``start_coverage``). The same files as the OpenMM engine (``max_force`` is nan,
    ``free_area`` is the evolved free-surface area; final.json gains an ``evolver`` entry).
    A failure inside Evolver ends the run (:class:`~omm_colloid.protocol.EngineStop`) with
    status "failed", its frames kept (the end reason says whether V_c was passed) and the
    surface as it failed in ``evolver_failure.fe``.
    """
    from .protocol import DryingSettings
    from .protocol import dry as protocol_dry

    from dataclasses import replace
    s = settings or DryingSettings(engine="evolver")
    # the options go into the settings, so that final.json records them and --resume reuses them
    s = replace(s, engine="evolver",
                engine_options={**s.engine_options, **check_options(dict(options or {}))})
    # (protocol.dry builds this module's Backend for engine "evolver", of the settings it
    # scales: protocol.make_backend)
    return protocol_dry(colloids, s, out_dir=out_dir, progress=progress)
