"""Pieces of the large-N path: scalable random start, fast DCD writer, platform choice and
the precision-aware force tolerance of the OpenMM engine."""
import subprocess
import sys
import warnings

import numpy as np
import pytest
import openmm as mm
from openmm import app, unit
from scipy.spatial import cKDTree

from omm_colloid.geometry import DropletState, radius_for_coverage
from omm_colloid.output import DCDWriter
from omm_colloid.protocol import AUTO_CPU_ABOVE, DryingSettings, OpenMMBackend, _platform_for
from omm_colloid.system import Colloids, make_topology, random_start


def _plain_random_start(colloids, d, psi, rng):
    """The O(N^2) rejection loop that random_start replaces (the reference)."""
    dirs = np.zeros((colloids.n, 3))
    placed = 0
    while placed < colloids.n:
        v = rng.normal(size=3)
        v /= np.linalg.norm(v)
        if placed:
            ang = np.arccos(np.clip(dirs[:placed] @ v, -1.0, 1.0))
            if np.any(ang < 1.05 * (psi[:placed] + psi[placed])):
                continue
        dirs[placed] = v
        placed += 1
    return dirs * np.asarray(d)[:, None]


def _start(colloids, coverage=0.3):
    R = radius_for_coverage(coverage, colloids.a, colloids.theta_deg)
    return DropletState(R, colloids.a, colloids.theta_deg)


@pytest.mark.parametrize("colloids", [
    Colloids.uniform(3, 90.0), Colloids.uniform(14, 150.0), Colloids.uniform(300, 30.0),
    Colloids(tuple(np.linspace(0.5, 2.0, 40)), tuple(np.linspace(20.0, 160.0, 40))),
])
def test_random_start_same_as_plain_rejection(colloids):
    st = _start(colloids)
    for seed in (0, 1):
        a = random_start(colloids, st.d, st.psi, np.random.default_rng(seed))
        b = _plain_random_start(colloids, st.d, st.psi, np.random.default_rng(seed))
        np.testing.assert_array_equal(a, b)


def test_random_start_large_n_no_conflict():
    c = Colloids.uniform(5000, 90.0)
    st = _start(c)
    pos = random_start(c, st.d, st.psi, np.random.default_rng(3))
    np.testing.assert_allclose(np.linalg.norm(pos, axis=1), st.d)
    u = pos / np.linalg.norm(pos, axis=1)[:, None]
    sep = 1.05 * 2.0 * st.psi[0]
    pairs = cKDTree(u).query_pairs(2.0 * np.sin(sep / 2.0) * 1.01, output_type="ndarray")
    ang = np.arccos(np.clip(np.einsum("ij,ij->i", u[pairs[:, 0]], u[pairs[:, 1]]), -1, 1))
    assert len(pairs) > 0 and np.all(ang >= sep)
    with pytest.raises(RuntimeError):
        random_start(c, st.d, st.psi * 3.0, np.random.default_rng(0), max_tries=20000)


def test_random_start_takes_none_or_a_seed_and_refuses_bad_input_in_one_line():
    """rng=None had been an AttributeError ('NoneType' object has no attribute 'normal'):
    now fresh entropy (numpy.random.default_rng(), as build(seed=None)); a seed is
    default_rng(seed)'s start. A NaN or negative psi had placed spheres that overlap, a
    scalar d an IndexError, a short d a broadcast error: each is now one line naming it."""
    c = Colloids.uniform(6, 90.0)
    st = _start(c)
    ref = random_start(c, st.d, st.psi, np.random.default_rng(4))
    np.testing.assert_array_equal(random_start(c, st.d, st.psi, 4), ref)
    np.testing.assert_array_equal(random_start(c, st.d, st.psi, np.int64(4)), ref)
    for pos in (random_start(c, st.d, st.psi, None), random_start(c, st.d, st.psi)):
        np.testing.assert_allclose(np.linalg.norm(pos, axis=1), st.d)
    np.testing.assert_allclose(np.linalg.norm(random_start(c, 5.0, 0.1, 0), axis=1), 5.0)
    for args, kind, needle in [
            ((c, st.d, st.psi, "0"), TypeError, "rng: need a numpy.random.Generator, a seed "
                                                "(an integer at least 0) or None, got str: '0'"),
            ((c, st.d, st.psi, True), TypeError, "got bool: True"),
            ((c, st.d, st.psi, -1), ValueError, "rng: a seed must be at least 0, got -1"),
            ((c, st.d, np.full(6, np.nan), 0), ValueError,
             "psi must be finite and at least 0, got nan (sphere 0)"),
            ((c, st.d, -st.psi, 0), ValueError, "psi must be finite and at least 0, got -"),
            ((c, st.d[:5], st.psi, 0), ValueError, "d: 5 values for 6 spheres"),
            ((c, np.inf, st.psi, 0), ValueError, "d must be finite and above 0, got inf"),
            ((c, st.d, np.ones((2, 3)), 0), ValueError, "psi: an array of shape (2, 3)"),
            ((6, st.d, st.psi, 0), TypeError, "colloids: need a Colloids")]:
        with pytest.raises(kind) as e:
            random_start(*args)
        assert needle in str(e.value) and "\n" not in str(e.value), e.value
    with pytest.raises(ValueError, match="^max_tries: must be at least 0, got -1$"):
        random_start(c, st.d, st.psi, 0, max_tries=-1)


def _openmm_dcd(path, top, frames):
    with open(path, "wb") as fh:
        w = app.DCDFile(fh, top, 1.0 * unit.picoseconds)
        for f in frames:
            w.writeModel(f * unit.nanometer)


def test_dcd_writer_bytes_and_append(tmp_path):
    n = 50
    top = make_topology(n)
    rng = np.random.default_rng(0)
    frames = [rng.normal(size=(n, 3)) * 5.0 for _ in range(4)]
    _openmm_dcd(tmp_path / "omm.dcd", top, frames)
    with open(tmp_path / "ours.dcd", "wb") as fh:
        w = DCDWriter(fh, n)
        for f in frames[:2]:
            w.write(f)
    with open(tmp_path / "ours.dcd", "r+b") as fh:  # append: as a resumed run does
        w = DCDWriter(fh, n, append=True)
        assert w.n_frames == 2
        for f in frames[2:]:
            w.write(f)
    a = (tmp_path / "omm.dcd").read_bytes()
    b = (tmp_path / "ours.dcd").read_bytes()
    assert len(a) == len(b)
    # identical but for the two 80-byte remark lines (text and date) at bytes 100..260
    assert a[:100] == b[:100] and a[260:] == b[260:]
    # OpenMM's writer can append to our file
    with open(tmp_path / "ours.dcd", "r+b") as fh:
        app.DCDFile(fh, top, 1.0 * unit.picoseconds, append=True).writeModel(
            frames[0] * unit.nanometer)
    import MDAnalysis as mda
    import mdtraj
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u = mda.Universe(top, str(tmp_path / "ours.dcd"))
    assert u.trajectory.n_frames == 5
    u.trajectory[3]
    np.testing.assert_allclose(u.atoms.positions / 10.0, frames[3], atol=1e-5)
    t = mdtraj.load(str(tmp_path / "ours.dcd"), top=mdtraj.Topology.from_openmm(top))
    np.testing.assert_allclose(t.xyz[4], frames[0], atol=1e-5)
    with open(tmp_path / "ours.dcd", "r+b") as fh:
        with pytest.raises(ValueError):
            DCDWriter(fh, n + 1, append=True)
    with pytest.raises(ValueError):
        DCDWriter(open(tmp_path / "x.dcd", "wb"), n).write(np.full((n, 3), np.nan))


def test_dcd_frames_survive_a_killed_process(tmp_path):
    """Every frame is flushed: a process that dies without closing keeps all its frames."""
    code = ("import os, numpy as np\n"
            "from omm_colloid.output import DCDWriter\n"
            f"fh = open({str(tmp_path / 'k.dcd')!r}, 'wb')\n"
            "w = DCDWriter(fh, 7)\n"
            "for i in range(3):\n"
            "    w.write(np.full((7, 3), float(i)))\n"
            "os._exit(9)\n")
    p = subprocess.run([sys.executable, "-c", code])
    assert p.returncode == 9
    import mdtraj
    t = mdtraj.load(str(tmp_path / "k.dcd"), top=mdtraj.Topology.from_openmm(make_topology(7)))
    assert t.n_frames == 3
    np.testing.assert_allclose(t.xyz[2], 2.0)


def test_platform_auto():
    assert _platform_for("auto", AUTO_CPU_ABOVE)[0].getName() == "Reference"
    plat, props = _platform_for("auto", AUTO_CPU_ABOVE + 1)
    assert plat.getName() == "CPU" and props == {"Threads": "1"}
    assert _platform_for("Reference", 10**5)[0].getName() == "Reference"
    with pytest.raises(ValueError):
        _platform_for("Nope", 10)
    assert _platform_for("CPU", 9, threads=2)[1] == {"Threads": "2"}


@pytest.mark.parametrize("n, extra, shown, record", [
    (4, [], "OpenMM Reference platform (double precision; auto: N <= 200)",
     {"platform": "Reference", "precision": "double", "threads": None}),
    (AUTO_CPU_ABOVE + 1, [], "OpenMM CPU platform (single precision, 1 thread; auto: N > 200)",
     {"platform": "CPU", "precision": "single", "threads": 1}),
    (4, ["--platform", "CPU", "--threads", "2"], "OpenMM CPU platform (single precision, "
     "2 threads)\n", {"platform": "CPU", "precision": "single", "threads": 2})])
def test_dry_names_the_platform_it_ran_on(tmp_path, capsys, n, extra, shown, record):
    """final.json's parameters hold --platform as given ("auto"); which platform a run used,
    its precision and threads had been written nowhere: final.json's openmm, and the
    summary's first line."""
    import json

    from omm_colloid.cli import main
    out = tmp_path / "r"
    assert main(["dry", "-n", str(n), "--max-steps", "1", "--quiet", "--out", str(out),
                 *extra]) == 1   # the cap: failed
    assert shown in capsys.readouterr().out.splitlines()[0] + "\n"
    assert json.loads((out / "final.json").read_text())["openmm"] == record


def test_threads_reach_the_cpu_context_and_are_refused_elsewhere():
    from omm_colloid.protocol import make_backend
    col = Colloids.uniform(9)
    b = make_backend(col, DryingSettings(platform="CPU", threads=2))
    assert b.context.getPlatform().getPropertyValue(b.context, "Threads") == "2"
    for s, needle in [(DryingSettings(threads=2), "N = 9 runs on the Reference"),
                      (DryingSettings(threads=2, platform="Reference"), "not --platform"),
                      (DryingSettings(threads=2, engine="numpy"), "only for the openmm"),
                      (DryingSettings(threads=0), "positive integer")]:
        with pytest.raises(ValueError, match=needle):
            make_backend(col, s)


def test_stability_on_single_precision_uses_the_model_hessian():
    """On the CPU platform (float pair forces) differences of the forces made the octahedron
    a saddle (3 eigenvalues of -38.6 gamma_D); the model's Hessian gives Reference's spectrum."""
    from omm_colloid.protocol import dry
    col = Colloids.uniform(6)
    cpu = dry(col, DryingSettings(platform="CPU"))
    ref = dry(col, DryingSettings(platform="Reference"))
    assert cpu.stability["minimum"] and ref.stability["minimum"]
    assert cpu.second_moment == pytest.approx(12.0, rel=1e-3)
    assert cpu.stability["lowest_eigenvalue"] == pytest.approx(
        ref.stability["lowest_eigenvalue"], rel=1e-4)


def _compressed_ring(n=40, R=30.0, squeeze=0.9995):
    """Spheres in a ring of radius ~R in the plane z = 0, each pair of neighbours overlapping
    by 0.05 % (pair force ~700 gamma_D a): far from the origin, so float32 rounding of the
    positions (2^-24 R) is large against the steepness 1/p of the repulsion."""
    step = 2.0 * squeeze
    phi = 2.0 * np.arcsin(step / (2.0 * R))
    t = np.arange(n) * phi
    return np.c_[R * np.cos(t), R * np.sin(t), np.zeros(n)]


@pytest.mark.parametrize("name", ["Reference", "CPU"])
def test_precision_aware_tolerance(name):
    c = Colloids.uniform(40, 90.0)
    b = OpenMMBackend(c, DryingSettings(platform=name))
    pos = _compressed_ring()
    b.set_positions(pos)
    f = b.context.getState(getForces=True, groups={b.REPULSION_GROUP}).getForces(
        asNumpy=True)._value
    noise = b.force_noise(pos)
    np.testing.assert_array_equal(
        b.context.getState(getPositions=True).getPositions(asNumpy=True)._value, pos)
    fscale = np.max(np.linalg.norm(f, axis=1))
    if name == "Reference":
        assert not b.single_precision
        assert noise < 1e-9 * fscale
    else:
        assert b.single_precision
        # the rounding noise of the single-precision pair force is far above force_tol here
        assert noise > 100 * b.settings.force_tol
        assert noise < 0.1 * fscale


def _one_sphere_held_off(b, c, s):
    """Relax N spheres of ``c`` apart on a droplet of coverage 0.3 in backend ``b``, then
    move sphere 7 off the interface until its restoring force is 1.15 ``s.force_tol``:
    ``(droplet state, relaxed positions, start with sphere 7 moved)`` (a)."""
    st = DropletState(radius_for_coverage(0.3, c.a, c.theta_deg), c.a, c.theta_deg)
    b.set_droplet(st)
    b.set_positions(random_start(c, st.d, st.psi, np.random.default_rng(0)))
    pos, _, fmax = b.relax()
    assert fmax < s.force_tol
    e = pos[7] / np.linalg.norm(pos[7])
    trial = pos.copy()
    trial[7] += 1e-3 * e                      # off the interface: a linear restoring force
    k = np.linalg.norm(b.forces(trial)[7]) / 1e-3
    start = pos.copy()
    start[7] += 1.15 * s.force_tol / k * e
    return st, pos, start


@pytest.mark.parametrize("tighten, radius", [(False, 1.0), (True, 1.0), (True, 0.5)])
def test_relax_meets_the_largest_force_where_the_rms_is_met(tighten, radius):
    """From N = 101 on OpenMM's criterion (the RMS of the particles' forces below 0.1
    force_tol) can hold while one sphere's force is above force_tol: here the only force is
    one sphere's, 1.15 force_tol, so the RMS is 1.15 force_tol / sqrt(150) < 0.1 force_tol.
    The rule before (``TIGHTEN_RMS = False``) then called the minimiser 20 times without a
    move; the shipped rule lowers the RMS target and meets force_tol, also for spheres of
    0.5 a (the Context in units of the smallest radius, force_tol scaled with it)."""
    from omm_colloid.protocol import scaled_settings
    c = Colloids.uniform(150, 90.0, radius)
    s = scaled_settings(DryingSettings(platform="Reference"), c)
    b = OpenMMBackend(c, s)
    assert b.TIGHTEN_RMS   # the class default
    b.TIGHTEN_RMS = tighten
    st, pos, start = _one_sphere_held_off(b, c, s)
    f = b.forces(pos)
    assert np.max(np.linalg.norm(f, axis=1)) < 1e-3 * s.force_tol   # free spheres: no force
    f = b.forces(start)
    fmax0 = np.max(np.linalg.norm(f, axis=1))
    assert fmax0 == pytest.approx(1.15 * s.force_tol, rel=1e-3)
    assert np.sqrt(np.mean(np.sum(f ** 2, axis=1))) < 0.1 * s.force_tol
    pos, _, fmax = b.relax()
    if tighten:
        assert fmax < s.force_tol and b.tightened >= 1
        assert np.linalg.norm(pos[7]) == pytest.approx(st.d, abs=1e-5 * radius)
    else:   # the rule before: 20 calls, none of which moved
        assert b.rounds == s.max_relax_rounds and b.tightened == 0
        assert fmax == pytest.approx(fmax0, rel=1e-6)


def test_relax_ends_where_a_lower_rms_target_does_not_help(monkeypatch):
    """Where the minimiser cannot move (here it does nothing: the floor a single-precision
    energy sets), one round with a lowered target is tried, then the relaxation ends: 2
    calls, not the 20 of the round budget."""
    c = Colloids.uniform(150, 90.0)
    s = DryingSettings(platform="Reference")
    b = OpenMMBackend(c, s)
    _, _, start = _one_sphere_held_off(b, c, s)
    b.set_positions(start)
    calls = []
    monkeypatch.setattr(mm.LocalEnergyMinimizer, "minimize",
                        lambda context, tol, iterations, *r: calls.append(tol))
    _, _, fmax = b.relax()
    assert fmax > s.force_tol and b.rounds == 2 and b.tightened == 1
    assert len(calls) == 2 and calls[1] < 0.5 * calls[0]
