"""Files of a drying run: topology.pdb, trajectory.dcd, frames.csv, final.json.

Positions are in units of ``a`` = OpenMM nm, so PDB and DCD hold Angstrom = ``10 a``; every
frame is flushed as it is written, so an interrupted run keeps all the frames it computed
(one CSV row per DCD frame). JSON and whole-file CSV are written atomically.
"""
from __future__ import annotations

import csv
import json
import os
import tempfile

import numpy as np
from openmm import app, unit

__all__ = ["FRAME_COLUMNS", "RunWriter", "atomic_write_text", "write_json", "check_out_dir"]

#: Columns of frames.csv (units: a^3, a, a^2, gamma_D a^2, gamma_D a, fraction of d0, count, a^2, deg).
FRAME_COLUMNS = ["frame", "volume", "droplet_radius", "second_moment", "energy", "max_force",
                 "max_overlap", "n_contacts", "free_area", "min_angle_deg"]


def atomic_write_text(path, text):
    """Write ``text`` to ``path`` through a temporary file in the same folder, then rename."""
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-", suffix=os.path.basename(path))
    try:
        with os.fdopen(fd, "w") as fh:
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


def write_json(path, obj):
    """Atomic, indented JSON (NumPy arrays and scalars converted)."""
    atomic_write_text(path, json.dumps(obj, indent=2, default=_jsonable) + "\n")


def check_out_dir(path, overwrite):
    """Refuse an existing non-empty output folder unless ``overwrite``; create it otherwise."""
    if os.path.isdir(path) and os.listdir(path) and not overwrite:
        raise FileExistsError(f"--out {path}: folder exists and is not empty (use --overwrite)")
    if os.path.exists(path) and not os.path.isdir(path):
        raise FileExistsError(f"--out {path}: exists and is not a folder")
    os.makedirs(path, exist_ok=True)


class RunWriter:
    """Writes one run's topology, trajectory and frame table into a folder."""

    def __init__(self, out_dir, topology, first_positions):
        self.out_dir = out_dir
        self.topology = topology
        self.paths = {k: os.path.join(out_dir, f) for k, f in
                      [("topology", "topology.pdb"), ("trajectory", "trajectory.dcd"),
                       ("frames", "frames.csv"), ("final", "final.json")]}
        with open(self.paths["topology"], "w") as fh:
            app.PDBFile.writeFile(topology, np.asarray(first_positions) * unit.nanometer, fh)
        self._dcd_fh = open(self.paths["trajectory"], "wb")
        self._dcd = app.DCDFile(self._dcd_fh, topology, 1.0 * unit.picoseconds)
        self._csv_fh = open(self.paths["frames"], "w", newline="")
        self._csv = csv.DictWriter(self._csv_fh, fieldnames=FRAME_COLUMNS)
        self._csv.writeheader()
        self._csv_fh.flush()
        self.n_frames = 0

    def write_frame(self, positions, row):
        """Append one DCD frame (positions in a) and its CSV row; both flushed."""
        self._dcd.writeModel(np.asarray(positions) * unit.nanometer)
        self._dcd_fh.flush()
        self._csv.writerow({k: row[k] for k in FRAME_COLUMNS})
        self._csv_fh.flush()
        self.n_frames += 1

    def close(self):
        for fh in (self._dcd_fh, self._csv_fh):
            if not fh.closed:
                fh.close()

    def write_final(self, data):
        write_json(self.paths["final"], data)
