"""omm-colloid sweep on a LocalCluster of 2 workers: results, skip on rerun, a failing run."""
import csv
import importlib
import json
import os
import signal
import subprocess
import sys

import pytest

from omm_colloid.sweep import (RESULT_COLUMNS, job_colloids, local_cluster, make_jobs,
                               parse_range, read_results, run_sweep)

pytest.importorskip("distributed")


def _cli(*args, cwd, env=None):
    return subprocess.run([sys.executable, "-m", "omm_colloid.cli", "sweep", *args], cwd=cwd,
                          capture_output=True, text=True,
                          env=None if env is None else {**os.environ, **env})


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_parse_range_and_jobs():
    assert parse_range("3-5,9") == [3, 4, 5, 9]
    assert parse_range("0") == [0]
    with pytest.raises(ValueError):
        parse_range("5-3")
    with pytest.raises(ValueError):
        parse_range("a")
    jobs = make_jobs([3, 4], [90.0, 150.0], [0, 1], [1.0, 1.5])
    assert len(jobs) == 16 and len({j["key"] for j in jobs}) == 16
    c = job_colloids({"n": 5, "contact_angle": 30.0, "radii_ratio": 1.5, "seed": 0})
    assert c.radii == (1.0, 1.0, 1.0, 1.5, 1.5) and c.contact_angles_deg == (30.0,) * 5


def test_jobs_of_close_or_repeated_values_have_their_own_keys():
    """Values that ``:g`` rounds alike get their own folders; a value given twice is one job;
    the names of earlier sweeps (90, 37.5, 1.5) are kept, so they resume."""
    jobs = make_jobs([3, 3], [90, 90.000001, 90.0, 37.5, 90 + 1e-13], [0, 0],
                     [1, 1.0, 1 + 2**-52, 1.5])
    keys = [j["key"] for j in jobs]
    assert len(keys) == len(set(keys)) == 4 * 3
    assert len({(j["contact_angle"], j["radii_ratio"]) for j in jobs}) == 12
    assert {"n3-theta90-ratio1-seed0", "n3-theta37.5-ratio1.5-seed0",
            "n3-theta90.000001-ratio1-seed0"} <= set(keys)

def test_sweep_cli_runs_and_resumes(tmp_path):
    args = ["-n", "3-4", "--seeds", "0-1", "--contact-angle", "90", "--workers", "2",
            "--out", "s", "--quiet"]
    p = _cli(*args, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    res = tmp_path / "s" / "results.csv"
    rows = _rows(res)
    assert [r["key"] for r in rows] == ["n3-theta90-ratio1-seed0", "n3-theta90-ratio1-seed1",
                                        "n4-theta90-ratio1-seed0", "n4-theta90-ratio1-seed1"]
    assert list(rows[0]) == RESULT_COLUMNS
    expect = {3: 4.0, 4: 6.0}
    for r in rows:
        assert r["status"] == "completed"
        assert float(r["second_moment"]) == pytest.approx(expect[int(r["n"])], rel=5e-3)
        fin = json.loads((tmp_path / "s" / "runs" / r["key"] / "final.json").read_text())
        assert fin["second_moment"] == pytest.approx(float(r["second_moment"]), rel=1e-12)
        assert fin["parameters"]["seed"] == int(r["seed"])
    before = res.read_bytes()
    stamp = os.stat(tmp_path / "s" / "runs" / rows[0]["key"] / "final.json").st_mtime_ns
    # the same command again: nothing is rerun, results.csv is unchanged
    p = _cli(*args, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert res.read_bytes() == before
    assert os.stat(tmp_path / "s" / "runs" / rows[0]["key"] / "final.json").st_mtime_ns == stamp
    # a larger grid runs only the new combinations
    p = _cli(*args[:2], "--seeds", "0-2", *args[4:], cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    rows2 = _rows(res)
    assert len(rows2) == 6
    assert {r["key"]: r for r in rows2 if r["key"] in {x["key"] for x in rows}} == \
        {r["key"]: r for r in rows}
    # other protocol settings into the same folder are refused
    p = _cli(*args, "--dv", "0.02", cwd=tmp_path)
    assert p.returncode == 2 and "other settings" in p.stderr


@pytest.fixture(scope="module")
def straight_n9():
    """M of the two runs the stopped sweep below holds, dried straight in this process."""
    from omm_colloid.protocol import DryingSettings, dry
    return {seed: dry(job_colloids({"n": 9, "contact_angle": 90.0, "radii_ratio": 1.0}),
                      DryingSettings(seed=seed, dv=0.002)).second_moment for seed in (0, 1)}


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_stopped_sweep_resumes_its_runs(tmp_path, sig, straight_n9):
    """Ctrl-C (SIGINT to the whole process group) or SIGTERM to the sweep alone: the running
    runs end after their step with a checkpoint (status "interrupted", no row); two lines on
    stderr, no Dask traceback, exit 128 + the signal. The same command then resumes them, to
    the M of straight runs."""
    import signal
    import socket
    import time
    signum = getattr(signal, sig)
    busy = socket.socket()   # Dask's HTTP port taken, as by another sweep: no warning either
    try:
        busy.bind(("127.0.0.1", 8787))
        busy.listen()
    except OSError:
        pass                 # taken already
    args = ["-n", "9", "--seeds", "0-1", "--dv", "0.002", "--workers", "2", "--quiet"]
    cmd = [sys.executable, "-m", "omm_colloid.cli", "sweep", *args, "--out", "s"]
    p = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, start_new_session=True)
    t0 = time.time()
    while time.time() - t0 < 120 and not any(
            len(f.read_text().splitlines()) > 300 for f in (tmp_path / "s").rglob("frames.csv")):
        time.sleep(0.05)
    if signum == signal.SIGINT:
        os.killpg(p.pid, signum)
    else:
        p.send_signal(signum)
    out, err = p.communicate(timeout=120)
    assert p.returncode == 128 + signum, err
    lines = err.strip().splitlines()
    assert "Traceback" not in err and len(lines) == 2, err
    assert "stopping" in lines[0] and f"sweep interrupted ({sig})" in lines[1]
    runs = tmp_path / "s" / "runs"
    stopped = [d for d in runs.iterdir() if d.is_dir()]
    assert stopped and all(json.loads((d / "final.json").read_text())["status"] == "interrupted"
                           and (d / "checkpoint.json").exists() for d in stopped)
    assert not ({r["key"] for r in _rows(tmp_path / "s" / "results.csv")}
                & {d.name for d in stopped})
    again = _cli(*args, "--out", "s", cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    rows = _rows(tmp_path / "s" / "results.csv")
    assert [float(r["second_moment"]) for r in rows] == [straight_n9[0], straight_n9[1]]
    assert not (runs / ".stop").exists()
    busy.close()


def _children(pid):
    """The pids of the processes whose parent is ``pid`` (Linux: /proc)."""
    kids = []
    for stat in os.listdir("/proc"):
        try:
            with open(f"/proc/{stat}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat))
    return kids


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_sweep_goes_on_when_one_of_its_workers_gets_sigterm(tmp_path, straight_n9):
    """SIGTERM to one local worker (not to the sweep): its run ends after its step and is
    resumed on the other worker, the stopped worker leaves, one line says so, and the sweep
    ends with every row, exit 0, the M of straight runs. The worker had stayed, answering
    "not started" at once to every later run it was given, so that it took nearly all of
    them (9 of 10 runs not finished, on 2 workers), exit 1."""
    import time
    args = ["-n", "9", "--seeds", "0-1", "--dv", "0.002", "--workers", "2", "--quiet"]
    cmd = [sys.executable, "-m", "omm_colloid.cli", "sweep", *args, "--out", "s"]
    p = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    t0 = time.time()
    while time.time() - t0 < 120 and sum(   # both runs going
            len(f.read_text().splitlines()) > 300 for f in (tmp_path / "s").rglob("frames.csv")) < 2:
        time.sleep(0.05)
    workers = [k for k in _children(p.pid)
               if b"resource_tracker" not in open(f"/proc/{k}/cmdline", "rb").read()]
    assert len(workers) == 2, workers
    os.kill(workers[0], signal.SIGTERM)
    out, err = p.communicate(timeout=300)
    assert p.returncode == 0, err
    assert "Traceback" not in err and err.strip().splitlines() == [
        "omm-colloid sweep: a worker was stopped; its run resumes on another (1 of 2 left)"], err
    assert out.startswith("2 runs (2 completed, 0 failed; 2 run now"), out
    rows = _rows(tmp_path / "s" / "results.csv")
    assert [float(r["second_moment"]) for r in rows] == [straight_n9[0], straight_n9[1]]
    assert not any(k in _children(p.pid) for k in workers)


def test_a_sweep_whose_every_worker_is_stopped_ends(tmp_path, capsys):
    """SIGTERM to the only worker: it leaves the cluster (it had stayed, answering "not
    started" to every run), and the sweep, with no worker left, ends without the rows of
    the runs it could not run instead of waiting for ever."""
    import time
    from distributed import Client
    with local_cluster(1) as cluster, Client(cluster) as client:
        (pid,) = client.run(os.getpid).values()
        os.kill(pid, signal.SIGTERM)
        rows = run_sweep(make_jobs([3], [90.0], [0, 1]), str(tmp_path / "s"), client=client)
        t0 = time.time()
        while time.time() - t0 < 10 and client.scheduler_info()["workers"]:
            time.sleep(0.05)
        assert client.scheduler_info()["workers"] == {}
    assert rows == [] and _rows(tmp_path / "s" / "results.csv") == []
    assert capsys.readouterr().err.strip().splitlines()[-1] == \
        "omm-colloid sweep: every worker was stopped"


def test_a_sweep_on_a_cluster_without_workers_yet_waits_for_them(tmp_path, capsys):
    """A client whose cluster has no worker yet (adaptive from 0, as a batch system's is
    used) is not one whose workers were all stopped: the sweep waits for the workers its
    runs bring, and every run has its row. It had ended at once, "every worker was
    stopped", with no row."""
    from distributed import Client
    with local_cluster(0) as cluster, Client(cluster) as client:
        cluster.adapt(minimum=0, maximum=1, interval="200ms")
        rows = run_sweep(make_jobs([3], [90.0], [0]), str(tmp_path / "s"), client=client)
    assert [r["status"] for r in rows] == ["completed"]
    assert "every worker was stopped" not in capsys.readouterr().err


def test_a_recorded_run_s_row_is_not_kept_on_its_worker(tmp_path):
    """Once its row is recorded, a run's result is let go on its worker: a worker lost later
    (SIGKILL, the out-of-memory killer) had Dask dry every finished run whose row it still
    held again, emptying its folder first, and the sweep ended amid those runs at times."""
    import time
    from distributed import Client
    from omm_colloid import sweep as sweep_mod
    held = []
    real = sweep_mod._record

    def counting(fut, *a, **k):
        real(fut, *a, **k)
        t0 = time.time()   # (let go through the scheduler: within moments)
        while time.time() - t0 < 5 and sum(client.run(
                lambda dask_worker: len(dask_worker.data)).values()) > 1:
            time.sleep(0.05)
        held.append(sum(client.run(lambda dask_worker: len(dask_worker.data)).values()))

    import unittest.mock as mock
    with local_cluster(1) as cluster, Client(cluster) as client, \
            mock.patch.object(sweep_mod, "_record", counting):
        rows = run_sweep(make_jobs([3], [90.0], [0, 1, 2]), str(tmp_path / "s"), client=client)
    assert [r["status"] for r in rows] == ["completed"] * 3
    assert held[-1] <= 1, held   # (the old code: 3, every row)


def test_a_sweep_leaves_a_run_that_another_process_dries(tmp_path):
    """A run folder whose final.json says "running" in a live process on this machine (a
    sweep started twice on one folder) is neither deleted nor run: the row is left out."""
    import platform
    from omm_colloid.sweep import run_one
    job = make_jobs([4], [90.0], [0])[0]
    run_dir = tmp_path / job["key"]
    run_dir.mkdir()
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (run_dir / "final.json").write_text(json.dumps({
            "status": "running", "running": {"pid": other.pid, "host": platform.node()}}))
        row = run_one(job, str(run_dir))
    finally:
        other.kill()
    assert row["status"] == "interrupted" and "still running" in row["end_reason"]
    assert sorted(os.listdir(run_dir)) == ["final.json"]


def test_a_sweep_leaves_a_run_folder_whose_lock_another_drying_holds(tmp_path):
    """A run folder that another drying holds (its FolderLock, taken before final.json says
    "running": a resume reading its checkpoint, an engine being built) is neither emptied
    nor run, and not recorded as failed: the row is left out ("interrupted"), as for a
    final.json "running". The folder of another run had been deleted and dried over (the
    lock on the deleted folder holding nothing), and a resumable one recorded "failed" for
    good (the drying's ValueError "another drying is writing into ...")."""
    pytest.importorskip("fcntl")
    from omm_colloid.output import FolderLock
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.sweep import run_one
    job = make_jobs([4], [90.0], [0])[0]
    other = tmp_path / "other"
    other.mkdir()
    (other / "frames.csv").write_text("another run's\n")
    calls = [0]

    def stop():
        calls[0] += 1
        return calls[0] > 20
    mine = tmp_path / "mine"
    assert dry(job_colloids(job), DryingSettings(seed=0), out_dir=str(mine),
               should_stop=stop).status == "interrupted"
    for run_dir in (other, mine):   # not this run's (emptied, afresh) / resumable
        before = {p.name: p.read_bytes() for p in run_dir.iterdir()}
        with FolderLock() as lock:
            lock.hold(str(run_dir))
            row = run_one(job, str(run_dir))
        assert row["status"] == "interrupted", row
        assert "being written by another drying" in row["end_reason"]
        assert {p.name: p.read_bytes() for p in run_dir.iterdir()} == before
    assert run_one(job, str(mine))["status"] == "completed"   # let go: it resumes


def test_a_second_sweep_into_a_folder_a_live_sweep_holds_is_refused(tmp_path):
    """Two sweeps at once into one --out had both run the runs neither had recorded yet (one
    deleting the other's finished run to dry it again), and the last to end rewrote
    results.csv with its own rows only: finished runs lost their rows. A running sweep holds
    its --out's lock (output.FolderLock, as a drying holds its run folder); another is
    refused while it does, before it writes anything, and runs once that process is gone
    (killed: SIGKILL lets go of a flock too)."""
    out = tmp_path / "s"
    out.mkdir()
    jobs = make_jobs([3], [90.0], [0])
    holder = ("import fcntl, os, sys, time; fd = os.open(sys.argv[1], os.O_RDONLY); "
              "fcntl.flock(fd, fcntl.LOCK_EX); print('held', flush=True); time.sleep(60)")
    other = subprocess.Popen([sys.executable, "-c", holder, str(out)], stdout=subprocess.PIPE,
                             text=True)
    try:
        assert other.stdout.readline() == "held\n"
        with pytest.raises(ValueError, match=f"--out {out}: another omm-colloid sweep or "
                                             "paper is running in it \\(it holds the folder's "
                                             "lock\\)"):
            run_sweep(jobs, str(out), workers=1)
        assert list(out.iterdir()) == []   # nothing written, no cluster's files either
    finally:
        other.kill()
        other.wait()
    rows = run_sweep(jobs, str(out), workers=1)   # its process is gone: the lock with it
    assert [r["status"] for r in rows] == ["completed"]
    assert set(read_results(str(out / "results.csv"))) == {jobs[0]["key"]}
    assert sorted(p.name for p in (out / "runs").iterdir()) == [jobs[0]["key"]]


def test_an_older_sweep_s_running_file_refuses_while_it_lives_and_is_then_deleted(tmp_path):
    """A folder of a sweep of an older omm-colloid (runs/.running, its pid and host; it held
    no lock): while that sweep lives on this machine another is refused (both had run the
    runs neither had recorded), and one left by a killed sweep is deleted (it had stayed for
    good). No cluster starts: the one run has its row."""
    import platform
    out = tmp_path / "s"
    (out / "runs").mkdir(parents=True)
    jobs = make_jobs([3], [90.0], [0])
    with open(out / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=RESULT_COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerow({"key": jobs[0]["key"], "n": 3, "contact_angle": 90.0, "radii_ratio": 1.0,
                    "seed": 0, "status": "completed", "wall_s": 1.0})
    running = out / "runs" / ".running"
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        running.write_text(json.dumps({"status": "running", "running": {
            "pid": other.pid, "host": platform.node()}}))
        with pytest.raises(ValueError, match=f"--out {out}: a sweep of an older omm-colloid "
                                             f"is running in it \\(pid {other.pid} on this"):
            run_sweep(jobs, str(out))
        assert running.exists()
    finally:
        other.kill()
        other.wait()
    assert [r["status"] for r in run_sweep(jobs, str(out))] == ["completed"]
    assert not running.exists()


def test_a_sweep_holds_its_out_folder_while_it_runs(tmp_path):
    """The lock is held from before the cluster starts (an existing --out) or from when the
    folder is made (a new one) until the sweep ends: a drying's own lock probe on --out
    finds it busy from inside a run, and free after."""
    from omm_colloid import sweep as sweep_mod
    from omm_colloid.output import FolderBusy, FolderLock
    seen = []
    real = sweep_mod._run_jobs

    def probing(client, todo, out, *a):
        with FolderLock() as probe:
            try:
                probe.hold(out)
                seen.append("free")
            except FolderBusy:
                seen.append("busy")
        return real(client, todo, out, *a)

    import unittest.mock as mock
    for out in (tmp_path / "new", tmp_path / "old"):
        if out.name == "old":
            out.mkdir()
        with mock.patch.object(sweep_mod, "_run_jobs", probing):
            run_sweep(make_jobs([3], [90.0], [0]), str(out), workers=1)
        with FolderLock() as after:
            after.hold(str(out))   # let go at the end: no FolderBusy
    assert seen == ["busy", "busy"]


def test_a_full_disk_is_not_recorded_as_the_run_s_failure(tmp_path, monkeypatch):
    """A run whose files cannot be written for a full disk (ENOSPC) is left unrecorded
    ("interrupted"), so that the same sweep with space freed resumes it; it had been kept as
    failed for good. Another OSError is still the run's failure."""
    import errno
    from omm_colloid import protocol
    from omm_colloid.sweep import run_one
    job = make_jobs([4], [90.0], [0])[0]
    for code, status in ((errno.ENOSPC, "interrupted"), (errno.EACCES, "failed")):
        def full(*a, **k):
            raise OSError(code, os.strerror(code))
        monkeypatch.setattr(protocol, "dry", full)
        row = run_one(job, str(tmp_path / f"r{code}"))
        assert row["status"] == status, row
        if code == errno.ENOSPC:
            assert row["end_reason"] == ("its files could not be written (No space left on "
                                         "device)")
    monkeypatch.undo()   # space freed: the same run now dries in its folder
    assert run_one(job, str(tmp_path / f"r{errno.ENOSPC}"))["status"] == "completed"


def _stopped_n4_job(tmp_path):
    """``(job, run_dir, colloids)``: the sweep's job N = 4, 90 deg, seed 0, dried into its
    folder under ``tmp_path`` and stopped cleanly after 40 steps (a checkpoint kept)."""
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.sweep import job_colloids
    job = make_jobs([4], [90.0], [0])[0]
    run_dir = tmp_path / job["key"]
    calls = [0]

    def stop():
        calls[0] += 1
        return calls[0] > 40
    col = job_colloids(job)
    assert dry(col, DryingSettings(seed=0), out_dir=str(run_dir),
               should_stop=stop).status == "interrupted"
    return job, run_dir, col


def test_a_damaged_checkpoint_in_a_sweep_s_folder_starts_the_run_afresh(tmp_path):
    """The sweep owns its run folders: a stopped run whose checkpoint is damaged is dried
    again from the start (it had been recorded as failed, for good, with advice to use an
    option the sweep does not have), to the straight run's result."""
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.sweep import run_one
    job, run_dir, col = _stopped_n4_job(tmp_path)
    ck = json.loads((run_dir / "checkpoint.json").read_text())
    (run_dir / "checkpoint.json").write_text(json.dumps({**ck, "positions": [[0, 0, 0]]}))
    row = run_one(job, str(run_dir))
    assert row["status"] == "completed", row
    assert float(row["second_moment"]) == dry(col, DryingSettings(seed=0)).second_moment


def test_a_sweep_s_run_without_its_frame_table_starts_afresh(tmp_path):
    """A stopped run whose frames.csv was deleted is dried again from the start, as one with
    a damaged checkpoint; it had been recorded as failed ("exception FileNotFoundError")."""
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.sweep import run_one
    job, run_dir, col = _stopped_n4_job(tmp_path)
    (run_dir / "frames.csv").unlink()
    row = run_one(job, str(run_dir))
    assert row["status"] == "completed", row
    assert float(row["second_moment"]) == dry(col, DryingSettings(seed=0)).second_moment


@pytest.mark.parametrize("damage", ["cut", "deleted", "header"])
def test_a_damaged_dcd_in_a_sweep_s_folder_starts_the_run_afresh(tmp_path, damage):
    """A stopped run whose trajectory.dcd was cut short, deleted or cut inside its header is
    dried again from the start, as one with a damaged checkpoint (it had been recorded as
    failed for good, "the DCD file holds 3 whole frames, fewer than the 40 to keep"; in
    ``paper`` a traceback that the same command met again)."""
    from omm_colloid.protocol import CheckpointDamaged, DryingSettings, dry
    from omm_colloid.sweep import run_one
    job, run_dir, col = _stopped_n4_job(tmp_path)
    dcd = run_dir / "trajectory.dcd"
    if damage == "deleted":
        dcd.unlink()
    else:
        with open(dcd, "r+b") as fh:
            fh.truncate(10 if damage == "header" else 500)
    before = {f: (run_dir / f).read_bytes() for f in os.listdir(run_dir)}
    with pytest.raises(CheckpointDamaged, match="trajectory.dcd is "
                       + ("missing" if damage == "deleted" else "damaged")):
        dry(col, DryingSettings(seed=0), out_dir=str(run_dir), resume=True)
    assert {f: (run_dir / f).read_bytes() for f in os.listdir(run_dir)} == before
    row = run_one(job, str(run_dir))
    assert row["status"] == "completed", row
    assert float(row["second_moment"]) == dry(col, DryingSettings(seed=0)).second_moment


def test_a_resumed_run_s_row_has_its_whole_wall_time(tmp_path):
    """results.csv's wall_s is final.json's: a run that a stopped sweep left and the next one
    resumed gets the time of all its parts (it had been the resumed part's only, less than
    final.json's and than the same run's straight)."""
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.sweep import run_one
    job = make_jobs([4], [90.0], [0])[0]
    run_dir = tmp_path / job["key"]
    calls = [0]

    def stop():
        calls[0] += 1
        return calls[0] > 300
    assert dry(job_colloids(job), DryingSettings(seed=0), out_dir=str(run_dir),
               should_stop=stop).status == "interrupted"
    before = json.loads((run_dir / "checkpoint.json").read_text())["wall_s"]
    row = run_one(job, str(run_dir))
    fin = json.loads((run_dir / "final.json").read_text())
    assert row["status"] == "completed" and row["n_frames"] == fin["n_frames"], row
    assert row["wall_s"] == fin["wall_s"] > before
    straight = run_one(job, str(tmp_path / "straight"))
    assert straight["wall_s"] == json.loads((tmp_path / "straight" / "final.json")
                                            .read_text())["wall_s"]


def test_sweep_records_a_failing_run(tmp_path):
    from distributed import Client, LocalCluster
    jobs = make_jobs([3], [90.0], [0, 1])
    bad = {"n": 4, "contact_angle": 90.0, "radii_ratio": -1.0, "seed": 0,
           "key": "n4-theta90-ratio-1-seed0"}  # a negative radius: Colloids refuses it
    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        rows = run_sweep(jobs + [bad], str(tmp_path / "s"), client=client)
    by_key = {r["key"]: r for r in rows}
    assert by_key[bad["key"]]["status"] == "failed"
    assert "ValueError" in by_key[bad["key"]]["end_reason"]
    assert "radii" in by_key[bad["key"]]["message"]
    for j in jobs:
        assert by_key[j["key"]]["status"] == "completed"
        assert float(by_key[j["key"]]["second_moment"]) == pytest.approx(4.0, rel=5e-3)
    assert set(read_results(str(tmp_path / "s" / "results.csv"))) == set(by_key)


def test_a_relative_out_is_the_sweep_s_folder_on_workers_elsewhere(tmp_path, monkeypatch):
    """A relative ``--out`` with workers whose working folder is another (those of a
    ``--scheduler`` cluster): the runs go to ``out/runs`` all the same (they had been written
    under the workers' own folder, beside a results.csv that named them)."""
    from distributed import Client, LocalCluster
    (tmp_path / "here").mkdir()
    (tmp_path / "there").mkdir()
    monkeypatch.chdir(tmp_path / "here")
    jobs = make_jobs([3], [90.0], [0])
    with LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        client.run(os.chdir, str(tmp_path / "there"))
        rows = run_sweep(jobs, "s", client=client)
    assert rows[0]["status"] == "completed", rows
    assert (tmp_path / "here" / "s" / "runs" / jobs[0]["key"] / "final.json").is_file()
    assert not (tmp_path / "there" / "s").exists()


def test_the_progress_bar_counts_the_failures_of_this_sweep_s_runs(tmp_path, capsys):
    """A folder whose results.csv holds a failed run of another grid: the bar of a sweep whose
    one run completes ends at failed=0 (it had counted every row's, "1/1 failed=1" above the
    closing line's "0 failed")."""
    out = tmp_path / "s"
    out.mkdir()
    with open(out / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=RESULT_COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerow({"key": "n9-theta90-ratio1-seed0", "n": 9, "contact_angle": 90.0,
                    "radii_ratio": 1.0, "seed": 0, "status": "failed", "wall_s": 1.0})
    rows = run_sweep(make_jobs([3], [90.0], [0]), str(out), workers=1, progress=True)
    assert [r["status"] for r in rows] == ["completed", "failed"]   # (N = 3, N = 9)
    err = capsys.readouterr().err
    assert "failed=" in err and err.rsplit("failed=", 1)[1].startswith("0"), err[-300:]


def test_sweep_runs_largest_n_first(tmp_path):
    """On one worker the runs finish in order of decreasing N (the costly ones start first)."""
    from distributed import Client
    jobs = make_jobs([3, 5, 4], [90.0], [0])
    with local_cluster(1) as cluster, Client(cluster) as client:
        run_sweep(jobs, str(tmp_path / "s"), client=client)
    done = sorted(jobs, key=lambda j: os.path.getmtime(tmp_path / "s" / "runs" / j["key"]
                                                       / "final.json"))
    assert [j["n"] for j in done] == [5, 4, 3]


def _blas_pools():
    importlib.import_module("numpy")  # as a run would: its BLAS pool loaded
    from threadpoolctl import threadpool_info
    return [(p["internal_api"], p["num_threads"]) for p in threadpool_info()]


@pytest.mark.parametrize("method", ["spawn", "fork"])
def test_sweep_local_cluster_workers_are_single_threaded(monkeypatch, method):
    """One task thread, one thread in every BLAS/OpenMP pool, no profiler, however they start.

    A forked worker inherits this process's pools (NumPy is imported here), so the
    environment alone would not do; the check reads the live pools (threadpoolctl). Dask's
    statistical profiler is a periodic callback of the worker, and is not there.
    """
    from distributed import Client
    from omm_colloid.sweep import start_method
    monkeypatch.setenv("OMM_COLLOID_START_METHOD", method)
    assert start_method() == method
    with local_cluster(1) as cluster, Client(cluster) as client:
        info = client.scheduler_info()["workers"]
        env = client.run(lambda: (os.environ.get("OMP_NUM_THREADS"),
                                  os.environ.get("OPENBLAS_NUM_THREADS")))
        pools = list(client.run(_blas_pools).values())
        pid = list(client.run(os.getpid).values())
        callbacks = list(client.run(lambda dask_worker: sorted(dask_worker.periodic_callbacks))
                         .values())
    assert [w["nthreads"] for w in info.values()] == [1]
    assert list(env.values()) == [("1", "1")]
    assert pools and pools[0], "no BLAS pool found in the worker"
    assert all(n == 1 for _, n in pools[0]), pools
    assert pid != [os.getpid()]
    assert "heartbeat" in callbacks[0] and "profile" not in callbacks[0], callbacks


def test_sweep_start_method_default_and_bad_value(monkeypatch):
    from omm_colloid.sweep import start_method
    monkeypatch.delenv("OMM_COLLOID_START_METHOD", raising=False)
    assert start_method() == ("fork" if sys.platform.startswith("linux") else "spawn")
    assert start_method("CUDA") == start_method("OpenCL") == "spawn"
    assert start_method("cuda") == start_method("opencl") == "spawn"   # (any case, as dry)
    monkeypatch.setenv("OMM_COLLOID_START_METHOD", "teleport")
    with pytest.raises(ValueError, match="OMM_COLLOID_START_METHOD=teleport"):
        start_method()


def test_sweep_platform_in_any_case_is_recorded_in_openmm_s_spelling(tmp_path):
    """``sweep --platform reference``: sweep.json (and so each run) holds "Reference", so a
    rerun with --platform Reference goes on in the same folder."""
    from omm_colloid.cli import build_parser
    from omm_colloid.sweep import _parse_sweep
    parser = build_parser()
    args = parser.parse_args(["sweep", "-n", "3", "--platform", "reference", "--out",
                              str(tmp_path / "o")])
    assert _parse_sweep(args, args.parser)[1]["platform"] == "Reference"
    p = _cli("-n", "3", "--platform", "nope", "--out", "o", cwd=tmp_path)
    assert p.returncode == 2 and "--platform: 'nope' is not available (available: auto" \
        in p.stderr.strip().splitlines()[-1]


def test_sweep_cli_bad_input(tmp_path):
    for args, needle in [(["-n", "1"], "-n"), (["-n", "x"], "-n"),
                         (["-n", "3", "--contact-angle", "180"], "--contact-angle"),
                         (["-n", "3", "--radii-ratio", "0"], "--radii-ratio"),
                         (["-n", "3", "--contact-angle", "90,,60"],
                          "--contact-angle: an empty item in '90,,60'"),
                         (["-n", "3", "--workers", "0"], "--workers"),
                         (["-n", "3", "--minimizer", "newton", "--engine", "numpy"],
                          "--minimizer newton")]:
        p = _cli(*args, "--out", "o", cwd=tmp_path)
        assert p.returncode == 2 and needle in p.stderr.strip().splitlines()[-1]
        assert "Traceback" not in p.stderr and not (tmp_path / "o").exists()
    (tmp_path / "f").write_text("")
    for out, needle in (("f", "--out f: exists and is not a folder"),
                        ("f/sub", "--out f/sub: cannot create it (")):
        p = _cli("-n", "3", "--out", out, cwd=tmp_path)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and needle in lines[0], p.stderr
    (tmp_path / "f").unlink()
    # a drying run's folder, and an empty --out (it had written into the working folder)
    run = tmp_path / "run"
    run.mkdir()
    for name in ("final.json", "trajectory.dcd"):
        (run / name).write_text("{}")
    for out, needle in (("run", "--out run: holds a drying run (final.json, trajectory.dcd)"),
                        ("", "--out: give a folder (it is empty)")):
        p = _cli("-n", "3", "--out", out, cwd=tmp_path)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and needle in lines[0], p.stderr
    assert sorted(os.listdir(run)) == ["final.json", "trajectory.dcd"]
    assert sorted(os.listdir(tmp_path)) == ["run"]
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "runs").write_text("")   # (it had been '[Errno 17] File exists')
    p = _cli("-n", "3", "--out", "r", cwd=tmp_path)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and "r/runs is a file" in lines[0], p.stderr
    p = _cli("-n", "3", "--out", "o", cwd=tmp_path, env={"OMM_COLLOID_START_METHOD": "bogus"})
    assert p.returncode == 2 and "OMM_COLLOID_START_METHOD=bogus" in p.stderr.splitlines()[-1]
    assert "Traceback" not in p.stderr and not (tmp_path / "o").exists()


@pytest.mark.parametrize("name, text, needle", [
    ("sweep.json", b"[1]", "a JSON list"),
    ("sweep.json", b'{"settings": 5}', '"settings": 5'),
    ("results.csv", b"key,n\n\xff\xfe\n", "codec can't decode"),
    # another file: it had been replaced by an empty table without a word
    ("results.csv", b"a,b\n1,2\n", "its header 'a,b' is not a sweep's"),
    ("results.csv", ",".join(RESULT_COLUMNS).encode() + b"\nn3-theta90-ratio1-seed0,x,90.0,"
     b"1.0,0,completed,,,,,,,,,0.5,\n", "n 'x' is not an integer")],
    ids=["json-list", "settings-5", "not-utf8", "other-csv", "n-x"])
def test_sweep_cli_damaged_folder(tmp_path, name, text, needle):
    """A damaged sweep.json or results.csv in --out: one line naming the file, exit 2, no run
    and the file left as it was."""
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / name).write_bytes(text)
    p = _cli("-n", "3", "--workers", "1", "--out", "s", "--quiet", cwd=tmp_path)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert f"s/{name} is not readable" in lines[0] and needle in lines[0], p.stderr
    assert os.listdir(tmp_path / "s") == [name] and (tmp_path / "s" / name).read_bytes() == text

def test_a_results_csv_saved_by_a_spreadsheet_is_read(tmp_path):
    """results.csv saved by a spreadsheet after deleting a row (README: the way to run a run
    again): a UTF-8 byte-order mark and CRLF line ends. Its rows count as done, no run starts
    (it had been refused: "its header '\\ufeffkey,n,...' is not a sweep's")."""
    out = tmp_path / "s"
    out.mkdir()
    jobs = make_jobs([3], [90.0], [0])
    (out / "results.csv").write_bytes(b"\xef\xbb\xbf" + (",".join(RESULT_COLUMNS) + "\r\n" + (
        f"{jobs[0]['key']},3,90.0,1.0,0,completed,,4.0,,,,,,,0.5,\r\n")).encode())
    rows = run_sweep(jobs, str(out), workers=1)
    assert [(r["key"], r["status"], r["second_moment"]) for r in rows] == [
        (jobs[0]["key"], "completed", "4.0")]
    assert not (out / "runs" / jobs[0]["key"]).exists()


def test_a_column_added_to_results_csv_is_kept(tmp_path):
    """A column a user added to results.csv (a note beside the runs) stays: the same command
    leaves the file byte for byte unchanged (the rewrite had dropped the column)."""
    out = tmp_path / "s"
    out.mkdir()
    jobs = make_jobs([3], [90.0], [0])
    text = (",".join(RESULT_COLUMNS) + ",note\n"
            f"{jobs[0]['key']},3,90.0,1.0,0,completed,,4.0,,,,,,,0.5,,\"kept, quoted\"\n")
    (out / "results.csv").write_text(text)
    assert run_sweep(jobs, str(out), workers=1)[0]["note"] == "kept, quoted"
    assert (out / "results.csv").read_text() == text


_STOPPED_AS_IT_STARTS = """
import os, signal, sys
from omm_colloid import sweep
from omm_colloid.cli import main, quiet_pipe
real = sweep.local_cluster

def starting(*a, **k):   # SIGTERM as the LocalCluster starts its workers
    os.kill(os.getpid(), signal.SIGTERM)
    return real(*a, **k)
sweep.local_cluster = starting
sys.exit(quiet_pipe(main, ["sweep", "-n", "3-4", "--workers", "2", "--out", "s", "--quiet"]))
"""


def test_a_sweep_stopped_while_its_cluster_starts_is_one_line(tmp_path):
    """SIGTERM (or Ctrl-C) while the sweep's LocalCluster starts: Dask's exit hook had then
    closed the half-started cluster with a traceback (AssertionError: Status.init), at times
    hanging, after a line naming a results.csv that did not exist (here the signal comes as
    the start begins, so only that line is shown to be wrong before). The signal is now acted
    on once the cluster is up: closed, nothing written, one line, exit 143."""
    (tmp_path / "stop.py").write_text(_STOPPED_AS_IT_STARTS)
    p = subprocess.run([sys.executable, "stop.py"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 128 + signal.SIGTERM, p.stderr
    assert p.stderr.strip().splitlines() == [
        "omm-colloid: sweep interrupted (SIGTERM) before its first run; nothing written"], p.stderr
    assert not (tmp_path / "s").exists()


def test_a_sweep_on_a_full_disk_says_which_file(tmp_path, monkeypatch, capsys):
    """The sweep's own results.csv on a full disk: one line naming the file, exit 1 (it had
    been "[Errno 28] No space left on device", exit 2, as for bad input)."""
    import errno
    from omm_colloid import sweep
    from omm_colloid.cli import main

    def full(path, rows):
        raise OSError(errno.ENOSPC, "No space left on device", path)

    monkeypatch.setattr(sweep, "_write_results", full)
    assert main(["sweep", "-n", "3", "--workers", "1", "--out", str(tmp_path / "s"),
                 "--quiet"]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("omm-colloid sweep: cannot go on: No space left on device (")
    assert line.endswith("results.csv); nothing was recorded")   # (no results.csv was written)


def test_sweep_unreachable_scheduler_writes_nothing(tmp_path):
    """No scheduler at ``--scheduler``: one line, exit 2, and no --out folder."""
    p = _cli("-n", "3", "--scheduler", "tcp://127.0.0.1:1", "--out", "S", "--quiet",
             cwd=tmp_path, env={"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"})
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and "127.0.0.1:1" in lines[0], p.stderr
    assert not (tmp_path / "S").exists()
    # not an address: the line names the option (it had been Dask's message alone)
    p = _cli("-n", "3", "--scheduler", "bogus", "--out", "S", "--quiet", cwd=tmp_path)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert "--scheduler bogus: missing port number" in lines[0]
    assert not (tmp_path / "S").exists()
    # an empty address: refused (it had run the sweep on a LocalCluster of its own)
    p = _cli("-n", "3", "--scheduler", "", "--out", "S", "--quiet", cwd=tmp_path)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert "--scheduler: '' is no address" in lines[0]
    assert not (tmp_path / "S").exists()
