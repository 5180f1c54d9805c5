"""MDAnalysis analyses of runs, the packing comparison and the ``analyze`` command."""
import csv
import json
import os
import re
import warnings

import MDAnalysis as mda
import numpy as np
import pytest
from MDAnalysis.coordinates.memory import MemoryReader
from scipy.spatial.transform import Rotation

from omm_colloid.analysis import AngularPacking, Contacts, SecondMoment, analyze_run
from omm_colloid.cli import main
from omm_colloid.comparison import compare_packings, pair_distance_fingerprint
from omm_colloid.packing import (close_contacts, contact_pairs, is_rigid, load_reference_packing,
                                 second_moment, second_moment_at_contact, shape_distance)
from omm_colloid.protocol import DryingSettings, dry
from omm_colloid.system import Colloids


def universe(frames_a):
    """In-memory Universe from frames in units of a (stored, like a DCD, in Angstrom)."""
    frames = np.asarray(frames_a, float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u = mda.Universe.empty(frames.shape[1], trajectory=True)
    u.load_new((10.0 * frames).astype(np.float32), format=MemoryReader)
    return u


TRIANGLE = np.array([[0, 0, 0], [2, 0, 0], [1, 3 ** 0.5, 0]], float)
TETRA = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) / 2 ** 0.5  # edge 2
OCTA = np.vstack([np.eye(3), -np.eye(3)]) * 2 ** 0.5                                 # edge 2


@pytest.mark.parametrize("cluster, m", [(TRIANGLE, 4.0), (TETRA, 6.0), (OCTA, 12.0)])
def test_second_moment_at_contact_closes_open_or_overlapped_contacts(cluster, m):
    """The regular clusters 0.4 % open (the Evolver engine's tetrahedron at 150 deg: M 6.048)
    or 0.05 % overlapped give their touching M back; without contacts, nan; radii 2 scale."""
    for f in (1.004, 0.9995):
        assert second_moment(f * cluster) == pytest.approx(m * f * f, rel=1e-12)
        assert second_moment_at_contact(f * cluster, 1.0) == pytest.approx(m, rel=1e-12)
    assert np.isnan(second_moment_at_contact(1.05 * cluster, 1.0))
    assert second_moment_at_contact(2.01 * cluster, 2.0) == pytest.approx(4 * m, rel=1e-12)


def _bipyramid():
    """The pentagonal bipyramid of unit spheres: a ring of 5 touching, two apexes; 15 contacts."""
    r = 1.0 / np.sin(np.pi / 5)
    ring = [[r * np.cos(0.4 * np.pi * k), r * np.sin(0.4 * np.pi * k), 0.0] for k in range(5)]
    h = np.sqrt(4.0 - r * r)
    return np.array(ring + [[0, 0, h], [0, 0, -h]])


@pytest.mark.parametrize("cluster", [TETRA, OCTA, _bipyramid()], ids=["tetra", "octa", "bipyr"])
def test_close_contacts_removes_uneven_compression_of_a_rigid_packing(cluster):
    """Each sphere pulled in by its own 1-3e-3 (overlaps like the Evolver engine's loaded
    contacts): a scale-free shape change of ~4e-4 that closing the contacts takes back to the
    hard packing (1e-7), every contact at d0 = 2 to 1e-9, rotated or not."""
    rng = np.random.default_rng(1)
    squeezed = cluster * (1.0 - 1e-3 * (1.0 + 2.0 * rng.random((len(cluster), 1))))
    squeezed = Rotation.random(random_state=2).apply(squeezed) + [3.0, -1.0, 0.5]
    assert shape_distance(cluster, squeezed) > 2e-4
    closed = close_contacts(squeezed, 1.0)
    assert shape_distance(cluster, closed) < 1e-7
    i, j = contact_pairs(closed, 1.0).T
    assert len(i) == len(contact_pairs(cluster, 1.0))
    np.testing.assert_allclose(np.linalg.norm(closed[i] - closed[j], axis=1), 2.0, atol=1e-9)


def test_close_contacts_moves_a_floppy_packing_no_more_than_its_contacts_are_off():
    """A bent chain of three (two contacts 4e-3 and 6e-3 short, the bend free): the contacts
    closed, no sphere moved by more than the larger shortfall, the bend kept to 0.2 deg (a
    least-norm step does not drive the free mode); no contacts: unchanged."""
    bend = np.radians(100.0)
    chain = np.array([[2.0, 0, 0], [0, 0, 0], [2 * np.cos(bend), 2 * np.sin(bend), 0]])
    squeezed = chain * [[0.998], [1.0], [0.997]]
    closed = close_contacts(squeezed, 1.0)
    u, v = closed[0] - closed[1], closed[2] - closed[1]
    np.testing.assert_allclose(np.linalg.norm([u, v], axis=1), 2.0, atol=1e-9)
    assert np.max(np.linalg.norm(closed - squeezed, axis=1)) <= 6e-3
    assert np.degrees(np.arccos(u @ v / 4.0)) == pytest.approx(100.0, abs=0.2)
    apart = 1.5 * chain
    np.testing.assert_array_equal(close_contacts(apart, 1.0), apart)


def _square_pyramid(phi=np.pi / 4):
    """Five unit spheres: an apex at the origin touching a ring of four touching spheres,
    8 contacts. The ring lies on the apex's contact sphere (radius 2) at polar angles ``phi``
    (spheres 0, 1) and ``psi`` (2, 3) with ``cos phi cos psi = 1/2`` (neighbours at 2):
    ``phi = 45 deg`` is the square; any other ``phi`` the same packing along its free mode."""
    psi = np.arccos(0.5 / np.cos(phi))
    return 2.0 * np.array([[np.sin(phi), 0, -np.cos(phi)], [-np.sin(phi), 0, -np.cos(phi)],
                           [0, np.sin(psi), -np.cos(psi)], [0, -np.sin(psi), -np.cos(psi)],
                           [0, 0, 0]])


def test_is_rigid_tells_the_bipyramids_from_the_square_pyramid_and_a_rattler():
    """Rigid (rank 3N - 6 of the contact rigidity matrix): the tetrahedron, octahedron,
    triangular and pentagonal bipyramids, a touching pair, also squeezed by 1e-3; not rigid:
    the square pyramid, square or folded (8 contacts, one free mode, N = 5's path to the
    bipyramid), the tetrahedron with a fifth sphere apart, a chain of three, a pair apart."""
    t = 2 / np.sqrt(3)
    tri = [[t * np.cos(a), t * np.sin(a), 0] for a in (0, 2 * np.pi / 3, 4 * np.pi / 3)]
    tbp = np.array(tri + [[0, 0, np.sqrt(4 - t * t)], [0, 0, -np.sqrt(4 - t * t)]])
    for cluster in (TETRA, OCTA, tbp, _bipyramid(), np.array([[0, 0, 0], [2, 0, 0.]])):
        assert is_rigid(cluster, 1.0) and is_rigid(0.999 * cluster, 1.0)
    for phi in (np.pi / 4, 0.7):
        sq = _square_pyramid(phi)
        assert len(contact_pairs(sq, 1.0)) == 8
        np.testing.assert_allclose(np.linalg.norm(sq[[0, 2, 1, 3]] - sq[[2, 1, 3, 0]], axis=1), 2)
        assert not is_rigid(sq, 1.0)
    assert not is_rigid(np.vstack([TETRA, [[5, 5, 5]]]), 1.0)
    assert not is_rigid(np.array([[0, 0, 0], [2, 0, 0], [3, 1.7, 0]]), 1.0)
    assert not is_rigid(np.array([[0, 0, 0], [3, 0, 0.]]), 1.0)
    assert is_rigid(2.0 * TETRA, 2.0) and not is_rigid(2.0 * TETRA, 1.0)


@pytest.mark.parametrize("cluster, m, nc", [(TRIANGLE, 4.0, 3), (TETRA, 6.0, 6), (OCTA, 12.0, 12)])
def test_second_moment_and_contacts_of_known_clusters(cluster, m, nc):
    shifted = cluster + [5.0, -2.0, 1.0]  # M is translation invariant
    u = universe([cluster, shifted, 1.5 * cluster])
    sm = SecondMoment(u.atoms).run()
    np.testing.assert_allclose(sm.results.second_moment, [m, m, 2.25 * m], rtol=1e-6)
    np.testing.assert_allclose(sm.results.radius_of_gyration, np.sqrt([m, m, 2.25 * m]) /
                               len(cluster) ** 0.5, rtol=1e-6)
    c = Contacts(u.atoms).run()
    assert list(c.results.n_contacts) == [nc, nc, 0]



def test_analysis_classes_refuse_radii_they_cannot_use():
    """Radii of the wrong length had been a NumPy broadcast error; NaN, 0 or -1 found 0
    contacts, True passed as radius 1: each is now one line (system.check_radii)."""
    u = universe([TETRA])
    for radii, needle in [((1.0, 1.0, 1.0), "radii: 3 values for 4 spheres"),
                          (np.ones((2, 2)), "radii: an array of shape (2, 2), not one radius "
                                            "or a list of 4"),
                          ((1.0,), "radii: 1 value for 4 spheres"),
                          (float("nan"), "radii must lie in [1e-12, 1e+12] a, got nan (sphere 0)"),
                          ((1.0, 1.0, -1.0, 1.0), "got -1 (sphere 2)"),
                          (0.0, "got 0 (sphere 0)"),
                          ((1.0, True, 1.0, 1.0), "radii: not a number: True (sphere 1)"),
                          (True, "radii: not a number: True"),     # (had been radius 1)
                          (np.True_, "radii: not a number: np.True_"),
                          ("1", "radii: not a list of numbers: '1'")]:
        for cls in (Contacts, AngularPacking):
            with pytest.raises(ValueError) as e:
                cls(u.atoms, radii)
            assert needle in str(e.value) and "\n" not in str(e.value), (cls, needle)
    with pytest.raises(ValueError, match="tol: must be at least 0, got -0.5"):
        Contacts(u.atoms, 1.0, tol=-0.5)
    assert list(Contacts(u.atoms, [1.0] * 4).run().results.n_contacts) == [6]
    assert AngularPacking(u.atoms, 1.0).run().results.coverage[0] > 0

def test_analysis_classes_refuse_what_is_no_atomgroup():
    """A list, an Atom or None (no AtomGroup) had been an AttributeError from deep inside
    (``'list' object has no attribute 'universe'``); now one TypeError naming what was given,
    from every class; an empty AtomGroup, or one sphere for AngularPacking (NumPy's
    "zero-size array" error), a ValueError; a Universe stands for its atoms."""
    u = universe([TETRA])
    for cls in (SecondMoment, Contacts, AngularPacking):
        for bad, shown in [([1, 2], "list: [1, 2]"), (u.atoms[0], "Atom: <Atom 1"),
                           (None, "NoneType: None"), (TETRA, "ndarray")]:
            with pytest.raises(TypeError) as e:
                cls(bad)
            assert str(e.value).startswith(f"{cls.__name__}: need an MDAnalysis AtomGroup "
                                           f"(u.atoms) or Universe, got {shown}"), e.value
            assert "\n" not in str(e.value)
        with pytest.raises(ValueError, match=f"^{cls.__name__}: need at least "
                                             r"\d atoms?, the AtomGroup has 0$"):
            cls(u.atoms[[]])
    with pytest.raises(ValueError, match="^AngularPacking: need at least 2 atoms, the "
                                         "AtomGroup has 1$"):
        AngularPacking(u.atoms[:1])
    assert SecondMoment(u.atoms[:1]).run().results.second_moment[0] == 0.0
    np.testing.assert_allclose(SecondMoment(u).run().results.second_moment, [6.0], rtol=1e-6)
    assert list(Contacts(u).run().results.n_contacts) == [6]
    assert AngularPacking(u).run().results.coverage[0] > 0


def test_analysis_classes_take_the_radii_of_dry_s_topology_by_default(tmp_path):
    """Contacts and AngularPacking without radii read topology.pdb's B-factor column (radius
    in Angstrom), as analyze does: a polydisperse cluster's contacts and circles are those of
    its own radii (radius 1 for all had found 5 contacts of this cluster's 9); a topology
    without such a column (here zeros, as other PDB writers leave it) is taken as radius 1."""
    from omm_colloid.analysis import load_run, topology_radii
    radii = (1.0, 1.0, 1.0, 1.3, 0.8)
    r = dry(Colloids(radii, (90.0,) * 5), DryingSettings(), out_dir=str(tmp_path / "poly"))
    u = load_run(str(tmp_path / "poly"))
    np.testing.assert_allclose(topology_radii(u.atoms), radii)
    own = Contacts(u.atoms, radii).run().results.n_contacts
    assert own[-1] == r.n_contacts == 9
    np.testing.assert_array_equal(Contacts(u.atoms).run().results.n_contacts, own)
    assert Contacts(u.atoms, 1.0).run().results.n_contacts[-1] == 5
    np.testing.assert_array_equal(AngularPacking(u.atoms).run().results.psi_deg,
                                  AngularPacking(u.atoms, radii).run().results.psi_deg)
    bare = universe([TETRA])                      # no B-factor column: radius 1
    assert topology_radii(bare.atoms) is None
    assert list(Contacts(bare.atoms).run().results.n_contacts) == [6]
    bare.add_TopologyAttr("tempfactors", [0.0] * 4)   # zeros: no radii either
    assert topology_radii(bare.atoms) is None
    assert list(Contacts(bare.atoms).run().results.n_contacts) == [6]
    bare.add_TopologyAttr("names", ["QC"] * 4)      # another program's B-factors: no radii
    bare.add_TopologyAttr("resnames", ["ALA"])
    bare.atoms.tempfactors = [25.37] * 4
    assert topology_radii(bare.atoms) is None
    bare.residues.resnames = ["COL"]                 # this package's spheres: radii
    np.testing.assert_allclose(topology_radii(bare.atoms), [2.537] * 4)


def test_angular_packing_of_octahedron():
    """Six spheres at |r| = d on the axes: min angle 90 deg, psi = asin(1/d)."""
    d = 1.0 / np.sin(np.pi / 4)  # circles of 45 deg touch at 90 deg: gap 0
    u = universe([np.vstack([np.eye(3), -np.eye(3)]) * d])
    a = AngularPacking(u.atoms).run()
    assert a.results.min_angle_deg[0] == pytest.approx(90.0, abs=1e-4)
    np.testing.assert_allclose(a.results.psi_deg[0], 45.0, atol=1e-4)
    assert a.results.min_circle_gap_deg[0] == pytest.approx(0.0, abs=1e-4)
    assert a.results.coverage[0] == pytest.approx(6 * (1 - np.cos(np.pi / 4)) / 2, rel=1e-5)


def random_copy(x, rng, noise=0.0):
    q = Rotation.random(random_state=rng).as_matrix() @ np.diag([1.0, 1.0, -1.0])  # reflection
    y = (x @ q.T + [0.3, -1.0, 2.0])[rng.permutation(len(x))]
    return y + noise * rng.standard_normal(y.shape)


@pytest.mark.parametrize("n", [4, 5, 9, 12, 19, 29])
def test_comparison_recognises_rotated_reflected_relabelled_copy(n):
    rng = np.random.default_rng(n)
    x = 3.0 * load_reference_packing(n)
    c = compare_packings(x, random_copy(x, rng))
    assert c.same and c.rmsd < 1e-7 and c.fingerprint_distance < 1e-9
    noisy = compare_packings(x, random_copy(x, rng, noise=1e-3))
    assert noisy.same and noisy.rmsd < 5e-3


def test_comparison_reflection_of_chiral_cluster():
    rng = np.random.default_rng(7)
    x = rng.standard_normal((9, 3))  # generic: chiral, no symmetry
    c = compare_packings(x, random_copy(x, rng))
    assert c.same and c.rmsd < 1e-7 and np.linalg.det(c.rotation) == pytest.approx(-1.0)



def test_comparison_seeds_both_handednesses_of_a_triple_on_a_great_circle():
    """Point 0 of N = 59's Tammes packing and its two nearest neighbours lie on a great
    circle, coplanar with the droplet centre: the seed triple fits a rotation and its mirror
    image equally, and the 1e-3 noise of a simulated packing had picked the mirror (the
    packing is chiral): rmsd 0.05, "not the same", for a rotated copy. Rotated or
    reflected, each copy is now the same packing at the noise's rmsd."""
    x = load_reference_packing(59)
    rng = np.random.default_rng(11)
    for reflect in (False, True, False):
        q = Rotation.random(random_state=rng).as_matrix() @ np.diag([1, 1, -1 if reflect else 1])
        y = (x @ q.T)[rng.permutation(59)] + 1e-3 * rng.standard_normal((59, 3))
        c = compare_packings(x, y, center=False)
        assert c.same and c.rmsd < 2e-3, (reflect, c.rmsd)
        assert (np.linalg.det(c.rotation) < 0) == reflect

def test_comparison_rejects_different_packing_same_n():
    # N = 5: triangular bipyramid (reference) against the square pyramid family member
    bip = load_reference_packing(5)
    sq = np.array([[0, 0, 1], [0, 0, -1], [1, 0, 0], [0, 1, 0], [-1, 0, 0]], float)
    c = compare_packings(bip, sq, center=False)
    assert not c.same and c.rmsd > 0.1
    # N = 12: icosahedron against cuboctahedron
    ico = load_reference_packing(12)
    cub = np.array([[s1, s2, 0] for s1 in (1, -1) for s2 in (1, -1)]
                   + [[s1, 0, s2] for s1 in (1, -1) for s2 in (1, -1)]
                   + [[0, s1, s2] for s1 in (1, -1) for s2 in (1, -1)], float)
    c = compare_packings(ico, cub)
    assert not c.same and c.fingerprint_distance > 0.1
    assert not compare_packings(ico, ico[:11]).same  # a different N is never the same
    np.testing.assert_allclose(pair_distance_fingerprint(cub), pair_distance_fingerprint(
        random_copy(cub, np.random.default_rng(0))), atol=1e-12)


@pytest.fixture(scope="module")
def n4_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("n4run")
    r = dry(Colloids.uniform(4, 90.0), DryingSettings(seed=1), out_dir=str(out))
    return r, out


def test_final_json_holds_the_moment_at_contact(n4_run):
    """final.json: M of the final cluster and M with its contacts closed (the tetrahedron)."""
    r, out = n4_run
    fj = json.load(open(out / "final.json"))
    assert fj["second_moment"] == pytest.approx(r.second_moment)
    assert fj["second_moment_at_contact"] == pytest.approx(6.0, rel=1e-4)
    assert fj["second_moment_at_contact"] != fj["second_moment"]


def test_analysis_of_written_dcd_equals_simulation_record(n4_run):
    r, out = n4_run
    res = analyze_run(str(out))
    with open(out / "frames.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(res["frame"]) == len(rows) == len(r.frames)
    np.testing.assert_allclose(res["second_moment"], [float(x["second_moment"]) for x in rows],
                               rtol=1e-5)  # DCD float32
    assert res["n_contacts"] == [int(x["n_contacts"]) for x in rows]
    np.testing.assert_allclose(res["min_angle_deg"], [float(x["min_angle_deg"]) for x in rows],
                               atol=1e-3)
    assert res["second_moment"][-1] == pytest.approx(6.0, rel=5e-3)  # tetrahedron, edge 2
    # the critical packing is the reference tetrahedron (directions from the droplet centre)
    crit = np.asarray(r.critical["positions"])
    c = compare_packings(load_reference_packing(4), crit, center=False)
    assert c.same and c.rmsd < 5e-3


def test_cli_analyze(n4_run, capsys):
    r, out = n4_run
    assert main(["analyze", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    np.testing.assert_allclose(data["second_moment"], [f["second_moment"] for f in r.frames],
                               rtol=1e-5)
    with open(out / "analysis.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(r.frames) and float(rows[-1]["second_moment"]) == pytest.approx(
        data["second_moment"][-1], rel=1e-8)
    assert main(["analyze", str(out)]) == 0
    text = capsys.readouterr().out.splitlines()
    assert text[0].startswith("frame") and len(text) == len(r.frames) + 2


def test_cli_analyze_on_a_folder_it_cannot_write_is_one_plain_line(n4_run, monkeypatch,
                                                                    capsys):
    """analysis.csv not writable (a read-only folder): one line naming it and why, exit 1;
    it had held the OSError's repr with the hidden temporary file's path."""
    import errno
    from omm_colloid import output
    _, out = n4_run

    def refused(path, text):
        raise PermissionError(errno.EPERM, "Operation not permitted",
                              os.path.join(os.path.dirname(path), ".tmp-x" + "analysis.csv"))

    monkeypatch.setattr(output, "atomic_write_text", refused)
    assert main(["analyze", str(out)]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line == (f"omm-colloid analyze: cannot write {out / 'analysis.csv'}: "
                    "Operation not permitted"), line


def write_run(d, frames, radii, angles, critical_frame=None):
    """A completed run folder of the given frames (a), written as a drying writes it
    (output.RunWriter: topology.pdb with the radii, trajectory.dcd in Angstrom, frames.csv),
    with a final.json of its last frame."""
    from omm_colloid.output import FRAME_COLUMNS, RunWriter, write_json
    from omm_colloid.packing import min_angle_deg
    from omm_colloid.system import make_topology
    os.makedirs(d, exist_ok=True)
    w = RunWriter(str(d), make_topology(len(frames[0])), frames[0], radii=radii,
                  contact_angles_deg=angles)
    for k, p in enumerate(frames):
        row = dict.fromkeys(FRAME_COLUMNS, 0.0)
        row.update(frame=k, second_moment=second_moment(p), min_angle_deg=min_angle_deg(p),
                   n_contacts=len(contact_pairs(p, radii)), volume=100.0 - k,
                   droplet_radius=float(np.linalg.norm(p, axis=1).max()))
        w.write_frame(p, row)
    w.close()
    last = np.asarray(frames[-1], float)
    crit = None if critical_frame is None else np.asarray(frames[critical_frame], float)
    write_json(os.path.join(d, "final.json"), {
        "status": "completed", "n_particles": len(last), "radii": list(radii),
        "contact_angles_deg": list(angles), "positions": last, "n_frames": len(frames),
        "second_moment": second_moment(last),
        "second_moment_at_contact": second_moment_at_contact(last, radii),
        "critical": None if crit is None else {
            "frame": critical_frame, "volume": 100.0 - critical_frame,
            "droplet_radius": float(np.linalg.norm(crit, axis=1).max()),
            "second_moment": second_moment(crit), "min_angle_deg": min_angle_deg(crit),
            "positions": crit}})
    return d


def test_cli_analyze_prints_six_digits_of_small_spheres(tmp_path, capsys):
    """Tetrahedra of spheres of radius 0.001 a: M = 1.35e-5, 6e-6 and 5.7624e-6 a^2 (edge
    2 a_i, scaled 1.5, 1, 0.98); six decimals had printed 0.000014, 0.000006, 0.000006."""
    d = write_run(tmp_path / "tiny", [1e-3 * f * TETRA for f in (1.5, 1.0, 0.98)],
                  [1e-3] * 4, [90.0] * 4)
    assert main(["analyze", str(d)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1:4] == ["0 1.35000e-05", "1 6.00000e-06", "2 5.76240e-06"]
    assert main(["analyze", str(write_run(tmp_path / "unit", [TETRA], [1.0] * 4, [90.0] * 4))]) == 0
    assert capsys.readouterr().out.splitlines()[1] == "0 6.000000"


def test_analyze_spheres_of_two_sizes_and_three_contact_angles(tmp_path):
    """Radii 1, 1, 1.5 a touching (centres 2, 2.5, 2.5 a apart; 90, 30, 150 deg): M = 2 +
    (2/3) 5.25 = 5.5 a^2 about the centroid, each sphere counted once (README: 4.046, not
    3.125, about the centre of mass of a touching pair of radii 1 and 1.5), 3 contacts;
    opened by 2 %: 5.5 x 1.02^2, none. The same from the PDB's B-factor radii without
    final.json."""
    h = np.sqrt(2.5 ** 2 - 1.0)
    tri = np.array([[-1.0, 0, 4.0], [1.0, 0, 4.0], [0, h, 4.0]])
    opened = tri.mean(axis=0) + 1.02 * (tri - tri.mean(axis=0))
    d = write_run(tmp_path / "mixed", [tri, opened], [1.0, 1.0, 1.5], [90.0, 30.0, 150.0])
    pair = np.array([[0, 0, 0], [2.5, 0, 0]])
    assert second_moment(pair) == pytest.approx(3.125, rel=1e-12)
    com = (pair * [[1.0], [1.5 ** 3]]).sum(axis=0) / (1 + 1.5 ** 3)
    assert np.sum((pair - com) ** 2) == pytest.approx(4.046, abs=1e-3)
    for source in ("final.json", "topology.pdb B-factors"):
        res = analyze_run(str(d))
        np.testing.assert_allclose(res["second_moment"], [5.5, 5.5 * 1.02 ** 2], rtol=1e-6)
        np.testing.assert_allclose(res["radius_of_gyration"], np.sqrt(
            np.array([5.5, 5.5 * 1.02 ** 2]) / 3), rtol=1e-6)
        assert res["n_contacts"] == [3, 0] and res["radii_source"] == source
        assert res["radii"] == [1.0, 1.0, 1.5]
        if source == "final.json":
            os.unlink(d / "final.json")


@pytest.mark.parametrize("make", ["empty", "missing"])
def test_cli_analyze_errors(tmp_path, capsys, make):
    d = tmp_path / "x" if make == "missing" else tmp_path
    with pytest.raises(SystemExit) as ex:
        main(["analyze", str(d)])
    assert ex.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "error:" in err[-1] and ("not a drying run" in err[-1] or "not a folder" in err[-1])


@pytest.mark.parametrize("argv", [["analyze", ""], ["compare", " "], ["compare", "", "."]])
def test_cli_analyze_and_compare_name_an_empty_dir(tmp_path, capsys, argv):
    """An empty DIR is named as such (the line had been "DIR:  is not a folder"), in one
    line, exit 2."""
    with pytest.raises(SystemExit) as ex:
        main(argv)
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert ex.value.code == 2 and f"DIR: {argv[1]!r} is no path" in line, line


def test_cli_analyze_corrupt_dcd_is_one_line(n4_run, tmp_path):
    """A DCD whose header is damaged: exit 2 and the one error line, without the traceback
    that MDAnalysis' half-built reader prints when it is freed."""
    import shutil
    import subprocess
    import sys
    _, out = n4_run
    d = tmp_path / "run"
    shutil.copytree(out, d, ignore=shutil.ignore_patterns("analysis.csv"))
    dcd = bytearray((d / "trajectory.dcd").read_bytes())
    dcd[4:12] = b"garbage!"
    (d / "trajectory.dcd").write_bytes(bytes(dcd))
    p = subprocess.run([sys.executable, "-m", "omm_colloid.cli", "analyze", str(d)],
                       capture_output=True, text=True)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert f"{d / 'trajectory.dcd'} is not readable" in lines[0]
    assert not (d / "analysis.csv").exists()


@pytest.mark.parametrize("damage", ["pdb", "frames"])
def test_cli_analyze_names_the_damaged_file(n4_run, tmp_path, damage):
    """A damaged topology.pdb: exit 2, one line naming that file (it named only the folder).
    analyze reads no frames.csv: a damaged one does not stop it."""
    import shutil
    import subprocess
    import sys
    _, out = n4_run
    d = tmp_path / "run"
    shutil.copytree(out, d, ignore=shutil.ignore_patterns("analysis.csv"))
    _damage(d, "pdb" if damage == "pdb" else "frames-garbage")
    p = subprocess.run([sys.executable, "-m", "omm_colloid.cli", "analyze", str(d)],
                       capture_output=True, text=True)
    if damage == "frames":
        assert p.returncode == 0 and (d / "analysis.csv").exists(), p.stderr
        return
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert f"{d / 'topology.pdb'} is not readable" in lines[0]
    assert not (d / "analysis.csv").exists()


def test_a_run_without_frames_and_a_cut_topology_are_named(n4_run, tmp_path):
    """A run that failed before its first frame (a DCD header alone, which MDAnalysis cannot
    open): NoFrames, "the run has no frames" (it had been "trajectory.dcd is not readable",
    which reads as damage; runs/evolver_fold_check.py, which skips such a run, had ended in
    a traceback, the review). A topology.pdb cut to 3 of the 4 spheres is named as the file
    at fault (the DCD had been blamed)."""
    import shutil
    import subprocess
    import sys
    from omm_colloid.analysis import NoFrames, load_run
    from omm_colloid.output import DCDWriter
    _, out = n4_run
    d = tmp_path / "none"
    shutil.copytree(out, d, ignore=shutil.ignore_patterns("analysis.csv"))
    with open(d / "trajectory.dcd", "wb") as fh:
        DCDWriter(fh, 4)
    fin = json.loads((d / "final.json").read_text())
    fin.update(n_frames=0, status="failed",
               parameters={**fin["parameters"], "engine": "evolver"})
    (d / "final.json").write_text(json.dumps(fin))
    with pytest.raises(NoFrames, match="the run has no frames"):
        load_run(str(d))
    script = os.path.join(os.path.dirname(__file__), "..", "runs", "evolver_fold_check.py")
    p = subprocess.run([sys.executable, script, str(d)], capture_output=True, text=True)
    assert p.returncode == 1 and p.stderr.strip() == (
        f"skipped {d}: not a Surface Evolver engine run with frames"), p.stderr
    c = tmp_path / "cut"
    shutil.copytree(out, c, ignore=shutil.ignore_patterns("analysis.csv"))
    lines = (c / "topology.pdb").read_text().splitlines(keepends=True)
    atoms = [k for k, ln in enumerate(lines) if ln.startswith(("ATOM", "HETATM"))]
    (c / "topology.pdb").write_text("".join(lines[:atoms[2] + 1]))
    with pytest.raises(ValueError, match=f"{c / 'topology.pdb'} holds 3 spheres, final.json 4"):
        load_run(str(c))


@pytest.mark.parametrize("status", ["completed", "running"])
def test_a_dcd_with_more_frames_than_final_json_records(n4_run, tmp_path, status):
    """A DCD holding frames beyond final.json's n_frames: refused for a run that has ended
    (its files are not of one run; it had been analysed as is), read whole for a run still
    going or killed before its last checkpoint, whose final.json counts only the frames up
    to that checkpoint."""
    import shutil
    from omm_colloid.analysis import analyze_run, load_run
    _, out = n4_run
    d = tmp_path / "run"
    shutil.copytree(out, d, ignore=shutil.ignore_patterns("analysis.csv"))
    fin = json.loads((d / "final.json").read_text())
    held = fin["n_frames"]
    fin.update(n_frames=held - 3, status=status)
    (d / "final.json").write_text(json.dumps(fin))
    if status == "completed":
        with pytest.raises(ValueError, match=f"holds {held} frames, final.json records "
                           f"{held - 3}: they are not the files of one run"):
            load_run(str(d))
    else:
        assert len(analyze_run(str(d))["frame"]) == held


def test_cli_analyze_truncated_dcd_is_refused(n4_run, tmp_path):
    """A DCD cut short (its header intact, frames missing) is not analysed as a shorter run:
    exit 2, one line giving both counts, no analysis.csv."""
    import shutil
    import subprocess
    import sys
    _, out = n4_run
    d = tmp_path / "run"
    shutil.copytree(out, d, ignore=shutil.ignore_patterns("analysis.csv"))
    n = json.loads((d / "final.json").read_text())["n_frames"]
    dcd = (d / "trajectory.dcd").read_bytes()
    (d / "trajectory.dcd").write_bytes(dcd[:len(dcd) * 2 // 3])
    p = subprocess.run([sys.executable, "-m", "omm_colloid.cli", "analyze", str(d)],
                       capture_output=True, text=True)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert f"final.json records {n}: the file is truncated" in lines[0]
    assert not (d / "analysis.csv").exists()


def test_damaged_final_json_is_refused_not_guessed(n4_run, tmp_path, capsys):
    """A final.json that is not JSON (its radii and frame count unknown): analyze and
    --start-from refuse the run in one line naming the file, instead of taking radius 1
    (analyze) or ending in a traceback (--start-from); a missing final.json is a run killed
    before it wrote one, analysed with the radii of the PDB's B-factor column (or radius 1
    without them), which analyze says on stderr."""
    import shutil
    from omm_colloid.analysis import StartError, analyze_run, start_from_run
    from omm_colloid.cli import main
    _, out = n4_run
    d = tmp_path / "run"
    shutil.copytree(out, d, ignore=shutil.ignore_patterns("analysis.csv"))
    (d / "final.json").write_text('{"status": "compl')
    with pytest.raises(StartError, match="final.json is not readable"):
        start_from_run(str(d), 4)
    with pytest.raises(SystemExit) as e:
        main(["analyze", str(d)])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1 and "final.json is not readable" in err[0]
    assert not (d / "analysis.csv").exists()
    (d / "final.json").unlink()
    res = analyze_run(str(d))          # the radii from the PDB's B-factors (Angstrom)
    assert res["radii_source"] == "topology.pdb B-factors" and res["radii"] == [1.0] * 4
    assert main(["analyze", str(d)]) == 0
    assert "no final.json with the radii: radii from topology.pdb's B-factor column" in \
        capsys.readouterr().err
    pdb = (d / "topology.pdb").read_text()    # a PDB from before the radii were written
    (d / "topology.pdb").write_text("".join(
        ln[:54] + "  1.00  0.00" + ln[66:] if ln.startswith("HETATM") else ln
        for ln in pdb.splitlines(keepends=True)))
    assert analyze_run(str(d))["radii_source"] == "none: radius 1 a"
    assert main(["analyze", str(d)]) == 0
    assert "no final.json with the radii: every sphere taken to have radius 1 a" in \
        capsys.readouterr().err


def test_dense_and_tree_pair_search_agree(monkeypatch):
    """Small N uses dense distances, large N a cKDTree: the same contacts, overlap, angle."""
    import omm_colloid.packing as pk
    rng = np.random.default_rng(5)
    pos = rng.normal(size=(40, 3)) * 2.5
    dense = (pk.overlap_and_contacts(pos, 1.0, tol=0.3), pk.min_angle_deg(pos),
             sorted(map(tuple, pk.contact_pairs(pos, 1.0, tol=0.3))))
    monkeypatch.setattr(pk, "DENSE_MAX", 0)
    tree = (pk.overlap_and_contacts(pos, 1.0, tol=0.3), pk.min_angle_deg(pos),
            sorted(map(tuple, pk.contact_pairs(pos, 1.0, tol=0.3))))
    assert dense[2] and dense == tree


def _tetrahedron(n):
    """The minimal-moment cluster of 4 unit spheres, analytically: the regular tetrahedron of
    edge 2 (M = 6), in place of the search (``compare_run(min_moment=)``)."""
    assert n == 4
    v = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(2.0)
    return {"second_moment": 6.0, "positions": v.tolist()}


def test_compare_run_against_the_known_packings(n4_run, tmp_path):
    """N = 4 dries into the tetrahedron: its M within 1e-3 of M_2 = 6 and the same packing,
    its M with the contacts closed equal to 6 to 1e-9 (the soft contacts' gaps make the
    difference); its critical packing the Tammes tetrahedron (109.47 deg). Unequal radii: not compared."""
    from omm_colloid.comparison import RUN_COMPARISON_KEYS, compare_run
    _, out = n4_run
    r = compare_run(str(out), _tetrahedron)
    assert tuple(r) == RUN_COMPARISON_KEYS and r["n"] == 4 and r["status"] == "completed"
    assert r["min_moment"] == 6.0 and abs(r["moment_excess"]) < 1e-3 and r["same_as_min_moment"]
    assert r["rmsd_to_min_moment"] < 1e-3
    assert r["second_moment_at_contact"] == pytest.approx(6.0, abs=1e-9)
    assert abs(r["moment_excess_at_contact"]) < 1e-9 < abs(r["moment_excess"])
    assert r["tammes_angle_deg"] == pytest.approx(109.4712206, abs=1e-6)
    assert 0 <= r["angle_deficit"] < 1e-3 and r["same_as_tammes"] and r["note"] is None
    fin = json.loads((out / "final.json").read_text())
    poly = tmp_path / "poly"
    poly.mkdir()
    (poly / "final.json").write_text(json.dumps({**fin, "radii": [1.0, 1.0, 1.0, 1.2]}))
    p = compare_run(str(poly), _tetrahedron)
    assert p["min_moment"] is None and "unequal radii" in p["note"]
    # a run that did not complete holds no final cluster (its random start had been compared
    # with M_2: +125 %); its critical packing, recorded, still is one
    for status in ("failed", "interrupted", "running"):
        (poly / "final.json").write_text(json.dumps({**fin, "status": status}))
        p = compare_run(str(poly), _tetrahedron)
        assert p["min_moment"] is None and p["moment_excess"] is None
        assert f"run {status}: no final cluster" in p["note"]
        assert p["same_as_tammes"]
    with pytest.raises(ValueError, match="not a drying run"):
        compare_run(str(tmp_path))


def test_cli_compare(n4_run, tmp_path, monkeypatch):
    """``omm-colloid compare DIR --json``: one strict-JSON object per run (the search's M_2
    of N = 4 is the tetrahedron's 6); a folder that is not a run: one line, exit 2."""
    import subprocess
    import sys
    _, out = n4_run
    env = {**os.environ, "OMM_COLLOID_CACHE": str(tmp_path / "cache")}
    p = subprocess.run([sys.executable, "-m", "omm_colloid.cli", "compare", str(out), "--json"],
                       capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    (row,) = json.loads(p.stdout)
    assert row["min_moment"] == pytest.approx(6.0, abs=1e-6) and row["same_as_min_moment"]
    p = subprocess.run([sys.executable, "-m", "omm_colloid.cli", "compare", str(out),
                        str(tmp_path)], capture_output=True, text=True, env=env)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and "is not a drying run" in lines[0]


@pytest.mark.parametrize("key, value, needle", [
    ("critical", "yes", "critical: not an object or null: 'yes'"),
    ("positions", [[0.0, 0.0, 1.0]], "positions: not 4 x 3 numbers"),
    ("radii", ["x", 1, 1, 1], "radii: not a list of 4 numbers: item 0 is 'x'"),
    ("second_moment", "6", "second_moment: not a finite number: '6'"),
    ("second_moment", float("inf"), "second_moment: not a finite number: inf"),   # (+inf%)
    ("second_moment_at_contact", float("nan"), "second_moment_at_contact: not a finite number"),
    ("contact_angles_deg", None, "no contact_angles_deg"),
    # these had been a ZeroDivisionError traceback, 'SVD did not converge' without the file
    # (twice with RuntimeWarnings), and 'no minimal-moment cluster beyond N = 32' for N = 1
    ("radii", [0] * 4, "radii must lie in [1e-12, 1e+12] a, got 0 (sphere 0)"),
    ("contact_angles_deg", [90, 90, 200, 90],
     "contact angles must lie in (0, 180) degrees, got 200 (sphere 2)"),
    ("critical", {"positions": [[0, 0, 0]] * 4},
     "critical positions: sphere 0 at [0, 0, 0], the droplet centre"),
    ("critical", {"positions": [[None] * 3] * 4},
     "critical positions: sphere 0 at [None, None, None], not a number"),
    ("positions", [[1.0, 2.0, 3.0]] * 4, "positions: all 4 spheres at one point [1.0, 2.0, 3.0]"),
    ("n_particles", 1, "n_particles 1: need at least 2 spheres"),
    ("n_particles", 3, "radii: 4 values for 3 spheres")])
def test_cli_compare_damaged_final_json(n4_run, tmp_path, capsys, key, value, needle):
    """A final.json of wrong types, missing fields or positions of the wrong shape: compare
    refuses it in one line naming the file, exit 2 (it was a TypeError for critical "yes")."""
    _, out = n4_run
    fin = json.loads((out / "final.json").read_text())
    if value is None:
        del fin[key]
    else:
        fin[key] = value
    d = tmp_path / "run"
    d.mkdir()
    (d / "final.json").write_text(json.dumps(fin))
    with pytest.raises(SystemExit) as e:
        main(["compare", str(d)])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1, err
    assert f"{d / 'final.json'} is damaged: {needle}" in err[0]


def test_a_one_sphere_final_json_names_its_file_and_n_particles(n4_run, tmp_path, capsys):
    """compare and analyze a final.json of one sphere (its lists of one, topology.pdb of one
    atom): the error names the file and its n_particles (it had been Colloids' bare 'need at
    least 2 particles, got 1')."""
    from openmm import app, unit

    from omm_colloid.system import make_topology
    _, out = n4_run
    fin = json.loads((out / "final.json").read_text())
    fin.update(n_particles=1, radii=[1.0], contact_angles_deg=[90.0],
               positions=[[0.0, 0.0, 1.0]], critical=None)
    d = tmp_path / "run"
    d.mkdir()
    (d / "final.json").write_text(json.dumps(fin))
    with open(d / "topology.pdb", "w") as fh:
        app.PDBFile.writeFile(make_topology(1), [[0.0, 0.0, 1.0]] * unit.nanometer, fh)
    (d / "trajectory.dcd").write_bytes((out / "trajectory.dcd").read_bytes())
    for cmd in ("compare", "analyze"):
        with pytest.raises(SystemExit) as e:
            main([cmd, str(d)])
        err = capsys.readouterr().err.strip().splitlines()
        assert e.value.code == 2 and len(err) == 1, err
        assert f"{d / 'final.json'} is damaged: n_particles 1: need at least 2 spheres" \
            in err[0], err
    from omm_colloid.output import final_spheres_problem
    assert final_spheres_problem({}, 1) == "1 sphere (no n_particles): need at least 2"
    # an n_particles that is there but no count: named as it is (it had read "no n_particles")
    for got in ("1", 1.0, True, None):
        assert final_spheres_problem({"n_particles": got}, 1) == (
            f"1 sphere, n_particles {got!r}: need at least 2")


def test_compare_names_a_critical_packing_that_differs_only_in_mobile_circles(tmp_path):
    """N = 5: the square pyramid on the droplet (a pole, four circles 90 deg apart on the
    equator; a drying's critical packing) has the Tammes angle 90 deg but is not the shipped
    bipyramid (rmsd 0.3): same_as_tammes stays False, and the note says it is that packing
    but for its 2 mobile circles. The bipyramid itself: same, no note."""
    from omm_colloid.comparison import compare_run
    sq = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], float) * 2 ** 0.5
    bip = load_reference_packing(5) * 2 ** 0.5
    rows = [compare_run(str(write_run(tmp_path / name, [p], [1.0] * 5, [90.0] * 5, 0)),
                        min_moment=lambda n: {"second_moment": 28 / 3.0, "positions": bip})
            for name, p in (("square", sq), ("bipyramid", bip))]
    sq_row, bip_row = rows
    assert sq_row["critical_min_angle_deg"] == pytest.approx(90.0) and sq_row["angle_deficit"] \
        == pytest.approx(0.0, abs=1e-8)
    assert not sq_row["same_as_tammes"] and sq_row["rmsd_to_tammes"] > 0.1
    assert "the Tammes packing but for its 2 mobile circles" in sq_row["note"]
    assert bip_row["same_as_tammes"] and bip_row["note"] is None


def test_compare_says_why_a_final_cluster_is_not_compared(n4_run, tmp_path):
    """Final positions null (NaN) or no second moment in a completed run: '-' with the reason
    in the note (it had been '-' and no note)."""
    from omm_colloid.comparison import compare_run
    _, out = n4_run
    fin = json.loads((out / "final.json").read_text())
    d = tmp_path / "run"
    d.mkdir()
    for change, note in (({"positions": [[None] * 3] * 4}, "final positions not finite"),
                         ({"positions": None}, "final positions not finite"),
                         ({"second_moment": None}, "no final second_moment")):
        (d / "final.json").write_text(json.dumps({**fin, **change}))
        r = compare_run(str(d), _tetrahedron)
        assert r["min_moment"] is None and note in r["note"] and r["same_as_tammes"]


def test_compare_says_cached_only_where_the_cache_was_written(n4_run, capsys, monkeypatch):
    """An unwritable cache: the search's warning, and no '(cached from now on)' after it."""
    import omm_colloid.minmoment as mm
    _, out = n4_run
    for cache_file, said in ((None, False), ("/c/N004.json", True)):
        monkeypatch.setattr(mm, "min_moment_cluster", lambda n: {
            **_tetrahedron(n), "cached": False, "cache_file": cache_file, "wall_s": 1.0})
        assert main(["compare", str(out)]) == 0
        err = capsys.readouterr().err
        assert "computed the minimal-moment cluster of N = 4 in 1 s" in err
        assert ("(cached from now on)" in err) == said


def test_compare_takes_options_between_its_folders(n4_run, capsys, monkeypatch):
    """``compare A --json B``, as users type it, had failed ("unrecognized arguments: B":
    argparse ends an nargs="+" positional at the first option); every OneLineParser with
    such a positional (compare, the run scripts' folders) now parses them intermixed.
    Unknown options and missing folders are still one line, exit 2; the line names the
    unknown options alone."""
    import omm_colloid.minmoment as mm
    from omm_colloid.cli import OneLineParser
    monkeypatch.setattr(mm, "min_moment_cluster", lambda n: {
        **_tetrahedron(n), "cached": True, "cache_file": None, "wall_s": 0.0})
    out = str(n4_run[1])
    for argv in (["compare", out, "--json", out], ["compare", "--json", out, out],
                 ["compare", out, out, "--json"]):
        assert main(argv) == 0
        rows = json.loads(capsys.readouterr().out)
        assert [r["n"] for r in rows] == [4, 4] and rows[0]["same_as_min_moment"], argv
    for argv, needle in ((["compare", "--json"], "the following arguments are required: DIR"),
                         # (the folder after the unknown option had been named with it)
                         (["compare", out, "--bogus", out],
                          "unrecognized arguments: --bogus (see omm-colloid compare --help)"),
                         (["compare", out, "--bogus=1", out, "--worse"],
                          "unrecognized arguments: --bogus=1 --worse (see")):
        with pytest.raises(SystemExit) as e:
            main(argv)
        err = capsys.readouterr().err.strip().splitlines()
        assert e.value.code == 2 and len(err) == 1 and needle in err[0], err
    p = OneLineParser(prog="script")
    p.add_argument("folders", nargs="+")
    p.add_argument("--out", default=None)
    p.add_argument("-n", type=int, default=0)
    args = p.parse_args(["a", "--out", "o", "b", "-n", "3", "c"])
    assert (args.folders, args.out, args.n) == (["a", "b", "c"], "o", 3)
    # "--" still ends the options (the intermixed parse had lost it: "-r" an option)
    args = p.parse_args(["--out", "o", "--", "-r", "b"])
    assert (args.folders, args.out) == (["-r", "b"], "o")
    assert p.parse_args(["--", "-r"]).folders == ["-r"]


@pytest.mark.parametrize("radii, needle", [
    ([None] * 4, "radii: not a list of 4 numbers: item 0 is None"),
    ([-1] * 4, "radii must lie in [1e-12, 1e+12] a, got -1 (sphere 0)"),
    ([1, 1, 1, 0], "radii must lie in [1e-12, 1e+12] a, got 0 (sphere 3)"),
    ("abcd", "radii: not a list of 4 numbers: 'abcd'"),
    ([1, 1, 1], "radii: 3 values for 4 spheres"),
    ((float("nan"),), "n_particles: not a positive integer: nan"),   # (tuple: n_particles)
    (("4",), "n_particles: not a positive integer: '4'")])
def test_cli_analyze_refuses_damaged_radii(n4_run, tmp_path, capsys, radii, needle):
    """final.json's radii are checked (output.final_spheres_problem, shared with compare):
    null and -1 had given exit 0 with NaN gaps or no contacts in analysis.csv, "abcd" an
    error naming neither the file nor the field, 3 radii a silent fallback to the PDB's.
    An n_particles of NaN or "4" (compare refused it) had passed analyze."""
    import shutil
    _, out = n4_run
    d = tmp_path / "run"
    shutil.copytree(out, d, ignore=shutil.ignore_patterns("analysis.csv"))
    fin = json.loads((d / "final.json").read_text())
    fin = ({**fin, "n_particles": radii[0]} if isinstance(radii, tuple) else
           {**fin, "radii": radii})
    (d / "final.json").write_text(json.dumps(fin))
    with pytest.raises(SystemExit) as e:
        main(["analyze", str(d)])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1, err
    assert f"{d / 'final.json'} is damaged: {needle}" in err[0]
    assert not (d / "analysis.csv").exists()


def _damage(d, damage):
    """Damage one file of the run folder ``d`` (test_start_from_a_damaged_run)."""
    if damage in ("radii", "critical"):
        fin = json.loads((d / "final.json").read_text())
        fin.update(radii=["x", 1, 1, 1]) if damage == "radii" else fin.update(critical="yes")
        (d / "final.json").write_text(json.dumps(fin))
    elif damage == "frames-garbage":
        (d / "frames.csv").write_text("garbage\nmore,garbage\n")
    elif damage == "frames-cut":     # the last line cut after its frame number
        text = (d / "frames.csv").read_text()
        (d / "frames.csv").write_text(text[:text.rindex("\n", 0, len(text) - 1) + 4])
    elif damage == "pdb":
        (d / "topology.pdb").write_text("CONECT    1    2\n")
    elif damage == "dcd":
        dcd = bytearray((d / "trajectory.dcd").read_bytes())
        dcd[4:12] = b"garbage!"
        (d / "trajectory.dcd").write_bytes(bytes(dcd))


@pytest.mark.parametrize("damage, needle", [
    ("frames-garbage", "frames.csv: frame 0: no volume"),
    ("frames-cut", "frames.csv: frame "),
    ("pdb", "topology.pdb is not readable (IndexError"),
    ("radii", "final.json is damaged: radii: not a list of 4 numbers: item 0 is 'x'"),
    ("critical", "final.json: critical 'yes' is not an object")])
def test_start_from_a_damaged_run(n4_run, tmp_path, damage, needle):
    """--start-from a run folder with one damaged file: StartError naming the file (they were
    KeyError, TypeError, IndexError, ValueError tracebacks)."""
    import shutil
    from omm_colloid.analysis import StartError, start_from_run
    _, out = n4_run
    d = tmp_path / "run"
    shutil.copytree(out, d, ignore=shutil.ignore_patterns("analysis.csv"))
    _damage(d, damage)
    with pytest.raises(StartError, match="start-from") as e:
        start_from_run(str(d), 4, above_critical=2.0 if damage == "critical" else None,
                       radii=(1.0,) * 4)
    assert needle in str(e.value) and str(d) in str(e.value) and "\n" not in str(e.value)


def test_cli_start_from_a_corrupt_dcd_is_one_line(n4_run, tmp_path):
    """dry --start-from a run whose DCD header is damaged: exit 2 and the one error line,
    without MDAnalysis' "Exception ignored in ReaderBase.__del__" traceback; no --out."""
    import shutil
    import subprocess
    import sys
    _, out = n4_run
    d = tmp_path / "run"
    shutil.copytree(out, d, ignore=shutil.ignore_patterns("analysis.csv"))
    _damage(d, "dcd")
    p = subprocess.run([sys.executable, "-m", "omm_colloid.cli", "dry", "-n", "4",
                        "--start-from", str(d), "--out", str(tmp_path / "o"), "--quiet"],
                       capture_output=True, text=True)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert "--start-from" in lines[0] and "Reading DCD header failed" in lines[0]
    assert not (tmp_path / "o").exists()


def test_the_summaries_show_small_spheres_and_flat_modes(tmp_path, capsys):
    """Spheres of radius 0.01 a: compare prints M, M contact and M_2 to 6 digits (their four
    decimals had read 0.0009 for each); the mixed-wettability run of the README, whose
    lowest Hessian eigenvalue is -5e-6 gamma_D, says that "a minimum" has it zero within the
    Hessian's error (the review: a negative number beside "a minimum" read as a
    contradiction)."""
    from omm_colloid.cli import main
    out = tmp_path / "tiny"
    assert main(["dry", "-n", "5", "--radii", "0.01,0.01,0.01,0.01,0.01", "--out", str(out),
                 "--quiet"]) == 0
    capsys.readouterr()
    assert main(["compare", str(out)]) == 0
    row = capsys.readouterr().out.splitlines()[1].split()
    m, m_contact, m_2 = (float(x) for x in row[3:6])
    assert 9e-4 < m_2 < 1e-3 and len(row[5]) >= 9   # 0.000933333, not 0.0009
    assert m == pytest.approx(m_2, rel=1e-3) and m_contact == pytest.approx(m_2, rel=1e-4)
    assert main(["dry", "-n", "9", "--contact-angles", "160,160,20,20,20,20,20,20,20",
                 "--out", str(tmp_path / "mixed"), "--quiet"]) == 0
    line = [ln for ln in capsys.readouterr().out.splitlines() if "final packing" in ln][0]
    assert line.startswith("final packing: a minimum (lowest Hessian eigenvalue -")
    assert "zero within the Hessian's error: a saddle has one below -0.01" in line


def test_compare_columns_stay_aligned_with_long_cells(n4_run, tmp_path, capsys):
    """``compare`` of a run of small spheres (M to 6 significant digits, 11 characters) beside
    one of radius 1: every column ends where its header ends, in each row. The 10-character
    columns had overflowed by one, shifting the rest of that row."""
    from omm_colloid.cli import main
    tiny = tmp_path / "tiny"
    assert main(["dry", "-n", "4", "--radii", "1e-4,1e-4,1e-4,1e-4", "--out", str(tiny),
                 "--quiet"]) == 0
    capsys.readouterr()
    assert main(["compare", str(tiny), str(n4_run[1])]) == 0
    head, *rows = capsys.readouterr().out.splitlines()[:3]
    ends = [[m.end() for m in re.finditer(r"\S+", line)] for line in rows]
    assert len(rows[0].split()[3]) > 10, rows[0]   # the long cell: 6.00161e-08
    assert ends[0][3:] == ends[1][3:], "\n".join([head, *rows])
    assert ends[0][3] == head.index(" M ") + 2 and ends[0][-1] == len(head.rstrip())


def _icosahedron(edge=2.0):
    g = (1 + 5 ** 0.5) / 2
    v = []
    for s1 in (1, -1):
        for s2 in (1, -1):
            v += [[0, s1, s2 * g], [s1, s2 * g, 0], [s2 * g, 0, s1]]
    return np.array(v, float) * edge / 2.0          # the cyclic vertices (0, +-1, +-g): edge 2


def _triangular_bipyramid():
    t = 2 / np.sqrt(3)
    tri = [[t * np.cos(a), t * np.sin(a), 0] for a in (0, 2 * np.pi / 3, 4 * np.pi / 3)]
    return np.array(tri + [[0, 0, np.sqrt(4 - t * t)], [0, 0, -np.sqrt(4 - t * t)]])


def _square_antiprism():
    """Two unit squares of touching spheres (circumradius sqrt 2), turned 45 deg, their
    planes h apart with h^2 + 2 r^2 (1 - cos 45 deg) = 4 (the zigzag contacts)."""
    r = np.sqrt(2.0)
    h = np.sqrt(4.0 - 2.0 * r * r * (1.0 - np.cos(np.pi / 4)))
    top = [[r * np.cos(k * np.pi / 2), r * np.sin(k * np.pi / 2), h / 2] for k in range(4)]
    bot = [[r * np.cos(k * np.pi / 2 + np.pi / 4), r * np.sin(k * np.pi / 2 + np.pi / 4), -h / 2]
           for k in range(4)]
    return np.array(top + bot)


@pytest.mark.parametrize("make, m, nc, n_table", [
    (_triangular_bipyramid, 28.0 / 3.0, 9, 5),         # Table 2 N = 5: 9.333 (all columns)
    (_bipyramid, 14.0 + 1.2 * np.sqrt(5.0), 15, 7),    # N = 7: M_exp = M_2 = 16.683
    (_square_antiprism, 16.0 + 4.0 * np.sqrt(2.0), 16, 8),   # N = 8: M_m = 21.657
    (_icosahedron, 6.0 * (5.0 + np.sqrt(5.0)), 30, 12),      # N = 12: M_exp = M_m = 43.416
])
def test_second_moment_of_regular_clusters_is_the_hand_value_and_table_2(make, m, nc, n_table):
    """Clusters of touching unit spheres whose M has a closed form (N R^2 for a polyhedron of
    circumradius R: the icosahedron of edge 2 has R^2 = (5 + sqrt 5)/2; the bipyramids and the
    antiprism M = sum of ring radii^2 and heights^2): second_moment gives it, turned and
    relabelled too, with the contact count of the polyhedron's edges; each is a value of the
    paper's Table 2 to its 3 decimals; M = (1/N) sum_{i<j} |r_i - r_j|^2 (no centroid)."""
    from omm_colloid.reference import PAPER_TABLE2
    x = make()
    d = np.linalg.norm(x[:, None] - x[None], axis=-1)[np.triu_indices(len(x), 1)]
    assert d.min() == pytest.approx(2.0, abs=1e-12)            # touching, no overlap
    assert second_moment(x) == pytest.approx(m, rel=1e-13)
    assert np.sum(d ** 2) / len(x) == pytest.approx(m, rel=1e-13)
    assert len(contact_pairs(x, 1.0)) == nc
    q = Rotation.random(random_state=4).as_matrix()
    y = (x @ q.T + [1.0, -7.0, 2.5])[np.random.default_rng(0).permutation(len(x))]
    assert second_moment(y) == pytest.approx(m, rel=1e-12)
    assert len(contact_pairs(y, 1.0)) == nc
    assert min(abs(m - t) for t in PAPER_TABLE2[n_table]) < 5e-4


@pytest.mark.parametrize("shape", ["random", "packed", "big circles"])
def test_angle_and_circle_gap_tree_equals_all_pairs(shape):
    """Above packing.DENSE_MAX the smallest angle and circle gap come from a cKDTree (the dense
    N x N matrix had taken 2.5 s and 2.4 GB per frame at N = 1e4): the same values as all
    pairs, also where the smallest gap is not at a nearest neighbour (circles of two sizes)."""
    from omm_colloid.analysis import angle_and_circle_gap
    rng = np.random.default_rng(3)
    n = 300
    e = rng.normal(size=(n, 3))
    if shape == "packed":   # a Fibonacci lattice, nearly touching equal circles
        k = np.arange(n) + 0.5
        z, phi = 1 - 2 * k / n, np.pi * (1 + 5 ** 0.5) * k
        e = np.stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z], 1)
    e /= np.linalg.norm(e, axis=1)[:, None]
    psi = np.full(n, 0.1 if shape == "packed" else 0.02)
    if shape == "big circles":   # two of 0.5 rad 0.8 apart, small ones kept 0.35 from them
        big = np.array([[1.0, 0.0, 0.0], [np.cos(0.8), np.sin(0.8), 0.0]])
        e = np.vstack([big, e[np.all(e @ big.T < np.cos(0.35), axis=1)]])[:n]
        n = len(e)
        psi = np.r_[0.5, 0.5, np.full(n - 2, 0.001)]
    i, j = np.triu_indices(n, 1)
    th = np.arccos(np.clip(np.einsum("ij,ij->i", e[i], e[j]), -1, 1))
    theta, gap = angle_and_circle_gap(e, psi)
    if shape == "big circles":   # not at a nearest neighbour: the two big circles' -0.2 rad
        assert gap == pytest.approx(-0.2) and n > 250
    assert theta == pytest.approx(th.min(), abs=1e-9)
    assert gap == pytest.approx((th - psi[i] - psi[j]).min(), abs=1e-9)


@pytest.mark.parametrize("n", [4, 12, 64, 65, 300])
def test_the_smallest_angle_of_analyze_and_of_a_drying_s_frames_agree(n):
    """``AngularPacking`` (analysis.angle_and_circle_gap, which takes it from the pair angles of
    its circle gap) and frames.csv (packing.min_angle_deg) give the smallest angle between two
    directions: up to DENSE_MAX = 64 directions by two formulas (arccos of the dot product;
    2 asin of half the chord), within 1e-9 deg; above it both from the same nearest chords
    (to the last digits: one asin of an array, one of a number)."""
    from omm_colloid.analysis import angle_and_circle_gap
    from omm_colloid.packing import DENSE_MAX, min_angle_deg
    rng = np.random.default_rng(n)
    pos = rng.normal(size=(n, 3)) * rng.uniform(2.0, 3.0, size=(n, 1))
    e = pos / np.linalg.norm(pos, axis=1)[:, None]
    theta = np.rad2deg(angle_and_circle_gap(e, np.zeros(n))[0])
    assert theta == pytest.approx(min_angle_deg(pos), abs=1e-12 if n > DENSE_MAX else 1e-9)


def test_packing_functions_refuse_positions_that_are_not_n_by_3():
    """A (3, N) array (positions transposed) had been taken as three points in N dimensions:
    second moment, contacts, overlap, angles, shape distance and rigidity of no meaning,
    without an error; a flat (3 N,) one a NumPy einsum error. Each is one ValueError with
    the shape. The octahedron of touching unit spheres (vertices sqrt(2) a from its centre)
    has M = 6 * 2 = 12 a^2 and 12 contacts."""
    from omm_colloid.packing import max_overlap, min_angle_deg, overlap_and_contacts
    octa = np.sqrt(2.0) * np.vstack([np.eye(3), -np.eye(3)])
    assert second_moment(octa) == pytest.approx(12.0, rel=1e-14)
    assert len(contact_pairs(octa, 1.0)) == 12 and is_rigid(octa, 1.0)
    assert min_angle_deg(octa) == pytest.approx(90.0)
    t = octa[:5].T   # (3, 5)
    calls = [second_moment, lambda p: second_moment_at_contact(p, 1.0),
             lambda p: contact_pairs(p, 1.0), lambda p: max_overlap(p, 1.0),
             lambda p: overlap_and_contacts(p, 1.0), min_angle_deg,
             lambda p: close_contacts(p, 1.0), lambda p: is_rigid(p, 1.0),
             lambda p: shape_distance(p, p)]
    for call in calls:
        for bad, shape in ((t, "(3, 5)"), (octa.ravel(), "(18,)")):
            with pytest.raises(ValueError) as e:
                call(bad)
            assert f"need positions of shape (N, 3), got shape {shape}" in str(e.value)
            assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match="6 and 5 spheres"):
        shape_distance(octa, octa[:5])


def test_reference_packings_refuse_a_count_that_is_not_whole():
    """N = 4.5 had been given N = 4's Tammes packing and angle (int() truncated it), "x" an
    unnamed int() error; N without a shipped packing stays a KeyError, or None for the
    angle. Each shipped packing is N unit vectors at its listed angle."""
    from omm_colloid.packing import min_angle_deg, reference_angle_deg
    for call in (load_reference_packing, reference_angle_deg):
        for bad, shown in ((4.5, "4.5"), ("x", "'x'"), (True, "True")):
            with pytest.raises(ValueError, match=re.escape(f"n (spheres): not an integer: {shown}")):
                call(bad)
    with pytest.raises(KeyError, match="N=61"):
        load_reference_packing(61)
    assert reference_angle_deg(3) is None
    for n in (4, 12, np.int64(60), 9.0):
        e = load_reference_packing(n)
        assert e.shape == (int(n), 3) and np.allclose(np.linalg.norm(e, axis=1), 1.0)
        assert min_angle_deg(e) == pytest.approx(reference_angle_deg(n), abs=1e-6)


def test_angular_packing_names_a_sphere_without_a_direction():
    """A sphere at the droplet centre (or at NaN) had given NaN angles, gap and directions
    without a word; now a one-line ValueError naming the frame and the sphere."""
    frames = [TETRA * 3.0, np.vstack([TETRA[:3] * 3.0, [[0.0, 0.0, 0.0]]])]
    with pytest.raises(ValueError, match=r"^AngularPacking: frame 1: sphere 3 at \[0.0, 0.0, "
                                         r"0.0\] a has no direction from the droplet centre"):
        AngularPacking(universe(frames)).run()
    a = AngularPacking(universe(frames[:1])).run()
    assert np.isfinite(a.results.min_angle_deg).all()
