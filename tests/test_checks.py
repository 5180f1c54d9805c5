"""The Python API refuses bad input in one line, and a run stopped at an awkward moment
(inside a step, before its first step, in the final Hessian check, with a torn DCD frame)
resumes as the straight run or says why it cannot."""
import json
import os
import re
import struct

import numpy as np
import openmm as mm
import pytest

import omm_colloid as oc
from omm_colloid.comparison import compare_packings
from omm_colloid.protocol import DryingSettings, OpenMMBackend, dry
from omm_colloid.system import Colloids


@pytest.mark.parametrize("field,value,needle", [
    ("regularization", -1.0, "settings.regularization: must lie in [1e-12, 1), got -1"),
    ("regularization", 1e-300, "settings.regularization: must lie in [1e-12, 1), got 1e-300"),
    ("regularization", float("nan"), "settings.regularization: not a finite number: nan"),
    ("regularization", 1.5, "settings.regularization: must lie in [1e-12, 1)"),
    ("saddle_kick_every", 0, "settings.saddle_kick_every: must be at least 1, got 0"),
    ("end_volume_ratio", 0.0, "settings.end_volume_ratio: must be above 1, got 0"),
    ("dv", "0.01", "settings.dv: not a finite number: '0.01'"),
    ("dv", 0.99, "settings.dv: must lie in [1e-09, 0.1], got 0.99"),
    ("dv", 1e-300, "settings.dv: must lie in [1e-09, 0.1], got 1e-300"),
    ("force_tol", 0.0, "settings.force_tol: must be above 0"),
    ("critical_tol", -1e-3, "settings.critical_tol: must be above 0, got -0.001"),
    ("start_coverage", 0.0, "settings.start_coverage: must lie in (0, 1)"),
    ("seed", 1.5, "settings.seed: not an integer: 1.5"),
    ("adaptive", 1, "settings.adaptive: need True or False"),
    ("dv_max", 0.001, "settings.dv_max: 0.001 is below settings.dv 0.01"),
    ("dv_max", 0.05, "settings.dv_max: 0.05 is given, but only the adaptive schedule "
                     "(settings.adaptive) takes larger steps"),   # (the CLI's refusal)
    ("platform", "bogus", "settings.platform: 'bogus' is not available"),
    ("repulsion", {"eps": -1}, "repulsion.eps: must be above 0, got -1"),
    ("repulsion", {"foo": 1}, "repulsion.foo: unknown"),
    # what make_backend refuses too (dry builds its backend unchecked, after these)
    ("engine", "bogus", "settings.engine: 'bogus' is not available (available: openmm, "),
    ("minimizer", "bogus", "settings.minimizer: 'bogus' is not one of lbfgs, newton"),
    ("threads", 2, "settings.threads 2: N = 4 runs on the Reference platform"),
    ("threads", 0, "settings.threads: must be a positive integer, got 0"),
    ("engine_options", {"eps": 1}, "the openmm engine takes none (got eps;"),
])
def test_dry_refuses_bad_settings_before_any_work(tmp_path, field, value, needle):
    """Before, regularization -1 or NaN dried to M = 3.6e32 with status "completed" and a
    Hessian "minimum", and other fields ended in ZeroDivisionError or TypeError."""
    out = tmp_path / "o"
    with pytest.raises(ValueError) as e:
        dry(Colloids.uniform(4, 90.0), DryingSettings(**{field: value}), out_dir=str(out))
    assert needle in str(e.value) and "\n" not in str(e.value)
    assert not out.exists()


def test_platform_names_are_taken_in_any_case_and_kept_in_openmm_s_spelling():
    """``DryingSettings(platform="cuda")`` is OpenMM's CUDA (it had been refused as "not
    available" while "CUDA" ran): the settings, and so final.json, hold OpenMM's spelling;
    the checks and the platform choice take any case; an unknown name is still refused,
    naming it and listing the valid ones."""
    from omm_colloid.protocol import (available_platforms, check_minimizer, check_settings,
                                      check_threads, normalize_platform, resolve_platform)
    for given, spelled in (("reference", "Reference"), ("CPU", "CPU"), ("cpu", "CPU"),
                           ("cuda", "CUDA"), ("Cuda", "CUDA"), ("opencl", "OpenCL"),
                           ("OPENCL", "OpenCL"), ("AUTO", "auto"), ("auto", "auto")):
        assert normalize_platform(given) == spelled
        assert DryingSettings(platform=given).platform == spelled
    assert normalize_platform("bogus") == "bogus" and normalize_platform(3) == 3
    check_settings(DryingSettings(platform="reference"), Colloids.uniform(4, 90.0))
    assert resolve_platform("cpu", 4) == "CPU" and resolve_platform("AUTO", 4) == "Reference"
    check_minimizer("newton", platform="reference")
    check_threads(2, "openmm", "cpu", 4)
    with pytest.raises(ValueError) as e:
        check_settings(DryingSettings(platform="nope"))
    assert str(e.value) == (f"settings.platform: 'nope' is not available (available: "
                            f"{', '.join(['auto', *available_platforms()])}; any case)")
    r = dry(Colloids.uniform(3, 90.0), DryingSettings(platform="reference", max_steps=2))
    assert r.to_json()["parameters"]["platform"] == "Reference"


def test_a_start_coverage_too_crowded_to_place_the_spheres_names_the_field(tmp_path, monkeypatch):
    """start_coverage 0.6 lies in its range (0, 1), but at N = 9 the random start cannot
    place the spheres: the RuntimeError had said "could not place the particles" without
    the field or its value (the tries are cut to 2000 here to keep the test fast)."""
    from omm_colloid import api, protocol, system
    for module in (protocol, api):
        monkeypatch.setattr(module, "random_start",
                            lambda *a, **k: system.random_start(*a, max_tries=2000, **k))
    out = tmp_path / "o"
    for call, name in [(lambda: dry(Colloids.uniform(9, 90.0), DryingSettings(start_coverage=0.6),
                                    out_dir=str(out)), "settings.start_coverage 0.6"),
                       (lambda: oc.build(Colloids.uniform(9, 90.0), start_coverage=0.6),
                        "start_coverage 0.6")]:
        with pytest.raises(ValueError) as e:
            call()
        assert str(e.value).startswith(f"{name}: could not place the 9 spheres without overlap")
        assert "\n" not in str(e.value)
    assert not out.exists()
    with pytest.raises(RuntimeError, match="could not place"):   # no input to name
        c = Colloids.uniform(9, 90.0)
        system.random_start(c, np.full(9, 2.0), np.full(9, 1.0), np.random.default_rng(0),
                            max_tries=100)

def test_dry_refusing_a_crowded_start_leaves_no_folder(tmp_path, monkeypatch, capsys):
    """omm-colloid dry makes --out before the drying; a random start that cannot place the
    spheres (as the engine option start_coverage 0.6 at N = 9: here no tries at all) is refused
    by dry in one line, exit 2, and the folders the command made (two levels) are removed
    again: the empty --out had stayed. A folder that was there before stays."""
    from omm_colloid import protocol, system
    from omm_colloid.cli import main
    monkeypatch.setattr(protocol, "random_start",
                        lambda *a, **k: system.random_start(*a, **{**k, "max_tries": 0}))
    for out, existed in ((tmp_path / "new" / "run", False), (tmp_path / "old", True)):
        if existed:
            out.mkdir()
        with pytest.raises(SystemExit) as e:
            main(["dry", "-n", "9", "--quiet", "--out", str(out)])
        err = capsys.readouterr().err.strip().splitlines()
        assert e.value.code == 2 and len(err) == 1, err
        coverage = DryingSettings().start_coverage
        assert f"settings.start_coverage {coverage:g}: could not place the 9 spheres" in err[0]
        assert out.exists() == existed and not (tmp_path / "new").exists()
        if existed:
            assert os.listdir(out) == []


def test_a_refused_run_removes_the_folders_a_path_with_dotdot_made(tmp_path, monkeypatch,
                                                                   capsys):
    """``dry --out a/../b/c`` refused after the folders were made (the crowded start of the
    test above) removes a, b and c: os.makedirs makes a too, which folders_to_make (by
    os.path.abspath) had not listed, so it stayed; ``s/../n`` with s a symlink makes n beside
    s's target, which had stayed too. A folder that was there before (keep, empty, and one
    reached through ``..``) stays."""
    from omm_colloid import protocol, system
    from omm_colloid.cli import main
    from omm_colloid.output import folders_to_make, remove_made_folders
    monkeypatch.setattr(protocol, "random_start",
                        lambda *a, **k: system.random_start(*a, **{**k, "max_tries": 0}))
    monkeypatch.chdir(tmp_path)
    (tmp_path / "keep").mkdir()
    (tmp_path / "real" / "deep").mkdir(parents=True)
    (tmp_path / "s").symlink_to(tmp_path / "real" / "deep")
    before = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    for out in ("a/../b/c", "keep/../keep/x/./y/../z", "s/../n", "a/../keep",
                str(tmp_path / "q" / ".." / "r")):
        with pytest.raises(SystemExit) as e:
            main(["dry", "-n", "9", "--quiet", "--out", out])
        err = capsys.readouterr().err.strip().splitlines()
        assert e.value.code == 2 and len(err) == 1 and "could not place" in err[0], err
        assert sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*")) == before, out
    assert os.listdir(tmp_path / "keep") == []
    made = folders_to_make("a/../b/c")
    assert made == [str(tmp_path / "b" / "c"), str(tmp_path / "b"), str(tmp_path / "a")]
    os.makedirs("a/../b/c")
    (tmp_path / "b" / "mine").write_text("")   # a file put there: b stays, a and c go
    remove_made_folders(made)
    assert sorted(os.listdir(tmp_path / "b")) == ["mine"] and not (tmp_path / "a").exists()
    assert folders_to_make("keep") == [] and folders_to_make("s/../deep") == []


def test_a_critical_tol_no_sphere_reaches_ends_the_run_when_the_liquid_is_gone():
    """critical_tol 0.5 lies in its range, but no sphere of the tetrahedron leaves the
    undeformed droplet by 0.5 a (|u| stays near 0.1 a): the drying had gone on to a volume
    of 6e-13 a^3, lost to rounding, and raised "volume ... is above V(r_hi)" out of dry. It
    is now a failed run, its frames kept, whose message names the setting."""
    r = dry(Colloids.uniform(4, 90.0), DryingSettings(critical_tol=0.5, dv=0.1))
    assert (r.status, r.end_reason, r.critical) == (
        "failed", "liquid gone before the critical volume", None)
    assert "by settings.critical_tol 0.5): no final cluster" in r.message
    assert len(r.frames) > 100 and r.frames[-1]["n_contacts"] == 6   # jammed all the same

def _stop_after(k):
    calls = [0]

    def stop():
        calls[0] += 1
        return calls[0] > k
    return stop


def test_resume_refuses_other_spheres_or_settings(tmp_path):
    """``dry(resume=True)`` continues the run in the folder only with its own spheres and
    settings; before, another angle, seed or dv was taken silently (and recorded for the
    whole run), and another N ended in an OpenMM traceback."""
    c, s = Colloids.uniform(5, 90.0), DryingSettings(seed=2)
    out = str(tmp_path / "r")
    assert dry(c, s, out_dir=out, should_stop=_stop_after(30)).status == "interrupted"
    for col, st, needle in [
            (Colloids.uniform(5, 120.0), s, "its sphere 0 has contact_angles_deg 90.0, not 120.0"),
            (c, DryingSettings(seed=5), "settings.seed = 2, not 5"),
            (c, DryingSettings(seed=2, dv=0.05), "settings.dv = 0.01, not 0.05"),
            (Colloids.uniform(6, 90.0), s, "it was dried with 5 spheres, not 6")]:
        with pytest.raises(ValueError, match=needle):
            dry(col, st, out_dir=out, resume=True)
    with pytest.raises(ValueError, match="holds no final.json"):
        dry(c, s, out_dir=str(tmp_path / "none"), resume=True)
    straight = dry(c, s)
    resumed = dry(c, s, out_dir=out, resume=True)
    assert resumed.status == "completed"
    np.testing.assert_array_equal(resumed.positions, straight.positions)


def _raising_at(at):
    """A backend class whose ``at``-th relaxation raises KeyboardInterrupt (a second Ctrl-C:
    a hard stop inside that step)."""
    class Raise(OpenMMBackend):
        calls = 0

        def relax(self):
            Raise.calls += 1
            if Raise.calls == at:
                raise KeyboardInterrupt
            return super().relax()
    return Raise


@pytest.mark.parametrize("at", [31, 36])
def test_a_hard_stop_inside_a_step_resumes_as_the_straight_run(tmp_path, at):
    """Relaxation ``at`` is step ``at - 1``: 30 is a kick step, 35 is not. Before, the
    checkpoint of a stop inside step 30 held the random state after that step's kick draws,
    so the resumed run kicked with other numbers (frames 3.9e-5 a apart)."""
    c, s = Colloids.uniform(6, 90.0), DryingSettings(seed=0)
    straight = dry(c, s, out_dir=str(tmp_path / "straight"))
    out = tmp_path / "cut"
    with pytest.raises(KeyboardInterrupt):
        dry(c, s, out_dir=str(out), backend=_raising_at(at)(c, s))
    assert json.loads((out / "checkpoint.json").read_text())["step"] == at - 2
    resumed = dry(c, s, out_dir=str(out), resume=True)
    assert (out / "frames.csv").read_text() == (tmp_path / "straight" / "frames.csv").read_text()
    np.testing.assert_array_equal(resumed.positions, straight.positions)


@pytest.mark.parametrize("platform", ["Reference", "CPU"])
def test_a_run_resumed_just_before_its_end_checks_the_right_droplet(tmp_path, platform):
    """Stopped before the step at which the liquid is gone, then resumed: no step runs, and
    the final Hessian check must see the last frame's droplet. Before, it saw none: a wrong
    lowest eigenvalue (-1.5e-10 instead of 3.36) on Reference, an AttributeError traceback on
    CPU with final.json left "running"."""
    c = Colloids.uniform(4, 30.0)
    s = DryingSettings(seed=0, end_volume_ratio=1e12, dv=0.05, platform=platform)
    straight = dry(c, s)
    assert straight.end_reason == "liquid gone"
    out = str(tmp_path / "r")
    cut = dry(c, s, out_dir=out, should_stop=_stop_after(len(straight.frames)))
    assert cut.status == "interrupted" and len(cut.frames) == len(straight.frames)
    resumed = dry(c, s, out_dir=out, resume=True)
    assert resumed.status == "completed" and resumed.end_reason == "liquid gone"
    assert resumed.stability == straight.stability and resumed.stability["minimum"]


def test_spheres_of_radius_not_a_power_of_two_resume_bitwise(tmp_path):
    """Spheres of 0.3 a (the Context works in units of L = 0.3) stopped between two steps
    that are not kick steps: the resumed run continues from the Context's own positions
    (``context_positions``), so every frame is the straight run's. Before, positions in a
    divided by L were an ulp off and frames 55-58 differed (2.8e-5 a at the end)."""
    c, s = Colloids((0.3,) * 5, (90.0,) * 5), DryingSettings(seed=0)
    straight = dry(c, s, out_dir=str(tmp_path / "straight"))
    out = tmp_path / "cut"
    dry(c, s, out_dir=str(out), should_stop=_stop_after(56))
    ck = json.loads((out / "checkpoint.json").read_text())
    assert ck["step"] == 55 and "context_positions" in ck
    resumed = dry(c, s, out_dir=str(out), resume=True)
    assert (out / "frames.csv").read_text() == (tmp_path / "straight" / "frames.csv").read_text()
    np.testing.assert_array_equal(resumed.positions, straight.positions)


def test_a_torn_dcd_frame_is_cut_on_resume(tmp_path):
    """Bytes of a frame whose write was cut (a kill before the header's count was updated)
    are dropped when the run resumes; before, the next frames were appended after them and
    MDAnalysis could not read the file."""
    import MDAnalysis as mda
    c, s = Colloids.uniform(4, 90.0), DryingSettings(seed=0)
    out = tmp_path / "r"
    dry(c, s, out_dir=str(out), should_stop=_stop_after(50))
    dcd = out / "trajectory.dcd"
    with open(dcd, "ab") as fh:
        fh.write(struct.pack("<i", 16) + b"\x7f" * 40)
    r = dry(c, s, out_dir=str(out), resume=True)
    head = dcd.read_bytes()[:100]
    n, comments = struct.unpack("<i", head[8:12])[0], struct.unpack("<i", head[92:96])[0]
    assert n == len(r.frames)
    assert os.path.getsize(dcd) == 104 + comments + 8 + n * 3 * (4 * c.n + 8)
    u = mda.Universe(str(out / "topology.pdb"), str(dcd))
    assert len(u.trajectory) == n
    np.testing.assert_allclose(u.trajectory[-1].positions / 10.0, r.positions, atol=1e-6)


def test_a_dcd_shorter_than_its_header_is_cut_to_its_whole_frames(tmp_path):
    """A header that counts more frames than the file holds: the writer keeps the whole ones
    (before, ``truncate`` padded the file with zeros), and refuses to keep more than exist."""
    from omm_colloid.output import DCDWriter
    path = tmp_path / "t.dcd"
    with open(path, "wb") as fh:
        w = DCDWriter(fh, 4)
        for k in range(3):
            w.write(np.full((4, 3), float(k)))
    frame = 3 * (4 * 4 + 8)
    size = os.path.getsize(path)
    with open(path, "r+b") as fh:
        fh.truncate(size - frame - frame // 2)   # 1.5 frames left, the header still says 3
    with open(path, "r+b") as fh:
        with pytest.raises(ValueError, match="holds 1 whole frames, fewer than the 2 to keep"):
            DCDWriter(fh, 4, append=True, keep_frames=2)
    with open(path, "r+b") as fh:
        w = DCDWriter(fh, 4, append=True)
        assert w.n_frames == 1
        w.write(np.full((4, 3), 7.0))
    assert os.path.getsize(path) == size - frame
    import mdtraj
    top = mdtraj.Topology()
    chain = top.add_chain()
    for _ in range(4):
        top.add_atom("C", mdtraj.element.carbon, top.add_residue("COL", chain))
    t = mdtraj.load_dcd(str(path), top=top)
    np.testing.assert_allclose(t.xyz[:, 0, 0], [0.0, 7.0])


def test_a_dcd_header_cut_short_is_refused_in_one_line(tmp_path):
    """A DCD whose header is cut short (a kill or a full disk as it was written): appending
    to it (``dry --resume``) is a ValueError, which the command line says in one line with
    exit 2, the file left as it was; before, a struct.error and a traceback."""
    from omm_colloid.output import DCDWriter
    path = tmp_path / "t.dcd"
    with open(path, "wb") as fh:
        w = DCDWriter(fh, 4)
        w.write(np.zeros((4, 3)))
    whole = path.read_bytes()
    for size in (50, 100, 110):   # within the counts, the comments, the atom count
        path.write_bytes(whole[:size])
        with open(path, "r+b") as fh:
            with pytest.raises(ValueError, match="invalid DCD header"):
                DCDWriter(fh, 4, append=True)
        assert path.read_bytes() == whole[:size]


def test_a_damaged_dcd_on_resume_is_not_left_open(tmp_path):
    """dry(resume=True) on a trajectory.dcd cut short is CheckpointDamaged, the DCD closed
    while that is handled: a sweep or paper then deletes the folder to dry it afresh (on
    Windows an open file cannot be deleted: the run had been failed after all). RunWriter
    had left the file open, held by the error's context until it was collected."""
    from omm_colloid.protocol import CheckpointDamaged
    out = tmp_path / "r"
    assert dry(Colloids.uniform(4, 90.0), DryingSettings(seed=0), out_dir=str(out),
               should_stop=_stop_after(20)).status == "interrupted"
    with open(out / "trajectory.dcd", "r+b") as fh:
        fh.truncate(500)
    with pytest.raises(CheckpointDamaged, match="trajectory.dcd") as e:
        dry(Colloids.uniform(4, 90.0), DryingSettings(seed=0), out_dir=str(out), resume=True)
    if os.path.isdir("/proc/self/fd"):   # (Linux: this process's open files)
        opened = []
        for fd in os.listdir("/proc/self/fd"):
            try:
                opened.append(os.readlink(f"/proc/self/fd/{fd}"))
            except OSError:
                pass
        assert str(out / "trajectory.dcd") not in opened, e.value
    import gc
    import warnings
    del e
    with warnings.catch_warnings():   # nothing left to close at collection either
        warnings.simplefilter("error", ResourceWarning)
        gc.collect()


def test_a_stop_in_the_final_hessian_check_still_writes_final_json(tmp_path, monkeypatch):
    """A second Ctrl-C during the Hessian check of a completed run: final.json says
    "completed" with every frame (before: "running" and 0 frames), then the interrupt goes on
    to the caller."""
    from omm_colloid import protocol

    def stopped(*args):
        raise KeyboardInterrupt
    monkeypatch.setattr(protocol, "final_stability", stopped)
    out = tmp_path / "r"
    with pytest.raises(KeyboardInterrupt):
        dry(Colloids.uniform(4, 90.0), DryingSettings(seed=0), out_dir=str(out))
    fin = json.loads((out / "final.json").read_text())
    rows = (out / "frames.csv").read_text().splitlines()
    assert fin["status"] == "completed" and fin["n_frames"] == len(rows) - 1 > 100
    assert fin["stability"] is None and not (out / "checkpoint.json").exists()


def test_a_run_interrupted_before_its_first_step_says_there_is_nothing_to_resume(tmp_path):
    """Before: "has status 'interrupted', not an interrupted run with a checkpoint". (Such
    a folder is one an earlier version left: a new run stopped before its first frame
    now keeps no file, test_a_new_run_stopped_before_its_first_frame_keeps_no_file.)"""
    from omm_colloid.output import read_final
    from omm_colloid.protocol import resume_problem
    out = tmp_path / "r"
    out.mkdir()
    (out / "final.json").write_text(json.dumps({"status": "interrupted", "n_frames": 0}))
    assert "interrupted before its first step: there is nothing to resume" in \
        resume_problem(str(out), read_final(str(out)))


def test_a_new_run_stopped_before_its_first_frame_keeps_no_file(tmp_path):
    """Nothing was computed, so nothing is kept: none of the run's files (an earlier run's,
    which it replaces, removed as before), nor the folders it made; other files stay. They
    had been kept, with final.json "interrupted" and 0 frames, and the same command then
    refused the folder ("use --overwrite")."""
    c, s = Colloids.uniform(4, 90.0), DryingSettings()
    r = dry(c, s, out_dir=str(tmp_path / "a" / "r"), should_stop=lambda: True)
    assert r.status == "interrupted" and not r.frames and r.paths == {}
    assert not (tmp_path / "a").exists()
    out = tmp_path / "b"
    assert dry(c, s, out_dir=str(out), should_stop=_stop_after(5)).status == "interrupted"
    (out / "notes.txt").write_text("mine")
    assert dry(c, s, out_dir=str(out), should_stop=lambda: True).status == "interrupted"
    assert os.listdir(out) == ["notes.txt"]


def test_checks_take_what_worked_before():
    """The checks refuse bad values only: OpenMM's max_iterations = 0 (no limit), integral
    floats for integer fields, numpy numbers, a flat (3 N,) array, ``build(seed=None)``."""
    from omm_colloid.protocol import check_settings
    r = dry(Colloids.uniform(3, 90.0), DryingSettings(max_iterations=0))
    assert r.status == "completed"
    with pytest.raises(ValueError, match="settings.max_iterations: 0 .no limit. is OpenMM"):
        check_settings(DryingSettings(max_iterations=0, minimizer="newton"))
    check_settings(DryingSettings(max_iterations=2000.0, saddle_kick_every=10.0,
                                  dv=np.float32(0.01)), Colloids.uniform(4, 90.0))
    assert Colloids.uniform(4.0, 90.0).n == 4 == Colloids.uniform(np.int64(4), 90.0).n
    c = Colloids.uniform(4, 90.0)
    b = oc.build(c, seed=None)
    ctx = mm.Context(b.system, mm.VerletIntegrator(1e-3), mm.Platform.getPlatformByName("Reference"))
    assert oc.set_droplet_radius(ctx, b.capillary_force, c, np.float32(3.0)).R == 3.0
    assert oc.set_droplet_radius(ctx, b.capillary_force, c, np.array(3.0)).R == 3.0
    x = np.random.default_rng(0).normal(size=(5, 3))
    assert compare_packings(x.ravel(), x).same


def test_a_schedule_that_gives_no_smaller_volume_fails_the_run():
    class Nan(oc.VolumeSchedule):
        def next_volume(self, info):
            return float("nan")

    class Grow(oc.VolumeSchedule):
        def next_volume(self, info):
            return 1.01 * info.volume
    for schedule, shown in ((Nan(), "nan"), (Grow(), "21.9")):
        r = dry(Colloids.uniform(5, 90.0), schedule=schedule)
        assert r.status == "failed" and r.end_reason == "the schedule gave no smaller volume"
        assert f"{type(schedule).__name__}.next_volume returned {shown}" in r.message
        assert len(r.frames) == 1

    # below 0: the liquid is gone; before the critical volume that is no final cluster, so
    # "failed" (it had been "completed", with the unrelaxed start as the cluster; helper-41),
    # while ConstantRate's drying to V = 0 after V_c still completes
    class Overshoot(oc.VolumeSchedule):
        def next_volume(self, info):
            return info.volume - 1e3
    r = dry(Colloids.uniform(5, 90.0), schedule=Overshoot())
    assert r.status == "failed" and r.end_reason == "liquid gone before the critical volume"
    assert len(r.frames) == 1 and "leaves no droplet, before any packing jammed" in r.message
    r = dry(Colloids.uniform(4, 90.0), schedule=oc.ConstantRate(0.05))
    assert r.status == "completed" and r.end_reason == "liquid gone" and r.critical


def test_bad_schedules_and_out_dirs_are_refused_before_any_file(tmp_path):
    """``dry``'s schedule=, out_dir= and resume=, from helper-41's read of the API: a schedule
    that is no schedule object had written a half run (AttributeError: no describe); Adaptive
    took dv 0.5 over dv_max 0.1 and dv -1; an out_dir that is a file was a FileExistsError;
    a run still going in out_dir was written over; a resume with another schedule (or with
    start=) went on silently as another run. Each is now one line before any file."""
    import platform
    import subprocess
    import sys
    col = Colloids.uniform(4, 90.0)
    for schedule in (0.01, oc.Geometric, "geometric"):
        with pytest.raises(TypeError, match="is not a volume schedule"):
            dry(col, out_dir=str(tmp_path / "o"), schedule=schedule)
    assert not (tmp_path / "o").exists()
    for kwargs, needle in (({"dv": 0.5, "dv_max": 0.1}, "Adaptive: dv_max: must lie in [0.5, 1)"),
                           ({"dv": -1}, "Adaptive: dv: must lie in (0, 1), got -1"),
                           ({"grow_below_critical": "no"}, "need True or False, got 'no'")):
        with pytest.raises(ValueError) as e:
            oc.Adaptive(**kwargs)
        assert needle in str(e.value)
    with pytest.raises(ValueError, match="Geometric: dv: not a finite number: '0.1'"):
        oc.Geometric("0.1")
    (tmp_path / "afile").write_text("x")
    for out, needle in (("afile", "exists and is not a folder"), ("", "'' names no folder")):
        with pytest.raises(ValueError, match=needle):
            dry(col, out_dir=str(tmp_path / out) if out else "")
    live = tmp_path / "live"
    live.mkdir()
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (live / "final.json").write_text(json.dumps(
            {"status": "running", "running": {"pid": other.pid, "host": platform.node()}}))
        for resume in (False, True):
            with pytest.raises(ValueError, match="a run is still going there"):
                dry(col, out_dir=str(live), resume=resume)
    finally:
        other.kill()
        other.wait()
    assert sorted(os.listdir(live)) == ["final.json"]
    calls = [0]

    def stop():
        calls[0] += 1
        return calls[0] > 50
    out = str(tmp_path / "r")
    r = dry(col, out_dir=out, should_stop=stop)
    assert r.status == "interrupted"
    with pytest.raises(ValueError, match="dried with the schedule .*'dv': 0.01.*, not"):
        dry(col, out_dir=out, resume=True, schedule=oc.Geometric(0.05))
    with pytest.raises(ValueError, match="give start= or resume=True, not both"):
        dry(col, out_dir=out, resume=True, start=(r.positions, 2.0))
    assert dry(col, out_dir=out, resume=True).status == "completed"

    class Weights(oc.VolumeSchedule):   # a schedule holding an array resumes (compared as
        uses_step_change = False        # final.json writes it, not as its str)
        def __init__(self):
            self.w = np.array([0.99, 0.99])

        def next_volume(self, info):
            return info.volume * float(self.w[0])
    calls[0] = 0
    out2 = str(tmp_path / "w")
    assert dry(col, out_dir=out2, schedule=Weights(), should_stop=stop).status == "interrupted"
    assert dry(col, out_dir=out2, schedule=Weights(), resume=True).status == "completed"
    # arguments of the wrong kind: one line, not an error deep inside (helper-41)
    for call, needle in ((lambda: dry(col, {"dv": 0.01}), "settings: need a DryingSettings"),
                         (lambda: dry("x"), "colloids: need a Colloids, got str"),
                         (lambda: dry(col, should_stop=True), "should_stop: need a callable"),
                         (lambda: dry(col, start=(r.positions,)), "got a tuple of 1 items"),
                         (lambda: dry(col, start={"R": 2.0}), "got a dict"),
                         (lambda: oc.SecondMomentReporter(0), "reportInterval: must be at least 1")):
        with pytest.raises((TypeError, ValueError)) as e:
            call()
        assert needle in str(e.value) and "\n" not in str(e.value)


def test_the_step_cap_before_the_critical_volume_is_no_final_cluster():
    """Before, ``max_steps`` reached while the spheres still floated was "completed", with a
    Hessian "minimum" of a packing that had not jammed."""
    r = dry(Colloids.uniform(4, 90.0), DryingSettings(max_steps=50))
    assert r.status == "failed" and r.critical is None and r.stability is None
    assert r.end_reason == "max_steps reached before the critical volume"
    assert len(r.frames) == 51


def test_the_api_functions_refuse_bad_input_in_one_line():
    c = Colloids.uniform(4, 90.0)
    b = oc.build(c)
    ctx = mm.Context(b.system, mm.VerletIntegrator(1e-3), mm.Platform.getPlatformByName("Reference"))
    ctx.setPositions(b.positions)
    system = mm.System()
    for _ in range(4):
        system.addParticle(1.0)
    cases = [
        (lambda: Colloids.uniform(2.7, 90.0), "number of spheres n: not an integer: 2.7"),
        (lambda: Colloids.uniform(True, 90.0), "n: not an integer: True"),
        (lambda: Colloids.uniform(-3, 90.0), "n: must lie in [2, 1e+06], got -3"),
        (lambda: Colloids((1.0, -1.0), (90.0, 90.0)), "got -1 (sphere 1)"),
        (lambda: oc.build(c, repulsion={"eps": -1}), "repulsion.eps: must be above 0, got -1"),
        (lambda: oc.build(c, repulsion={"epsilon": 5}), "repulsion.epsilon: unknown"),
        (lambda: oc.build(c, start_coverage=-0.1), "start_coverage: must lie in (0, 1)"),
        (lambda: oc.add_colloid_forces(system, c, repulsion={"foo": 1}), "repulsion.foo: unknown"),
        (lambda: oc.set_droplet_radius(ctx, b.capillary_force, c, -3.0), "droplet radius R (a): must be above 0, got -3.0"),
        (lambda: oc.set_droplet_radius(ctx, b.capillary_force, c, float("nan")),
         "droplet radius R (a): not a finite number: nan"),
        (lambda: oc.set_droplet_radius(ctx, b.system.getForce(0), c, 3.0),
         "need the CustomCVForce that add_colloid_forces returns"),
        (lambda: oc.set_droplet_radius(ctx, b.capillary_force, c, 3.0, regularization=-1),
         "regularization: must lie in [1e-12, 1)"),
        (lambda: oc.set_droplet_volume(ctx, b.capillary_force, c, 0.0), "the liquid is gone"),
        (lambda: oc.relax(ctx, max_rounds=0), "max_rounds: must be at least 1, got 0"),
        (lambda: compare_packings(np.zeros((1, 3)), np.zeros((1, 3))),
         "pos_a: need the positions of at least 2 spheres"),
    ]
    for call, needle in cases:
        with pytest.raises(ValueError) as e:
            call()
        assert needle in str(e.value) and "\n" not in str(e.value), needle
    oc.set_droplet_radius(ctx, b.capillary_force, c, b.droplet.R)
    assert oc.relax(ctx) < 1e-4   # the checks let good input through


def test_the_public_api_refuses_wrong_types_and_values_found_by_fuzzing():
    """Found by feeding the public API (``omm_colloid.__all__``) NaN, inf, 1e300, strings,
    NumPy bools and 2-D arrays: each is now one line, TypeError or ValueError, naming it.
    Before: 1e300 spheres filled the memory (make_topology, make_capillary_force; an
    OverflowError in Colloids.uniform); np.True_ was taken as 1; a 2-D array's repr broke the
    message into lines; build_system(5) was an AttributeError; DropletState took NaN or -1
    radii, angles of 200 degrees, R = True or "5" and gave coefficients of no sphere;
    SecondMomentReporter(file="log.txt") failed at the first report, mid-simulation;
    compare_packings(center="no") compared as if center=True."""
    tet = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float)
    cases = [
        (lambda: Colloids.uniform(1e300), ValueError,
         "number of spheres n: must lie in [2, 1e+06], got 1e+300"),
        (lambda: oc.make_topology(1e300), ValueError, "n (spheres): must lie in [1, 1e+06]"),
        (lambda: oc.make_capillary_force(1e300), ValueError, "must lie in [1, 1e+06]"),
        (lambda: oc.make_topology(np.True_), ValueError, "n (spheres): not an integer: np.True_"),
        (lambda: oc.ConstantRate(np.True_), ValueError, "not a finite number: np.True_"),
        (lambda: oc.make_topology(np.ones((2, 2))), ValueError,
         "n (spheres): not an integer: array([[1., 1.], [1., 1.]])"),
        (lambda: oc.Adaptive(grow_below_critical=np.ones((2, 2))), ValueError,
         "grow_below_critical: need True or False, got array([[1., 1.], [1., 1.]])"),
        (lambda: oc.build_system(5), TypeError, "colloids: need a Colloids, e.g. "
                                                "Colloids.uniform(9, 90.0), got int"),
        (lambda: oc.DropletState(True, [1, 1], [90, 90]), ValueError,
         "droplet radius R (a) must be a finite number above 0, got True"),
        (lambda: oc.DropletState("5", [1, 1], [90, 90]), ValueError, "above 0, got '5'"),
        (lambda: oc.droplet_state(5.0, [float("nan"), 1], [90, 90]), ValueError,
         "DropletState: radii must be finite and above 0, got nan (sphere 0)"),
        (lambda: oc.DropletState(5.0, [1, -1], 90), ValueError, "got -1 (sphere 1)"),
        (lambda: oc.DropletState(5.0, 1, [90, 200]), ValueError,
         "DropletState: contact angles must be in (0, 180) degrees, got 200 (sphere 1)"),
        (lambda: oc.DropletState(5.0, np.ones((2, 2)), 90), ValueError,
         "DropletState: radii: need one number or a list of numbers, got [[1.0, 1.0], "),
        (lambda: oc.DropletState(5.0, [1, 1, 1], [90, 90]), ValueError,
         "DropletState: 3 radii for 2 contact angles"),
        (lambda: oc.DropletState(5.0, [1, None], 90), ValueError, "got [1, None]"),
        (lambda: oc.SecondMomentReporter(file="log.txt"), TypeError,
         "file: need a file-like object (open(path, 'w')) or None, got str: 'log.txt'"),
        (lambda: compare_packings(tet, tet, center="no"), ValueError,
         "center: need True or False, got 'no'"),
        (lambda: oc.same_packing(tet, tet, scale_free=None), ValueError,
         "scale_free: need True or False, got None")]
    for call, kind, needle in cases:
        with pytest.raises(kind) as e:
            call()
        assert needle in str(e.value) and "\n" not in str(e.value), (needle, str(e.value))
    st = oc.DropletState(np.float64(5.0), np.int64(1), np.array(90.0))   # NumPy numbers pass
    assert st.d == pytest.approx([np.sqrt(26.0)])
    assert compare_packings(tet, tet[::-1], center=np.False_).same


def test_the_capillary_state_setters_refuse_bad_input_in_one_line():
    """set_capillary_state (public) took a regularization of NaN or -1 (forces of no droplet)
    and failed on a force or state of the wrong kind with an AttributeError deep inside;
    set_droplet_radius(R=1e300) and set_droplet_volume(previous_radius=1e300) had been an
    OverflowError in the free-area floor; a store of "no" or None had been taken as given.
    Each is now one line."""
    from omm_colloid.geometry import MAX_DROPLET_RADIUS
    c = Colloids.uniform(4, 90.0)
    b = oc.build(c)
    ctx = mm.Context(b.system, mm.VerletIntegrator(1e-3),
                     mm.Platform.getPlatformByName("Reference"))
    ctx.setPositions(b.positions)
    cap, st = b.capillary_force, b.droplet
    cases = [
        (lambda: oc.set_capillary_state(ctx, cap, st, float("nan")), ValueError,
         "regularization: not a finite number: nan"),
        (lambda: oc.set_capillary_state(ctx, cap, st, -1.0), ValueError,
         "regularization: must lie in [0, 1), got -1.0"),
        (lambda: oc.set_capillary_state(ctx, None, st, 0.05), TypeError,
         "force: need the capillary CustomCVForce (make_capillary_force), got NoneType"),
        (lambda: oc.set_capillary_state(ctx, cap, 3.0, 0.05), TypeError,
         "state: need a DropletState, got float"),
        (lambda: oc.set_capillary_state(ctx, cap, st, 0.05, store="no"), ValueError,
         "store: need True or False, got 'no'"),   # (it had stored)
        (lambda: oc.set_capillary_state(ctx, cap, st, 0.05, store=None), ValueError,
         "store: need True or False, got None"),
        (lambda: oc.set_droplet_radius(ctx, cap, c, 1e300), ValueError,
         f"droplet radius R (a) must be at most {MAX_DROPLET_RADIUS:g}, got 1e+300"),
        (lambda: oc.set_droplet_volume(ctx, cap, c, 10.0, previous_radius=1e300), ValueError,
         "previous_radius (a): must lie in (0, 1e+100], got 1e+300")]
    for call, kind, needle in cases:
        with pytest.raises(kind) as e:
            call()
        assert needle in str(e.value) and "\n" not in str(e.value), (needle, str(e.value))
    oc.set_capillary_state(ctx, cap, st, 0.05)
    assert oc.relax(ctx) < 1e-4
    oc.set_capillary_state(ctx, cap, st, 0.05, store=np.True_)   # NumPy's bools pass


def test_engine_settings_that_no_engine_would_use_are_refused():
    """OpenMM-only settings given to the Evolver engine (``--potential power``, a platform,
    a kick) were ignored without a word and recorded as if used; out-of-range Evolver
    options failed far from their cause (a folder left, exit 1) or ran nonsense."""
    from omm_colloid.evolver import check_options
    from omm_colloid.protocol import check_settings
    for kw, needle in [({"potential": "power"}, "settings.potential 'power': the evolver engine"),
                       ({"platform": "CPU"}, "settings.platform 'CPU': the evolver engine"),
                       ({"saddle_kick": 0.01}, "settings.saddle_kick 0.01: the evolver"),
                       ({"repulsion": {"p": 100.0}}, "settings.repulsion")]:
        with pytest.raises(ValueError, match=needle):
            check_settings(DryingSettings(engine="evolver", **kw))
    with pytest.raises(ValueError, match="settings.platform 'CPU': the numpy engine"):
        check_settings(DryingSettings(engine="numpy", platform="CPU"))
    # a resumed run recorded before the check (its engine ignored the field) goes on
    check_settings(DryingSettings(engine="numpy", platform="CPU"), new_run=False)
    # the Evolver kicks with its option kick, every saddle_kick_every steps
    check_settings(DryingSettings(engine="evolver", saddle_kick_every=5, shake=0.02,
                                  engine_options={"kick": 0.01}))
    check_settings(DryingSettings(engine="numpy", potential="power", regularization=0.1))
    for opts, needle in [({"steric_shell": 0.6}, "steric_shell: must lie in [0, 0.5), got 0.6"),
                         ({"max_dv": 0}, "max_dv: must lie in (0, 0.1], got 0"),
                         ({"line_points": 2}, "line_points: must lie in [3, 256], got 2"),
                         ({"start_gap": -1}, "start_gap: must be above 0, got -1"),
                         ({"max_steps": 0}, "max_steps: must be at least 1, got 0"),
                         ({"snap_fraction": 2}, "snap_fraction: must lie in [0, 1), got 2")]:
        with pytest.raises(ValueError, match=re.escape(needle)):
            check_options(opts)
    check_options({"steric_shell": 0.05, "line_points": 6, "max_steps": None, "kick": 0})


def test_a_resume_without_the_engine_state_says_it_starts_afresh(tmp_path, capsys):
    from omm_colloid.protocol import _load_checkpoint
    out = str(tmp_path / "r")
    dry(Colloids.uniform(4, 90.0), DryingSettings(), out_dir=out, should_stop=_stop_after(5))

    class Engine:   # an engine with a state of its own, which the checkpoint lacks
        checkpoint_files = ("engine_state.fe",)
        loaded = False

        def set_positions(self, pos):
            pass

        def load_state(self, out_dir):
            Engine.loaded = True
    _load_checkpoint(out, Engine(), 4)
    assert not Engine.loaded
    assert "resumes on a fresh one around the checkpoint's spheres, which is not the " \
        "uninterrupted run" in capsys.readouterr().err


def test_the_cli_says_how_to_go_on_after_an_interrupt_before_any_step(tmp_path):
    """A hard stop in the first step leaves no frame: nothing is kept, the folder the command
    made is removed again, and the line says that the same command starts the run (it had
    said --overwrite; before that, "the same command goes on from them")."""
    import subprocess
    import sys
    code = ("import sys, omm_colloid.protocol as p, omm_colloid.cli as c\n"
            "p.OpenMMBackend.relax = lambda self: (_ for _ in ()).throw(KeyboardInterrupt)\n"
            "sys.exit(c.main(sys.argv[1:]))\n")
    r = subprocess.run([sys.executable, "-c", code, "dry", "-n", "4", "--out", "o", "--quiet"],
                       cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 130
    assert r.stderr.strip().splitlines() == [
        "omm-colloid: interrupted (SIGINT) before the first frame: nothing to keep (o removed "
        "again); the same command starts the run again"], r.stderr
    assert not (tmp_path / "o").exists()
    # a stop in the final Hessian check: the run had ended, nothing to resume or overwrite
    code = ("import sys, omm_colloid.protocol as p, omm_colloid.cli as c\n"
            "p.final_stability = lambda *a: (_ for _ in ()).throw(KeyboardInterrupt)\n"
            "sys.exit(c.main(sys.argv[1:]))\n")
    r = subprocess.run([sys.executable, "-c", code, "dry", "-n", "4", "--out", "o", "--quiet"],
                       cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode == 130 and "the run had ended (final.json), only its final Hessian " \
        "check was cut short" in r.stderr, r.stderr


@pytest.mark.parametrize("where", ["engine", "files"])
def test_a_new_run_stopped_before_its_first_frame_says_so(tmp_path, where):
    """``dry --out o`` stopped by SIGTERM while its engine is built, or while it writes its
    files (topology.pdb written, the DCD, frames.csv and final.json not yet): exit 143, one
    line saying that nothing was kept, and the same command then dries the run. The second
    had left topology.pdb alone, without final.json; the line said the frames were kept and
    to use --overwrite, --resume called it no run folder. Given --overwrite over an earlier
    run, a stop before the new run writes anything leaves that run as it was."""
    import subprocess
    import sys
    hook = ("p.make_backend = stop" if where == "engine" else
            "w = o.RunWriter._write_topology\n"
            "o.RunWriter._write_topology = lambda self, x: (w(self, x), stop())")
    code = ("import os, signal, sys, omm_colloid.protocol as p, omm_colloid.output as o, "
            "omm_colloid.cli as c\n"
            "def stop(*a, **k):\n    os.kill(os.getpid(), signal.SIGTERM)\n" + hook + "\n"
            "sys.exit(c.main(sys.argv[1:]))\n")

    def run(*args, patched=True):
        return subprocess.run([sys.executable, *(["-c", code] if patched else
                                                  ["-m", "omm_colloid.cli"]),
                               "dry", "-n", "4", "--out", "o", "--quiet", *args],
                              cwd=tmp_path, capture_output=True, text=True)
    r = run()
    assert r.returncode == 143 and r.stderr.strip().splitlines() == [
        "omm-colloid: interrupted (SIGTERM) before the first frame: nothing to keep (o removed "
        "again); the same command starts the run again"], r.stderr
    assert not (tmp_path / "o").exists()
    assert run(patched=False).returncode == 0
    before = {f: (tmp_path / "o" / f).read_bytes() for f in os.listdir(tmp_path / "o")}
    r = run("--overwrite", "--seed", "1")
    assert r.returncode == 143 and r.stderr.strip().splitlines() == [
        "omm-colloid: interrupted (SIGTERM) before the first frame: nothing to keep (no file "
        "of it in o); the same command starts the run again"], r.stderr
    after = {f: (tmp_path / "o" / f).read_bytes() for f in os.listdir(tmp_path / "o")}
    assert after == (before if where == "engine" else {})


def test_a_final_json_that_is_no_object_is_no_run(tmp_path):
    # a JSON list had passed as a run and ended in AttributeError ('list' has no 'get')
    from omm_colloid.output import read_final
    (tmp_path / "final.json").write_text("[1, 2]")
    assert read_final(str(tmp_path)) is None
    with pytest.raises(ValueError, match="a JSON list, not a run's object"):
        read_final(str(tmp_path), strict=True)


@pytest.mark.parametrize("text, kind", [("null", "null"), ('"x"', "string"), ("3", "number"),
                                        ("2.5", "number"), ("true", "boolean"), ("[]", "list")])
def test_one_check_names_the_json_kind_for_every_reader(tmp_path, text, kind):
    """final.json, checkpoint.json and sweep.json readers share output.json_object: the
    same words for every kind of JSON value that is no object (before: Python's type names,
    'a JSON NoneType', 'a JSON str')."""
    import json

    from omm_colloid.output import json_object, read_final
    from omm_colloid.protocol import _check_checkpoint
    from omm_colloid.sweep import _read_settings
    assert json_object({"a": 1}, "a run's") == {"a": 1}
    (tmp_path / "final.json").write_text(text)
    with pytest.raises(ValueError, match=f"a JSON {kind}, not a run's object"):
        read_final(str(tmp_path), strict=True)
    with pytest.raises(ValueError, match=f"^a JSON {kind}, not a checkpoint's object$"):
        _check_checkpoint(json.loads(text), 3)
    (tmp_path / "sweep.json").write_text(text)
    with pytest.raises(ValueError, match=f"a JSON {kind}, not a sweep's object"):
        _read_settings(str(tmp_path / "sweep.json"))


def _damage_frames_midrow(out):   # frames.csv cut inside a row before the checkpoint's
    text = (out / "frames.csv").read_bytes()
    (out / "frames.csv").write_bytes(text[:len(text) * 2 // 3])


def _damage_frames_rows(out):   # whole rows lost
    lines = (out / "frames.csv").read_bytes().splitlines(keepends=True)
    (out / "frames.csv").write_bytes(b"".join(lines[:41]))


def _damage_frames_field(out):   # a field of frame 9 (line 11) edited
    lines = (out / "frames.csv").read_text().splitlines(keepends=True)
    lines[10] = "9,oops" + lines[10][lines[10].index(",", 2):]
    (out / "frames.csv").write_text("".join(lines))


def _damage_frames_empty(out):
    (out / "frames.csv").write_text("")


def _damage_checkpoint(**change):
    def damage(out):
        ck = json.loads((out / "checkpoint.json").read_text())
        ck.update(change)
        (out / "checkpoint.json").write_text(json.dumps(ck))
    return damage


def _damage_checkpoint_list(out):
    (out / "checkpoint.json").write_text("[1]")


@pytest.mark.parametrize("damage,needle", [
    (_damage_frames_midrow, "frames.csv"),
    (_damage_frames_rows, "frames.csv holds 40 frames up to the checkpoint's step 59"),
    (_damage_frames_empty, "frames.csv holds 0 frames"),
    (_damage_frames_field, "frames.csv: line 11 is not numbers (could not convert string to "
                           "float: 'oops')"),
    (_damage_checkpoint(next_volume="x"), "next_volume 'x'"),
    (_damage_checkpoint(next_volume=2.0, volume=1.0), "next_volume 2.0 is not below"),
    (_damage_checkpoint(step=999999), "not frames 0..999999"),
    (_damage_checkpoint(files="x"), "files 'x'"),
    (_damage_checkpoint(positions=[[0, 0, 0]]), "positions of shape (1, 3)"),
    (_damage_checkpoint(rng={"bit_generator": "MT19937"}), "PCG64"),
    (_damage_checkpoint_list, "a JSON list"),
])
def test_a_damaged_checkpoint_or_frame_table_is_refused_and_kept(tmp_path, damage, needle):
    """A resume from a checkpoint.json or frames.csv that does not match its run: one line,
    and every file of the folder as it was. Before: a frames.csv cut short was appended to
    (rows glued, frame numbers skipped) and the DCD cut to match it; a bad next_volume or
    step ended the run "failed" and deleted its checkpoint; the others were tracebacks."""
    c, s = Colloids.uniform(4, 90.0), DryingSettings(seed=0)
    out = tmp_path / "r"
    assert dry(c, s, out_dir=str(out), should_stop=_stop_after(60)).status == "interrupted"
    damage(out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(ValueError) as e:
        dry(c, s, out_dir=str(out), resume=True)
    msg = str(e.value)
    assert needle in msg and "\n" not in msg and "checkpoint.json or frames.csv is damaged or not this run's" in msg
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


@pytest.mark.parametrize("torn", ["60,1.2", "6", "60,1.2e"])
def test_a_row_half_written_after_the_checkpoint_does_not_stop_a_resume(tmp_path, torn):
    """What a crash or a full disk leaves: a last row cut short, after the checkpoint's step.
    It is not read, and the resume drops it and goes on to the straight run's end (the
    review of session 38: the check of the frames had refused such a folder)."""
    import csv
    c, s = Colloids.uniform(4, 90.0), DryingSettings(seed=0)
    out = tmp_path / "r"
    assert dry(c, s, out_dir=str(out), should_stop=_stop_after(60)).status == "interrupted"
    with open(out / "frames.csv", "ab") as fh:
        fh.write(torn.encode())
    r = dry(c, s, out_dir=str(out), resume=True)
    assert r.status == "completed"
    with open(out / "frames.csv", newline="") as fh:
        frames = [int(row["frame"]) for row in csv.DictReader(fh)]
    assert frames == list(range(len(r.frames)))
    np.testing.assert_array_equal(r.positions, dry(c, s).positions)


def test_a_missing_subcommand_is_named_by_its_choices(capsys):
    """``omm-colloid`` and ``omm-colloid reference`` without a subcommand had said "the
    following arguments are required: command" / "reference_kind" (argparse's internal
    dest); now the line lists what may be given, and stays one line with exit 2."""
    from omm_colloid.cli import main
    for argv, choices in (([], "{dry,analyze,compare,rigidity,critical,reference,sweep,paper}"),
                          (["reference"], "{tammes,min-moment}")):
        with pytest.raises(SystemExit) as e:
            main(argv)
        err = capsys.readouterr().err.strip().splitlines()
        assert e.value.code == 2 and len(err) == 1
        assert f"the following arguments are required: {choices}" in err[0]
