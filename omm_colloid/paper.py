"""The reproductions of Lauga & Brenner, PRL 93, 238301 (2004), as importable functions.

Every table and figure of the paper that the model can produce is built here, so that
``omm-colloid paper`` (:mod:`omm_colloid.cli_paper`) works from an installed package and the
scripts in ``runs/`` are thin wrappers:

========================  ======================================================================
reproduction              what is computed
========================  ======================================================================
Table 1 (:func:`table1`)  contacts n_c, independent forces n_f and modes n_m of the best-known
                          Tammes packings and of simulated critical packings (N = 4..29)
Table 2 (:func:`table2`)  final second moment M for N = 3..14, modal over seeds, beside
                          M_exp, M_m and M_2 of the paper
Figure 3 (:func:`fig3`)   N = 9: M against the droplet volume, M at the critical packing and
                          at the end, snapshots of the packing along the way
Figure 5 (:func:`fig5`)   N = 9, n1 spheres at 160 deg and 9 - n1 at 20 deg, for {n1, n2} =
                          {2,7}, {4,5}, {6,3}, {8,1}, and whether {2,7} and {4,5} give the
                          same packing (:func:`omm_colloid.comparison.compare_packings`)
Uniqueness                fraction of seeds giving the modal packing per N and contact angle
(:func:`uniqueness`)      (the paper's claim of unique packings for 10 <= theta <= 170 deg)
Figure 2 (:func:`fig2`)   the final clusters for N = 3..14 beside the minimal-second-moment
                          clusters of :mod:`omm_colloid.minmoment`
========================  ======================================================================

Each reproduction is split into a list of *jobs* (picklable dicts: one drying run, one Table 1
row or one minimal-moment search), run by :func:`run_jobs` in a
``concurrent.futures.ProcessPoolExecutor`` (identical jobs are run once, so Table 2, Figure 3
and the uniqueness grid share their 90 degree runs), and an *assembly* step that turns the
results into a summary (JSON-ready dict), a Markdown section and figures. Every drying run
writes its folder (``topology.pdb``, ``trajectory.dcd``, ``frames.csv``, ``final.json``) under
``OUT/runs/``. The paper's numbers appear only as labelled reference columns
(:mod:`omm_colloid.reference`, :data:`PAPER_TABLE1`, :data:`PAPER_FIG5`).

Units: lengths in a (the sphere radius), second moments in a^2, volumes in a^3.
"""
from __future__ import annotations

import csv
import io
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field

import numpy as np

from .comparison import SAME_PACKING_TOL, compare_packings
from .output import atomic_write_text, write_json
from .ranges import number_tag
from .reference import PAPER_FIG3, PAPER_TABLE2, paper_model_mean_error

__all__ = ["NS_TABLE2", "PAPER_TABLE1", "PAPER_FIG5", "FIG5_MIXTURES", "TABLE2_VARIANTS", "SAME_M",
           "PaperConfig", "run_jobs", "run_job", "dry_job", "modal", "packing_classes",
           "table1_jobs", "table1_assemble", "table1_render", "table1", "write_table1",
           "table2_jobs", "table2_assemble", "table2", "write_table2",
           "fig3_jobs", "fig3_assemble", "fig3", "fig5_jobs", "fig5_assemble", "fig5",
           "uniqueness_jobs", "uniqueness_assemble", "uniqueness", "minmoment_jobs",
           "fig2_assemble", "draw_cluster", "reproduce"]

# the paper's numbers, for the reference columns only
from .reference import PAPER_FIG3_INSERTS, PAPER_FIG5, PAPER_TABLE1  # noqa: E402

#: The mixtures of Figure 5: (n1 at FIG5_ANGLES[0], n2 at FIG5_ANGLES[1]).
FIG5_MIXTURES = ((2, 7), (4, 5), (6, 3), (8, 1))
FIG5_ANGLES = (160.0, 20.0)

#: N of Table 2 (the paper's range).
NS_TABLE2 = tuple(range(3, 15))

#: Table 2 sensitivity variants: DryingSettings overrides.
TABLE2_VARIANTS = {
    "default": {},
    "delta=0.01": {"regularization": 0.01},
    "delta=0.2": {"regularization": 0.2},
    "law=volume": {"law": "volume"},
    "potential=power": {"potential": "power"},
}

#: Two runs give the same Table 2 entry when their final M agree to 0.2 % (runs/table2.py).
SAME_M = 2e-3
#: Table 1: sensitivity check with contacts within 0.2 % of d0.
TIGHT = 0.002
#: Columns of table2.csv / the rows of table2.json (one per drying run).
TABLE2_ROW_KEYS = ["n", "contact_angle", "seed", "variant", "second_moment", "status",
                   "end_reason", "max_overlap_run", "critical_min_angle_deg", "n_frames",
                   "wall_s"]


def _log(msg):
    print(msg, file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------------------------
# jobs
# ---------------------------------------------------------------------------------------------

def _run_name(n, angles, seed, variant, critical=False):
    angles = tuple(float(a) for a in angles)
    if len(set(angles)) == 1:   # (number_tag: 90 and 90.000001 are two folders)
        tag = f"theta{number_tag(angles[0])}"
    else:
        groups = []
        for a in dict.fromkeys(angles):
            groups.append(f"{angles.count(a)}x{number_tag(a)}")
        tag = "mixed_" + "_".join(groups)
    name = f"N{n:02d}_{tag}_seed{seed}_{variant}"
    return name + "_critical" if critical else name


def dry_job(root, n, angles, seed=0, variant="default", settings=None, stop_at_critical=False,
            start=None):
    """A drying-run job: ``n`` unit spheres with contact angles ``angles`` (one per sphere).

    A folder that already holds a finished run of the same job (final.json: status completed
    or failed, the same settings, angles, start and omm_colloid version, made by this code:
    the same :func:`~omm_colloid.protocol.source_digest`) is read back instead of run again;
    an interrupted one, or one killed after a checkpoint (same settings, angles, start and
    version), is resumed from its checkpoint by this code. Delete the folder to run it afresh.

    Parameters
    ----------
    root : str
        The run is written to ``root/runs/<name>`` (DCD, frames.csv, final.json).
    n : int
    angles : sequence of float
        Contact angles in degrees, one per sphere.
    seed : int
    variant : str
        A name for the settings overrides (part of the folder name), e.g. "default".
    settings : dict, optional
        :class:`~omm_colloid.protocol.DryingSettings` overrides.
    stop_at_critical : bool
    start : dict, optional
        ``{"from": run folder, "above_critical": X}``: begin at that run's last frame at a
        volume of at least X times its critical volume (:func:`analysis.start_from_run`),
        instead of the random start.

    Returns
    -------
    dict
        The job (its ``key`` identifies identical jobs).
    """
    angles = tuple(float(a) for a in angles)
    name = _run_name(n, angles, seed, variant, stop_at_critical)
    spread = max(abs(a - 90.0) for a in angles)
    cost = n * (1.0 + spread / 40.0) * (0.3 if stop_at_critical else 1.0)
    if len(set(angles)) > 1:
        cost *= 4.0
    return {"kind": "dry", "key": name, "n": int(n), "angles": angles, "seed": int(seed),
            "variant": variant, "settings": dict(settings or {}),
            "stop_at_critical": bool(stop_at_critical), "start": start,
            "out": os.path.join(root, "runs", name), "cost": cost,
            "label": f"dry {name}"}


def table1_row_job(root, n, seed=0):
    """A Table 1 row: reference rigidity counts + one drying run stopped at V_c."""
    job = dry_job(root, n, [90.0] * n, seed, "default", stop_at_critical=True)
    job.update(kind="table1", key="table1-" + job["key"], label=f"table1 N={n}")
    return job


def minmoment_jobs(ns):
    """Minimal-second-moment searches (:func:`omm_colloid.minmoment.min_moment_cluster`)."""
    return [{"kind": "minmoment", "key": f"minmoment-N{n}", "n": int(n), "cost": 1.5 * n,
             "label": f"min-moment N={n}"} for n in ns]


def _dry_from_job(job):
    from .protocol import DryingSettings, dry
    from .system import Colloids
    s = DryingSettings(seed=job["seed"], stop_at_critical=job["stop_at_critical"],
                       **job["settings"])
    colloids = Colloids((1.0,) * job["n"], job["angles"])
    start = None
    if job.get("start"):
        from .analysis import start_from_run
        start = start_from_run(job["start"]["from"], job["n"],
                               above_critical=job["start"]["above_critical"],
                               radii=colloids.radii, contact_angles=colloids.contact_angles_deg)
    from . import __version__
    from .output import read_final
    from .protocol import CheckpointDamaged, resume_problem, same_run, source_digest
    fin = read_final(job["out"])
    versions = (fin or {}).get("versions", {})
    if fin is not None and (not same_run(fin, colloids, s)
                            or versions.get("omm_colloid") != __version__
                            or _start_key(fin.get("start")) != _start_key(start)):
        fin = None    # another job's run: run this one afresh over it
    if fin is not None and fin.get("status") in ("completed", "failed"):
        if versions.get("omm_colloid_source") == source_digest():
            return _FinishedRun(job["out"], fin)
        fin = None    # finished by other code: run afresh (an interrupted run still resumes)
    os.makedirs(job["out"], exist_ok=True)
    if fin is not None and resume_problem(job["out"], fin) is None:
        try:
            return dry(colloids, s, out_dir=job["out"], resume=True)
        except CheckpointDamaged as e:   # our own folder: the run starts afresh over it
            _log(f"{job['out']}: {e}: the run starts afresh")
    return dry(colloids, s, out_dir=job["out"], start=start)


def _start_key(start):
    """What identifies a start (:func:`omm_colloid.protocol.start_key`)."""
    from .protocol import start_key
    return start_key(start)


class _FinishedRun:
    """A finished run read back from its folder: the attributes of ``dry``'s result that
    :func:`_dry_result` and :func:`_table1_row` use."""

    def __init__(self, out, fin):
        from .protocol import read_frames
        self.frames = read_frames(out)
        self.critical, self.second_moment = fin.get("critical"), fin["second_moment"]
        self.status, self.end_reason = fin["status"], fin.get("end_reason")
        self.positions, self.wall_s = np.asarray(fin["positions"]), fin.get("wall_s")


def _dry_result(job, r):
    angles = job["angles"]
    crit = r.critical
    return {"n": job["n"], "contact_angle": angles[0] if len(set(angles)) == 1 else None,
            "contact_angles": list(angles), "seed": job["seed"], "variant": job["variant"],
            "second_moment": r.second_moment, "status": r.status, "end_reason": r.end_reason,
            "max_overlap_run": max((f["max_overlap"] for f in r.frames), default=float("nan")),
            "critical_min_angle_deg": crit["min_angle_deg"] if crit else None,
            "n_frames": len(r.frames), "wall_s": r.wall_s,
            "positions": np.asarray(r.positions).tolist(),
            "final_droplet_radius": r.frames[-1]["droplet_radius"] if r.frames else None,
            "critical": crit,
            "trace": {k: [f[k] for f in r.frames]
                      for k in ("volume", "second_moment", "droplet_radius", "n_contacts")},
            "run_dir": job["out"], "read_back": isinstance(r, _FinishedRun)}


def _table1_row(job):
    from .packing import CONTACT_TOLERANCE, contact_pairs, load_reference_packing
    from .rigidity import rigidity
    n, seed = job["n"], job["seed"]
    t0 = time.time()
    ref_pos = load_reference_packing(n)
    ref = rigidity(ref_pos)
    r = _dry_from_job(job)
    out = {"n": n, "seed": seed, "paper": PAPER_TABLE1.get(n), "reference": ref.summary(),
           "run_dir": job["out"]}
    if r.critical is None:
        out["simulated"] = None
        out["status"] = f"{r.status}: {r.end_reason}"
        return out
    pos = np.asarray(r.critical["positions"])
    sim = rigidity(pos, pairs=contact_pairs(pos, 1.0, CONTACT_TOLERANCE))
    tight = rigidity(pos, pairs=contact_pairs(pos, 1.0, TIGHT))
    cmp_all = compare_packings(ref_pos, pos, center=False)
    cmp_core = compare_packings(ref_pos, pos, center=False, exclude_a=ref.mobile)
    gaps = np.sort(np.linalg.norm(pos[:, None] - pos[None], axis=-1)[np.triu_indices(n, 1)]) / 2 - 1
    out.update(simulated=sim.summary(), simulated_tight=tight.summary(),
               compare=cmp_all.summary(), compare_without_mobile=cmp_core.summary(),
               critical_frame=r.critical["frame"], critical_volume=r.critical["volume"],
               largest_contact_gap=float(np.max(gaps[gaps < CONTACT_TOLERANCE], initial=-np.inf)),
               smallest_open_gap=float(np.min(gaps[gaps >= CONTACT_TOLERANCE], initial=np.inf)),
               critical_positions=pos.tolist(), status=r.status, wall_s=time.time() - t0)
    return out


def run_job(job):
    """Run one job (a dict from :func:`dry_job`, :func:`table1_row_job` or
    :func:`minmoment_jobs`) and return its result dict (picklable). Raises
    KeyboardInterrupt(signal number) without starting once a signal has stopped a run in
    this process (:func:`omm_colloid.protocol.signal_seen`): a stopping pool's worker starts
    nothing new, and the command exits 128 + that signal (``cli.quiet_pipe``)."""
    from .protocol import signal_seen
    signum = signal_seen()
    if signum:
        raise KeyboardInterrupt(signum)
    t0 = time.time()
    if job["kind"] == "dry":
        res = _dry_result(job, _dry_from_job(job))
    elif job["kind"] == "table1":
        res = _table1_row(job)
    elif job["kind"] == "minmoment":
        try:
            from .minmoment import min_moment_cluster
        except ImportError as e:  # the module is optional
            return {"n": job["n"], "available": False, "error": str(e), "wall_s": 0.0}
        res = dict(min_moment_cluster(job["n"]), available=True)
    else:
        raise ValueError(f"unknown job kind {job['kind']!r}")
    res.setdefault("wall_s", time.time() - t0)
    res["job_wall_s"] = time.time() - t0
    signum = signal_seen()
    if signum:   # its drying met a stop signal (kept; it may have completed)
        res["stopped_by"] = signum
    return res


def _describe(job, res):
    if job["kind"] == "minmoment":
        return (f"M_2 = {res['second_moment']:.4f}" if res.get("available")
                else "minmoment not available")
    if job["kind"] == "table1":
        s = res.get("simulated")
        return (f"n_c n_f n_m = {s['n_c']} {s['n_f']} {s['n_m']}" if s else res.get("status"))
    back = ", read back from its folder" if res.get("read_back") else ""
    return f"M = {res['second_moment']:.4f} ({res['status']}: {res['end_reason']}{back})"


def run_jobs(jobs, workers=None, progress=True):
    """Run ``jobs`` (identical keys once), longest first, in a process pool.

    Parameters
    ----------
    jobs : list of dict
    workers : int, optional
        Worker processes (default ``os.cpu_count()``); 1 runs in this process.
    progress : bool
        One line per finished job on stderr.

    Returns
    -------
    dict
        key -> result.
    """
    uniq = {}
    for j in jobs:
        uniq.setdefault(j["key"], j)
    todo = sorted(uniq.values(), key=lambda j: -j.get("cost", 1.0))
    workers = max(1, int(workers or os.cpu_count() or 1))
    t0 = time.time()
    out = {}

    def report(i, job, res):
        if progress:
            _log(f"[{i}/{len(todo)} {time.time() - t0:6.0f} s] {job['label']}: "
                 f"{_describe(job, res)} ({res.get('job_wall_s', 0.0):.1f} s)")

    from .protocol import signal_seen
    signal_seen(reset=True)   # a signal an earlier drying of this process met is not ours
    serial = workers == 1 or len(todo) <= 1

    def done(i, job, res):
        out[job["key"]] = res
        report(i, job, res)
        if res.get("stopped_by"):   # the run a signal stopped (kept, resumable) ends the
            # pool, the last one too: exit 128 + it (a worker signalled alone says so)
            raise (KeyboardInterrupt(res["stopped_by"]) if serial
                   else _worker_stopped(res["stopped_by"]))

    if serial:
        for i, job in enumerate(todo, 1):
            done(i, job, run_job(job))
    else:
        pool_map(run_job, todo, workers, done)
    return out


def pool_map(func, items, workers, on_result):
    """Run ``func(item)`` for each of ``items`` in a pool of ``workers`` processes and call
    ``on_result(i, item, result)`` here as each finishes (``i`` counts from 1): the one pool
    loop of ``run_jobs`` and the run scripts.

    A stop signal (SIGINT, SIGTERM: KeyboardInterrupt in this process, or raised by a worker
    that a signal reached alone, which says so on stderr) stops the workers
    (:func:`stop_workers`: each drying ends after its step, kept) and is raised again, so that
    the command exits 128 + signal. A worker that died (killed by SIGKILL, or by the kernel
    out of memory: the pool is broken) stops the others and raises
    :class:`~omm_colloid.signals.WorkerLost`, one line and exit 1, not a traceback. An error
    raised by a job or by ``on_result`` stops the workers too, then goes on up."""
    from concurrent.futures.process import BrokenProcessPool
    from multiprocessing.connection import wait
    from .signals import WorkerLost, default_handlers, in_job, interrupt_once, interrupt_signal
    ex = ProcessPoolExecutor(max_workers=workers, initializer=default_handlers)
    futs = {ex.submit(in_job, func, item): item for item in items}   # the workers start here
    with interrupt_once():   # also over the stop: a signal's second copy does not cut it
        try:
            for i, f in enumerate(as_completed(futs), 1):
                try:
                    res = f.result()
                except KeyboardInterrupt as e:   # raised in a worker: a signal sent to it alone
                    raise _worker_stopped(interrupt_signal(e)) from None
                except SystemExit as e:   # a worker's dry_or_stop / SIGTERM: 128 + signal
                    # (from args: once distributed is imported, tblib unpickles it without
                    # calling __init__, so e.code is None)
                    sig = _stop_signal(e.args[0] if e.args else e.code)
                    if sig is None:
                        raise
                    raise _worker_stopped(sig) from None
                except BrokenProcessPool:
                    # an idle worker that a signal reached alone ends the pool too: say so
                    procs = list(getattr(ex, "_processes", {}).values())
                    ready = wait([p.sentinel for p in procs], 0)
                    dead = [p for p in procs if p.sentinel in ready]
                    stop_workers(ex)   # (joins the pool's thread, which reaps them)
                    stops = {_stop_signal(p.exitcode) for p in dead}
                    if dead and None not in stops:   # SIGTERM, SIGINT: not a lost worker
                        raise _worker_stopped(min(stops)) from None
                    raise WorkerLost("a worker process died (killed, or out of memory): the "
                                     "pool stops") from None
                on_result(i, futs[f], res)
        except BaseException:   # a signal, a lost worker, an error of a job or of on_result:
            stop_workers(ex)    # no worker goes on (exit would wait for every queued job)
            raise
    ex.shutdown()


def _stop_signal(exitcode):
    """SIGINT or SIGTERM when a worker's exit code says that one ended it (killed by it:
    -signal; left on the SystemExit of :func:`~omm_colloid.signals.default_handlers`:
    128 + signal), else None."""
    import signal
    for sig in (signal.SIGINT, signal.SIGTERM):
        if exitcode in (-sig, 128 + sig):
            return sig
    return None


def _worker_stopped(signum):
    """Say that a signal stopped one of a pool's workers; the KeyboardInterrupt(signum) that
    stops the pool (exit 128 + signum)."""
    import signal
    _log(f"a worker was stopped by {signal.Signals(signum).name}: the pool stops")
    return KeyboardInterrupt(signum)


#: seconds a worker is given to end its run cleanly after SIGTERM before it is killed
STOP_GRACE_S = 30.0
#: seconds between the leave signals sent to a stopped pool's workers still there
LEAVE_EVERY_S = 0.5


def stop_workers(ex):
    """Cancel the jobs not started and stop the workers: each gets SIGTERM, on which ``dry``
    ends its run after the current volume step with its frames kept (status "interrupted":
    a rerun resumes it), and is killed if it has not exited after :data:`STOP_GRACE_S`. A
    worker still there is sent :func:`~omm_colloid.signals.leave_signal` every
    :data:`LEAVE_EVERY_S`, which ends it only while it waits in the job queue (it may
    otherwise wait there for ever in a pool that lost a worker; inside a job, or sending
    its result, the signal is ignored)."""
    import multiprocessing
    import os
    from multiprocessing.connection import wait
    from .signals import leave_signal
    # the pool's own thread, which reaps the workers once they are gone (shutdown forgets it)
    manager = getattr(ex, "_executor_manager_thread", None)
    ex.shutdown(wait=False, cancel_futures=True)
    workers = multiprocessing.active_children()
    for p in workers:
        p.terminate()
    # each worker's sentinel is ready once it has exited, whichever thread reaps it (a broken
    # pool's own thread joins them too: p.join here could then return with p still "alive")
    left, deadline = {p.sentinel: p for p in workers}, time.time() + STOP_GRACE_S
    while left and time.time() < deadline:
        for done in wait(list(left), max(0.0, min(LEAVE_EVERY_S, deadline - time.time()))):
            left.pop(done)
        for p in left.values() if leave_signal() is not None else ():
            try:
                os.kill(p.pid, leave_signal())
            except OSError:   # (gone meanwhile)
                pass
    for p in left.values():
        p.kill()
    if manager is not None:
        manager.join(STOP_GRACE_S)


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------

def modal(values):
    """The value shared (to :data:`SAME_M`, relative) by most runs, and that fraction.

    Parameters
    ----------
    values : sequence of float

    Returns
    -------
    (float, float)
        The modal value (the first one reaching the largest count) and the fraction of values
        within ``SAME_M`` of it.
    """
    best, count = None, 0
    for v in values:
        c = sum(abs(w - v) / v < SAME_M for w in values)
        if c > count:
            best, count = v, c
    return best, count / len(values)


def packing_classes(clusters, tol=SAME_PACKING_TOL):
    """Group clusters into packings (same up to rotation, reflection, relabelling, scale).

    Greedy: each cluster joins the first class whose representative (its first member) it
    matches by :func:`~omm_colloid.comparison.compare_packings` (``center=True``,
    ``scale_free=True``, rmsd <= ``tol``), else starts a new class.

    Parameters
    ----------
    clusters : sequence of (N, 3) array_like
    tol : float

    Returns
    -------
    list of list of int
        Indices into ``clusters``, largest class first (ties: the earlier class first).
    """
    classes = []
    for i, c in enumerate(clusters):
        for cl in classes:
            if compare_packings(clusters[cl[0]], c, center=True, scale_free=True, tol=tol).same:
                cl.append(i)
                break
        else:
            classes.append([i])
    return sorted(classes, key=lambda cl: (-len(cl), cl[0]))


def _rel(x, ref):
    return (x - ref) / ref


def _pct(x, digits=2):
    return f"{100 * x:+.{digits}f} %"


# ---------------------------------------------------------------------------------------------
# Table 1
# ---------------------------------------------------------------------------------------------

def table1_jobs(root, ns=range(4, 30), seed=0):
    """Jobs of Table 1: one row per N (reference counts + a run stopped at V_c)."""
    return [table1_row_job(root, n, seed) for n in ns]


def _triple(d):
    return f"{d['n_c']} {d['n_f']} {d['n_m']}"


def _mob(d):
    return ",".join(f"{i}({f})" for i, f in zip(d["mobile"], d["freedoms"])) or "-"


def table1_render(rows, heading="#"):
    """Markdown of Table 1 (reference and simulated) from the rows of :func:`table1_assemble`."""
    ref_agree = sum(tuple(r["reference"][k] for k in ("n_c", "n_f", "n_m")) == r["paper"]
                    for r in rows)
    sim_rows = [r for r in rows if r.get("simulated")]
    sim_agree = sum(tuple(r["simulated"][k] for k in ("n_c", "n_f", "n_m")) == r["paper"]
                    for r in sim_rows)
    same = sum(r["compare"]["same"] for r in sim_rows)
    both = sum(r["compare"]["same"] and tuple(r["simulated"][k] for k in ("n_c", "n_f", "n_m"))
               == r["paper"] for r in sim_rows)
    h = heading
    md = io.StringIO()
    md.write(f"{h} Table 1: critical packings, contacts n_c, independent forces n_f, modes n_m\n\n")
    md.write("n_m = 2N - 2 + n_f - n_c; n_d = continuous freedoms of the contact graph on the "
             "sphere (2N - 3 - rank of its rigidity matrix); 'mobile' = circles that move "
             "with respect to the rigid backbone, with their freedoms (2 free, 1 in a slot).\n\n")
    md.write(f"{h}# Reference (best-known Tammes packings): {ref_agree}/{len(rows)} rows equal "
             "the paper's\n\n")
    md.write("| N | n_c n_f n_m (ours) | n_c n_f n_m (paper, reference) | n_s | n_d | "
             "n_m = 1 + n_d | min angle (deg) | mobile (freedoms) | rattlers |\n")
    md.write("|---|---|---|---|---|---|---|---|---|\n")
    for r in rows:
        d, p = r["reference"], r["paper"]
        md.write(f"| {r['n']} | {_triple(d)} | {' '.join(map(str, p))} | {d['n_s']} | {d['n_d']} "
                 f"| {'yes' if d['check'] else 'no'} | {d['min_angle_deg']:.6f} | {_mob(d)} | "
                 f"{','.join(map(str, d['rattlers'])) or '-'} |\n")
    md.write(f"\n{h}# Simulated (critical frame of one drying run per N, seed "
             f"{rows[0]['seed']}, 90 deg): {sim_agree}/{len(sim_rows)} rows equal the paper's; "
             f"{same}/{len(sim_rows)} packings are the reference one (rmsd <= "
             f"{sim_rows[0]['compare']['tol'] if sim_rows else ''}); both: {both}\n\n")
    md.write("| N | n_c n_f n_m (1 %) | n_c n_f n_m (0.2 %) | paper (reference) | n_d | "
             "n_m = 1 + n_d | min angle (deg) | ref. min angle | rmsd to ref. | "
             "rmsd w/o ref. mobile | same packing | counts = paper | mobile (freedoms) | "
             "largest contact gap / smallest open gap (d0) |\n")
    md.write("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    for r in rows:
        s = r.get("simulated")
        if not s:
            md.write(f"| {r['n']} | {r['status']} |\n")
            continue
        c, cc = r["compare"], r["compare_without_mobile"]
        md.write(f"| {r['n']} | {_triple(s)} | {_triple(r['simulated_tight'])} | "
                 f"{' '.join(map(str, r['paper']))} | {s['n_d']} | "
                 f"{'yes' if s['check'] else 'no'} | {s['min_angle_deg']:.4f} | "
                 f"{r['reference']['min_angle_deg']:.4f} | {c['rmsd']:.3f} | {cc['rmsd']:.3f} | "
                 f"{'yes' if c['same'] else ('yes, but mobile' if cc['same'] else 'no')} | "
                 f"{'yes' if tuple(s[k] for k in ('n_c', 'n_f', 'n_m')) == r['paper'] else 'no'} | "
                 f"{_mob(s)} | "
                 f"{r['largest_contact_gap']:.1e} / {r['smallest_open_gap']:.1e} |\n")
    return md.getvalue()


def table1_assemble(results, root, ns=range(4, 30), seed=0):
    """Rows of Table 1 (one dict per N) from the results of :func:`table1_jobs`."""
    return [results[j["key"]] for j in table1_jobs(root, ns, seed)]


def _table1_summary(rows):
    out = {}
    for r in rows:
        s = r.get("simulated")
        out[str(r["n"])] = {
            "reference_packing": [r["reference"][k] for k in ("n_c", "n_f", "n_m")],
            "simulated": [s[k] for k in ("n_c", "n_f", "n_m")] if s else None,
            "simulated_same_as_reference": bool(r["compare"]["same"]) if s else None,
            "simulated_rmsd_to_reference": r["compare"]["rmsd"] if s else None,
            "paper_reference_column": list(r["paper"]) if r["paper"] else None}
    return out


def write_table1(out, rows, wall_s):
    """``out/table1.md``, ``table1.csv``, ``table1.json`` (atomic); returns the Markdown."""
    from .packing import CONTACT_TOLERANCE
    md = table1_render(rows)
    os.makedirs(out, exist_ok=True)
    atomic_write_text(os.path.join(out, "table1.md"), md)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["n", "ref_n_c", "ref_n_f", "ref_n_m", "ref_n_d", "ref_min_angle_deg",
                "paper_n_c", "paper_n_f", "paper_n_m", "sim_n_c", "sim_n_f", "sim_n_m",
                "sim_n_d", "sim_min_angle_deg", "sim_tight_n_c", "sim_tight_n_f",
                "sim_tight_n_m", "rmsd_to_reference", "rmsd_without_mobile", "same_packing"])
    for r in rows:
        d, s, t = r["reference"], r.get("simulated") or {}, r.get("simulated_tight") or {}
        w.writerow([r["n"], d["n_c"], d["n_f"], d["n_m"], d["n_d"], f"{d['min_angle_deg']:.9f}",
                    *r["paper"], s.get("n_c"), s.get("n_f"), s.get("n_m"), s.get("n_d"),
                    f"{s['min_angle_deg']:.6f}" if s else "", t.get("n_c"), t.get("n_f"),
                    t.get("n_m"), r.get("compare", {}).get("rmsd"),
                    r.get("compare_without_mobile", {}).get("rmsd"),
                    r.get("compare", {}).get("same")])
    atomic_write_text(os.path.join(out, "table1.csv"), buf.getvalue())
    write_json(os.path.join(out, "table1.json"),
               {"rows": rows, "contact_tolerance": CONTACT_TOLERANCE, "tight_tolerance": TIGHT,
                "wall_s": wall_s, "note": "'paper' = Lauga & Brenner (2004) Table 1, "
                "reference column only"})
    return md


def table1(out, ns=range(4, 30), seed=0, workers=None, progress=True):
    """Table 1: run, write ``out/table1.{md,csv,json}`` and the runs (``out/runs/``).

    Parameters
    ----------
    out : str
    ns : iterable of int
        N of the rows (4..29).
    seed : int
    workers : int, optional
    progress : bool

    Returns
    -------
    str
        The Markdown table.
    """
    t0 = time.time()
    ns = list(ns)
    res = run_jobs(table1_jobs(out, ns, seed), workers, progress)
    return write_table1(out, table1_assemble(res, out, ns, seed), time.time() - t0)


# ---------------------------------------------------------------------------------------------
# Table 2
# ---------------------------------------------------------------------------------------------

def table2_jobs(root, ns=range(3, 15), seeds=(0,), angles=(90.0,), sensitivity=False):
    """Jobs of Table 2: every N x angle x seed (default settings), plus the sensitivity
    variants of :data:`TABLE2_VARIANTS` at seed 0 and 90 degrees when ``sensitivity``."""
    jobs = []
    for n in ns:
        for a in angles:
            for s in seeds:
                jobs.append(dry_job(root, n, [a] * n, s))
        if sensitivity:
            for v, kw in TABLE2_VARIANTS.items():
                if v != "default":
                    jobs.append(dry_job(root, n, [90.0] * n, 0, v, kw))
    return jobs


def table2_assemble(results, root, ns=range(3, 15), seeds=(0,), angles=(90.0,),
                    sensitivity=False, uniqueness_section=None, minmoment=None):
    """Table 2 from the results of :func:`table2_jobs`.

    Parameters
    ----------
    results : dict
        key -> result (:func:`run_jobs`).
    root, ns, seeds, angles, sensitivity
        As given to :func:`table2_jobs`.
    uniqueness_section : bool, optional
        Add the section "uniqueness by final M" over ``angles`` (default: when more than one
        angle).
    minmoment : dict, optional
        N -> result of the minimal-moment search; adds the columns "M_2 (our search)" and
        "same packing as ours" (compare_packings of the final clusters).

    Returns
    -------
    (dict, str, list)
        Summary, Markdown, one row per run (:data:`TABLE2_ROW_KEYS`).
    """
    ns = list(ns)
    jobs = table2_jobs(root, ns, seeds, angles, sensitivity)
    runs = [results[j["key"]] for j in jobs]
    rows = [{k: r[k] for k in TABLE2_ROW_KEYS} for r in runs]
    if uniqueness_section is None:
        uniqueness_section = len(angles) > 1

    def pick(n, angle=90.0, variant="default"):
        return [r for r in runs if r["n"] == n and r["contact_angle"] == angle
                and r["variant"] == variant]

    base = 90.0 if 90.0 in angles else angles[0]
    table, errs_exp = [], []
    for n in ns:
        rs = pick(n, base)
        m, frac = modal([r["second_moment"] for r in rs])
        rep = next(r for r in rs if abs(r["second_moment"] - m) / m < SAME_M)
        e, mm_, m2 = PAPER_TABLE2[n]
        errs_exp.append(abs(m - e) / e)
        row = {"n": n, "M": m, "seed_fraction": frac, "M_exp": e, "M_m": mm_, "M_2": m2,
               "err_exp": (m - e) / e, "err_m": (m - mm_) / mm_, "err_2": (m - m2) / m2,
               "max_overlap": max(r["max_overlap_run"] for r in rs),
               "representative_seed": rep["seed"], "positions": rep["positions"],
               "end_reason": rep["end_reason"]}
        mm = (minmoment or {}).get(n)
        if mm and mm.get("available"):
            c = compare_packings(rep["positions"], mm["positions"], center=True,
                                 scale_free=True)
            row.update(M_2_ours=mm["second_moment"], same_as_min_moment=bool(c.same),
                       rmsd_to_min_moment=c.rmsd)
        table.append(row)
    mean_err = sum(errs_exp) / len(errs_exp)
    within = sum(abs(t["err_m"]) < 5e-3 for t in table)
    has_mm = any("M_2_ours" in t for t in table)

    lines = ["| N | M (ours) | M_exp | M_m | M_2 | (M-M_exp)/M_exp | (M-M_m)/M_m | (M-M_2)/M_2 |"
             " seeds agreeing | max overlap |" + (" M_2 (our search) | same packing as our "
                                                  "M_2 cluster (rmsd) |" if has_mm else ""),
             "|---|---|---|---|---|---|---|---|---|---|" + ("---|---|" if has_mm else "")]
    for t in table:
        line = (f"| {t['n']} | {t['M']:.3f} | {t['M_exp']:.3f} | {t['M_m']:.3f} | "
                f"{t['M_2']:.3f} | {100 * t['err_exp']:+.2f} % | {100 * t['err_m']:+.2f} % | "
                f"{100 * t['err_2']:+.2f} % | {100 * t['seed_fraction']:.0f} % | "
                f"{100 * t['max_overlap']:.3f} % |")
        if has_mm:
            line += (f" {t['M_2_ours']:.3f} | {'yes' if t['same_as_min_moment'] else 'no'} "
                     f"({t['rmsd_to_min_moment']:.3f}) |" if "M_2_ours" in t else " - | - |")
        lines.append(line)
    lines.append("")
    lines.append(f"Mean |M - M_exp| / M_exp over N = {ns[0]}..{ns[-1]}: ours "
                 f"{100 * mean_err:.2f} %, the paper's model {100 * paper_model_mean_error():.2f} "
                 f"% (reference, N = 3..14). N within 0.5 % of M_m: {within} of {len(table)}.")
    summary = {"table": table, "mean_err_exp": mean_err,
               "paper_model_mean_err_exp": paper_model_mean_error(), "within_0.5pct_of_M_m": within,
               "seeds": list(seeds), "contact_angle": base}

    if sensitivity:
        lines += ["", "Sensitivity (seed 0, 90 deg): final M for each modelling choice", "",
                  "| N | " + " | ".join(TABLE2_VARIANTS) + " |",
                  "|---" * (len(TABLE2_VARIANTS) + 1) + "|"]
        sens = {}
        for n in ns:
            vals = {v: (pick(n, 90.0, v) or [None])[0] for v in TABLE2_VARIANTS}
            vals["default"] = [r for r in pick(n) if r["seed"] == 0][0]
            sens[n] = {v: r["second_moment"] for v, r in vals.items()}
            lines.append(f"| {n} | " + " | ".join(f"{sens[n][v]:.3f}" for v in TABLE2_VARIANTS)
                         + " |")
        summary["sensitivity"] = sens
    if uniqueness_section:
        lines += ["", "Uniqueness: fraction of seeds giving the modal packing (M within 0.2 %)", "",
                  "| N | " + " | ".join(f"{a:g} deg" for a in angles) + " | all angles |",
                  "|---" * (len(angles) + 2) + "|"]
        uniq, n_same, n_all = {}, 0, 0
        for n in ns:
            cells, allm = [], []
            for a in angles:
                ms = [r["second_moment"] for r in pick(n, a)]
                allm += ms
                cells.append(modal(ms))
            m_all, f_all = modal(allm)
            n_same += round(f_all * len(allm))
            n_all += len(allm)
            uniq[n] = {f"{a:g}": {"M": c[0], "fraction": c[1]} for a, c in zip(angles, cells)}
            uniq[n]["all"] = {"M": m_all, "fraction": f_all}
            lines.append(f"| {n} | " + " | ".join(f"{100 * c[1]:.0f} % (M={c[0]:.3f})"
                                                   for c in cells)
                         + f" | {100 * f_all:.0f} % |")
        lines.append("")
        lines.append(f"Runs giving their N's modal packing over all seeds and angles: "
                     f"{n_same} of {n_all} ({100 * n_same / n_all:.0f} %).")
        summary["uniqueness"] = uniq
    return summary, "\n".join(lines) + "\n", rows


def write_table2(out, summary, md, rows, wall_s=None, workers=None):
    """``out/table2.md``, ``table2.json``, ``table2.csv`` (atomic); returns the Markdown."""
    if wall_s is not None:
        md = md + f"\n{len(rows)} runs in {wall_s:.0f} s with {workers} workers.\n"
    os.makedirs(out, exist_ok=True)
    atomic_write_text(os.path.join(out, "table2.md"), md)
    slim = dict(summary, table=[{k: v for k, v in t.items() if k != "positions"}
                                for t in summary["table"]])
    write_json(os.path.join(out, "table2.json"), {"summary": slim, "runs": rows})
    keys = TABLE2_ROW_KEYS
    atomic_write_text(os.path.join(out, "table2.csv"),
                      ",".join(keys) + "\n" + "".join(",".join(str(r[k]) for k in keys) + "\n"
                                                      for r in rows))
    return md


def table2(out, ns=range(3, 15), seeds=(0, 1, 2, 3), angles=(30.0, 90.0, 150.0),
           sensitivity=True, workers=None, progress=True):
    """Table 2 (runs/table2.py): run, write ``out/table2.{md,json,csv}`` and ``out/runs/``.

    Parameters
    ----------
    out : str
    ns : iterable of int
    seeds : sequence of int
    angles : sequence of float
        Contact angles of the uniqueness section; Table 2 itself uses 90 degrees.
    sensitivity : bool
        Add the modelling variants (:data:`TABLE2_VARIANTS`, seed 0, 90 degrees).
    workers : int, optional
    progress : bool

    Returns
    -------
    str
        The Markdown.
    """
    t0 = time.time()
    ns = list(ns)
    jobs = table2_jobs(out, ns, seeds, angles, sensitivity)
    res = run_jobs(jobs, workers, progress)
    summary, md, rows = table2_assemble(res, out, ns, seeds, angles, sensitivity)
    return write_table2(out, summary, md, rows, time.time() - t0,
                        workers or os.cpu_count() or 1)


# ---------------------------------------------------------------------------------------------
# rendering
# ---------------------------------------------------------------------------------------------

def _mpl():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _principal_frame(pos):
    """Rotation (rows: screen x, screen y, towards the viewer) from the principal axes,
    tilted a little so that no sphere hides exactly behind another."""
    c = np.asarray(pos, float) - np.mean(pos, axis=0)
    if len(c) < 3:
        return np.eye(3)
    _, vec = np.linalg.eigh(c.T @ c)
    base = vec[:, ::-1].T  # largest spread along screen x
    if np.linalg.det(base) < 0:
        base[2] *= -1
    t1, t2 = np.deg2rad(20.0), np.deg2rad(-25.0)
    rx = np.array([[1, 0, 0], [0, np.cos(t1), -np.sin(t1)], [0, np.sin(t1), np.cos(t1)]])
    ry = np.array([[np.cos(t2), 0, np.sin(t2)], [0, 1, 0], [-np.sin(t2), 0, np.cos(t2)]])
    return rx @ ry @ base


def _shade(rgb, t):
    rgb = np.asarray(rgb, float)
    return tuple(np.clip(rgb + (1.0 - rgb) * t, 0, 1)) if t >= 0 else tuple(rgb * (1 + t))


def _ball(ax, x, y, r, color, zorder, alpha=1.0):
    """One shaded sphere of radius r at (x, y) in data units: concentric offset discs."""
    from matplotlib.colors import to_rgb
    from matplotlib.patches import Circle
    rgb = to_rgb(color)
    ax.add_patch(Circle((x, y), r, facecolor=_shade(rgb, -0.45), edgecolor=_shade(rgb, -0.7),
                        lw=0.4, zorder=zorder, alpha=alpha))
    steps = 10
    for k in range(1, steps + 1):
        f = 1.0 - k / (steps + 1.5)          # radius of the k-th disc, shrinking
        off = (1.0 - f) * 0.38 * r            # shifted towards the light (upper left)
        t = min(-0.45 + 1.1 * k / steps, 0.6)
        ax.add_patch(Circle((x - off, y + off), r * f, facecolor=_shade(rgb, t),
                            edgecolor="none", zorder=zorder + 0.001 * k, alpha=alpha))


def draw_cluster(ax, pos, radii=None, colors=None, frame=None, droplet_radius=None, center=True,
                 title=None, extent=None):
    """Draw spheres as shaded discs in depth order (painter's algorithm) on a 2D axes.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    pos : (N, 3) array_like
        Centres (a).
    radii : sequence of float, optional
        Default 1.
    colors : sequence of colours, optional
        Default a single tan colour.
    frame : (3, 3) array, optional
        Rows: screen x, screen y, towards the viewer (default from the principal axes).
    droplet_radius : float, optional
        Also draw the droplet (centred at the origin, ``center`` is then ignored for it) as a
        translucent disc between the spheres behind and in front of its centre plane.
    center : bool
        Subtract the centroid (ignored with ``droplet_radius``).
    title : str, optional
    extent : float, optional
        Half-width of the view (a).

    Returns
    -------
    (3, 3) ndarray
        The frame used.
    """
    p = np.asarray(pos, float)
    n = len(p)
    if droplet_radius is None and center:
        p = p - p.mean(axis=0)
    radii = np.ones(n) if radii is None else np.asarray(radii, float)
    colors = ["#d9a441"] * n if colors is None else list(colors)
    if frame is None:
        frame = _principal_frame(p)
    q = p @ np.asarray(frame).T
    order = np.argsort(q[:, 2])
    z = 2.0
    drawn_drop = droplet_radius is None
    for i in order:
        if not drawn_drop and q[i, 2] >= 0:
            from matplotlib.patches import Circle
            ax.add_patch(Circle((0, 0), droplet_radius, facecolor="#6fa8dc", edgecolor="#3d6e9e",
                                alpha=0.35, lw=0.8, zorder=z))
            z += 1
            drawn_drop = True
        _ball(ax, q[i, 0], q[i, 1], radii[i], colors[i], z)
        z += 1
    if not drawn_drop:
        from matplotlib.patches import Circle
        ax.add_patch(Circle((0, 0), droplet_radius, facecolor="#6fa8dc", edgecolor="#3d6e9e",
                            alpha=0.35, lw=0.8, zorder=z))
    if droplet_radius is not None:  # the droplet's outline over everything
        from matplotlib.patches import Circle
        ax.add_patch(Circle((0, 0), droplet_radius, facecolor="none", edgecolor="#1f5f9e",
                            ls="--", lw=0.9, zorder=z + 2))
    if extent is None:
        extent = float(np.max(np.abs(q[:, :2]) + radii[:, None]))
        if droplet_radius is not None:
            extent = max(extent, droplet_radius)
        extent *= 1.05
    ax.set_xlim(-extent, extent)
    ax.set_ylim(-extent, extent)
    ax.set_aspect("equal")
    ax.axis("off")
    if title:
        ax.set_title(title, fontsize=8)
    return frame


# ---------------------------------------------------------------------------------------------
# Figure 3
# ---------------------------------------------------------------------------------------------

def fig3_jobs(root, seed=0, settings=None):
    """The N = 9, 90 degree run of Figure 3 (the same job as Table 2's seed ``seed``)."""
    return [dry_job(root, 9, [90.0] * 9, seed, "default" if not settings else "fig3", settings)]


def _snapshot_frames(trace, critical_frame):
    """Frames shown along the way, chosen from this run alone: the first frames at or below
    the volumes one third and two thirds of the way (in log V) from the first frame to the
    critical one (to the last frame when the run found no critical volume), the critical frame
    and the last. No published number takes part (the paper's insert values are only printed
    beside them, as the reference)."""
    v = np.asarray(trace["volume"], float)
    if len(v) == 0:
        return []
    end = int(critical_frame) if critical_frame is not None else len(v) - 1
    picks = []
    if end > 0 and v[0] > 0 and v[end] > 0:
        for f in (1.0 / 3.0, 2.0 / 3.0):
            target = v[0] * (v[end] / v[0]) ** f       # geometric: a third of the way in log V
            idx = np.nonzero(v[:end + 1] <= target * (1.0 + 1e-12))[0]
            picks.append(int(idx[0]) if len(idx) else 0)
    if critical_frame is not None:
        picks.append(int(critical_frame))
    picks.append(len(v) - 1)
    out = []
    for k in picks:
        if k not in out:
            out.append(k)
    return out


def fig3_assemble(results, root, seed=0, settings=None, png=None):
    """Figure 3 numbers (and the PNG when ``png`` is a path).

    Returns
    -------
    (dict, str)
        Summary (``M_critical``, ``M_final``, ``V_critical``, reference values, the criteria of
        issue 5: within 1 % of 27 and 0.5 % of 25.899) and Markdown.
    """
    r = results[fig3_jobs(root, seed, settings)[0]["key"]]
    crit = r["critical"]
    m_c = crit["second_moment"] if crit else float("nan")
    m_f = r["second_moment"]
    ref_c, ref_f, ref_sim = (PAPER_FIG3["M_critical"], PAPER_FIG3["M_final_theory"],
                             PAPER_FIG3["M_final_simulation"])
    snaps = _snapshot_frames(r["trace"], crit["frame"] if crit else None)
    summary = {"M_critical": m_c, "M_final": m_f,
               "V_critical": crit["volume"] if crit else None,
               "critical_frame": crit["frame"] if crit else None,
               "n_frames": r["n_frames"], "end_reason": r["end_reason"], "seed": seed,
               "snapshot_frames": snaps,
               "snapshot_M": [r["trace"]["second_moment"][k] for k in snaps],
               "err_critical_vs_27": _rel(m_c, ref_c), "err_final_vs_25.899": _rel(m_f, ref_f),
               "err_final_vs_25.946": _rel(m_f, ref_sim),
               "critical_within_1pct": bool(abs(_rel(m_c, ref_c)) < 0.01),
               "final_within_0.5pct": bool(abs(_rel(m_f, ref_f)) < 0.005),
               "run_dir": r["run_dir"],
               "paper_reference": {"M_critical": ref_c, "M_final_theory": ref_f,
                                   "M_final_simulation": ref_sim}}
    md = [
        "| quantity | ours | paper (reference) | difference |",
        "|---|---|---|---|",
        f"| M at the critical packing (a^2) | {m_c:.4f} | {ref_c:g} | {_pct(_rel(m_c, ref_c))} |",
        f"| final M (a^2) | {m_f:.4f} | {ref_f} (theory, M_2) | {_pct(_rel(m_f, ref_f), 3)} |",
        f"| final M (a^2) | {m_f:.4f} | {ref_sim} (its simulation) | "
        f"{_pct(_rel(m_f, ref_sim), 3)} |",
        "",
        f"Critical volume V_c = {summary['V_critical']:.4f} a^3 (frame {summary['critical_frame']}"
        f" of {r['n_frames']}); the run ended: {r['end_reason']}. Criteria of issue 5: M_c "
        f"within 1 % of {ref_c:g}: {'yes' if summary['critical_within_1pct'] else 'NO'}; final M "
        f"within 0.5 % of {ref_f}: {'yes' if summary['final_within_0.5pct'] else 'NO'}. "
        f"Snapshots (frames {', '.join(map(str, snaps))}) at M = "
        + ", ".join(f"{m:.3f}" for m in summary["snapshot_M"])
        + " (the paper's inserts: " + ", ".join(f"{m:g}" for m in PAPER_FIG3_INSERTS)
        + ", reference). The frames before V_c are this run's own: the first at or below one "
        "third and two thirds of the way in log V from its first frame to its critical one; "
        "no frame is picked by a value of the paper.",
    ]
    if png:
        _fig3_png(png, r, snaps, summary)
    return summary, "\n".join(md) + "\n"


def _fig3_png(path, r, snaps, summary):
    plt = _mpl()
    from .analysis import load_run
    u = load_run(r["run_dir"])
    snap_pos, snap_R = [], []
    for k in snaps:
        u.trajectory[k]
        snap_pos.append(u.atoms.positions.astype(float) / 10.0)
        snap_R.append(r["trace"]["droplet_radius"][k])
    v = np.asarray(r["trace"]["volume"])
    m = np.asarray(r["trace"]["second_moment"])
    fig = plt.figure(figsize=(9, 6.4))
    gs = fig.add_gridspec(2, len(snaps), height_ratios=[1.0, 1.9], hspace=0.25)
    letters = "abcdefgh"
    frame = _principal_frame(snap_pos[-1])
    for j, (k, p, R) in enumerate(zip(snaps, snap_pos, snap_R)):
        ax = fig.add_subplot(gs[0, j])
        draw_cluster(ax, p, frame=frame, droplet_radius=R,
                     title=f"({letters[j]}) M = {m[k]:.3f}\nV = {v[k]:.3g} a$^3$")
    ax = fig.add_subplot(gs[1, :])
    ax.plot(v, m, "-", color="k", lw=1.2, label="this work (N = 9, 90 deg, seed "
            f"{summary['seed']})")
    ax.plot(v, m, ".", color="k", ms=2)
    ax.axhline(summary["paper_reference"]["M_critical"], ls="--", color="tab:red", lw=1,
               label=f"critical packing M = {summary['paper_reference']['M_critical']:g} "
                     "(paper, reference)")
    ax.axhline(summary["paper_reference"]["M_final_theory"], ls="-", color="tab:blue", lw=1,
               label=f"minimal second moment {summary['paper_reference']['M_final_theory']:g} "
                     "(paper, reference)")
    if summary["V_critical"]:
        ax.axvline(summary["V_critical"], ls=":", color="gray", lw=1)
        ax.annotate(f"V$_c$ = {summary['V_critical']:.2f}", (summary["V_critical"], m.max()),
                    fontsize=8, color="gray", ha="left", va="top")
    for j, k in enumerate(snaps):
        ax.plot(v[k], m[k], "o", color="tab:orange", ms=6, zorder=5)
        ax.annotate(f"({letters[j]})", (v[k], m[k]), textcoords="offset points", xytext=(5, 5),
                    fontsize=9)
    ax.set_xscale("log")
    ax.invert_xaxis()
    if summary["critical_frame"] is not None:  # zoom on the compaction below V_c
        k0 = max(0, summary["critical_frame"] - 5)
        ins = ax.inset_axes([0.47, 0.3, 0.5, 0.38])
        ins.plot(v[k0:], m[k0:], "k-", lw=1)
        ins.axhline(summary["paper_reference"]["M_critical"], ls="--", color="tab:red", lw=1)
        ins.axhline(summary["paper_reference"]["M_final_theory"], ls="-", color="tab:blue", lw=1)
        ins.set_xscale("log")
        ins.invert_xaxis()
        lo = min(m[k0:].min(), summary["paper_reference"]["M_final_theory"])
        hi = max(m[k0:].max(), summary["paper_reference"]["M_critical"])
        ins.set_ylim(lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo))
        ins.tick_params(labelsize=7)
        ins.set_title("from 5 frames before V$_c$ on (zoom)", fontsize=7)
        ins.grid(alpha=0.3)
    ax.set_xlabel("droplet volume V (a$^3$), drying from left to right")
    ax.set_ylabel("second moment M (a$^2$)")
    ax.set_title(f"Figure 3: N = 9; M$_c$ = {summary['M_critical']:.3f}, final M = "
                 f"{summary['M_final']:.4f}", fontsize=10)
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)


def fig3(out, seed=0, workers=None, progress=True):
    """Figure 3 alone: run N = 9, write ``out/fig3.{md,json,png}`` and ``out/runs/``.

    Returns
    -------
    dict
        The summary of :func:`fig3_assemble`.
    """
    res = run_jobs(fig3_jobs(out, seed), workers, progress)
    os.makedirs(out, exist_ok=True)
    summary, md = fig3_assemble(res, out, seed, png=os.path.join(out, "fig3_evolution.png"))
    atomic_write_text(os.path.join(out, "fig3.md"), "# Figure 3: N = 9\n\n" + md)
    write_json(os.path.join(out, "fig3.json"), summary)
    return summary


# ---------------------------------------------------------------------------------------------
# Figure 5
# ---------------------------------------------------------------------------------------------

def _fig5_angles(n1, n2):
    return [FIG5_ANGLES[0]] * n1 + [FIG5_ANGLES[1]] * n2


def fig5_jobs(root, seeds=(0,), settings=None, engine="openmm", start_above_critical=None,
              mixtures=FIG5_MIXTURES):
    """Jobs of Figure 5: ``mixtures`` (default all four) x ``seeds``.

    ``start_above_critical`` X (an engine other than openmm): each run begins at the frame of
    the OpenMM engine's run of the same job (:func:`fig5_jobs` with engine openmm, same root)
    at X times its critical volume; those OpenMM jobs must have run first (:func:`fig5`).
    """
    kw = dict(settings or {})
    variant = "default"
    if engine != "openmm":
        kw["engine"] = engine
        variant = engine
    if settings:
        variant += "-" + "-".join(f"{k}{v}" for k, v in sorted(settings.items()))
    if start_above_critical is None or engine == "openmm":
        return [dry_job(root, 9, _fig5_angles(n1, n2), s, variant, kw)
                for n1, n2 in mixtures for s in seeds]
    base = fig5_jobs(root, seeds, settings, "openmm", None, mixtures)
    return [dry_job(root, 9, b["angles"], b["seed"], f"{variant}-from{start_above_critical:g}vc",
                    kw, start={"from": b["out"], "above_critical": float(start_above_critical)})
            for b in base]


def _cos_beta(R, angle):
    from .geometry import DropletState
    return float(DropletState(R, np.array([1.0]), np.array([angle])).cos_beta[0])


def _species_state(positions, angles, R):
    """Per contact angle: mean |r|, d(R), u = |r| - d (mean, max), contacts, cos beta at R."""
    from .geometry import DropletState
    from .packing import contact_pairs
    p, th = np.asarray(positions, float), np.asarray(angles, float)
    st = DropletState(R, np.ones(len(p)), th)
    r = np.linalg.norm(p, axis=1)
    u = r - st.d
    deg = np.bincount(np.asarray(contact_pairs(p, 1.0), int).ravel(), minlength=len(p))
    out = {}
    for a in dict.fromkeys(th.tolist()):
        k = th == a
        out[f"{a:g}"] = {"count": int(k.sum()), "r_mean": float(r[k].mean()),
                         "d": float(st.d[k][0]), "u_mean": float(u[k].mean()),
                         "u_max": float(u[k][np.argmax(np.abs(u[k]))]),
                         "contacts_mean": float(deg[k].mean()),
                         "cos_beta": float(st.cos_beta[k][0])}
    return out


def fig5_assemble(results, root, seeds=(0,), settings=None, engine="openmm", png=None,
                  start_above_critical=None, mixtures=FIG5_MIXTURES):
    """Figure 5 from the results of :func:`fig5_jobs`.

    For each mixture the runs are grouped into packings (:func:`packing_classes`); the
    headline M is that of the first seed of the largest class. {2,7} and {4,5} are compared
    with :func:`~omm_colloid.comparison.compare_packings` (``center=True``,
    ``scale_free=True``; colours ignored, as in the paper). The stiffness of the linear law,
    ``k = 2 pi gamma_D cos(beta)``, of each species at the critical and at the final droplet
    radius shows how weakly the 20 degree spheres are held.

    Returns
    -------
    (dict, str)
    """
    jobs = fig5_jobs(root, seeds, settings, engine, start_above_critical, mixtures)
    by_mix = {}
    for j in jobs:
        by_mix.setdefault(j["angles"].count(FIG5_ANGLES[0]), []).append(results[j["key"]])
    mixes, mixtures = mixtures, {}
    for n1, n2 in mixes:
        rs = by_mix[n1]
        classes = packing_classes([r["positions"] for r in rs])
        head = rs[classes[0][0]]
        key = f"{n1},{n2}"
        ref = PAPER_FIG5[key]
        crit = head["critical"]
        Rc = crit["droplet_radius"] if crit else None
        Rf = head["final_droplet_radius"]
        mixtures[key] = {
            "M": head["second_moment"], "seed": head["seed"],
            "M_all_seeds": {str(r["seed"]): r["second_moment"] for r in rs},
            "end_reason_all_seeds": {str(r["seed"]): r["end_reason"] for r in rs},
            "packings": len(classes), "modal_fraction": len(classes[0]) / len(rs),
            "M_critical": crit["second_moment"] if crit else None, "R_critical": Rc,
            "R_final": Rf, "end_reason": head["end_reason"], "status": head["status"],
            "cos_beta_critical": {f"{a:g}": _cos_beta(Rc, a) for a in FIG5_ANGLES} if Rc else None,
            "cos_beta_final": {f"{a:g}": _cos_beta(Rf, a) for a in FIG5_ANGLES} if Rf else None,
            "species_final": _species_state(head["positions"], head["contact_angles"], Rf),
            "positions": head["positions"], "contact_angles": head["contact_angles"],
            "run_dir": head["run_dir"], "err_vs_paper": _rel(head["second_moment"], ref),
            "within_5pct": bool(abs(_rel(head["second_moment"], ref)) < 0.05),
            "paper_reference": ref}
    c = None
    if "2,7" in mixtures and "4,5" in mixtures:
        c = compare_packings(mixtures["2,7"]["positions"], mixtures["4,5"]["positions"],
                             center=True, scale_free=True)
    summary = {"mixtures": mixtures, "same_2_7_and_4_5": bool(c.same) if c else None,
               "rmsd_2_7_vs_4_5": c.rmsd if c else None, "seeds": list(seeds), "engine": engine,
               "settings": dict(settings or {}), "start_above_critical": start_above_critical,
               "all_within_5pct": all(m["within_5pct"] for m in mixtures.values())}
    md = ["| {n1,n2} | M (ours, modal packing) | M of every seed | paper (reference, its "
          "full surface-energy simulation) | difference | within 5 % | M at V_c | end of run |",
          "|---|---|---|---|---|---|---|---|"]
    for key, m in mixtures.items():
        md.append(
            f"| {{{key}}} | {m['M']:.3f} (seed {m['seed']}) | "
            + ", ".join(f"{v:.3f}" for v in m["M_all_seeds"].values())
            + f" | {m['paper_reference']:.3f} | {_pct(m['err_vs_paper'], 1)} | "
            f"{'yes' if m['within_5pct'] else 'no'} | "
            + (f"{m['M_critical']:.3f}" if m["M_critical"] else "-") + " | "
            + ("" if m["status"] == "completed" else f"**{m['status']}** (not a final cluster): ")
            + f"{m['end_reason']} |")
    md += ["", "State of the spheres at the end of the run shown (per species: mean distance |r| "
           "from the droplet centre, the undeformed-interface distance d(R), the displacement "
           "u = |r| - d of the linear law, contacts per sphere, cos beta at V_c and at the end; "
           "the stiffness of the law is k = 2 pi gamma_D cos beta):", "",
           "| {n1,n2} | R at the end (a) | species | \\|r\\| (a) | d(R) (a) | u mean / max (a) | "
           "contacts per sphere | cos beta at V_c | cos beta at the end |",
           "|---|---|---|---|---|---|---|---|---|"]
    for key, m in mixtures.items():
        for a, sp in m["species_final"].items():
            cbc = m["cos_beta_critical"][a] if m["cos_beta_critical"] else float("nan")
            md.append(f"| {{{key}}} | {m['R_final']:.3f} | {a} deg | {sp['r_mean']:.3f} | "
                      f"{sp['d']:.3f} | {sp['u_mean']:+.3f} / {sp['u_max']:+.3f} | "
                      f"{sp['contacts_mean']:.1f} | {cbc:.3f} | {sp['cos_beta']:.3f} |")
    md.append("")
    if c is not None:
        md.append(f"{{2,7}} and {{4,5}} the same packing (compare_packings, rmsd <= "
                  f"{SAME_PACKING_TOL}): {'yes' if c.same else 'no'} (rmsd {c.rmsd:.3f}); the "
                  f"paper finds the same packing (M = {PAPER_FIG5['2,7']:g}, reference).")
    if start_above_critical is not None and engine != "openmm":
        md.append(f"Engine {engine}: each run began at {start_above_critical:g} V_c, at the frame "
                  "of the OpenMM engine's run of the same mixture and seed (`runs/` holds both).")
    if png:
        _fig5_png(png, mixtures, summary)
    return summary, "\n".join(md) + "\n"


ANGLE_COLORS = {160.0: "#c0392b", 20.0: "#2e86c1"}


def _angle_color(a):
    if a in ANGLE_COLORS:
        return ANGLE_COLORS[a]
    import matplotlib.cm as cm
    return cm.coolwarm(float(np.clip(a / 180.0, 0, 1)))


def _fig5_png(path, mixtures, summary):
    plt = _mpl()
    from matplotlib.lines import Line2D
    fig, axes = plt.subplots(1, len(mixtures), figsize=(3.0 * len(mixtures), 3.4))
    ext = 1.04 * max(np.linalg.norm(np.asarray(m["positions"]) - np.mean(m["positions"], axis=0),
                                    axis=1).max() + 1.0 for m in mixtures.values())
    for ax, (key, m) in zip(np.atleast_1d(axes), mixtures.items()):
        cols = [_angle_color(a) for a in m["contact_angles"]]
        draw_cluster(ax, m["positions"], colors=cols, extent=ext,
                     title=f"{{{key}}}: M = {m['M']:.3f}"
                           + ("" if m["status"] == "completed" else f" ({m['status']})")
                           + "\npaper (reference) "
                           f"{m['paper_reference']:.3f}"
                           f" ({_pct(m['err_vs_paper'], 1)})")
    handles = [Line2D([], [], marker="o", ls="", color=ANGLE_COLORS[a], ms=9,
                      label=f"contact angle {a:g} deg") for a in FIG5_ANGLES]
    fig.legend(handles=handles, loc="lower center", ncol=2, fontsize=9, frameon=False)
    model = "full surface energy" if summary["engine"] == "evolver" else "linear law"
    fig.suptitle(f"Figure 5: N = 9, n1 spheres at 160 deg and n2 at 20 deg ({model}, engine "
                 f"{summary['engine']})", fontsize=10)
    fig.subplots_adjust(bottom=0.12, top=0.8)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)


def fig5(out, seeds=(0,), settings=None, engine="openmm", workers=None, progress=True,
         start_above_critical=None, mixtures=FIG5_MIXTURES):
    """Figure 5 alone: run ``mixtures`` (default the four), write ``out/fig5.{md,json,png}``,
    ``out/runs/``. With ``start_above_critical`` X and an engine other than openmm, the OpenMM
    engine's runs first, then the engine's from their frames at X V_c (:func:`fig5_jobs`).
    Finished runs already in ``out/runs/`` are read back (:func:`dry_job`).

    Returns
    -------
    dict
        The summary of :func:`fig5_assemble`.
    """
    if start_above_critical is not None and engine != "openmm":
        run_jobs(fig5_jobs(out, seeds, settings, "openmm", None, mixtures), workers, progress)
    res = run_jobs(fig5_jobs(out, seeds, settings, engine, start_above_critical, mixtures),
                   workers, progress)
    os.makedirs(out, exist_ok=True)
    summary, md = fig5_assemble(res, out, seeds, settings, engine,
                                png=os.path.join(out, "fig5_wetting.png"),
                                start_above_critical=start_above_critical, mixtures=mixtures)
    why = FIG5_EXPLANATION if engine in ("openmm", "numpy") else ""
    atomic_write_text(os.path.join(out, "fig5.md"), "# Figure 5: mixed wettability\n\n" + md
                      + "\n" + why)
    write_json(os.path.join(out, "fig5.json"), summary)
    return summary


FIG5_EXPLANATION = """\
Why the linear law is not expected to reproduce Figure 5 (the mechanism; the tables above give
what this run's dryings did). The paper's Figure 5 numbers come from its full surface-energy
simulations (the droplet surface deforms freely around every sphere, and the liquid can vanish
between them), not from the linear force-displacement law eq. (fd) that this model integrates.
With per-sphere coefficients the law holds sphere i by a spring k_i = 2 pi gamma_D cos(beta_i)
at its own undeformed-interface distance from the droplet centre,
d_i(R) = sqrt(R^2 + a^2 - 2 R a cos theta_i): about R + 0.94 a at 160 deg and R - 0.94 a at
20 deg, two shells almost 2 a apart. While several 20 deg spheres are present the droplet stays
a few a in radius and both springs stay stiff (the cos beta columns above), so the 20 deg
spheres form a core, pushed outwards by displacements u = |r| - d (the u column) that can reach
tenths of a, far outside the small displacements the law is derived for, while the 160 deg
spheres ride on their own outer shell. With a single 20 deg sphere it is buried inside the
shell of 160 deg spheres, and the droplet shrinks until that sphere's cos beta is small (a
weak spring), where the run ends when cos beta < 0.05 makes the law meaningless (the end
reasons above). Nothing in the linear law lets the droplet surface deform so as to pull the
spheres of the two wettabilities into one cluster as the liquid goes; where our numbers differ
from the paper's, a different model, not a tolerance, is the reason. The Surface Evolver engine
(`omm-colloid paper --fig5-engine evolver`, omm_colloid/evolver.py) minimises the full surface
energy and is the way to approach them.
"""


# ---------------------------------------------------------------------------------------------
# uniqueness
# ---------------------------------------------------------------------------------------------

def uniqueness_jobs(root, ns=range(3, 15), angles=(10.0, 50.0, 90.0, 130.0, 170.0),
                    seeds=(0, 1, 2)):
    """Jobs of the uniqueness grid: N x contact angle x seed (default settings)."""
    return [dry_job(root, n, [a] * n, s) for n in ns for a in angles for s in seeds]


def uniqueness_assemble(results, root, ns=range(3, 15), angles=(10.0, 50.0, 90.0, 130.0, 170.0),
                        seeds=(0, 1, 2), png=None, minmoment=None):
    """Fraction of seeds giving the modal packing, per N and contact angle.

    Packings are identified by :func:`packing_classes` on the final clusters (shape up to
    rotation, reflection, relabelling and scale, rmsd <= 0.02). Per N the runs of all angles
    are also grouped together: "one packing for all angles" is the paper's claim. The critical
    packings (M at V_c) of all angles are compared too, and the end of every run is counted,
    to tell where the angles part: at the circle packing or in the compaction below V_c.
    ``minmoment`` (N -> result of the minimal-moment search) adds the second heat-map panel
    ``(M_modal - M_2) / M_2``.

    Returns
    -------
    (dict, str)
    """
    ns, angles = list(ns), list(angles)
    cells, per_n = {}, {}
    for n in ns:
        all_runs = []
        cells[str(n)] = {}
        for a in angles:
            rs = [results[dry_job(root, n, [a] * n, s)["key"]] for s in seeds]
            all_runs += rs
            cl = packing_classes([r["positions"] for r in rs])
            head = rs[cl[0][0]]
            cells[str(n)][f"{a:g}"] = {
                "fraction": len(cl[0]) / len(rs), "n_packings": len(cl),
                "M_modal": head["second_moment"],
                "M_all_seeds": [r["second_moment"] for r in rs],
                "end_reasons": [r["end_reason"] for r in rs],
                "M_critical_modal": head["critical"]["second_moment"] if head["critical"] else None,
                "R_final_modal": head["final_droplet_radius"],
                "failed": sum(r["status"] == "failed" for r in rs)}
        cl = packing_classes([r["positions"] for r in all_runs])
        crit = [r["critical"]["positions"] for r in all_runs if r["critical"]]
        ccl = packing_classes(crit) if crit else []
        mc = [r["critical"]["second_moment"] for r in all_runs if r["critical"]]
        per_n[str(n)] = {"fraction_all_angles": len(cl[0]) / len(all_runs),
                         "n_packings_all_angles": len(cl),
                         "M_modal_all_angles": all_runs[cl[0][0]]["second_moment"],
                         "n_critical_packings_all_angles": len(ccl),
                         "M_critical_min": min(mc) if mc else None,
                         "M_critical_max": max(mc) if mc else None}
        mm = (minmoment or {}).get(n)
        if mm and mm.get("available"):
            for a in angles:
                c = cells[str(n)][f"{a:g}"]
                c["rel_to_M_2"] = (c["M_modal"] - mm["second_moment"]) / mm["second_moment"]
    fr = [c["fraction"] for row in cells.values() for c in row.values()]
    n_unique_cells = sum(f == 1.0 for f in fr)
    ends = {}
    for a in angles:
        cnt = {}
        for n in ns:
            for e in cells[str(n)][f"{a:g}"]["end_reasons"]:
                e = "packing unchanged" if e.startswith("packing unchanged") else e
                cnt[e] = cnt.get(e, 0) + 1
        ends[f"{a:g}"] = cnt
    summary = {"ns": ns, "angles": angles, "seeds": list(seeds), "cells": cells, "per_n": per_n,
               "cells_all_seeds_same": n_unique_cells, "n_cells": len(fr),
               "mean_fraction": float(np.mean(fr)),
               "n_single_packing_all_angles": sum(p["n_packings_all_angles"] == 1
                                                  for p in per_n.values()),
               "n_single_critical_packing_all_angles": sum(
                   p["n_critical_packings_all_angles"] == 1 for p in per_n.values()),
               "end_reasons_per_angle": ends}
    md = [f"Fraction of the {len(seeds)} seeds giving the modal packing (compare_packings of the "
          "final clusters, rmsd <= 0.02 after scaling), with the modal final M (a^2):", "",
          "| N | " + " | ".join(f"{a:g} deg" for a in angles) + " | all angles: final "
          "packings, modal fraction | all angles: critical packings, M at V_c |",
          "|---" * (len(angles) + 3) + "|"]
    for n in ns:
        row, pn = cells[str(n)], per_n[str(n)]
        mc = (f"{pn['M_critical_min']:.3f}-{pn['M_critical_max']:.3f}"
              if pn["M_critical_min"] is not None else "-")
        md.append(f"| {n} | " + " | ".join(
            f"{100 * row[f'{a:g}']['fraction']:.0f} % ({row[f'{a:g}']['M_modal']:.3f})"
            for a in angles) + f" | {pn['n_packings_all_angles']}, "
            f"{100 * pn['fraction_all_angles']:.0f} % | {pn['n_critical_packings_all_angles']}, "
            f"{mc} |")
    md += ["", "How the runs end, per contact angle (all N and seeds), and the median droplet "
           "radius at the end of the modal runs:", "",
           "| contact angle | " + " | ".join(sorted({e for c in ends.values() for e in c}))
           + " | median final R (a) |", "|---" * (len({e for c in ends.values() for e in c}) + 2)
           + "|"]
    kinds = sorted({e for c in ends.values() for e in c})
    for a in angles:
        rf = [cells[str(n)][f"{a:g}"]["R_final_modal"] for n in ns]
        md.append(f"| {a:g} deg | " + " | ".join(str(ends[f"{a:g}"].get(k, 0)) for k in kinds)
                  + f" | {float(np.median(rf)):.2f} |")
    md.append("")
    md.append(f"{n_unique_cells} of {len(fr)} (N, angle) cells give one packing for every seed "
              f"(mean fraction {100 * summary['mean_fraction']:.0f} %); "
              f"{summary['n_single_packing_all_angles']} of {len(ns)} N give one final packing "
              "over all angles and seeds, while "
              f"{summary['n_single_critical_packing_all_angles']} of {len(ns)} N give one "
              "critical packing over all angles and seeds. The paper (reference) reports unique "
              "packings over 10 <= theta <= 170 deg and all initial conditions.")
    one_final = [n for n in ns if per_n[str(n)]["n_packings_all_angles"] == 1]
    multi_crit = [n for n in ns if per_n[str(n)]["n_critical_packings_all_angles"] > 1]
    md.append("")
    md.append("One final packing for every angle and seed: N = "
              f"{', '.join(map(str, one_final)) or 'none'}"
              f". More than one critical packing (kinetic traps already at V_c): N = "
              f"{', '.join(map(str, multi_crit)) or 'none'}.")
    if png:
        _uniqueness_png(png, summary)
    return summary, "\n".join(md) + "\n"


def _uniqueness_png(path, summary):
    plt = _mpl()
    ns, angles = summary["ns"], summary["angles"]
    cells = summary["cells"]
    f = np.array([[cells[str(n)][f"{a:g}"]["fraction"] for a in angles] for n in ns])
    has_rel = all("rel_to_M_2" in cells[str(n)][f"{a:g}"] for n in ns for a in angles)
    ncols = 2 if has_rel else 1
    w = 1.3 + 1.05 * len(angles)
    fig, axes = plt.subplots(1, ncols, figsize=(w * ncols, 1.2 + 0.42 * len(ns)), squeeze=False)
    ax = axes[0, 0]
    im = ax.imshow(f, cmap="viridis", vmin=0, vmax=1, aspect="auto", origin="lower")
    k = len(summary["seeds"])
    for i, n in enumerate(ns):
        for j, a in enumerate(angles):
            c = cells[str(n)][f"{a:g}"]
            ax.text(j, i, f"{round(c['fraction'] * k)}/{k}\nM={c['M_modal']:.2f}", ha="center",
                    va="center", fontsize=6.5, color="white" if f[i, j] < 0.6 else "black")
    ax.set_title("fraction of seeds giving the modal packing", fontsize=9)
    fig.colorbar(im, ax=ax, label="fraction of seeds")
    if has_rel:
        ax2 = axes[0, 1]
        rel = 100 * np.array([[cells[str(n)][f"{a:g}"]["rel_to_M_2"] for a in angles]
                              for n in ns])
        im2 = ax2.imshow(rel, cmap="magma_r", vmin=0, vmax=max(1.0, float(np.nanmax(rel))),
                         aspect="auto", origin="lower")
        for i in range(len(ns)):
            for j in range(len(angles)):
                ax2.text(j, i, f"{rel[i, j]:+.1f}", ha="center", va="center", fontsize=6.5,
                         color="white" if rel[i, j] > 0.6 * np.nanmax(rel) else "black")
        ax2.set_title("modal final M above the minimal moment M$_2$ (our search), %",
                      fontsize=9)
        fig.colorbar(im2, ax=ax2, label="(M - M$_2$) / M$_2$ (%)")
    for ax in axes[0]:
        ax.set_xticks(range(len(angles)), [f"{a:g}" for a in angles])
        ax.set_yticks(range(len(ns)), [str(n) for n in ns])
        ax.set_xlabel("contact angle (deg)")
        ax.set_ylabel("N")
    fig.suptitle(f"Uniqueness of the final packings ({k} seeds per cell)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)


def uniqueness(out, ns=range(3, 15), angles=(10.0, 50.0, 90.0, 130.0, 170.0), seeds=(0, 1, 2),
               workers=None, progress=True):
    """The uniqueness grid alone: write ``out/uniqueness.{md,json,png}`` and ``out/runs/``.

    Returns
    -------
    dict
        The summary of :func:`uniqueness_assemble`.
    """
    res = run_jobs(uniqueness_jobs(out, ns, angles, seeds), workers, progress)
    os.makedirs(out, exist_ok=True)
    summary, md = uniqueness_assemble(res, out, ns, angles, seeds,
                                      png=os.path.join(out, "uniqueness.png"))
    atomic_write_text(os.path.join(out, "uniqueness.md"), "# Uniqueness of the final packings\n\n"
                      + md)
    write_json(os.path.join(out, "uniqueness.json"), summary)
    return summary


UNIQUENESS_EXPLANATION = """\
Reading the table. Within one (N, angle) cell the seeds almost always agree: the random start
matters little. Across contact angles the critical packings mostly agree as well (the paper's
point (i): the circle packing at V_c does not depend on theta; the exceptions, listed above,
are kinetic traps at the circle packing), so for most N the angles part during the compaction
below V_c, where the linear law's coefficients depend on theta. At small angles
the spheres sit almost inside the droplet and the liquid runs out ("liquid gone") while the
droplet radius is still about 2 a: the spherical-droplet law has no way to pull the spheres
closer, and the cluster often stays near the critical packing compressed (e.g. M a little below
M at V_c). At 170 deg the droplet shrinks to a small fraction of a; the compaction path differs
again. The paper reports one packing for 10 <= theta <= 170 deg from its full surface-energy
simulations; with the linear law carried to the end of drying we find one packing over all
angles only for the N counted above. Kinetic traps of the deterministic descent (no thermal
shake, `DryingSettings.shake = 0`) explain the cells where seeds disagree.
"""


# ---------------------------------------------------------------------------------------------
# Figure 2 in spirit: final clusters beside the minimal-moment ones
# ---------------------------------------------------------------------------------------------

def fig2_assemble(table2_summary, minmoment, png):
    """Render our final clusters (Table 2 representatives) beside the minimal-moment ones.

    Each of our clusters is shown in the orientation that best matches the minimal-moment
    cluster (``compare_packings``), so equal packings look equal. Without
    :mod:`omm_colloid.minmoment` only our clusters are drawn, and the title says so.

    Returns
    -------
    str
        A Markdown note.
    """
    plt = _mpl()
    rows = table2_summary["table"]
    have_mm = any((minmoment or {}).get(t["n"], {}).get("available") for t in rows)
    per_row = 3
    nrow = math.ceil(len(rows) / per_row)
    ncol = per_row * (2 if have_mm else 1)
    fig, axes = plt.subplots(nrow, ncol, figsize=(1.75 * ncol, 1.95 * nrow), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for k, t in enumerate(rows):
        i, j = divmod(k, per_row)
        ours = np.asarray(t["positions"], float)
        ours = ours - ours.mean(axis=0)
        mm = (minmoment or {}).get(t["n"])
        if have_mm and mm and mm.get("available"):
            ref = np.asarray(mm["positions"], float)
            ref = ref - ref.mean(axis=0)
            frame = _principal_frame(ref)
            c = compare_packings(ours, ref, center=True, scale_free=False)
            ours_aligned = ours @ c.rotation.T
            ext = 1.04 * (max(np.linalg.norm(ours, axis=1).max(),
                              np.linalg.norm(ref, axis=1).max()) + 1.0)
            draw_cluster(axes[i, 2 * j], ours_aligned, frame=frame, extent=ext,
                         title=f"N = {t['n']}: ours\nM = {t['M']:.3f}")
            draw_cluster(axes[i, 2 * j + 1], ref, frame=frame, extent=ext,
                         colors=["#8e9eab"] * t["n"],
                         title=f"min. moment\nM$_2$ = {mm['second_moment']:.3f}"
                               + ("" if c.same else " (differs)"))
        else:
            draw_cluster(axes[i, j * (2 if have_mm else 1)], ours,
                         title=f"N = {t['n']}: ours\nM = {t['M']:.3f}")
    fig.suptitle("Final clusters (gold: this work, 90 deg, modal seed) beside the minimal "
                 "second-moment clusters (grey, omm_colloid.minmoment)" if have_mm else
                 "Final clusters (this work, 90 deg); omm_colloid.minmoment not available, "
                 "no minimal-moment clusters drawn", fontsize=10)
    fig.tight_layout()
    fig.savefig(png, dpi=120, bbox_inches="tight")
    plt.close(fig)
    if not have_mm:
        return "omm_colloid.minmoment was not available: only our clusters are drawn.\n"
    same = sum(bool(t.get("same_as_min_moment")) for t in rows)
    return (f"{same} of {len(rows)} final clusters are the minimal-second-moment packing of our "
            "own search (compare_packings, rmsd <= 0.02 after scaling).\n")


# ---------------------------------------------------------------------------------------------
# everything: omm-colloid paper
# ---------------------------------------------------------------------------------------------

@dataclass
class PaperConfig:
    """What ``omm-colloid paper`` runs (defaults: the full run, sized for 15 min on 2 cores)."""

    table1_ns: tuple = tuple(range(4, 30))     #: N of Table 1
    table1_seed: int = 0
    table2_ns: tuple = tuple(range(3, 15))     #: N of Table 2, Figure 2 and uniqueness
    seeds: tuple = (0, 1, 2)                   #: seeds of Table 2 and uniqueness
    angles: tuple = (10.0, 50.0, 90.0, 130.0, 170.0)  #: contact angles of uniqueness
    fig3_seed: int = 0
    fig5_seeds: tuple = (0, 1)                 #: seeds of Figure 5 (its runs are the longest)
    fig5_settings: dict = field(default_factory=dict)  #: DryingSettings overrides for Figure 5
    fig5_engine: str = "openmm"
    minmoment: bool = True                     #: compute minimal-moment clusters (Figure 2)

    @classmethod
    def quick(cls):
        """A tiny grid for smoke tests (not the paper's numbers): N = 3, 4, two angles, two
        seeds, Table 1 for N = 4, 5, one Figure 5 seed with a 10 % volume step; Figure 3 is
        the full N = 9 run."""
        return cls(table1_ns=(4, 5), table2_ns=(3, 4), seeds=(0, 1),
                   angles=(50.0, 90.0), fig5_seeds=(0,), fig5_settings={"dv": 0.1})


def _all_jobs(root, c: PaperConfig):
    jobs = table1_jobs(root, c.table1_ns, c.table1_seed)
    jobs += table2_jobs(root, c.table2_ns, c.seeds, (90.0,))
    jobs += fig3_jobs(root, c.fig3_seed)
    jobs += fig5_jobs(root, c.fig5_seeds, c.fig5_settings, c.fig5_engine)
    jobs += uniqueness_jobs(root, c.table2_ns, c.angles, c.seeds)
    if c.minmoment:
        jobs += minmoment_jobs(c.table2_ns)
    return jobs


#: written first into a ``paper`` folder: the same command takes the folder up again without
#: ``--overwrite`` (an interrupted reproduction goes on, its finished runs read back)
PAPER_MARKER = "paper-run.json"


def reproduce(out, config: PaperConfig | None = None, workers=None, progress=True,
              results=None):
    """Run every reproduction into ``out``: REPORT.md, summary.json, the figures, the runs.

    Parameters
    ----------
    out : str
        Output folder (created; the command checks it is empty or an earlier reproduction's,
        :data:`PAPER_MARKER`).
    config : PaperConfig, optional
    workers : int, optional
        Worker processes (default ``os.cpu_count()``).
    progress : bool
        Progress on stderr.
    results : dict, optional
        Results of an earlier call (``out/jobs.json``, key -> result): only the missing jobs
        are run, then everything is assembled again.

    Returns
    -------
    dict
        The content of summary.json.
    """
    c = config or PaperConfig()
    workers = max(1, int(workers or os.cpu_count() or 1))
    os.makedirs(out, exist_ok=True)
    write_json(os.path.join(out, PAPER_MARKER), {"config": asdict(c)})
    t0 = time.time()
    jobs = _all_jobs(out, c)
    if progress:
        _log(f"omm-colloid paper: {len({j['key'] for j in jobs})} jobs on {workers} workers "
             f"-> {out}")
    res = dict(results or {})
    reused = len({j["key"] for j in jobs} & set(res))
    res.update(run_jobs([j for j in jobs if j["key"] not in res], workers, progress))
    t_runs = time.time() - t0
    write_json(os.path.join(out, "jobs.json"), res)  # raw results, for a re-assembly
    if progress:
        _log(f"all runs done in {t_runs:.0f} s; assembling tables and figures")
    mm = {}
    if c.minmoment:
        mm = {j["n"]: res[j["key"]] for j in minmoment_jobs(c.table2_ns)}
    cpu = {}
    for name, js in (("table1", table1_jobs(out, c.table1_ns, c.table1_seed)),
                     ("table2 (90 deg)", table2_jobs(out, c.table2_ns, c.seeds, (90.0,))),
                     ("fig5", fig5_jobs(out, c.fig5_seeds, c.fig5_settings, c.fig5_engine)),
                     ("uniqueness", uniqueness_jobs(out, c.table2_ns, c.angles, c.seeds)),
                     ("min-moment", minmoment_jobs(c.table2_ns) if c.minmoment else [])):
        cpu[name] = sum(res[j["key"]].get("job_wall_s", 0.0) for j in js)

    t1_rows = table1_assemble(res, out, c.table1_ns, c.table1_seed)
    t1_md = write_table1(os.path.join(out, "table1"), t1_rows, None)
    t2_sum, t2_md, t2_rows = table2_assemble(res, out, c.table2_ns, c.seeds, (90.0,),
                                             minmoment=mm)
    write_table2(os.path.join(out, "table2"), t2_sum, t2_md, t2_rows)
    f3_sum, f3_md = fig3_assemble(res, out, c.fig3_seed,
                                  png=os.path.join(out, "fig3_evolution.png"))
    f5_sum, f5_md = fig5_assemble(res, out, c.fig5_seeds, c.fig5_settings, c.fig5_engine,
                                  png=os.path.join(out, "fig5_wetting.png"))
    u_sum, u_md = uniqueness_assemble(res, out, c.table2_ns, c.angles, c.seeds,
                                      png=os.path.join(out, "uniqueness.png"), minmoment=mm)
    f2_md = fig2_assemble(t2_sum, mm, os.path.join(out, "fig2_clusters.png"))
    wall = time.time() - t0

    summary = {
        "table1": _table1_summary(t1_rows),
        "table2": {str(t["n"]): t["M"] for t in t2_sum["table"]},
        "fig3": {"M_critical": f3_sum["M_critical"], "M_final": f3_sum["M_final"],
                 "V_critical": f3_sum["V_critical"],
                 "critical_within_1pct_of_27": f3_sum["critical_within_1pct"],
                 "final_within_0.5pct_of_25.899": f3_sum["final_within_0.5pct"]},
        "fig5": {k: m["M"] for k, m in f5_sum["mixtures"].items()},
        "fig5_details": {"same_2_7_and_4_5": f5_sum["same_2_7_and_4_5"],
                         "rmsd_2_7_vs_4_5": f5_sum["rmsd_2_7_vs_4_5"],
                         "all_within_5pct_of_paper": f5_sum["all_within_5pct"],
                         "engine": f5_sum["engine"],
                         "M_all_seeds": {k: m["M_all_seeds"] for k, m in
                                         f5_sum["mixtures"].items()},
                         "end_reasons": {k: m["end_reason"] for k, m in
                                         f5_sum["mixtures"].items()}},
        "uniqueness": {"fraction": {n: {a: cell["fraction"] for a, cell in row.items()}
                                    for n, row in u_sum["cells"].items()},
                       "M_modal": {n: {a: cell["M_modal"] for a, cell in row.items()}
                                   for n, row in u_sum["cells"].items()},
                       "packings_all_angles": {n: p["n_packings_all_angles"]
                                               for n, p in u_sum["per_n"].items()},
                       "cells_all_seeds_same": u_sum["cells_all_seeds_same"],
                       "n_cells": u_sum["n_cells"], "angles": u_sum["angles"],
                       "seeds": u_sum["seeds"]},
        "table2_details": {"mean_err_exp": t2_sum["mean_err_exp"],
                           "within_0.5pct_of_M_m": t2_sum["within_0.5pct_of_M_m"],
                           "seeds": list(c.seeds)},
        "paper_reference": {
            "note": "Lauga & Brenner (2004); reference values only, not results of this run",
            "table1": {str(n): list(v) for n, v in PAPER_TABLE1.items() if n in c.table1_ns},
            "table2": {str(n): dict(zip(("M_exp", "M_m", "M_2"), PAPER_TABLE2[n]))
                       for n in c.table2_ns},
            "table2_model_mean_err_exp": paper_model_mean_error(),
            "fig3": dict(PAPER_FIG3), "fig5": dict(PAPER_FIG5)},
        "config": asdict(c), "workers": workers, "wall_s": wall, "runs_wall_s": t_runs,
        "job_seconds": cpu, "n_jobs": len(res), "jobs_reused": reused,
        "minmoment_available": any(v.get("available") for v in mm.values()),
    }
    report = _report(c, workers, wall, t_runs, cpu, len(res), t1_md, t1_rows, t2_sum, t2_md,
                     f3_sum, f3_md, f5_sum, f5_md, u_sum, u_md, f2_md, reused)
    atomic_write_text(os.path.join(out, "REPORT.md"), report)
    write_json(os.path.join(out, "summary.json"), summary)
    if progress:
        _log(f"omm-colloid paper: done in {wall:.0f} s -> {out}/REPORT.md")
    return summary


def _table2_notes(t2):
    notes = []
    for t in t2["table"]:
        if abs(t["err_m"]) < 5e-3 and abs(t["err_exp"]) < 5e-3:
            continue
        s = f"- N = {t['n']}: M = {t['M']:.3f} vs M_exp {t['M_exp']:.3f}, M_m {t['M_m']:.3f}, " \
            f"M_2 {t['M_2']:.3f} (reference)"
        if "same_as_min_moment" in t:
            s += ("; it is the minimal-second-moment packing of our own search"
                  if t["same_as_min_moment"] else
                  f"; it is not the minimal-moment packing of our search (rmsd "
                  f"{t['rmsd_to_min_moment']:.3f})")
        m2 = t.get("M_2_ours", t["M_2"])   # our own search's where it ran, else the paper's
        if abs(t["M"] - m2) / m2 < 2e-3:
            s += (f". The drying reaches the minimal second moment here ({m2:.3f}, "
                  f"{'our search' if 'M_2_ours' in t else 'reference'}), where the paper's model "
                  "(M_m) stops above it. Every final state is checked to be a minimum (Hessian); "
                  "with the saddle kick off (DryingSettings.saddle_kick = 0) runs can stop on a "
                  "symmetric saddle above M_2 (measured for the README, not in this run: N = 8 "
                  "on the square antiprism, two negative eigenvalues), which may be what the "
                  "paper's M_m is.")
        elif t["M"] > t["M_m"] * (1 + 2e-3):
            s += ". Above the paper's model: a kinetic trap or a different compaction path " \
                 "(see the uniqueness table for other seeds and angles)."
        elif t["M"] < t["M_m"] * (1 - 2e-3):
            s += ". Below the paper's model M_m and closer to the experiment M_exp: our " \
                 "compaction goes further than the paper's, but not to M_2."
        elif abs(t["M"] - t["M_m"]) / t["M_m"] < 5e-3:
            s += ". Within 0.5 % of the paper's model M_m: the linear law, as in the paper, " \
                 "stops above M_2."
        else:
            s += "."
        notes.append(s)
    return "\n".join(notes) if notes else "- every N within 0.5 % of both M_exp and M_m."


def _fig3_outcome(f3):
    """The report's paragraph on Figure 3, from the run's summary (the paper's numbers as
    references)."""
    ref = f3["paper_reference"]
    m2, sim, m_c = ref["M_final_theory"], ref["M_final_simulation"], ref["M_critical"]
    both = f3["critical_within_1pct"] and f3["final_within_0.5pct"]
    return (f"The paper finds a smooth evolution through the critical packing (M = {m_c:g}, its "
            f"dashed line) down to the minimal-moment cluster (M_2 = {m2:g}, reference); its own "
            f"simulation stops {_pct(_rel(sim, m2), 2)} from M_2 ({sim:g}, reference). This "
            f"drying {'does the same' if both else 'does not'}: M = {f3['M_critical']:.4f} at "
            f"the critical packing ({_pct(f3['err_critical_vs_27'], 2)} from {m_c:g}) and "
            f"{f3['M_final']:.4f} at the end ({_pct(f3['err_final_vs_25.899'], 3)} from M_2; "
            f"{f3['end_reason']}).\n")


def _report(c, workers, wall, t_runs, cpu, n_jobs, t1_md, t1_rows, t2, t2_md, f3, f3_md, f5,
            f5_md, u, u_md, f2_md, reused=0):
    L = []
    L.append("# Reproduction of Lauga & Brenner, PRL 93, 238301 (2004)\n")
    L.append("Written by `omm-colloid paper`. The paper's numbers appear only in columns "
             "labelled *paper* / *reference*; every other number is computed by this run. "
             "Units: lengths a, second moments a^2, volumes a^3.\n")
    if reused:
        L.append(f"- re-assembled from earlier results ({reused} of {n_jobs} jobs reused from "
                 f"jobs.json): the wall time of this call ({wall:.0f} s) is not that of the runs")
    else:
        L.append(f"- wall time: {wall:.0f} s ({t_runs:.0f} s of runs, the rest tables and "
                 f"figures), {workers} worker processes, {n_jobs} distinct jobs on "
                 f"{os.cpu_count()} CPUs")
    L.append("- job seconds per part (summed over workers; shared runs counted in each part): "
             + ", ".join(f"{k} {v:.0f} s" for k, v in cpu.items()))
    L.append(f"- grid: Table 1 N = {c.table1_ns[0]}..{c.table1_ns[-1]} (seed {c.table1_seed}); "
             f"Table 2 / uniqueness N = {c.table2_ns[0]}..{c.table2_ns[-1]}, seeds "
             f"{', '.join(map(str, c.seeds))}, contact angles "
             f"{', '.join(f'{a:g}' for a in c.angles)} deg; Figure 5 seeds "
             f"{', '.join(map(str, c.fig5_seeds))}, engine {c.fig5_engine}"
             + (f", settings {c.fig5_settings}" if c.fig5_settings else ""))
    L.append("- every drying run is in `runs/` (topology.pdb, trajectory.dcd, frames.csv, "
             "final.json; `jobs.json`: the raw results of every job); tables also as CSV/JSON "
             "in `table1/` and `table2/`; figures: "
             "`fig3_evolution.png`, `fig2_clusters.png`, `fig5_wetting.png`, `uniqueness.png`\n")

    L.append("## Table 2: final second moments (90 deg)\n")
    L.append(f"Our M: the modal final M over seeds {', '.join(map(str, c.seeds))} (runs agreeing to"
             " "
             "0.2 %). M_exp (experiments), M_m (the paper's model), M_2 (minimal second moment, "
             "Sloane et al.): the paper's Table 2, reference.\n")
    L.append(t2_md)
    L.append("Where ours differs by more than 0.5 % from M_exp or M_m:\n")
    L.append(_table2_notes(t2) + "\n")
    L.append("![Figure 2](fig2_clusters.png)\n")
    L.append(f2_md)

    L.append("## Figure 3: N = 9, second moment against droplet volume\n")
    L.append(f3_md)
    L.append("![Figure 3](fig3_evolution.png)\n")
    L.append(_fig3_outcome(f3))

    L.append("## Figure 5: mixed wettability (N = 9, 160 and 20 deg)\n")
    L.append(f5_md)
    far = ", ".join(f"{{{k}}} {_pct(m['err_vs_paper'], 1)}" for k, m in f5["mixtures"].items())
    L.append(f"Outcome: within 5 % of the paper for every mixture: "
             f"{'yes' if f5['all_within_5pct'] else 'no'} ({far}); {{2,7}} and {{4,5}} the same "
             f"packing: {'yes' if f5['same_2_7_and_4_5'] else 'no'}.\n")
    L.append(FIG5_EXPLANATION)
    L.append("![Figure 5](fig5_wetting.png)\n")

    L.append("## Uniqueness of the final packings\n")
    L.append(u_md)
    L.append("![uniqueness](uniqueness.png)\n")
    L.append(UNIQUENESS_EXPLANATION)

    L.append(t1_md.replace("# Table 1", "## Table 1", 1).replace("\n## ", "\n### "))
    L.append("Differences in the simulated rows: kinetic traps (other circle packings), the "
             "N = 5 square pyramid (a rigid member of the degenerate N = 5 family), and "
             "contact counts that depend on the 1 % tolerance where rattlers or near-contacts "
             "are pressed together (N = 20, 23); see README, section Analysis and rigidity.\n")
    return "\n".join(L)
