"""Interruption and resume, TOML configuration, numerical faults."""
import csv
import json
import os
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest


#: the repository's root (its runs/ and benchmarks/ scripts)
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "omm_colloid.cli", *args], cwd=cwd,
                          capture_output=True, text=True)


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def _interrupted_n4(out):
    """``out``: a drying of N = 4 (seed 0) stopped cleanly after 30 steps, with a checkpoint."""
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.system import Colloids
    calls = [0]

    def stop():
        calls[0] += 1
        return calls[0] > 30
    assert dry(Colloids.uniform(4, 90.0), DryingSettings(seed=0), out_dir=str(out),
               should_stop=stop).status == "interrupted"
    return out


def _dcd_frames(out):
    import MDAnalysis as mda
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return mda.Universe(os.path.join(out, "topology.pdb"),
                            os.path.join(out, "trajectory.dcd")).trajectory.n_frames


def test_a_repeated_stop_signal_within_the_grace_is_one_request(monkeypatch):
    """``timeout`` and ``kill -- -PGID`` deliver SIGTERM twice (to the process and to its
    group): within ``REPEAT_GRACE_S`` the second is the same request, and the step is still
    finished; the same signal later (Ctrl-C pressed again) stops at once, naming it."""
    from omm_colloid import protocol, signals
    monkeypatch.setattr(signals, "REPEAT_GRACE_S", 0.2)   # the rule's one place: StopRequest
    before = signal.getsignal(signal.SIGTERM)
    with protocol._Interrupt() as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)
        assert stop.signum == signal.SIGTERM
        time.sleep(0.3)
        with pytest.raises(KeyboardInterrupt) as e:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)
        assert e.value.args == (signal.SIGTERM,)
    assert signal.getsignal(signal.SIGTERM) == before
    protocol.signal_seen(reset=True)


@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_interrupt_then_resume_equals_straight_run(tmp_path, sig, code):
    args = ["dry", "-n", "9", "--seed", "4", "--quiet"]
    straight = _cli(*args, "--out", "straight", "--json", cwd=tmp_path)
    assert straight.returncode == 0, straight.stderr
    m_straight = json.loads(straight.stdout)["second_moment"]
    n_straight = len(_rows(tmp_path / "straight" / "frames.csv"))

    p = subprocess.Popen([sys.executable, "-m", "omm_colloid.cli", *args, "--out", "cut"],
                         cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    frames = tmp_path / "cut" / "frames.csv"
    t0 = time.time()
    while time.time() - t0 < 120:
        if frames.exists() and len(frames.read_text().splitlines()) > 80:
            break
        time.sleep(0.02)
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == code, err
    assert "Traceback" not in err and "--resume" in err
    fin = json.loads((tmp_path / "cut" / "final.json").read_text())
    assert fin["status"] == "interrupted"
    rows = _rows(frames)
    assert 80 <= len(rows) < n_straight
    assert _dcd_frames(tmp_path / "cut") == len(rows)
    assert (tmp_path / "cut" / "checkpoint.json").exists()
    (tmp_path / "cut" / "analysis.csv").write_text("frame\n0\n")   # analyze of the frames so far

    resumed = _cli("dry", "--resume", "cut", "--quiet", "--json", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    fin2 = json.loads(resumed.stdout)
    assert fin2["status"] == "completed"
    assert fin2["second_moment"] == pytest.approx(m_straight, rel=1e-6)
    assert len(_rows(frames)) == n_straight == _dcd_frames(tmp_path / "cut")
    assert not (tmp_path / "cut" / "checkpoint.json").exists()
    assert not (tmp_path / "cut" / "analysis.csv").exists()   # it described fewer frames


def test_a_run_killed_without_warning_resumes_from_its_last_checkpoint(tmp_path):
    """A run writes a checkpoint and final.json (status "running") every CHECKPOINT_EVERY_S
    (here shortened): killed by SIGKILL, it resumes from the last one and ends as a straight
    run does, also from checkpoint.json's positions when a file it records is damaged; while
    it still runs, --resume refuses it. Writing checkpoints does not change the trajectory
    (N = 4 with and without them: the same M to the last digit)."""
    from omm_colloid import protocol
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.system import Colloids
    straight = dry(Colloids.uniform(4, 90.0), DryingSettings(seed=4))
    try:
        protocol.CHECKPOINT_EVERY_S = 0.01   # dozens of checkpoints in the run
        every = dry(Colloids.uniform(4, 90.0), DryingSettings(seed=4), out_dir=str(tmp_path / "e"))
    finally:
        protocol.CHECKPOINT_EVERY_S = 300.0
    assert every.second_moment == straight.second_moment
    assert len(every.frames) == len(straight.frames)
    args = ["dry", "-n", "9", "--seed", "4", "--quiet"]
    code = ("import sys; from omm_colloid import protocol; from omm_colloid.cli import main\n"
            "protocol.CHECKPOINT_EVERY_S = float(sys.argv[1]); sys.exit(main(sys.argv[2:]))\n")
    p = subprocess.Popen([sys.executable, "-c", code, "0.2", *args, "--dv", "0.004",
                          "--out", "cut"], cwd=tmp_path, stderr=subprocess.PIPE, text=True)
    fin = tmp_path / "cut" / "final.json"
    t0 = time.time()
    while time.time() - t0 < 120 and not (fin.exists() and json.loads(fin.read_text())[
            "n_frames"] > 200):
        time.sleep(0.05)
    early = _cli("dry", "--resume", "cut", "--quiet", cwd=tmp_path)
    assert early.returncode == 2 and "is still running (pid" in early.stderr, early.stderr
    p.kill()
    p.wait(timeout=60)
    ck = json.loads(fin.read_text())
    assert ck["status"] == "running" and ck["running"]["pid"] == p.pid
    assert (tmp_path / "cut" / "checkpoint.json").exists()
    assert len(_rows(tmp_path / "cut" / "frames.csv")) >= ck["n_frames"] > 200
    chk = tmp_path / "cut" / "checkpoint.chk"     # as if killed while writing it: not used
    chk.write_bytes(chk.read_bytes()[:100])
    resumed = _cli("dry", "--resume", "cut", "--quiet", "--json", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    cut = _cli(*args, "--dv", "0.004", "--out", "cut-straight", "--json", cwd=tmp_path)
    assert json.loads(resumed.stdout)["status"] == "completed"
    assert json.loads(resumed.stdout)["second_moment"] == pytest.approx(
        json.loads(cut.stdout)["second_moment"], rel=1e-6)
    assert len(_rows(tmp_path / "cut" / "frames.csv")) == _dcd_frames(tmp_path / "cut") == \
        len(_rows(tmp_path / "cut-straight" / "frames.csv"))
    assert not (tmp_path / "cut" / "checkpoint.json").exists()


def test_a_run_records_itself_as_running_from_its_start(tmp_path):
    """A run replaces an earlier run's final.json at once with its own (status "running",
    0 frames): while it goes on, analyze reads its frames (no false "truncated"), --resume
    refuses it; killed before its first checkpoint, --resume says so in one line."""
    assert _cli("dry", "-n", "4", "--out", "o", "--quiet", cwd=tmp_path).returncode == 0
    p = subprocess.Popen([sys.executable, "-m", "omm_colloid.cli", "dry", "-n", "9", "--dv",
                          "0.002", "--out", "o", "--overwrite", "--quiet"], cwd=tmp_path,
                         stderr=subprocess.PIPE, text=True)
    frames = tmp_path / "o" / "frames.csv"

    def new_run_going():     # (--overwrite removes the first run's files one by one)
        try:
            return (len(frames.read_text().splitlines()) > 50 and json.loads(
                (tmp_path / "o" / "final.json").read_text())["n_particles"] == 9)
        except FileNotFoundError:
            return False
    t0 = time.time()
    while time.time() - t0 < 60 and not new_run_going():
        time.sleep(0.05)
    fin = json.loads((tmp_path / "o" / "final.json").read_text())
    assert fin["status"] == "running" and fin["running"]["pid"] == p.pid
    assert _cli("analyze", "o", cwd=tmp_path).returncode == 0
    r = _cli("dry", "--resume", "o", cwd=tmp_path)
    assert r.returncode == 2 and "is still running" in r.stderr
    p.kill()
    p.wait(timeout=60)
    r = _cli("dry", "--resume", "o", cwd=tmp_path)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "before its first checkpoint" in lines[0]


def test_a_drying_called_while_an_exception_is_handled_completes():
    """``dry()`` inside an ``except`` block: the caller's exception is not the run's, the
    run completes (its stability checked), not "interrupted"."""
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.system import Colloids
    try:
        raise ValueError("the caller's")
    except ValueError:
        r = dry(Colloids.uniform(3, 90.0), DryingSettings())
    assert r.status == "completed" and r.stability is not None and not r.message


def test_a_pool_parent_takes_a_repeated_signal_as_one(monkeypatch):
    """InterruptOnce (the parents of job pools and sweeps): a signal's second copy within the
    grace is dropped, the same signal later raises again."""
    from omm_colloid import signals
    monkeypatch.setattr(signals, "REPEAT_GRACE_S", 0.2)
    h = signals.InterruptOnce()
    with pytest.raises(KeyboardInterrupt) as e:
        h(signal.SIGTERM, None)
    assert e.value.args == (signal.SIGTERM,)
    h(signal.SIGTERM, None)                 # the copy: nothing
    time.sleep(0.3)
    with pytest.raises(KeyboardInterrupt):
        h(signal.SIGTERM, None)



def test_the_repeat_grace_rule_is_one_stop_request(monkeypatch):
    """StopRequest, the rule InterruptOnce, deferred_signals and the drying's handler share:
    the first signal is the request; it again within the grace, or a signal of the other
    kind, is not pressed again; the same signal after the grace is."""
    from omm_colloid import signals
    monkeypatch.setattr(signals, "REPEAT_GRACE_S", 0.2)
    request = signals.StopRequest()
    assert request.signum is None
    assert not request.note(signal.SIGINT) and request.signum == signal.SIGINT
    assert not request.note(signal.SIGINT)        # the copy
    time.sleep(0.3)
    assert not request.note(signal.SIGTERM)       # the other kind: never
    assert request.note(signal.SIGINT) and request.signum == signal.SIGINT
    assert signals.StopRequest(signal.SIGTERM).signum == signal.SIGTERM

def test_a_resumed_run_killed_hard_resumes_again_from_its_checkpoint(tmp_path):
    """A resumed run killed without a checkpoint of its own (SIGKILL) has appended frames after
    the checkpoint it started from; resuming again drops them (DCD and frames.csv) and ends
    as the straight run does."""
    args = ["dry", "-n", "9", "--seed", "4", "--quiet"]
    straight = _cli(*args, "--out", "straight", "--json", cwd=tmp_path)
    m_straight = json.loads(straight.stdout)["second_moment"]
    n_straight = len(_rows(tmp_path / "straight" / "frames.csv"))
    frames = tmp_path / "cut" / "frames.csv"

    def start_and_stop(cmd, sig, beyond):
        p = subprocess.Popen([sys.executable, "-m", "omm_colloid.cli", *cmd], cwd=tmp_path,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        t0 = time.time()
        while time.time() - t0 < 120:
            if frames.exists() and len(frames.read_text().splitlines()) > beyond:
                break
            time.sleep(0.01)
        p.send_signal(sig)
        p.communicate(timeout=120)

    start_and_stop([*args, "--out", "cut"], signal.SIGINT, 60)
    n_ck = len(_rows(frames))
    start_and_stop(["dry", "--resume", "cut", "--quiet"], signal.SIGKILL, n_ck + 20)
    assert len(_rows(frames)) > n_ck and _dcd_frames(tmp_path / "cut") > n_ck
    resumed = _cli("dry", "--resume", "cut", "--quiet", "--json", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert json.loads(resumed.stdout)["second_moment"] == pytest.approx(m_straight, rel=1e-6)
    assert len(_rows(frames)) == n_straight == _dcd_frames(tmp_path / "cut")
    assert [r["frame"] for r in _rows(frames)] == [str(i) for i in range(n_straight)]


def test_resume_refuses_a_completed_or_missing_run(tmp_path):
    p = _cli("dry", "--resume", "nowhere", cwd=tmp_path)
    assert p.returncode == 2 and "--resume: nowhere: no such folder" in p.stderr.splitlines()[-1]
    (tmp_path / "a-file").write_text("x")   # (both had been "holds no readable final.json")
    p = _cli("dry", "--resume", "a-file", cwd=tmp_path)
    assert p.returncode == 2 and "--resume: a-file: not a folder" in p.stderr.splitlines()[-1]
    (tmp_path / "empty").mkdir()
    p = _cli("dry", "--resume", "empty", cwd=tmp_path)
    assert p.returncode == 2 and "empty holds no readable final.json" in p.stderr
    assert _cli("dry", "-n", "3", "--out", "done", "--quiet", cwd=tmp_path).returncode == 0
    p = _cli("dry", "--resume", "done", cwd=tmp_path)
    assert p.returncode == 2 and "not an interrupted run" in p.stderr


def test_a_volume_step_too_small_to_end_within_max_steps_is_said_up_front(tmp_path, capsys):
    """A drying with dv 0.01 and max_steps 300: the end test needs the volume to fall 100-fold
    after V_c, at least ceil(ln 100 / -ln 0.99) = 459 steps, so the run is bound to stop at
    the cap; a note says so before the first step (it was said only at the end), as for
    ``dry --dv 1e-4`` (46050 > 20000); with max_steps 600, a note at V_c (step 355), from
    which 459 steps overrun the cap (the review), and the run is "failed": the end test has
    not fired, so its last packing is no final cluster (it had been "completed"). The notes
    come for a run kept in a folder or shown with a progress bar, --quiet too. The defaults:
    no note; a stop at V_c: no bound."""
    import math
    from omm_colloid.protocol import DryingSettings, steps_to_end
    from omm_colloid.schedules import Adaptive, ConstantRate, Geometric
    s = DryingSettings()
    assert steps_to_end(Geometric(0.01), 100.0, s) == 459 == math.ceil(
        math.log(100) / -math.log(0.99))
    assert steps_to_end(Geometric(0.01), 1e4, s) == steps_to_end(Geometric(0.01), 1e3, s)
    # the adaptive schedule steps by dv below V_c (dv_max where it grows there): the same
    # bound (it had been none, and its runs had no note; helper-37)
    assert steps_to_end(Adaptive(0.01), 100.0, s) == 459
    assert steps_to_end(Adaptive(0.01, 0.1, grow_below_critical=True), 100.0, s) == 44
    assert steps_to_end(ConstantRate(0.01), 100.0, s) is None   # (steps not known)
    assert steps_to_end(Geometric(0.01), 100.0, DryingSettings(stop_at_critical=True)) is None
    from omm_colloid.protocol import dry
    from omm_colloid.system import Colloids
    r = dry(Colloids.uniform(4, 90.0), DryingSettings(max_steps=300), progress=True)
    note = [ln for ln in capsys.readouterr().err.splitlines() if "note:" in ln]
    assert len(note) == 1 and note[0].startswith(
        "omm-colloid: note: a volume step of 0.01 takes at least 459 steps after the critical "
        "volume before the end test can fire")
    assert "more than max_steps 300: the run will stop at the cap" in note[0]
    assert r.end_reason.startswith("max_steps reached")
    # 459 steps are fewer than the cap, but V_c comes at step 355 of 600
    r = dry(Colloids.uniform(4, 90.0), DryingSettings(max_steps=600),
            out_dir=str(tmp_path / "cap"))
    k = r.critical["frame"]
    note = [ln for ln in capsys.readouterr().err.splitlines() if "note:" in ln]
    assert note == [f"omm-colloid: note: the critical volume came at step {k}; the end test "
                    f"needs at least 459 more steps, and {600 - k} are left of max_steps: the "
                    "run will stop at the cap unless another end (liquid gone, linear law "
                    "invalid) comes first (dry --max-steps raises it)"], note
    assert k + 459 > 600 and r.end_reason == "max_steps reached before the end test"
    assert r.status == "failed" and r.stability is None   # (it had been "completed")
    assert "after the critical volume" in r.message and "not a final cluster" in r.message
    dry(Colloids.uniform(4, 90.0), DryingSettings(max_steps=600))   # kept nowhere: no note
    assert "note:" not in capsys.readouterr().err
    p = _cli("dry", "-n", "4", "--out", "d", cwd=tmp_path)
    assert p.returncode == 0 and "note:" not in p.stderr
    p = subprocess.Popen([sys.executable, "-m", "omm_colloid.cli", "dry", "-n", "4", "--dv",
                          "1e-4", "--out", "e", "--quiet"], cwd=tmp_path,
                         stderr=subprocess.PIPE, text=True)   # (--quiet had hidden it)
    first = p.stderr.readline()   # then stopped: the run would take its 20000 steps
    p.terminate()
    p.communicate()
    assert "a volume step of 0.0001 takes at least 46050 steps" in first


def test_the_step_cap_is_an_option_and_a_config_key(tmp_path):
    """``dry --max-steps K`` (and ``max_steps`` in a --config): the cap on volume steps, which
    a small --dv needs raised (the notes name it); it had been the API's alone. 0 and 2.5 are
    refused in one line; a run that reaches it before V_c is "failed", exit 1."""
    p = _cli("dry", "-n", "4", "--max-steps", "50", "--out", "o", "--quiet", cwd=tmp_path)
    fin = json.loads((tmp_path / "o" / "final.json").read_text())
    assert p.returncode == 1 and fin["status"] == "failed" and fin["n_frames"] == 51
    assert fin["parameters"]["max_steps"] == 50 and "dry --max-steps raises it" in p.stderr
    (tmp_path / "cap.toml").write_text("n = 4\nmax_steps = 40\n")
    p = _cli("dry", "--config", "cap.toml", "--out", "c", "--quiet", cwd=tmp_path)
    assert json.loads((tmp_path / "c" / "final.json").read_text())["n_frames"] == 41
    for bad, needle in (("0", "--max-steps: must be at least 1, got 0"),
                        ("2.5", "--max-steps: not an integer: '2.5'")):
        p = _cli("dry", "-n", "4", "--max-steps", bad, "--out", "x", cwd=tmp_path)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and needle in lines[0], p.stderr
    assert not (tmp_path / "x").exists()


def _dcd_positions(out):
    import MDAnalysis as mda
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u = mda.Universe(os.path.join(out, "topology.pdb"), os.path.join(out, "trajectory.dcd"))
        return np.array([ts.positions.copy() for ts in u.trajectory])


def test_a_run_stopped_at_its_step_cap_goes_on_with_a_larger_one(tmp_path, monkeypatch,
                                                                   capsys):
    """``dry -n 6 --max-steps 400 --out o`` stops at the cap after V_c ("failed") with its
    checkpoint kept (it had been removed, and nothing could go on from the 401 frames):
    the same command again says the run already stopped there, in one line, exit 2, the
    folder as it was (so do --resume o alone, --resume o with a cap not above 400, and the
    command with another seed, naming it); with a larger --max-steps (here the default) it
    goes on from the frames there, to the straight run's frames, trajectory and final
    packing; --resume DIR --max-steps K does the same for a run stopped at a smaller cap."""
    from omm_colloid.cli import main
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "o"
    cmd = ["dry", "-n", "6", "--out", "o", "--quiet"]
    assert main(cmd + ["--max-steps", "400"]) == 1
    fin = json.loads((out / "final.json").read_text())
    assert fin["end_reason"] == "max_steps reached before the end test"
    assert (out / "checkpoint.json").exists() and "its checkpoint is kept" in capsys.readouterr().err
    before = {f.name: f.read_bytes() for f in out.iterdir()}
    for args, needle in (
            (cmd + ["--max-steps", "400"], "--out o: the run there already stopped at its cap "
             "of 400 volume steps (--max-steps 400) after 401 frames: the same command with a "
             "larger --max-steps continues it, --overwrite starts it again"),
            (cmd + ["--max-steps", "500", "--seed", "1"],
             "the run there, stopped at its step cap, is another (it was dried with "
             "settings.seed = 0, not 1)"),
            (["dry", "--resume", "o"], "--resume o --max-steps K with K above 400 continues"),
            (["dry", "--resume", "o", "--max-steps", "400"], "give more than 400"),
            (["dry", "--resume", "o", "--max-steps", "0"], "--max-steps: must be at least 1")):
        with pytest.raises(SystemExit) as e:
            main(args)
        lines = capsys.readouterr().err.strip().splitlines()
        assert e.value.code == 2 and len(lines) == 1 and needle in lines[0], lines
        assert {f.name: f.read_bytes() for f in out.iterdir()} == before
    assert main(cmd) == 0   # the default cap, 20000
    assert ("the run in o stopped at its cap of 400 volume steps after 401 frames"
            in capsys.readouterr().err)
    assert main(["dry", "-n", "6", "--out", "straight", "--quiet"]) == 0
    went_on = json.loads((out / "final.json").read_text())
    straight = json.loads((tmp_path / "straight" / "final.json").read_text())
    for key in ("status", "end_reason", "positions", "critical", "stability", "n_frames",
                "parameters"):
        assert went_on[key] == straight[key], key
    assert went_on["status"] == "completed" and not (out / "checkpoint.json").exists()
    assert (out / "frames.csv").read_text() == (tmp_path / "straight" / "frames.csv").read_text()
    assert np.array_equal(_dcd_positions(out), _dcd_positions(tmp_path / "straight"))
    # --resume DIR --max-steps K: the same, in two parts
    assert main(["dry", "-n", "6", "--out", "r", "--quiet", "--max-steps", "50"]) == 1
    assert main(["dry", "--resume", "r", "--max-steps", "20000", "--quiet"]) == 0
    assert (tmp_path / "r" / "frames.csv").read_text() == \
        (tmp_path / "straight" / "frames.csv").read_text()


def test_a_run_stopped_at_its_cap_names_another_run_before_its_cap(tmp_path, monkeypatch,
                                                                    capsys):
    """``dry`` into a folder holding a run stopped at its cap of 20: another run there (seed
    1, 5 spheres) given the same cap is named as another (it had been told "already stopped
    at its cap ... the same command with a larger --max-steps continues it", which then
    refused it as another run); a smaller cap says it is below the run's. One line, exit 2,
    nothing in the folder changed."""
    from omm_colloid.cli import main
    monkeypatch.chdir(tmp_path)
    cmd = ["dry", "--out", "o", "--quiet", "--max-steps"]
    assert main(cmd + ["20", "-n", "4"]) == 1
    out = tmp_path / "o"
    capsys.readouterr()
    before = {f.name: f.read_bytes() for f in out.iterdir()}
    for args, needle in (
            (["20", "-n", "4", "--seed", "1"],
             "is another (it was dried with settings.seed = 0, not 1)"),
            (["20", "-n", "5"], "is another (it was dried with 4 spheres, not 5)"),
            (["10", "-n", "4", "--seed", "1"], "is another (it was dried with settings.seed"),
            (["10", "-n", "4"], "already stopped at its cap of 20 volume steps (--max-steps "
             "20) after 21 frames, and --max-steps 10 is below it: the same command with a "
             "larger --max-steps continues it")):
        with pytest.raises(SystemExit) as e:
            main(cmd + args)
        lines = capsys.readouterr().err.strip().splitlines()
        assert e.value.code == 2 and len(lines) == 1 and needle in lines[0], lines
        assert {f.name: f.read_bytes() for f in out.iterdir()} == before


def test_other_run_with_same_options_compares_every_engine_option():
    """protocol.other_run: ``same_options`` (the command line continuing a run stopped at its
    cap, given the whole command) refuses an engine option the record does not list, which
    resume_mismatch passes over (``dry --resume`` adds the Evolver's used options); the cap
    is left out of both."""
    from dataclasses import asdict
    from omm_colloid.protocol import DryingSettings, other_run
    from omm_colloid.system import Colloids
    col = Colloids.uniform(3, 90.0)
    was = DryingSettings(engine="evolver", max_steps=2)
    fin = {"radii": list(col.radii), "contact_angles_deg": list(col.contact_angles_deg),
           "parameters": json.loads(json.dumps(asdict(was)))}
    more = DryingSettings(engine="evolver", max_steps=4, engine_options={"steric_shell": 0.05})
    assert other_run(fin, col, more) is None
    assert other_run(fin, col, more, same_options=True) == (
        "it was dried with settings.engine_options = {}, not {'steric_shell': 0.05}")
    assert other_run(fin, col, DryingSettings(engine="evolver", max_steps=4),
                     same_options=True) is None


def test_the_same_command_after_a_stop_names_resume(tmp_path, monkeypatch, capsys):
    """``dry --out DIR`` again on a folder holding an interrupted run is refused as before
    (one line, exit 2, nothing changed), the line now saying that ``dry --resume DIR``
    continues it; a folder holding a completed run gets the plain line."""
    from omm_colloid.cli import main
    out = _interrupted_n4(tmp_path / "cut")
    before = {f.name: f.read_bytes() for f in out.iterdir()}
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        main(["dry", "-n", "4", "--out", "cut"])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1
    assert ("folder exists and is not empty (use --overwrite); it holds an interrupted run, "
            "which omm-colloid dry --resume cut continues") in err[0]
    assert {f.name: f.read_bytes() for f in out.iterdir()} == before
    assert main(["dry", "-n", "3", "--out", "done", "--quiet"]) == 0
    with pytest.raises(SystemExit) as e:
        main(["dry", "-n", "3", "--out", "done"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and "folder exists and is not empty" in err and "--resume" not in err


def test_the_commands_the_lines_name_are_quoted_for_the_shell(tmp_path, monkeypatch, capsys):
    """A folder whose name has a space: each line that names a command to go on with
    (interrupted, the same command again, stopped at the cap) quotes it, so that the command
    pasted into a shell works; it had read ``omm-colloid dry --resume my run``."""
    from omm_colloid.cli import main
    from omm_colloid.protocol import dry
    _interrupted_n4(tmp_path / "my run")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        main(["dry", "-n", "4", "--out", "my run"])
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and "omm-colloid dry --resume 'my run' continues" in line, line
    calls = [0]

    def stop():
        calls[0] += 1
        return calls[0] > 3
    monkeypatch.setattr("omm_colloid.protocol.dry", lambda *a, **k: dry(
        *a, **k, should_stop=stop))
    assert main(["dry", "--resume", "my run", "--quiet"]) == 130
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.endswith("continue with: omm-colloid dry --resume 'my run'"), line
    monkeypatch.undo()
    monkeypatch.chdir(tmp_path)
    assert main(["dry", "-n", "3", "--out", "my cap", "--max-steps", "5", "--quiet"]) == 1
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert "(or omm-colloid dry --resume 'my cap' --max-steps K)" in line, line
    with pytest.raises(SystemExit) as e:
        main(["dry", "--resume", "my cap"])
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and "--resume 'my cap' --max-steps K with K above 5" in line, line


def test_a_stop_as_a_capped_run_begins_to_go_on_names_a_larger_cap(tmp_path, monkeypatch,
                                                                     capsys):
    """A run stopped at its cap, whose continuation (its command with a larger --max-steps,
    or ``--resume DIR --max-steps K``) is stopped by Ctrl-C before its first step (the
    engine being built): the line names what continues it, the same command again or
    ``--resume DIR --max-steps K``; it had said ``continue with: omm-colloid dry --resume
    DIR``, which is refused at the cap. That command then goes on as a straight run."""
    from omm_colloid import protocol
    from omm_colloid.cli import main
    monkeypatch.chdir(tmp_path)
    assert main(["dry", "-n", "4", "--out", "cap", "--max-steps", "20", "--quiet"]) == 1
    before = {f.name: f.read_bytes() for f in (tmp_path / "cap").iterdir()}
    capsys.readouterr()

    def stopped(*args, **kwargs):
        raise KeyboardInterrupt(signal.SIGINT)
    with monkeypatch.context() as m:
        m.setattr(protocol, "make_backend", stopped)
        for argv in (["dry", "-n", "4", "--out", "cap", "--max-steps", "40", "--quiet"],
                     ["dry", "--resume", "cap", "--max-steps", "40", "--quiet"]):
            assert main(argv) == 130
            line = capsys.readouterr().err.strip().splitlines()[-1]
            assert line.endswith("the run there still stops at its cap of 20 volume steps: "
                                 "the same command again, or omm-colloid dry --resume cap "
                                 "--max-steps K with K above 20, continues it"), line
            assert {f.name: f.read_bytes() for f in (tmp_path / "cap").iterdir()} == before
    assert main(["dry", "--resume", "cap", "--max-steps", "20000", "--quiet"]) == 0
    assert main(["dry", "-n", "4", "--out", "straight", "--quiet"]) == 0
    assert _rows(tmp_path / "cap" / "frames.csv") == _rows(tmp_path / "straight" / "frames.csv")


def test_a_resumed_run_on_the_cpu_platform_repeats_the_uninterrupted_one(tmp_path):
    """N = 210 runs on the CPU platform (auto above 200), whose forces depend on the
    Context's history (neighbour list, atom order): its Context is rebuilt at each volume
    step (``OpenMMBackend.RENEW_CONTEXT``), so a run continued from its checkpoint in a fresh
    Context gives the uninterrupted run's frames to the last digit. Without it (measured on
    this machine, session 42) the two parted at the first frames after the checkpoint."""
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.system import Colloids
    col = Colloids.uniform(210, 90.0)
    straight = dry(col, DryingSettings(max_steps=70), out_dir=str(tmp_path / "a"),
                   progress=False)
    assert straight.openmm["platform"] == "CPU"
    dry(col, DryingSettings(max_steps=60), out_dir=str(tmp_path / "b"), progress=False)
    resumed = dry(col, DryingSettings(max_steps=70), out_dir=str(tmp_path / "b"),
                  progress=False, resume=True)
    assert len(resumed.frames) == 71 and resumed.frames == straight.frames
    assert (tmp_path / "a" / "frames.csv").read_bytes() == (
        tmp_path / "b" / "frames.csv").read_bytes()
    assert straight.positions.tobytes() == resumed.positions.tobytes()


def test_a_resumed_run_may_raise_its_cap_but_not_lower_it(tmp_path):
    """``dry(resume=True)``: settings.max_steps above the run's recorded cap goes on (the same
    steps as a run with that cap from the start), one below it is refused in one line with
    nothing in the folder changed, and a run stopped at its cap needs a larger one."""
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.system import Colloids
    col = Colloids.uniform(4, 90.0)
    out = _interrupted_n4(tmp_path / "cut")    # (max_steps 20000, 31 frames)
    before = {f.name: f.read_bytes() for f in out.iterdir()}
    with pytest.raises(ValueError, match="a resumed run may raise its cap, not lower it to 100"):
        dry(col, DryingSettings(seed=0, max_steps=100), out_dir=str(out), resume=True)
    assert {f.name: f.read_bytes() for f in out.iterdir()} == before
    r = dry(col, DryingSettings(seed=0, max_steps=20001), out_dir=str(out), resume=True)
    assert r.status == "completed"
    capped = tmp_path / "capped"
    r = dry(col, DryingSettings(seed=0, max_steps=40), out_dir=str(capped))
    assert r.status == "failed" and (capped / "checkpoint.json").exists()
    with pytest.raises(ValueError, match="stopped at its cap of 40 volume steps"):
        dry(col, DryingSettings(seed=0, max_steps=40), out_dir=str(capped), resume=True)
    r = dry(col, DryingSettings(seed=0, max_steps=60), out_dir=str(capped), resume=True)
    assert len(r.frames) == 61 and r.settings.max_steps == 60
    assert json.loads((capped / "final.json").read_text())["parameters"]["max_steps"] == 60


def test_resume_with_its_own_cap_says_that_resume_alone_goes_on(tmp_path, capsys):
    """dry --resume DIR --max-steps K with K the cap of an interrupted run (not one stopped
    at it) is refused, the line saying that --resume DIR alone goes on; a capped run's line
    does not offer that (it needs a larger cap)."""
    from omm_colloid.cli import main
    out = _interrupted_n4(tmp_path / "cut")    # (max_steps 20000)
    before = {f.name: f.read_bytes() for f in out.iterdir()}
    with pytest.raises(SystemExit) as e:
        main(["dry", "--resume", str(out), "--max-steps", "20000"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(lines) == 1, lines
    assert (f"give more than 20000, or leave it out: --resume {out} goes on with its own cap"
            in lines[0]), lines
    assert {f.name: f.read_bytes() for f in out.iterdir()} == before


def _relative_steps(run):
    with open(run / "frames.csv") as fh:
        v = np.array([float(row["volume"]) for row in csv.DictReader(fh)])
    return 1.0 - v[1:] / v[:-1]


def test_the_adaptive_schedule_is_an_option_and_a_config_key(tmp_path):
    """``dry --adaptive [--dv-max X]`` (and ``adaptive``, ``dv_max`` in a --config): the
    schedule that takes steps larger than --dv above the critical volume, up to --dv-max; it
    had been the API's alone. Without it every step is --dv. --dv-max without --adaptive,
    below --dv, or a config's adaptive = "yes" are refused in one line."""
    p = _cli("dry", "-n", "5", "--adaptive", "--dv-max", "0.05", "--out", "a", "--quiet",
             cwd=tmp_path)
    fin = json.loads((tmp_path / "a" / "final.json").read_text())
    assert p.returncode == 0 and fin["status"] == "completed", p.stderr
    assert fin["parameters"]["adaptive"] is True and fin["parameters"]["dv_max"] == 0.05
    steps = _relative_steps(tmp_path / "a")
    assert steps.max() > 0.02 and steps.max() <= 0.05 + 1e-9 and steps.min() >= 0.01 - 1e-9
    (tmp_path / "ad.toml").write_text("n = 5\nadaptive = true\ndv_max = 0.03\n")
    p = _cli("dry", "--config", "ad.toml", "--out", "c", "--quiet", cwd=tmp_path)
    assert p.returncode == 0 and 0.02 < _relative_steps(tmp_path / "c").max() <= 0.03 + 1e-9
    p = _cli("dry", "-n", "5", "--out", "g", "--quiet", cwd=tmp_path)
    assert np.allclose(_relative_steps(tmp_path / "g"), 0.01)
    p = _cli("dry", "-n", "4", "--adaptive", "--max-steps", "300", "--out", "m", "--quiet",
             cwd=tmp_path)   # the step cap's note (there had been none; helper-37)
    assert p.returncode == 1 and "takes at least 459 steps after the critical" in p.stderr
    (tmp_path / "yes.toml").write_text('adaptive = "yes"\n')
    (tmp_path / "max.toml").write_text('dv_max = 0.05\n')
    for args, needle in ((["--dv-max", "0.05"], "--dv-max: 0.05 is given, but only the "
                          "adaptive schedule (--adaptive) takes larger steps"),
                         # the default's value given is refused too (the review)
                         (["--dv-max", "0.1"], "--dv-max: 0.1 is given, but only the adaptive"),
                         (["--config", "max.toml"], "--dv-max (in max.toml): 0.05 is given"),
                         (["--adaptive", "--dv-max", "0.001"], "--dv-max: 0.001 is below --dv"),
                         (["--config", "yes.toml"],
                          "--adaptive (in yes.toml): need True or False, got 'yes'")):
        p = _cli("dry", "-n", "4", *args, "--out", "x", cwd=tmp_path)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1 and needle in lines[0], p.stderr
    assert not (tmp_path / "x").exists()


def test_the_adaptive_schedule_keeps_an_engine_s_largest_step():
    """An engine's largest volume step (the Evolver's 1 %) caps the adaptive schedule's large
    steps too; they had gone up to dv_max (0.1)."""
    from omm_colloid.protocol import DryingSettings, default_schedule
    s = default_schedule(DryingSettings(adaptive=True, dv=0.02), max_dv=0.01)
    assert s.dv == 0.01 and s.dv_max == 0.01
    s = default_schedule(DryingSettings(adaptive=True))
    assert s.dv == 0.01 and s.dv_max == 0.1


def test_resume_of_a_damaged_checkpoint_is_bad_input(tmp_path):
    """``dry --resume DIR`` whose checkpoint.json is damaged: exit 2 and the command line's
    one-line error, as for every other bad input (it had been exit 1, in another form, the
    review); the folder is left as it was."""
    out = _interrupted_n4(tmp_path / "cut")
    (out / "checkpoint.json").write_text("{")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    p = _cli("dry", "--resume", "cut", cwd=tmp_path)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert lines[0].startswith("omm-colloid dry: error: --resume: cut: cannot resume: "
                               "checkpoint.json or frames.csv is damaged")
    assert "--overwrite starts the run again" in lines[0]
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a_resume_writes_a_missing_topology_again(tmp_path):
    """``dry --resume DIR`` whose topology.pdb was deleted writes it again (the run's spheres,
    their radii and contact angles in the B-factor and occupancy columns, at its first
    frame), as the run had: the trajectory opens in MDAnalysis with every frame. It had
    stayed missing, the DCD unreadable by MDAnalysis, mdtraj and VMD."""
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.system import Colloids
    calls = [0]

    def stop():
        calls[0] += 1
        return calls[0] > 30
    col = Colloids((1.0, 1.2, 0.9, 1.1), (90.0, 100.0, 80.0, 90.0))
    assert dry(col, DryingSettings(seed=0), out_dir=str(tmp_path / "cut"),
               should_stop=stop).status == "interrupted"
    top = tmp_path / "cut" / "topology.pdb"
    was = [line for line in top.read_text().splitlines() if not line.startswith("REMARK")]
    top.unlink()
    p = _cli("dry", "--resume", "cut", "--quiet", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert f"note: {os.path.join('cut', 'topology.pdb')} was missing: written again" in p.stderr
    assert [line for line in top.read_text().splitlines()
            if not line.startswith("REMARK")] == was
    assert _dcd_frames(tmp_path / "cut") == len(_rows(tmp_path / "cut" / "frames.csv")) > 30


@pytest.mark.parametrize("name,advice", [
    ("frames.csv", "; the frames are readable (analyze), and --overwrite starts the run again"),
    ("trajectory.dcd", "; --overwrite starts the run again")])
def test_resume_names_the_missing_file(tmp_path, name, advice):
    """``dry --resume DIR`` without frames.csv or trajectory.dcd: exit 2 and one line naming
    the missing file, every other file left as it was; without frames.csv it had been exit 1,
    "cannot go on: No such file or directory" (and a sweep recorded the run as failed instead
    of drying it again); a missing DCD had been "damaged", and "readable (analyze)"."""
    out = _interrupted_n4(tmp_path / "cut")
    (out / name).unlink()
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    p = _cli("dry", "--resume", "cut", cwd=tmp_path)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert lines[0].startswith(f"omm-colloid dry: error: --resume: cut: cannot resume: {name} "
                               f"is missing{advice} ("), lines[0]
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_resume_refuses_the_options_it_would_ignore(tmp_path, capsys):
    """``dry --resume DIR -n 9 --dv 0.02``: the run goes on with its own settings, so the
    options given beside --resume are refused, named in one line (they had been ignored
    without a word); the folder is left as it was; --resume DIR --quiet resumes it."""
    from omm_colloid.cli import main
    out = _interrupted_n4(tmp_path / "cut")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    for extra, named in ((["-n", "9", "--dv", "0.02"], "-n, --dv"),
                         (["--engine-option", "p=3000"], "--engine-option"),
                         (["--out", "elsewhere", "--overwrite"], "--out, --overwrite")):
        with pytest.raises(SystemExit) as e:
            main(["dry", "--resume", str(out), *extra, "--quiet"])
        err = capsys.readouterr().err.strip().splitlines()
        assert e.value.code == 2 and len(err) == 1, err
        assert f"--resume: {named} given: a resumed run goes on with its own settings" in err[0]
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert main(["dry", "--resume", str(out), "--quiet"]) == 0


@pytest.mark.parametrize("args", [["dry", "-n", "3", "--out", "o"],
                                  ["rigidity", "-n", "4", "--source", "simulated"],
                                  ["critical", "-n", "4"]])
def test_negative_seed_is_refused_in_one_line(tmp_path, args):
    p = _cli(*args, "--seed", "-1", cwd=tmp_path)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and "--seed" in lines[0], p.stderr
    assert os.listdir(tmp_path) == []


def test_config_file_and_override(tmp_path):
    (tmp_path / "run.toml").write_text('n = 4\nseed = 2\ncontact-angle = 120\ndv = 0.02\n')
    p = _cli("dry", "--config", "run.toml", "--seed", "5", "--out", "o", "--quiet", "--json",
             cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    fin = json.loads(p.stdout)
    assert fin["n_particles"] == 4 and fin["contact_angles_deg"] == [120.0] * 4
    assert fin["parameters"]["seed"] == 5 and fin["parameters"]["dv"] == 0.02
    assert fin["config"]["n"] == 4 and fin["config"]["seed"] == 5


@pytest.mark.parametrize("text,needle", [("n = [", "not valid TOML"), ("colour = 3", "unknown option"),
                                          ("n = 4\ncontact-angles = [90, 90]",
                                           "--contact-angles (in bad.toml): expected 4 values"),
                                          ("dv = 5", "--dv (in bad.toml): must lie in"),
                                          ("n = 1", "-n (in bad.toml): need at least 2"),
                                          ("[repulsion]\neps = -1", "repulsion.eps"),
                                          ("[repulsion]\ncut = 0.9", "repulsion.cut: must be above 1, got 0.9"),
                                          ("contact-angle = 90\ncontact-angles = [90, 90, 90]",
                                           "not both"),
                                          ('engine = "evolver"\n[engine_options]\nsteric_shell = -1',
                                           "--config [engine_options]: Evolver option steric_shell"),
                                          # (lists had been joined: [4] read as 4, a folder "a,b")
                                          ("n = [4]", "--config: n takes one value, not a list: [4]"),
                                          ('out = ["a", "b"]',
                                           "--config: out takes one value, not a list: ['a', 'b']")])
def test_bad_config(tmp_path, text, needle):
    (tmp_path / "bad.toml").write_text(text)
    p = _cli("dry", "--config", "bad.toml", "--out", "o", cwd=tmp_path)
    assert p.returncode == 2 and needle in p.stderr.splitlines()[-1]
    assert not (tmp_path / "o").exists()
    p = _cli("dry", "--config", "missing.toml", "--out", "o", cwd=tmp_path)
    assert p.returncode == 2 and "cannot read" in p.stderr


def test_a_config_that_is_not_utf8_and_a_damaged_final_json_are_one_line(tmp_path):
    """A config file that is not UTF-8 (TOML's encoding) and a resume whose final.json lacks
    its parameters or has radii that are not numbers: one line naming the file, exit 2; they
    had been tracebacks (UnicodeDecodeError, KeyError, ValueError)."""
    (tmp_path / "bad.toml").write_bytes(b"n = 4\n# \xff\xfe\n")
    p = _cli("dry", "--config", "bad.toml", "--out", "o", cwd=tmp_path)
    assert p.returncode == 2 and "--config: bad.toml is not valid TOML" in p.stderr, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and not (tmp_path / "o").exists()
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.system import Colloids
    calls = [0]

    def stop():
        calls[0] += 1
        return calls[0] > 30
    dry(Colloids.uniform(4, 90.0), DryingSettings(), out_dir=str(tmp_path / "r"),
        should_stop=stop)
    fin = json.loads((tmp_path / "r" / "final.json").read_text())
    for change, needle in [({"parameters": None}, "is damaged ("),
                           ({"radii": "abcd"}, "radii: not a number: 'a' (sphere 0)")]:
        (tmp_path / "r" / "final.json").write_text(json.dumps({**fin, **change}))
        p = _cli("dry", "--resume", "r", "--quiet", cwd=tmp_path)
        assert p.returncode == 2, p.stderr
        (line,) = p.stderr.strip().splitlines()
        assert f"--resume: {os.path.join('r', 'final.json')} is damaged" in line and needle in line
    # cut short beside an intact checkpoint: not "killed before its first checkpoint" (whose
    # advice, --overwrite, would discard the frames) but what is wrong
    (tmp_path / "r" / "final.json").write_text(json.dumps(fin)[:100])
    p = _cli("dry", "--resume", "r", "--quiet", cwd=tmp_path)
    (line,) = p.stderr.strip().splitlines()
    assert p.returncode == 2 and "final.json is not readable (" in line, p.stderr
    assert "it holds the run's settings, which the checkpoint does not" in line
    # compare offers --resume only where it works (here: no checkpoint)
    from omm_colloid.comparison import compare_run
    (tmp_path / "r" / "final.json").write_text(json.dumps(fin))
    assert "dry --resume DIR finishes it" in compare_run(str(tmp_path / "r"))["note"]
    os.unlink(tmp_path / "r" / "checkpoint.json")
    note = compare_run(str(tmp_path / "r"))["note"]
    assert "run interrupted: no final cluster" in note and "--resume" not in note


def test_a_config_whose_out_is_no_string_is_refused(tmp_path):
    # out = 5 had ended in a TypeError traceback from the folder check
    (tmp_path / "c.toml").write_text("n = 4\nout = 5\n")
    p = _cli("dry", "--config", "c.toml", cwd=tmp_path)
    assert p.returncode == 2 and "--config: out must be a folder name" in p.stderr.splitlines()[-1]
    assert sorted(os.listdir(tmp_path)) == ["c.toml"]
    # a NUL byte (TOML's \u0000): the line had been "error: embedded null byte", naming nothing
    (tmp_path / "c.toml").write_text('n = 4\nout = "o\\u0000b"\n')
    p = _cli("dry", "--config", "c.toml", cwd=tmp_path)
    (line,) = p.stderr.strip().splitlines()
    assert p.returncode == 2 and "--config: out 'o\\x00b' holds a NUL byte" in line, line
    assert sorted(os.listdir(tmp_path)) == ["c.toml"]


def _no_nan(token):
    raise AssertionError(f"{token} in JSON: not strict JSON")


def test_json_files_are_strict(tmp_path):
    """NaN and infinities (a run that failed before its first frame has no M) are written as
    null: strict parsers (JavaScript's JSON.parse) refuse Python's bare NaN tokens."""
    import numpy as np
    from omm_colloid.output import write_json
    write_json(str(tmp_path / "x.json"), {"m": float("nan"), "v": [np.float64("-inf"), 1.5],
                                          "a": np.array([np.nan, 2.0]), "k": np.int64(3)})
    assert json.loads((tmp_path / "x.json").read_text(), parse_constant=_no_nan) == {
        "m": None, "v": [None, 1.5], "a": [None, 2.0], "k": 3}


def test_forced_fault_keeps_frames(tmp_path):
    # an absurdly weak repulsion cannot keep the spheres apart: overlap beyond 1 % of d0
    (tmp_path / "weak.toml").write_text("n = 6\n[repulsion]\neps = 1e-6\np = 20\n")
    p = _cli("dry", "--config", "weak.toml", "--out", "o", "--quiet", cwd=tmp_path)
    assert p.returncode == 1 and "overlap" in p.stderr and "Traceback" not in p.stderr
    fin = json.loads((tmp_path / "o" / "final.json").read_text(), parse_constant=_no_nan)
    assert fin["status"] == "failed" and "volume" in fin["message"]
    rows = _rows(tmp_path / "o" / "frames.csv")
    assert len(rows) == fin["n_frames"] == _dcd_frames(tmp_path / "o") > 0
    assert float(rows[-1]["max_overlap"]) > 0.01 > float(rows[-2]["max_overlap"])


@pytest.mark.parametrize("full", ["trajectory.dcd", "frames.csv"])
def test_a_full_disk_in_a_drying_names_the_file_and_keeps_the_frames(tmp_path, monkeypatch,
                                                                      capsys, full):
    """The disk fills up at frame 50 of ``omm-colloid dry``, in the DCD or in frames.csv:
    one line naming the file it could not write (it had said only "No space left on
    device"), exit 1, final.json "interrupted" with the 50 frames written whole (it had
    counted the one that failed too, so the resume was refused), a checkpoint; with space
    freed, ``--resume`` ends in the straight run's cluster."""
    import csv
    import errno
    from omm_colloid.cli import main
    from omm_colloid.output import DCDWriter
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.system import Colloids

    def no_space():
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    if full == "trajectory.dcd":
        write = DCDWriter.write
        monkeypatch.setattr(DCDWriter, "write", lambda self, positions: (
            no_space() if self.n_frames == 50 else write(self, positions)))
    else:
        writerow = csv.DictWriter.writerow
        monkeypatch.setattr(csv.DictWriter, "writerow", lambda self, row: (
            no_space() if row.get("frame") == 50 else writerow(self, row)))
    out = tmp_path / "o"
    assert main(["dry", "-n", "5", "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].endswith(
        f": cannot go on: No space left on device ({out / full})"), err
    fin = json.loads((out / "final.json").read_text())
    assert fin["status"] == "interrupted" and (out / "checkpoint.json").exists()
    assert len(_rows(out / "frames.csv")) == fin["n_frames"] == 50
    assert _dcd_frames(out) == 50 + (full == "frames.csv")   # dropped by the resume
    monkeypatch.undo()
    assert main(["dry", "--resume", str(out), "--quiet"]) == 0
    fin = json.loads((out / "final.json").read_text())
    assert fin["second_moment"] == dry(Colloids.uniform(5, 90.0),
                                       DryingSettings(seed=0)).second_moment
    assert len(_rows(out / "frames.csv")) == fin["n_frames"] == _dcd_frames(out)


def test_closed_stdout_pipe_ends_quietly(tmp_path):
    """``omm-colloid dry ... | true``: the reader is gone before the summary is printed; the
    command ends with 141 (as Unix tools do), no traceback, and the run's files are all there."""
    out = tmp_path / "r"
    p = subprocess.Popen([sys.executable, "-m", "omm_colloid.cli", "dry", "-n", "4", "--out",
                          str(out), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         cwd=tmp_path)
    p.stdout.close()                      # no reader: the first print raises BrokenPipeError
    err = p.stderr.read().decode()
    assert p.wait() == 141, err
    assert "Traceback" not in err and "BrokenPipe" not in err
    assert json.loads((out / "final.json").read_text())["status"] == "completed"



def test_run_scripts_end_quietly_on_a_closed_pipe(tmp_path):
    """``python runs/<script>.py | head``: every run and benchmark script ends through
    ``cli.quiet_pipe``, which turns the reader's going away into exit 141 without a
    traceback (checked on a function that prints more than a pipe buffer holds). Every
    script parses with ``cli.OneLineParser``: an unknown option or a bad value (checked on
    seven of them) is one line on stderr naming it, exit 2, before any file is written."""
    import glob
    root = _ROOT
    scripts = sorted(glob.glob(os.path.join(root, "runs", "*.py"))
                     + glob.glob(os.path.join(root, "benchmarks", "*.py")))
    assert scripts
    for path in scripts:
        text = open(path).read()
        assert text.rstrip().endswith(("sys.exit(quiet_pipe(main))",
                                       "sys.exit(quiet_pipe(main, resumes=True))")), path
        assert "OneLineParser(" in text and "ArgumentParser(" not in text, path
    out = str(tmp_path / "out")
    bad = {"runs/table2.py": [["--workers", "0"], "--workers", "got 0"],
           "runs/fig5_wetting.py": [["--seeds", "-1"], "--seeds", "got -1"],
           "runs/critical_table.py": [["--ns", "5-3"], "--ns", "'5-3'"],
           "runs/saddles.py": [["--n", "7,,8"], "--n", "an empty item in '7,,8'"],
           "benchmarks/bench_drying.py": [["--steps", "0"], "--steps", "got 0"],
           # (these two had started their runs: an N = 1000 drying, one folder run twice)
           "benchmarks/fire_vs_lbfgs.py": [["--dt0", "1", "--dtmax", "0.5"], "--dtmax 0.5",
                                           "below --dt0 1"],
           "runs/evolver_speed.py": [["--settings", "joint,joint"], "--settings",
                                     "'joint' given twice"]}
    procs = []
    for script, (args, flag, value) in bad.items():
        common = (["--json", str(tmp_path / "b.json")] if "bench" in script else
                  [] if "critical" in script else ["--out", out])
        for argv, needles in ((["--bogus-option"], ["--bogus-option"]), (args, [flag, value])):
            cmd = [sys.executable, os.path.join(root, script), *common, *argv]
            procs.append((cmd, needles, subprocess.Popen(
                cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                cwd=tmp_path)))
    for cmd, needles, p in procs:
        stdout, stderr = p.communicate(timeout=60)
        lines = stderr.splitlines()
        assert p.returncode == 2 and len(lines) == 1, (cmd, stderr)
        name = os.path.basename(cmd[1])
        assert lines[0].startswith(f"{name}: error: "), (cmd, stderr)
        assert all(n in lines[0] for n in needles), (cmd, stderr)
        assert stdout == "", (cmd, stdout)
    assert not os.path.exists(out) and not os.path.exists(tmp_path / "b.json")
    code = ("import sys; from omm_colloid.cli import quiet_pipe\n"
            "def main():\n    for _ in range(1000): print('x' * 1000)\n"
            "sys.exit(quiet_pipe(main))\n")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, cwd=tmp_path)
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait() == 141, err
    assert "Traceback" not in err and "BrokenPipe" not in err

#: (script, arguments, what its one error line names): bad input each script once took to a
#: traceback or an empty output folder
SCRIPT_REFUSALS = [
    ("runs/fig5_wetting.py", ["--dv", "1e-12", "--mixtures", "8,1", "--seeds", "1",
                              "--workers", "1"], ["--dv", "[1e-09, 0.1]", "got 1e-12"]),
    ("runs/saddles.py", ["--n", "100000000"], ["--n", "2..1000000", "100000000"]),
    ("runs/engines_compare.py", ["--n", "1000001"], ["--n", "2..1000000", "1000001"]),
    ("runs/evolver_profile.py", ["--n", "100000000"], ["--n", "2..1000000", "100000000"]),
    ("runs/evolver_reduced.py", ["--n", "100000000"], ["--n", "2..1000000", "100000000"]),
    ("runs/uniqueness.py", ["--ns", "100000000", "--workers", "1"],
     ["--ns", "2..1000000", "100000000"]),
    ("runs/evolver_spring.py", ["--quiet", "--R", "1e300"], ["--R", "<= 100", "1e300"]),
    ("runs/evolver_spring.py", ["--quiet", "--line-points", "300"],
     ["--line-points", "[3, 256]", "got 300"]),
    ("runs/evolver_spring.py", ["--quiet", "--spacing", "1e-9"],
     ["--spacing", "1e-09", "5.8e+19 vertices"]),
]


@pytest.mark.parametrize("script,argv,needles", SCRIPT_REFUSALS)
def test_run_script_refuses_in_one_line(tmp_path, script, argv, needles):
    """A script given a value out of range: one line ``prog: error: ...`` naming it, exit 2,
    before any file or folder is made."""
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, os.path.join(_ROOT, script), "--out", str(out), *argv],
                       capture_output=True, text=True, cwd=tmp_path, timeout=60)
    lines = p.stderr.splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert lines[0].startswith(f"{os.path.basename(script)}: error: "), p.stderr
    assert all(n in lines[0] for n in needles), p.stderr
    assert os.listdir(tmp_path) == [], os.listdir(tmp_path)


@pytest.fixture(scope="module")
def script_runs(tmp_path_factory):
    """Short runs (5 volume steps) for the scripts that read runs: ``om4`` and ``om5``
    (OpenMM, N = 4 and 5), ``ev4`` (om4 marked an Evolver run), ``bad4`` (om4 with a cut
    final.json)."""
    import shutil
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.system import Colloids
    root = tmp_path_factory.mktemp("script_runs")
    for n in (4, 5):
        dry(Colloids.uniform(n, 90.0), DryingSettings(max_steps=5), out_dir=str(root / f"om{n}"))
    for name in ("ev4", "bad4"):
        shutil.copytree(root / "om4", root / name)
    fin = json.loads((root / "ev4" / "final.json").read_text())
    fin["parameters"]["engine"] = "evolver"
    (root / "ev4" / "final.json").write_text(json.dumps(fin))
    text = (root / "bad4" / "final.json").read_text()
    (root / "bad4" / "final.json").write_text(text[:len(text) // 2])
    return root


def _refused(cmd, cwd, needles, code=2):
    """``cmd`` ends with ``code`` and one line on stderr, ``prog: error: ...`` holding every
    one of ``needles``, nothing on stdout."""
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=60)
    lines = p.stderr.splitlines()
    assert p.returncode == code and len(lines) == 1, (cmd, p.stderr)
    assert lines[0].startswith(f"{os.path.basename(cmd[1])}: error: "), (cmd, p.stderr)
    assert all(n in lines[0] for n in needles), (cmd, p.stderr)
    assert p.stdout == "", (cmd, p.stdout)


@pytest.mark.parametrize("evolver,openmm,needles", [
    ("ev4", "bad4", ["--openmm", "final.json is not readable"]),
    ("om4", "om5", ["--evolver", "not a run of the evolver engine"]),
    ("ev4", "ev4", ["--openmm", "not a run of the openmm engine"]),
    ("ev4", "om5", ["not runs of one case", "n_particles 4 and 5"])])
def test_evolver_curve_refuses_runs_it_cannot_compare(script_runs, tmp_path, evolver, openmm,
                                                      needles):
    """runs/evolver_curve.py: a damaged run (a JSONDecodeError traceback), a run of the other
    engine or runs of different N (drawn as one case, the files written into the OpenMM run)
    are refused in one line, exit 2, no file written; two runs of one case give curve.png and
    curve.csv in the Evolver run (its documented place)."""
    script = os.path.join(_ROOT, "runs", "evolver_curve.py")
    before = {d: sorted(os.listdir(script_runs / d)) for d in (evolver, openmm)}
    _refused([sys.executable, script, "--evolver", str(script_runs / evolver), "--openmm",
              str(script_runs / openmm)], tmp_path, needles)
    assert {d: sorted(os.listdir(script_runs / d)) for d in before} == before
    if (evolver, openmm) == ("ev4", "ev4"):
        import shutil
        ev = shutil.copytree(script_runs / "ev4", tmp_path / "ev4")
        p = subprocess.run([sys.executable, script, "--evolver", str(ev), "--openmm",
                            str(script_runs / "om4")], capture_output=True, text=True,
                           timeout=120)
        assert p.returncode == 0 and (ev / "curve.png").exists(), p.stderr
        assert len(_rows(ev / "curve.csv")) == 6


@pytest.mark.parametrize("out", ["", "newdir/", "newdir/."])
def test_evolver_critical_refuses_an_out_without_a_file_name(script_runs, tmp_path, out):
    """runs/evolver_critical.py --out is a path without extension (OUT.csv, OUT.md): one
    without a file name at its end is refused in one line, exit 2, before the replay; ''
    had written hidden .csv and .md into the cwd (exit 0), newdir/ failed after the work."""
    script = os.path.join(_ROOT, "runs", "evolver_critical.py")
    _refused([sys.executable, script, str(script_runs / "om4"), "--out", out], tmp_path,
             ["--out", "need a path ending in a file name", repr(out)])
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("out", ["", "newdir/", "."])
def test_a_json_option_without_a_file_name_is_refused(script_runs, tmp_path, out):
    """``--json`` (script_options.out_file: the benchmarks, runs/end_test_replay.py) without a
    file name at its end is refused in one line, exit 2, before the work: ``--json ''`` had
    run a whole benchmark and failed at its first write."""
    import argparse
    from omm_colloid.script_options import out_file
    with pytest.raises(argparse.ArgumentTypeError, match="need a path ending in a file name"):
        out_file(str(tmp_path / "newdir") + os.sep)
    script = os.path.join(_ROOT, "runs", "end_test_replay.py")
    _refused([sys.executable, script, str(script_runs / "om4"), "--json", out], tmp_path,
             ["--json", repr(out)])
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("script,arg,needles", [
    ("evolver_fold_check.py", "om4", ["RUN_DIR", "om4: not a run of the evolver engine"]),
    ("evolver_fold_check.py", "bad4", ["RUN_DIR", "final.json is not readable"]),
    ("evolver_fold_check.py", ".", ["RUN_DIR: not a run folder (no final.json)"]),
    ("evolver_pole_check.py", "ev4/final.json", ["FILE.fe", "not a surface of the Evolver"])])
def test_evolver_checks_refuse_what_is_not_an_evolver_run(script_runs, script, arg, needles):
    """runs/evolver_fold_check.py given a folder that is not an Evolver run, and
    runs/evolver_pole_check.py a file that is not an engine's surface: one line, exit 2,
    before any table (they had printed "skipped ..." or "not read ..." and exited 1)."""
    _refused([sys.executable, os.path.join(_ROOT, "runs", script), str(script_runs / arg)],
             script_runs, needles)


def _raising_backend(exc, after_critical):
    """A NumPy-engine backend whose ``relax()`` raises ``exc`` at its 5th call, or 3 calls
    after the critical test first fired; ``last`` is the last relaxation it returned."""
    import numpy as np

    from omm_colloid import numpy_engine

    class Raising(numpy_engine.Backend):
        calls, crossed, last = 0, None, None

        def is_critical(self, pos, state):
            crit = bool(np.max(np.abs(np.linalg.norm(pos, axis=1) - state.d))
                        > self.settings.critical_tol)
            if crit and self.crossed is None:
                self.crossed = self.calls
            return crit

        def relax(self):
            self.calls += 1
            if after_critical:
                stop = self.crossed is not None and self.calls >= self.crossed + 3
            else:
                stop = self.calls >= 5
            if stop:
                raise exc
            self.last = super().relax()
            return self.last

        def save_failure(self, out_dir, kind="failure"):
            self.saved = kind                 # which surface files the Evolver would write
            return {}

    return Raising


@pytest.mark.parametrize("after_critical", [False, True])
def test_engine_stop_is_a_failure_with_frames_kept(tmp_path, after_critical):
    """An engine that cannot go on (an Evolver mesh that broke) ends the run "failed", before
    or after the critical volume: the end test has not passed, so the last packing is not a
    final cluster. The frames up to the stop are all written."""
    from omm_colloid.protocol import DryingSettings, EngineStop, dry
    from omm_colloid.system import Colloids

    Breaking = _raising_backend(EngineStop("mesh failure (test)\nsecond line"), after_critical)
    colloids = Colloids.uniform(5, 90.0)
    s = DryingSettings(engine="numpy")
    out = tmp_path / "r"
    b = Breaking(colloids, s)
    res = dry(colloids, s, out_dir=str(out), backend=b)
    assert res.status == "failed" and b.saved == "failure"
    assert (res.critical is not None) == after_critical
    side = "after" if after_critical else "before"
    assert res.end_reason == f"the engine could not go on {side} the critical volume"
    assert res.message.startswith("mesh failure (test) (volume ")
    fin = json.loads((out / "final.json").read_text())
    assert fin["status"] == "failed" and fin["n_frames"] == len(res.frames) > 0
    assert len(_rows(out / "frames.csv")) == _dcd_frames(out) == len(res.frames)


@pytest.mark.parametrize("after_critical", [False, True])
def test_engine_end_ends_the_drying_on_the_last_recorded_frame(tmp_path, after_critical):
    """An engine whose model ends in a step (:class:`EngineEnd`: the Evolver's liquid let go
    of a sphere) ends the run there, that step not recorded: "completed" after the critical
    volume, its cluster the last frame; "failed" before it (not jammed, not a final cluster)."""
    import numpy as np

    from omm_colloid.protocol import DryingSettings, EngineEnd, dry
    from omm_colloid.system import Colloids

    Ending = _raising_backend(EngineEnd("the liquid let go of sphere 2 (test)\nsecond line"),
                              after_critical)
    colloids = Colloids.uniform(5, 90.0)
    s = DryingSettings(engine="numpy")
    out = tmp_path / "r"
    b = Ending(colloids, s)
    res = dry(colloids, s, out_dir=str(out), backend=b)
    assert res.status == ("completed" if after_critical else "failed")
    assert b.saved == ("end" if after_critical else "failure")     # evolver_end.fe or _failure
    assert (res.critical is not None) == after_critical
    assert res.end_reason.startswith("the liquid let go of sphere 2 (test) (volume ")
    assert res.end_reason.endswith(")" if after_critical else ", before the critical volume")
    assert len(res.frames) == b.calls - 1                  # the ending step not recorded
    np.testing.assert_array_equal(res.positions, b.last[0])
    assert res.second_moment == res.frames[-1]["second_moment"]
    assert res.stability is None          # no Hessian at another step's droplet
    fin = json.loads((out / "final.json").read_text())
    assert fin["status"] == res.status and fin["n_frames"] == len(res.frames)
    assert len(_rows(out / "frames.csv")) == _dcd_frames(out) == len(res.frames)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_job_pool_stops_its_workers_on_a_signal(tmp_path, sig):
    """``python runs/table2.py`` (a pool of dryings, ``paper.run_jobs``) sent SIGTERM (its
    parent only, as ``kill`` or ``timeout`` do) or SIGINT (the whole process group, as Ctrl-C
    does): one line, exit 128 + signal, no worker left running, and the same command run
    again completes, reading back what was done."""
    root = _ROOT
    cmd = [sys.executable, os.path.join(root, "runs", "table2.py"), "--quick", "--workers", "2",
           "--out", str(tmp_path / "t2")]
    p = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True,
                         start_new_session=True)
    first = p.stderr.readline()            # the first finished run: the pool is working
    assert first.startswith("[1/"), first
    workers = subprocess.run(["pgrep", "-P", str(p.pid)], capture_output=True,
                             text=True).stdout.split()
    assert workers
    if sig == signal.SIGTERM:
        p.send_signal(sig)
    else:
        os.killpg(p.pid, sig)
    rest = p.stderr.read()
    assert p.wait(timeout=60) == 128 + sig
    assert "Traceback" not in rest and rest.strip().splitlines()[-1].endswith(
        "the runs finished or interrupted so far are kept in their folders, and the same "
        "command goes on from them")
    time.sleep(0.5)
    assert not [w for w in workers if os.path.exists(f"/proc/{w}")]
    again = subprocess.run(cmd, capture_output=True, text=True)
    assert again.returncode == 0 and "read back" in again.stderr


_IDLE_WORKER = """
import os, signal, sys, threading, time
from omm_colloid import paper, protocol
from omm_colloid.cli import quiet_pipe

import multiprocessing

def job(item):
    if item == "long":   # as dry(): note the signal, finish the step, end
        with protocol._Interrupt() as stop:
            open(sys.argv[2], "w").write(str(os.getpid()))
            while stop.signum is None:
                time.sleep(0.05)
    return item

def signal_them():
    busy = int(open(sys.argv[2]).read())
    kids = [p.pid for p in multiprocessing.active_children()]
    if sys.argv[1] == "group":   # Ctrl-C: the parent and its workers at once
        os.killpg(os.getpgrp(), signal.SIGINT)
    for pid in set(kids) - {busy} if sys.argv[1] != "group" else ():
        os.kill(pid, signal.SIGINT)
threading.Timer(1.5, signal_them).start()
sys.exit(quiet_pipe(paper.pool_map, job, ["long", "short"], 2, lambda i, it, r: None))
"""


def test_ctrl_c_while_the_command_line_starts_is_one_line(monkeypatch, capsys):
    """Ctrl-C in omm-colloid's first second, while build_parser imports NumPy and OpenMM
    (before quiet_pipe): one line and exit 130, not a KeyboardInterrupt traceback."""
    from omm_colloid import cli

    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert cli.main(["analyze", "."]) == 128 + signal.SIGINT
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.endswith(": interrupted (SIGINT)")


@pytest.mark.parametrize("who", ["group", "idle worker"])
def test_ctrl_c_to_a_pool_with_an_idle_worker_is_one_line(tmp_path, who):
    """SIGINT to a pool (its parent and workers, as Ctrl-C does) while one worker waits for
    work: that worker printed a KeyboardInterrupt traceback from the pool's queue; it now
    leaves on SystemExit without a word (in about 1 run of 2, the parent stopping its
    workers first). SIGINT to the idle worker alone stops the pool with a line naming
    SIGINT, not as a lost worker, and no traceback (that always failed). Exit 130."""
    script = tmp_path / "idle.py"
    script.write_text(_IDLE_WORKER)
    p = subprocess.run([sys.executable, str(script), "group" if who == "group" else "one",
                        str(tmp_path / "busy")], capture_output=True, text=True, timeout=120,
                       start_new_session=True)
    assert p.returncode == 128 + signal.SIGINT, p.stderr
    assert "Traceback" not in p.stderr, p.stderr
    lines = p.stderr.strip().splitlines()
    assert lines[-1].endswith("interrupted (SIGINT)"), p.stderr
    if who != "group":
        assert "a worker was stopped by SIGINT: the pool stops" in p.stderr, p.stderr


def test_a_worker_signalled_in_its_last_job_stops_the_pool(tmp_path, monkeypatch):
    """SIGTERM to a pool's worker alone, landing in its drying's last step (here: each
    worker's only job): the drying completes, and the pool had then ended with exit 0 as if
    nothing had asked it to stop; it now stops with a line and KeyboardInterrupt(SIGTERM),
    the results of the runs kept."""
    from omm_colloid import paper, protocol
    real = protocol.final_stability

    def signalled(backend, pos, colloids):   # in a forked worker: N = 4's signals itself
        if colloids.n == 4:
            os.kill(os.getpid(), signal.SIGTERM)
        return real(backend, pos, colloids)

    monkeypatch.setattr(protocol, "final_stability", signalled)
    # N = 4 is the cheaper, so the last job submitted: the last of its worker whether the
    # two jobs share a worker or not (a signal in an earlier job stopped the pool before)
    jobs = [paper.dry_job(str(tmp_path), n, [90.0] * n, 0) for n in (4, 5)]
    with pytest.raises(KeyboardInterrupt) as exc:
        paper.run_jobs(jobs, workers=2, progress=False)
    assert exc.value.args == (signal.SIGTERM,)
    fins = {f["n_particles"]: f["status"] for f in
            (json.loads(p.read_text()) for p in tmp_path.rglob("final.json"))}
    # N = 4 completed; N = 5 completed before, or was stopped with the pool (kept)
    assert fins[4] == "completed" and fins[5] in ("completed", "interrupted"), fins


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_serial_pool_ends_on_the_run_a_signal_stopped(tmp_path, sig):
    """``run_jobs`` in this process (one job, or ``--workers 1``): a signal stops the
    drying after its step with its frames kept, and the pool ends there with one line and
    exit 128 + that signal, the last job too, not with exit 0 and a table of a half run."""
    code = ("import sys; from omm_colloid import paper; from omm_colloid.cli import quiet_pipe\n"
            f"job = paper.dry_job({str(tmp_path)!r}, 30, [90.0] * 30, 0)\n"
            "sys.exit(quiet_pipe(paper.run_jobs, [job], 1, False))\n")
    p = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while not list(tmp_path.rglob("frames.csv")) and time.time() - t0 < 60:
        time.sleep(0.05)
    time.sleep(0.3)
    p.send_signal(sig)
    err = p.stderr.read()
    assert p.wait(timeout=60) == 128 + sig, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and signal.Signals(sig).name in lines[0], err
    fin = list(tmp_path.rglob("final.json"))
    assert len(fin) == 1 and '"interrupted"' in fin[0].read_text()


def test_a_signal_met_by_an_earlier_drying_does_not_stop_a_later_pool(tmp_path):
    """A drying stopped by SIGINT in this process (an interactive session) leaves the flag
    that stops a pool's workers set; ``run_jobs`` clears it, so later jobs still run."""
    from omm_colloid import paper, protocol
    protocol._SIGNAL_SEEN = signal.SIGINT
    jobs = [paper.dry_job(str(tmp_path), 3, [90.0] * 3, 0)]
    res = paper.run_jobs(jobs, workers=1, progress=False)
    assert list(res.values())[0]["status"] == "completed" and not protocol.signal_seen()


@pytest.mark.parametrize("args,sig", [
    (["-m", "omm_colloid.cli", "critical", "-n", "40"], signal.SIGINT),
    (["-m", "omm_colloid.cli", "rigidity", "-n", "10-60", "--source", "simulated"],
     signal.SIGTERM),
    ([os.path.join(_ROOT, "runs", "saddles.py"), "--n", "8", "--seeds", "4", "--out", "s"],
     signal.SIGTERM),
    ([os.path.join(_ROOT, "runs", "engines_compare.py"), "--n", "12-14", "--workers", "1",
      "--out", "e"], signal.SIGTERM)])
def test_commands_that_dry_one_run_after_another_stop_at_a_signal(tmp_path, args, sig):
    """Each drying of ``critical``'s seeds, ``rigidity --source simulated``'s rows and the
    run scripts' loops ends "interrupted" at the signal; the command had gone on to the next
    one (printing a result and exit 0 or 1, ignoring Ctrl-C for minutes at large N; a pool
    script's parent died at SIGTERM and left its worker behind) and now stops, one line and
    128 + signal, its workers gone."""
    p = subprocess.Popen([sys.executable, *args], cwd=tmp_path, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    # signal it once its handlers are set (SIGTERM caught: /proc's SigCgt mask), not during
    # the imports, where the default action ends the process
    t0 = time.time()
    while time.time() - t0 < 60 and p.poll() is None:
        try:
            with open(f"/proc/{p.pid}/status") as fh:
                mask = next(int(x.split()[1], 16) for x in fh if x.startswith("SigCgt:"))
            if mask >> (signal.SIGTERM - 1) & 1:
                break
        except (OSError, StopIteration):
            if time.time() - t0 > 8.0:       # no /proc here: the imports are done by then
                break
        time.sleep(0.05)
    time.sleep(1.5)
    children = subprocess.run(["pgrep", "-P", str(p.pid)], capture_output=True,
                              text=True).stdout.split()
    p.send_signal(sig)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 128 + sig, err
    assert "interrupted" in err.strip().splitlines()[-1] and "Traceback" not in err
    time.sleep(0.5)
    assert not [c for c in children if os.path.exists(f"/proc/{c}")]


def test_output_that_cannot_be_written_is_one_line(tmp_path):
    """stdout on a full disk: one line and exit 1 (it had been a traceback of OSError)."""
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full here")
    with open("/dev/full", "w") as full:
        p = subprocess.run([sys.executable, "-m", "omm_colloid.cli", "reference", "tammes",
                            "-n", "6"], stdout=full, stderr=subprocess.PIPE, text=True)
    assert p.returncode == 1
    (line,) = p.stderr.strip().splitlines()
    assert line.endswith(": cannot go on: No space left on device")


def test_a_signal_in_a_drying_s_last_step_stops_a_loop_of_dryings(monkeypatch):
    """SIGTERM that arrives while a drying finishes (here: in its final stability check, after
    its last volume step) lets that drying complete, but ``dry_or_stop`` still stops the loop:
    a command running one drying after another had gone on to the next one and exited 0 (the
    race CI met in ``rigidity --source simulated``)."""
    from omm_colloid import protocol
    from omm_colloid.system import Colloids
    real = protocol.final_stability

    def signalled(*a, **k):
        os.kill(os.getpid(), signal.SIGTERM)
        return real(*a, **k)

    monkeypatch.setattr(protocol, "final_stability", signalled)
    col = Colloids.uniform(4, 90.0)
    res = protocol.dry(col)
    assert res.status == "completed" and res.signal == signal.SIGTERM
    with pytest.raises(KeyboardInterrupt) as exc:
        protocol.dry_or_stop(col)
    assert exc.value.args == (signal.SIGTERM,)
    protocol.signal_seen(reset=True)


def _pool_item(item):
    """A job of ``paper.pool_map``'s tests: "stop" is a worker that a signal reached alone
    (its drying ends and it raises KeyboardInterrupt(SIGTERM)), "kill" one that dies."""
    if item == "stop":
        raise KeyboardInterrupt(signal.SIGTERM)
    if item == "kill":
        os.kill(os.getpid(), signal.SIGKILL)
    if item == "exit":   # a drying that a signal stopped, in dry_or_stop, in a worker
        raise SystemExit(128 + signal.SIGTERM)
    time.sleep(0.2)
    return item


@pytest.mark.parametrize("bad,raised", [("stop", KeyboardInterrupt), ("exit", KeyboardInterrupt),
                                       ("kill", "WorkerLost")])
def test_a_pool_stops_when_one_worker_is_stopped_or_dies(bad, raised, capsys):
    """A signal sent to one of a pool's workers stops the pool with its signal (exit 128 +
    it) and a line saying so; a worker killed outright (SIGKILL, out of memory) stops it with
    WorkerLost, one line and exit 1: that had been a traceback of BrokenProcessPool. The
    other workers are gone either way."""
    import multiprocessing
    from omm_colloid import paper, signals
    from omm_colloid.cli import quiet_pipe
    raised = getattr(signals, raised) if isinstance(raised, str) else raised
    if bad == "exit":   # as after a sweep in this process: importing distributed installs
        pytest.importorskip("distributed")   # tblib's pickling, which loses SystemExit.code
    seen = []
    with pytest.raises(raised) as exc:
        paper.pool_map(_pool_item, ["a", bad, "b", "c", "d"], 2, lambda i, it, r: seen.append(r))
    assert bad not in seen
    if raised is KeyboardInterrupt:
        assert exc.value.args == (signal.SIGTERM,)
        assert "a worker was stopped by SIGTERM: the pool stops" in capsys.readouterr().err
    assert not [p for p in multiprocessing.active_children() if p.is_alive()]

    def run():
        paper.pool_map(_pool_item, [bad], 1, lambda i, it, r: None)

    code = quiet_pipe(run)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == (1 if bad == "kill" else 128 + signal.SIGTERM)
    assert err[-1].endswith("interrupted (SIGTERM)" if bad != "kill" else
                            "a worker process died (killed, or out of memory): the pool stops")


def test_a_pool_whose_job_fails_stops_its_other_workers():
    """An error raised by one job goes on up, and the pool's other workers are stopped: the
    interpreter would otherwise wait, at exit, for every job still queued."""
    import multiprocessing
    from omm_colloid import paper
    with pytest.raises(ZeroDivisionError):
        paper.pool_map(_pool_item, ["a", 0, "b", "c", "d", "e", "f"], 2,
                       lambda i, it, r: 1 / 0 if it == "a" else None)
    assert not [p for p in multiprocessing.active_children() if p.is_alive()]


_STOPS_A_STEP = """
import os, signal, sys, threading, time
from omm_colloid import paper, protocol
from omm_colloid.cli import quiet_pipe

def job(item):
    if item == "long":   # as dry(): note the signal, finish the step, end
        with protocol._Interrupt() as stop:
            while stop.signum is None:
                time.sleep(0.05)
            time.sleep(0.3)
    return item

threading.Timer(1.5, lambda: os.kill(os.getpid(), signal.SIGTERM)).start()
sys.exit(quiet_pipe(paper.pool_map, job, ["long", "short"], 2, lambda i, it, r: None))
"""


def test_a_pool_with_an_idle_worker_stops_at_once(tmp_path):
    """SIGTERM to a pool whose one worker is idle (waiting on the job queue) and whose other
    finishes its step: the stop took the whole grace period (30 s), the idle worker killed
    by SIGTERM's default action holding the queue's lock that the other then waited for; the
    workers now leave on SystemExit, and the pool ends within seconds."""
    script = tmp_path / "stops.py"
    script.write_text(_STOPS_A_STEP)
    t0 = time.time()
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       timeout=120)
    took = time.time() - t0
    assert p.returncode == 128 + signal.SIGTERM, p.stderr
    assert p.stderr.strip().splitlines()[-1].endswith("interrupted (SIGTERM)")
    assert took < 20.0, f"the stop took {took:.1f} s (STOP_GRACE_S is 30 s)"


_KILLS_THE_IDLE = """
import os, signal, sys, threading, time
from omm_colloid import paper, protocol
from omm_colloid.cli import quiet_pipe

def job(item):
    if item == "long":   # as dry(): note the signal, finish the step (1.5 s), end
        with protocol._Interrupt() as stop:
            while stop.signum is None:
                time.sleep(0.05)
            time.sleep(1.5)
            open(sys.argv[1] + ".step", "w").write("finished")
    else:
        open(sys.argv[1], "w").write(str(os.getpid()))
    return item

def kill_idle():   # SIGKILL to the worker that ran "short", 1 s after, while it waits
    while not os.path.exists(sys.argv[1]) or not open(sys.argv[1]).read():
        time.sleep(0.05)
    time.sleep(1.0)
    os.kill(int(open(sys.argv[1]).read()), signal.SIGKILL)
threading.Thread(target=kill_idle, daemon=True).start()
sys.exit(quiet_pipe(paper.pool_map, job, ["long", "short"], 2, lambda i, it, r: None))
"""


def test_signals_held_while_a_cluster_starts_give_way_to_a_second_press():
    """``deferred_signals`` (a sweep's cluster starting or closing) notes a signal instead of
    acting on it; the same signal again after REPEAT_GRACE_S (Ctrl-C pressed twice) stops at
    once: there had been no way out but SIGKILL of a start that hangs (the review)."""
    from omm_colloid.signals import REPEAT_GRACE_S, deferred_signals
    with deferred_signals() as held:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
    assert held.signum == signal.SIGINT
    with pytest.raises(KeyboardInterrupt) as exc:
        with deferred_signals() as held:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(REPEAT_GRACE_S + 0.2)
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.5)
    assert exc.value.args == (signal.SIGINT,)


def test_a_pool_that_loses_an_idle_worker_stops_at_once(tmp_path):
    """SIGKILL to a pool's worker that waits for work, while the other is in a drying: the
    pool stops with WorkerLost (one line, exit 1), the drying finishing its step. That took
    the whole grace period (30 s): the killed worker held the job queue's lock, on which the
    other waited once its drying had ended, until it was killed. The stop now sends such a
    worker a signal that ends it between jobs and that a job ignores (the step is finished),
    and the pool ends within seconds."""
    script = tmp_path / "kills.py"
    script.write_text(_KILLS_THE_IDLE)
    t0 = time.time()
    p = subprocess.run([sys.executable, str(script), str(tmp_path / "pid")],
                       capture_output=True, text=True, timeout=120)
    took = time.time() - t0
    assert p.returncode == 1, p.stderr
    (line,) = p.stderr.strip().splitlines()
    assert line.endswith("a worker process died (killed, or out of memory): the pool stops")
    assert (tmp_path / "pid.step").read_text() == "finished"   # the signals did not cut it
    assert took < 20.0, f"the stop took {took:.1f} s (STOP_GRACE_S is 30 s)"


_BIG_RESULT = """
import os, signal, sys, threading, time
from omm_colloid import paper, protocol
from omm_colloid.cli import quiet_pipe

def job(item):   # as dry(): note the signal, finish the step; then a large result (400 MB)
    with protocol._Interrupt() as stop:
        while stop.signum is None:
            time.sleep(0.05)
        time.sleep(0.3)
    return b"x" * 400_000_000
threading.Timer(1.5, lambda: os.kill(os.getpid(), signal.SIGTERM)).start()
sys.exit(quiet_pipe(paper.pool_map, job, ["a"], 1, lambda i, it, r: None))
"""


def test_the_leave_signal_does_not_cut_a_result_being_sent(tmp_path):
    """A stopped pool's worker that sends a large result after its job (the review's 400 MB):
    the leave signal, sent every 0.5 s, had ended it mid-send, and the pool's reader then
    waited for the rest of the message for ever (the command hung after its line). The
    signal now ends a worker only while it waits in the job queue."""
    script = tmp_path / "big.py"
    script.write_text(_BIG_RESULT)
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                       timeout=90)
    assert p.returncode == 128 + signal.SIGTERM, p.stderr
    assert p.stderr.strip().splitlines()[-1].endswith("interrupted (SIGTERM)")


def test_overwrite_refuses_a_folder_whose_run_is_still_going(tmp_path):
    """``dry --overwrite`` into the folder of a run still going on this machine (final.json
    "running", its process alive): refused in one line, the folder untouched. Before, both
    processes wrote into it (frames.csv with NUL bytes, a DCD no reader opens) and the first
    run's frames were lost."""
    import platform
    live = tmp_path / "live"
    live.mkdir()
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        fin = {"status": "running", "running": {"pid": other.pid, "host": platform.node()}}
        (live / "final.json").write_text(json.dumps(fin))
        p = _cli("dry", "-n", "4", "--out", "live", "--overwrite", "--quiet", cwd=tmp_path)
        assert p.returncode == 2, p.stderr
        (line,) = p.stderr.strip().splitlines()
        assert f"--out live: a run is still going there (pid {other.pid}" in line
        assert sorted(q.name for q in live.iterdir()) == ["final.json"]
    finally:
        other.kill()
        other.wait()
    p = _cli("dry", "-n", "4", "--out", "live", "--overwrite", "--quiet", cwd=tmp_path)
    assert p.returncode == 0, p.stderr   # once it is gone, --overwrite starts afresh


def test_a_second_drying_into_a_folder_being_written_is_refused(tmp_path):
    """While a drying writes into a folder, it holds the folder's lock (``fcntl.flock``, let
    go when it ends or its process dies): a second one into it (``dry --resume`` given
    twice at once, a ``dry(out_dir=)`` in the same process) is refused in one line before
    it changes anything there. Before, two resumes started together both passed the check
    of final.json's "running" (written only once a run has started) and both appended their
    frames: frames.csv twice as long, the DCD's frame count not its length, both
    "completed"."""
    fcntl = pytest.importorskip("fcntl")
    from omm_colloid.output import FolderLock
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.system import Colloids
    out = _interrupted_n4(tmp_path / "cut")

    def files():
        return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in out.iterdir()}
    before = files()
    fd = os.open(out, os.O_RDONLY)   # as the other drying's process holds it
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        p = _cli("dry", "--resume", "cut", "--quiet", cwd=tmp_path)
        assert p.returncode == 2, p.stderr
        (line,) = p.stderr.strip().splitlines()
        assert "--resume: cut: another drying is writing into cut" in line, line
        assert files() == before
    finally:
        os.close(fd)
    with FolderLock() as lock:   # in this process (a sweep's threads): the same
        lock.hold(str(out))
        with pytest.raises(ValueError, match="another drying is writing into"):
            dry(Colloids.uniform(4, 90.0), DryingSettings(seed=0), out_dir=str(out),
                resume=True)
        with pytest.raises(ValueError, match="another drying is writing into"):
            dry(Colloids.uniform(4, 90.0), DryingSettings(seed=0), out_dir=str(out))
        assert files() == before
    p = _cli("dry", "--resume", "cut", "--quiet", "--json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr   # let go: it resumes, and the straight run's result
    assert json.loads(p.stdout)["second_moment"] == dry(
        Colloids.uniform(4, 90.0), DryingSettings(seed=0)).second_moment
    assert len(_rows(out / "frames.csv")) == _dcd_frames(out)


def test_a_drying_refused_by_the_folder_lock_builds_no_engine(tmp_path, monkeypatch):
    """A drying into a folder that another holds is refused before it builds its engine
    (seconds at large N, minutes for the Evolver's): a new run there had built it first,
    then been refused. A folder that a drying makes is held from when it is made."""
    pytest.importorskip("fcntl")
    from omm_colloid import protocol
    from omm_colloid.output import FolderBusy, FolderLock
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.system import Colloids
    out = _interrupted_n4(tmp_path / "cut")
    new = tmp_path / "new"
    new.mkdir()
    built, make = [], protocol.make_backend
    monkeypatch.setattr(protocol, "make_backend",
                        lambda *a, **k: built.append(a) or make(*a, **k))
    with FolderLock() as other:
        other.hold(str(out))
        other.hold(str(new))
        for d, resume in ((out, True), (out, False), (new, False)):
            with pytest.raises(FolderBusy):
                dry(Colloids.uniform(4, 90.0), DryingSettings(seed=0), out_dir=str(d),
                    resume=resume)
    assert not built and not os.listdir(new)
    made, busy = tmp_path / "made" / "r", []

    def probe():   # while the run goes on: is its folder held?
        try:
            with FolderLock() as lock:
                lock.hold(str(made))
        except FolderBusy:
            busy.append(True)
        return True
    assert dry(Colloids.uniform(4, 90.0), DryingSettings(seed=0), out_dir=str(made),
               should_stop=probe).status == "interrupted"
    assert busy == [True] and len(built) == 1


def test_a_process_forked_under_a_folder_lock_does_not_keep_it(tmp_path):
    """A process forked while a FolderLock is held (paper's pool workers, forked while paper
    holds its --out) closes its copy of the descriptor: the folder is free once the holder
    lets go, the child still alive. A pool worker left waiting for ever by a paper killed
    with SIGKILL had kept the folder locked, every later paper there refused ("another
    omm-colloid paper is running in it")."""
    pytest.importorskip("fcntl")
    from omm_colloid.output import FolderLock
    r, w = os.pipe()
    ready_r, ready_w = os.pipe()
    with FolderLock() as lock:
        lock.hold(str(tmp_path))
        pid = os.fork()
        if pid == 0:   # the child: lives until the parent has tried the lock
            os.close(w)
            os.write(ready_w, b"1")   # (its fork handlers have run)
            os.read(r, 1)
            os._exit(0)
    os.close(r)
    try:
        assert os.read(ready_r, 1) == b"1"
        with FolderLock() as again:
            again.hold(str(tmp_path))   # no ValueError: the child does not hold it
    finally:
        os.close(w)
        os.waitpid(pid, 0)
        os.close(ready_r)
        os.close(ready_w)


def test_a_stop_signal_while_the_modules_load_is_one_line(monkeypatch, capsys):
    """Ctrl-C or SIGTERM in a command's first second, while the parser imports the commands'
    modules (NumPy, OpenMM) or ``dry`` imports SciPy, whose extension's initialisation turns
    the interrupt into ImportError("initialization failed"): one line and 128 + the signal,
    as later in the run. Both had been tracebacks (the second with exit 1). An ImportError
    of another cause is still raised. The imports run with the signals deferred, so that one
    is not lost in a callback of the import machinery."""
    from omm_colloid import cli

    def stopped():
        raise KeyboardInterrupt(signal.SIGINT)
    monkeypatch.setattr(cli, "build_parser", stopped)
    assert cli.main(["dry", "--help"]) == 128 + signal.SIGINT
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.endswith("interrupted (SIGINT)")

    def initialisation_stopped():
        try:
            raise KeyboardInterrupt(signal.SIGTERM)
        except KeyboardInterrupt as e:
            raise ImportError("initialization failed") from e
    assert cli.quiet_pipe(initialisation_stopped) == 128 + signal.SIGTERM
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.endswith("interrupted (SIGTERM)")

    def missing():
        raise ImportError("no module named nothing")
    with pytest.raises(ImportError, match="no module named nothing"):
        cli.quiet_pipe(missing)
    # a signal while the import machinery runs a weakref callback: raised there, the
    # interrupt was "Exception ignored" and the command went on (here: to its exit 2)
    import importlib
    import weakref
    monkeypatch.undo()
    real = importlib.import_module

    def loading(name, *args):
        class Lock:
            pass
        lock = Lock()
        ref = weakref.ref(lock, lambda _: os.kill(os.getpid(), signal.SIGTERM))
        del lock
        monkeypatch.setattr(importlib, "import_module", real)
        return ref and real(name, *args)
    monkeypatch.setattr(importlib, "import_module", loading)
    assert cli.main(["dry", "--resume", "nowhere"]) == 128 + signal.SIGTERM
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.endswith("interrupted (SIGTERM)")


# a run script started with an import finder that sends the process SIG once, when the
# script imports MODULE (its module-level imports, NumPy or the package's heavy modules)
_STOP_DURING_IMPORT = """
import os, runpy, signal, sys
script, module, sig = sys.argv[1], sys.argv[2], getattr(signal, sys.argv[3])
class Stop:
    def find_spec(self, name, path=None, target=None):
        if name == module:
            sys.meta_path.remove(self)
            os.kill(os.getpid(), sig)
        return None
sys.meta_path.insert(0, Stop())
sys.argv = [script, "--help"]
runpy.run_path(script, run_name="__main__")
"""


@pytest.mark.parametrize("script, module, sig", [
    ("runs/table2.py", "omm_colloid.paper", "SIGINT"),
    ("runs/off_droplet.py", "numpy", "SIGTERM"),
    ("runs/evolver_table.py", "omm_colloid.protocol", "SIGINT"),
    ("benchmarks/bench_small.py", "numpy", "SIGINT"),
    ("benchmarks/fire_vs_lbfgs.py", "profile_drying", "SIGTERM")])
def test_a_stop_signal_during_a_run_script_s_imports_is_one_line(script, module, sig):
    """Ctrl-C (or SIGTERM) while a run script (or a benchmark) imports its modules, before
    its main runs under quiet_pipe: one line, ``SCRIPT: interrupted (SIG)``, and 128 + the
    signal, as the command line (cli._loading); it had been a KeyboardInterrupt traceback
    (killed by the signal; SIGTERM without a word)."""
    p = subprocess.run([sys.executable, "-c", _STOP_DURING_IMPORT,
                        os.path.join(_ROOT, script), module, sig],
                       capture_output=True, text=True, timeout=120)
    name = os.path.basename(script)
    assert p.returncode == 128 + getattr(signal, sig), (p.returncode, p.stderr)
    assert p.stderr.strip().splitlines() == [f"{name}: interrupted ({sig})"], p.stderr
    assert p.stdout == ""    # (stopped before its --help)


@pytest.mark.parametrize("folder, at_least", [("runs", 21), ("benchmarks", 12)])
def test_every_run_script_imports_its_modules_under_script_imports(folder, at_least):
    """Each runs/*.py and benchmarks/*.py imports everything beyond the standard library and
    omm_colloid.cli inside ``with script_imports():`` (the test above, for every script; the
    benchmarks' had printed a traceback)."""
    import ast
    light = set(sys.stdlib_module_names) | {"__future__", "omm_colloid.cli"}
    scripts = sorted(f for f in os.listdir(os.path.join(_ROOT, folder)) if f.endswith(".py"))
    assert len(scripts) >= at_least
    for name in scripts:
        tree = ast.parse(open(os.path.join(_ROOT, folder, name)).read())
        outside = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))
                   and any(m not in light and m.split(".")[0] not in light for m in (
                       [a.name for a in n.names] if isinstance(n, ast.Import) else [n.module]))]
        guarded = [n for n in tree.body if isinstance(n, ast.With) and any(
            isinstance(w.context_expr, ast.Call) and getattr(w.context_expr.func, "id", None)
            == "script_imports" for w in n.items)]
        assert not outside and len(guarded) == 1, (name, [ast.unparse(n) for n in outside])
