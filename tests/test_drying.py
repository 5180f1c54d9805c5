"""End-to-end drying runs, their files, and the command line."""
import csv
import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

from omm_colloid.packing import contact_pairs, second_moment, second_moment_at_contact
from omm_colloid.protocol import DryingSettings, dry
from omm_colloid.system import Colloids


@pytest.fixture(scope="module")
def tetrahedron_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("n4")
    return dry(Colloids.uniform(4, 90.0), DryingSettings(seed=1), out_dir=str(out)), out


def test_tetrahedron(tetrahedron_run):
    r, _ = tetrahedron_run
    assert r.status == "completed"
    assert r.second_moment == pytest.approx(6.0, rel=5e-4)          # soft contacts
    assert second_moment_at_contact(r.positions, r.colloids.a) == pytest.approx(6.0, abs=1e-6)
    assert len(contact_pairs(r.positions, r.colloids.a)) == 6
    assert all(f["max_overlap"] < 1e-3 for f in r.frames)   # a run fails only beyond 1e-2
    assert r.critical is not None
    assert r.critical["min_angle_deg"] == pytest.approx(109.4712, abs=0.05)


def test_octahedron_and_n9():
    r6 = dry(Colloids.uniform(6, 90.0), DryingSettings(seed=2))
    assert second_moment_at_contact(r6.positions, r6.colloids.a) == pytest.approx(12.0, abs=1e-6)
    assert len(contact_pairs(r6.positions, r6.colloids.a)) == 12
    r9 = dry(Colloids.uniform(9, 90.0), DryingSettings(seed=0))
    # the minimal moment of N = 9, Table 2's M_2 = 25.899 (3 decimals; the paper's own
    # simulation ended at 25.946, far outside this)
    assert second_moment_at_contact(r9.positions, r9.colloids.a) == pytest.approx(25.899,
                                                                                  abs=6e-4)
    assert r9.n_contacts == 21
    assert max(f["max_overlap"] for f in r9.frames) < 1e-3


@pytest.mark.parametrize("theta", [1e-7, 180.0 - 1e-7])
def test_contact_angles_at_the_ends_of_their_range_dry(theta):
    # a sphere almost wholly inside (outside) the liquid: its cap ~theta^2 had rounded to
    # below 0 and the drying ended "failed" on NaN at its third step
    r = dry(Colloids.uniform(4, theta), DryingSettings(seed=1))
    assert r.status == "completed"
    assert second_moment_at_contact(r.positions, r.colloids.a) == pytest.approx(6.0, abs=1e-6)


def test_files_read_back(tetrahedron_run):
    r, out = tetrahedron_run
    import MDAnalysis as mda
    import mdtraj
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u = mda.Universe(str(out / "topology.pdb"), str(out / "trajectory.dcd"))
    with open(out / "frames.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert u.trajectory.n_frames == len(rows) == len(r.frames)
    fin = json.loads((out / "final.json").read_text())
    assert fin["status"] == "completed" and fin["n_particles"] == 4
    u.trajectory[-1]
    np.testing.assert_allclose(u.atoms.positions / 10.0, fin["positions"], atol=1e-5)
    # every frame's second moment in the CSV matches the DCD (Angstrom -> a)
    for ts, row in zip(u.trajectory[::50], rows[::50]):
        assert second_moment(u.atoms.positions / 10.0) == pytest.approx(
            float(row["second_moment"]), rel=1e-5)
    t = mdtraj.load(str(out / "trajectory.dcd"), top=str(out / "topology.pdb"))
    np.testing.assert_allclose(t.xyz[-1], fin["positions"], atol=1e-5)  # mdtraj: nm = a
    assert fin["critical"]["frame"] < len(rows)
    assert fin["parameters"]["dv"] == 0.01 and "openmm" in fin["versions"]


def test_the_topology_carries_radii_and_contact_angles(tmp_path):
    """topology.pdb holds each sphere's contact angle (occupancy) and radius in Angstrom
    (B-factor), as VMD and MDAnalysis read them: ``%6.2f``, more decimals for small spheres;
    a value too wide for the column is left."""
    from omm_colloid.output import pdb_with_spheres
    c = Colloids((1.0, 1.3, 0.8, 1.0, 1.0), (30.0, 90.0, 150.0, 60.0, 90.0))
    dry(c, DryingSettings(seed=0, max_steps=3), out_dir=str(tmp_path))
    import MDAnalysis as mda
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u = mda.Universe(str(tmp_path / "topology.pdb"), str(tmp_path / "trajectory.dcd"))
    np.testing.assert_allclose(u.atoms.tempfactors / 10.0, c.radii)
    np.testing.assert_allclose(u.atoms.occupancies, c.contact_angles_deg)
    line = "HETATM    1 QC   COL A   1       2.843  -2.987  14.480  1.00  0.00          EP  \n"
    assert pdb_with_spheres(line, [1.0], [90.0])[54:66] == " 90.00 10.00"   # the usual %6.2f
    assert pdb_with_spheres(line, [2e5], [90.0])[54:66] == " 90.00  0.00"   # 2e6 A: left
    assert pdb_with_spheres(line, [0.00123], [150.0])[54:66] == "150.000.0123"
    # read back, a radius rounded by more than 0.1 % (below ~0.0005 a) is not taken
    from omm_colloid.output import PDB_FIELD_ERROR, pdb_field_error
    assert pdb_field_error(10.0 * 0.0123) < PDB_FIELD_ERROR < pdb_field_error(10.0 * 4e-4)


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "omm_colloid.cli", *args], cwd=cwd,
                          capture_output=True, text=True)


@pytest.mark.parametrize("args,needle", [
    (["-n", "1"], "-n"), (["-n", "x"], "-n"), (["--contact-angle", "0"], "--contact-angle"),
    (["--contact-angle", "180"], "--contact-angle"), (["--contact-angle", "nan"], "--contact-angle"),
    (["--contact-angle", "inf"], "--contact-angle"), (["-n", "2.5"], "-n"),
    (["-n", "3", "--contact-angles", "90,x,90"], "--contact-angles"),
    (["--dv", "0.5"], "--dv"), (["--dv", "0"], "--dv"), (["-n", "3", "--radii", "1,1"], "--radii"),
    (["--saddle-kick", "-1"], "--saddle-kick"), (["--saddle-kick", "x"], "--saddle-kick"),
    (["-n", "3", "--radii", "1,-1,1"], "--radii"),
    (["-n", "3", "--contact-angles", "90,90"], "--contact-angles"),
    (["-n", "3", "--contact-angles", "90,,90"], "--contact-angles: an empty item in '90,,90'"),
    (["--platform", "Nope"], "--platform"), (["--minimizer", "cg"], "--minimizer"),
    (["--minimizer", "newton", "--platform", "CPU"], "--minimizer newton: needs the Reference"),
    (["--minimizer", "newton", "--engine", "numpy"], "--minimizer newton: only for the openmm"),
    (["--threads", "0"], "--threads: must be a positive"), (["--threads", "x"], "--threads"),
    (["--threads", "2"], "--threads 2: N = 9 runs on the Reference platform"),
    (["--threads", "2", "--engine", "numpy"], "--threads 2: only for the openmm"),
    (["--seed", "-1"], "--seed: must be at least 0, got -1"),
    (["--seed", "x"], "--seed"),
    (["--bogus"], "omm-colloid dry: error: unrecognized arguments: --bogus"),
    # (these three had been tracebacks: OverflowError, ZeroDivisionError, a NaN eps)
    (["-n", "99999999999999999999999"], "-n: need at most 1000000 spheres"),
    (["-n", "4", "--radii", "1e-300,1,1,1"], "--radii: radii must lie in [1e-12, 1e+12] a, "
                                            "got 1e-300 (sphere 0)"),
    (["-n", "4", "--radii", "1,1,1,1e300"], "got 1e+300 (sphere 3)"),
    (["--resume="], "--resume: '' is no path"),   # (it had started a new run)
    (["--config="], "--config: '' is no path"),
    (["--resume", "x", "--start-above-critical", "2"],
     "--start-above-critical: a resumed run goes on from its checkpoint"),
    (["--engine", "evolver", "--engine-option", "line_points=100000000"],
     "Evolver option line_points: must lie in [3, 256]"),   # (a mesh that hung for hours)
])
def test_cli_bad_input(tmp_path, args, needle):
    p = _cli("dry", *args, "--out", "o", cwd=tmp_path)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr          # no usage block: the error line alone
    assert lines[0].startswith("omm-colloid") and " error: " in lines[0] and needle in lines[0]
    assert not (tmp_path / "o").exists()


def test_cli_platform_in_any_case(tmp_path, monkeypatch, capsys):
    """``dry --platform reference`` (or cpu, in a --config too) runs on that platform, and
    final.json records OpenMM's spelling; an unknown name is one line naming it and the
    valid ones (auto, and this machine's platforms), exit 2, no folder."""
    from omm_colloid.cli import main
    monkeypatch.chdir(tmp_path)
    assert main(["dry", "-n", "3", "--platform", "reference", "--max-steps", "2", "--out",
                 "o", "--quiet"]) == 1   # (failed: the cap before V_c)
    fin = json.loads((tmp_path / "o" / "final.json").read_text())
    assert fin["parameters"]["platform"] == "Reference" == fin["openmm"]["platform"]
    (tmp_path / "c.toml").write_text('platform = "cpu"\nn = 3\nmax_steps = 2\n')
    assert main(["dry", "--config", "c.toml", "--out", "c", "--quiet"]) == 1
    assert json.loads((tmp_path / "c" / "final.json").read_text())["parameters"][
        "platform"] == "CPU"
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(["dry", "-n", "3", "--platform", "nope", "--out", "x"])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1
    assert "--platform: 'nope' is not available (available: auto, Reference, CPU" in err[0]
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("platform, minimizer, hint", [
    ("CPU", "lbfgs", True), ("Reference", "lbfgs", False), ("Reference", "newton", False)])
def test_summary_of_an_unrelaxed_final_state(tmp_path, monkeypatch, capsys, platform,
                                             minimizer, hint):
    """A final state above its tolerance is named in the summary; on a single-precision
    platform with L-BFGS the line says how to relax in double precision."""
    import omm_colloid.protocol as protocol
    from omm_colloid.cli import main
    monkeypatch.setattr(protocol, "final_relaxation", lambda last, tol: {
        "max_force": 0.25, "tolerance": 0.125, "met": False})
    monkeypatch.chdir(tmp_path)
    main(["dry", "-n", "4", "--platform", platform, "--minimizer", minimizer, "--max-steps",
          "3", "--out", "o"])
    out = capsys.readouterr().out
    assert "final state NOT relaxed: largest force 0.25 gamma_D a, tolerance 0.125" in out
    assert ("--platform Reference or --minimizer newton relax in double precision" in out) == hint


def test_cli_empty_out_is_refused(tmp_path):
    # it had been taken as no --out: the run went to dry-N4-seed0/
    p = _cli("dry", "-n", "4", "--out", "", cwd=tmp_path)
    assert p.returncode == 2 and "--out: '' is no folder name" in p.stderr
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("scale", [1e-7, 0.01, 10.0, 1e5])
def test_spheres_of_another_size_dry_as_a_scaled_copy(scale):
    """Spheres of radius s dry as spheres of radius 1 scaled by s (protocol.scaled_settings:
    the kicks, tolerances and repulsion energy scale with the smallest radius): the same
    critical frame and frames, M / s^2 and V_c / s^3 equal, the same Hessian spectrum
    (gamma_D, scale-free; its finite-difference step scales too). With the fixed values of
    radius 1, a kick of 3e-4 a broke a cluster of spheres of 0.1 a and 0.01 a overlapped by
    78 %; with the geometry's fixed bounds 1e4 a crashed and 1e-7 a ended after one frame."""
    from omm_colloid.protocol import scaled_settings
    s = DryingSettings(seed=1)
    assert scaled_settings(s, Colloids.uniform(4, 90.0)) is s
    ref = dry(Colloids.uniform(4, 90.0), s)
    r = dry(Colloids((scale,) * 4, (90.0,) * 4), s)
    assert r.status == ref.status == "completed" and len(r.frames) == len(ref.frames)
    assert r.settings == s                              # final.json: the settings as given
    assert r.critical["frame"] == ref.critical["frame"]
    assert r.second_moment / scale ** 2 == pytest.approx(ref.second_moment, rel=1e-9)
    assert r.critical["volume"] / scale ** 3 == pytest.approx(ref.critical["volume"], rel=1e-9)
    assert r.max_overlap < 0.01
    assert r.stability["minimum"] and r.stability["lowest_eigenvalue"] == pytest.approx(
        ref.stability["lowest_eigenvalue"], rel=1e-3)


@pytest.mark.parametrize("scale", [0.1, 0.01])
def test_shaken_drying_of_small_spheres_reaches_the_same_critical_packing(scale):
    """``critical``'s stage 1 (a drying shaken by kicks of 0.02 a before V_c): six spheres of
    0.1 a and 0.01 a jam as the octahedron (90 deg) at V_c / s^3 of radius 1, every relaxation
    met. OpenMM's L-BFGS limits a line-search step to 1 nm: with nm = a, small spheres pushed
    apart after a kick flew several diameters and jammed at 29-56 deg; the Context now works
    in units of the smallest radius (OpenMMBackend)."""
    s = DryingSettings(seed=0, shake=0.02, stop_at_critical=True)
    ref = dry(Colloids.uniform(6, 90.0), s)
    r = dry(Colloids((scale,) * 6, (90.0,) * 6), s)
    assert ref.critical["min_angle_deg"] == pytest.approx(90.0, abs=0.01)
    assert r.critical["min_angle_deg"] == pytest.approx(90.0, abs=0.01)
    assert r.critical["volume"] / scale ** 3 == pytest.approx(ref.critical["volume"], rel=1e-6)
    assert r.relaxation["met"] and len(r.frames) == len(ref.frames)


def test_spheres_too_large_for_the_topology_are_refused(tmp_path):
    """Radii whose start droplet reaches beyond the 1e6 a that the PDB topology holds (its
    8-character coordinates): one line naming the radius, exit 2, no folder (dry and sweep);
    1e5 a still dries (test above)."""
    import subprocess
    import sys
    pdb = ("1e+06 a", "PDB topology")
    for sub_args, needles in [
            (["dry", "-n", "4", "--radii", "1e6,1e6,1e6,1e6"], pdb),
            # (the start's coverage search had ended in SciPy's "function value is NaN" and
            # RuntimeWarnings; now beyond the radii any run takes)
            (["dry", "-n", "4", "--radii", "1,1,1,1e300"], ("radii must lie in", "1e+300")),
            (["sweep", "-n", "4", "--radii-ratio", "1,1e6", "--workers", "1"], pdb)]:
        p = subprocess.run([sys.executable, "-m", "omm_colloid.cli", *sub_args, "--out", "o"],
                           capture_output=True, text=True, cwd=tmp_path)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1, p.stderr
        assert "--radii" in lines[0] and all(w in lines[0] for w in needles), lines[0]
        assert not (tmp_path / "o").exists()


def test_cli_out_that_cannot_be_a_folder(tmp_path):
    """``--out`` naming a file, or a folder under a file: one line naming it, exit 2, no files."""
    (tmp_path / "f").write_text("")
    for out, needle in [("f", "--out f: exists and is not a folder"),
                        ("f/sub", "--out f/sub: cannot create it (")]:
        for extra in ([], ["--overwrite"]):
            p = _cli("dry", "-n", "3", "--out", out, "--quiet", *extra, cwd=tmp_path)
            lines = p.stderr.strip().splitlines()
            assert p.returncode == 2 and len(lines) == 1 and needle in lines[0], p.stderr
    assert os.listdir(tmp_path) == ["f"] and (tmp_path / "f").read_text() == ""


def test_out_dir_problem(tmp_path):
    """The one check of ``--out`` that dry, paper and sweep share: it creates nothing."""
    from omm_colloid.output import out_dir_problem
    (tmp_path / "f").write_text("")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    new = tmp_path / "a" / "b"
    assert out_dir_problem(str(new)) is None and out_dir_problem(str(tmp_path / "full")) is None
    assert "exists and is not a folder" in out_dir_problem(str(tmp_path / "f"))
    assert f"({tmp_path / 'f'} is not a writable folder)" in out_dir_problem(str(tmp_path / "f/s"))
    assert "(use --overwrite)" in out_dir_problem(str(tmp_path / "full"), overwrite=False)
    assert out_dir_problem(str(tmp_path / "full"), overwrite=True) is None
    assert not (tmp_path / "a").exists()
    # an existing folder not writable (a read-only mount; root writes past chmod, so faked)
    import omm_colloid.output as output
    real = os.access
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(output.os, "access", lambda p, mode: False if os.path.samefile(
            p, tmp_path / "full") else real(p, mode))
        assert out_dir_problem(str(tmp_path / "full")) == (
            f"--out {tmp_path / 'full'}: cannot write into it (not a writable folder)")
        assert f"({tmp_path / 'full'} is not a writable folder)" in out_dir_problem(
            str(tmp_path / "full" / "new"))


def test_cli_start_from_another_run(tmp_path):
    """``--start-from DIR[:FRAME]`` / ``--start-above-critical X`` begin at a frame of an earlier
    run (its centres and droplet radius, recorded in final.json); every bad use: exit 2, one
    line naming the option, no files; a frame of other spheres (radii or contact angles:
    one check for every engine) is refused."""
    assert _cli("dry", "-n", "5", "--out", "base", "--quiet", cwd=tmp_path).returncode == 0
    base = json.loads((tmp_path / "base" / "final.json").read_text())
    rows = list(csv.DictReader(open(tmp_path / "base" / "frames.csv")))
    k = max(i for i, r in enumerate(rows) if float(r["volume"]) >= 2 * base["critical"]["volume"])
    p = _cli("dry", "-n", "5", "--start-from", "base", "--start-above-critical", "2", "--out", "o",
             "--quiet", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    fin = json.loads((tmp_path / "o" / "final.json").read_text())
    assert fin["start"]["frame"] == k and fin["start"]["from"] == str(tmp_path / "base")
    assert fin["start"]["droplet_radius"] == float(rows[k]["droplet_radius"])
    first = list(csv.DictReader(open(tmp_path / "o" / "frames.csv")))[0]
    assert float(first["volume"]) == pytest.approx(float(rows[k]["volume"]), rel=1e-12)
    # the last frame, far below V_c, is jammed already: no critical volume in that run
    p = _cli("dry", "-n", "5", "--start-from", "base", "--out", "below", cwd=tmp_path)
    fin = json.loads((tmp_path / "below" / "final.json").read_text())
    assert p.returncode == 0 and fin["critical"] is None and fin["start_below_critical"] is True
    assert fin["status"] == "completed" and "critical volume not in this run" in p.stdout
    assert "start_below_critical" not in json.loads((tmp_path / "o" / "final.json").read_text())
    p = _cli("dry", "-n", "5", "--start-from", "base:3", "--out", "o3", "--quiet", cwd=tmp_path)
    assert p.returncode == 0 and json.loads((tmp_path / "o3" / "final.json").read_text())[
        "start"]["frame"] == 3
    for args, needle in [
            (["--start-from", "nowhere"], "--start-from: nowhere is not a run folder"),
            (["-n", "6", "--start-from", "base"], "base has 5 spheres, this run 6"),
            (["--radii", "1,1,1,1,2", "--start-from", "base"],
             "base's sphere 4 has radius 1 a, this run's 2 a"),
            # other contact angles: the spheres of the frame sit at other distances (the
            # Evolver engine had meshed such a frame as a jammed one, OpenMM relaxed it)
            (["--contact-angle", "150", "--start-from", "base"],
             "base's sphere 0 has contact angle 90 deg, this run's 150 deg: start from a run "
             "of the same spheres"),
            (["--contact-angles", "90,90,90,30,90", "--engine", "evolver", "--start-from",
              "base"], "base's sphere 3 has contact angle 90 deg, this run's 30 deg"),
            (["--start-from", "base:9999"], "frame 9999: base has frames 0.."),
            (["--start-from", "base", "--start-above-critical", "-1"], "-1 is not a positive"),
            (["--start-from", "base", "--start-above-critical", "1e9"], "no frame of base"),
            (["--start-above-critical", "2"], "needs --start-from DIR"),
            (["--start-from", "base:3", "--start-above-critical", "2"], "not both"),
            (["--resume", "o", "--start-from", "base"], "a resumed run goes on")]:
        p = _cli("dry", "-n", "5", *args, "--out", "bad", "--quiet", cwd=tmp_path)
        last = p.stderr.strip().splitlines()[-1]
        assert p.returncode == 2 and needle in last and "Traceback" not in p.stderr, p.stderr
        assert not (tmp_path / "bad").exists()


def test_a_start_whose_droplet_holds_no_liquid_is_refused():
    """``dry(start=)`` with a droplet smaller than its spheres' lenses (a negative liquid
    volume) is refused in one line, before any frame, instead of a run ending at once."""
    from omm_colloid.protocol import check_start_volume
    c = Colloids.uniform(4, 90.0)
    pos = 1.5 * np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(3)
    assert check_start_volume(3.0, c) > 0
    with pytest.raises(ValueError, match="holds no liquid with these spheres"):
        dry(c, DryingSettings(), start=(pos, 0.3))


def test_cli_refuses_overwrite(tmp_path):
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "keep.txt").write_text("x")
    p = _cli("dry", "-n", "3", "--out", "o", "--quiet", cwd=tmp_path)
    assert p.returncode == 2 and "--overwrite" in p.stderr
    assert os.listdir(tmp_path / "o") == ["keep.txt"]


def test_overwrite_leaves_nothing_of_the_earlier_run(tmp_path):
    """``--overwrite`` over an earlier run: its files the new run does not write itself
    (``analyze``'s table, an Evolver run's kept surface and log, a checkpoint) are removed,
    and a file of the user's is kept."""
    from omm_colloid import evolver, protocol
    assert _cli("dry", "-n", "4", "--out", "o", "--quiet", cwd=tmp_path).returncode == 0
    assert _cli("analyze", "o", cwd=tmp_path).returncode == 0
    for name in ("evolver_failure.fe", "evolver_failure.log", "checkpoint.json",
                 *evolver.Backend.checkpoint_files, "keep.txt"):
        (tmp_path / "o" / name).write_text("earlier")
    p = _cli("dry", "-n", "3", "--out", "o", "--quiet", "--overwrite", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert sorted(os.listdir(tmp_path / "o")) == ["final.json", "frames.csv", "keep.txt",
                                                  "topology.pdb", "trajectory.dcd"]
    assert json.loads((tmp_path / "o" / "final.json").read_text())["n_particles"] == 3
    assert "analysis.csv" in protocol.EARLIER_RUN_FILES


def test_cli_runs_and_reports(tmp_path):
    p = _cli("dry", "-n", "3", "--out", "o", "--quiet", "--json", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    fin = json.loads(p.stdout)
    assert fin["second_moment"] == pytest.approx(4.0, rel=5e-3)
    assert sorted(os.listdir(tmp_path / "o")) == ["final.json", "frames.csv", "topology.pdb",
                                                  "trajectory.dcd"]


def test_a_drying_from_a_given_start(tmp_path):
    """``dry(start=(positions, R))`` begins the ramp there instead of at the random start: an
    octahedron placed on the interface of a droplet of radius 2 a dries into the octahedron;
    its first frame is at R = 2, and final.json records the start. Bad starts: one line."""
    from omm_colloid.geometry import DropletState

    col = Colloids.uniform(6, 90.0)
    e = np.vstack([np.eye(3), -np.eye(3)])
    d = DropletState(2.0, col.a, col.theta_deg).d[0]
    out = tmp_path / "r"
    r = dry(col, DryingSettings(seed=0), out_dir=str(out), start=(e * d, 2.0))
    assert r.status == "completed"
    assert r.frames[0]["droplet_radius"] == 2.0
    assert r.second_moment == pytest.approx(12.0, rel=5e-3)
    assert len(contact_pairs(r.positions, col.a)) == 12
    fin = json.loads((out / "final.json").read_text())
    assert fin["start"]["droplet_radius"] == 2.0
    np.testing.assert_array_equal(fin["start"]["positions"], e * d)
    with pytest.raises(ValueError, match=r"start positions: shape \(5, 3\), need finite \(6, 3\)"):
        dry(col, DryingSettings(), start=(e[:5], 2.0))
    with pytest.raises(ValueError, match=r"start droplet radius: must be above 0, got -1.0"):
        dry(col, DryingSettings(), start=(e, -1.0))


def _interrupting(base, at):
    """A subclass of the backend class ``base`` that sends its process one SIGINT during its
    ``at``-th relaxation (a clean stop after that step)."""
    import signal

    class StopAt(base):
        calls = 0

        def relax(self):
            StopAt.calls += 1
            if StopAt.calls == at:
                os.kill(os.getpid(), signal.SIGINT)
            return super().relax()
    return StopAt


def test_a_started_run_interrupted_and_resumed_keeps_its_start(tmp_path):
    """A run begun with ``start=`` and stopped by SIGINT writes the start into checkpoint.json;
    the resumed run's final.json records the same start, and it ends as the straight run."""
    from omm_colloid.geometry import DropletState
    from omm_colloid.protocol import OpenMMBackend

    StopAt = _interrupting(OpenMMBackend, 20)
    col = Colloids.uniform(6, 90.0)
    s = DryingSettings(seed=0)
    e = np.vstack([np.eye(3), -np.eye(3)]) + 0.01 * np.arange(18).reshape(6, 3) / 18
    start = (e * DropletState(2.0, col.a, col.theta_deg).d[0], 2.0, {"from": "test"})
    straight = dry(col, s, out_dir=str(tmp_path / "a"), start=start)
    cut = dry(col, s, out_dir=str(tmp_path / "b"), start=start, backend=StopAt(col, s))
    assert cut.status == "interrupted" and 0 < len(cut.frames) < len(straight.frames)
    ck = json.loads((tmp_path / "b" / "checkpoint.json").read_text())
    assert ck["start"]["from"] == "test" and ck["start"]["droplet_radius"] == 2.0
    resumed = dry(col, s, out_dir=str(tmp_path / "b"), resume=True)
    assert resumed.status == "completed" and len(resumed.frames) == len(straight.frames)
    assert resumed.second_moment == pytest.approx(straight.second_moment, rel=1e-6)
    fa = json.loads((tmp_path / "a" / "final.json").read_text())
    fb = json.loads((tmp_path / "b" / "final.json").read_text())
    assert fb["start"] == fa["start"] and fb["start"]["from"] == "test"
    np.testing.assert_array_equal(fb["start"]["positions"], start[0])


def test_spheres_off_the_droplet_are_recorded(tmp_path, tetrahedron_run):
    """frames.csv's off_droplet is max_i(||r_i| - R| - a_i), and final.json counts the frames
    where it is positive: at 170 deg a sphere can move out only ~0.015 a before its surface
    leaves the droplet's, and after V_c the shrinking droplet leaves the jammed spheres (the
    physics review measured 458 of 873 frames from frame 415, up to 0.176 a); at 90 deg the
    tetrahedron never leaves it. A run written before the column resumes with it added."""
    import math
    from omm_colloid.geometry import DropletState
    from omm_colloid.protocol import OpenMMBackend, read_frames
    r90, out90 = tetrahedron_run
    fin90 = json.loads((out90 / "final.json").read_text())
    assert fin90["off_droplet"] == {"frames": 0, "first_frame": None, "max": None}
    assert max(f["off_droplet"] for f in r90.frames) < 0.0
    col = Colloids.uniform(4, 170.0)
    r = dry(col, DryingSettings(seed=1), out_dir=str(tmp_path / "a"))
    fin = json.loads((tmp_path / "a" / "final.json").read_text())
    off = fin["off_droplet"]
    assert off["frames"] > 0 and off["first_frame"] > fin["critical"]["frame"]
    assert off["frames"] == sum(f["off_droplet"] > 0 for f in r.frames)
    assert off["max"] == max(f["off_droplet"] for f in r.frames) > 0.01
    last = r.frames[-1]                                         # the column's formula
    dist = np.linalg.norm(r.positions, axis=1)
    assert last["off_droplet"] == pytest.approx(np.max(np.abs(dist - last["droplet_radius"]) - 1.0),
                                                abs=1e-9)
    # at the first step the spheres sit at d_i(R) = R + 0.985 a, inside the reach
    st = DropletState(r.frames[0]["droplet_radius"], col.a, col.theta_deg)
    assert r.frames[0]["off_droplet"] == pytest.approx(float(np.max(st.d - st.R - 1.0)), abs=1e-6)
    # an interrupted run of the format before the column, resumed
    s = DryingSettings(seed=1)
    straight = dry(Colloids.uniform(5, 90.0), s, out_dir=str(tmp_path / "s"))
    cut = dry(Colloids.uniform(5, 90.0), s, out_dir=str(tmp_path / "c"),
              backend=_interrupting(OpenMMBackend, 30)(Colloids.uniform(5, 90.0), s))
    assert cut.status == "interrupted"
    path = tmp_path / "c" / "frames.csv"
    lines = path.read_text().splitlines()
    path.write_text("".join(",".join(line.split(",")[:-1]) + "\r\n" for line in lines))
    assert "off_droplet" not in path.read_text()
    resumed = dry(Colloids.uniform(5, 90.0), s, out_dir=str(tmp_path / "c"), resume=True)
    assert resumed.status == "completed" and resumed.second_moment == straight.second_moment
    rows = read_frames(str(tmp_path / "c"))
    assert len(rows) == len(straight.frames) and "off_droplet" in rows[0]
    n_old = sum(math.isnan(f["off_droplet"]) for f in rows)
    assert 0 < n_old < len(rows)
    assert [f["off_droplet"] for f in rows[n_old:]] == [f["off_droplet"]
                                                       for f in straight.frames[n_old:]]


def test_a_resumed_run_stopped_hard_in_its_first_step_keeps_its_checkpoint(tmp_path):
    """A second signal (Python's KeyboardInterrupt) during the first relaxation of a resumed
    run: before, the run died in its own cleanup (``last_step`` unset, an UnboundLocalError
    traceback); now it ends "interrupted" with the checkpoint it was resumed from untouched,
    and resuming again still ends as the straight run."""
    from omm_colloid.protocol import OpenMMBackend

    class Raise(OpenMMBackend):
        def relax(self):
            raise KeyboardInterrupt

    StopAt = _interrupting(OpenMMBackend, 10)   # one SIGINT: a clean stop

    col, s = Colloids.uniform(5, 90.0), DryingSettings(seed=0)
    straight = dry(col, s, out_dir=str(tmp_path / "a"))
    out = tmp_path / "b"
    assert dry(col, s, out_dir=str(out), backend=StopAt(col, s)).status == "interrupted"
    ck = (out / "checkpoint.json").read_bytes()
    with pytest.raises(KeyboardInterrupt):
        dry(col, s, out_dir=str(out), resume=True, backend=Raise(col, s))
    assert (out / "checkpoint.json").read_bytes() == ck
    assert json.loads((out / "final.json").read_text())["status"] == "interrupted"
    resumed = dry(col, s, out_dir=str(out), resume=True)
    assert resumed.status == "completed" and len(resumed.frames) == len(straight.frames)
    assert resumed.second_moment == pytest.approx(straight.second_moment, rel=1e-6)


def test_handing_a_run_to_the_openmm_engine_again_changes_nothing(tmp_path):
    """runs/evolver_handoff.py on an OpenMM run (the same files as an Evolver run's): every
    frame dried on from ends in that run's cluster, and the first relaxation of a relaxed
    frame moves it by no more than the DCD's rounding."""
    run = tmp_path / "run"
    dry(Colloids.uniform(5, 90.0), DryingSettings(seed=3), out_dir=str(run))
    script = os.path.join(os.path.dirname(__file__), "..", "runs", "evolver_handoff.py")
    out = tmp_path / "handoff"
    shown = subprocess.run([sys.executable, script, str(run), "--frames", "20,-1",
                            "--out", str(out)], capture_output=True, text=True, check=True).stdout
    assert "rmsd to OpenMM's own 0.0000" in shown
    rows = list(csv.DictReader(open(out / "handoff.csv")))
    assert [int(r["frame"]) for r in rows][0] == 20 and len(rows) == 2
    for row in rows:
        assert row["status"] == "completed"
        assert float(row["rmsd_to_openmm"]) < 1e-3 and float(row["rmsd_to_evolver"]) < 1e-3
        assert float(row["first_relax_rmsd"]) < 1e-4
    bad = subprocess.run([sys.executable, script, str(run), "--frames", "99999", "--out",
                          str(tmp_path / "x")], capture_output=True, text=True)
    assert bad.returncode != 0 and "--frames 99999: the run has frames 0.." in bad.stderr
    assert "Traceback" not in bad.stderr


def test_the_end_test_replayed_on_the_stored_frames_fires_where_the_run_ended(tetrahedron_run):
    """``protocol.replay_end_test`` on the DCD frames (``runs/end_test_replay.py``) finds the
    anchor the run named and fires at its last frame; with twice the volume ratio it does not
    fire, and the factor it reports is the one the run reached."""
    from omm_colloid.analysis import load_run_frames
    from omm_colloid.protocol import replay_end_test

    r, out = tetrahedron_run
    assert r.end_reason.startswith("packing unchanged since frame")
    rows, u = load_run_frames(str(out))
    pos = np.array([ts.positions / 10.0 for ts in u.trajectory])
    vol = np.array([float(row["volume"]) for row in rows])
    s = r.settings
    rep = replay_end_test(pos, vol, r.critical["frame"], s.end_tol, s.end_volume_ratio)
    assert rep["ended_at"] == len(rows) - 1
    assert r.end_reason == f"packing unchanged since frame {rep['anchors'][-1][0]}"
    assert s.end_volume_ratio < rep["factor"] < s.end_volume_ratio / (1 - s.dv)
    twice = replay_end_test(pos, vol, r.critical["frame"], s.end_tol, 2 * s.end_volume_ratio)
    assert twice["ended_at"] is None and twice["factor"] == pytest.approx(rep["factor"])


def test_end_test_replay_on_damaged_runs_names_the_file(tetrahedron_run, tmp_path):
    """runs/end_test_replay.py: a run whose frames.csv was emptied or cut after V_c, or whose
    DCD is garbage: one line on stderr, ``end_test_replay.py: error: ...``, naming what is
    wrong in each, exit 2, no traceback, nothing replayed or written (they had been "0
    frames" with exit 0, a replay of the frames left with exit 0, and "not a run folder
    (None: None)"; then lines on stdout beside the intact run's replay); the intact run alone
    is replayed."""
    import shutil
    r, out = tetrahedron_run
    script = os.path.join(os.path.dirname(__file__), "..", "runs", "end_test_replay.py")
    for name in ("empty", "cut", "garbage"):
        shutil.copytree(out, tmp_path / name)
    (tmp_path / "empty" / "frames.csv").write_text("")
    rows = (out / "frames.csv").read_text().splitlines(keepends=True)
    (tmp_path / "cut" / "frames.csv").write_text("".join(rows[:-5]))   # after V_c: was replayed
    (tmp_path / "garbage" / "trajectory.dcd").write_bytes(b"garbage")
    js = tmp_path / "r.json"
    p = subprocess.run([sys.executable, script, str(out), str(tmp_path / "empty"),
                        str(tmp_path / "cut"), str(tmp_path / "garbage"), "--json", str(js)],
                       capture_output=True, text=True)
    lines = p.stderr.splitlines()
    assert p.returncode == 2 and len(lines) == 1 and p.stdout == "", p.stderr
    assert not js.exists()
    empty, cut, garbage = lines[0].split("; ")
    assert empty == (f"end_test_replay.py: error: {tmp_path / 'empty' / 'frames.csv'} holds 0 "
                     f"frames, final.json records {len(r.frames)}")
    assert cut == (f"{tmp_path / 'cut' / 'frames.csv'} holds {len(r.frames) - 5} frames, "
                   f"final.json records {len(r.frames)}")
    assert garbage.startswith(f"{tmp_path / 'garbage' / 'trajectory.dcd'} is not readable")
    p = subprocess.run([sys.executable, script, str(out), "--json", str(js)],
                       capture_output=True, text=True)
    assert p.returncode == 0 and not p.stderr, p.stderr
    assert "the test fires at frame" in p.stdout.splitlines()[1]
    assert json.loads(js.read_text())[0]["run"] == str(out)


def test_the_end_test_with_closed_contacts_ignores_uneven_squeezing_but_not_a_rearrangement():
    """Synthetic frames of the Evolver engine's case (sessions 16-18): a rigid octahedron whose
    six spheres are pulled in unevenly, more each 1 % volume step (overlaps growing to ~6e-3
    of d0). The raw scale-free test re-anchors on that drift and never sees V halve; with the
    contacts closed it fires at the halving (V < V_anchor / 2, frame 69). A real change (one
    sphere lifted off its four neighbours at frame 20) still moves the anchor there; a gap
    within the contact tolerance (1 % of d0) would be closed, i.e. not seen as change."""
    from omm_colloid.protocol import replay_end_test

    octa = np.vstack([np.eye(3), -np.eye(3)]) * 2 ** 0.5
    weights = np.linspace(0.5, 1.5, 6)[:, None]
    vol = 100.0 * 0.99 ** np.arange(150)
    frames = np.array([octa * (1.0 - 6e-5 * k * weights) for k in range(150)])
    raw = replay_end_test(frames, vol, 0, 1e-3, 2.0)
    assert raw["ended_at"] is None and len(raw["anchors"]) > 2
    closed = replay_end_test(frames, vol, 0, 1e-3, 2.0, radii=1.0)
    assert [a[0] for a in closed["anchors"]] == [0] and closed["ended_at"] == 69
    opened = frames.copy()
    opened[20:, 0] = 1.03 * octa[0]   # sphere 0 out by 0.042 a: its four contacts open 1.5 %
    moved = replay_end_test(opened, vol, 0, 1e-3, 2.0, radii=1.0)
    assert [a[0] for a in moved["anchors"]] == [0, 20] and moved["ended_at"] == 20 + 69


def test_the_end_test_on_rigid_packings_waits_out_a_floppy_plateau():
    """N = 5 at 30 deg with the Evolver engine (session 20): the floppy square pyramid stays
    unchanged from V_c for more than a halving, then folds into the rigid triangular
    bipyramid. Synthetic frames of that: with any packing allowed the test fires on the
    pyramid (frame 69); on rigid packings only it waits, re-anchors on the bipyramid (frame
    80) and fires a halving later (frame 149); a rigid packing alone ends as before."""
    from omm_colloid.protocol import replay_end_test

    r = 1.0 / np.sin(np.pi / 4)
    sq = np.array([[r, 0, 0], [-r, 0, 0], [0, r, 0], [0, -r, 0], [0, 0, np.sqrt(4 - r * r)]])
    t = 2 / np.sqrt(3)
    tbp = np.array([[t, 0, 0], [-t / 2, t * np.sqrt(3) / 2, 0], [-t / 2, -t * np.sqrt(3) / 2, 0],
                    [0, 0, np.sqrt(4 - t * t)], [0, 0, -np.sqrt(4 - t * t)]])
    vol = 100.0 * 0.99 ** np.arange(160)
    frames = np.array([sq] * 80 + [tbp] * 80)
    anyp = replay_end_test(frames, vol, 0, 1e-3, 2.0, radii=1.0)
    assert anyp["ended_at"] == 69
    rigid = replay_end_test(frames, vol, 0, 1e-3, 2.0, radii=1.0, rigid_radii=1.0)
    assert [a[0] for a in rigid["anchors"]] == [0, 80] and rigid["ended_at"] == 80 + 69
    raw = replay_end_test(frames, vol, 0, 1e-3, 2.0, rigid_radii=1.0)
    assert raw["ended_at"] == 149
    only_tbp = replay_end_test(frames[80:], vol[80:], 0, 1e-3, 2.0, radii=1.0, rigid_radii=1.0)
    assert only_tbp["ended_at"] == 69


def test_final_json_says_whether_the_last_frame_met_the_force_tolerance(tmp_path):
    """``relaxation``: the last frame's largest force against the tolerance of its step."""
    r = dry(Colloids.uniform(4, 90.0), DryingSettings(), out_dir=str(tmp_path / "ok"))
    rx = json.loads((tmp_path / "ok" / "final.json").read_text())["relaxation"]
    assert rx == r.relaxation and rx["met"] and rx["tolerance"] == 1e-4
    assert rx["max_force"] == r.frames[-1]["max_force"] < 1e-4
    # one L-BFGS iteration per step cannot relax a step: the result says so
    r = dry(Colloids.uniform(6, 90.0), DryingSettings(max_iterations=1, max_relax_rounds=1,
                                                      stop_at_critical=True))
    assert r.relaxation["met"] is False and r.relaxation["max_force"] > 1e-4
    assert r.relaxation["max_force"] == r.frames[-1]["max_force"]


def test_spheres_of_another_size_interrupted_and_resumed(tmp_path):
    """A drying of spheres of 0.5 a stopped after 100 frames (``dry(should_stop=)``) and
    resumed from its checkpoint ends as the straight run, with the OpenMM Context in units of
    the smallest radius."""
    c = Colloids((0.5,) * 5 + (0.7,), (90.0,) * 6)
    s = DryingSettings(seed=2)
    straight = dry(c, s)
    seen = []

    def stop():
        seen.append(1)
        return len(seen) > 100

    cut = dry(c, s, out_dir=str(tmp_path / "r"), should_stop=stop)
    assert cut.status == "interrupted" and 50 < len(cut.frames) < len(straight.frames)
    # in units of L, checkpoint.json's positions alone: no OpenMM checkpoint (an earlier
    # version's, in units of a, would load positions and eps_rep of another scale)
    assert (tmp_path / "r" / "checkpoint.json").exists()
    assert not (tmp_path / "r" / "checkpoint.chk").exists()
    resumed = dry(c, s, out_dir=str(tmp_path / "r"), resume=True)
    assert resumed.status == "completed" and len(resumed.frames) == len(straight.frames)
    assert resumed.second_moment == pytest.approx(straight.second_moment, rel=1e-6)


@pytest.mark.parametrize("n,theta,seed", [(4, 90.0, 1), (6, 90.0, 2), (12, 90.0, 0),
                                          (4, 30.0, 1), (6, 150.0, 1)])
def test_critical_volume_of_a_drying_against_the_best_known_packing(n, theta, seed):
    """The drying's critical volume (the first step with a sphere 1e-3 a off the interface)
    lies within two 1 % volume steps below V_c of the best-known packing (the tetrahedron,
    octahedron, icosahedron: the circles of influence touch at the Tammes angle, R_c, V(R_c))
    and its packing is that one."""
    from omm_colloid.geometry import critical_volume
    from omm_colloid.packing import reference_angle_deg
    r = dry(Colloids.uniform(n, theta), DryingSettings(seed=seed, stop_at_critical=True))
    vc = critical_volume(reference_angle_deg(n), n, contact_angle_deg=theta)
    assert 0.99 ** 2 <= r.critical["volume"] / vc <= 1.0
    assert r.critical["min_angle_deg"] == pytest.approx(reference_angle_deg(n), abs=1e-3)


def test_the_ramp_ends_when_the_liquid_is_gone_or_the_linear_law_fails():
    """The two ends of the ramp besides the unchanged packing. N = 9 at 30 deg: the volume
    falls below 1e-3 V_c (``liquid_gone_fraction``) before its packing stays unchanged for a
    hundredfold fall, and the last frame is the last step above it. N = 2 at 90 deg: the
    pair never jams, and the ramp ends where one more step would bring cos(beta) below 0.05
    (``min_cos_beta``), the last frame still above it."""
    from omm_colloid.geometry import DropletState, radius_from_volume
    s = DryingSettings(seed=1)
    r = dry(Colloids.uniform(9, 30.0), s)
    v = r.frames[-1]["volume"] / r.critical["volume"]
    assert r.end_reason == "liquid gone" and s.liquid_gone_fraction <= v
    assert v * (1.0 - s.dv) < s.liquid_gone_fraction
    r2 = dry(Colloids.uniform(2, 90.0), s)
    assert r2.status == "completed" and r2.end_reason.startswith("linear law invalid")
    last = r2.frames[-1]
    a, th = np.ones(2), np.full(2, 90.0)
    assert DropletState(last["droplet_radius"], a, th).cos_beta.min() >= s.min_cos_beta
    R_next = radius_from_volume(last["volume"] * (1.0 - s.dv), a, th, last["droplet_radius"])
    assert DropletState(R_next, a, th).cos_beta.min() < s.min_cos_beta


def test_cli_more_threads_than_cpus_is_a_note(tmp_path):
    """``--threads`` above the CPUs this process may use runs (a config may be written for
    another machine) but says so: 1000 threads on 2 cores had turned a 4-sphere drying of
    seconds into more than ten minutes, silently."""
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    # 20 steps: the run goes on (a complete one took ~1 min here, the threads oversubscribed)
    p = _cli("dry", "-n", "3", "--threads", str(cpus + 1), "--platform", "CPU", "--quiet",
             "--max-steps", "20", "--out", "o", cwd=tmp_path)
    assert p.returncode == 1, p.stderr          # (the cap of 20 steps, before V_c)
    assert p.stderr.splitlines()[0] == (
        f"omm-colloid: note: --threads {cpus + 1} is more than the {cpus} CPUs this process "
        f"may use; the run goes on, slower than --threads {cpus}")
    fin = json.loads((tmp_path / "o" / "final.json").read_text())
    assert fin["end_reason"] == "max_steps reached before the critical volume"
    assert fin["n_frames"] == 21


def test_progress_bar_counts_frames_and_shows_the_last_frames_values(tmp_path, capsys,
                                                                       monkeypatch):
    """The bar's M and V are those of the frame it counts (they had lagged one step behind:
    update() drew the postfix before it was set, so a 10 s step of a large run showed the
    step before), and its unit is the frame, as in 'after 4 frames'. Every update drawn here,
    as a large run's slow steps are."""
    import functools
    import re

    import tqdm
    monkeypatch.setattr(tqdm, "tqdm", functools.partial(tqdm.tqdm, mininterval=0, miniters=1))
    res = dry(Colloids((1.0,) * 4, (90.0,) * 4), DryingSettings(max_steps=3),
              out_dir=str(tmp_path / "r"), progress=True)
    err = capsys.readouterr().err
    shown = re.findall(r"(\d+)frame \[[^\]]*, M=([0-9.]+), V=([0-9.e+]+)", err)
    assert len(shown) >= 3 and len(res.frames) == 4
    for count, m, v in shown:
        row = res.frames[int(count) - 1]
        assert float(m) == pytest.approx(row["second_moment"], abs=1e-4)
        assert float(v) == pytest.approx(row["volume"], rel=1e-3)
    assert shown[-1][0] == "4"


def test_version_names_the_package_and_what_it_runs_on(capsys):
    """omm-colloid --version: one line, exit 0, the package's version and OpenMM's, NumPy's
    and Python's (what a bug report needs), before any subcommand is asked for."""
    import platform
    import numpy
    import openmm
    import omm_colloid
    from omm_colloid.cli import main
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    out = capsys.readouterr().out.splitlines()
    assert e.value.code == 0 and out == [
        f"omm-colloid {omm_colloid.__version__} (OpenMM {openmm.__version__}, NumPy "
        f"{numpy.__version__}, Python {platform.python_version()})"]
