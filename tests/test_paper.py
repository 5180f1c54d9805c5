"""``omm-colloid paper``: a --quick run end to end, its files, and the refusal of a full --out."""
import json
import os

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from omm_colloid.cli import main
from omm_colloid.paper import PAPER_FIG5, modal, packing_classes

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FIGURES = ["fig3_evolution.png", "fig2_clusters.png", "fig5_wetting.png", "uniqueness.png"]
OCTA = np.vstack([np.eye(3), -np.eye(3)]) * 2 ** 0.5
PYRAMID = np.array([[1, 1, 0], [1, -1, 0], [-1, 1, 0], [-1, -1, 0], [0, 0, 2 ** 0.5]], float)
BIPYRAMID = np.array([[0, 0, 2 ** 0.5], [0, 0, -2 ** 0.5], [2 / 3 ** 0.5, 0, 0],
                      [-1 / 3 ** 0.5, 1, 0], [-1 / 3 ** 0.5, -1, 0]], float)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper") / "out"
    cache = tmp_path_factory.mktemp("cache")
    old = os.environ.get("OMM_COLLOID_CACHE")
    os.environ["OMM_COLLOID_CACHE"] = str(cache)  # min-moment cache: not the user's
    try:
        rc = main(["paper", "--out", str(out), "--quick"])
    finally:
        if old is None:
            os.environ.pop("OMM_COLLOID_CACHE", None)
        else:
            os.environ["OMM_COLLOID_CACHE"] = old
    assert rc == 0
    return out


def test_quick_paper_summary(quick_run):
    s = json.loads((quick_run / "summary.json").read_text())
    for key in ("table1", "table2", "fig3", "fig5", "uniqueness"):
        assert key in s
    assert set(s["table2"]) == {"3", "4"} and (quick_run / "paper-run.json").exists()
    # triangle and tetrahedron: the final clusters are the touching ones (soft contacts)
    assert s["table2"]["3"] == pytest.approx(4.0, rel=2e-3)
    assert s["table2"]["4"] == pytest.approx(6.0, rel=2e-3)
    # Figure 3 is the full N = 9 run even in --quick: it ends at the minimal moment (the
    # paper's M_2 = 25.899, to 2e-4: the soft contacts' overlaps; the paper's own simulation
    # ended at 25.946, 0.18 % above, outside this window)
    assert abs(s["fig3"]["M_critical"] - 27.0) / 27.0 < 0.01
    assert abs(s["fig3"]["M_final"] - 25.899) / 25.899 < 2e-4
    assert set(s["fig5"]) == set(PAPER_FIG5) == {"2,7", "4,5", "6,3", "8,1"}
    # each Figure 5 value is that mixture's drying (seed 0, --quick's 10 % step), read back
    from omm_colloid.paper import _fig5_angles
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.system import Colloids
    for key, m in s["fig5"].items():
        n1, n2 = map(int, key.split(","))
        r = dry(Colloids((1.0,) * 9, _fig5_angles(n1, n2)), DryingSettings(seed=0, dv=0.1))
        assert m == pytest.approx(r.second_moment, rel=1e-9), key
    assert s["table1"]["4"]["reference_packing"] == [6, 1, 1]
    assert s["table1"]["4"]["simulated"] == [6, 1, 1]
    u = s["uniqueness"]["fraction"]
    assert set(u) == {"3", "4"} and set(u["3"]) == {"50", "90"}
    # N = 3 and 4 have one packing each (triangle, tetrahedron): every seed ends in it
    assert all(f == 1.0 for row in u.values() for f in row.values())
    for n, m in (("3", 4.0), ("4", 6.0)):
        assert all(v == pytest.approx(m, rel=1e-3) for v in s["uniqueness"]["M_modal"][n].values())
    # the paper's numbers only under paper_reference
    assert s["paper_reference"]["fig5"] == PAPER_FIG5


def test_quick_paper_report_and_figures(quick_run):
    rep = (quick_run / "REPORT.md").read_text()
    for head in ("## Table 2", "## Figure 3", "## Figure 5", "## Uniqueness", "## Table 1"):
        assert head in rep
    assert "paper (reference" in rep and "27.706" in rep and "Why the linear law" in rep
    for name in FIGURES:
        data = (quick_run / name).read_bytes()
        assert data[:8] == PNG_MAGIC, name
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        img = plt.imread(str(quick_run / name))
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
        assert img[..., :3].std() > 0.05, f"{name} is blank"
        assert f"({name})" in rep
    # every drying run wrote its trajectory
    runs = sorted((quick_run / "runs").iterdir())
    assert any(r.name.startswith("N09_mixed_2x160_7x20") for r in runs)
    assert all((r / "trajectory.dcd").stat().st_size > 0 for r in runs)
    assert (quick_run / "table1" / "table1.md").exists()
    assert (quick_run / "table2" / "table2.csv").exists()


def test_paper_refuses_non_empty_out(tmp_path, capsys):
    (tmp_path / "x.txt").write_text("keep me")
    with pytest.raises(SystemExit) as e:
        main(["paper", "--out", str(tmp_path), "--quick"])
    assert e.value.code == 2
    assert "not empty" in capsys.readouterr().err
    assert (tmp_path / "x.txt").read_text() == "keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.txt"]


def test_paper_takes_up_its_own_earlier_folder(tmp_path, monkeypatch, capsys):
    """A folder holding an earlier (e.g. interrupted) reproduction, marked by paper-run.json,
    is taken up by the same command without --overwrite: it goes on, reading finished runs
    back (dry_job); any other non-empty folder still needs --overwrite."""
    from omm_colloid import paper
    calls = []
    fake = {"n_jobs": 1, "wall_s": 0.0, "workers": 1, "table2": {"3": 4.0},
            "fig3": {"M_critical": 27.0, "M_final": 25.9}, "fig5": {"2,7": 30.0}}
    monkeypatch.setattr(paper, "reproduce", lambda out, *a, **k: calls.append(out) or fake)
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "x").write_text("a run")
    with pytest.raises(SystemExit):
        main(["paper", "--out", str(tmp_path), "--quick"])
    assert "not empty" in capsys.readouterr().err and not calls
    (tmp_path / paper.PAPER_MARKER).write_text("{}")
    assert main(["paper", "--out", str(tmp_path), "--quick"]) == 0 and calls == [str(tmp_path)]


def test_a_second_paper_into_a_folder_in_use_is_one_line(tmp_path, monkeypatch, capsys):
    """paper holds its --out's lock (output.FolderLock) while it reproduces: a second one
    into the same folder at once is refused in one line, exit 2, nothing run or changed; two
    at once had both ended in a traceback (each run folder's own lock refusing the other)."""
    from omm_colloid import paper
    from omm_colloid.output import FolderLock
    calls = []
    monkeypatch.setattr(paper, "reproduce", lambda out, *a, **k: calls.append(out))
    (tmp_path / paper.PAPER_MARKER).write_text("{}")
    with FolderLock() as other:          # as the first paper holds it
        other.hold(str(tmp_path))
        with pytest.raises(SystemExit) as e:
            main(["paper", "--out", str(tmp_path), "--quick"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(lines) == 1 and not calls, lines
    assert "another omm-colloid sweep or paper is running in it" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == [paper.PAPER_MARKER]


def test_paper_rejects_bad_options(tmp_path, capsys):
    from omm_colloid import paper
    for argv, msg in ((["--fig5-engine", "nope"], "--fig5-engine"),
                      (["--angles", "0,90"], "--angles"), (["--table1-ns", "2-5"], "--table1-ns"),
                      (["--angles", "90,"], "--angles: an empty item in '90,'"),
                      # (one had silently stood for both: one folder, one table column)
                      (["--angles", "30,30.0000001"], "30.0 and 30.0000001 are the same angle"),
                      (["--workers", "0"], "--workers"),
                      (["--workers", "1_0"], "--workers: not an integer: '1_0'"),
                      (["--workers", "+2"], "--workers: not an integer: '+2'"),
                      # an empty value had been taken for the default (the whole grid ran)
                      (["--angles", ""], "--angles: an empty list"),
                      (["--seeds", ""], "--seeds: not a range"),
                      (["--table1-ns", ""], "--table1-ns: not a range"),
                      (["--fig5-seeds", ""], "--fig5-seeds: not a range")):
        with pytest.raises(SystemExit) as e:
            main(["paper", "--out", str(tmp_path / "o"), *argv])
        assert e.value.code == 2
        assert msg in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    (tmp_path / "f").write_text("")
    run = tmp_path / "run"   # a drying run's folder, an earlier paper's marker in it too
    run.mkdir()
    for name in ("final.json", "trajectory.dcd", paper.PAPER_MARKER):
        (run / name).write_text("{}")
    for out, msg in (("f", "exists and is not a folder"), ("f/sub", "cannot create it"),
                     ("run", "holds a drying run (final.json, trajectory.dcd)")):
        with pytest.raises(SystemExit) as e:
            main(["paper", "--out", str(tmp_path / out), "--quick"])
        err = capsys.readouterr().err.strip().splitlines()
        assert e.value.code == 2 and len(err) == 1 and msg in err[0]
    assert sorted(os.listdir(run)) == ["final.json", paper.PAPER_MARKER, "trajectory.dcd"]
    with pytest.raises(SystemExit) as e:
        main(["paper", "--out", "", "--quick"])
    assert e.value.code == 2 and "--out: give a folder (it is empty)" in capsys.readouterr().err


def test_run_folders_tell_every_two_angles_apart():
    """A run's folder name holds its angles as %g where that is exact (the names of earlier
    runs, which are read back) and in full otherwise: 90 and 90.000001 had shared a folder."""
    from omm_colloid.paper import _run_name
    from omm_colloid.ranges import number_tag
    assert _run_name(9, [90.0] * 9, 0, "default") == "N09_theta90_seed0_default"
    assert _run_name(9, [160.0] * 2 + [20.0] * 7, 1, "v") == "N09_mixed_2x160_7x20_seed1_v"
    assert _run_name(4, [90.000001] * 4, 0, "default") == "N04_theta90.000001_seed0_default"
    assert number_tag(37.5) == "37.5" and number_tag(1e-7) == "1e-07"
    for x in (90.0, 37.5, 0.1, 1 / 3, 90.0000001, 1e-300, 123456789.0):
        assert float(number_tag(x)) == x


def test_a_damaged_checkpoint_in_a_paper_run_folder_starts_it_afresh(tmp_path, capsys):
    """``paper`` owns its run folders: an interrupted run whose checkpoint is damaged is dried
    again from the start, with a line saying so (the pool had stopped on the error)."""
    import json
    from omm_colloid import paper
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.system import Colloids
    job = paper.dry_job(str(tmp_path), 4, [90.0] * 4, 0)
    calls = [0]

    def stop():
        calls[0] += 1
        return calls[0] > 40
    col = Colloids.uniform(4, 90.0)
    assert dry(col, DryingSettings(seed=0), out_dir=job["out"], should_stop=stop).status == \
        "interrupted"
    ck_path = os.path.join(job["out"], "checkpoint.json")
    ck = json.load(open(ck_path))
    with open(ck_path, "w") as fh:
        json.dump({**ck, "step": "x"}, fh)
    res = paper.run_jobs([job], workers=1, progress=False)[job["key"]]
    assert res["status"] == "completed"
    assert res["second_moment"] == dry(col, DryingSettings(seed=0)).second_moment
    assert "checkpoint.json or frames.csv is damaged or not this run's (step 'x'): the run " \
        "starts afresh" in capsys.readouterr().err


def test_packing_classes_and_modal():
    rot = Rotation.from_euler("xyz", [0.3, -1.1, 2.0]).as_matrix()
    mirrored = (OCTA @ rot.T)[::-1] * [1, 1, -1] * 1.003 + 4.0  # rotated, reflected, relabelled
    classes = packing_classes([PYRAMID, OCTA, BIPYRAMID, mirrored, PYRAMID + 1.0])
    assert classes == [[0, 4], [1, 3], [2]]
    m, frac = modal([25.90, 25.91, 27.5, 25.899])
    assert m == pytest.approx(25.90) and frac == 0.75


def test_a_job_started_from_another_engines_run_and_read_back(tmp_path):
    """A paper job with ``start`` begins at the OpenMM run's frame at 2 V_c (as ``dry
    --start-from DIR --start-above-critical 2``); run again, the finished run is read back
    from its folder, unchanged; made by other code (another source digest) or with other
    settings under the same folder, it runs afresh."""
    import csv

    from omm_colloid.paper import dry_job, run_job

    base = dry_job(str(tmp_path), 5, [90.0] * 5, 0)
    rb = run_job(base)
    crit_v = json.loads(open(os.path.join(base["out"], "final.json")).read())["critical"]["volume"]
    rows = list(csv.DictReader(open(os.path.join(base["out"], "frames.csv"))))
    k = max(i for i, r in enumerate(rows) if float(r["volume"]) >= 2 * crit_v)
    job = dry_job(str(tmp_path), 5, [90.0] * 5, 0, "numpy-from2vc", {"engine": "numpy"},
                  start={"from": base["out"], "above_critical": 2.0})
    r1 = run_job(job)
    fin = os.path.join(job["out"], "final.json")
    f1 = json.loads(open(fin).read())
    assert f1["start"]["frame"] == k and f1["parameters"]["engine"] == "numpy"
    assert r1["status"] == "completed" and not r1["read_back"]
    assert r1["second_moment"] == pytest.approx(rb["second_moment"], rel=1e-3)  # bipyramid
    stamp = os.stat(fin).st_mtime_ns
    r2 = run_job(job)
    assert r2["read_back"] and os.stat(fin).st_mtime_ns == stamp
    for key in ("second_moment", "status", "end_reason", "positions", "critical", "trace"):
        assert r2[key] == r1[key], key
    # the same version number but other code (another source digest): run afresh
    f2 = json.loads(open(fin).read())
    f2["versions"]["omm_colloid_source"] = "0" * 16
    with open(fin, "w") as fh:
        json.dump(f2, fh)
    r4 = run_job(job)
    assert not r4["read_back"] and r4["second_moment"] == pytest.approx(r1["second_moment"])
    assert json.loads(open(fin).read())["versions"]["omm_colloid_source"] != "0" * 16
    changed = dict(job, settings={"engine": "numpy", "dv": 0.02})
    r3 = run_job(changed)
    assert not r3["read_back"] and json.loads(open(fin).read())["parameters"]["dv"] == 0.02


def test_fig3_snapshots_are_picked_by_the_run_alone(monkeypatch):
    """Figure 3's frames before V_c are the first at or below one third and two thirds of the
    way in log V from the first frame to the critical one, whatever the paper's insert values
    (they had been the frames where M first fell to the paper's 45.058 and 35.014, so those
    two panels agreed with the paper by construction); then the critical frame and the last."""
    from omm_colloid import paper
    v = 64.0 * 0.99 ** np.arange(301)                   # a geometric drying, 1 % per step
    m = 20.0 + 0.7 * v                                  # M passes 45.058 at frame 66
    trace = {"volume": v.tolist(), "second_moment": m.tolist()}
    frames = paper._snapshot_frames(trace, 240)
    assert frames == [80, 160, 240, 300]
    monkeypatch.setattr(paper, "PAPER_FIG3_INSERTS", (60.0, 50.0, 40.0, 30.0), raising=False)
    assert paper._snapshot_frames(trace, 240) == frames
    assert paper._snapshot_frames(trace, None) == [100, 200, 300]   # no V_c: the whole run
    assert paper._snapshot_frames({"volume": [], "second_moment": []}, None) == []
