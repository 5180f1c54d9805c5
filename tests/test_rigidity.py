"""Force balance, rearrangement modes and rattlers of circle packings (Table 1)."""
import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from omm_colloid.cli import main
from omm_colloid.cli_analysis import parse_range
from omm_colloid.packing import load_reference_packing
from omm_colloid.packing import contact_pairs
from omm_colloid.rigidity import (JAM_TOLERANCE, equilibrium_matrix, jam_residual, packing_contacts,
                                  rigidity)

from omm_colloid.reference import PAPER_TABLE1  # reference of the comparison


def tetrahedron():
    return np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(3.0)


def octahedron():
    return np.vstack([np.eye(3), -np.eye(3)])


def icosahedron():
    g = (1 + 5 ** 0.5) / 2
    v = []
    for s1 in (1, -1):
        for s2 in (1, -1):
            v += [[0, s1, s2 * g], [s1, s2 * g, 0], [s2 * g, 0, s1]]
    v = np.array(v, float)
    return v / np.linalg.norm(v, axis=1)[:, None]


@pytest.mark.parametrize("make, nc, nf", [(tetrahedron, 6, 1), (octahedron, 12, 3),
                                          (icosahedron, 30, 9)])
def test_platonic_counts(make, nc, nf):
    e = make()
    rng = np.random.default_rng(3)
    q = Rotation.random(random_state=rng).as_matrix()
    r = rigidity((e @ q.T)[rng.permutation(len(e))] * 3.7)  # rotated, relabelled, scaled
    assert (r.n_c, r.n_f, r.n_m, r.n_d) == (nc, nf, 1, 0)
    assert r.n_s == nf and r.rattlers == [] and r.mobile == [] and r.check
    assert r.n_f <= r.n - 3


def test_equilibrium_matrix_solution_tetrahedron():
    """The symmetric state: equal contact forces f, radial F = -3 f (1 - cos theta)."""
    e = tetrahedron()
    pairs = packing_contacts(e)
    A = equilibrium_matrix(e, pairs)
    assert A.shape == (12, 10)
    x = np.concatenate([np.full(4, -3.0 * (1.0 + 1.0 / 3.0)), np.ones(6)])
    np.testing.assert_allclose(A @ x, 0.0, atol=1e-12)


def test_reference_table1_matches_paper():
    rows = {n: rigidity(load_reference_packing(n)) for n in PAPER_TABLE1}
    for n, r in rows.items():
        assert (r.n_c, r.n_f, r.n_m) == PAPER_TABLE1[n], n
        assert r.n_m == 2 * n - 2 + r.n_f - r.n_c
        assert r.check, n  # n_m = 1 + n_d with n_d from the kinematics
    # N = 5: two equatorial circles each free in a slot (the third is fixed by the rotation)
    assert rows[5].n_d == 2 and rows[5].freedoms == [1, 1] and rows[5].rattlers == []
    # N = 19: one free rattler; N = 20 and 26: two
    assert len(rows[19].rattlers) == 1 and rows[19].freedoms == [2]
    assert len(rows[20].rattlers) == 2 and rows[26].freedoms == [2, 2]


def test_contact_tolerance_is_in_a_gap():
    """The counts do not change when the angular tolerance moves by two decades."""
    for n in (23, 27, 28):
        e = load_reference_packing(n)
        assert len(packing_contacts(e, 1e-10)) == len(packing_contacts(e, 1e-8))


def test_square_pyramid_differs_from_bipyramid():
    """N = 5 with the equator at 90/90/180 deg: 8 contacts, no continuous freedom, sphere 3
    (its four neighbours on one great circle) a rattler; the reference (the bipyramid) has 6
    contacts and two freedoms."""
    e = np.array([[0, 0, 1], [0, 0, -1], [1, 0, 0], [0, 1, 0], [-1, 0, 0]], float)
    r = rigidity(e)
    ref = rigidity(load_reference_packing(5))
    assert (r.n_c, r.n_d, r.rattlers) == (8, 0, [3]) and r.check
    assert (ref.n_c, ref.n_d) == (6, 2) and (r.n_c, r.n_d) != (ref.n_c, ref.n_d)


def test_check_fails_where_a_self_stress_carries_no_radial_force():
    """``Rigidity.check`` (n_m = 1 + n_d) must be able to fail: n_d is counted from the
    kinematics, independently of n_m. Five generic directions with all ten pairs declared in
    contact: the bars alone (K5 in 3D) carry a self-stress with every F_i = 0, so
    n_m = 1 + n_d - (n_s - n_f) = 0 while n_d = 0; a chain of three contacts on four
    directions has 2N - 3 - 3 = 2 freedoms."""
    rng = np.random.default_rng(0)
    e = rng.normal(size=(5, 3))
    i, j = np.triu_indices(5, 1)
    k5 = rigidity(e, pairs=np.stack([i, j], axis=1))
    assert (k5.n_c, k5.n_s, k5.n_f, k5.n_d, k5.n_m) == (10, 3, 2, 0, 0) and not k5.check
    chain = rigidity(rng.normal(size=(4, 3)), pairs=[[0, 1], [1, 2], [2, 3]])
    assert (chain.n_d, chain.n_m) == (2, 3) and chain.check


def test_parse_range():
    assert parse_range("4-6") == [4, 5, 6]
    assert parse_range("4,9,12") == [4, 9, 12]
    assert parse_range("12,4-5") == [4, 5, 12]
    assert parse_range(" 4 - 5 ") == [4, 5]
    for bad in ("4-x", "x", "6-4", "4,,5", "", "3_0", "1_0-12", "+4", "\u0664", "4.0"):
        with pytest.raises(ValueError):
            parse_range(bad)


def test_parse_int_takes_plain_digits_only():
    """Python's int reads 3_0 as 30 (-n 3_0 ran 30 spheres), and +3 or Arabic-Indic digits."""
    from omm_colloid.ranges import parse_int
    assert parse_int(" 12 ") == 12 and parse_int("-3") == -3 and parse_int(7) == 7
    for bad in ("3_0", "+3", "\u0663", "3.0", "", "0x10", "1e3", True):
        with pytest.raises(ValueError, match="not an integer: "):
            parse_int(bad)


def test_parse_float_refuses_underscores(tmp_path):
    """Python's float reads 1_0 as 10: --dv 1_0e-2 had run with dv 0.1, and --budget 1_0 as
    10 s; such numbers are refused, in lists too (--contact-angles 9_0,90)."""
    from omm_colloid.ranges import parse_float, parse_list
    assert parse_float(" 1e-2 ") == 0.01 and parse_float(90) == 90.0
    for bad in ("1_0", "0.0_1", "1_0e-2"):
        with pytest.raises(ValueError, match="not a number: "):
            parse_float(bad)
    with pytest.raises(ValueError, match="'9_0' is not a number"):
        parse_list("9_0,90")
    with pytest.raises(ValueError, match="not a number: True"):   # a config's shake = true
        parse_float(True)
    import argparse
    from omm_colloid.script_options import setting
    for key, bad in (("dv", "1_0e-2"), ("max_steps", "1_0"), ("max_steps", "+5")):
        with pytest.raises(argparse.ArgumentTypeError):   # (the scripts' --dv: the review)
            setting(key)(bad)
    from omm_colloid.script_options import angle_list, int_list, spheres
    assert int_list()(" 3, -1 ") == [3, -1]
    # a value given twice is one (saddles.py --n 4,4 had dried N = 4 twice into its folders)
    assert int_list()("4,4,3,4") == [4, 3] and spheres(form="list")("7,7") == [7]
    assert angle_list("90,30,90.0") == [90.0, 30.0]
    for conv, bad in ((int_list(), "1_0"), (int_list(0), "+7"), (spheres(form="list"), "4_0"),
                      (int_list(), "\u0663")):   # (runs/linear_law_check.py --ns 4_0 ran N = 40)
        with pytest.raises(argparse.ArgumentTypeError, match="is not an integer"):
            conv(bad)
    for argv in (["dry", "-n", "4", "--dv", "1_0e-2"], ["sweep", "-n", "3", "--dv", "0.0_1"],
                 ["critical", "-n", "4", "--budget", "1_0"]):
        p = subprocess.run([sys.executable, "-m", "omm_colloid.cli", *argv, "--out", "x"]
                           if argv[0] != "critical" else
                           [sys.executable, "-m", "omm_colloid.cli", *argv],
                           capture_output=True, text=True, cwd=tmp_path)
        (line,) = p.stderr.strip().splitlines()
        assert p.returncode == 2 and "not a number: '" in line, p.stderr


def test_parse_list():
    from omm_colloid.ranges import parse_list
    assert parse_list(" 30, 90 ,150") == [30.0, 90.0, 150.0]
    assert parse_list("3,1", int, "an integer") == [3, 1]
    for bad, msg in (("", "an empty list: ''"), (" , ", "an empty list"),
                     ("90,,90", "an empty item in '90,,90'"), ("90,", "an empty item"),
                     ("90,x", "'x' is not a number (in '90,x', a comma-separated list)")):
        with pytest.raises(ValueError) as e:
            parse_list(bad)
        assert msg in str(e.value)
    with pytest.raises(ValueError, match="'1.5' is not an integer"):
        parse_list("1.5", int, "an integer")


def test_cli_rigidity_json(capsys):
    assert main(["rigidity", "-n", "4,6,12", "--source", "reference", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["n"], r["n_c"], r["n_f"], r["n_m"], r["rattlers"]) for r in rows] == \
        [(4, 6, 1, 1, []), (6, 12, 3, 1, []), (12, 30, 9, 1, [])]
    assert rows[0]["min_angle_deg"] == pytest.approx(109.4712206, abs=1e-6)


def test_cli_rigidity_simulated_json(capsys):
    assert main(["rigidity", "-n", "4", "--source", "simulated", "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)
    assert (row["n"], row["n_c"], row["n_f"], row["n_m"]) == (4, 6, 1, 1)


@pytest.mark.parametrize("argv, msg", [(["-n", "4-x"], "-n"), (["-n", "3"], "outside"),
                                       (["-n", "4", "--seed", "a"], "--seed")])
def test_cli_rigidity_errors(capsys, argv, msg):
    with pytest.raises(SystemExit) as ex:
        main(["rigidity"] + argv)
    assert ex.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert msg in err[-1] and "Traceback" not in "\n".join(err)


def _touching(directions, contact=2.0):
    """Unit spheres at ``directions`` (unit vectors), scaled so that the closest pair touches."""
    e = np.asarray(directions, float)
    e = e / np.linalg.norm(e, axis=1)[:, None]
    iu = np.triu_indices(len(e), 1)
    chord = np.linalg.norm(e[iu[0]] - e[iu[1]], axis=1).min()
    return e * contact / chord


@pytest.mark.parametrize("n", range(4, 13))
def test_every_reference_critical_packing_is_jammed(n):
    """The best-known (Tammes) packings, spheres touching at the critical radius, hold a pull
    toward their centre (the paper's critical packings are jammed), however they are turned."""
    pos = _touching(load_reference_packing(n)) @ Rotation.random(random_state=n).as_matrix().T
    assert jam_residual(pos) < JAM_TOLERANCE
    assert jam_residual(pos, centre=np.zeros(3)) < JAM_TOLERANCE


def test_loose_or_lopsided_clusters_are_not_jammed():
    tet = _touching([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
    assert jam_residual(tet) < JAM_TOLERANCE
    assert jam_residual(tet * 1.02) == 1.0                 # no contact at all
    # hinged open: 2 and 3 touching; 0 and 1 each touch both, 2.06 a apart (5 contacts)
    s = 1.03 / np.sqrt(3)
    opened = np.array([[np.sqrt(3 - 3 * s * s), 0, np.sqrt(3) * s],
                       [np.sqrt(3 - 3 * s * s), 0, -np.sqrt(3) * s], [0, 1, 0], [0, -1, 0]])
    assert len(contact_pairs(opened, 1.0)) == 5
    assert jam_residual(opened) > 1e-3
    # three touching spheres on one side of the droplet centre: the pull is not balanced
    cap = _touching([[1, 0, 3], [-0.5, 0.87, 3], [-0.5, -0.87, 3]])
    assert jam_residual(cap, centre=np.zeros(3)) > 1e-3
    # a rhombus of four touching spheres (5 contacts) around its own centre: 2N - 3 = 5
    # contacts, but a planar rhombus pulled to its centre is a hoop, balanced; lifted out of
    # its plane by a fifth of a radius (a cap), it is not
    rh = np.array([[0, 0, 0], [2, 0, 0], [1, np.sqrt(3), 0], [1, -np.sqrt(3), 0]])
    c = rh.mean(axis=0)
    assert jam_residual(rh, centre=c) < JAM_TOLERANCE
    assert jam_residual(rh, centre=c - [0, 0, 0.2]) > 1e-3


def test_jam_residual_scale_free():
    """Only geometry matters: the same cluster at twice the size (radii 2) and shifted."""
    pos = _touching(load_reference_packing(9))
    assert jam_residual(2 * pos + 5.0, 2.0) == pytest.approx(jam_residual(pos), abs=1e-12)
    assert jam_residual(2 * pos + 5.0, 2.0) < JAM_TOLERANCE


@pytest.mark.parametrize("n, angle", [(4, 90.0), (6, 150.0), (9, 30.0)])
def test_jam_test_finds_the_openmm_engines_critical_volume(tmp_path, n, angle):
    """The statics test of the Evolver engine's V_c, on the frames of an OpenMM drying: it
    first holds (3 frames in a row) within 5 % of the volume where the OpenMM engine's own
    test (a sphere held off its equilibrium distance) fired; spheres within 1 % of contact
    count as touching, ~3-4 % in volume near V_c (N = 4 at 90 deg: 1.041). Frames read back
    from the DCD."""
    import csv

    from omm_colloid.analysis import load_run
    from omm_colloid.protocol import DryingSettings, dry
    from omm_colloid.system import Colloids

    r = dry(Colloids.uniform(n, angle), DryingSettings(seed=0), out_dir=str(tmp_path))
    rows = list(csv.DictReader(open(tmp_path / "frames.csv")))
    u = load_run(str(tmp_path))
    run, first = 0, None
    for _, row in zip(u.trajectory, rows):
        run = run + 1 if jam_residual(u.atoms.positions / 10.0) < JAM_TOLERANCE else 0
        if run == 3:
            first = float(row["volume"])
            break
    assert first is not None
    assert first / r.critical["volume"] == pytest.approx(1.0, abs=0.05)


@pytest.mark.parametrize("c", [0.5, 1.0, 3.0])
def test_jam_residual_of_a_touching_pair_is_the_hand_value(c):
    """Two touching spheres at (+-1, 0, 0): pulled toward their own centroid they are a
    balanced strut (0); toward a centre (0, -c, 0) off their axis the contact balances only
    the pulls' x components, equal pulls F = 1/2 minimise the rest: residual
    |(0, c/2, 0) / sqrt(1 + c^2)| sqrt 2 = c / sqrt(2 (1 + c^2)) (0.5 at c = 1), the same
    turned and shifted; apart (no contact), 1."""
    pair = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    assert jam_residual(pair) < JAM_TOLERANCE
    expected = c / np.sqrt(2.0 * (1.0 + c * c))
    assert jam_residual(pair, centre=[0.0, -c, 0.0]) == pytest.approx(expected, rel=1e-9)
    q = Rotation.random(random_state=7).as_matrix()
    shift = np.array([2.0, 0.5, -1.0])
    assert jam_residual(pair @ q.T + shift, centre=q @ [0.0, -c, 0.0] + shift) == \
        pytest.approx(expected, rel=1e-9)
    assert jam_residual(1.02 * pair) == 1.0


@pytest.mark.parametrize("make", [tetrahedron, octahedron, icosahedron])
def test_regular_polyhedra_of_touching_spheres_are_jammed_and_stretched_ones_are_not(make):
    """The tetrahedron, octahedron and icosahedron of touching unit spheres hold a pull toward
    their centre (residual 0, relabelled too); stretched by 2 % (no contacts), 1."""
    x = _touching(make())
    assert jam_residual(x) < JAM_TOLERANCE
    assert jam_residual(x[np.random.default_rng(2).permutation(len(x))]) < JAM_TOLERANCE
    assert jam_residual(1.02 * x) == 1.0


def test_jam_residual_lets_a_sphere_out_of_contact_carry_no_pull():
    """F_i >= 0, not > 0 (a rattler of a Tammes packing carries none): one sphere of the
    octahedron lifted 5 % off its contacts leaves the equatorial square, a hoop around the
    centre, balanced with F = 0 on the others, so the cluster counts as jammed; the same
    lift in the tetrahedron leaves a triangle on one side of the centre, which is not."""
    octa = _touching(octahedron())
    lifted = octa.copy()
    lifted[0] *= 1.05
    assert len(contact_pairs(lifted, 1.0)) == 8
    assert jam_residual(lifted, centre=np.zeros(3)) < JAM_TOLERANCE
    tet = _touching(tetrahedron())
    c = tet.mean(axis=0)
    tet[0] = c + 1.05 * (tet[0] - c)
    assert len(contact_pairs(tet, 1.0)) == 3
    assert jam_residual(tet, centre=c) > 1e-3


def test_rigidity_refuses_bad_directions_pairs_or_tolerance_in_one_line():
    """A (3, N) array of directions had been a NumPy broadcast error, a sphere at the origin
    a NaN direction, a contact (0, 99) of 9 spheres an IndexError, (1, 1) or (0, 1.5) taken
    (as a self-contact, as (0, 1)), tol = -1 a packing of no contacts, silently. Each is one
    ValueError naming what is wrong; the reference N = 9 keeps the paper's counts."""
    from omm_colloid.packing import load_reference_packing
    from omm_colloid.rigidity import rigidity, unit_directions
    e = load_reference_packing(9)
    cases = [(lambda: rigidity(e.T), "directions: need positions of shape (N, 3), got shape (3, 9)"),
             (lambda: unit_directions(np.vstack([e, [0.0, 0.0, 0.0]])),
              "directions: sphere 9 is at the droplet centre"),
             (lambda: rigidity(e, pairs=[(0, 99)]), "pairs[0]: [0.0, 99.0] is not two distinct"),
             (lambda: rigidity(e, pairs=[(0, 1), (1, 1)]), "pairs[1]: [1.0, 1.0] is not two"),
             (lambda: rigidity(e, pairs=[(0, 1.5)]), "pairs[0]: [0.0, 1.5] is not two"),
             (lambda: rigidity(e, pairs=[(0, 1, 2)]), "pairs: need shape (n_c, 2), got shape (1, 3)"),
             (lambda: rigidity(e, tol=-1), "tol: must be at least 0, got -1")]
    for call, needle in cases:
        with pytest.raises(ValueError) as err:
            call()
        assert needle in str(err.value) and "\n" not in str(err.value), (needle, str(err.value))
    r = rigidity(e)
    assert (r.n_c, r.n_f, r.n_m) == (18, 3, 1)
    assert rigidity(e, pairs=np.array(r.pairs)).n_c == 18 and rigidity(e, pairs=[]).n_c == 0
