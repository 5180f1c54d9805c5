"""Trajectory analysis of drying runs with MDAnalysis (``AnalysisBase`` subclasses).

A run's ``topology.pdb`` + ``trajectory.dcd`` hold Angstrom, 1 a = 10 A (OpenMM nm stands for a);
every class here converts back with :data:`ANGSTROM_PER_A` and reports lengths in units of a.
The droplet centre is the origin of the simulation box.

- :class:`SecondMoment`: ``M = sum_i |r_i - r_0|^2`` (a^2, summed, not averaged; ``r_0`` the
  centroid, :func:`omm_colloid.packing.second_moment`) and the radius of gyration
  ``R_g = sqrt(M / N)`` (a), per frame.
- :class:`Contacts`: the contact pairs of every frame, by
  :func:`omm_colloid.packing.contact_pairs`: centre distance below ``(1 + tol)(a_i + a_j)`` with
  ``tol`` = :data:`omm_colloid.packing.CONTACT_TOLERANCE` = 1 % of d0 (where the excluded-volume
  force is cut off: it is 0 at that gap and ~2e-4 gamma_D a at 0.1 %). In the simulated critical packings of N = 4..29
  (``runs/table1.py``) the counted pairs sit at gaps of 4e-4 to 9.3e-3 d0 (below 1.2e-3 for
  N <= 18) and the nearest uncounted pair at 1.0e-2 d0 or more, so for N >= 19 the count
  depends on the tolerance (README, Table 1).
- :class:`AngularPacking`: the packing seen from the droplet centre: directions ``e_i``,
  minimal angular separation ``min_{i<j} acos(e_i . e_j)`` (degrees), half-angles of the circles
  of influence ``psi_i = asin(a_i / |r_i|)`` (equal to
  :func:`omm_colloid.geometry.influence_angle` on the undeformed interface, where
  ``|r_i| = d_i(R)``), their coverage ``sum_i (1 - cos psi_i) / 2`` of the sphere, and the
  smallest circle gap ``min_{i<j} [theta_ij - (psi_i + psi_j)]`` (degrees; 0 when two circles
  touch, which for identical spheres on the interface is when they touch; spheres at unequal
  depths, of other radii or contact angles, touch at a negative gap (e.g. -15 deg for 30 and
  150 deg at R = 4 a), so it is no contact criterion for them: :class:`Contacts` is).

Example
-------
>>> import MDAnalysis as mda                                    # doctest: +SKIP
>>> u = mda.Universe("run/topology.pdb", "run/trajectory.dcd")  # doctest: +SKIP
>>> SecondMoment(u.atoms).run().results.second_moment           # doctest: +SKIP
"""
from __future__ import annotations

import contextlib
import gc
import os
import sys
import warnings

import numpy as np
from MDAnalysis.analysis.base import AnalysisBase
from scipy.spatial import cKDTree

from .output import (PDB_FIELD_ERROR, UNENDED, check_folder_path, final_spheres_problem,
                     pdb_field_error, read_final, read_frame_rows)
from .packing import CONTACT_TOLERANCE, DENSE_MAX, contact_pairs, second_moment
from .ranges import number_in, parse_float, shown_value
from .system import check_radii

__all__ = ["ANGSTROM_PER_A", "SecondMoment", "Contacts", "AngularPacking", "angle_and_circle_gap",
           "load_run", "analyze_run", "ANALYSIS_COLUMNS", "load_run_frames", "start_from_run",
           "StartError", "NoFrames"]

#: DCD/PDB length unit per unit of a (OpenMM nm = a, written as Angstrom).
ANGSTROM_PER_A = 10.0

#: Columns of ``analysis.csv`` (units: -, a^2, a, count, deg, deg, fraction of the sphere).
ANALYSIS_COLUMNS = ["frame", "second_moment", "radius_of_gyration", "n_contacts",
                    "min_angle_deg", "min_circle_gap_deg", "coverage"]


def _positions_a(atomgroup):
    return atomgroup.positions.astype(float) / ANGSTROM_PER_A


class _SphereAnalysis(AnalysisBase):
    """An ``AnalysisBase`` over the spheres of ``atomgroup``: an MDAnalysis AtomGroup of at
    least ``min_spheres`` atoms, or a Universe (its atoms); TypeError (one line naming what
    was given) for anything else (a list had been an AttributeError from deep inside),
    ValueError for too few atoms. The one check of the analysis classes' atoms."""

    #: the fewest atoms the analysis takes
    min_spheres = 1

    def __init__(self, atomgroup, **kwargs):
        from MDAnalysis import AtomGroup, Universe
        if isinstance(atomgroup, Universe):
            atomgroup = atomgroup.atoms
        if not isinstance(atomgroup, AtomGroup):
            raise TypeError(f"{type(self).__name__}: need an MDAnalysis AtomGroup (u.atoms) or "
                            f"Universe, got {type(atomgroup).__name__}: "
                            f"{shown_value(atomgroup)}")
        if atomgroup.n_atoms < self.min_spheres:
            raise ValueError(f"{type(self).__name__}: need at least {self.min_spheres} "
                             f"atom{'s' * (self.min_spheres > 1)}, the AtomGroup has "
                             f"{atomgroup.n_atoms}")
        super().__init__(atomgroup.universe.trajectory, **kwargs)
        self._ag = atomgroup


class SecondMoment(_SphereAnalysis):
    """Second moment and radius of gyration of an AtomGroup, per frame.

    ``M = sum_i |r_i - r_0|^2`` (a^2), ``R_g = sqrt(M / N)`` (a). Results:
    ``results.second_moment`` and ``results.radius_of_gyration``, arrays over frames.
    """

    _analysis_algorithm_is_parallelizable = True

    @classmethod
    def get_supported_backends(cls):
        return ("serial", "multiprocessing", "dask")

    def _prepare(self):
        self.results.second_moment = np.zeros(self.n_frames)

    def _single_frame(self):
        self.results.second_moment[self._frame_index] = second_moment(_positions_a(self._ag))

    def _conclude(self):
        self.results.radius_of_gyration = np.sqrt(self.results.second_moment / self._ag.n_atoms)

    def _get_aggregator(self):
        from MDAnalysis.analysis.results import ResultsGroup
        return ResultsGroup(lookup={"second_moment": ResultsGroup.ndarray_hstack,
                                    "radius_of_gyration": ResultsGroup.ndarray_hstack})


class Contacts(_SphereAnalysis):
    """Contact pairs per frame (see the module docstring for the criterion).

    Parameters
    ----------
    atomgroup : AtomGroup or Universe
    radii : float or (N,) array, optional
        Sphere radii in units of a: one for every sphere, or N of them, each a number within
        ``system.RADIUS_RANGE`` (else ValueError in one line,
        :func:`~omm_colloid.system.check_radii`; NaN or -1 had found 0 contacts). Default
        (None): the radii that ``dry``'s ``topology.pdb`` holds in its B-factor column
        (:func:`topology_radii`), else 1 a for every sphere.
    tol : float
        Relative gap counted as contact (default ``CONTACT_TOLERANCE`` = 0.01), at least 0.

    Results: ``results.pairs`` (list of ``(n_c, 2)`` int arrays), ``results.n_contacts``.
    """

    def __init__(self, atomgroup, radii=None, tol=CONTACT_TOLERANCE, **kwargs):
        super().__init__(atomgroup, **kwargs)
        self.radii = _given_or_topology_radii(radii, self._ag)
        self.tol = number_in(tol, "tol", lo=0.0, lo_in=True)

    def _prepare(self):
        self.results.pairs = []

    def _single_frame(self):
        self.results.pairs.append(contact_pairs(_positions_a(self._ag), self.radii, self.tol))

    def _conclude(self):
        self.results.n_contacts = np.array([len(p) for p in self.results.pairs], dtype=int)


class AngularPacking(_SphereAnalysis):
    """The circle packing on the droplet seen from its centre (the origin), per frame.

    Results (arrays over frames): ``min_angle_deg`` (smallest angle between two directions),
    ``min_circle_gap_deg`` (``min theta_ij - psi_i - psi_j``), ``coverage``
    (``sum (1 - cos psi_i) / 2``); ``directions`` (``(n_frames, N, 3)`` unit vectors) and
    ``psi_deg`` (``(n_frames, N)``, circle half-angles ``asin(a_i / |r_i|)``). ``radii``
    (a): as for :class:`Contacts` (default: the topology's, else 1 a). At least 2 spheres;
    a sphere at the origin (no direction) is a ValueError naming its frame.
    """

    min_spheres = 2   # (one had been NumPy's "zero-size array to reduction operation")

    def __init__(self, atomgroup, radii=None, **kwargs):
        super().__init__(atomgroup, **kwargs)
        self.radii = _given_or_topology_radii(radii, self._ag)

    def _prepare(self):
        n, f = self._ag.n_atoms, self.n_frames
        self.results.directions = np.zeros((f, n, 3))
        self.results.psi_deg = np.zeros((f, n))
        self.results.min_angle_deg = np.zeros(f)
        self.results.min_circle_gap_deg = np.zeros(f)
        self.results.coverage = np.zeros(f)

    def _single_frame(self):
        r = _positions_a(self._ag)
        dist = np.linalg.norm(r, axis=1)
        if not np.all(dist > 0):   # (it had given NaN angles without a word)
            k = int(np.argmin(np.where(np.isnan(dist), -1.0, dist)))
            raise ValueError(f"AngularPacking: frame {self._ts.frame}: sphere {k} at "
                             f"{np.round(r[k], 6).tolist()} a has no direction from the droplet "
                             "centre (the origin)")
        e = r / dist[:, None]
        psi = np.arcsin(np.clip(self.radii / dist, -1.0, 1.0))
        theta, gap = angle_and_circle_gap(e, psi)
        k = self._frame_index
        self.results.directions[k] = e
        self.results.psi_deg[k] = np.rad2deg(psi)
        self.results.min_angle_deg[k] = np.rad2deg(theta)
        self.results.min_circle_gap_deg[k] = np.rad2deg(gap)
        self.results.coverage[k] = float(np.sum(1.0 - np.cos(psi)) / 2.0)


def angle_and_circle_gap(e, psi):
    """``(min theta_ij, min theta_ij - psi_i - psi_j)`` over the pairs i < j (radians) of the
    unit directions ``e`` (N, 3) and circle half-angles ``psi`` (N,).

    Up to ``packing.DENSE_MAX`` directions from all pairs; above, from a cKDTree (O(N) time and
    memory): the nearest neighbour of every direction gives the smallest angle and a first gap
    g0, and a pair with a smaller gap lies within ``g0 + 2 max(psi)`` of each other. The dense
    matrix had cost 2.5 s and 2.4 GB per frame at N = 1e4 (``omm-colloid analyze``)."""
    n = len(e)
    if n <= DENSE_MAX:
        i, j = np.triu_indices(n, 1)
        th = np.arccos(np.clip(e @ e.T, -1.0, 1.0))[i, j]
        return float(th.min()), float((th - psi[i] - psi[j]).min())
    tree = cKDTree(e)
    chord, nn = tree.query(e, k=2)
    th_nn = 2.0 * np.arcsin(np.minimum(1.0, chord[:, 1] / 2.0))
    gap = float(np.min(th_nn - psi - psi[nn[:, 1]]))
    reach = gap + 2.0 * float(psi.max())
    if reach > 0.0:
        cand = tree.query_pairs(2.0 * np.sin(min(reach, np.pi) / 2.0) * (1.0 + 1e-9) + 1e-12,
                                output_type="ndarray")
        if len(cand):
            i, j = cand[:, 0], cand[:, 1]
            th = 2.0 * np.arcsin(np.minimum(1.0, np.linalg.norm(e[i] - e[j], axis=1) / 2.0))
            gap = min(gap, float(np.min(th - psi[i] - psi[j])))
    return float(th_nn.min()), gap


def _read_final(run_dir):
    """The run's final.json as a dict; ``{}`` where there is none (a run killed before it
    wrote one). Raises ValueError (one line) for one that is not JSON: its radii and frame
    count are not to be guessed."""
    return read_final(run_dir, strict=True) or {}


class NoFrames(ValueError):
    """A run folder whose run wrote no frame (it failed or was stopped before its first):
    :func:`load_run` says so rather than that its empty DCD cannot be read."""


def load_run(run_dir, final=None):
    """MDAnalysis Universe of a run folder (``topology.pdb`` + ``trajectory.dcd``).

    ``final``: the run's final.json, where the caller has read it already. Raises
    ``FileNotFoundError`` when the folder does not hold a run, :class:`NoFrames` for a run
    without frames, and ValueError (one line naming the file) when topology.pdb or
    trajectory.dcd cannot be read, topology.pdb does not hold final.json's spheres,
    final.json is not JSON or its radii or contact angles are damaged
    (:func:`~omm_colloid.output.final_spheres_problem`), or the DCD does not hold the frames final.json records: fewer
    (a truncated file), or more where the run has ended (the files of two runs). A run still
    going, or killed after a checkpoint (status "running"), or stopped when its frames.csv
    could not be written ("interrupted"), may hold frames its final.json does not count.
    """
    import MDAnalysis as mda

    check_folder_path(run_dir, "run_dir")
    top = os.path.join(run_dir, "topology.pdb")
    traj = os.path.join(run_dir, "trajectory.dcd")
    missing = [os.path.basename(p) for p in (top, traj) if not os.path.isfile(p)]
    if missing:
        raise FileNotFoundError(f"{run_dir}: not a drying run (missing {', '.join(missing)})")
    fin = _read_final(run_dir) if final is None else final
    recorded = fin.get("n_frames")
    if not (isinstance(recorded, int) and not isinstance(recorded, bool)):
        recorded = None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # element-less atoms, no box: expected
        u = _read_with(top, lambda: mda.Universe(top))
        n = fin.get("n_particles")
        if isinstance(n, int) and u.atoms.n_atoms != n:
            raise ValueError(f"{top} holds {u.atoms.n_atoms} spheres, final.json {n}")
        problem = final_spheres_problem(fin, u.atoms.n_atoms)
        if problem:
            raise ValueError(f"{os.path.join(run_dir, 'final.json')} is damaged: {problem}")
        try:
            _read_with(traj, lambda: u.load_new(traj, format="DCD"))
        except ValueError:
            if recorded == 0:   # (MDAnalysis cannot open a DCD without frames)
                raise NoFrames(f"{run_dir}: the run has no frames (final.json: status "
                               f"{fin.get('status')!r}, 0 frames)") from None
            raise
    held = u.trajectory.n_frames
    if recorded is not None and (held < recorded or held > recorded
                                 and fin.get("status") not in UNENDED):
        raise ValueError(f"{traj} holds {held} frames, final.json records {recorded}: " + (
            "the file is truncated" if held < recorded else
            f"they are not the files of one run (its status is {fin.get('status')!r})"))
    return u


def _read_with(path, read):
    """``read()``; any reader's error (ValueError, OSError, struct.error, ...) as a one-line
    ValueError naming ``path``."""
    try:
        return read()
    except Exception as e:
        raise ValueError(" ".join(f"{path} is not readable ({type(e).__name__}: {e})"
                                  .split())) from None


def load_run_frames(run_dir, final=None):
    """``(rows, universe)`` of a run folder: frames.csv as a list of dicts of strings and
    :func:`load_run`'s Universe (positions in a: ``u.atoms.positions / 10``)."""
    return read_frame_rows(run_dir), load_run(run_dir, final)


class StartError(ValueError):
    """A start that :func:`start_from_run` cannot take; ``option`` names what is wrong:
    ``"start-from"`` (the folder or frame) or ``"start-above-critical"`` (the volume factor)."""

    def __init__(self, option, message):
        super().__init__(f"{option}: {message}")
        self.option, self.message = option, message


def start_from_run(run_dir, n, frame=None, above_critical=None, radii=None,
                   contact_angles=None):
    """``(positions (n, 3) in a, droplet radius in a, info)``: a frame of the run in ``run_dir``
    to begin a drying at (``protocol.dry(start=)``; ``omm-colloid dry --start-from``).

    ``frame``: its index (negative: from the end; default the last); or ``above_critical`` X:
    the last frame whose volume is at least X times the run's critical volume (final.json).
    ``radii``: this run's sphere radii (a), which must be the run's (its final.json), else
    its frames would overlap or float apart; ``contact_angles``: this run's (degrees), which
    must be those of the run's final.json where it records them, else its spheres sit at
    other distances from the droplet centre (the Surface Evolver engine had meshed such a
    frame as a jammed one, the OpenMM engine relaxed it as given). ``info`` = {"from"
    (absolute folder), "frame", "volume"}. Raises :class:`StartError` (one line) for a folder
    without frames, a wrong sphere count, other radii or contact angles, a frame out of
    range, X not positive, no critical volume or no frame above X V_c, or both ``frame`` and
    X, and for damaged files (final.json, frames.csv, topology.pdb, trajectory.dcd: not
    readable, wrong types), naming the file.
    """
    import math

    if frame is not None and above_critical is not None:
        raise StartError("start-above-critical", "give it or a FRAME in --start-from, not both")
    error = None
    with _quiet_failed_readers():   # a reader that failed is freed here, without a traceback
        try:
            fin = _read_final(run_dir)
            rows = read_frame_rows(run_dir)
        except (OSError, ValueError) as e:
            error = str(e)
        else:
            try:
                u = load_run(run_dir, fin)
            except (FileNotFoundError, ValueError) as e:   # missing, unreadable, cut short
                error = str(e)
    if error is not None:
        raise StartError("start-from", " ".join(
            f"{run_dir} is not a run folder with frames ({error})".split()))
    n_frames = min(len(rows), len(u.trajectory))
    if u.atoms.n_atoms != n:
        raise StartError("start-from", f"{run_dir} has {u.atoms.n_atoms} spheres, this run {n}")
    if n_frames == 0:
        raise StartError("start-from", f"{run_dir} has no frames")
    for k in range(n_frames):   # the columns read below: a damaged or cut line is refused
        for col in ("volume", "droplet_radius"):
            v = rows[k].get(col)
            if not _is_finite(v):
                raise StartError("start-from", f"{os.path.join(run_dir, 'frames.csv')}: frame "
                                 f"{k}: " + (f"no {col}" if v is None else
                                             f"{col} {v!r} is not a number"))
    for what, unit, ours, theirs in (
            ("radius", " a", radii, None if radii is None else _run_radii(fin, u)[0]),
            ("contact angle", " deg", contact_angles, fin.get("contact_angles_deg"))):
        if ours is None or theirs is None:   # (a final.json without angles: not known)
            continue
        theirs, ours = np.asarray(theirs, dtype=float), np.asarray(ours, dtype=float)
        if not np.allclose(theirs, ours, rtol=1e-9, atol=0.0):
            k = int(np.argmax(np.abs(theirs - ours)))
            raise StartError("start-from", f"{run_dir}'s sphere {k} has {what} {theirs[k]:g}"
                             f"{unit}, this run's {ours[k]:g}{unit}: start from a run of the "
                             "same spheres")
    if above_critical is not None:
        try:
            x = parse_float(above_critical)   # (1_0 had been read as 10)
        except ValueError:
            x = float("nan")
        if not (math.isfinite(x) and x > 0):
            raise StartError("start-above-critical", f"{above_critical} is not a positive number")
        crit = fin.get("critical")
        if not crit:
            raise StartError("start-above-critical", f"the run in {run_dir} has no critical volume")
        vc = crit.get("volume") if isinstance(crit, dict) else None
        if not (isinstance(vc, (int, float)) and not isinstance(vc, bool) and _is_finite(vc)):
            raise StartError("start-from", f"{os.path.join(run_dir, 'final.json')}: critical "
                             + (f"volume {vc!r} is not a number" if isinstance(crit, dict)
                                else f"{crit!r} is not an object"))
        ks = [k for k in range(n_frames) if float(rows[k]["volume"]) >= x * crit["volume"]]
        if not ks:
            raise StartError("start-above-critical", f"no frame of {run_dir} has a volume of at "
                             f"least {x:g} x {crit['volume']:.6g}")
        frame = ks[-1]
    frame = -1 if frame is None else int(frame)
    if not -n_frames <= frame < n_frames:
        raise StartError("start-from", f"frame {frame}: {run_dir} has frames 0..{n_frames - 1}")
    frame %= n_frames
    u.trajectory[frame]
    info = {"from": os.path.abspath(run_dir), "frame": frame,
            "volume": float(rows[frame]["volume"])}
    return _positions_a(u.atoms).copy(), float(rows[frame]["droplet_radius"]), info


def _is_finite(text):
    """``float(text)`` is a finite number."""
    import math
    try:
        return math.isfinite(float(text))
    except (TypeError, ValueError):
        return False


@contextlib.contextmanager
def _quiet_failed_readers():
    """Silence Python's "Exception ignored in __del__" report while a run is read: a
    ``MDAnalysis.Universe`` that fails on a corrupt DCD leaves its reader half built, and that
    reader's ``close()`` fails on the file it never opened when it is freed, which would print
    a traceback beside the one-line error. Reports from anything else still go through."""
    hook = sys.unraisablehook

    def quiet(unraisable):
        if not (getattr(unraisable.object, "__module__", None) or "").startswith("MDAnalysis."):
            hook(unraisable)

    sys.unraisablehook = quiet
    try:
        yield
    finally:
        gc.collect()
        sys.unraisablehook = hook


#: where :func:`_run_radii` found the radii (``analyze_run``'s ``radii_source``)
RADII_SOURCES = ("final.json", "topology.pdb B-factors", "none: radius 1 a")


def _run_radii(fin, u):
    """``(radii (a), source)`` of a run: final.json's (read as ``fin``; checked by
    :func:`load_run`), else the PDB's B-factor column (:func:`topology_radii`; the contacts
    are counted within 1 % of a_i + a_j), else 1 a for every sphere."""
    if "radii" in fin:
        return np.asarray(fin["radii"], dtype=float), RADII_SOURCES[0]
    radii = topology_radii(u.atoms)
    if radii is not None:
        return radii, RADII_SOURCES[1]
    return np.ones(u.atoms.n_atoms), RADII_SOURCES[2]


def topology_radii(atoms):
    """The sphere radii (a) that ``dry``'s ``topology.pdb`` holds in its B-factor column
    (radius in Angstrom, ``output.pdb_with_spheres``), read from an MDAnalysis AtomGroup, or
    None where the atoms are not this package's spheres (atom ``QC`` in residue ``COL``,
    ``system.make_topology``: another program's B-factors are no radii), the column is
    missing or any value is not such a radius (rounded by more than
    ``output.PDB_FIELD_ERROR``: zeros, as other PDB writers and older runs leave it; spheres
    below 0.005 a are too coarse, above 1e4 a do not fit)."""
    from .system import ATOM, RESIDUE
    try:
        ours = (all(str(x) == ATOM for x in atoms.names)
                and all(str(x) == RESIDUE for x in atoms.resnames))
        beta = np.asarray(atoms.tempfactors, dtype=float)
    except AttributeError:       # a topology without names or the column
        return None
    if not ours:
        return None
    if len(beta) and all(pdb_field_error(b) <= PDB_FIELD_ERROR for b in beta):
        return beta / 10.0
    return None


def _given_or_topology_radii(radii, atomgroup):
    """``radii`` checked (:func:`~omm_colloid.system.check_radii`), or where None the
    topology's (:func:`topology_radii`), else 1 a: the analysis classes' radii."""
    if radii is None:
        radii = topology_radii(atomgroup)
        if radii is None:
            radii = 1.0
    return check_radii(radii, atomgroup.n_atoms)


def analyze_run(run_dir):
    """All per-frame descriptors of a run folder, as a dict of lists (keys: ANALYSIS_COLUMNS).

    Radii come from ``final.json``, else from topology.pdb's B-factor column, else radius 1
    (``radii`` and ``radii_source``, one of :data:`RADII_SOURCES`, say which).
    """
    fin = _read_final(check_folder_path(run_dir, "run_dir"))
    u = load_run(run_dir, fin)
    ag = u.atoms
    radii, source = _run_radii(fin, u)
    m = SecondMoment(ag).run()
    c = Contacts(ag, radii).run()
    a = AngularPacking(ag, radii).run()
    return {"frame": list(range(m.n_frames)),
            "second_moment": m.results.second_moment.tolist(),
            "radius_of_gyration": m.results.radius_of_gyration.tolist(),
            "n_contacts": c.results.n_contacts.tolist(),
            "min_angle_deg": a.results.min_angle_deg.tolist(),
            "min_circle_gap_deg": a.results.min_circle_gap_deg.tolist(),
            "coverage": a.results.coverage.tolist(),
            "radii": radii.tolist(), "radii_source": source}
