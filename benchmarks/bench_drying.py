#!/usr/bin/env python
"""Cost of a drying per volume step: OpenMM engine against the dense NumPy engine.

Usage::

    python benchmarks/bench_drying.py --quick --json bench-quick.json
    python benchmarks/bench_drying.py --json bench-full.json [--time-limit 1800]

``--quick``: for each N, a drying of N identical spheres at 90 degrees (OpenMM engine, seed 0,
default parameters except ``start_coverage`` = ``--start-coverage``, 0.45, files written to a
temporary folder) is timed over a fixed window of ``--steps`` volume steps (default 6) around
the critical volume: the ``steps/2`` steps just before the critical step and the ``steps/2``
steps from it on (the critical step is the first with ``max_i |u_i| > critical_tol``, as in
:func:`omm_colloid.protocol.dry`); the run is cut after the window. The NumPy engine replays
the same window: it starts from the OpenMM positions at the window's first step and relaxes
the same droplet states (its own steps before the window would take hours at N = 1000).
Cases: OpenMM at N = 100, 1000, 10000 and NumPy at N = 100, 1000. A case longer than
``--time-limit`` (quick: default 300 s) is cut, and the window steps done so far are recorded
(``"cut": true``).

Without ``--quick``: complete dryings with the OpenMM engine at N = 100, 1000, 10000; a run
longer than ``--time-limit`` (default 1800 s) is cut (``"completed": false``).

``--only`` also takes the engines ``openmm-newton``: the OpenMM engine with
``minimizer="newton"`` (:mod:`omm_colloid.newton`; Reference platform), and ``openmm-cpu``:
the OpenMM engine on the CPU platform whatever N (auto: Reference up to N = 200), in either
mode.

Every case runs in its own child process, one after the other in the same invocation, so
the ratios are measured on the same machine state and ``peak_rss_mb`` (``ru_maxrss`` of the
child) belongs to that case alone. An OpenMM step's time is wall time from one volume step
to the next inside :func:`~omm_colloid.protocol.dry`: relaxation, analysis (contacts,
overlap, angles, shape) and the DCD/CSV writes; a NumPy replay step is the droplet state
and the relaxation.

Output (``--json OUT``): a list of records ``{"engine", "platform", "n",
"seconds_per_volume_step", "volume_steps", "wall_s", "peak_rss_mb", ...}``; ``wall_s`` is the
whole case (set-up and the steps before the window included). A table goes to stdout.
"""
from __future__ import annotations

import argparse
import json
import os
import platform as _platform
import resource
import subprocess
import sys
import tempfile
import time

from omm_colloid.cli import OneLineParser, quiet_pipe, script_imports

with script_imports():   # a Ctrl-C in them: one line, exit 130
    import numpy as np
    from omm_colloid.script_options import integer, number, out_file


QUICK_CASES = [("openmm", 100), ("numpy", 100), ("openmm", 1000), ("numpy", 1000),
               ("openmm", 10000)]
FULL_CASES = [("openmm", 100), ("openmm", 1000), ("openmm", 10000)]


class _Stop(Exception):
    """Raised by the timing proxy to cut a run after its window."""


class TimedBackend:
    """Proxy of a backend recording the wall time of every volume step.

    A step begins at ``set_droplet`` and ends at the next one (or when the run stops). With
    ``after``, the step ``after`` steps past the critical one raises :class:`_Stop`; so does
    any step begun after ``time_limit`` seconds. ``inputs[k]``, ``radii[k]``: the positions
    going into step k and its droplet radius.
    """

    def __init__(self, inner, critical_tol, after=None, time_limit=None):
        self.inner = inner
        self.topology = inner.topology
        self.critical_tol = critical_tol
        self.after = after
        self.time_limit = time_limit
        self.t0 = time.perf_counter()
        self.starts, self.inputs, self.radii = [], [], []
        self.critical_step = None
        self.state = None
        self.stopped = None
        self._pos = None

    def set_positions(self, pos):
        self._pos = np.array(pos)
        self.inner.set_positions(pos)

    def set_droplet(self, state):
        now = time.perf_counter()
        if self.after is not None and self.critical_step is not None and \
                len(self.starts) >= self.critical_step + self.after:
            self.starts.append(now)
            self.stopped = "window done"
            raise _Stop
        if self.time_limit is not None and now - self.t0 > self.time_limit:
            self.starts.append(now)
            self.stopped = "time limit"
            raise _Stop
        self.starts.append(now)
        self.inputs.append(self._pos)
        self.radii.append(state.R)
        self.state = state
        self.inner.set_droplet(state)

    def relax(self):
        out = self.inner.relax()
        self._pos = out[0]
        if self.critical_step is None:
            u = np.linalg.norm(out[0], axis=1) - self.state.d
            if np.max(np.abs(u)) > self.critical_tol:
                self.critical_step = len(self.starts) - 1
        return out

    def step_times(self):
        return np.diff(self.starts)


def _rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_case(engine, n, quick, steps, time_limit, start_coverage, snapshot):
    """One case in this process; returns its record. ``snapshot``: .npz file of the window,
    written by the OpenMM quick case and read by the NumPy quick case of the same N."""
    from omm_colloid import protocol
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.system import Colloids

    colloids = Colloids.uniform(n, 90.0)
    if quick and engine == "numpy":
        return replay_window(colloids, snapshot, time_limit)
    kw = {"start_coverage": start_coverage} if quick else {}
    if engine == "openmm-newton":      # the OpenMM engine with the newton minimizer
        kw["minimizer"] = "newton"
    if engine == "openmm-cpu":         # the OpenMM engine on the CPU platform at any N
        kw["platform"] = "CPU"
    settings = DryingSettings(seed=0, engine=engine.split("-")[0], **kw)
    holder = {}
    make = protocol.make_backend

    def make_timed(c, s, **kw):
        holder["b"] = TimedBackend(make(c, s, **kw), s.critical_tol,
                                   after=steps - steps // 2 if quick else None,
                                   time_limit=time_limit)
        return holder["b"]

    protocol.make_backend = make_timed
    t0 = time.perf_counter()
    result = None
    with tempfile.TemporaryDirectory() as out:
        try:
            result = dry(colloids, settings, out_dir=out)
        except _Stop:
            pass
        wall = time.perf_counter() - t0
    b = holder["b"]
    dt = b.step_times()
    rec = {"engine": engine, "platform": b.inner.platform, "n": n,
           "mode": "quick" if quick else "full"}
    if quick:
        c = b.critical_step
        lo = max(0, (len(dt) - steps) if c is None else c - steps // 2)
        window = dt[lo:lo + steps]
        np.savez(snapshot, positions=b.inputs[lo], radii=np.array(b.radii[lo:lo + steps]),
                 first_step=lo)
        from omm_colloid.geometry import DropletState
        b.inner.set_positions(b.inputs[lo])
        b.inner.set_droplet(DropletState(b.radii[lo], colloids.a, colloids.theta_deg))
        ctx = b.inner.context
        rec["seconds_per_evaluation"] = _time_per_call(
            lambda: ctx.getState(getEnergy=True, getForces=True).getForces(asNumpy=True))
        rec.update(seconds_per_volume_step=float(np.mean(window)), volume_steps=int(len(window)),
                   window_first_step=int(lo), critical_step=c, cut=b.stopped == "time limit",
                   start_coverage=start_coverage, step_seconds=[float(x) for x in window],
                   all_step_seconds=[float(x) for x in dt])
    else:
        rec.update(seconds_per_volume_step=float(np.mean(dt)), volume_steps=int(len(dt)),
                   completed=b.stopped is None,
                   status=result.status if result else "cut at time limit",
                   end_reason=result.end_reason if result else b.stopped,
                   second_moment=result.second_moment if result else None,
                   critical_step=b.critical_step)
    rec["wall_s"] = wall
    rec["peak_rss_mb"] = _rss_mb()
    return rec


def replay_window(colloids, snapshot, time_limit):
    """The NumPy engine on the OpenMM window: same start positions, same droplet radii."""
    from omm_colloid.geometry import DropletState
    from omm_colloid.numpy_engine import Backend
    from omm_colloid.protocol import DryingSettings

    t0 = time.perf_counter()
    snap = np.load(snapshot)
    b = Backend(colloids, DryingSettings(seed=0, engine="numpy"))
    b.set_positions(snap["positions"])
    b.set_droplet(DropletState(float(snap["radii"][0]), colloids.a, colloids.theta_deg))
    per_eval = _time_per_call(lambda: b.energy(b.positions))
    fun = b._fun

    def timed_fun(x):  # a step still running at the time limit is cut inside L-BFGS
        if time.perf_counter() - t0 > time_limit:
            raise _Stop
        return fun(x)

    b._fun = timed_fun
    times = []
    cut = False
    t = t0
    for R in snap["radii"]:
        t = time.perf_counter()
        b.set_droplet(DropletState(float(R), colloids.a, colloids.theta_deg))
        try:
            b.relax()
        except _Stop:
            cut = True
            break
        times.append(time.perf_counter() - t)
    rec = {"engine": "numpy", "platform": "numpy (float64)", "n": colloids.n,
           "mode": "quick (replay of the OpenMM window)",
           "seconds_per_volume_step": float(np.mean(times)) if times else None,
           "volume_steps": len(times), "window_first_step": int(snap["first_step"]),
           "cut": cut, "step_seconds": times, "seconds_per_evaluation": per_eval,
           "wall_s": time.perf_counter() - t0, "peak_rss_mb": _rss_mb()}
    if cut:  # the unfinished step gives a lower bound on its cost
        rec["unfinished_step_seconds_at_least"] = time.perf_counter() - t
        if not times:
            rec["seconds_per_volume_step_at_least"] = rec["unfinished_step_seconds_at_least"]
    return rec


def _time_per_call(f, repeat=20):
    f()
    t = time.perf_counter()
    for _ in range(repeat):
        f()
    return (time.perf_counter() - t) / repeat


def main(argv=None):
    ap = OneLineParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="a fixed window of steps per case")
    ap.add_argument("--json", required=True, type=out_file, help="output file (list of records)")
    ap.add_argument("--steps", type=integer(1), default=6, help="window of --quick (default 6)")
    ap.add_argument("--start-coverage", type=number(gt=0.0, lt=1.0), default=0.45,
                    help="start coverage of --quick runs (default 0.45)")
    ap.add_argument("--time-limit", type=number(gt=0.0), default=None,
                    help="cut a case after this many seconds (default: 300 quick, 1800 full)")
    ap.add_argument("--only", default=None, help="comma-separated engine:n cases to run")
    ap.add_argument("--case", default=None, help=argparse.SUPPRESS)  # engine:n:quick:snapshot
    a = ap.parse_args(argv)
    limit = a.time_limit if a.time_limit is not None else (300.0 if a.quick else 1800.0)
    if a.case:
        engine, n, quick, snapshot = a.case.split(":", 3)
        rec = run_case(engine, int(n), quick == "1", a.steps, limit, a.start_coverage, snapshot)
        with open(a.json, "w") as fh:
            json.dump(rec, fh)
        return 0
    cases = QUICK_CASES if a.quick else FULL_CASES
    if a.only is not None:
        want = [tuple(x.split(":")) for x in a.only.split(",")]
        known = {c[0] for c in cases} | {"openmm-newton", "openmm-cpu"}
        bad = [":".join(w) for w in want if len(w) != 2 or w[0] not in known
               or not w[1].isdigit() or int(w[1]) < 2]
        if bad:
            ap.error(f"--only: {', '.join(bad) or repr(a.only)}: not ENGINE:N with N >= 2 and "
                     f"ENGINE one of {', '.join(sorted(known))}")
        cases = [(e, int(n)) for e, n in want]
    if a.quick:   # the NumPy engine replays the window the OpenMM engine recorded before it
        for i, (e, n) in enumerate(cases):
            if e == "numpy" and ("openmm", n) not in cases[:i]:
                ap.error(f"--only numpy:{n} with --quick: needs openmm:{n} before it (it "
                         "replays that run's window of volume steps)")
    records = []
    t_all = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        for engine, n in cases:
            path = os.path.join(tmp, f"{engine}-{n}.json")
            snapshot = os.path.join(tmp, f"window-{n}.npz")
            cmd = [sys.executable, os.path.abspath(__file__), "--json", path, "--steps",
                   str(a.steps), "--time-limit", str(limit), "--start-coverage",
                   str(a.start_coverage), "--case", f"{engine}:{n}:{int(a.quick)}:{snapshot}"]
            p = subprocess.run(cmd)
            if p.returncode != 0:
                records.append({"engine": engine, "n": n, "error": f"exit {p.returncode}"})
            else:
                with open(path) as fh:
                    records.append(json.load(fh))
            print(json.dumps(records[-1]), flush=True)
            with open(a.json, "w") as fh:  # after every case: a cut benchmark keeps its records
                json.dump(records, fh, indent=1)
    load = os.getloadavg()
    print(f"\n{_platform.machine()}, {os.cpu_count()} cores, Python "
          f"{_platform.python_version()}; load average at the end {load[0]:.1f}; "
          f"benchmark {time.time() - t_all:.0f} s\n"
          "| engine | platform | N | s / volume step | steps | ms / evaluation | wall s | "
          "peak RSS MB |\n|---|---|---|---|---|---|---|---|")
    for r in records:
        if "error" in r:
            print(f"| {r['engine']} | - | {r['n']} | {r['error']} | | | | |")
            continue
        sps = r["seconds_per_volume_step"]
        sps = (f"> {r['seconds_per_volume_step_at_least']:.4g}" if sps is None
               else format(sps, ".4g"))
        ev = r.get("seconds_per_evaluation")
        print(f"| {r['engine']} | {r['platform']} | {r['n']} | {sps} | {r['volume_steps']}"
              f"{' (cut)' if r.get('cut') else ''} | "
              f"{'' if ev is None else format(1e3 * ev, '.3g')} | "
              f"{r['wall_s']:.1f} | {r['peak_rss_mb']:.0f} |")
    return 1 if any("error" in r for r in records) else 0


if __name__ == "__main__":
    sys.exit(quiet_pipe(main))
