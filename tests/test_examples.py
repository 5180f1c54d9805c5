"""Every script in examples/ runs (small cases) and writes what it promises."""
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _run(tmp_path, script, *args, timeout=120):
    proc = subprocess.run([sys.executable, str(EXAMPLES / script), *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc.stdout


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_every_example_is_tested():
    scripts = {p.name for p in EXAMPLES.glob("*.py")}
    assert scripts == {"dry_droplet.py", "own_simulation.py", "mixed_wettability.py",
                       "sweep_seeds.py"}


def test_dry_droplet(tmp_path):
    pytest.importorskip("matplotlib")
    out = _run(tmp_path, "dry_droplet.py", "-n", "9", "--out", "d9")
    png = tmp_path / "d9" / "m_vs_volume.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    final = json.loads((tmp_path / "d9" / "run" / "final.json").read_text())
    assert final["status"] == "completed"
    assert final["second_moment"] == pytest.approx(25.899, rel=2e-4)   # paper Table 2, N = 9
    assert "final second moment" in out


def test_own_simulation(tmp_path):
    out = _run(tmp_path, "own_simulation.py", "-n", "6", "--dv", "0.02", "--out", "own")
    rows = _rows(tmp_path / "own" / "second_moment.csv")
    assert len(rows) > 100
    vols = [float(r["volume"]) for r in rows]
    assert all(b < a for a, b in zip(vols, vols[1:]))
    assert float(rows[-1]["second_moment"]) == pytest.approx(12.0, rel=2e-3)  # octahedron
    assert int(rows[-1]["n_contacts"]) == 12
    assert "M = 12.0" in out


def test_mixed_wettability(tmp_path):
    _run(tmp_path, "mixed_wettability.py", "-n", "6", "--n1", "2", "--out", "mix")
    s = json.loads((tmp_path / "mix" / "summary.json").read_text())
    assert s["status"] == "completed" and s["angles_deg"] == [160.0] * 2 + [20.0] * 4
    assert os.path.isfile(tmp_path / "mix" / "run" / "trajectory.dcd")
    # psi(20 deg) > psi(160 deg) holds at any droplet radius (d_i grows with theta): it says
    # nothing of the run. The run's own critical frame must: the wetting spheres (20 deg) sit
    # deeper in the droplet, every sphere at its d_i(R_c), and the closest pair touching.
    import numpy as np
    from omm_colloid.geometry import DropletState
    fin = json.loads((tmp_path / "mix" / "run" / "final.json").read_text())
    crit = fin["critical"]
    assert crit["droplet_radius"] == pytest.approx(s["critical_radius"], rel=1e-12)
    pos = np.asarray(crit["positions"])
    r = np.linalg.norm(pos, axis=1)
    assert r[2:].max() < r[:2].min()
    st = DropletState(s["critical_radius"], np.ones(6), s["angles_deg"])
    np.testing.assert_allclose(r, st.d, rtol=1e-2)
    np.testing.assert_allclose(np.rad2deg(st.psi[[0, -1]]),
                               [s["psi_deg_at_critical"]["160"], s["psi_deg_at_critical"]["20"]],
                               rtol=1e-12)
    i, j = np.triu_indices(6, 1)
    gap = np.linalg.norm(pos[i] - pos[j], axis=1) / 2.0 - 1.0
    assert abs(gap.min()) < 1e-2                # jammed: the closest spheres touch
    assert s["final_second_moment"] < s["critical_second_moment"]


def test_sweep_seeds(tmp_path):
    _run(tmp_path, "sweep_seeds.py", "-n", "5", "--seeds", "2", "--out", "sw")
    rows = _rows(tmp_path / "sw" / "sweep.csv")
    assert [r["seed"] for r in rows] == ["0", "1"]
    # seed 0 against itself is True whatever compare_packings does: check seed 1, which
    # dries into the same bipyramid (M asserted below), and its rmsd
    assert rows[1]["same_as_seed0"] == "True" and float(rows[1]["rmsd_to_seed0"]) < 1e-3
    for r in rows:
        assert r["status"] == "completed"
        assert float(r["final_second_moment"]) == pytest.approx(9.333, abs=0.01)  # Table 2


def test_mixed_wettability_of_one_kind_is_the_single_wettability_run(tmp_path):
    """``-n 5 --n1 5``: every sphere at --angle1 is a valid run, the single-wettability
    reference (the same drying as the API's with five spheres at 160 deg), its summary's psi
    of the absent kind null; --n1 above -n is one line naming both values, nothing written."""
    _run(tmp_path, "mixed_wettability.py", "-n", "5", "--n1", "5", "--out", "one")
    s = json.loads((tmp_path / "one" / "summary.json").read_text())
    assert s["status"] == "completed" and s["angles_deg"] == [160.0] * 5
    assert s["psi_deg_at_critical"]["20"] is None and s["psi_deg_at_critical"]["160"] > 0
    import omm_colloid as oc
    r = oc.dry(oc.Colloids.uniform(5, 160.0), oc.DryingSettings(seed=0))
    assert s["final_second_moment"] == r.second_moment
    proc = subprocess.run([sys.executable, str(EXAMPLES / "mixed_wettability.py"), "-n", "5",
                           "--n1", "6", "--out", "x"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "--n1: 6 spheres at --angle1 is more than the 5 of -n (give 0 to 5)" in lines[0]
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("script", ["dry_droplet.py", "own_simulation.py",
                                    "mixed_wettability.py", "sweep_seeds.py"])
def test_example_refuses_a_file_as_out(tmp_path, script):
    """--out naming a file: one line naming it, exit 2, the file left as it was."""
    (tmp_path / "f").write_text("mine\n")
    proc = subprocess.run([sys.executable, str(EXAMPLES / script), "-n", "3", "--out", "f"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "--out f: exists and is not a folder" in lines[0]
    assert (tmp_path / "f").read_text() == "mine\n" and os.listdir(tmp_path) == ["f"]


@pytest.mark.parametrize("script", ["dry_droplet.py", "own_simulation.py",
                                    "mixed_wettability.py", "sweep_seeds.py"])
@pytest.mark.parametrize("out", ["", "run"])
def test_example_refuses_an_empty_out_or_a_run_folder(tmp_path, script, out):
    """--out "" (it had written into the working folder) or the folder of a drying run (the
    example's files had been mixed with that run's): one line, exit 2, nothing written."""
    run = tmp_path / "run"
    run.mkdir()
    for f in ("final.json", "trajectory.dcd"):
        (run / f).write_text("theirs\n")
    proc = subprocess.run([sys.executable, str(EXAMPLES / script), "-n", "3", "--out", out],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert ("--out: give a folder" if not out else "--out run: holds a drying run") in lines[0]
    assert sorted(os.listdir(tmp_path)) == ["run"]
    assert sorted(os.listdir(run)) == ["final.json", "trajectory.dcd"]


@pytest.mark.parametrize("script", ["dry_droplet.py", "own_simulation.py",
                                    "mixed_wettability.py", "sweep_seeds.py"])
def test_example_refuses_too_many_spheres(tmp_path, script):
    """-n above system.MAX_SPHERES (it had been a ValueError traceback from Colloids, exit 1):
    one line, exit 2, nothing written."""
    proc = subprocess.run([sys.executable, str(EXAMPLES / script), "-n", "2000000",
                           "--out", "o"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=120)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "argument -n: need an integer in 2..1000000, got 2000000" in lines[0]
    assert os.listdir(tmp_path) == []
