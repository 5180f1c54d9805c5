"""The drying protocol: a volume ramp with a relaxation to equilibrium at every step.

One run (:func:`dry`):

1. Start: the droplet radius at which the circles of influence cover ``start_coverage`` (30 %)
   of the sphere, well above the critical volume for any N, sizes and contact angles; the
   particles at random non-overlapping places on the interface (seeded).
2. Every step: the next volume from a schedule (:mod:`omm_colloid.schedules`; default
   ``Geometric(dv)``: ``V <- V (1 - dv)``; ``adaptive=True`` takes larger steps above V_c
   where the gaps between circles allow, which is faster but changes N = 8's final packing
   for some seeds, so it is not the default); ``R0`` from inverting ``V(R)`` (geometry); the capillary
   coefficients at ``R0`` are loaded into the context; at every 10th step
   (``saddle_kick_every``) every particle is displaced tangentially at random (RMS
   ``saddle_kick`` = 3e-4 a, seeded); OpenMM's L-BFGS
   minimiser relaxes ``U_cap + U_R`` until the largest force on any particle is below
   ``force_tol`` (checked: the minimiser reports no failure). One frame is recorded per step.
   Why the kick: a minimiser stops wherever the force vanishes, and in a symmetric packing
   it vanishes by symmetry at saddle points too. Without it N = 8 stayed on the square
   antiprism (M = 21.654) below 0.6 V_c although that state has two negative Hessian
   eigenvalues there (down to -9 gamma_D), and N = 7 followed a symmetric ridge of saddles
   into M = 17.142; which seeds did so depended on rounding (the force tolerance, the order
   of the pair sums). A kick of 3e-4 a moves a saddle's force past ``force_tol`` once the
   curvature is below about -0.3, and is relaxed away at a minimum (M changes < 1e-4).
   Every 10th step, not every step: a kicked jammed packing needs ~5x more minimiser
   iterations (N = 14: 450 instead of 80 per step), and the saddles met last for tens to
   hundreds of steps (N = 7: 24, N = 8: ~400); N = 3..14 x 4 seeds end in the same packings
   with a kick every step or every 10th step (runs 30 % faster).
   :func:`omm_colloid.stability.hessian_spectrum` checks a final state.
3. Critical volume: the first step at which a particle is displaced off the interface,
   ``max_i |u_i| > critical_tol``. A detection threshold, not a free parameter: a larger one
   marks a later volume (N = 4 at 90 deg: V_c 0.398 a^3 at the default 1e-3 a, 0.346 at
   1e-2, 0.158 at 5e-2; one no sphere reaches, e.g. 0.5 a, none: "liquid gone before the
   critical volume").
4. End: the packing no longer changes: after the critical volume, its scale-free shape
   (:func:`omm_colloid.packing.shape_distance`, so the compression of soft contacts does not
   count) stayed within ``end_tol`` of an anchor frame while the volume fell a hundredfold
   (``end_volume_ratio``; the Evolver engine: twofold, with the shapes compared with their
   contacts closed, because its soft contacts close unevenly under the growing load).
   Rearrangements do happen far below V_c (N = 11 and 8 change at V ~ 0.5 V_c and 0.06 V_c,
   after plateaus spanning up to a factor 16 in volume), so a
   short window would stop on a plateau. The ramp also ends
   when the liquid is gone (``V < liquid_gone_fraction * V_c``, or no spherical state of that
   volume) or when the linear law loses its meaning (``cos(beta_i) < min_cos_beta``).
   A NaN/inf or an overlap beyond 1 % of d0 ends the run as "failed", keeping every frame.

The parameters in :class:`DryingSettings` are one set for every N, contact angle and size.
"""
from __future__ import annotations

import copy
import functools
import math
import os
import platform as _platform
import shlex
import sys
import time
from dataclasses import asdict, dataclass, field, fields

import numpy as np
import openmm as mm

from . import __version__
from .forces import (ALL_PAIRS_MAX, CAPILLARY_NAME, REPULSION_DEFAULTS, REPULSION_NAME,
                     check_repulsion, find_force, set_capillary_state, use_all_pairs_repulsion)
from .geometry import DropletState, liquid_volume, radius_for_coverage
from .geometry import _radius_from_volume   # (unchecked: the spheres are, once, at the start)
from .output import (UNENDED, FolderLock, RunWriter, check_folder_path, folders_to_make,
                     json_object, json_text, out_dir_problem, read_final, read_frame_rows,
                     remove_made_folders, still_running)
from .ranges import number_in
from .schedules import Adaptive, Geometric, StepInfo, VolumeSchedule, check_schedule
from .packing import (close_contacts, is_rigid, min_angle_deg, overlap_and_contacts,
                      second_moment, second_moment_at_contact, shape_distance)
from .signals import deferred_signals
from .system import Colloids, build_system, random_start

__all__ = ["DryingSettings", "DryingResult", "dry", "available_platforms", "EngineStop",
           "EngineEnd", "RunRefused", "CheckpointDamaged", "end_test", "replay_end_test",
           "source_digest"]

OVERLAP_LIMIT = 0.01

#: Engines other than OpenMM: name -> module defining ``Backend(colloids, settings)`` with the
#: interface of :class:`OpenMMBackend`; the protocol, outputs and end criteria are shared.
ENGINES = {"numpy": "omm_colloid.numpy_engine", "evolver": "omm_colloid.evolver"}
#: Engines whose backend reads ``DryingSettings.engine_options``.
ENGINES_WITH_OPTIONS = ("evolver",)

#: Optional members of a backend and what :func:`dry` does without them:
#: ``forces(pos)`` (no Hessian check: ``stability`` None), ``is_critical(pos, state)``
#: (default: ``max_i |u_i| > critical_tol``), ``critical_steps`` (how many frames in a row
#: ``is_critical`` needs, default 1: one it reports within that many frames of a given start
#: is that start's, already jammed), ``end_volume_ratio`` (default: the settings'),
#: ``end_closed_contacts`` (True: the end test compares shapes with their contacts closed;
#: default False), ``end_rigid`` (True: the end test fires only on a rigid packing; default
#: False), ``max_dv`` (largest relative volume step, default none), ``max_steps``
#: (default: the settings'), ``start_coverage`` (default: the settings'),
#: ``start_radius(pos, R)`` (a smaller radius to begin at, the random start's directions
#: kept; default: begin at the start coverage), ``check_start(pos, state)`` (called for a
#: new run on its start, before any file is written: ValueError, one line, for a start the
#: engine cannot run; default: none), ``kicks`` (False: no saddle kicks; a
#: number: their RMS size in a, instead of the settings' ``saddle_kick``),
#: ``linear_law`` (False: the ``min_cos_beta`` end test of the linear law does not apply),
#: ``free_area(state)`` (frames.csv's free_area, default ``state.free_area``), ``close()``,
#: ``final_extras()`` (a dict merged into final.json). ``relax()`` may raise
#: :class:`EngineStop` when the engine cannot go further, or :class:`EngineEnd` when its model
#: of the droplet ends; ``save_failure(out_dir, kind)`` then writes what the engine holds for
#: inspection (``kind``: "failure", or "end" when EngineEnd completed the run) and returns
#: ``{name: path}`` for the paths. ``save_state(out_dir)`` (after a
#: clean interruption, beside checkpoint.json) and ``load_state(out_dir)`` (on resume, after
#: ``set_positions``) keep what the engine holds beyond the positions, in the files named by
#: ``checkpoint_files`` (removed when the run ends); without them a resumed run starts the
#: engine afresh from the checkpointed positions.
BACKEND_HOOKS = ("forces", "is_critical", "critical_steps", "end_volume_ratio",
                 "end_closed_contacts", "end_rigid", "max_dv", "max_steps", "start_coverage",
                 "start_radius", "check_start", "kicks", "linear_law", "free_area", "close",
                 "final_extras", "save_failure", "save_state", "load_state",
                 "checkpoint_files")


class EngineStop(RuntimeError):
    """Raised by a backend's ``relax()`` when it cannot go on (e.g. a mesh that broke): the
    run ends there with status "failed", its frames kept. Also after the critical volume: the
    end test (packing unchanged over the volume ratio) has not passed, so the last packing is
    not a final cluster (an Evolver mesh folding at N = 4, 150 deg, made the critical test fire
    three steps before the stop; counting that run "completed" reported a wrong cluster)."""


class RunRefused(ValueError):
    """A new run refused before it starts: its spheres, start or engine options cannot be
    dried as given (a droplet beyond the PDB's reach or holding no liquid, an Evolver start
    mesh too fine to relax). One line naming the value and what to change; nothing is
    written. ``omm-colloid dry`` and the run scripts (:func:`omm_colloid.cli.quiet_pipe`)
    report it as one line, exit 2."""


class CheckpointDamaged(ValueError):
    """``dry(resume=True)`` on a folder whose checkpoint.json, frames.csv or trajectory.dcd is
    damaged or not the run's (one line; every file left as it was). ``omm-colloid dry
    --resume`` reports it; a sweep or ``paper``, which own their run folders, start such a run
    afresh."""


class EngineEnd(RuntimeError):
    """Raised by a backend's ``relax()`` when the drying it models has physically ended in that
    step, not because the numerics failed: in the Surface Evolver engine, the liquid let go of
    a sphere (its contact line shrank to a point), so the droplet no longer carries every
    particle. The state of that step is not recorded; the run ends with the last recorded
    frame as its cluster, status "completed" after the critical volume (the analogue of the
    OpenMM engine's "liquid gone" and linear-law ends, which do not wait for the end test
    either) and "failed" before it (the packing had not jammed: not a final cluster). The
    exception's first line is the end reason. No Hessian check follows (the backend holds
    the droplet of the step that ended, not that of the last frame)."""


@dataclass
class DryingSettings:
    """Parameters of one drying run (defaults: the documented set used for every case).

    Lengths (a), forces (gamma_D a) and the repulsion's energy are given for spheres of radius
    1 a; a drying applies them scaled to its smallest sphere (:func:`scaled_settings`)."""

    dv: float = 0.01                 #: relative volume decrease per step where the packing changes
    dv_max: float = 0.1              #: largest step where nothing can change (adaptive)
    adaptive: bool = False           #: schedules.Adaptive instead of Geometric(dv): larger
                                     #: steps above V_c only (its growth below V_c, which
                                     #: changes N = 8, is not used here)
    potential: str = "exp"           #: excluded-volume form, "exp" or "power"
    law: str = "fd"                  #: capillary law, "fd" (paper eq. fd) or "volume" (MODEL.md)
    regularization: float = 0.05     #: floor of D as a fraction of 4 pi R0^2
    start_coverage: float = 0.3      #: fraction of the sphere covered by circles at the start
    force_tol: float = 1e-4          #: largest force allowed after relaxation (gamma_D a)
    max_relax_rounds: int = 20       #: minimiser calls per step before giving up on force_tol
    max_iterations: int = 2000       #: L-BFGS iterations per minimiser call
    critical_tol: float = 1e-3       #: ``|u_i|`` (a) that marks the critical volume
    end_volume_ratio: float = 100.0  #: volume factor over which the packing must not change
    end_tol: float = 1e-3            #: scale-free shape change (RMS radii) that counts as change
    min_cos_beta: float = 0.05       #: below this the linear law is not used
    liquid_gone_fraction: float = 1e-3  #: liquid gone below this fraction of V_c
    max_steps: int = 20000           #: hard cap on volume steps
    platform: str = "auto"           #: OpenMM platform; auto: Reference to N=200, CPU above
    threads: int = 1                 #: CPU platform threads per run; > 1 is faster for one
                                     #: large run, but its results change from run to run
    minimizer: str = "lbfgs"         #: "lbfgs" (OpenMM's) or "newton" (omm_colloid.newton;
                                     #: double precision: auto means Reference for every N)
    seed: int = 0                    #: random start
    engine: str = "openmm"           #: "openmm" (this module) or another engine in ENGINES
    shake: float = 0.0               #: RMS random tangential kick (a) before each relaxation
                                     #: above V_c: thermal agitation against kinetic traps
    saddle_kick: float = 3e-4        #: RMS random tangential displacement (a) before the
                                     #: relaxation of every saddle_kick_every-th step (where
                                     #: shake is off): breaks the symmetry of saddle points,
                                     #: which the minimiser cannot leave by itself
    saddle_kick_every: int = 10      #: volume steps between saddle kicks
    stop_at_critical: bool = False   #: end the run at the critical volume
    repulsion: dict = field(default_factory=dict)  #: overrides of eps, p, cut (forces.py)
    engine_options: dict = field(default_factory=dict)  #: options of a non-OpenMM engine
                                     #: (evolver: keys of evolver.EVOLVER_DEFAULTS)

    def __post_init__(self):
        # "cuda", "cpu", "AUTO": OpenMM's spelling (normalize_platform), which final.json
        # records; a name that is none is left as given for check_settings to refuse
        self.platform = normalize_platform(self.platform)


#: the range of every number in :class:`DryingSettings` (:func:`check_settings`): field ->
#: (kind, lowest, lowest included, highest, highest included); None: no bound
SETTINGS_RANGES = {
    # below 1e-9 a volume step is lost to rounding or never ends (--dv 1e-300 had failed at
    # its first step, "next_volume returned the same volume"); a floor of the free area below
    # 1e-12 overflows the collective term to inf (1e-300: NaN at step 507)
    "dv": (float, 1e-9, True, 0.1, True), "dv_max": (float, 1e-9, True, 1.0, False),
    "regularization": (float, 1e-12, True, 1.0, False),
    "start_coverage": (float, 0.0, False, 1.0, False),
    "force_tol": (float, 0.0, False, None, False), "max_relax_rounds": (int, 1, True, None, False),
    # 0: no limit (OpenMM's L-BFGS, whose count is a C int: 2**31 had failed in its call)
    "max_iterations": (int, 0, True, 2**31 - 1, True),
    "critical_tol": (float, 0.0, False, None, False),
    "end_volume_ratio": (float, 1.0, False, None, False),
    "end_tol": (float, 0.0, False, None, False),
    "min_cos_beta": (float, 0.0, True, 1.0, False),
    "liquid_gone_fraction": (float, 0.0, False, 1.0, False),
    "max_steps": (int, 1, True, None, False),
    "seed": (int, 0, True, None, False), "shake": (float, 0.0, True, None, False),
    "saddle_kick": (float, 0.0, True, 0.1, True), "saddle_kick_every": (int, 1, True, None, False),
}
#: the fields of :class:`DryingSettings` that only the OpenMM engine reads (the Evolver engine
#: has its own surface energy, excluded volume, kicks and relaxation: its engine options)
#: (shake and saddle_kick_every are read by every engine that kicks: the Evolver's ``kick``)
OPENMM_ONLY = ("platform", "potential", "law", "regularization", "repulsion", "saddle_kick",
               "force_tol", "max_relax_rounds", "max_iterations")
#: the choices of the text fields of :class:`DryingSettings`
SETTINGS_CHOICES = {"potential": ("exp", "power"), "law": ("fd", "volume")}


def _python_number(v):
    """A NumPy scalar (or 0-d array) as the Python number it holds; anything else as is."""
    if isinstance(v, np.generic) or isinstance(v, np.ndarray) and v.ndim == 0:
        return v.item()
    return v


def python_numbers(s: "DryingSettings") -> "DryingSettings":
    """``s`` with every NumPy scalar among its fields and its dicts' values (a seed from
    ``np.arange``, an ``np.float32`` step) replaced, in place, by the Python number it holds,
    so that ``DryingResult.to_json()`` is plain JSON and records what final.json does
    (``json.dumps`` had refused an ``np.int64`` seed or an ``np.float32`` dv)."""
    for f in fields(s):
        v = getattr(s, f.name)
        if isinstance(v, dict):
            v = {k: _python_number(x) for k, x in v.items()}
        setattr(s, f.name, _python_number(v))
    return s


def check_setting(key, v, name=None):
    """``v`` as the number that the :class:`DryingSettings` field ``key`` takes; ValueError
    (one line naming ``name``, default ``settings.<key>``, and the value) unless it lies in
    the field's range (:data:`SETTINGS_RANGES`). Also for the same quantities elsewhere
    (``api.build``'s ``start_coverage``, ``api.set_droplet_radius``'s ``regularization``)."""
    kind, lo, lo_in, hi, hi_in = SETTINGS_RANGES[key]
    return number_in(v, name or f"settings.{key}", kind, lo, lo_in, hi, hi_in)


def check_settings(s: "DryingSettings", colloids: Colloids | None = None, names=None,
                   new_run=True):
    """Raise ValueError (one line, naming the field and its value) unless every field of ``s``
    is a value a drying can run with (:data:`SETTINGS_RANGES`, :data:`SETTINGS_CHOICES`, the
    engine, platform, minimizer and threads, the repulsion's and the engine's options).
    ``names`` maps a field to the name the message gives it (the command line's flags);
    by default ``settings.<field>``. Called by :func:`dry` and by ``omm-colloid dry``.
    ``new_run``: also refuse fields the engine does not read (:data:`OPENMM_ONLY`), which a
    resumed run made before this check may have recorded."""
    names = names or {}
    name = lambda key: names.get(key, f"settings.{key}")  # noqa: E731
    for key in SETTINGS_RANGES:
        check_setting(key, getattr(s, key), name(key))
    if s.dv_max < s.dv:
        raise ValueError(f"{name('dv_max')}: {s.dv_max:g} is below {name('dv')} {s.dv:g}")
    for key, choices in SETTINGS_CHOICES.items():
        if getattr(s, key) not in choices:
            raise ValueError(f"{name(key)}: {getattr(s, key)!r} is not one of {', '.join(choices)}")
    for key in ("adaptive", "stop_at_critical"):
        if not isinstance(getattr(s, key), bool):
            raise ValueError(f"{name(key)}: need True or False, got {getattr(s, key)!r}")
    if new_run and s.dv_max != DryingSettings.dv_max:   # (the default: given or not, unknown)
        check_dv_max_needs_adaptive(f"{s.dv_max:g}", s.adaptive, name("dv_max"),
                                    name("adaptive"))
    engines = ["openmm", *ENGINES]
    if s.engine not in engines:
        raise ValueError(f"{name('engine')}: {s.engine!r} is not available (available: "
                         f"{', '.join(engines)})")
    platform = normalize_platform(s.platform)
    if platform != "auto" and platform not in available_platforms():
        raise ValueError(f"{name('platform')}: {s.platform!r} is not available (available: "
                         f"{', '.join(['auto', *available_platforms()])}; any case)")
    check_minimizer(s.minimizer, s.engine, s.platform, name)
    if new_run and s.engine != "openmm":   # set to other than the default: no engine uses it
        unused = OPENMM_ONLY if s.engine == "evolver" else ("platform",)
        default = DryingSettings()
        for key in unused:
            if getattr(s, key) != getattr(default, key):
                raise ValueError(f"{name(key)} {getattr(s, key)!r}: the {s.engine} engine does not "
                                 f"use it (only the openmm engine does)"
                                 + ("; see its engine options" if s.engine == "evolver" else ""))
    if s.minimizer == "newton" and s.max_iterations == 0:
        raise ValueError(f"{name('max_iterations')}: 0 (no limit) is OpenMM L-BFGS's; the newton "
                         "minimizer needs a limit")
    if colloids is not None:
        check_threads(s.threads, s.engine, s.platform, colloids.n, s.minimizer, name)
    for key in ("repulsion", "engine_options"):
        if not isinstance(getattr(s, key), dict):
            raise ValueError(f"{name(key)}: need a dict, got {getattr(s, key)!r}")
    check_repulsion(s.repulsion)
    check_engine_options(s.engine, s.engine_options)


def check_dv_max_needs_adaptive(dv_max, adaptive, name="settings.dv_max",
                                adaptive_name="settings.adaptive"):
    """Raise ValueError (one line) for a largest step ``dv_max`` given (as the message shows
    it; None: not given) while ``adaptive`` is False: only the adaptive schedule takes steps
    larger than dv. :func:`check_settings` (a value other than the default) and
    ``omm-colloid dry`` (any value given, with ``name`` its option or config key) refuse it
    here, in one line."""
    if dv_max is not None and adaptive is False:
        raise ValueError(f"{name}: {dv_max} is given, but only the adaptive schedule "
                         f"({adaptive_name}) takes larger steps")


@dataclass
class DryingResult:
    """What a run produced (:func:`dry`); :meth:`to_json` is its final.json.

    Units as in final.json's ``units``: lengths in a (the sphere radius unit; OpenMM's nm),
    second moments in a^2, volumes in a^3, energies in gamma_D a^2, forces in gamma_D a.

    - ``colloids``, ``settings``: what was run (a copy of the settings as given, unscaled).
    - ``status``: "completed", "failed", "interrupted" (or "running" in a final.json written
      while the run goes on); ``end_reason``: why the ramp stopped, one line (e.g. "packing
      unchanged since frame 412"); ``message``: detail for a failure or interruption, or "".
    - ``positions``: (N, 3) sphere centres (a), droplet centre at the origin, of the last
      frame with finite positions.
    - ``second_moment``: ``M = sum_i |r_i - r_0|^2`` of the last frame (a^2; summed, not
      averaged); ``max_overlap``: its largest overlap ``1 - r_ij / (a_i + a_j)`` (a fraction
      of d0, dimensionless, 0 without overlap); ``n_contacts``: its pairs closer than
      ``(1 + packing.CONTACT_TOLERANCE) d0`` (a count). nan, nan, 0 without a frame.
    - ``critical``: the first frame displaced off the interface
      (``max_i |u_i| > critical_tol``): ``frame``, ``volume`` (a^3), ``droplet_radius`` (a),
      ``second_moment`` (a^2), ``min_angle_deg`` (deg, the smallest angle between two
      centres seen from the droplet centre), ``positions`` (a); None before it (or where a
      given start was already below it).
    - ``frames``: the rows of frames.csv as dicts (:data:`~omm_colloid.output.FRAME_COLUMNS`,
      units listed there); :attr:`volume_steps` counts them less frame 0.
    - ``paths``: ``{"topology", "trajectory", "frames", "final"}`` -> file paths (empty when
      nothing was written); ``wall_s``: the run's wall time (s).
    - ``signal``: the number of the signal (SIGINT/SIGTERM) that stopped it, or None.
    - ``schedule``: the volume schedule's description (``VolumeSchedule.describe``).
    - ``stability``: :func:`final_stability` (``lowest_eigenvalue`` in gamma_D, i.e. gamma_D
      a^2 / a^2; ``n_negative`` a count; ``minimum``), or None where unchecked.
    - ``relaxation``: :func:`final_relaxation` (``max_force`` and ``tolerance`` in gamma_D a),
      or None.
    """

    colloids: Colloids
    settings: DryingSettings
    status: str
    end_reason: str
    positions: np.ndarray
    second_moment: float
    max_overlap: float
    n_contacts: int
    critical: dict | None
    frames: list
    paths: dict
    wall_s: float
    message: str = ""
    signal: int | None = None
    schedule: dict | None = None
    stability: dict | None = None
    relaxation: dict | None = None

    @property
    def volume_steps(self):
        """Volume steps the run took: its frames less frame 0, the start's relaxation."""
        return max(0, len(self.frames) - 1)

    def to_json(self):
        """The content of final.json, as Python values: NaN stays NaN here, where final.json
        holds null (``output.json_text``, which also makes ``json.dumps`` of it strict JSON)."""
        return {
            "status": self.status,
            "end_reason": self.end_reason,
            "message": self.message,
            "n_particles": self.colloids.n,
            "contact_angles_deg": list(self.colloids.contact_angles_deg),
            "radii": list(self.colloids.radii),
            "positions": np.asarray(self.positions).tolist(),
            "units": {"length": "a (particle radius; DCD/PDB store Angstrom: 1 a = 10 A)",
                      "second_moment": "a^2", "energy": "gamma_D a^2", "volume": "a^3"},
            "second_moment": self.second_moment,
            "second_moment_at_contact": _at_contact(self.positions, self.colloids.radii),
            "max_overlap": self.max_overlap,
            "n_contacts": self.n_contacts,
            "n_frames": len(self.frames),
            "critical": self.critical,
            "parameters": asdict(self.settings),
            "schedule": self.schedule,
            "stability": self.stability,
            "relaxation": self.relaxation,
            "off_droplet": off_droplet_summary(self.frames),
            "config": {"n": self.colloids.n, "radii": list(self.colloids.radii),
                       "contact_angles": list(self.colloids.contact_angles_deg),
                       **asdict(self.settings)},
            "wall_s": self.wall_s,
            "versions": {"omm_colloid": __version__, "openmm": mm.version.full_version,
                         "numpy": np.__version__, "scipy": _dist_version("scipy"),
                         "MDAnalysis": _dist_version("MDAnalysis"),
                         "mdtraj": _dist_version("mdtraj"),
                         "python": _platform.python_version(),
                         "omm_colloid_source": source_digest()},
        }


def _at_contact(positions, radii):
    """:func:`~omm_colloid.packing.second_moment_at_contact`, or None without finite positions
    (JSON has no nan)."""
    p = np.asarray(positions, dtype=float) if positions is not None else np.zeros((0, 3))
    if p.size == 0 or not np.all(np.isfinite(p)):
        return None
    m = second_moment_at_contact(p, radii)
    return m if math.isfinite(m) else None


@functools.lru_cache(maxsize=None)
def source_digest():
    """The first 16 hex digits of a SHA-256 over this package's Python sources (relative paths
    and contents, in sorted order): final.json's ``versions.omm_colloid_source``. Two builds
    with the same version number but other code give other digests, so a run folder read back
    instead of run again (:func:`omm_colloid.paper.dry_job`) is one made by this code."""
    import hashlib
    from pathlib import Path
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def _dist_version(name):
    """Installed version of a distribution, read from its metadata (importing MDAnalysis and
    mdtraj just for their versions cost ~1.5 s per process, more than a small drying)."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        return version(name)
    except PackageNotFoundError:
        return None


def available_platforms():
    return [mm.Platform.getPlatform(i).getName() for i in range(mm.Platform.getNumPlatforms())]


#: OpenMM's platform names, as OpenMM spells them (those of this machine: available_platforms)
PLATFORM_NAMES = ("Reference", "CPU", "CUDA", "OpenCL", "HIP")


def normalize_platform(name):
    """``name`` as OpenMM spells it where it is ``auto`` or a platform's name in any case
    (``"cuda"`` -> ``"CUDA"``, ``"opencl"`` -> ``"OpenCL"``, ``"AUTO"`` -> ``"auto"``);
    anything else (an unknown name, not a string) unchanged, for the checks to refuse."""
    if not isinstance(name, str):
        return name
    for known in ("auto", *PLATFORM_NAMES, *available_platforms()):
        if name.strip().lower() == known.lower():
            return known
    return name


#: ``platform="auto"`` uses Reference (double precision) up to this many particles, CPU above.
AUTO_CPU_ABOVE = 200
#: relaxation of a volume step: OpenMM's L-BFGS, or damped Newton (:mod:`omm_colloid.newton`)
MINIMIZERS = ("lbfgs", "newton")


def _flag(name, key):
    """What a message calls the setting ``key``: ``name(key)`` where given (check_settings'
    names), else its command-line flag."""
    return name(key) if name else "--" + key


def check_threads(threads, engine, platform, n, minimizer="lbfgs", name=None):
    """Raise ValueError (one line) unless ``threads`` is a positive integer that the run can
    use: more than one thread only with the openmm engine on the CPU platform, named or
    picked by ``auto`` for ``n`` particles and ``minimizer`` (:func:`resolve_platform`).
    Called by :func:`make_backend` and by the ``dry`` command before any work. ``name``: what
    the message calls a setting (a function of the field), by default its flag."""
    t, p = _flag(name, "threads"), _flag(name, "platform")
    platform = normalize_platform(platform)
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"{t}: must be a positive integer, got {threads!r}")
    if threads == 1:
        return
    if engine != "openmm":
        raise ValueError(f"{t} {threads}: only for the openmm engine, not {engine!r}")
    if platform not in ("auto", "CPU"):
        raise ValueError(f"{t} {threads}: only the CPU platform runs threads, not "
                         f"{p} {platform}")
    if resolve_platform(platform, n, minimizer) != "CPU":
        if minimizer == "newton":
            why, hint = "the newton minimizer runs on the Reference platform", ""
        else:
            why = f"N = {n} runs on the Reference platform with {p} auto"
            hint = f" (use {p} CPU)"
        raise ValueError(f"{t} {threads}: {why}, which has one thread{hint}")


def resolve_platform(name, n, minimizer="lbfgs"):
    """The OpenMM platform name that ``--platform name`` means for ``n`` particles: ``auto`` is
    Reference (double precision) for ``n <= AUTO_CPU_ABOVE`` or with the ``newton``
    minimizer, CPU above; any other name is itself, in OpenMM's spelling
    (:func:`normalize_platform`)."""
    name = normalize_platform(name)
    if name == "auto":
        return "Reference" if n <= AUTO_CPU_ABOVE or minimizer == "newton" else "CPU"
    return name


def check_minimizer(minimizer, engine="openmm", platform="auto", name=None):
    """Raise ValueError (one line) unless ``minimizer`` is one of :data:`MINIMIZERS` that
    ``engine`` on ``platform`` can use: ``newton`` runs in the OpenMM engine only, on the
    Reference platform (``auto`` picks it), because its line search compares energies to
    ~1e-12, which single precision cannot. Called by :func:`make_backend` and by the
    ``dry`` and ``sweep`` commands before any work. ``name``: as :func:`check_threads`'."""
    m, p = _flag(name, "minimizer"), _flag(name, "platform")
    platform = normalize_platform(platform)
    if minimizer not in MINIMIZERS:
        raise ValueError(f"{m}: {minimizer!r} is not one of {', '.join(MINIMIZERS)}")
    if minimizer == "newton" and engine != "openmm":
        raise ValueError(f"{m} newton: only for the openmm engine, not {engine!r}")
    if minimizer == "newton" and platform not in ("auto", "Reference"):
        raise ValueError(f"{m} newton: needs the Reference platform (double "
                         f"precision), not {p} {platform}")


def _platform_for(name, n, minimizer="lbfgs", threads=1):
    """OpenMM platform and properties for ``--platform name`` and ``n`` particles.

    ``auto``: Reference (double precision) for ``n <= AUTO_CPU_ABOVE``, CPU (its pair forces
    in single precision) above; Reference for every ``n`` with the ``newton`` minimizer
    (:func:`resolve_platform`, :func:`check_minimizer`). CPU runs ``threads`` threads, one by
    default: runs go in parallel, not threads (OPENMM_NOTES.md), and one thread gives the
    same result every time (two threads: 1.5 times faster for one N = 1000 run, with results
    that differ from run to run, benchmarks/README.md). CUDA and OpenCL run in mixed precision.
    """
    name = resolve_platform(name, n, minimizer)
    if name not in available_platforms():
        raise ValueError(f"--platform {name}: not available (available: "
                         f"{', '.join(['auto', *available_platforms()])}; any case)")
    plat = mm.Platform.getPlatformByName(name)
    props = {}
    if name == "CPU":
        props["Threads"] = str(threads)
    elif name in ("CUDA", "OpenCL"):
        props["Precision"] = "mixed"
    return plat, props


class OpenMMBackend:
    """The OpenMM engine: one System and Context for the whole run.

    Backend interface used by :func:`dry` (another engine provides the same members; those
    marked optional in :data:`BACKEND_HOOKS` may be left out):
    ``topology``; ``set_positions(pos)``; ``forces(pos)``; ``set_droplet(state)`` loads the capillary
    coefficients of a :class:`~omm_colloid.geometry.DropletState`; ``relax()`` minimises
    until the largest per-particle force is below ``force_tol`` (or the round budget is spent)
    and returns ``(positions (N, 3) in a, energy in gamma_D a^2, largest force in gamma_D a)``.

    Precision-aware tolerance: on the CPU platform (and CUDA/OpenCL in mixed precision) the
    excluded-volume pair force is single precision. Its rounding error is not a fixed
    fraction of the force: a centre distance rounded by ``2^-24 |r|`` shifts the exponent
    ``p (1 - r/d0)`` by ``p 2^-24 |r| / d0``, about 0.9 % of the contact force at
    ``|r| = 30 a`` with ``p = 1e4``, so near contacts the minimiser cannot bring the largest
    force below ``force_tol``. When a relaxation round ends above ``force_tol`` on such a
    platform, the noise is measured: the excluded-volume forces (force group
    :data:`REPULSION_GROUP`) are evaluated at the positions and at the positions translated by
    ``1e-3 L`` (exactly the same forces in exact arithmetic, the pair potential being
    translation invariant) and ``noise = max_i |F_i(r + t) - F_i(r)|``; the tolerance of
    that step becomes ``max(force_tol, NOISE_FACTOR noise)`` (kept in ``self.tolerance``).
    On Reference (double precision) nothing changes.

    Rounds: OpenMM's minimiser stops when the RMS over the particles of ``|F_i|`` is below
    its tolerance (first ``0.1 force_tol``; OpenMM 8.6's documentation says the RMS of the
    force components, but its L-BFGS stops at ``|g| < tolerance sqrt(N)``, measured), which
    bounds the largest force only up to N = 100 (``max <= sqrt(N) RMS``). A round that met its RMS target with the largest force still
    above the tolerance lowers the target of the next round to ``0.5 RMS tol / max`` (half
    the largest force's share); called again with the same target, the minimiser would not
    move (:data:`TIGHTEN_RMS`). Where a round with a lowered target lowers neither the
    largest force nor the RMS, the relaxation ends there.

    Units inside OpenMM: its nm is ``L`` a, L = :func:`length_scale` (the smallest radius),
    so the Context always holds spheres whose smallest radius is 1 and the settings for them
    (``force_tol / L``, ``eps / L^2``: the settings before :func:`scaled_settings`); every
    method here takes and returns a, gamma_D a^2 and gamma_D a. OpenMM's L-BFGS limits each
    line-search step to 1 nm and floors its tolerance's position scale at 1 nm, so in nm = a
    spheres of 0.1 a took steps of 5 diameters after a shake and were scattered (N = 6 at
    0.1 a: critical packings of 29-56 deg instead of the octahedron's 90). For L = 1 nothing
    is converted.
    """

    #: force group of the excluded-volume force (the capillary force stays in group 0)
    REPULSION_GROUP = 1
    #: tolerance = max(force_tol, NOISE_FACTOR * measured rounding noise) on single precision
    NOISE_FACTOR = 4.0
    #: lower the minimiser's RMS target when a round met it with the largest force above the
    #: tolerance (:meth:`relax`); False: the rule before (benchmarks/relax_rounds.py compares)
    TIGHTEN_RMS = True
    #: platforms whose Context is rebuilt from its System at each :meth:`set_droplet` (once a
    #: volume step): the CPU platform's forces depend on the Context's history (its neighbour
    #: list and atom order; single-precision sums in another order), so without this a run
    #: resumed from its checkpoint in a fresh Context parted from the uninterrupted one at its
    #: first step (N = 250: M in the 7th digit, then chaotically past V_c). Costs 13, 20 and
    #: 55 ms per step at N = 250, 1000 and 1e4 (measured, session 42). Not checked on
    #: CUDA/OpenCL, so not applied there.
    RENEW_CONTEXT = ("CPU",)

    def __init__(self, colloids: Colloids, s: "DryingSettings"):
        L = self.length = length_scale(colloids)
        red, rs = colloids, _rescaled(s, L, inverse=True)
        if L != 1.0:
            red = Colloids(tuple(r / L for r in colloids.radii), colloids.contact_angles_deg)
        self._reduced = red
        self.system, self.topology = build_system(red, rs.potential, rs.law,
                                                  rs.regularization, rs.repulsion)
        _, self.capillary = find_force(self.system, CAPILLARY_NAME)
        find_force(self.system, REPULSION_NAME)[1].setForceGroup(self.REPULSION_GROUP)
        plat, props = _platform_for(s.platform, colloids.n, s.minimizer, s.threads)
        if plat.getName() == "Reference" and colloids.n <= ALL_PAIRS_MAX:
            use_all_pairs_repulsion(self.system)   # same energy, 40x cheaper at N = 9
        self.context = mm.Context(self.system, mm.VerletIntegrator(1e-3), plat, props)
        self.platform = plat.getName()
        self.single_precision = self.platform != "Reference" and props.get(
            "Precision", "single") != "double"
        self._platform_props = props
        self.settings = s
        self.colloids = colloids
        self.state = None
        self._positions_set = False   # (a Context without positions cannot be rebuilt)
        self.tolerance = s.force_tol
        #: an ``openmm.MinimizationReporter`` passed to every minimiser call (None: none), e.g.
        #: to count L-BFGS iterations (benchmarks/profile_drying.py); ``rounds``: minimiser
        #: calls of the last ``relax()``; ``tightened``: how many of them lowered the RMS target
        self.reporter = None
        self.rounds = self.tightened = 0

    def final_extras(self):
        """``{"openmm": {"platform", "precision", "threads"}}`` for final.json: the platform the
        run used (``parameters.platform`` records "auto" as given), the precision of its pair
        forces, and the CPU platform's threads (None elsewhere)."""
        props = self._platform_props
        precision = ("double" if self.platform == "Reference"
                     else props.get("Precision", "single"))
        threads = int(props["Threads"]) if "Threads" in props else None
        return {"openmm": {"platform": self.platform, "precision": precision,
                           "threads": threads}}

    def force_noise(self, pos):
        """Largest rounding error of the excluded-volume force on any particle (gamma_D a).

        ``max_i |F_i(r + t) - F_i(r)|`` with the translation ``t = (3, 7, 5) 1e-4 L``;
        the context is left at ``pos``.
        """
        grp = {self.REPULSION_GROUP}
        f0 = self.context.getState(getForces=True, groups=grp).getForces(asNumpy=True)._value
        self.set_positions(pos + np.array([3e-4, 7e-4, 5e-4]) * self.length)
        f1 = self.context.getState(getForces=True, groups=grp).getForces(asNumpy=True)._value
        self.set_positions(pos)
        d = f1 - f0
        return float(np.sqrt(np.max(np.einsum("ij,ij->i", d, d)))) * self.length

    def set_positions(self, pos):
        pos = np.asarray(pos)
        self.context.setPositions(pos if self.length == 1.0 else pos / self.length)
        self._positions_set = True

    def _positions(self, st):
        """Positions (a) of an OpenMM State."""
        pos = st.getPositions(asNumpy=True)._value
        return pos if self.length == 1.0 else pos * self.length

    def forces(self, pos):
        """Forces (N, 3; gamma_D a) at ``pos`` for the current droplet state (moves the context)."""
        self.set_positions(pos)
        return self.context.getState(getForces=True).getForces(asNumpy=True)._value * self.length

    def set_droplet(self, state):
        self.state = state
        if self.platform in self.RENEW_CONTEXT and self._positions_set:
            # (positions and parameters kept; the per-particle coefficients are set below)
            self.context.reinitialize(preserveState=True)
        if self.length != 1.0:   # the same droplet in the Context's units
            red = self._reduced
            state = DropletState(state.R / self.length, red.radii, red.contact_angles_deg)
        set_capillary_state(self.context, self.capillary, state, self.settings.regularization)

    def energy_forces(self, pos):
        """``(energy (gamma_D a^2), forces (N, 3; gamma_D a))`` at ``pos``; moves the context."""
        self.set_positions(pos)
        st = self.context.getState(getEnergy=True, getForces=True)
        L = self.length
        return st.getPotentialEnergy()._value * L * L, st.getForces(asNumpy=True)._value * L

    def model_hessian(self, pos):
        """``(S, U, C)`` of the model's exact Hessian ``S + U C U^T`` (gamma_D) at ``pos`` and
        the current droplet state: :func:`omm_colloid.newton.model_hessian`."""
        from .newton import model_hessian
        s = self.settings
        return model_hessian(pos, self.state, self.colloids.a, s.law, s.regularization,
                             s.potential, s.repulsion)

    def hessian(self, pos):
        """:meth:`model_hessian` as one dense 3N x 3N matrix (gamma_D)."""
        S, U, C = self.model_hessian(pos)
        return S.toarray() + U @ C @ U.T

    def _relax_newton(self):
        from .newton import newton_relax
        s, c = self.settings, self.colloids
        rep = {**REPULSION_DEFAULTS, **(s.repulsion or {})}
        start = self._positions(self.context.getState(getPositions=True))
        pos, energy, fmax, self.rounds = newton_relax(
            self.energy_forces, self.model_hessian,
            start, c.a, s.force_tol, s.max_iterations, rep["p"], s.potential)
        self.tightened = 0   # (an L-BFGS rule)
        self.set_positions(pos)
        return pos, energy, fmax

    def relax(self):
        s = self.settings
        self._positions_set = True   # (also where a checkpoint loaded them)
        if s.minimizer == "newton":
            return self._relax_newton()
        tol, L = s.force_tol, self.length
        target = 0.1 * tol / L   # for OpenMM's criterion, the RMS of |F_i| (nm units)
        extra = () if self.reporter is None else (self.reporter,)
        self.tightened = 0
        lowered, before = False, (math.inf, math.inf)   # target lowered; (max, RMS) before
        for k in range(s.max_relax_rounds):
            self.rounds = k + 1
            mm.LocalEnergyMinimizer.minimize(self.context, target, s.max_iterations, *extra)
            st = self.context.getState(getPositions=True, getForces=True, getEnergy=True)
            f = st.getForces(asNumpy=True)._value
            f2 = np.einsum("ij,ij->i", f, f)
            fmax = float(np.sqrt(np.max(f2))) * L
            if not math.isfinite(fmax) or fmax < tol:
                break
            rms = math.sqrt(float(np.mean(f2)))
            if lowered and fmax >= before[0] and rms >= before[1]:
                break   # a lower target lowered neither the largest force nor the RMS
            if k == 0 and self.single_precision:
                noise = self.force_noise(self._positions(st))
                tol = max(tol, self.NOISE_FACTOR * noise)
                if fmax < tol:
                    break
            lowered, before = False, (fmax, rms)
            if self.TIGHTEN_RMS and rms <= target:
                # the minimiser stopped on its RMS criterion with the largest force still
                # above tol (possible from N = 101 on: max <= sqrt(N) RMS); called again with
                # the same target it would not move, so aim the RMS at half the largest
                # force's share of it
                target = 0.5 * rms * tol / fmax
                self.tightened += 1
                lowered = True
        self.tolerance = tol
        pos = self._positions(st)
        energy = st.getPotentialEnergy()._value * L * L
        return np.array(pos), float(energy), fmax


def _kick(pos, sigma, rng):
    """Random tangential displacements of RMS ``sigma`` (a), radial distances kept."""
    r = np.linalg.norm(pos, axis=1)[:, None]
    e = pos / r
    k = rng.normal(scale=sigma / np.sqrt(2.0), size=pos.shape)
    k -= np.einsum("ij,ij->i", k, e)[:, None] * e
    q = pos + k
    return q * (r / np.linalg.norm(q, axis=1)[:, None])


def length_scale(colloids: Colloids) -> float:
    """The run's length scale L (a): the smallest sphere radius. :func:`scaled_settings`
    applies the settings' lengths, forces and repulsion energy for spheres of radius 1 a
    times L, L and L^2."""
    return float(min(colloids.radii))


def scaled_settings(s: "DryingSettings", colloids: Colloids) -> "DryingSettings":
    """The settings a drying of ``colloids`` runs with: ``saddle_kick``, ``shake`` and
    ``critical_tol`` (a) times L, ``force_tol`` (gamma_D a) times L and the excluded volume's
    ``eps`` (gamma_D a^2) times L^2, L = :func:`length_scale`. The defaults are set for spheres
    of radius 1 a; capillary energies scale as L^2 and forces as L, so with this spheres of
    radius s dry as a copy of spheres of radius 1 scaled by s (M by s^2), where fixed values
    were loose or tight against their size (a kick of 3e-4 a broke a cluster of spheres of
    0.1 a). Unchanged (the same object) for L = 1; final.json records the settings as given."""
    return _rescaled(s, length_scale(colloids))


def _rescaled(s: "DryingSettings", L, inverse=False) -> "DryingSettings":
    """:func:`scaled_settings` for the length scale ``L``; ``inverse``: undone (the settings
    for spheres of radius 1, which :class:`OpenMMBackend`'s Context holds). ``s`` itself for
    L = 1."""
    if L == 1.0:
        return s
    import operator
    from dataclasses import replace
    op = operator.truediv if inverse else operator.mul
    rep = {**REPULSION_DEFAULTS, **(s.repulsion or {})}
    rep["eps"] = op(rep["eps"], L * L)
    return replace(s, saddle_kick=op(s.saddle_kick, L), shake=op(s.shake, L),
                   critical_tol=op(s.critical_tol, L), force_tol=op(s.force_tol, L),
                   repulsion=rep)


def make_backend(colloids: Colloids, s: "DryingSettings", checked=False):
    """The relaxation backend of engine ``s.engine`` (see :class:`OpenMMBackend`). ValueError
    (one line) for an engine, engine options, minimizer or thread count it cannot be built
    with, unless ``checked``: :func:`dry`'s call, whose :func:`check_settings` has refused
    those already (they are not changed by :func:`scaled_settings`)."""
    if not checked:
        if s.engine not in ("openmm", *ENGINES):
            raise ValueError(f"unknown engine {s.engine!r} (available: openmm, "
                             f"{', '.join(ENGINES)})")
        check_engine_options(s.engine, s.engine_options)
        check_minimizer(s.minimizer, s.engine, s.platform)
        check_threads(s.threads, s.engine, s.platform, colloids.n, s.minimizer)
    if s.engine == "openmm":
        return OpenMMBackend(colloids, s)
    import importlib
    return importlib.import_module(ENGINES[s.engine]).Backend(colloids, s)


def check_engine_options(engine, options):
    """Raise ValueError (one line) unless ``engine`` takes ``options``: only the engines of
    :data:`ENGINES_WITH_OPTIONS` take any, checked by their module's ``check_options``."""
    if not options:
        return
    if engine not in ENGINES_WITH_OPTIONS:
        raise ValueError(f"the {engine} engine takes none (got {', '.join(sorted(options))}; "
                         f"engines with options: {', '.join(ENGINES_WITH_OPTIONS)})")
    import importlib
    importlib.import_module(ENGINES[engine]).check_options(options)


#: the signal that stopped a drying in this process, None if none did (:func:`signal_seen`)
_SIGNAL_SEEN = None


#: largest distance from the droplet centre (a) that the PDB topology holds: its coordinate
#: fields are 8 characters wide (below 1e7 Angstrom = 1e6 a)
PDB_MAX_A = 1e6


def check_start_size(colloids, start_coverage):
    """The random start's droplet radius (a) at ``start_coverage``; ValueError (one line) when
    its spheres would reach beyond :data:`PDB_MAX_A` from the centre, where the PDB topology
    cannot hold their coordinates (spheres of radius ~1e5 a and more). A drying scales with the
    radii, so smaller radii give the same run in other units."""
    big = max(colloids.radii)
    if big < PDB_MAX_A:   # (beyond, the droplet holding the sphere is beyond it too)
        with np.errstate(all="ignore"):
            R = radius_for_coverage(start_coverage, colloids.a, colloids.theta_deg)
    else:
        R = math.inf
    reach = R + 2.0 * big
    if not reach < PDB_MAX_A:
        what = (f"the start droplet (radius {R:.3g} a) reaches" if math.isfinite(R)
                else "the spheres reach")
        raise RunRefused(f"radii up to {big:g} a: {what} beyond the {PDB_MAX_A:g} a the PDB "
                         "topology holds; the drying scales with the radii: give them in "
                         "larger units")
    return R


def check_start_volume(R, colloids):
    """The liquid volume (a^3) of a given start's droplet of radius ``R`` (a) carrying
    ``colloids``; ValueError (one line) unless R is a positive number and that volume is
    positive (a droplet smaller than the spheres' lenses holds no liquid to dry)."""
    R = number_in(R, "start droplet radius", lo=0.0)
    V = liquid_volume(R, colloids.a, colloids.theta_deg)
    if not V > 0:
        raise RunRefused(f"the droplet of radius {R:.6g} a holds no liquid with these spheres "
                         f"(volume {V:.3g} a^3)")
    return V


def signal_seen(reset=False):
    """The number of the signal (SIGINT or SIGTERM) that stopped a drying in this process
    since the flag was last cleared, or None; ``reset=True`` clears it. A job pool's worker
    (``paper.run_job``) then starts no further run; ``paper.run_jobs`` clears it first."""
    global _SIGNAL_SEEN
    seen = _SIGNAL_SEEN
    if reset:
        _SIGNAL_SEEN = None
    return seen


def dry_or_stop(*args, **kwargs):
    """:func:`dry`, for a loop of dryings (the run scripts): one ended by Ctrl-C or SIGTERM
    ("interrupted") raises KeyboardInterrupt (:func:`stop_if_interrupted`) instead of
    returning, so that the loop stops instead of starting the next drying."""
    return stop_if_interrupted(dry(*args, **kwargs))


def stop_if_interrupted(result):
    """Raise KeyboardInterrupt(signal number) when ``result`` (a :class:`DryingResult`) ended
    "interrupted": a caller that runs one drying after another (``omm-colloid critical``'s
    seeds, ``rigidity --source simulated``, the run scripts) then stops at Ctrl-C or SIGTERM
    instead of starting the next one. A drying that a signal reached in its last step (it
    completed, or reached the critical volume, before it could stop) stops the loop too: the
    signal asked for a stop. Returns ``result`` otherwise."""
    import multiprocessing
    import signal
    if result.status == "interrupted" or result.signal:
        sig = result.signal or signal.SIGINT
        if multiprocessing.parent_process() is not None:
            # a pool's worker, stopped with its parent (which reports it): end quietly,
            # without the traceback a KeyboardInterrupt prints from a multiprocessing worker
            raise SystemExit(128 + sig)
        raise KeyboardInterrupt(sig)
    return result


class _Interrupt(deferred_signals):
    """SIGINT/SIGTERM while drying: note the signal, finish the step, stop cleanly
    (:class:`~omm_colloid.signals.deferred_signals`, each signal also recorded for
    :func:`signal_seen`).

    The same signal again more than :data:`~omm_colloid.signals.REPEAT_GRACE_S` later
    (Ctrl-C pressed twice; :class:`~omm_colloid.signals.StopRequest`) stops at once, with
    KeyboardInterrupt(signal number), its old handler put back first; within that second it
    is the same request, sent twice (``timeout`` and ``kill -- -PGID`` signal the process and
    its group). A signal of the other kind (Ctrl-C reaches a pool's workers, then their
    parent passes SIGTERM on: paper.run_jobs) changes nothing: the step is being finished.
    """

    restore_on_repeat = True

    def seen(self, signum):
        global _SIGNAL_SEEN
        _SIGNAL_SEEN = _SIGNAL_SEEN or signum


CHECKPOINT_JSON = "checkpoint.json"
CHECKPOINT_OPENMM = "checkpoint.chk"
#: files an earlier run in the same folder may have left, removed when a new run starts
#: there (``dry --overwrite``): its checkpoint, ``analyze``'s table, and a Surface Evolver
#: run's checkpoint, kept surfaces and logs (glob patterns)
EARLIER_RUN_FILES = ("final.json", CHECKPOINT_JSON, CHECKPOINT_OPENMM, CHECKPOINT_OPENMM + ".tmp",
                     "analysis.csv", "checkpoint_evolver.*", "evolver_*.fe", "evolver_*.log")


#: seconds of drying between the checkpoints a run writes while it goes on (with final.json,
#: status "running"), so that a run killed without warning (SIGKILL, a crash, a lost machine)
#: resumes from its last one; an interrupt (SIGINT/SIGTERM) writes one at once
CHECKPOINT_EVERY_S = 300.0


def same_run(fin, colloids, settings):
    """Whether a final.json (read as ``fin``) records a run of these spheres (their radii and
    contact angles) with these :class:`DryingSettings` (every field, as JSON writes them):
    the check before a sweep or ``paper`` takes up what a folder holds."""
    return resume_mismatch(fin, colloids, settings, strict=True) is None


def resume_mismatch(fin, colloids, settings, strict=False):
    """How the run a final.json (read as ``fin``) records differs from these spheres and
    :class:`DryingSettings`, as one line, or None: resuming it with other ones would continue
    one run as another. Fields the record lacks (an older version's) are not compared, nor
    engine options it does not list (``dry --resume`` adds those an Evolver run used);
    ``strict`` (:func:`same_run`): every field must be recorded, and equal."""
    import json
    n = len(fin.get("radii") or [])
    if n != colloids.n:
        return f"it was dried with {n} spheres, not {colloids.n}"
    for key, now in (("radii", colloids.radii), ("contact_angles_deg", colloids.contact_angles_deg)):
        was = fin.get(key) or []
        for i, (x, y) in enumerate(zip(was, now)):
            if x != y:
                return f"its sphere {i} has {key} {x!r}, not {y!r}"
    now = json.loads(json.dumps(asdict(settings)))
    record = fin.get("parameters") or {}
    if strict and set(record) != set(now):
        return f"its settings have the fields {sorted(record)}, not {sorted(now)}"
    for key, was in record.items():
        if key not in now:
            continue
        is_ = now[key]
        if not strict and key == "engine_options" and isinstance(was, dict) \
                and isinstance(is_, dict):
            is_ = {k: is_.get(k) for k in was}
        if was != is_:
            return f"it was dried with settings.{key} = {was!r}, not {now[key]!r}"
    return None


#: the start of final.json's end_reason for a run that stopped at its step cap (max_steps)
AT_CAP = "max_steps reached"


def ended_at_cap(fin):
    """Whether a final.json (read as ``fin``) records a run that stopped at its step cap
    (status "failed", end_reason "max_steps reached ..."): its checkpoint is kept, and a
    resume with a larger ``max_steps`` continues it (:func:`cap_mismatch`)."""
    return (isinstance(fin, dict) and fin.get("status") == "failed"
            and str(fin.get("end_reason") or "").startswith(AT_CAP))


def recorded_cap(fin):
    """The ``max_steps`` a final.json (read as ``fin``) records, or None."""
    cap = (fin.get("parameters") or {}).get("max_steps") if isinstance(fin, dict) else None
    return cap if isinstance(cap, int) and not isinstance(cap, bool) else None


def other_run(fin, colloids, settings, same_options=False):
    """:func:`resume_mismatch` with ``settings.max_steps`` left out (the cap a resume may
    raise, :func:`cap_mismatch`). ``same_options``: the engine options given must also be
    those the record lists, no more (``dry`` with a larger ``--max-steps`` continuing a run
    that stopped at its cap is given the run's whole command; ``resume_mismatch`` passes
    over options the record lacks, which ``dry --resume`` adds from the Evolver's record)."""
    import json
    from dataclasses import replace
    was = recorded_cap(fin)
    problem = resume_mismatch(fin, colloids, settings if was is None
                              else replace(settings, max_steps=was))
    record = (fin.get("parameters") or {}).get("engine_options")
    if problem is None and same_options and isinstance(record, dict):
        now = json.loads(json.dumps(settings.engine_options))
        if now != record:
            problem = f"it was dried with settings.engine_options = {record!r}, not {now!r}"
    return problem


def cap_mismatch(fin, colloids, settings):
    """:func:`resume_mismatch` for ``dry(resume=True)``, where ``settings.max_steps`` may
    also be above the recorded one: up to the recorded cap a run with the larger cap takes
    the same steps, so the resumed run, and one that stopped at its cap continued from its
    checkpoint, is the run with the larger cap from its start. Another run (spheres or
    settings other than the cap, :func:`other_run`; named first), a cap lowered, or one that
    stopped at its cap resumed without a larger one, is refused (one line)."""
    other = other_run(fin, colloids, settings)
    if other:
        return other
    was = recorded_cap(fin)
    if was is not None and settings.max_steps < was:
        return (f"it was dried with settings.max_steps = {was}: a resumed run may raise its "
                f"cap, not lower it to {settings.max_steps}")
    if ended_at_cap(fin) and (was is None or settings.max_steps == was):
        return (f"it stopped at its cap of {was} volume steps (max_steps): continuing it needs "
                "a larger max_steps")
    return None


def start_key(start):
    """What identifies a start, ``dry(start=)``'s tuple or final.json's ``start`` record: its
    droplet radius and centres (not the folder's path); None for the random start."""
    if start is None:
        return None
    if isinstance(start, dict):
        return (float(start["droplet_radius"]), np.round(start["positions"], 9).tolist())
    return (float(start[1]), np.round(np.asarray(start[0], float), 9).tolist())


#: why a run cannot resume that left frames but no checkpoint, and what can be done
KILLED_BEFORE_CHECKPOINT = ("killed (SIGKILL, a crash) before its first checkpoint; its frames "
                            "are readable (analyze), and --overwrite starts it again")


def resume_problem(out_dir, fin):
    """Why the run in ``out_dir`` (its final.json read as ``fin``) cannot be resumed, as one
    line, or None: it needs a checkpoint and the status "interrupted", or "running" with the
    process that ran it gone (:func:`still_running`: a run killed without warning)."""
    status = fin.get("status")
    if still_running(fin):
        pid = fin["running"]["pid"]
        return (f"the run in {out_dir} is still running (pid {pid} on this machine; if pid "
                f"{pid} is no drying, the run was killed: set final.json's status to "
                "\"interrupted\" to resume it)")
    has_checkpoint = os.path.exists(os.path.join(out_dir, CHECKPOINT_JSON))
    if ended_at_cap(fin) and has_checkpoint:
        cap = recorded_cap(fin)
        return (f"the run in {out_dir} stopped at its cap of {cap} volume steps (max_steps): "
                f"--resume {shlex.quote(str(out_dir))} --max-steps K with K above {cap} continues "
                "it (so does its own command with that --max-steps), --overwrite starts it again")
    if status == "running" and not has_checkpoint:
        return f"the run in {out_dir} was {KILLED_BEFORE_CHECKPOINT}"
    if status == "interrupted" and not has_checkpoint:
        return (f"the run in {out_dir} was interrupted before its first step: there is nothing "
                "to resume, and --overwrite starts it again")
    if not has_checkpoint or status not in UNENDED:
        return f"the run in {out_dir} has status {status!r}, not an interrupted run with a checkpoint"
    return None


def remove_earlier_run_files(out_dir):
    """Remove :data:`EARLIER_RUN_FILES` from ``out_dir``; other files are left alone."""
    import glob
    for pattern in EARLIER_RUN_FILES:
        for path in glob.glob(os.path.join(glob.escape(out_dir), pattern)):
            if os.path.isfile(path):
                os.unlink(path)


def packing_change(pos_a, pos_b, radii=None):
    """The end test's measure of change: the scale-free shape distance, with ``radii`` (a)
    between the shapes with their contacts closed (:func:`~omm_colloid.packing.close_contacts`)."""
    if radii is None:
        return shape_distance(pos_a, pos_b)
    return shape_distance(close_contacts(pos_a, radii), close_contacts(pos_b, radii))


def end_test(anchor, pos, volume, frame, end_tol, end_ratio, radii=None, rigid_radii=None):
    """One frame of the end test after the critical volume (module docstring, point 4).

    ``anchor``: ``(positions, volume, frame)`` of the last frame at which the packing changed,
    or None before the first frame after V_c. The packing changed when the scale-free shape of
    ``pos`` (:func:`~omm_colloid.packing.shape_distance`) is more than ``end_tol`` from the
    anchor's; that frame becomes the anchor. With ``radii`` (a) both shapes are first taken
    with their contacts closed (:func:`~omm_colloid.packing.close_contacts`), so contacts
    compressing unevenly under a growing load do not count as change (the Evolver engine's
    ``end_closed_contacts``). With ``rigid_radii`` (a) the test fires only on a rigid anchor
    packing (:func:`~omm_colloid.packing.is_rigid`, its contacts closed when ``radii`` is
    given; the Evolver engine's ``end_rigid``): a floppy packing, such as the square pyramid
    of N = 5, can change with every contact kept, by a motion that only the shrinking surface
    decides, so an unchanged stretch of it is no sign of the end. Returns
    ``(anchor, changed, ended)``: ``ended`` when the packing did not change, ``volume`` is
    below the anchor's volume / ``end_ratio`` (and the anchor is rigid where asked).
    """
    changed = anchor is None or packing_change(anchor[0], pos, radii) > end_tol
    if changed:
        return (pos, volume, frame), True, False
    ended = volume < anchor[1] / end_ratio
    if ended and rigid_radii is not None:
        shape = anchor[0] if radii is None else close_contacts(anchor[0], radii)
        ended = is_rigid(shape, rigid_radii)
    return anchor, False, ended


def replay_end_test(positions, volumes, critical_frame, end_tol, end_ratio, radii=None,
                    rigid_radii=None):
    """:func:`end_test` replayed on a run's stored frames (``positions`` (F, N, 3), a;
    ``volumes`` (F,), a^3) from ``critical_frame`` on, as :func:`dry` applies it (``radii``:
    with the contacts closed, ``rigid_radii``: on rigid anchors only, as :func:`end_test`).

    Returns a dict: ``anchors`` [(frame, volume, shape distance to the anchor before; None for
    the first)], ``ended_at`` (the frame at which the test fires, or None), ``volume`` (that
    frame's, else the last frame's) and ``factor``: the volume factor reached since the last
    anchor, ``V_anchor / volume`` (the test fires once this exceeds ``end_ratio``, on a rigid
    anchor where asked)."""
    anchor, anchors, k = None, [], int(critical_frame)
    for k in range(int(critical_frame), len(volumes)):
        before = anchor
        anchor, changed, ended = end_test(anchor, positions[k], volumes[k], k, end_tol, end_ratio,
                                          radii, rigid_radii)
        if changed:
            anchors.append((k, float(volumes[k]),
                            None if before is None else
                            packing_change(before[0], positions[k], radii)))
        if ended:
            break
    else:
        ended = False
    v = float(volumes[k]) if len(volumes) else float("nan")
    return {"anchors": anchors, "ended_at": k if ended else None, "volume": v,
            "factor": anchor[1] / v if anchor else float("nan")}


def default_schedule(s: DryingSettings, max_dv=None):
    """The schedule of the settings: Adaptive(dv, dv_max) or, unless adaptive, Geometric(dv);
    ``dv`` and ``dv_max`` capped at ``max_dv`` (an engine's largest step) when given."""
    cap = (lambda x: x) if max_dv is None else (lambda x: min(x, max_dv))  # noqa: E731
    dv = cap(s.dv)
    if s.adaptive:   # (the Evolver's 1 % had been exceeded: Adaptive went up to dv_max)
        return Adaptive(dv, cap(s.dv_max), quiet_tol=0.01 * s.end_tol)
    return Geometric(dv)


def largest_step_after_critical(schedule):
    """The largest relative volume step that ``schedule`` takes after the critical volume:
    a :class:`Geometric` schedule's ``dv``; an :class:`Adaptive` one's ``dv`` (its
    ``dv_max`` when it grows below V_c); None for another schedule (not known)."""
    if type(schedule) is Geometric:
        return schedule.dv
    if type(schedule) is Adaptive:
        return schedule.dv_max if schedule.grow_below_critical else schedule.dv
    return None


def steps_to_end(schedule, end_ratio, s):
    """Fewest volume steps after the critical volume before a drying can end, or None (a
    schedule whose steps there are not known; a run that ends at the critical volume): the
    end test needs the volume to fall by ``end_ratio`` after V_c, and the liquid is gone after
    a fall by ``1 / liquid_gone_fraction``, in steps of at most
    :func:`largest_step_after_critical` (an engine's own end, e.g. the liquid letting go of
    a sphere, can come sooner)."""
    dv = largest_step_after_critical(schedule)
    if dv is None or s.stop_at_critical:
        return None
    factor = min(end_ratio, 1.0 / s.liquid_gone_fraction)
    return math.ceil(math.log(factor) / -math.log1p(-dv))


def dry(colloids: Colloids, settings: DryingSettings | None = None, out_dir=None,
        progress=False, resume=False, schedule: VolumeSchedule | None = None, backend=None,
        start=None, should_stop=None):
    """Dry a droplet carrying ``colloids``; write the run into ``out_dir`` if given.

    Returns a :class:`DryingResult`. ``out_dir`` is written over, as ``dry --overwrite`` does
    (an earlier run's files there are replaced, other files kept); the command line refuses a
    non-empty folder without ``--overwrite``. ``progress`` shows a bar on stderr. ``resume`` continues
    the interrupted run in ``out_dir`` from its checkpoint (same settings, same result as an
    uninterrupted run). SIGINT/SIGTERM end the run after the current step with status
    "interrupted", every frame flushed and a checkpoint written. ``schedule`` (a
    :class:`~omm_colloid.schedules.VolumeSchedule`) replaces the settings' default ramp; a
    resumed run must be given the same schedule. ``backend``: an engine backend already built
    (e.g. with engine options of its own; build it with ``scaled_settings(settings,
    colloids)``), else ``make_backend(colloids, scaled_settings(settings, colloids))``.
    ``start``: ``(positions (N, 3) in a, droplet radius R in a[, info])`` to begin the ramp at,
    instead of the random start at the settings' coverage (e.g. a frame of another engine's
    run: ``runs/evolver_handoff.py``, ``omm-colloid dry --start-from``); final.json records it
    as ``start``, with the dict ``info`` (where it came from) merged in. ``should_stop``: a
    callable asked before each volume step; when it returns true the run ends as on SIGINT
    (status "interrupted", its checkpoint written; a sweep's worker, where no signal reaches
    the drying thread, is stopped this way). While it writes into ``out_dir`` the folder is
    locked (:class:`~omm_colloid.output.FolderLock`): a second drying into it at the same
    time is refused (ValueError), before it builds its engine or changes anything there. A
    new run stopped before its first frame keeps none of its files, nor a folder it made:
    nothing was computed.
    """
    with FolderLock() as lock:
        return _dry(colloids, settings, out_dir, progress, resume, schedule, backend, start,
                    should_stop, lock)


def _dry(colloids, settings, out_dir, progress, resume, schedule, backend, start, should_stop,
         lock):
    """:func:`dry`, with ``lock`` (a :class:`~omm_colloid.output.FolderLock`) taking
    ``out_dir`` before the engine is built and the first file there is read for a resume
    or written (a folder that is not there yet: once it is made)."""
    if not isinstance(colloids, Colloids):   # (a wrong type had been an AttributeError deep in)
        raise TypeError(f"colloids: need a Colloids, got {type(colloids).__name__}")
    if settings is not None and not isinstance(settings, DryingSettings):
        raise TypeError(f"settings: need a DryingSettings, got {type(settings).__name__} "
                        "(e.g. DryingSettings(dv=0.01))")
    if should_stop is not None and not callable(should_stop):
        raise TypeError(f"should_stop: need a callable, got {should_stop!r:.40}")
    if start is not None and (not isinstance(start, (tuple, list)) or not 2 <= len(start) <= 3):
        size = f" of {len(start)} items" if isinstance(start, (tuple, list)) else ""
        raise ValueError(f"start: need (positions, R) or (positions, R, info), got a "
                         f"{type(start).__name__}{size}")
    # a copy: the result records the settings it ran with, whatever the caller later changes
    # in its object (a loop reusing one had given every result the last seed)
    given = python_numbers(copy.deepcopy(settings)) if settings is not None else DryingSettings()
    check_settings(given, colloids, new_run=not resume)
    if schedule is not None:
        check_schedule(schedule)
    if resume and start is not None:
        raise ValueError("start=: a resumed run goes on from its checkpoint; give start= or "
                         "resume=True, not both")
    if out_dir is not None:   # a file, a folder that cannot be made, a run still going there
        check_folder_path(out_dir, "out_dir")   # (5 had been os.makedirs' TypeError)
        problem = (out_dir_problem(str(out_dir), name="out_dir") if str(out_dir)
                   else "out_dir: '' names no folder (None: no files)")
        if problem:
            raise ValueError(problem)
    if out_dir is not None and os.path.isdir(out_dir):
        # before a resume reads the run's files (another resume may be writing them) and
        # before the engine is built (seconds at large N, minutes for the Evolver's): a
        # drying refused had built its engine first (a folder made below is taken there)
        lock.hold(out_dir)
    if resume:
        fin = read_final(out_dir, strict=True) if out_dir is not None else None
        problem = "it holds no final.json" if fin is None else cap_mismatch(fin, colloids, given)
        if problem:
            raise ValueError(f"resume {out_dir}: {problem} (resume a run with the spheres and "
                             "settings of its final.json, as dry --resume does)")
    s = scaled_settings(given, colloids)
    t0 = time.time()
    a, th = colloids.a, colloids.theta_deg
    backend = backend or make_backend(colloids, s, checked=True)   # (check_settings above)
    hook = lambda name, default=None: getattr(backend, name, default)  # noqa: E731
    schedule = schedule or default_schedule(s, hook("max_dv"))
    if resume and fin.get("schedule") is not None:   # (another schedule had gone on silently)
        import json
        now = json.loads(json_text(schedule.describe()))   # as final.json writes it
        if now != fin["schedule"]:
            raise ValueError(f"resume {out_dir}: it was dried with the schedule "
                             f"{fin['schedule']}, not {now} (give the same schedule=)")
    end_ratio = hook("end_volume_ratio") or s.end_volume_ratio
    end_radii = a if hook("end_closed_contacts", False) else None
    rigid_radii = a if hook("end_rigid", False) else None
    max_steps = hook("max_steps") or s.max_steps
    kicks = hook("kicks", True)
    linear_law = hook("linear_law", True)
    rng = np.random.default_rng(s.seed)
    if resume:
        try:   # a damaged checkpoint: one line, and nothing in the folder changed
            ck, frames = _load_checkpoint(out_dir, backend, colloids.n)
            rng.bit_generator.state = ck["rng"]
            step0, V, R, V_next = (ck["step"] + 1, ck["volume"], ck["droplet_radius"],
                                   ck["next_volume"])
            schedule.set_state(ck["schedule"])
            critical = ck["critical"]
            anchor = ck["anchor"] and (np.asarray(ck["anchor"][0]), ck["anchor"][1],
                                       ck["anchor"][2])
            pos = good = prev = np.asarray(ck["positions"])
            state = DropletState(R, a, th)
        except FileNotFoundError as e:   # frames.csv deleted (it had been "cannot go on", exit 1)
            if e.filename is None:   # (no checkpoint.json: _load_checkpoint's own line)
                raise
            raise CheckpointDamaged(_missing_file(e)) from None
        except (KeyError, TypeError, ValueError, AttributeError, IndexError,
                mm.OpenMMException) as e:
            raise CheckpointDamaged(f"cannot resume: {CHECKPOINT_JSON} or frames.csv is "
                                    f"damaged or not this run's ({damage_reason(e)})") from None
        if step0 > max_steps:   # (an engine's own cap): nothing to do, nothing changed
            raise ValueError(f"resume {out_dir}: its checkpoint is at step {step0 - 1}, the "
                             f"cap of {max_steps} volume steps (max_steps): nothing to continue")
        t0 -= ck.get("wall_s", 0.0)
        start_record = ck.get("start")   # a run begun with start= keeps the record
        try:   # a DCD cut short or gone: damaged as well (a sweep or paper starts afresh)
            writer = RunWriter(out_dir, backend.topology, pos, append=True,
                               keep_frames=len(frames), radii=colloids.radii,
                               contact_angles_deg=colloids.contact_angles_deg)
        except FileNotFoundError as e:
            raise CheckpointDamaged(_missing_file(e)) from None
        except ValueError as e:   # (a header cut short too)
            raise CheckpointDamaged(f"cannot resume: trajectory.dcd is damaged or not this "
                                    f"run's ({damage_reason(e)})") from None
        if writer.restored_topology:
            print(f"omm-colloid: note: {writer.paths['topology']} was missing: written again "
                  "(the run's spheres at its first frame)", file=sys.stderr)
        stale = os.path.join(out_dir, "analysis.csv")  # of the frames before: the run adds more
        if os.path.isfile(stale):
            os.unlink(stale)
        last_step = kept = None   # until this run's first step: the checkpoint on disk stays valid
    else:
        if start is not None:
            pos, R = np.array(start[0], dtype=float), float(start[1])
            if pos.shape != (colloids.n, 3) or not np.all(np.isfinite(pos)):
                raise ValueError(f"start positions: shape {pos.shape}, need finite "
                                 f"({colloids.n}, 3)")
            V, state = check_start_volume(R, colloids), DropletState(R, a, th)
            start_record = {"droplet_radius": R, "positions": pos.tolist(),
                            **(start[2] if len(start) > 2 else {})}
        else:
            start_record = None
            coverage = hook("start_coverage") or s.start_coverage
            R = check_start_size(colloids, coverage)
            V = liquid_volume(R, a, th)
            state = DropletState(R, a, th)
            pos = random_start(colloids, state.d, state.psi, rng, crowded_by=(
                f"settings.engine_options['start_coverage'] {coverage:g}"
                if hook("start_coverage") else f"settings.start_coverage {coverage:g}"))
            if hook("start_radius"):
                R_start = backend.start_radius(pos, R)
                if R_start < R:   # same directions, radial heights of the smaller droplet
                    R, V, state = R_start, liquid_volume(R_start, a, th), DropletState(R_start, a, th)
                    pos = pos / np.linalg.norm(pos, axis=1)[:, None] * state.d[:, None]
        if hook("check_start"):   # (before any file: a start it cannot run is bad input)
            backend.check_start(pos, state)
        good = prev = pos
        backend.set_positions(pos)
        frames, critical, anchor, step0, V_next = [], None, None, 0, None
        last_step = kept = None
        if out_dir:
            made = folders_to_make(str(out_dir))
            os.makedirs(out_dir, exist_ok=True)
            if not lock.held:   # (a folder made just now)
                lock.hold(out_dir)
        writer = None   # (a new run's files are written below, its stop signals deferred)
    status, reason, message = "completed", "", ""
    engine_end = False   # an EngineEnd: the backend no longer holds the last frame's droplet
    droplet_loaded = False   # a resumed run ended before its first step has not loaded it
    at_cap = False   # stopped at max_steps: its checkpoint is kept, for a larger cap to continue
    bar = None
    need = steps_to_end(schedule, end_ratio, s)   # (None: no bound)
    # the notes that the run will reach max_steps: for a run kept in a folder or shown
    notes = bool(out_dir) or bool(progress)
    if notes and need is not None and need > max_steps:
        print(f"omm-colloid: note: a volume step of {largest_step_after_critical(schedule):g} "
              f"takes at least {need} "
              "steps after the critical volume before the end test can fire (the volume "
              f"falling by a factor {min(end_ratio, 1.0 / s.liquid_gone_fraction):g}), "
              f"more than max_steps {max_steps}: the run will stop at the cap (dry "
              "--max-steps raises it)",
              file=sys.stderr)
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=None, unit="frame", file=sys.stderr, desc=f"dry N={colloids.n}",
                   initial=len(frames))

    def make_result(status, reason, message):
        """The DryingResult of the frames so far, and the backend's extras (final.json)."""
        last = frames[-1] if frames else None
        result = DryingResult(
            colloids=colloids, settings=given, status=status, end_reason=reason,
            positions=good, second_moment=last["second_moment"] if last else float("nan"),
            max_overlap=last["max_overlap"] if last else float("nan"),
            n_contacts=last["n_contacts"] if last else 0,
            critical=None if critical and critical.get("at_start") else critical, frames=frames,
            paths=dict(writer.paths) if writer else {}, wall_s=time.time() - t0,
            message=message)
        result.schedule = schedule.describe()
        result.relaxation = final_relaxation(last, getattr(backend, "tolerance", s.force_tol))
        extras = backend.final_extras() if hook("final_extras") else {}
        if start_record is not None:  # where the ramp began (not the random start)
            extras["start"] = start_record
            if critical and critical.get("at_start"):
                extras["start_below_critical"] = True
        for key, value in extras.items():
            setattr(result, key, value)
        return result, extras

    def write_running():
        """final.json of a run going on: status "running", this process's pid and host, the
        frames so far (an earlier run's final.json is replaced at once)."""
        running, extras = make_result("running", "", "")
        writer.write_final({**running.to_json(), **extras,
                            "running": {"pid": os.getpid(), "host": _platform.node()}})

    saved_at = time.time()
    body_done = False
    with _Interrupt() as stop:
        try:
            if out_dir and not resume:   # a stop from here on ends in the block below
                remove_earlier_run_files(out_dir)
                writer = RunWriter(out_dir, backend.topology, pos, radii=colloids.radii,
                                   contact_angles_deg=colloids.contact_angles_deg)
            if writer:
                write_running()
            for step in range(step0, max_steps + 1):
                if stop.signum is not None or (should_stop is not None and should_stop()):
                    status, reason = "interrupted", "interrupted"
                    message = (f"interrupted by signal {stop.signum} at volume {V:.6g}"
                               if stop.signum is not None else
                               f"interrupted (stop requested) at volume {V:.6g}")
                    break
                if step > 0:
                    V_new = V_next
                    if critical is not None and V_new < s.liquid_gone_fraction * critical["volume"]:
                        reason = "liquid gone"
                        break
                    R_new = _radius_from_volume(V_new, a, th, R)
                    if R_new is None:
                        reason = "liquid gone"
                        if critical is None:   # nothing jammed: no cluster (it had "completed")
                            status = "failed"
                            reason += " before the critical volume"
                            message = (f"the next volume {V_new:.6g} a^3 ({type(schedule).__name__}"
                                       f", after {V:.6g}) leaves no droplet, before any packing "
                                       "jammed" + ("" if hook("is_critical") else
                                                   " (no sphere had left the undeformed "
                                                   "droplet by settings.critical_tol "
                                                   f"{given.critical_tol:g})")
                                       + ": no final cluster")
                        break
                    state_new = DropletState(R_new, a, th)
                    if linear_law and np.min(state_new.cos_beta) < s.min_cos_beta:
                        reason = f"linear law invalid (cos beta < {s.min_cos_beta})"
                        break
                    V, R, state = V_new, R_new, state_new
                if s.shake > 0 and critical is None:
                    kick = s.shake
                else:
                    size = s.saddle_kick if kicks is True else float(kicks or 0.0)
                    kick = size if step % s.saddle_kick_every == 0 else 0.0
                try:
                    backend.set_droplet(state)
                    droplet_loaded = True
                    if step > 0 and kick > 0 and kicks:
                        backend.set_positions(_kick(pos, kick, rng))
                    pos, energy, fmax = backend.relax()
                except EngineEnd as e:
                    engine_end = True
                    reason = f"{str(e).splitlines()[0]} (volume {V:.6g}, step {step})"
                    if critical is None:
                        status, message = "failed", reason
                        reason += ", before the critical volume"
                    if writer and hook("save_failure"):
                        writer.paths.update(backend.save_failure(
                            out_dir, "failure" if status == "failed" else "end"))
                    break
                except EngineStop as e:
                    status = "failed"
                    reason = ("the engine could not go on " +
                              ("after" if critical is not None else "before") +
                              " the critical volume")
                    message = f"{str(e).splitlines()[0]} (volume {V:.6g}, step {step})"
                    if writer and hook("save_failure"):
                        writer.paths.update(backend.save_failure(out_dir, "failure"))
                    break
                if not (np.all(np.isfinite(pos)) and math.isfinite(energy)):
                    status, reason = "failed", "non-finite energy or positions"
                    message = (f"NaN/inf at volume {V:.6g} (droplet radius {R:.3g} a, step {step})"
                               "; last good frame kept")
                    break
                good = pos
                dist = np.linalg.norm(pos, axis=1)
                u = dist - state.d
                ov, n_contacts = overlap_and_contacts(pos, a)
                row = {"frame": len(frames), "volume": V, "droplet_radius": R,
                       "second_moment": second_moment(pos), "energy": energy, "max_force": fmax,
                       "max_overlap": ov, "n_contacts": n_contacts,
                       "free_area": (backend.free_area(state) if hook("free_area")
                                     else state.free_area),
                       "min_angle_deg": min_angle_deg(pos),
                       # (the linear law's engines; a deformed surface's own, e.g. the
                       # Evolver's, has no such reach: nan)
                       "off_droplet": (float(np.max(np.abs(dist - R) - a)) if linear_law
                                       else math.nan)}
                if writer:   # first: a frame that could not be written is no frame
                    writer.write_frame(pos, row)
                frames.append(row)
                if ov > OVERLAP_LIMIT:
                    status, reason = "failed", "overlap beyond 1 % of d0"
                    message = (f"overlap {ov:.4f} of d0 at volume {V:.6g} (frame {row['frame']})"
                               ": the relaxation could not remove it")
                    break
                crit_now = (backend.is_critical(pos, state) if hook("is_critical")
                            else np.max(np.abs(u)) > s.critical_tol)
                if critical is None and crit_now:
                    critical = {"frame": row["frame"], "volume": V, "droplet_radius": R,
                                "second_moment": row["second_moment"],
                                "min_angle_deg": row["min_angle_deg"], "positions": pos.tolist()}
                    if notes and need is not None and need <= max_steps < step + need:
                        (bar.write if bar is not None else print)(
                            f"omm-colloid: note: the critical volume came at step {step}; the "
                            f"end test needs at least {need} more steps, and "
                            f"{max_steps - step} are left of max_steps: the run will stop at "
                            "the cap unless another end (liquid gone, linear law invalid) "
                            "comes first (dry --max-steps raises it)", file=sys.stderr)
                    if row["frame"] < hook("critical_steps", 1) and start_record is not None:
                        # a given start already jammed: V_c lies at or above it, not in this
                        # run; the ramp goes on as below V_c, but no critical volume is reported
                        # (the Evolver's test needs 3 frames: it had reported frame 2's)
                        critical["at_start"] = True
                    if s.stop_at_critical:
                        reason = ("the start is already below the critical volume"
                                  if critical.get("at_start") else "critical volume reached")
                        break
                changed = True
                if critical is not None:
                    anchor, changed, ended = end_test(anchor, pos, V, row["frame"], s.end_tol,
                                                      end_ratio, end_radii, rigid_radii)
                    if ended:
                        reason = f"packing unchanged since frame {anchor[2]}"
                        break
                V_next = schedule.next_volume(StepInfo(
                    volume=V, droplet=state, positions=pos, radii=a, contact_angles_deg=th,
                    critical=critical is not None, packing_changed=changed,
                    step_change=(None if not schedule.uses_step_change else
                                 shape_distance(prev, pos) if critical is not None else np.inf)))
                try:   # below 0 the next step finds the liquid gone
                    smaller = math.isfinite(V_next) and V_next < V
                except TypeError:
                    smaller = False
                if not smaller:
                    status, reason = "failed", "the schedule gave no smaller volume"
                    message = (f"{type(schedule).__name__}.next_volume returned {V_next!r} at "
                               f"volume {V:.6g} (step {step}): need a number below it")
                    break
                prev = pos
                last_step = {"step": step, "volume": V, "droplet_radius": R,
                             "next_volume": V_next, "schedule": schedule.get_state()}
                # the state after this step, which a checkpoint holds: a stop inside the next
                # step must not save that step's kick draws, critical record or positions
                kept = (good, critical, anchor, rng.bit_generator.state)
                if writer and time.time() - saved_at >= CHECKPOINT_EVERY_S:
                    # between two steps, as an interrupt's: a killed run resumes from here
                    _save_checkpoint(out_dir, backend, last_step, kept, time.time() - t0, True,
                                     start_record)
                    write_running()
                    saved_at = time.time()
                if bar is not None:   # the postfix first: update() draws it, with this step's
                    bar.set_postfix(V=f"{V:.4g}", M=f"{row['second_moment']:.4f}",
                                    crit="yes" if critical else "no", refresh=False)
                    bar.update(1)
            else:
                reason = AT_CAP
                status = "failed"   # the end test has not fired: not a final cluster
                # (the settings' cap: an engine's own, e.g. the Evolver's max_steps option,
                # is not raised by a larger settings.max_steps)
                at_cap = hook("max_steps") is None
                if critical is None:   # still floating
                    reason += " before the critical volume"
                    message = (f"the cap of {max_steps} volume steps (max_steps) was reached "
                               f"before the critical volume, at volume {V:.6g}")
                else:
                    reason += " before the end test"
                    message = (f"the cap of {max_steps} volume steps (max_steps) was reached "
                               f"after the critical volume, at volume {V:.6g}, before the "
                               f"packing stayed unchanged while the volume fell by "
                               f"{end_ratio:g}: the last packing is not a final cluster")
            body_done = True
        finally:
            if bar is not None:
                bar.close()
            # an exception of this run's own (not one its caller is handling) ended it
            raised = None if body_done else sys.exc_info()[0]
            if raised is not None and status == "completed":   # inside a step
                status, reason = "interrupted", "interrupted"
                message = f"stopped inside a step ({raised.__name__}) at volume {V:.6g}"
            result, extras = make_result(status, reason, message)
            unchecked = None   # what stopped the Hessian check: raised once final.json is written
            if (status == "completed" and frames and raised is None
                    and hook("forces") and not engine_end):
                try:
                    if not droplet_loaded:
                        backend.set_droplet(state)
                    result.stability = final_stability(backend, good, colloids)
                except BaseException as e:   # e.g. a second Ctrl-C
                    unchecked = e
            try:
                if writer:
                    writer.close()
                    if status == "interrupted" or raised is not None:
                        result.status = "interrupted"
                    if result.status == "interrupted" and not frames and not resume:
                        # a new run stopped before its first frame: nothing was computed, so
                        # none of its files is kept (they had been kept, final.json at times
                        # not yet written, and the same command refused the folder)
                        writer.remove()
                        remove_made_folders(made)
                        result.paths = {}
                    else:
                        # final.json first: a kill before the checkpoint is written or
                        # removed leaves the earlier checkpoint, consistent with its frames
                        writer.write_final({**result.to_json(), **extras})
                    if result.status == "interrupted" or at_cap:
                        # (at the cap: the state after its last step, as a stop before the
                        # next one keeps it; a resume with a larger max_steps goes on there)
                        if frames and last_step is not None:
                            # (a resumed run stopped before its first step keeps its
                            # checkpoint as it is: nothing was done since)
                            # the backend's own state only after a clean stop between two steps
                            _save_checkpoint(out_dir, backend, last_step, kept, result.wall_s,
                                             raised is None, start_record)
                    else:
                        ends = (CHECKPOINT_JSON, CHECKPOINT_OPENMM, CHECKPOINT_OPENMM + ".tmp",
                                *hook("checkpoint_files", ()))
                        for f in ends:
                            if os.path.exists(os.path.join(out_dir, f)):
                                os.unlink(os.path.join(out_dir, f))
            finally:
                if hook("close"):   # after the checkpoint: save_state may need the engine
                    backend.close()
            if unchecked is not None:
                raise unchecked
    result.signal = stop.signum
    return result


def final_relaxation(last_frame, tolerance):
    """``{"max_force", "tolerance", "met"}`` of the last recorded frame: its largest force
    (gamma_D a) against the tolerance its relaxation had to meet (``force_tol``, raised to the
    measured rounding noise on a single-precision platform). ``met`` is False where the step
    ended at the round limit instead (e.g. the frozen packing of a large droplet far below
    V_c). None without a frame or where the engine reports no force (Surface Evolver)."""
    if last_frame is None or not math.isfinite(last_frame["max_force"]):
        return None
    f = float(last_frame["max_force"])
    return {"max_force": f, "tolerance": float(tolerance), "met": f < float(tolerance)}


#: A Hessian eigenvalue below -NEGATIVE_CURVATURE (gamma_D) makes the final state a saddle.
NEGATIVE_CURVATURE = 1e-2


def final_stability(backend, pos, colloids):
    """``{"lowest_eigenvalue", "n_negative", "minimum"}`` of the final packing, or None.

    The Hessian spectrum (:func:`omm_colloid.stability.hessian_spectrum`, rotations removed,
    steps ``h = 1e-6 L``, L = :func:`length_scale`) at the last droplet state, for
    ``N <= stability.MAX_N``; on a single-precision platform
    the backend's analytic ``hessian(pos)`` instead of differences of its forces.
    ``minimum`` is False when an eigenvalue is below ``-NEGATIVE_CURVATURE``: the minimiser
    stopped on a saddle.
    """
    from .stability import MAX_N, hessian_spectrum, spectrum
    if colloids.n > MAX_N or colloids.n < 2:
        return None
    if getattr(backend, "single_precision", False) and hasattr(backend, "hessian"):
        w = spectrum(backend.hessian(pos), pos)      # differences of float forces are noise
    else:
        w = hessian_spectrum(backend.forces, pos, h=1e-6 * length_scale(colloids))
    backend.set_positions(pos)
    neg = int(np.sum(w < -NEGATIVE_CURVATURE))
    return {"lowest_eigenvalue": float(w[0]), "n_negative": neg, "minimum": neg == 0}


def _save_checkpoint(out_dir, backend, last_step, kept, wall_s, clean=True, start=None):
    """Protocol state after the last written frame (JSON, exact floats) + OpenMM checkpoint,
    or the backend's own state (hook ``save_state(out_dir)``) when the run stopped cleanly
    between two steps (``clean``); else any older backend state there is removed. ``kept``:
    ``(positions, critical, anchor, rng state)`` after that step. ``start``: the record of a
    given start (``dry(start=)``), so that the resumed run's final.json keeps it. A Context in
    units of L != 1 that stopped cleanly has its own positions saved (``context_positions``,
    units of L), which the resumed run continues from, as the straight run does.

    checkpoint.json is written last and holds the SHA-1 of each of the other files (``files``):
    a run killed while it wrote them resumes from checkpoint.json's own positions
    (:func:`_load_checkpoint`), not from a half-written or newer file."""
    from .output import write_json
    pos, critical, anchor, rng_state = kept
    data = dict(last_step, positions=np.asarray(pos).tolist(), critical=critical,
                anchor=None if anchor is None else [np.asarray(anchor[0]).tolist(), anchor[1],
                                                    anchor[2]],
                rng=rng_state, wall_s=wall_s, start=start)
    names = []
    ctx = _checkpoint_context(backend)
    if ctx is None and clean and getattr(backend, "length", 1.0) != 1.0:
        st = backend.context.getState(getPositions=True)
        data["context_positions"] = st.getPositions(asNumpy=True)._value.tolist()
    if ctx is not None:
        backend.set_positions(pos)
        path = os.path.join(out_dir, CHECKPOINT_OPENMM)
        with open(path + ".tmp", "wb") as fh:
            fh.write(ctx.createCheckpoint())
        os.replace(path + ".tmp", path)
        names.append(CHECKPOINT_OPENMM)
    if getattr(backend, "save_state", None):
        for f in getattr(backend, "checkpoint_files", ()):
            if os.path.exists(os.path.join(out_dir, f)):
                os.unlink(os.path.join(out_dir, f))
        if clean:
            backend.save_state(out_dir)
            names += [f for f in backend.checkpoint_files if os.path.exists(os.path.join(out_dir, f))]
    data["files"] = {f: _sha1(os.path.join(out_dir, f)) for f in names}
    write_json(os.path.join(out_dir, CHECKPOINT_JSON), data)


def _checkpoint_context(backend):
    """The OpenMM Context whose checkpoint.chk a checkpoint writes and loads, or None. None
    too for a Context in units of L != 1: there checkpoint.json's positions (a) alone, since
    moving the Context to them would round each by an ulp (a run would depend on when it
    checkpoints) and an earlier version's chk holds positions and eps_rep in units of a."""
    if getattr(backend, "length", 1.0) != 1.0:
        return None
    return getattr(backend, "context", None)


def _sha1(path):
    import hashlib
    with open(path, "rb") as fh:
        return hashlib.sha1(fh.read()).hexdigest()


def read_frames(out_dir, first=None):
    """The rows of a run's frames.csv as dicts of numbers (``frame``, ``n_contacts`` int; an
    empty field, a column added after the row was written, is nan); ``first``: only the
    first that many rows (:func:`omm_colloid.output.read_frame_rows`). ValueError naming
    the file and line where a field is not a number."""
    frames = []
    for i, r in enumerate(read_frame_rows(out_dir, first)):
        try:
            frames.append({k: (int(v) if k in ("frame", "n_contacts") else
                               float(v) if v else math.nan) for k, v in r.items()})
        except (TypeError, ValueError) as e:
            raise ValueError(f"{os.path.join(out_dir, 'frames.csv')}: line {i + 2} is not "
                             f"numbers ({e})") from None
    return frames


def off_droplet_summary(frames):
    """final.json's ``off_droplet``: the frames in which a sphere's surface no longer met the
    spherical droplet's (frames.csv ``off_droplet`` > 0: a sphere pushed beyond ``R + a_i``
    by its neighbours, or wholly inside the liquid), where the linear law is extrapolated: at
    high contact angles a sphere can move out only ~``a (1 - cos(180 - theta))`` before
    (0.015 a at 170 deg), and the full surface (Surface Evolver engine) lets go of it there.
    ``{"frames", "first_frame", "max"}`` (max in a; None when no frame had one); None for
    a run without the column (the Surface Evolver engine's, whose surface deforms and lets go
    of a sphere by its own test; a run from before the column)."""
    vals = [(f["frame"], f.get("off_droplet", math.nan)) for f in frames]
    if not any(math.isfinite(v) for _, v in vals):
        return None
    off = [(i, v) for i, v in vals if v > 0.0]
    return {"frames": len(off), "first_frame": off[0][0] if off else None,
            "max": max(v for _, v in off) if off else None}


def _missing_file(e):
    """:class:`CheckpointDamaged`'s line for a file of the run that a resume found missing
    (``e``: the FileNotFoundError naming it)."""
    return f"cannot resume: {os.path.basename(e.filename)} is missing"


def damage_reason(e):
    """What a reader of a damaged record raised, as a few words: ``no 'key'`` for a missing
    field (KeyError), else the error's first line."""
    return f"no {e}" if isinstance(e, KeyError) else (str(e).splitlines() or [""])[0]


def _check_checkpoint(ck, n):
    """Raise ValueError (one line) unless ``ck`` (checkpoint.json) has the fields a resume
    reads, of the right kinds: a step, a shrinking finite volume, ``n`` finite positions."""
    json_object(ck, "a checkpoint's")
    step = ck.get("step")
    if not isinstance(step, int) or isinstance(step, bool) or step < 0:
        raise ValueError(f"step {step!r}")
    for key in ("volume", "droplet_radius", "next_volume"):
        v = ck.get(key)
        if not (isinstance(v, (int, float)) and math.isfinite(v)
                and (v > 0 or key == "next_volume")):   # (below 0: the liquid runs out)
            raise ValueError(f"{key} {v!r}")
    if not ck["next_volume"] < ck["volume"]:
        raise ValueError(f"next_volume {ck['next_volume']!r} is not below volume "
                         f"{ck['volume']!r}")
    pos = np.asarray(ck.get("positions"), dtype=float)
    if pos.shape != (n, 3) or not np.all(np.isfinite(pos)):
        raise ValueError(f"positions of shape {pos.shape}, need finite ({n}, 3)")
    if not isinstance(ck.get("files", {}), dict):
        raise ValueError(f"files {ck['files']!r}")


def _load_checkpoint(out_dir, backend, n):
    """Read a checkpoint: protocol state, frames.csv rows (truncated to it), backend state."""
    import json
    path = os.path.join(out_dir, CHECKPOINT_JSON)
    if not os.path.exists(path):
        raise FileNotFoundError(f"--resume {out_dir}: no checkpoint ({CHECKPOINT_JSON}) there")
    with open(path) as fh:
        ck = json.load(fh)
    _check_checkpoint(ck, n)
    # frames written after the checkpoint (a resumed run killed without a checkpoint of its
    # own, a row a crash left half written) are not read here and are dropped by
    # RunWriter(keep_frames=), so the run is redone from it
    frames = read_frames(out_dir, first=ck["step"] + 1)
    if [f["frame"] for f in frames] != list(range(ck["step"] + 1)):
        # cut short or edited: appending would glue rows and cut the DCD to match
        raise ValueError(f"frames.csv holds {len(frames)} frames up to the checkpoint's step "
                         f"{ck['step']}, not frames 0..{ck['step']}")

    def intact(name):   # written with this checkpoint.json (older ones record no files)
        path = os.path.join(out_dir, name)
        return os.path.exists(path) and ("files" not in ck or ck["files"].get(name) == _sha1(path))

    ctx = _checkpoint_context(backend)
    if ctx is not None and intact(CHECKPOINT_OPENMM):
        with open(os.path.join(out_dir, CHECKPOINT_OPENMM), "rb") as fh:
            ctx.loadCheckpoint(fh.read())
    elif "context_positions" in ck and getattr(backend, "length", 1.0) != 1.0:
        backend.context.setPositions(np.asarray(ck["context_positions"]))
    else:
        backend.set_positions(np.asarray(ck["positions"]))
        if getattr(backend, "load_state", None):
            if all(intact(f) for f in getattr(backend, "checkpoint_files", ())):
                backend.load_state(out_dir)
            else:   # a fresh mesh, as after a stop inside a step
                print(f"omm-colloid: {out_dir} holds no saved state of the engine (the run was "
                      "stopped inside a step): it resumes on a fresh one around the "
                      "checkpoint's spheres, which is not the uninterrupted run",
                      file=sys.stderr)
    return ck, frames
