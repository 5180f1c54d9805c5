"""Files of a drying run: topology.pdb, trajectory.dcd, frames.csv, final.json.

Positions are in units of ``a`` = OpenMM nm, so PDB and DCD hold Angstrom = ``10 a``; every
frame is flushed as it is written, so an interrupted run keeps all the frames it computed
(one CSV row per DCD frame). JSON and whole-file CSV are written atomically.
"""
from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import platform
import struct
import tempfile
import time
import weakref

import numpy as np
from openmm import app, unit

from .ranges import shown_value

__all__ = ["FRAME_COLUMNS", "RunWriter", "DCDWriter", "atomic_write_text", "write_json",
           "json_text", "json_object", "check_out_dir", "out_dir_problem", "folders_to_make",
           "remove_made_folders", "read_final", "final_spheres_problem", "read_frame_rows",
           "UNENDED", "FolderLock", "FolderBusy", "out_busy_problem", "check_folder_path"]

#: Columns of frames.csv (units: a^3, a, a^2, gamma_D a^2, gamma_D a, fraction of d0, count, a^2,
#: deg, a). ``off_droplet``: ``max_i (| |r_i| - R | - a_i)``, positive when a sphere's surface
#: no longer meets the spherical droplet's (the linear law is extrapolated for it there; nan
#: for the Surface Evolver engine, whose surface deforms).
FRAME_COLUMNS = ["frame", "volume", "droplet_radius", "second_moment", "energy", "max_force",
                 "max_overlap", "n_contacts", "free_area", "min_angle_deg", "off_droplet"]


def atomic_write_text(path, text):
    """Write ``text`` to ``path`` through a temporary file in the same folder, then rename."""
    d = os.path.dirname(os.path.abspath(path))
    with naming(path):   # (a full disk: the error names the file)
        fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-", suffix=os.path.basename(path))
    try:
        with naming(path), os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _jsonable(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.bool_):
        return bool(o)
    raise TypeError(f"not JSON serialisable: {type(o)}")


def _strict(o):
    if isinstance(o, dict):
        return {k: _strict(v) for k, v in o.items()}
    if isinstance(o, (list, tuple, np.ndarray)):
        return [_strict(v) for v in (o.tolist() if isinstance(o, np.ndarray) else o)]
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def json_text(obj, indent=None):
    """Strict JSON of ``obj``: NumPy arrays and scalars converted, NaN and infinities written
    as null (Python would write the bare tokens NaN and Infinity, which strict parsers,
    JavaScript's JSON.parse among them, refuse)."""
    return json.dumps(_strict(obj), indent=indent, default=_jsonable, allow_nan=False)


def write_json(path, obj):
    """Atomic, indented :func:`json_text`."""
    atomic_write_text(path, json_text(obj, indent=2) + "\n")


def out_dir_problem(path, overwrite=True, name="--out"):
    """What is wrong with ``path`` as an output folder, as a one-line message naming
    ``name`` (``--out``; ``out_dir`` for the API), or None. Creates nothing, so a command can
    check before any work or file:
    a path that is (or lies under) a file, a folder that cannot be made or written, a
    folder in which a run is still going (:func:`still_running`; even with ``overwrite``),
    and, unless ``overwrite``, an existing folder that is not empty."""
    if os.path.exists(path) and not os.path.isdir(path):
        return f"{name} {path}: exists and is not a folder"
    if not overwrite and os.path.isdir(path) and os.listdir(path):
        return f"{name} {path}: folder exists and is not empty (use --overwrite)"
    fin = read_final(path) if os.path.isdir(path) else None
    if fin is not None and still_running(fin):   # --overwrite would write into a live run
        pid = fin["running"]["pid"]
        return (f"{name} {path}: a run is still going there (pid {pid} on this machine): stop "
                f"it, or give another {name} (if pid {pid} is no drying, delete "
                f"{os.path.join(path, 'final.json')})")
    nearest = os.path.abspath(path)
    while not os.path.exists(nearest):
        nearest = os.path.dirname(nearest)
    if not os.path.isdir(nearest) or not os.access(nearest, os.W_OK):
        if nearest == os.path.abspath(path):   # there already ("cannot create it" had said)
            return f"{name} {path}: cannot write into it (not a writable folder)"
        return f"{name} {path}: cannot create it ({nearest} is not a writable folder)"
    return None


def own_folder_problem(path):
    """What is wrong with ``path`` as the ``--out`` of a command that writes many runs or
    tables (``sweep``, ``paper``, the run scripts), as one line naming ``--out``, or None:
    empty (it would write into the working folder), or the folder of a drying run (final.json
    and trajectory.dcd: its files would be mixed with that run's; ``dry --overwrite`` writing
    into a run's folder is another matter)."""
    if not path:
        return "--out: give a folder (it is empty)"
    if all(os.path.isfile(os.path.join(path, f)) for f in ("final.json", "trajectory.dcd")):
        return (f"--out {path}: holds a drying run (final.json, trajectory.dcd): give a folder "
                "of its own")
    return None


def out_busy_problem(path):
    """The one line of a ``sweep`` or ``paper`` whose ``--out`` another of them holds (its
    :class:`FolderLock`): either refuses the other, whose name it cannot know."""
    return (f"--out {path}: another omm-colloid sweep or paper is running in it (it holds the "
            "folder's lock): wait for it to end, or give another --out")


def still_running(fin):
    """Whether the run a final.json with status "running" records is still going: its
    process is alive on this machine. One recorded on another machine, or with this process's
    own pid (a reused pid, e.g. in a restarted container), is taken to be gone; so is every
    one on Windows, where ``os.kill(pid, 0)`` would end the process."""
    run = fin.get("running") or {}
    pid = run.get("pid")
    if (fin.get("status") != "running" or run.get("host") != platform.node()
            or os.name == "nt" or not isinstance(pid, int) or pid == os.getpid()):
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


class FolderBusy(ValueError):
    """:meth:`FolderLock.hold` on a folder that another drying holds (one line): the caller
    may wait and try again (a sweep leaves the run unrecorded), not a failure of the run."""


class FolderLock:
    """The run folders a drying writes into, each locked while it does (``fcntl.flock`` on
    the folder, exclusive, let go when the drying ends or its process dies, SIGKILL too): a
    second drying into a folder at the same time is refused instead of writing into the
    first one's files. final.json's "running" (:func:`still_running`) names a run only once
    it has started; two ``dry --resume DIR`` given at once had both passed that check and
    both appended their frames (frames.csv twice as long, a DCD no reader opens), both
    ending "completed". A context manager, whose exit lets go of every folder :meth:`hold`
    took. A process forked while a lock is held (``paper``'s pool workers) closes its copy
    of the descriptor at once (:func:`os.register_at_fork`), so that it does not keep the
    folder locked: a pool worker left waiting for ever by a parent killed with SIGKILL had
    held ``paper``'s --out locked, every later ``paper`` there refused. Where ``fcntl`` is
    missing (Windows) or a filesystem refuses locks, nothing is locked."""

    def __init__(self):
        self._fds = []

    def hold(self, path):
        """Lock the folder ``path``; :class:`FolderBusy` (a ValueError, one line) while
        another drying holds it."""
        try:
            import fcntl
        except ImportError:
            return
        try:
            fd = os.open(path, os.O_RDONLY)
        except OSError:   # (what cannot be read is refused by the writes that follow)
            return
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(fd)
            if isinstance(e, BlockingIOError):
                raise FolderBusy(f"another drying is writing into {path} (it holds the "
                                 "folder's lock): wait for it to end, or stop it") from None
            return
        self._fds.append(fd)
        _HELD_LOCKS.add(self)

    @property
    def held(self):
        """Whether this lock holds a folder (never where nothing can be locked)."""
        return bool(self._fds)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        while self._fds:
            os.close(self._fds.pop())
        _HELD_LOCKS.discard(self)
        return False


#: the :class:`FolderLock` objects holding a folder in this process
_HELD_LOCKS = weakref.WeakSet()


def _let_go_in_child():
    """In a process just forked: close the copies of the held folders' descriptors (the
    parent's locks stay held: a flock lasts while any copy of its descriptor is open)."""
    for lock in list(_HELD_LOCKS):
        for fd in lock._fds:
            try:
                os.close(fd)
            except OSError:
                pass
        lock._fds.clear()
    _HELD_LOCKS.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_let_go_in_child)


def check_out_dir(path, overwrite):
    """Create the output folder ``path`` after :func:`out_dir_problem`; raises ValueError with
    its one-line message (also when the folder cannot be made)."""
    problem = out_dir_problem(path, overwrite)
    if problem:
        raise ValueError(problem)
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:
        raise ValueError(f"--out {path}: cannot create it: {e.strerror}") from None


def folders_to_make(path):
    """The folders that making ``path`` creates (``os.makedirs``), deepest first, as real
    absolute paths: ``path`` and its missing parents, and with ``..`` in ``path`` every missing
    folder it passes through (``a/../b/c`` makes ``a`` too), ``..`` after an existing symlink
    taken from the symlink's target as the system does; none where it exists. With
    :func:`remove_made_folders`, a command that fails after making its output folder removes
    them again while still empty (``os.path.abspath`` had dropped ``a/..`` and a symlink's
    target, so such folders stayed behind)."""
    made = []
    cur = os.getcwd() if not os.path.isabs(path) else os.sep
    for part in os.path.normcase(path).split(os.sep):
        if part in ("", os.curdir):
            continue
        if part == os.pardir:
            # from where the folder really is (a symlink's target) while it exists
            cur = os.path.dirname(cur if cur in made else os.path.realpath(cur))
            continue
        cur = os.path.join(cur, part)
        if cur not in made and not os.path.lexists(cur):
            made.append(cur)
    return made[::-1]


def remove_made_folders(made):
    """Remove the folders :func:`folders_to_make` listed, deepest first, while they are empty
    (a folder holding anything, e.g. a finished case's file, is kept, and its parents; only
    empty folders are removed, so one that is not empty is passed over, not a stop: those of
    ``a/../b/c`` are two branches)."""
    for d in made:
        try:
            os.rmdir(d)
        except OSError:
            pass


class DCDWriter:
    """Append-only CHARMM DCD writer, vectorised: one ``write`` per frame, flushed.

    The bytes are those of ``openmm.app.DCDFile`` for a non-periodic topology (little-endian
    CHARMM header, frame count and last step updated in the header at every frame, X, Y, Z
    as float32 records in Angstrom, 1 nm = 10 A), so OpenMM can append to it and MDAnalysis, mdtraj
    and VMD read it. OpenMM's writer converts coordinates in a Python loop (11 ms per frame at
    N = 1e4); this one costs one ``astype`` and three writes per frame (OPENMM_NOTES.md; the
    library writers of MDAnalysis and mdtraj cannot append, which a resumed run needs).

    Parameters
    ----------
    fh : binary file object
        Opened ``"wb"`` (new file) or ``"r+b"`` (``append=True``: the header is checked and the
        frame count read from it).
    n_atoms : int
        Atoms per frame.
    append : bool
        Continue an existing file instead of writing a header.
    """

    def __init__(self, fh, n_atoms, append=False, keep_frames=None):
        self._fh = fh
        self.n_atoms = int(n_atoms)
        self._record = struct.pack("<i", 4 * self.n_atoms)
        self._frame_bytes = 3 * (4 * self.n_atoms + 8)   # X, Y, Z records with their markers
        if append:
            fh.seek(0, os.SEEK_SET)
            magic = fh.read(8)
            if magic[4:8] != b"CORD" or struct.unpack("<i", magic[:4])[0] != 84:
                raise ValueError("cannot append to a file with an invalid DCD header")
            try:   # (a header cut short had been a struct.error, a traceback)
                self.n_frames = struct.unpack("<i", fh.read(4))[0]
                fh.seek(92, os.SEEK_SET)
                comments = struct.unpack("<i", fh.read(4))[0]
                fh.seek(104 + comments, os.SEEK_SET)
                n = struct.unpack("<i", fh.read(4))[0]
            except (struct.error, ValueError, OSError):   # (OSError: a seek before 0)
                raise ValueError("cannot append to a file with an invalid DCD header "
                                 "(cut short)") from None
            if n != self.n_atoms:
                raise ValueError(f"cannot append {self.n_atoms} atoms to a DCD file of {n} atoms")
            # keep the first keep_frames (a resume from an older checkpoint) of the frames
            # both counted in the header and whole on disk, and cut what follows (a frame
            # whose write a kill cut short)
            first, frame_bytes = 104 + comments + 8, self._frame_bytes
            whole = (fh.seek(0, os.SEEK_END) - first) // frame_bytes
            keep = min(self.n_frames, whole)
            if keep_frames is not None:
                if keep < keep_frames:
                    raise ValueError(f"the DCD file holds {keep} whole frames, fewer than the "
                                     f"{keep_frames} to keep")
                keep = keep_frames
            if fh.seek(0, os.SEEK_END) > first + keep * frame_bytes:
                fh.truncate(first + keep * frame_bytes)
            if keep != self.n_frames:
                self.n_frames = keep
                self._write_counts()
            fh.seek(0, os.SEEK_END)
            self._first = first
        else:
            self.n_frames = 0
            dt = 1.0 / 0.04888821  # 1 ps in AKMA time units, as openmm.app.DCDFile writes it
            header = struct.pack("<i4c9if", 84, b"C", b"O", b"R", b"D", 0, 0, 1, 0, 0, 0, 0, 0, 0,
                                 dt)
            header += struct.pack("<13i", 0, 0, 0, 0, 0, 0, 0, 0, 0, 24, 84, 164, 2)
            header += struct.pack("<80s", b"Created by omm-colloid")
            header += struct.pack("<80s", b"Created " + time.asctime().encode("ascii"))
            header += struct.pack("<4i", 164, 4, self.n_atoms, 4)
            fh.write(header)
            fh.flush()
            self._first = len(header)

    def read_frame(self, k):
        """Frame ``k`` (0-based, below ``n_frames``) read back from the file, (N, 3) in nm
        (= a; float32 in Angstrom on disk). The file must be opened for reading too."""
        if not 0 <= k < self.n_frames:
            raise IndexError(f"frame {k} of a DCD file of {self.n_frames} frames")
        fh = self._fh
        fh.seek(self._first + k * self._frame_bytes, os.SEEK_SET)
        data = fh.read(self._frame_bytes)
        fh.seek(0, os.SEEK_END)
        # each record: its length marker, N float32, the marker again
        xyz = np.frombuffer(data, dtype="<f4").reshape(3, self.n_atoms + 2)[:, 1:-1]
        return xyz.T.astype(float) / 10.0   # Angstrom -> nm

    def write(self, positions):
        """Append one frame, ``positions`` (N, 3) in nm (= a), and flush it to the OS."""
        x = np.asarray(positions, dtype=float)
        if x.shape != (self.n_atoms, 3):
            raise ValueError(f"expected positions of shape ({self.n_atoms}, 3), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError("non-finite position in a DCD frame")
        xyz = np.ascontiguousarray((10.0 * x).T, dtype="<f4")  # nm -> Angstrom
        fh = self._fh
        fh.seek(0, os.SEEK_END)
        for row in xyz:
            fh.write(self._record)
            fh.write(row.tobytes())
            fh.write(self._record)
        self.n_frames += 1
        self._write_counts()

    def _write_counts(self):
        """The header's frame count and last step; flushed."""
        fh = self._fh
        fh.seek(8, os.SEEK_SET)
        fh.write(struct.pack("<i", self.n_frames))
        fh.seek(20, os.SEEK_SET)
        fh.write(struct.pack("<i", self.n_frames - 1))
        fh.seek(0, os.SEEK_END)
        fh.flush()


#: relative rounding that :func:`pdb_field` allows before it writes more than 2 decimals
PDB_FIELD_ERROR = 1e-3


def _pdb_decimals(value):
    """The decimals :func:`pdb_field` writes ``value`` with, or None when it does not fit."""
    fitting = [d for d in (2, 3, 4, 1, 0) if len(f"{value:6.{d}f}") == 6]
    precise = [d for d in fitting if d >= 2 and value > 0
               and 0.5 * 10.0 ** -d / value <= PDB_FIELD_ERROR]
    return precise[0] if precise else max(fitting, default=None)


def pdb_field(value):
    """``value`` in a PDB's six-character number column: the usual ``%6.2f`` (``" 10.00"``,
    ``"150.00"``) where it rounds by at most :data:`PDB_FIELD_ERROR`, else 3 or 4 decimals
    (``" 1.000"``, ``"0.1230"``), else as many as fit (``"1234.5"``); None when it does not
    fit at all."""
    d = _pdb_decimals(value)
    return None if d is None else f"{value:6.{d}f}"


def pdb_field_error(value):
    """The largest relative rounding error of :func:`pdb_field` at ``value`` (inf at 0)."""
    d = _pdb_decimals(value)
    return math.inf if d is None or value <= 0 else 0.5 * 10.0 ** -d / value


def pdb_with_spheres(text, radii=None, contact_angles_deg=None):
    """A PDB's atom records with each sphere's contact angle (degrees) in the occupancy
    column and its radius (Angstrom, 10 per a) in the B-factor column (:func:`pdb_field`:
    ``%6.2f``, more decimals for small spheres; a value that does not fit is left as written).
    VMD reads them as ``occupancy`` and ``beta`` (colour by contact angle; ``radius`` from
    ``beta``), MDAnalysis as ``occupancies`` and ``tempfactors``."""
    lines, k = [], 0
    for line in text.splitlines(keepends=True):
        if line.startswith(("ATOM  ", "HETATM")) and len(line) >= 66:
            occ = contact_angles_deg is not None and pdb_field(contact_angles_deg[k])
            beta = radii is not None and pdb_field(10.0 * radii[k])
            line = line[:54] + (occ or line[54:60]) + (beta or line[60:66]) + line[66:]
            k += 1
        lines.append(line)
    return "".join(lines)


@contextlib.contextmanager
def naming(path):
    """An OSError that names no file (a write to an open file on a full disk) raised as one
    naming ``path``, so that the message says which file could not be written."""
    try:
        yield
    except OSError as e:
        if e.filename is not None:
            raise
        raise OSError(e.errno, e.strerror or str(e), path) from e


class RunWriter:
    """Writes one run's topology, trajectory and frame table into a folder."""

    def __init__(self, out_dir, topology, first_positions, append=False, keep_frames=None,
                 radii=None, contact_angles_deg=None):
        """``append``: continue the run's files; ``keep_frames``: first drop every frame after
        that many (DCD and frames.csv), e.g. those written after the checkpoint resumed;
        ``radii`` (a), ``contact_angles_deg``: written into the PDB (:func:`pdb_with_spheres`).
        topology.pdb holds ``first_positions`` until the first frame, then that frame's (the
        start relaxed: for the Evolver engine up to 0.3 a from the unrelaxed start). A run
        continued (``append``) whose topology.pdb is missing gets it again, from the DCD's
        first frame (``restored_topology`` true): without it no reader opens the trajectory."""
        self.out_dir = out_dir
        self.topology = topology
        self.paths = {k: os.path.join(out_dir, f) for k, f in
                      [("topology", "topology.pdb"), ("trajectory", "trajectory.dcd"),
                       ("frames", "frames.csv"), ("final", "final.json")]}
        self._spheres = (radii, contact_angles_deg)
        self._topology_frame = not append   # write topology.pdb again at the first frame
        if not append:
            self._write_topology(first_positions)
        self._dcd_fh = open(self.paths["trajectory"], "r+b" if append else "wb")
        self.restored_topology = append and not os.path.isfile(self.paths["topology"])
        try:
            self._init_files(topology, append, keep_frames)
            if self.restored_topology:   # (once the DCD is taken: a refused resume writes none)
                self._write_topology(self._dcd.read_frame(0) if self._dcd.n_frames
                                     else first_positions)
        except BaseException:   # (a DCD refused: not left open while the error is handled,
            self._dcd_fh.close()   # where a sweep or paper deletes the folder to start afresh)
            if hasattr(self, "_csv_fh"):
                self._csv_fh.close()
            raise

    def _init_files(self, topology, append, keep_frames):
        """The DCD writer on the open trajectory, and frames.csv (see :meth:`__init__`)."""
        self._dcd = DCDWriter(self._dcd_fh, topology.getNumAtoms(), append=append,
                              keep_frames=keep_frames)
        if append:
            with open(self.paths["frames"], newline="") as fh:
                lines = fh.readlines()
            cut = keep_frames is not None and len(lines) > keep_frames + 1  # header + rows
            if cut:
                lines = lines[:keep_frames + 1]
            if lines and lines[0].strip().split(",") != FRAME_COLUMNS:
                # a run written before a column was added: the header gets it, the
                # earlier rows an empty field (read back as nan)
                old = list(csv.DictReader(lines))
                buf = io.StringIO()
                w = csv.DictWriter(buf, fieldnames=FRAME_COLUMNS, restval="",
                                   extrasaction="ignore", lineterminator="\r\n")
                w.writeheader()
                w.writerows(old)
                atomic_write_text(self.paths["frames"], buf.getvalue())
            elif cut:
                atomic_write_text(self.paths["frames"], "".join(lines))
        self._csv_fh = open(self.paths["frames"], "a" if append else "w", newline="")
        self._csv = csv.DictWriter(self._csv_fh, fieldnames=FRAME_COLUMNS)
        if not append:
            self._csv.writeheader()
        self._csv_fh.flush()
        self.n_frames = 0

    def _write_topology(self, positions):
        buf = io.StringIO()
        app.PDBFile.writeFile(self.topology, np.asarray(positions) * unit.nanometer, buf)
        atomic_write_text(self.paths["topology"], pdb_with_spheres(buf.getvalue(),
                                                                   *self._spheres))

    def write_frame(self, positions, row):
        """Append one DCD frame (positions in a) and its CSV row; both flushed."""
        if self._topology_frame:
            self._write_topology(positions)
            self._topology_frame = False
        with naming(self.paths["trajectory"]):
            self._dcd.write(positions)
        with naming(self.paths["frames"]):
            self._csv.writerow({k: row[k] for k in FRAME_COLUMNS})
            self._csv_fh.flush()
        self.n_frames += 1

    def close(self):
        for fh, key in ((self._dcd_fh, "trajectory"), (self._csv_fh, "frames")):
            if not fh.closed:
                with naming(self.paths[key]):
                    fh.close()

    def write_final(self, data):
        write_json(self.paths["final"], data)

    def remove(self):
        """Close and delete the run's files (a run stopped before its first frame)."""
        self.close()
        for path in self.paths.values():
            if os.path.isfile(path):
                os.unlink(path)


#: the statuses of a run that has not ended (final.json): still going, or killed after a
#: checkpoint ("running"), or stopped with its frames kept ("interrupted")
UNENDED = ("running", "interrupted")


def read_frame_rows(out_dir, first=None):
    """The rows of a run's frames.csv as dicts of strings (a missing field: None);
    ``first``: only the first that many (the rows after them, e.g. one a crash left half
    written, are not read). ValueError (one line naming the file) where it is not UTF-8 CSV;
    FileNotFoundError where there is none."""
    import itertools
    path = os.path.join(out_dir, "frames.csv")
    try:
        with open(path, newline="") as fh:
            return list(itertools.islice(csv.DictReader(fh), first))
    except (UnicodeDecodeError, csv.Error) as e:
        raise ValueError(f"{path} is not readable ({e})") from None


def final_spheres_problem(fin, n):
    """What makes the spheres of a final.json (read as ``fin``) of ``n`` spheres unusable, in a
    few words, or None: its ``radii`` and ``contact_angles_deg``, where present, must each be
    a list of ``n`` numbers that :class:`~omm_colloid.system.Colloids` takes (radii within
    ``RADIUS_RANGE``, angles in (0, 180) degrees, at least 2 spheres), its ``n_particles``,
    where present, an int. The one check of them
    for the readers of a run (compare, analyze, --start-from). Fewer than 2 spheres names
    ``n_particles`` and its value (``n`` is the caller's count: final.json's, or topology.pdb's
    where final.json records none)."""
    from .system import Colloids
    if n < 2:
        got, spheres = fin.get("n_particles"), f"{n} sphere{'s' * (n != 1)}"
        if "n_particles" not in fin:
            return f"{spheres} (no n_particles): need at least 2"
        if got == n and type(got) is int:
            return f"n_particles {got!r}: need at least 2 spheres"
        return f"{spheres}, n_particles {got!r}: need at least 2"   # ("1", 1.0, True)
    got = fin.get("n_particles", n)
    if type(got) is not int:   # (NaN, 4.0 or "4" had passed analyze and --start-from)
        return f"n_particles: not a positive integer: {got!r:.40}"
    for key in ("radii", "contact_angles_deg"):
        if key not in fin:
            continue
        v = fin[key]
        if not isinstance(v, list):
            return f"{key}: not a list of {n} numbers: {v!r:.40}"
        if len(v) != n:
            return f"{key}: {len(v)} values for {n} spheres"
        for k, x in enumerate(v):
            if not isinstance(x, (int, float)) or isinstance(x, bool):
                return f"{key}: not a list of {n} numbers: item {k} is {x!r:.40}"
    try:
        Colloids(fin.get("radii", (1.0,) * n), fin.get("contact_angles_deg", (90.0,) * n))
    except ValueError as e:
        return str(e)
    return None


#: the JSON name of a parsed value's Python type, for :func:`json_object`'s message
_JSON_KINDS = {list: "list", str: "string", int: "number", float: "number", bool: "boolean",
               type(None): "null"}


def json_object(value, whose):
    """``value`` (a parsed JSON document) when it is an object (a dict); else ValueError
    ``a JSON <kind>, not <whose> object`` (``whose``: "a run's", "a checkpoint's", ...;
    ``<kind>`` as JSON names it: list, string, number, boolean, null). The one check of
    final.json's, checkpoint.json's and sweep.json's readers."""
    if isinstance(value, dict):
        return value
    kind = _JSON_KINDS.get(type(value), type(value).__name__)
    raise ValueError(f"a JSON {kind}, not {whose} object")


def check_folder_path(path, name):
    """``path`` itself; TypeError (one line naming ``name`` and what it got) unless it is a
    folder path, a str or an ``os.PathLike`` of one (None or 5 had been os.path's "expected
    str, bytes or os.PathLike object", naming neither; ``b"dir"`` failed joining with a
    str). The one check of the API's folder arguments (``dry``'s ``out_dir``, the run
    readers' ``run_dir``)."""
    if isinstance(path, bytes) or not isinstance(path, (str, os.PathLike)) \
            or isinstance(os.fspath(path), bytes):
        raise TypeError(f"{name}: need a folder path (str or os.PathLike), got "
                        f"{shown_value(path)}")
    return path


def read_final(out_dir, strict=False):
    """The run's final.json in ``out_dir`` as a dict, or None where there is none readable.
    ``strict``: None only where there is none; one that cannot be read or is not JSON raises
    ValueError (one line naming the file)."""
    path = os.path.join(out_dir, "final.json")
    try:
        with open(path) as fh:
            return json_object(json.load(fh), "a run's")
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as e:
        if strict:
            raise ValueError(f"{path} is not readable ({e})") from None
        return None
