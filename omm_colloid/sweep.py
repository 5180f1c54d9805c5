"""Sweeps: many drying runs (N x contact angle x size ratio x seed) as Dask tasks.

``omm-colloid sweep -n 3-14 --seeds 0-3 --contact-angle 30,90,150 --workers 2 --out S``

Every combination is one task of :func:`run_one` on a ``dask.distributed`` cluster: by default
a ``LocalCluster`` of ``--workers`` single-threaded worker processes (one drying per core:
OPENMM_NOTES.md, small runs in parallel beat threads inside one run), or the existing
scheduler at ``--scheduler ADDRESS`` (``tcp://host:8786``; how it runs on a real cluster, the
workers there must have omm-colloid installed and see ``--out``).

Files: each run's folder ``DIR/runs/<key>/`` (topology.pdb, trajectory.dcd, frames.csv,
final.json, as ``omm-colloid dry``), ``key = n<N>-theta<deg>-ratio<r>-seed<s>``;
``DIR/results.csv``, one row per run (:data:`RESULT_COLUMNS`), appended and flushed as runs
finish and rewritten sorted at the end; ``DIR/sweep.json``, the protocol settings of the sweep.

Rerunning the same command skips every run that has a row in ``results.csv`` (completed or
failed) and leaves those rows unchanged; a run interrupted before its row was written is
started again from scratch. A run that fails (the drying ends "failed", or raises) gets a row
with status ``failed`` and its message; the others go on. A rerun with other protocol
settings into the same ``DIR`` is refused, and so is a second sweep into a ``DIR`` in which
one is running (it holds ``DIR``'s lock, :class:`~omm_colloid.output.FolderLock`).

Size ratio ``r`` (``--radii-ratio``): a binary mixture, the first ``ceil(N/2)`` spheres of
radius 1 (a) and the other ``floor(N/2)`` of radius ``r``; ``r = 1`` is identical spheres.
"""
from __future__ import annotations

import csv
import errno
import importlib
import io
import itertools
import json
import math
import os
import shutil
import sys
import threading
import time

from .output import (FolderBusy, FolderLock, atomic_write_text, json_object, out_busy_problem,
                     out_dir_problem, own_folder_problem, read_final, still_running, write_json)
from .ranges import number_tag, parse_float, parse_list, parse_range as _parse_range
from .signals import deferred_signals

__all__ = ["RESULT_COLUMNS", "make_jobs", "job_key", "job_colloids", "run_one", "run_sweep",
           "read_results", "parse_range", "register", "local_cluster", "start_method",
           "dask_setup"]

#: Columns of results.csv. Units: contact_angle deg, radii_ratio 1, second_moment a^2,
#: max_overlap fraction of d0, critical_volume a^3, critical_min_angle_deg deg, wall_s s
#: (final.json's: a resumed run's over all its parts).
RESULT_COLUMNS = ["key", "n", "contact_angle", "radii_ratio", "seed", "status", "end_reason",
                  "second_moment", "n_contacts", "max_overlap", "critical_volume",
                  "critical_second_moment", "critical_min_angle_deg", "n_frames", "wall_s",
                  "message"]


def parse_range(text, what="range"):
    """``"3-14"``, ``"0-3,7"`` -> sorted unique ints; errors name the option ``what``."""
    try:
        return _parse_range(text)
    except ValueError as e:
        raise ValueError(f"{what}: {e}") from None


def job_key(job):
    """Folder name of a run: ``n<N>-theta<deg>-ratio<r>-seed<s>``."""
    return (f"n{job['n']}-theta{number_tag(job['contact_angle'])}"
            f"-ratio{number_tag(job['radii_ratio'])}"
            f"-seed{job['seed']}")


def make_jobs(ns, contact_angles, seeds, radii_ratios=(1.0,)):
    """Every combination as a job dict ``{n, contact_angle, radii_ratio, seed, key}``, each
    once (a value given twice, ``90,90`` or ``1,1.0``, is one job: no two share a folder)."""
    jobs = {}
    for n, th, r, s in itertools.product(ns, contact_angles, radii_ratios, seeds):
        j = {"n": int(n), "contact_angle": float(th), "radii_ratio": float(r), "seed": int(s)}
        j["key"] = job_key(j)
        jobs.setdefault(j["key"], j)
    return list(jobs.values())


def job_colloids(job):
    """The :class:`~omm_colloid.system.Colloids` of a job (binary mixture of size ratio r)."""
    from .system import Colloids
    n = job["n"]
    n_big = (n + 1) // 2
    radii = (1.0,) * n_big + (float(job["radii_ratio"]),) * (n - n_big)
    return Colloids(radii, (float(job["contact_angle"]),) * n)


#: set in a worker process by SIGTERM (:func:`dask_setup`): its run stops after its step
_WORKER_STOP = threading.Event()
#: set in the environment of :func:`local_cluster`'s workers (:func:`dask_setup`)
LOCAL_WORKER_ENV = "OMM_COLLOID_SWEEP_LOCAL_WORKER"
#: the file in ``DIR/runs`` whose presence tells every run of a stopping sweep to end after
#: its current step (a file, so that workers on other machines see it too)
STOP_FILE = ".stop"


def _stop_path(out):
    """Where a stopping sweep in ``out`` writes :data:`STOP_FILE`."""
    return os.path.join(out, "runs", STOP_FILE)


#: the file in ``DIR/runs`` in which the sweeps of omm-colloid before the folder lock named
#: themselves (their pid and host, as a running final.json)
LEGACY_RUNNING_FILE = ".running"


def _hold_out(lock, out):
    """Lock the folder ``out`` for this sweep (:class:`~.output.FolderLock`, let go when the
    sweep ends or its process dies); a one-line ValueError where another sweep (or a
    ``paper``) holds it. Two sweeps at once into one ``--out`` had both run the runs neither
    had recorded yet, and each rewrote results.csv without the other's rows.

    An older sweep's :data:`LEGACY_RUNNING_FILE` (it holds no lock): one alive on this
    machine refuses this sweep too; a stale one (that sweep killed) is deleted. Both had been
    passed over, the file left for good."""
    try:
        lock.hold(out)
    except FolderBusy:
        raise ValueError(out_busy_problem(out)) from None
    path = os.path.join(out, "runs", LEGACY_RUNNING_FILE)
    try:
        with open(path) as fh:
            fin = json.load(fh)
    except FileNotFoundError:
        return
    except (OSError, ValueError):   # not readable: no sweep holds it
        fin = None
    if isinstance(fin, dict) and still_running(fin):
        pid = fin["running"]["pid"]
        raise ValueError(f"--out {out}: a sweep of an older omm-colloid is running in it (pid "
                         f"{pid} on this machine, {path}): wait for it to end, or give another "
                         f"--out (if pid {pid} is no sweep, delete {path})")
    try:
        os.unlink(path)
    except OSError:   # (gone meanwhile, or not ours to delete: stale either way, passed over)
        pass


def _resumable(run_dir, fin, colloids, s):
    """Whether ``run_dir`` (its final.json read as ``fin``) holds this run, interrupted (or
    killed after a checkpoint) with the same spheres and settings: a stopped sweep resumes
    it instead of starting afresh."""
    from .protocol import resume_problem, same_run
    return bool(fin) and same_run(fin, colloids, s) and resume_problem(run_dir, fin) is None


#: the end reason of a run whose folder another drying holds (:class:`~.output.FolderLock`)
_BUSY = "its folder is being written by another drying (it holds the folder's lock)"


def _folder_busy(run_dir):
    """Whether another drying holds ``run_dir``'s lock (:class:`~.output.FolderLock`) now."""
    try:
        with FolderLock() as probe:
            probe.hold(run_dir)
    except FolderBusy:
        return True
    return False


def run_one(job, run_dir, settings=None, stop_path=None):
    """Dry one job into ``run_dir`` and return its results.csv row.

    ``settings``: keyword arguments of :class:`~omm_colloid.protocol.DryingSettings` other
    than the seed. The run resumes what a stopped sweep left in ``run_dir`` (the same run,
    interrupted after a step), else starts afresh in the emptied folder. The row's
    ``wall_s`` is final.json's: the drying's wall time, a resumed run's over all its parts
    (for a run that raised: the time this call took). It ends after its
    current step, status "interrupted" (no row is recorded for it; the next sweep resumes
    it), once ``stop_path`` exists; it does not start then. Where only its worker got
    SIGTERM (:func:`_stop_worker`), it ends after its step too, or does not start, and raises
    ``distributed.Reschedule``: another worker resumes it. Never
    raises for a failing run: an exception becomes status ``failed``, except a full disk
    (ENOSPC, EDQUOT), which the run did not cause: "interrupted", so that the next sweep,
    with space freed, resumes it instead of keeping it as failed. A folder that another
    drying writes into (final.json "running" in a live process, or its lock held:
    :class:`~omm_colloid.output.FolderLock`) is neither emptied nor run: "interrupted" too.
    """
    from .protocol import CheckpointDamaged, DryingSettings, dry
    t0 = time.time()
    row = {k: job[k] for k in ("key", "n", "contact_angle", "radii_ratio", "seed")}
    moved = False

    def stopping():   # the whole sweep
        return stop_path is not None and os.path.exists(stop_path)

    def stop():
        return _WORKER_STOP.is_set() or stopping()

    def elsewhere():   # this worker alone stopped (SIGTERM): the run goes on on another
        from distributed import Reschedule
        return Reschedule(f"{job['key']}: its worker was stopped")

    if stop():
        if not stopping():
            raise elsewhere()
        row.update(status="interrupted", end_reason="not started: the sweep is stopping",
                   wall_s=0.0)
        return row
    try:
        colloids = job_colloids(job)
        s = DryingSettings(seed=int(job["seed"]), **(settings or {}))
        fin = read_final(run_dir) or {}
        if still_running(fin):   # another process dries it now (a sweep run twice at once)
            row.update(status="interrupted", end_reason="still running in another process "
                       f"(pid {fin['running']['pid']})", wall_s=time.time() - t0)
            return row
        if _folder_busy(run_dir):   # (before "running" is written: its lock, not deleted)
            row.update(status="interrupted", end_reason=_BUSY, wall_s=time.time() - t0)
            return row
        def afresh():   # another run, or one stopped inside a step: the folder emptied
            if os.path.isdir(run_dir):
                shutil.rmtree(run_dir)
            os.makedirs(run_dir)
        resume = _resumable(run_dir, fin, colloids, s)
        if not resume:
            afresh()
        try:
            r = dry(colloids, s, out_dir=run_dir, resume=resume, should_stop=stop)
        except CheckpointDamaged:   # (resume only) the folder is the sweep's: start afresh
            afresh()
            r = dry(colloids, s, out_dir=run_dir, should_stop=stop)
        moved = r.status == "interrupted" and _WORKER_STOP.is_set() and not stopping()
        c = r.critical or {}
        row.update(status=r.status, end_reason=r.end_reason, second_moment=r.second_moment,
                   n_contacts=r.n_contacts, max_overlap=r.max_overlap,
                   critical_volume=c.get("volume"), critical_second_moment=c.get("second_moment"),
                   critical_min_angle_deg=c.get("min_angle_deg"), n_frames=len(r.frames),
                   message=r.message, wall_s=r.wall_s)
    except Exception as e:  # recorded, the sweep goes on
        if isinstance(e, FolderBusy):   # another drying took the folder meanwhile: not ours
            row.update(status="interrupted", end_reason=_BUSY, wall_s=time.time() - t0)
            return row
        if isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT):
            # a full disk is not the run's result: not recorded, the next sweep resumes it
            row.update(status="interrupted", end_reason="its files could not be written "
                       f"({e.strerror})", wall_s=time.time() - t0)
            return row
        row.update(status="failed", end_reason=f"exception {type(e).__name__}",
                   message=str(e).splitlines()[0] if str(e) else "")
    if moved:
        raise elsewhere()
    # a drying's own wall time, final.json's (a resumed run's over all its parts, not only
    # this sweep's share); else the time this task took
    row.setdefault("wall_s", time.time() - t0)
    return row


def _cell(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def read_results(path):
    """Rows of a results.csv as dicts of strings, keyed by ``key`` (incomplete lines dropped).

    A file that is not readable UTF-8 CSV, whose header is not a sweep's, or a row whose n,
    contact_angle, radii_ratio or seed is not a number, raises ValueError (one line naming
    the file). A UTF-8 byte-order mark (a spreadsheet's "CSV UTF-8", saved after deleting a
    row to run it again) is read past: it had made the header not a sweep's."""
    rows = {}
    if not os.path.exists(path):
        return rows
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.DictReader(fh)
            need = {"key", "status", "wall_s"}
            if reader.fieldnames is not None and not need <= set(reader.fieldnames):
                # (another file: it had been replaced by an empty table without a word)
                raise ValueError(f"its header {','.join(reader.fieldnames)[:60]!r} is not a "
                                 "sweep's (key, ..., status, ..., wall_s)")
            for row in reader:
                if row.get("key") and row.get("status") and row.get("wall_s") not in (None, ""):
                    for k, kind in _NUMBERS:
                        if not _is(kind, row.get(k)):
                            raise ValueError(f"row {row['key']!r}: {k} {row.get(k)!r} is not "
                                             f"{'an integer' if kind is int else 'a number'}")
                    rows[row["key"]] = row
    except (OSError, ValueError, csv.Error) as e:   # UnicodeDecodeError is a ValueError
        raise ValueError(f"{path} is not readable ({e})") from None
    return rows


#: the numeric columns of a results.csv row (:func:`_sort_key`) and their kinds
_NUMBERS = (("n", int), ("contact_angle", float), ("radii_ratio", float), ("seed", int))


def _is(kind, text):
    try:
        kind(text)
        return True
    except (TypeError, ValueError):
        return False


def _sort_key(row):
    return tuple(kind(row[k]) for k, kind in _NUMBERS)


def _write_results(path, rows):
    """``rows`` into results.csv, sorted: :data:`RESULT_COLUMNS`, then any column a user added
    (a note beside the runs: it had been dropped by the next sweep; rows appended later leave
    it blank)."""
    extra = [k for k in dict.fromkeys(k for r in rows.values() for k in r)
             if isinstance(k, str) and k not in RESULT_COLUMNS]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=RESULT_COLUMNS + extra, lineterminator="\n")
    w.writeheader()
    for row in sorted(rows.values(), key=_sort_key):
        w.writerow({k: row.get(k) or "" for k in RESULT_COLUMNS + extra})
    atomic_write_text(path, buf.getvalue())


def start_method(platform="auto"):
    """How a LocalCluster of a sweep starts its workers: ``fork`` on Linux, else ``spawn``.

    A forked worker is a copy of this process, with OpenMM, NumPy and this package already
    imported (:func:`local_cluster` imports the drying first): no fresh interpreter and no
    imports per worker (benchmarks/README.md, session 21). Elsewhere (macOS: system
    frameworks are not fork-safe), and for runs on a GPU ``platform`` (``CUDA``, ``OpenCL``:
    a GPU context does not survive a fork), Dask's default, ``spawn``.
    ``OMM_COLLOID_START_METHOD`` overrides it.
    """
    import multiprocessing
    method = os.environ.get("OMM_COLLOID_START_METHOD")
    if method is None:
        from .protocol import normalize_platform
        gpu = str(normalize_platform(platform)) in ("CUDA", "OpenCL", "HIP")
        method = "fork" if sys.platform.startswith("linux") and not gpu else "spawn"
    if method not in multiprocessing.get_all_start_methods():
        raise ValueError(f"OMM_COLLOID_START_METHOD={method}: not a start method here "
                         f"({', '.join(multiprocessing.get_all_start_methods())})")
    return method


def dask_setup(worker=None):
    """Dask preload hook (``--preload omm_colloid.sweep``): one BLAS/OpenMP thread per worker.

    ``OMP_NUM_THREADS`` threads if set, else 1. The environment variables that
    :func:`local_cluster` sets act only where NumPy is imported after them; a forked worker
    inherits this process's BLAS thread pools, so they are limited here at run time.
    """
    from threadpoolctl import threadpool_limits
    threadpool_limits(limits=int(os.environ.get("OMP_NUM_THREADS") or 1))
    # Ctrl-C in a terminal reaches the whole process group: it is the parent's to handle
    # (it stops the runs through STOP_FILE); SIGTERM (kill -- -PGID) ends this worker's run
    # after its step instead of killing it mid-step (_WORKER_STOP)
    # Only in the workers of local_cluster: a worker of a real cluster keeps Dask's own
    # handling (its manager's SIGTERM ends it; its run resumes from a periodic checkpoint).
    import signal
    if (os.environ.get(LOCAL_WORKER_ENV) == "1"
            and threading.current_thread() is threading.main_thread()):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, lambda signum, frame: _stop_worker(worker))
    if os.environ.get(LOCAL_WORKER_ENV) == "1":
        # the scheduler lives in the sweep's own process: a heartbeat that finds it gone is
        # that process closing the cluster (a stopped sweep), whose race Dask logs as an
        # ERROR with three tracebacks on the sweep's stderr (seen in a loaded CI run)
        import logging
        logging.getLogger("distributed.worker").addFilter(_NoClosingHeartbeat())


def _stop_worker(worker):
    """SIGTERM in a worker of :func:`local_cluster`: its run ends after its step
    (:data:`_WORKER_STOP`) and goes back to the scheduler for another worker, where it
    resumes (:func:`run_one` raises ``Reschedule``); the worker itself takes no more runs and
    leaves the cluster (:func:`_leave`). It had stayed, answering "not started" at once to
    every later run it was given, so that it took nearly all of them from the other workers
    (9 of 10 runs not finished, on 2 workers)."""
    if not _WORKER_STOP.is_set() and worker is not None:
        worker.loop.add_callback(_leave, worker)
    _WORKER_STOP.set()


async def _leave(worker):
    """A stopped worker's way out (:func:`_stop_worker`): nothing more starts on it or is
    given to it (closing_gracefully), and once its run ended and the sweep has taken its rows
    it retires (the runs it was given go to the others, not counted as lost): the scheduler
    closes it and its nanny, which does not start another."""
    import asyncio
    from distributed.core import Status
    if worker.status != Status.running:   # closing already (the sweep ends)
        return
    worker.status = Status.closing_gracefully
    while worker.state.executing:
        await asyncio.sleep(0.05)
    for _ in range(100):   # its runs' rows fetched (and let go) by the sweep: none to move
        if not worker.data:
            break
        await asyncio.sleep(0.05)
    heartbeat = worker.periodic_callbacks.get("heartbeat")
    if heartbeat is not None:   # (one sent once it is removed: three lines of Dask warnings)
        heartbeat.stop()
    try:   # (the scheduler closes it, after its own status messages: none comes too late)
        await worker.scheduler.retire_workers(workers=[worker.address], close_workers=True,
                                              remove=True, stimulus_id=f"sigterm-{time.time()}")
    except Exception:   # closed meanwhile (the sweep ending): nothing left to do
        pass


class _NoClosingHeartbeat:
    """Logging filter: drops a local worker's "Failed to communicate with scheduler during
    heartbeat" records (:func:`dask_setup`)."""

    def filter(self, record):
        return not str(record.msg).startswith("Failed to communicate with scheduler during "
                                              "heartbeat")


def local_cluster(workers, platform="auto"):
    """A ``LocalCluster`` of ``workers`` single-threaded worker processes for a sweep.

    One BLAS/OpenMP thread per worker process (environment and :func:`dask_setup`): K workers
    with multi-threaded BLAS oversubscribe the cores (the NumPy engine ran 30x slower); no
    statistical profiler (it samples the worker's threads every 10 ms for a dashboard that is
    not started; ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=True`` keeps it); workers
    started as :func:`start_method` says for the runs' OpenMM ``platform``.
    """
    import dask
    from distributed import LocalCluster
    env = {v: os.environ.get(v, "1") for v in
           ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    env[LOCAL_WORKER_ENV] = "1"
    # The workers take Dask's configuration from this process (copied or forked), not from
    # an environment variable set for them, which they read too late.
    profile = os.environ.get("DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED", "False")
    method = start_method(platform)
    if method == "fork":
        # What every run imports, loaded here so that the forked copies start ready.
        importlib.import_module(__package__ + ".protocol")
    import warnings
    with dask.config.set({"distributed.worker.multiprocessing-method": method,
                          "distributed.worker.profile.enabled":
                              profile.strip().lower() in ("1", "true", "yes")}), \
            warnings.catch_warnings():
        # the scheduler's HTTP server moves to a free port when 8787 is taken (another
        # sweep or cluster on this machine): nothing to warn the user about
        warnings.filterwarnings("ignore", message="Port .* is already in use", category=UserWarning)
        return LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                            dashboard_address=None, env=env, preload=[__name__])


def _run_jobs(client, todo, out, settings, rows, res_path, bar, keys=None):
    """Submit ``todo`` to ``client`` and append each run's row to ``res_path`` (and ``rows``)
    as it finishes; a task that is lost is recorded as failed, a run that a stop interrupted
    is not recorded (the next sweep resumes it). ``keys``: the runs of this sweep, those
    whose failures the progress bar counts (all of ``rows`` where None).

    Ctrl-C or SIGTERM (KeyboardInterrupt here): :data:`STOP_FILE` is written, so every run
    ends after its current step with its checkpoint and no waiting run starts; the rows of
    what finishes meanwhile are recorded, then KeyboardInterrupt is raised again. A second
    Ctrl-C stops at once (the workers are then killed inside their steps)."""
    from distributed import as_completed
    # Largest N first (submission order and priority): the runs that cost most start
    # first, so the last runs to finish are short ones and no worker idles long at the
    # end of a sweep over N.
    todo.sort(key=lambda j: -j["n"])
    # absolute: a worker of a --scheduler cluster has a working folder of its own, in which
    # a relative --out had put the runs (and looked for the stop file)
    out = os.path.abspath(out)
    stop_path = _stop_path(out)
    # a recorded run's future is let go at once (its row no longer kept on its worker): a
    # worker lost later (SIGKILL) had Dask dry again, emptying its folder first, every
    # finished run whose row it still held, the sweep ending amid those runs at times
    by_future = {client.submit(run_one, j, os.path.join(out, "runs", j["key"]), settings,
                               stop_path, pure=False, priority=j["n"]): j for j in todo}
    left, stopping = set(by_future), None
    workers = _Workers(client)
    with open(res_path, "a", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=RESULT_COLUMNS, lineterminator="\n")
        done = as_completed(list(left))
        while left:
            try:
                if not done.has_ready():
                    if workers.gone(stopping is None, bar):
                        break   # none left to run the others: not recorded, as stopped runs
                    time.sleep(0.1)
                    continue
                fut = next(done)
                _record(fut, by_future[fut], rows, w, fh, bar, keys)
                left.discard(fut)
                del by_future[fut]
                fut.release()
            except KeyboardInterrupt as e:
                done = as_completed(list(left))   # (one taken from it may be unrecorded)
                if stopping is not None:
                    raise
                stopping = e.with_traceback(None)   # (its frames held futures)
                with open(stop_path, "w") as stop_fh:
                    stop_fh.write("stop\n")
                if bar is not None:
                    bar.clear()
                print("omm-colloid sweep: stopping; the running runs end after their current "
                      "volume step and are resumed by the next sweep (Ctrl-C again: at once)",
                      file=sys.stderr, flush=True)
    if stopping is not None:
        raise stopping


class _Workers:
    """The workers of a sweep's own cluster (``client.cluster``; a ``--scheduler``'s are not
    watched: it may get workers later), for :func:`_run_jobs` to say when one leaves (SIGTERM
    to it: :func:`_stop_worker`) and to stop waiting once none is left (the runs not done
    would wait for ever). A cluster that has had no worker yet (an adaptive one at 0, a
    batch system's jobs still queued) is waited for: it had been taken for one whose
    workers were all stopped, and the sweep ended at once without a row."""

    #: the states of a worker (a LocalCluster's nanny) that has left or is leaving
    LEAVING = ("closing", "closing_gracefully", "closed", "failed")

    def __init__(self, client):
        self._cluster = getattr(client, "cluster", None)
        self._seen = False   # a worker was there (leaving ones stay listed a while)
        self._total = self._live = self._count()

    def _count(self):
        workers = getattr(self._cluster, "workers", None)
        if not isinstance(workers, dict):   # (no cluster, or not one that lists its workers)
            return None
        workers = list(workers.values())
        self._seen = self._seen or bool(workers)
        return sum(w.status.name not in self.LEAVING for w in workers)

    def gone(self, say=True, bar=None):
        """Whether no worker is left; a line on stderr (where ``say``: not while the sweep
        stops) when one has left since the last call."""
        live = self._count()
        if live is None or not self._seen:
            return False
        if live and live >= self._live:   # (more may come: an adaptive cluster's)
            self._live, self._total = live, max(self._total, live)
            return False
        self._live = live
        if say:
            if bar is not None:
                bar.clear()
            print("omm-colloid sweep: " + (
                f"a worker was stopped; its run resumes on another ({live} of {self._total} "
                "left)" if live else "every worker was stopped"), file=sys.stderr, flush=True)
        return live == 0


def _record(fut, job, rows, w, fh, bar, keys=None):
    """The row of a finished task, appended to results.csv (not for an interrupted run)."""
    try:
        row = fut.result()
    except Exception as e:  # the worker died or the task was lost
        row = {k: job[k] for k in ("key", "n", "contact_angle", "radii_ratio", "seed")}
        row.update(status="failed", end_reason=f"task lost: {type(e).__name__}",
                   message=str(e).splitlines()[0] if str(e) else "", wall_s=float("nan"))
    if row.get("status") == "interrupted":
        return
    row = {k: _cell(row.get(k)) for k in RESULT_COLUMNS}
    rows[row["key"]] = row
    w.writerow(row)
    fh.flush()
    if bar is not None:
        # this sweep's runs, as the bar's count: not the failures of another grid's rows
        failed = sum(r["status"] != "completed" for k, r in rows.items()
                     if keys is None or k in keys)
        bar.set_postfix(failed=failed, refresh=False)
        bar.update(1)


def _read_settings(path):
    """The protocol settings in a sweep.json; ValueError naming the file where it is not
    readable JSON or not ``{"settings": {...}}``."""
    try:
        with open(path) as fh:
            meta = json_object(json.load(fh), "a sweep's")
        if not isinstance(meta.get("settings", {}), dict):
            raise ValueError(f"\"settings\": {meta['settings']!r}, not an object")
    except (OSError, ValueError) as e:   # UnicodeDecodeError and JSON errors are ValueErrors
        raise ValueError(f"{path} is not readable ({e})") from None
    return meta.get("settings", {})


def run_sweep(jobs, out, settings=None, workers=2, scheduler=None, progress=False, client=None):
    """Run ``jobs`` (from :func:`make_jobs`) on Dask; return all rows of results.csv.

    ``client``: an existing ``distributed.Client``; else one on ``scheduler`` (address) or on
    a new ``LocalCluster(n_workers=workers, threads_per_worker=1)``, closed at the end.
    Runs that already have a row in ``out/results.csv`` are skipped.
    """
    settings = dict(settings or {})
    if "platform" in settings:   # OpenMM's spelling, as sweep.json and the runs record it
        from .protocol import normalize_platform
        settings["platform"] = normalize_platform(settings["platform"])
    with FolderLock() as lock:
        if os.path.isdir(out):   # (before a cluster starts; a new folder: once made, below)
            _hold_out(lock, out)
        return _run_sweep(lock, jobs, out, settings, workers, scheduler, progress, client)


def _check_settings(meta_path, settings, out):
    """ValueError (one line) where ``out``'s sweep.json holds other protocol settings."""
    if os.path.exists(meta_path):
        old = _read_settings(meta_path)
        new = json.loads(json.dumps(settings))
        if old != new:
            diff = ", ".join(f"{k} {old.get(k)!r} there, {new.get(k)!r} here"
                             for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k))
            raise ValueError(f"--out {out}: holds a sweep with other settings ({diff}); "
                             "use another folder")


def _run_sweep(lock, jobs, out, settings, workers, scheduler, progress, client):
    """:func:`run_sweep`, ``lock`` holding ``out`` if it exists (else taken once made)."""
    meta_path = os.path.join(out, "sweep.json")
    _check_settings(meta_path, settings, out)
    res_path = os.path.join(out, "results.csv")
    rows = read_results(res_path)
    todo = [j for j in jobs if j["key"] not in rows]
    own = client is None and bool(todo)
    cluster = None
    held = deferred_signals()   # (a signal while the cluster starts or closes: acted on after)
    if own:   # before any file is written: an unreachable scheduler leaves no folder behind
        from distributed import Client
        if scheduler:
            try:
                client = Client(scheduler)
            except (ValueError, OSError) as e:   # not an address (no port), or none there
                raise ValueError(f"--scheduler {scheduler}: {e}") from None
        else:
            with held:   # no more workers than runs
                cluster = local_cluster(min(workers, len(todo)), settings.get("platform", "auto"))
                client = Client(cluster)
            if held.signum is not None:   # stopped while it started: close it, write nothing
                _close(client, cluster)
                raise KeyboardInterrupt(held.signum)
    bar = None
    ended = False
    claimed = False
    try:
        os.makedirs(os.path.join(out, "runs"), exist_ok=True)
        if not lock.held:   # a folder made just now (a sweep that made it too: refused)
            _hold_out(lock, out)
            _check_settings(meta_path, settings, out)
        claimed = True
        rows = read_results(res_path)   # (as a sweep that held it meanwhile left the file)
        todo = [j for j in todo if j["key"] not in rows]
        if not os.path.exists(meta_path):
            write_json(meta_path, {"settings": settings})
        _write_results(res_path, rows)  # a clean file (header, complete rows) to append to
        if os.path.exists(_stop_path(out)):
            os.unlink(_stop_path(out))    # left by the sweep stopped before this one
        if todo:
            if progress:
                from tqdm import tqdm
                bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), unit="run",
                           file=sys.stderr, desc="sweep")
            from .signals import interrupt_once
            with interrupt_once():
                _run_jobs(client, todo, out, settings, rows, res_path, bar,
                          {j["key"] for j in jobs})
        ended = True
    finally:
        if bar is not None:
            bar.close()
        if own:
            held = _close(client, cluster)
        if claimed:
            _write_results(res_path, rows)   # sorted, also after an interrupt
    if own and ended and held.signum is not None:   # every run ended; the signal asked to stop
        raise KeyboardInterrupt(held.signum)
    return [rows[k] for k in sorted(rows, key=lambda k: _sort_key(rows[k]))]


def _close(client, cluster):
    """Close a sweep's own client and cluster (None: a scheduler's) with stop signals held
    (:class:`~omm_colloid.signals.deferred_signals`, returned: a signal meanwhile is its
    ``signum``)."""
    with deferred_signals() as held:
        client.close()
        if cluster is not None:
            cluster.close()
    return held


def register(sub):
    """The ``sweep`` subcommand."""
    p = sub.add_parser("sweep", help="many drying runs on Dask (N x angle x ratio x seed)",
                       description="Every combination of N, contact angle, size ratio and "
                                   "seed as a Dask task; runs under --out/runs/, one row per "
                                   "run in --out/results.csv; a rerun skips what is done.")
    p.add_argument("-n", "--n", dest="n", required=True, help="numbers of spheres: 3-14, 4,6,9")
    p.add_argument("--seeds", default="0", help="seeds: 0-3 or 0,5 (default 0)")
    p.add_argument("--contact-angle", dest="contact_angle", default="90",
                   help="comma-separated contact angles, degrees in (0, 180) (default 90)")
    p.add_argument("--radii-ratio", dest="radii_ratio", default="1",
                   help="comma-separated size ratios r > 0: ceil(N/2) spheres of radius 1, "
                        "the others of radius r (default 1)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--workers", default=None,
                   help="single-threaded workers of a LocalCluster (default: CPU count)")
    g.add_argument("--scheduler", default=None, help="address of an existing Dask scheduler")
    p.add_argument("--engine", choices=["openmm", "numpy"], default="openmm",
                   help="relaxation engine (default openmm)")
    p.add_argument("--dv", default="0.01",
                   help="relative volume step, in [1e-9, 0.1] (default 0.01)")
    p.add_argument("--platform", default="auto",
                   help="OpenMM platform: auto, Reference, CPU, CUDA, OpenCL, in any case "
                        "(default auto)")
    p.add_argument("--minimizer", choices=["lbfgs", "newton"], default="lbfgs",
                   help="relaxation of each volume step (openmm engine; newton: Reference "
                        "platform, faster than lbfgs from N ~ 30 to ~200-300; default lbfgs)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=_cmd_sweep, parser=p, resumes=True)


def _parse_sweep(args, parser):
    def floats(text, what):
        try:
            return parse_list(text)
        except ValueError as e:
            parser.error(f"{what}: {e}")

    try:
        ns = parse_range(args.n, "-n")
        seeds = parse_range(args.seeds, "--seeds")
    except ValueError as e:
        parser.error(str(e))
    if min(ns) < 2:
        parser.error(f"-n: need at least 2 spheres, got {min(ns)}")
    from .system import MAX_SPHERES
    if max(ns) > MAX_SPHERES:
        parser.error(f"-n: need at most {MAX_SPHERES} spheres, got {max(ns)}")
    angles = floats(args.contact_angle, "--contact-angle")
    for t in angles:
        if not (math.isfinite(t) and 0.0 < t < 180.0):
            parser.error(f"--contact-angle: {t} is outside the open interval (0, 180) degrees")
    ratios = floats(args.radii_ratio, "--radii-ratio")
    for r in ratios:
        if not (math.isfinite(r) and r > 0.0):
            parser.error(f"--radii-ratio: {r} is not a positive ratio")
    try:
        dv = parse_float(args.dv)
    except ValueError:
        parser.error(f"--dv: not a number: {args.dv!r}")
    if args.scheduler is not None and not args.scheduler.strip():   # (it had run locally)
        parser.error(f"--scheduler: {args.scheduler!r} is no address")
    from .cli import workers_option
    workers = workers_option(args.workers, parser) or os.cpu_count() or 1
    from .protocol import DryingSettings, check_settings, check_start_size, normalize_platform
    # OpenMM's spelling ("cuda" -> "CUDA"): sweep.json and every run's final.json record it,
    # and a rerun with --platform CUDA goes on in the same folder
    settings = {"dv": dv, "engine": args.engine, "platform": normalize_platform(args.platform)}
    if args.minimizer != "lbfgs":     # absent for lbfgs: the settings of earlier sweeps
        settings["minimizer"] = args.minimizer
    try:   # the range of dv, the engine, platform and minimizer: as dry's, before any file
        check_settings(DryingSettings(**settings), names={
            "dv": "--dv", "engine": "--engine", "platform": "--platform", "minimizer": "--minimizer"})
    except ValueError as e:
        parser.error(str(e))
    # a sweep resumes in a folder that is not empty, but not in a drying run's
    problem = own_folder_problem(args.out) or out_dir_problem(args.out)
    runs = os.path.join(args.out, "runs")
    if not problem and os.path.exists(runs) and not os.path.isdir(runs):
        problem = f"--out {args.out}: {runs} is a file, where the sweep keeps its runs' folders"
    if problem:
        parser.error(problem)
    if args.scheduler is None:
        try:
            start_method(settings["platform"])  # a bad OMM_COLLOID_START_METHOD, before any file
        except ValueError as e:
            parser.error(str(e))
    jobs = make_jobs(ns, angles, seeds, ratios)
    coverage = DryingSettings().start_coverage
    for job in {(j["n"], j["contact_angle"], j["radii_ratio"]): j for j in jobs}.values():
        try:   # a start the topology cannot hold: refused before any run, not failed in each
            check_start_size(job_colloids(job), coverage)
        except ValueError as e:
            parser.error(f"--radii-ratio {number_tag(job['radii_ratio'])} (N = {job['n']}): "
                         f"{e}")
    return jobs, settings, workers


def _cmd_sweep(args, parser):
    jobs, settings, workers = _parse_sweep(args, parser)
    keys = {j["key"] for j in jobs}
    t0 = time.time()
    try:
        before = len(keys & set(read_results(os.path.join(args.out, "results.csv"))))
        rows = run_sweep(jobs, args.out, settings, workers=workers, scheduler=args.scheduler,
                         progress=not args.quiet)
    except ValueError as e:
        parser.error(str(e))
    except OSError as e:   # the sweep's own files (a full disk): the runs done are kept
        where = f" ({e.filename})" if e.filename else ""
        res = os.path.join(args.out, "results.csv")
        kept = (f"the runs recorded in {res} are kept, and the same command, with that fixed, "
                "runs the others" if os.path.exists(res) else "nothing was recorded")
        print(f"omm-colloid sweep: cannot go on: {e.strerror or e}{where}; {kept}",
              file=sys.stderr)
        return 1
    except KeyboardInterrupt as e:
        import signal
        from .signals import interrupt_signal
        signum = interrupt_signal(e)
        name = signal.Signals(signum).name
        if not os.path.exists(os.path.join(args.out, "results.csv")):   # (its cluster starting)
            print(f"omm-colloid: sweep interrupted ({name}) before its first run; nothing "
                  "written", file=sys.stderr)
            return 128 + signum
        print(f"omm-colloid: sweep interrupted ({name}); finished runs "
              f"kept in {args.out}/results.csv; the same command goes on (interrupted runs "
              "resume)", file=sys.stderr)
        return 128 + signum
    mine = [r for r in rows if r["key"] in keys]
    failed = [r for r in mine if r["status"] != "completed"]
    print(f"{len(mine)} runs ({len(mine) - len(failed)} completed, {len(failed)} failed; "
          f"{len(mine) - before} run now, {before} from an earlier sweep) in "
          f"{time.time() - t0:.1f} s; results in {os.path.join(args.out, 'results.csv')}")
    for r in failed:
        print(f"failed: {r['key']}: {r['end_reason']} {r['message']}", file=sys.stderr)
    if len(mine) < len(keys):   # stopped on their worker (SIGTERM there): not recorded
        print(f"omm-colloid sweep: {len(keys) - len(mine)} runs not finished (stopped on "
              "their worker, or the disk was full); the same command resumes them",
              file=sys.stderr)
        return 1
    return 1 if failed else 0
