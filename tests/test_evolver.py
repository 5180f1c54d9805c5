"""The Surface Evolver engine: its line integrals, its equilibrium, a short run and its errors.

Tests that run Evolver are skipped when the binary is missing (``.ci/run`` installs it with
``apt-get install evolver-nox``); the others always run.
"""
import csv
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from omm_colloid import evolver as ev
from omm_colloid.geometry import (DropletState, center_distance, cos_beta, interface_energy,
                                  liquid_volume, radius_from_volume)
from omm_colloid.protocol import DryingSettings
from omm_colloid.system import Colloids

try:
    ev.find_evolver()
    HAVE_EVOLVER = True
except ev.EvolverNotFound:
    HAVE_EVOLVER = False
needs_evolver = pytest.mark.skipif(not HAVE_EVOLVER,
                                   reason="Surface Evolver binary not installed "
                                          "(apt-get install evolver-nox)")


def _line_integral(expr3, values, curve):
    """Integrate the Evolver 1-form ``expr3`` (three strings) along a closed polyline."""
    total = 0.0
    env = {"sqrt": np.sqrt, **values}
    code = [compile(e.replace("^", "**"), "<integrand>", "eval") for e in expr3]
    for p, q in zip(curve, np.roll(curve, -1, axis=0)):
        for t, w in zip((0.5 - 0.5 / np.sqrt(3), 0.5 + 0.5 / np.sqrt(3)), (0.5, 0.5)):
            x = p + t * (q - p)
            env.update(x=x[0], y=x[1], z=x[2])
            total += w * sum(float(eval(c, env)) * dq for c, dq in zip(code, q - p))
    return total


@pytest.mark.parametrize("chi_deg", [30.0, 90.0, 150.0])
def test_wetted_area_and_volume_integrands(chi_deg):
    """A circle at polar angle chi about q on a sphere: the energy 1-form gives
    -cos(theta) 2 pi a^2 (1 - cos chi), the content 1-form the cap's symmetric content."""
    a, c = 1.3, np.array([0.4, -0.2, 2.0])
    q = np.array([0.0, 0.6, -0.8])
    u, v = ev._frame(q)
    chi = np.deg2rad(chi_deg)
    phi = np.linspace(0.0, 2 * np.pi, 2000, endpoint=False)
    # counter-clockwise about the outward normal at q: the free surface's boundary orientation
    ring = c + a * (np.cos(chi) * q + np.sin(chi) * (np.cos(phi)[:, None] * u
                                                     + np.sin(phi)[:, None] * v))
    vals = {"cx1": c[0], "cy1": c[1], "cz1": c[2], "qx1": q[0], "qy1": q[1], "qz1": q[2],
            "ra1": a, "cth1": 0.25}
    wE, wV = ev._sphere_integrands(1)
    area = 2 * np.pi * a * a * (1 - np.cos(chi))
    assert _line_integral(wE, vals, ring) == pytest.approx(-0.25 * area, rel=1e-5)
    # symmetric content of the cap with normal -r/a: -(1/3a) (c . int r dA + a^2 A)
    int_r = q * np.pi * a ** 3 * np.sin(chi) ** 2
    expected = -(c @ int_r + a * a * area) / (3 * a)
    assert _line_integral(wV, vals, ring) == pytest.approx(expected, rel=1e-5)


def test_mesh_has_one_hole_per_sphere():
    R, th = 3.0, np.full(4, 90.0)
    dirs = np.array([[0, 0, 1.0], [1, 0, 0], [0, 1, 0], [0, -0.6, -0.8]])
    verts, tris, on_line = ev.contact_mesh(R, dirs, cos_beta(R, np.ones(4), th), 10)
    assert np.allclose(np.linalg.norm(verts, axis=1), R)
    edges, fe = ev._edges(tris)
    count = np.zeros(len(edges) + 1, int)
    for row in fe:
        for k in row:
            count[abs(k)] += 1
    boundary = edges[count[1:] == 1]
    assert len(boundary) == 4 * 10                        # one closed loop per contact line
    assert np.all(on_line[boundary] >= 0)
    # Euler characteristic of a sphere with 4 holes: V - E + F = 2 - 4
    assert len(verts) - len(edges) + len(tris) == -2


def test_a_mesh_finer_than_its_bound_is_refused_before_it_is_built():
    """A spacing of 1e-3 a on a droplet of radius 3 a asks for 1.3e8 vertices (it was built
    for more than 10 minutes in 5 GB): EngineStop naming the spacing, before any point is
    made; one just finer than the bound too; a coarser one is built."""
    from omm_colloid.protocol import EngineStop
    R, th = 3.0, np.full(4, 90.0)
    dirs = np.array([[0, 0, 1.0], [1, 0, 0], [0, 1, 0], [0, -0.6, -0.8]])
    cb = cos_beta(R, np.ones(4), th)
    with pytest.raises(EngineStop, match=r"edge length of 0.001 a \(spacing\) on the droplet "
                       r"of radius 3 a needs 1.31e\+08 vertices, more than 1e\+06"):
        ev.contact_mesh(R, dirs, cb, 10, spacing=1e-3)
    h = (4.0 * np.pi * R * R / (0.5 * np.sqrt(3.0) * ev.MAX_MESH_VERTICES)) ** 0.5
    with pytest.raises(EngineStop):
        ev.contact_mesh(R, dirs, cb, 10, spacing=0.999 * h)
    assert ev.contact_mesh(R, dirs, cb, 10, spacing=30 * h)[0].shape[1] == 3
    # under the option max_vertices (a mesh rebuilt after the start: a resume without its
    # surface) the line names the option too, which had been left out
    with pytest.raises(EngineStop, match=r"more than 1e\+04 \(engine option max_vertices\): "
                       r"give a larger spacing or raise max_vertices, up to 1e\+06"):
        ev.contact_mesh(R, dirs, cb, 10, spacing=1e-2, max_vertices=10_000)


@needs_evolver
def test_a_run_script_given_a_start_mesh_too_fine_says_so_in_one_line(tmp_path):
    """The refusal is a RunRefused, which the run scripts' quiet_pipe reports in one line,
    exit 2, as ``omm-colloid dry`` does: runs/evolver_speed.py (and evolver_table,
    evolver_reduced, evolver_profile) at 5 deg had ended in a ValueError traceback, exit 1."""
    script = os.path.join(os.path.dirname(os.path.dirname(__file__)), "runs", "evolver_speed.py")
    p = subprocess.run([sys.executable, script, "--n", "4", "--angle", "5", "--steps", "1",
                        "--out", str(tmp_path / "x"), "--quiet"], capture_output=True,
                       text=True, timeout=120)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert lines[0].startswith("evolver_speed.py: error: Surface Evolver engine: contact "
                               "angle 5 deg: the start mesh needs")


@needs_evolver
@pytest.mark.parametrize("angle, needs, coarse", [(5.0, "3e+04", "spacing=0.098"),
                                                  (175.0, "3e+04", "spacing=0.022"),
                                                  (2.0, "1.9e+05", "spacing=0.098")])
def test_a_start_mesh_too_fine_to_relax_is_refused_before_the_run(tmp_path, monkeypatch,
                                                                  angle, needs, coarse):
    """Contact lines shrink as sin(theta): at 2-5 and 175-178 deg the start mesh of N = 4
    has 3e4-2e5 vertices, and the run had hung (N = 4 at 5 deg had not relaxed its first
    step in 12 min). Now ``dry`` refuses it in one line before any file or Evolver, naming
    the angle, the size and the options that coarsen it; what it suggests passes the check,
    as does a larger max_vertices, and the default angles are not touched."""
    p = subprocess.run([sys.executable, "-m", "omm_colloid.cli", "dry", "-n", "4",
                        "--contact-angle", f"{angle:g}", "--engine", "evolver", "--out",
                        str(tmp_path / "x"), "--quiet"], capture_output=True, text=True,
                       timeout=120)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1 and not (tmp_path / "x").exists(), p.stderr
    assert lines[0].startswith("omm-colloid dry: error: Surface Evolver engine: ")   # (no --out)
    assert (f"contact angle {angle:g} deg: the start mesh needs {needs} free-surface "
            f"vertices") in lines[0]
    assert "more than max_vertices 10000" in lines[0] and f"give engine option {coarse} or " \
        "more" in lines[0]
    from omm_colloid.protocol import dry as protocol_dry
    col, seen = Colloids.uniform(4, angle), []
    real = ev.Backend.check_start

    def check_start(b, pos, state):
        seen.append((pos, state))
        return real(b, pos, state)
    with monkeypatch.context() as m:
        m.setattr(ev.Backend, "check_start", check_start)
        with pytest.raises(ValueError, match="the start mesh needs"):
            protocol_dry(col, DryingSettings(engine="evolver"), out_dir=str(tmp_path / "y"))
    assert not (tmp_path / "y").exists()
    (pos, st), = seen   # the protocol's start: what the suggested options pass
    for option in (coarse, "max_vertices=1000000"):
        key, value = option.split("=")
        b = ev.Backend(col, DryingSettings(), {key: json.loads(value)})
        assert b.check_start(pos, st) is None and b.session is None
    for fine in (20.0, 90.0, 150.0, 160.0):   # the record's angles: as before
        col = Colloids.uniform(4, fine)
        st = DropletState(1.2 if fine < 90 else 0.6, col.a, col.theta_deg)
        start = pos / np.linalg.norm(pos, axis=1)[:, None] * st.d[:, None]
        assert ev.Backend(col, DryingSettings()).check_start(start, st) is None


def test_start_circles_of_spheres_on_the_interface_are_young_s():
    """Geometry limit: spheres at their interface distances d_i(R) meet the droplet sphere in
    the contact circles of Young's angle (the spherical state's cos beta), mixed angles too,
    and the mesh sphere stays R; a sphere out of reach and two overlapping circles are
    refused, naming the spheres."""
    from omm_colloid.protocol import EngineStop
    R, th = 1.7, np.array([20.0, 90.0, 150.0, 160.0])
    st = DropletState(R, np.ones(4), th)
    dirs = np.array([[0, 0, 1.0], [1, 0, 0], [0, 1, 0], [0, -0.6, -0.8]])
    assert np.allclose(ev.start_contact_circles(R, dirs, st.d, np.ones(4)), st.cos_beta,
                       rtol=0, atol=1e-12)
    with pytest.raises(EngineStop, match="sphere 3 at 3.2 a from the droplet centre does not "
                                         "meet the droplet sphere of radius 1.7 a"):
        ev.start_contact_circles(R, dirs, np.array([1.7, 1.7, 3.2, 1.7]), np.ones(4))
    # the mesh sphere: R where every sphere reaches it, else moved to where each is 0.02 a in
    assert ev.start_mesh_radius(R, st.d, np.ones(4)) == R
    far = np.array([1.2, 1.7, 1.76, 1.5])
    assert ev.start_mesh_radius(0.75, far, np.ones(4)) == pytest.approx(0.78, abs=1e-12)
    assert ev.start_mesh_radius(0.75, np.array([0.1, 3.0]), np.ones(2)) == 0.75   # no range
    close = np.array([[0, 0, 1.0], [0, 0.2, 0.98], [1, 0, 0], [0, -0.6, -0.8]])
    close /= np.linalg.norm(close, axis=1)[:, None]
    with pytest.raises(EngineStop, match="contact circles of spheres 1 and 2 overlap"):
        ev.start_contact_circles(R, close, np.full(4, 1.9), np.ones(4))


#: the imports of the small scripts that the tests below run in a subprocess of their own
_SCRIPT_IMPORTS = ("import numpy as np\n"
                   "from omm_colloid import evolver as ev\n"
                   "from omm_colloid.geometry import DropletState\n"
                   "from omm_colloid.protocol import DryingSettings\n"
                   "from omm_colloid.system import Colloids\n")


@needs_evolver
def test_a_start_below_the_critical_volume_keeps_the_spheres_where_they_are():
    """A start whose spheres are off the interface (a jammed tetrahedron of touching spheres,
    1.2247 a from the centre, where d(R) = 1.1995 a at 120 deg) is meshed around the spheres
    where they are: projected onto d(R) they would overlap by 2 % of d0. The first relaxation
    keeps the tetrahedron (pair distances within 0.5 % of 2 a) with no vertex in a sphere."""
    col = Colloids.uniform(4, 120.0)
    tet = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) / np.sqrt(2)
    st = DropletState(0.33, col.a, col.theta_deg)
    assert np.all(np.linalg.norm(tet, axis=1) - st.d > 0.02)
    b = ev.Backend(col, DryingSettings())
    try:
        b.set_positions(tet)
        b.set_droplet(st)
        assert np.allclose(b._read_centres(), tet, rtol=0, atol=1e-12)
        pos, energy, _ = b.relax()
        pair = np.linalg.norm(pos[:, None] - pos[None], axis=2)[np.triu_indices(4, 1)]
        assert np.all(np.abs(pair / 2.0 - 1.0) < 5e-3) and np.isfinite(energy)
        assert b.penetration <= 0.0
    finally:
        b.close()


@needs_evolver
def test_a_start_already_jammed_has_no_critical_volume_of_its_own(tmp_path):
    """Started from a jammed frame of another run (the OpenMM engine's at 0.8 of its V_c),
    the run reports no critical volume and start_below_critical, as the OpenMM engine does:
    the Evolver's jam test needs critical_steps = 3 frames in a row, and the run had reported
    its frame 2 as V_c."""
    from omm_colloid.analysis import start_from_run
    from omm_colloid.protocol import dry as protocol_dry
    col = Colloids.uniform(4, 90.0)
    omm = protocol_dry(col, DryingSettings(), out_dir=str(tmp_path / "omm"))
    k = next(f["frame"] for f in omm.frames if f["volume"] < 0.8 * omm.critical["volume"])
    start = start_from_run(str(tmp_path / "omm"), 4, frame=k)
    r = protocol_dry(col, DryingSettings(engine="evolver", engine_options={"max_steps": 3}),
                     out_dir=str(tmp_path / "ev"), start=start)
    fin = json.load(open(tmp_path / "ev" / "final.json"))
    assert len(r.frames) == 4 and r.critical is None and fin["critical"] is None
    assert fin["start_below_critical"] is True


_CUBE = """vertices
1 0 0 0
2 1 0 0
3 1 1 0
4 0 1 0
5 0 0 1
6 1 0 1
7 1 1 1
8 0 1 1
edges
1 1 2
2 2 3
3 3 4
4 4 1
5 5 6
6 6 7
7 7 8
8 8 5
9 1 5
10 2 6
11 3 7
12 4 8
faces
1 1 10 -5 -9
2 2 11 -6 -10
3 3 12 -7 -11
4 4 9 -8 -12
5 -4 -3 -2 -1
6 5 6 7 8
bodies
1 1 2 3 4 5 6 volume 1
"""


@needs_evolver
def test_a_datafile_cut_inside_a_block_is_an_engine_stop_not_a_hang(tmp_path, monkeypatch):
    """A datafile that ends inside a ``{ ... }`` block (a cut surface dump) leaves Surface
    Evolver waiting for the rest, swallowing the command that marks the end of the load:
    the session had waited for ever (runs/evolver_pole_check.py on a cut .fe, a resume of a
    damaged surface). After LOAD_TIMEOUT_S the load ends in EngineStop naming the file; a
    sound file loads as before."""
    import time
    from omm_colloid.protocol import EngineStop
    good, cut = tmp_path / "cube.fe", tmp_path / "cut.fe"
    good.write_text(_CUBE)
    cut.write_text(_CUBE + "read\nfoo := { print 1;\n")
    monkeypatch.setattr(ev, "LOAD_TIMEOUT_S", 1.0)
    t0 = time.time()
    with pytest.raises(EngineStop, match="did not load .*cut.fe in 1 s: it waits for more"):
        ev.EvolverSession(str(cut))
    assert time.time() - t0 < 30
    s = ev.EvolverSession(str(good))
    try:
        assert s.values(["total_area"]) == [6.0]
    finally:
        s.close()


#: an Evolver command that never ends (the kind of hang the command timeout stops)
_FOREVER = "ommc_n := 0; while 1 do ommc_n := ommc_n + 1"


@needs_evolver
def test_a_command_that_never_ends_is_stopped_not_waited_for(tmp_path):
    """A command that never ends (here a ``while`` loop; a ``mesh_upkeep`` could hold one)
    had kept the session waiting for ever: now Evolver is killed after the session's
    ``timeout`` (or the call's) and EngineStop names the command; sound commands answer as
    before, and no timeout is the default of a bare session."""
    from omm_colloid.protocol import EngineStop
    cube = tmp_path / "cube.fe"
    cube.write_text(_CUBE)
    s = ev.EvolverSession(str(cube), timeout=2.0)
    try:
        assert s.values(["total_area"]) == [6.0]
        t0 = time.time()
        with pytest.raises(EngineStop, match=r"did not finish a command in 2 s \(on: ommc_n "
                                             r":= 0; while .*\): stopped as hung"):
            s.run(_FOREVER)
        assert time.time() - t0 < 30 and s.proc.poll() is not None
    finally:
        s.close()
    s = ev.EvolverSession(str(cube))
    try:
        assert s.timeout is None
        with pytest.raises(EngineStop, match="in 1 s"):
            s.run(_FOREVER, timeout=1.0)
    finally:
        s.close()


@needs_evolver
@pytest.mark.parametrize("hangs", ["once", "always"])
def test_a_hung_step_ends_the_run_failed_with_its_frames(tmp_path, monkeypatch, hangs):
    """A step whose Evolver command never ends: after ``command_timeout`` Evolver is killed
    and the step is redone on a new process from the dump before it (``retry_splits``, as
    after a crash); a hang that comes back every time ends the run "failed", its frames and
    that dump kept, the message naming the hang. Before, the run waited for ever."""
    real, tries = ev.Backend._relax, []

    def hanging(b):
        if len(b.rounds) == 2 and (hangs == "always" or not tries):   # from step 2 on
            tries.append(b.session.timeout)
            b.session.run(_FOREVER)
        return real(b)
    monkeypatch.setattr(ev.Backend, "_relax", hanging)
    out = tmp_path / "run"
    t0 = time.time()
    r = ev.dry(Colloids.uniform(3, 90.0), DryingSettings(engine="evolver", seed=1),
               out_dir=str(out), options={"line_points": 6, "etol": 1e-4, "settle": 0,
                                          "command_timeout": 3, "retry_splits": 1,
                                          "fallback_newton": False, "max_steps": 2})
    fin = json.load(open(out / "final.json"))
    assert time.time() - t0 < 120 and tries[0] == 3.0
    assert fin["evolver"]["evolver_restarts"] == 1   # (the half step: on a new process)
    rows = list(csv.DictReader(open(out / "frames.csv")))
    if hangs == "once":   # redone in halves on a new Evolver: the run goes on
        assert len(tries) == 1 and len(r.frames) == len(rows) == 3
        assert fin["evolver"]["split_steps"] == 1 and "hung" not in r.message   # (the cap)
        return
    assert len(tries) == 2 and r.status == "failed" and len(r.frames) == len(rows) == 2
    assert r.message.startswith("Surface Evolver did not finish a command in 3 s (on: "
                                "ommc_n := 0; while") and "stopped as hung" in r.message
    assert "(volume" in r.message and "step 2)" in r.message
    assert os.path.exists(r.paths["evolver_before_failure"])
    assert "> " + _FOREVER in open(r.paths["evolver_failure_log"]).read()


def test_the_default_command_timeout_grows_with_the_mesh_and_the_spheres():
    """None (the default): 600 s plus 1e-4 s per vertex and energy evaluation of the heaviest
    command, far above what a command costs (N = 9, 516 vertices: a joint Newton step took
    6.4 s, the bound is 856 s); a number: that."""
    b = ev.Backend.__new__(ev.Backend)
    b.opt, b.colloids = dict(ev.EVOLVER_DEFAULTS), Colloids.uniform(9, 90.0)
    b.n_vertices = 516
    assert b.command_timeout_s() == pytest.approx(600 + 1e-4 * 516 * (2 * 24 ** 2 + 3800))
    assert b.command_timeout_s() > 100 * 6.37
    b.n_vertices = 2 * 516
    assert b.command_timeout_s() - 600 == pytest.approx(2 * (1e-4 * 516 * 4952))
    b.opt["command_timeout"] = 42
    assert b.command_timeout_s() == 42.0


@needs_evolver
def test_evolver_does_not_outlive_a_script_that_crashes(tmp_path):
    """A script that dies with an exception after a relaxation, without closing its backend,
    takes its Evolver with it (before, that Evolver kept spinning on its closed stdin at
    ~40-100 % of a core) and removes the backend's folder (before session 24 it stayed in
    the temporary directory)."""
    script = tmp_path / "crash.py"
    script.write_text(
        _SCRIPT_IMPORTS +
        "col = Colloids.uniform(4, 120.0)\n"
        "tet = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(2)\n"
        "b = ev.Backend(col, DryingSettings())\n"
        "b.set_positions(tet)\n"
        "b.set_droplet(DropletState(0.33, col.a, col.theta_deg))\n"
        "b.relax()\n"
        "print(b.workdir, b.session.proc.pid, flush=True)\n"
        "raise RuntimeError('crash')\n")
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True)
    assert p.returncode == 1 and "RuntimeError: crash" in p.stderr
    workdir, pid = p.stdout.split()[-2], int(p.stdout.split()[-1])
    time.sleep(1.0)
    alive = subprocess.run(["ps", "-p", str(pid), "-o", "pid="], capture_output=True, text=True)
    assert alive.stdout.strip() == "", f"Evolver {pid} outlived its script"
    assert not os.path.exists(workdir), f"{workdir} outlived its script"


@needs_evolver
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_evolver_does_not_outlive_a_script_that_is_killed(tmp_path, sig):
    """A script killed by a signal that skips Python's exit handlers (SIGTERM without a
    handler, SIGKILL) while its Evolver works on a long command takes that Evolver with it:
    session 27 found three Evolvers of SIGTERM'd scripts still busy at 50-74 % of a core
    each, minutes later. (An idle Evolver exits on its closed stdin by itself.)"""
    import signal
    script = tmp_path / "hold.py"
    script.write_text(
        _SCRIPT_IMPORTS +
        "col = Colloids.uniform(2, 90.0)\n"
        "b = ev.Backend(col, DryingSettings(), {'line_points': 6})\n"
        "b.set_positions(np.array([[0, 0, -1.0], [0, 0, 1.0]]))\n"
        "b.set_droplet(DropletState(2.0, col.a, col.theta_deg))\n"
        "print(b.session.proc.pid, flush=True)\n"
        "b.session.run('g 1000000')\n")             # minutes of work
    p = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        pid = int(p.stdout.readline())
        os.kill(pid, 0)                                  # Evolver runs
        p.send_signal(getattr(signal, sig))
        p.wait(timeout=10)
        for _ in range(50):
            state = subprocess.run(["ps", "-p", str(pid), "-o", "stat="], capture_output=True,
                                   text=True).stdout.strip()
            if state in ("", "Z"):                       # gone, or dead and not yet reaped
                break
            time.sleep(0.1)
        assert state in ("", "Z"), f"Evolver {pid} outlived its {sig}ed script ({state})"
    finally:
        if p.poll() is None:
            p.kill()
        try:
            os.kill(pid, signal.SIGKILL)                 # one left behind by a failure
        except (OSError, NameError):
            pass


def test_missing_binary_error(monkeypatch, tmp_path):
    monkeypatch.setenv("OMM_COLLOID_EVOLVER", "no-such-evolver-binary")
    with pytest.raises(ev.EvolverNotFound, match="not found"):
        ev.find_evolver()
    env = dict(os.environ, OMM_COLLOID_EVOLVER="no-such-evolver-binary")
    p = subprocess.run([sys.executable, "-m", "omm_colloid.cli", "dry", "-n", "4", "--engine",
                        "evolver", "--out", str(tmp_path / "x"), "--quiet"],
                       capture_output=True, text=True, env=env)
    assert p.returncode == 2
    last = p.stderr.strip().splitlines()[-1]
    assert "--engine evolver" in last and "not found" in last


def test_a_binary_that_is_not_evolver_is_refused(tmp_path):
    # it had started, exited at once, and the run failed ("Surface Evolver exited (code 0)")
    true = shutil.which("true")
    with pytest.raises(ev.EvolverNotFound, match="is not Surface Evolver"):
        ev.find_evolver(true)
    p = subprocess.run([sys.executable, "-m", "omm_colloid.cli", "dry", "-n", "4", "--engine",
                        "evolver", "--engine-option", f"binary={true}",
                        "--out", str(tmp_path / "x"), "--quiet"], capture_output=True, text=True)
    assert p.returncode == 2 and not (tmp_path / "x").exists()
    last = p.stderr.strip().splitlines()
    assert len(last) == 1 and "is not Surface Evolver" in last[0], p.stderr


def _richardson(e12, e16):
    """Order-2 Richardson extrapolation of errors measured on 12- and 16-point lines."""
    return (16**2 * e16 - 12**2 * e12) / (16**2 - 12**2)


def _young_errors(theta, R, line_points):
    """Two spheres of contact angle ``theta`` relaxed on a droplet of radius ``R`` with
    ``line_points``-point contact lines: the relative errors of their centre distances and
    contact-line radii against Young's angle on the fitted droplet, and the run's checks."""
    col = Colloids.uniform(2, theta)
    b = ev.Backend(col, DryingSettings(), {"line_points": line_points, "etol": 1e-5})
    try:
        st = DropletState(R, col.a, col.theta_deg)
        b.set_positions(np.array([[0, 0, 1.0], [1.0, 0, 0]]) * st.d[:, None])
        b.set_droplet(st)
        pos, _, _ = b.relax()
        r = np.linalg.norm(pos, axis=1)
        d = center_distance(b.fit_radius, col.a, col.theta_deg)
        # each contact line is the circle where the sphere meets the droplet at angle theta:
        # radius R a sin(theta) / d (the triangle droplet centre, sphere centre, line point)
        rho = b.fit_radius * col.a * np.sin(np.deg2rad(theta)) / r
        errors = r / d - 1.0, np.asarray(b.line_radii) / rho - 1.0
        assert b.session.values(["body[1].volume"])[0] == pytest.approx(b.volume, rel=1e-8)
        # far from where the supplementary angle would put them (1.7 a away at 30 deg)
        other = center_distance(b.fit_radius, col.a, 180.0 - col.theta_deg)
        assert np.all(np.abs(r - d) < 0.2 * np.abs(other - d))
        workdir = b.workdir
        assert os.path.isfile(os.path.join(workdir, "droplet.fe"))
    finally:
        b.close()
    assert not os.path.exists(workdir)   # close removes Evolver's folder
    return errors


@needs_evolver
@pytest.mark.parametrize("theta, R", [(30.0, 3.0), (150.0, 1.5)])
def test_two_spheres_converge_to_young_angle_as_the_lines_are_refined(theta, R):
    """Relaxed on a droplet of radius R with 12- and then 16-point contact lines, each
    sphere's centre converges to where Young's angle puts it, d = sqrt(R^2 + a^2 - 2 R a
    cos theta), and its contact line to that circle, radius R a sin(theta) / d, at second
    order in the line spacing. Measured (session 31): centres -1.67 / -0.96 % (30 deg,
    R = 3) and +1.52 / +0.85 % (150 deg, R = 1.5), line radii -10.2 / -5.5 % and
    -23.9 / -12.4 %; the errors shrink 1.7-1.9 times, and their Richardson extrapolation
    (order 2) lies within -0.05 / +0.6 % and -0.01 / +2.4 % of Young's. A contact angle off
    by 1 deg moves d by 0.2-0.25 %, the supplementary angle by 40-80 %. (On 8-point lines
    the finite-difference parameter steps can throw a sphere off the droplet: too coarse.)"""
    (c12, l12), (c16, l16) = _young_errors(theta, R, 12), _young_errors(theta, R, 16)
    for e12, e16 in ((c12, c16), (l12, l16)):
        assert np.all(np.abs(e16) < np.abs(e12) / 1.5)   # the mesh error falls ...
    assert np.all(np.abs(_richardson(c12, c16)) < 3e-3)   # ... to Young's angle
    assert np.all(np.abs(_richardson(l12, l16)) < 4e-2)


@needs_evolver
def test_steric_shell_moves_young_angle_to_the_core():
    """With ``steric_shell`` 0.1 the liquid wets a core of 0.9 a: a sphere at 90 deg sits at
    d = sqrt(R^2 + 0.81 a^2), 2.5 % closer to the droplet centre than sqrt(R^2 + a^2) at
    R = 1.5 (16-point lines: within 0.5 %, with or without the shell), and the repulsion
    still acts at 2 a."""
    col = Colloids.uniform(2, 90.0)
    b = ev.Backend(col, DryingSettings(), {"etol": 1e-5, "steric_shell": 0.1})
    try:
        st = DropletState(1.5, col.a, col.theta_deg)
        b.set_positions(np.array([[0, 0, 1.0], [1.0, 0, 0]]) * st.d[:, None])
        b.set_droplet(st)
        pos, _, _ = b.relax()
        r = np.linalg.norm(pos, axis=1)
        # the liquid volume is the protocol's (about spheres of radius a) ...
        assert b.session.values(["body[1].volume"])[0] == pytest.approx(
            liquid_volume(1.5, col.a, col.theta_deg), rel=1e-8)
        assert b.fit_radius < 1.5   # ... so the droplet about the smaller cores is smaller
        core = np.ravel(center_distance(b.fit_radius, 0.9, 90.0))[0]
        assert r == pytest.approx(core, rel=0.01)
        assert np.all(np.ravel(center_distance(b.fit_radius, 1.0, 90.0))[0] - r > 0.03)
        assert "/2)" in open(os.path.join(b.workdir, "droplet.fe")).read()   # d0 = 1 + 1
    finally:
        b.close()
    with pytest.raises(ValueError, match=r"steric_shell: must lie in \[0, 0.5\), got 0.6"):
        ev.Backend(col, DryingSettings(), {"steric_shell": 0.6})


def _two_spheres(options, angle=90.0, R=1.5):
    """A Backend with ``options``: two spheres of contact angle ``angle`` (deg) a quarter turn
    apart, relaxed at droplet radius ``R`` (the caller closes it)."""
    col = Colloids.uniform(2, angle)
    b = ev.Backend(col, DryingSettings(), options)
    try:
        st = DropletState(R, col.a, col.theta_deg)
        b.set_positions(np.array([[0, 0, 1.0], [1.0, 0, 0]]) * st.d[:, None])
        b.set_droplet(st)
        b.relax()
    except BaseException:
        b.close()
        raise
    return col, b


@needs_evolver
@pytest.mark.parametrize("failure", ["mesh", "crash", "crash in set_droplet",
                                     "crash in the dump"])
def test_failed_step_is_undone_and_redone_in_halves(failure):
    """retry_splits: a volume step whose relaxation fails is undone (the surface reloaded from
    the dump taken before it) and redone as two half steps; it ends at the target volume with
    the spheres where an unbroken step puts them. The failure is injected once: a mesh
    failure, or Evolver itself dying (then a new Evolver process starts on the dump), in the
    relaxation or while the new droplet is set (after the dump: relax() redoes the step), or
    in that dump itself (then the step before is undone too, from its own dump, and the two
    steps are redone as two halves)."""
    ends = []
    for inject in (False, True):
        col, b = _two_spheres({"line_points": 8, "etol": 1e-5, "retry_splits": 1})
        try:
            if failure == "crash in the dump":
                b.set_droplet(DropletState(1.49, col.a, col.theta_deg))   # a step between
                b.relax()
            if inject and failure == "crash in the dump":
                real_run = b.session.run

                def dying_in_dump(commands):
                    if commands.startswith("dump"):
                        b.session.run = real_run
                        b.session.proc.kill()
                        b.session.proc.wait()
                    return real_run(commands)             # raises: Evolver exited
                b.session.run = dying_in_dump
            if inject and failure == "crash in set_droplet":
                real_predict = b._predict

                def dying(old, new):
                    b._predict = real_predict
                    b.session.proc.kill()
                    b.session.proc.wait()
                    real_predict(old, new)                # raises: Evolver exited
                b._predict = dying
            b.set_droplet(DropletState(1.47, col.a, col.theta_deg))
            if inject and failure.startswith("crash in"):
                assert b._pending is not None and b.session.proc.poll() is not None
            elif inject:
                real, calls = b._relax, []

                def failing_once():
                    calls.append(b.session.values(["body[1].target"])[0])
                    if len(calls) == 1:
                        real()
                        if failure == "crash":
                            b.session.proc.kill()
                            b.session.proc.wait()
                            b.session.run("recalc")    # raises: Evolver exited unexpectedly
                        # spoil the state in a way no relaxation undoes (sphere 2's
                        # contact angle): only the reload of the dump restores it
                        b.session.run("cth2 := 0.5; recalc")
                        raise ev.EngineStop("injected mesh failure")
                    return real()
                b._relax = failing_once
            real_set, radii = b.set_droplet, []
            b.set_droplet = lambda state: radii.append(state.R) or real_set(state)
            pos, energy, _ = b.relax()
            assert b.session.values(["body[1].volume"])[0] == pytest.approx(b.volume, rel=1e-8)
            if inject and failure == "crash in the dump":   # halves from R = 1.5, not 1.49
                assert radii == pytest.approx([1.485, 1.47])
            ends.append((pos, energy))
            if inject:
                assert b.split_steps == 1
                if not failure.startswith("crash in"):     # the step, then its two halves
                    assert len(calls) == 3
                    assert calls[0] == pytest.approx(calls[2]) and calls[1] > calls[2]
                assert b.final_extras()["evolver"]["split_steps"] == 1
                assert b.restarts == (0 if failure == "mesh" else 1)
        finally:
            b.close()
    (p0, e0), (p1, e1) = ends
    assert e1 == pytest.approx(e0, rel=1e-4)
    assert np.linalg.norm(p1, axis=1) == pytest.approx(np.linalg.norm(p0, axis=1), rel=2e-3)


@needs_evolver
def test_backend_makes_no_folder_before_evolver_starts():
    b = ev.Backend(Colloids.uniform(3, 90.0), DryingSettings())
    assert b.workdir is None
    b.close()


@needs_evolver
def test_settle_relaxes_the_fresh_surface_with_the_centres_fixed():
    """The first step's settling relaxes the fresh mesh (20 more CG iterations change U by
    < 1e-4, where on the fresh mesh they change it by ~2: the volume is brought to its
    target) and leaves every centre where it was; the target volume holds."""
    col = Colloids.uniform(3, 90.0)
    b = ev.Backend(col, DryingSettings(), {"line_points": 8, "settle": 100})
    try:
        st = DropletState(2.5, col.a, col.theta_deg)
        dirs = np.array([[0, 0, 1.0], [1.0, 0, 0], [0, -0.6, -0.8]])
        b.set_positions(dirs * st.d[:, None])
        b.set_droplet(st)
        before = b._read_centres()
        e0 = b.session.values(["total_energy"])[0]
        e1 = b._settle(e0)
        assert np.array_equal(b._read_centres(), before)
        fix, unfix = ev._fix_commands(3)
        b.session.run(f"{fix}; conj_grad on; g 20")
        assert abs(b.session.values(["total_energy"])[0] - e1) < 1e-4 < abs(e1 - e0)
        assert b.session.values(["body[1].volume"])[0] == pytest.approx(b.volume, rel=1e-8)
    finally:
        b.close()


@needs_evolver
def test_evolver_dry_builds_one_backend_of_the_settings_scaled_to_the_smallest_sphere(
        monkeypatch):
    """``evolver.dry`` leaves the Backend to ``protocol.dry`` (make_backend): one Backend,
    of the settings scaled once to the smallest radius (0.5 a: critical_tol, shake and
    force_tol times 0.5, eps times 0.25), its options those given."""
    built = []
    init = ev.Backend.__init__

    def spy(self, colloids, settings, options=None):
        built.append((settings, options))
        init(self, colloids, settings, options)
    monkeypatch.setattr(ev.Backend, "__init__", spy)
    s = DryingSettings(engine="evolver", seed=1, shake=0.01)
    r = ev.dry(Colloids((0.5, 0.6, 0.5, 0.7), (90.0,) * 4), s,
               options={"line_points": 6, "max_steps": 1, "etol": 1e-4})
    assert len(r.frames) == 2 and r.settings.shake == 0.01   # (the settings as given)
    [(scaled, options)] = built
    assert options is None and scaled.engine_options["line_points"] == 6
    assert (scaled.critical_tol, scaled.shake, scaled.force_tol) == (
        0.5 * s.critical_tol, 0.5 * 0.01, 0.5 * s.force_tol)
    from omm_colloid.forces import REPULSION_DEFAULTS
    assert scaled.repulsion["eps"] == 0.25 * REPULSION_DEFAULTS["eps"]


@needs_evolver
def test_short_run_writes_the_protocol_files(tmp_path):
    import mdtraj
    out = tmp_path / "run"
    out.mkdir()
    r = ev.dry(Colloids.uniform(4, 90.0), DryingSettings(engine="evolver", seed=1),
               out_dir=str(out), options={"line_points": 6, "max_steps": 2, "etol": 1e-4})
    # a cap reached while the spheres still float is no final cluster
    assert r.status == "failed" and r.end_reason == "max_steps reached before the critical volume"
    rows = list(csv.DictReader(open(out / "frames.csv")))
    assert len(rows) == 3 == len(r.frames)
    assert float(rows[1]["volume"]) == pytest.approx(0.99 * float(rows[0]["volume"]))
    t = mdtraj.load(str(out / "trajectory.dcd"), top=str(out / "topology.pdb"))
    assert t.n_frames == 3 and t.n_atoms == 4
    # topology.pdb holds frame 0, the start relaxed (it held the unrelaxed start, 0.3 a away)
    pdb = mdtraj.load(str(out / "topology.pdb"))
    assert np.max(np.abs(pdb.xyz[0] - t.xyz[0])) < 1e-4   # nm = a; the PDB's 0.001 A
    m = float(((t.xyz[-1] - t.xyz[-1].mean(0)) ** 2).sum())   # mdtraj nm = a
    assert m == pytest.approx(r.second_moment, rel=1e-4)
    fin = json.load(open(out / "final.json"))
    assert fin["parameters"]["engine"] == "evolver" and fin["evolver"]["binary"]
    assert all(f["max_overlap"] == 0.0 for f in r.frames)   # 5 % apart, three 1 % steps
    # the linear law's off_droplet means nothing on a deformed surface: nan, and no count
    assert all(rw["off_droplet"] == "nan" for rw in rows) and fin["off_droplet"] is None
    # the run begins where the random start's closest pair is start_gap = 5 % of d0 from
    # contact, not at the start coverage
    from omm_colloid.geometry import radius_for_coverage, radius_for_gap
    from omm_colloid.system import random_start
    col = Colloids.uniform(4, 90.0)
    R0 = radius_for_coverage(DryingSettings().start_coverage, col.a, col.theta_deg)
    st = DropletState(R0, col.a, col.theta_deg)
    dirs = random_start(col, st.d, st.psi, np.random.default_rng(1))
    R1 = radius_for_gap(dirs, 0.05, col.a, col.theta_deg, R0)
    assert R1 < R0 and float(rows[0]["droplet_radius"]) == pytest.approx(R1, rel=1e-12)


@needs_evolver
@pytest.mark.parametrize("scale", [0.01, 100.0])
def test_spheres_of_another_size_dry_as_a_scaled_copy(tmp_path, scale):
    """The options in a, gamma_D a and gamma_D a^2 (detach_radius, max_move, etol, eps, ...)
    apply times the smallest radius L, L and L^2 (evolver.SCALED_OPTIONS), as the settings
    do: spheres of 0.01 a had been let go of at the start (their contact lines of 0.007 a
    below detach_radius 0.02 a), and those of 100 a ended 0.6 % off the copy in 3 steps
    (max_move 0.05 a per round). final.json records the options as given."""
    opts = {"line_points": 8, "max_steps": 2}
    one = ev.dry(Colloids.uniform(3, 90.0), DryingSettings(engine="evolver"), options=opts)
    r = ev.dry(Colloids((scale,) * 3, (90.0,) * 3), DryingSettings(engine="evolver"),
               out_dir=str(tmp_path), options=opts)
    assert r.status == one.status and len(r.frames) == len(one.frames) == 3
    for a, b in zip(r.frames, one.frames):
        assert a["second_moment"] == pytest.approx(scale ** 2 * b["second_moment"], rel=1e-4)
    fin = json.load(open(tmp_path / "final.json"))
    assert fin["evolver"]["options"]["detach_radius"] == ev.EVOLVER_DEFAULTS["detach_radius"]


@needs_evolver
def test_newton_scheme_follows_a_volume_step():
    """After a 5 % volume decrease, the newton scheme (the default until session 11) moves
    the three spheres inward by ~0.03 a to Young's distance d = sqrt(R^2 + a^2) of the
    evolved droplet's best-fit radius, within 2 % (the 8-point mesh puts them 1.4 % out), at
    the target volume. (The
    joint and split schemes end 5e-3 a from it on this mesh: another discrete equilibrium
    or a stall.)"""
    col = Colloids.uniform(3, 90.0)
    dirs = np.array([[0, 0, 1.0], [1.0, 0, 0], [0, -0.6, -0.8]])
    b = ev.Backend(col, DryingSettings(), {"line_points": 8, "etol": 1e-6, "scheme": "newton"})
    try:
        st = DropletState(2.0, col.a, col.theta_deg)
        b.set_positions(dirs * st.d[:, None])
        b.set_droplet(st)
        b.relax()
        r0 = np.linalg.norm(b.centres - b.offset, axis=1)
        st = DropletState(radius_from_volume(0.95 * b.volume, col.a, col.theta_deg, 2.0),
                          col.a, col.theta_deg)
        b.set_droplet(st)
        pos, energy, _ = b.relax()
        assert b.converged and b.opt["scheme"] == "newton"
        assert b.session.values(["body[1].volume"])[0] == pytest.approx(b.volume, rel=1e-8)
        r = np.linalg.norm(pos, axis=1)
        assert np.all(r0 - r > 0.02)
        assert r == pytest.approx(center_distance(b.fit_radius, col.a, col.theta_deg), rel=0.02)
    finally:
        b.close()


@needs_evolver
def test_volume_step_predictor_scales_the_droplet_and_moves_the_spheres():
    """Before relaxing, a new volume scales the free surface about the droplet's best-fit
    centre by R_new / R_old (a sphere scaled about any centre stays a sphere, of radius
    R_old R_new / R_old) and moves each sphere radially by d(R_new) - d(R_old)."""
    col = Colloids.uniform(3, 90.0)
    dirs = np.array([[0, 0, 1.0], [1.0, 0, 0], [0, -0.6, -0.8]])
    b = ev.Backend(col, DryingSettings(), {"line_points": 8, "etol": 1e-5})
    try:
        st = DropletState(2.0, col.a, col.theta_deg)
        b.set_positions(dirs * st.d[:, None])
        b.set_droplet(st)
        b.relax()
        # about a centre with negative coordinates (Evolver reads "x - -0.5" as an error)
        b.offset = b.offset - 0.5
        r0, R0 = np.linalg.norm(b.centres - b.offset, axis=1), b.fit_radius
        new = DropletState(1.9, col.a, col.theta_deg)
        b.set_droplet(new)
        assert np.linalg.norm(b.centres - b.offset, axis=1) == pytest.approx(
            r0 + new.d - st.d, abs=1e-12)
        c = np.asarray(b.session.values([f"c{ax}{i}" for i in (1, 2, 3) for ax in "xyz"]))
        assert c.reshape(3, 3) == pytest.approx(b.centres, abs=1e-12)
        b._fit_droplet()
        assert b.fit_radius == pytest.approx(R0 * 1.9 / 2.0, rel=1e-9)
    finally:
        b.close()


def test_contact_forces_are_the_derivative_of_the_excluded_volume():
    """|dU_R/dr| of ``eps exp(p (1 - r/d0))`` by central differences, unequal radii."""
    eps, p = 1e-3, 1000.0
    radii = np.array([1.0, 0.7, 1.2])
    pos = np.array([[0, 0, 0], [1.699, 0, 0], [0, 2.203, 0.0]])
    f = ev.contact_forces(pos, radii, eps, p)        # pairs (0,1), (0,2), (1,2)
    for k, (i, j, r) in enumerate([(0, 1, 1.699), (0, 2, 2.203),
                                   (1, 2, float(np.hypot(1.699, 2.203)))]):
        d0, h = radii[i] + radii[j], 1e-7
        u = lambda x: eps * np.exp(p * (1 - x / d0))  # noqa: E731
        assert f[k] == pytest.approx((u(r - h) - u(r + h)) / (2 * h), rel=1e-6)


@needs_evolver
def test_critical_volume_is_a_jammed_packing():
    """The Evolver critical test (default): a loose cluster is not critical; a tetrahedron of
    touching spheres around the droplet centre is, once it has stayed so for
    ``critical_steps`` = 3 volume steps (a 2-step transient is not); a tetrahedron with one
    edge opened by 3 % (5 contacts) is not, and ``past_critical`` stays latched. The force on
    the contacts does not matter: at 150 deg the loaded contacts carry < 0.003 gamma_D a."""
    col = Colloids.uniform(4, 150.0)
    st = DropletState(0.5, col.a, col.theta_deg)
    b = ev.Backend(col, DryingSettings())
    assert b.opt["critical_force"] is None
    tet = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(2)
    tet *= 1.005                         # a 0.5 % gap: contacts (1 %) with forces ~ 3e-3
    assert ev.contact_forces(tet, col.a, b.opt["eps"], b.opt["p"]).max() < 0.004
    s = 1.03 / np.sqrt(3)                # hinged open: 0 and 1 2.06 a apart
    opened = np.array([[np.sqrt(3 - 3 * s * s), 0, np.sqrt(3) * s],
                       [np.sqrt(3 - 3 * s * s), 0, -np.sqrt(3) * s], [0, 1, 0], [0, -1, 0]])
    assert not b.is_critical(tet * 1.1, st)
    frames = [tet, tet, opened, tet, tet, tet, opened]
    assert [b.is_critical(p, st) for p in frames] == [False] * 5 + [True, False]
    assert b.past_critical                                     # latched


@needs_evolver
def test_critical_volume_by_force_when_asked():
    """``critical_force`` set (the test of sessions 5-10): spheres apart, or touching with the
    mesh artefact's force (0.05 gamma_D a), are not critical; a contact pressed to
    0.2 gamma_D a is, once it has stayed so for ``critical_steps`` = 3 volume steps (a 2-step
    transient is not), and the flag ``past_critical`` stays latched."""
    col = Colloids.uniform(4, 90.0)
    st = DropletState(2.0, col.a, col.theta_deg)
    b = ev.Backend(col, DryingSettings(), {"critical_force": 0.1})
    eps, p = b.opt["eps"], b.opt["p"]
    gap = lambda f: 2.0 * (1 - np.log(f * 2.0 / (eps * p)) / p)  # noqa: E731  r at force f
    dirs = np.array([[0, 0, 1.0], [1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]])
    pos = dirs * st.d[:, None]
    assert not b.is_critical(pos, st)
    touch = pos.copy()
    e01 = (pos[1] - pos[0]) / np.linalg.norm(pos[1] - pos[0])
    forces = [0.05, 0.2, 0.2, 0.05, 0.2, 0.2, 0.2, 0.2]
    expected = [False, False, False, False, False, False, True, True]
    flags = []
    for f in forces:
        touch[1] = touch[0] + e01 * gap(f)
        assert ev.contact_forces(touch, col.a, eps, p).max() == pytest.approx(f, rel=1e-9)
        flags.append(b.is_critical(touch, st))
    assert flags == expected
    assert not b.is_critical(pos, st) and b.past_critical      # latched


@needs_evolver
def test_a_mesh_failure_fails_the_run_and_keeps_the_surface(tmp_path, monkeypatch):
    """A guard that fires (here a penetration limit no surface meets) ends the run "failed",
    with the frames so far and the surface as it failed, a datafile Evolver loads again."""
    out = tmp_path / "run"
    out.mkdir()
    monkeypatch.delitem(ev.EVOLVER_RANGES, "max_penetration")   # a user's must be positive
    r = ev.dry(Colloids.uniform(3, 90.0), DryingSettings(engine="evolver", seed=1),
               out_dir=str(out), options={"line_points": 6, "etol": 1e-4, "settle": 0,
                                          "max_penetration": -10.0})
    assert r.status == "failed" and "mesh failure" in r.message and r.frames == []
    assert r.end_reason == "the engine could not go on before the critical volume"
    dump = out / "evolver_failure.fe"
    assert r.paths["evolver_failure"] == str(dump)
    monkeypatch.chdir(out)                  # a path relative to the caller, not to workdir
    work = tmp_path / "work"
    work.mkdir()
    s = ev.EvolverSession("evolver_failure.fe", workdir=str(work))
    try:
        fin = json.load(open(out / "final.json"))
        assert fin["status"] == "failed"
        n_v, target, volume = s.values(["vertex_count", "body[1].target", "body[1].volume"])
        assert n_v == fin["evolver"]["n_vertices_start"] + 1   # + the isolated U_R vertex
        assert volume == pytest.approx(target, rel=1e-4)
    finally:
        s.close()


def test_a_contact_line_that_snaps_shut_is_told_from_a_crumpling_mesh():
    """snapped: one line below snap_fraction of its last radius, the others kept: the liquid
    let go of that sphere; two lines shrinking (a crumpling mesh), a first step, or the test
    off: None."""
    before = [0.37, 0.70, 0.62, 0.35]
    msg = ev.snapped([0.059, 0.69, 0.63, 0.34], before, 0.2)
    assert msg.startswith("the liquid let go of sphere 1: its contact line shrank from "
                          "0.3700 to 0.0590 a in one step")
    assert ev.snapped([0.059, 0.69, 0.63, 0.25], before, 0.2) is None   # 2: 0.71 of before
    assert ev.snapped([0.08, 0.69, 0.63, 0.34], before, 0.2) is None    # 0.216 of before
    assert ev.snapped([0.059, 0.69, 0.63, 0.34], None, 0.2) is None
    assert ev.snapped([0.059, 0.69, 0.63, 0.34], before, 0.0) is None


@needs_evolver
@pytest.mark.parametrize("lines, penetration, ends", [
    ([0.05, 1.0], 0.01, "snap, mesh broken"), ([0.05, 1.0], 0.0, "snap"),
    ([0.5, 0.5], 0.01, "mesh failure"), ([0.01, 1.0], 0.0, "detach_radius")])
def test_a_snap_ends_the_drying_even_where_the_mesh_did_not_follow_it(lines, penetration,
                                                                       ends):
    """The step's checks in order: a snap (one line collapsed, the other kept) ends the
    drying as the liquid letting go (EngineEnd) also when a vertex went inside a sphere; a
    vertex inside a sphere without a snap is a mesh failure (EngineStop); a line below
    detach_radius is reported as before."""
    _, b = _two_spheres({"line_points": 6, "etol": 1e-4, "settle": 0})
    try:
        real_fit = b._fit_droplet

        def fit():
            real_fit()
            b.line_radii, b.penetration = np.array(lines, float), penetration
        b._fit_droplet = fit
        b.line_radii = np.array([0.5, 1.0])          # the step before
        err = ev.EngineStop if ends == "mesh failure" else ev.EngineEnd
        with pytest.raises(err) as info:
            b._check_step(b.session.values(["total_energy"])[0])
        msg = str(info.value)
        assert type(info.value) is err
        assert ("the liquid let go of sphere 1: its contact line shrank from 0.5000 to 0.0500"
                in msg) == ends.startswith("snap")
        assert ("the mesh did not survive it: a free-surface vertex 0.0100 a inside a sphere"
                in msg) == (ends == "snap, mesh broken")
        assert msg.startswith("Surface Evolver mesh failure") == (ends == "mesh failure")
        assert ("below detach_radius 0.02 a" in msg) == (ends == "detach_radius")
    finally:
        b.close()


#: the move of spheres 2..9 (a) that Evolver answered with "syntax error" in step 279 of
#: N = 9's drying at 90 deg (session 12), as the engine wrote it
_LONG_MOVE = [
    [0.028293443789273801, -0.0075362014293215889, 0.0053976565929242399],
    [0.019686902065330025, -0.0039708637907518466, -0.0052029028492875783],
    [0.015739505905443853, 0.0045038727149459157, 0.013788877784973794],
    [0.0060769345555390245, 0.0039126666948613963, 0.010250690267723135],
    [0.0048176876342685086, -0.0088964096516622529, -0.017964035725643368],
    [0.00059548410405485053, -0.0030418590893958757, -0.0052976892446639952],
    [0.027475741986568301, -0.0014438790753149924, 0.0049340442843220922],
    [0.022542811772587587, -0.0066083964332117476, -0.011863967368537629]]


def test_long_command_lines_become_one_block_over_several_lines():
    long = "a := 1; foreach vertex v do { v.x := 2; v.y := 3 }; print \"p; q\"; recalc"
    assert ev._block_lines(long, limit=10) == (
        '{ a := 1;\nforeach vertex v do { v.x := 2; v.y := 3 };\nprint "p; q";\nrecalc }')
    assert ev._block_lines(long) == long
    assert ev._block_lines("g 5\n" + long, limit=10).startswith("g 5\n{ a := 1;\n")
    # a comment (mesh_upkeep may hold one) is not code: no break at its ; nor a text at its "
    note = 'u; /* tidy; then "refine */ V; print "x; y"; g 2'
    assert ev._block_lines(note, limit=10) == (
        '{ u;\n/* tidy; then "refine */ V;\nprint "x; y";\ng 2 }')


@needs_evolver
def test_a_long_move_reaches_evolver_as_a_block_with_the_same_result():
    """The 2370-character move of 8 spheres (8 ``foreach`` blocks on one line) that Evolver
    answered with "syntax error", and with ``-x`` exited on, also on a fresh datafile: now
    it runs, and moves the centres by exactly that much. A shorter move of 7 spheres, which
    Evolver takes on one line, gives every vertex to the last digit as that line did."""
    col = Colloids.uniform(9, 90.0)
    b = ev.Backend(col, DryingSettings(), {"line_points": 6, "settle": 0})
    try:
        st = DropletState(2.4, col.a, col.theta_deg)
        d = np.random.default_rng(0).normal(size=(9, 3))
        b.set_positions(d / np.linalg.norm(d, axis=1)[:, None] * st.d[:, None])
        b.set_droplet(st)
        delta = np.zeros((9, 3))
        delta[1:] = _LONG_MOVE
        before = b._read_centres()
        b._move(delta)
        sent = [h for h in b.session.history if h.startswith("> ")]
        assert len(sent[-1]) - 2 == 2370              # "> " + the line as composed
        assert b._read_centres() == pytest.approx(before + delta, abs=1e-12)
        probe = ('foreach vertex vv do printf "@P %.17g %.17g %.17g\\n", vv.x, vv.y, vv.z')
        seven = delta.copy()
        seven[-1] = 0.0                          # 7 spheres: 2075 characters, one line
        line = "; ".join(ev._shift_commands(i, dv) for i, dv in enumerate(seven, start=1)
                         if np.any(dv)) + "; recalc"
        assert len(line) > ev.LINE_LIMIT
        ends = []
        for form in (line, ev._block_lines(line), line.replace("; ", "\n")):
            dump = os.path.join(b.workdir, "same.fe")
            b.session.run(f'dump "{dump}"')
            s = subprocess.run([b.binary, dump], input=form + "\n" + probe + "\nq\nq\n",
                               capture_output=True, text=True, timeout=60).stdout
            ends.append([l for l in s.splitlines() if "@P" in l and "printf" not in l])
        assert len(ends[0]) == b.session.values(["vertex_count"])[0] and ends[0] == ends[1]
        assert ends[2] != ends[0]                 # one statement per line: not the same
    finally:
        b.close()


@needs_evolver
@pytest.mark.parametrize("reaped", [False, True])
def test_evolver_dying_keeps_the_last_dump_and_a_log(tmp_path, reaped):
    """When Evolver itself dies, the error names the command it died on, and save_failure
    keeps what is left: the dump taken before the step (retry_splits), which Evolver loads
    again, and the last commands and lines of the session. The same whether the process is
    already gone when the command comes (``reaped``) or dies while it is sent: that had
    been "Surface Evolver exited (code -9)", naming no command, and the kill's timing had
    decided between the two (a flaky test under load)."""
    col, b = _two_spheres({"line_points": 6, "etol": 1e-4, "settle": 0, "retry_splits": 1})
    try:
        b.set_droplet(DropletState(1.47, col.a, col.theta_deg))    # dumps the 1.5 surface
        b.session.proc.kill()
        if reaped:
            b.session.proc.wait()
        with pytest.raises(ev.EngineStop, match=r"exited unexpectedly \(code -9, on: recalc\)"):
            b.session.run("recalc")
        paths = b.save_failure(str(tmp_path))
        assert "evolver_failure" not in paths
        kept = paths["evolver_before_failure"]
        assert "> recalc" in open(paths["evolver_failure_log"]).read()
    finally:
        b.close()
    s = ev.EvolverSession(kept, workdir=str(tmp_path))
    try:
        assert s.values(["body[1].target"])[0] == pytest.approx(
            liquid_volume(1.5, col.a, col.theta_deg), rel=1e-8)
    finally:
        s.close()


@needs_evolver
def test_a_sphere_the_liquid_lets_go_of_ends_the_drying(tmp_path):
    """A contact line below ``detach_radius`` (here a limit every line is below) ends the
    drying with the liquid's letting go as the reason; before the critical volume that is
    "failed" (no jammed cluster yet), and the surface is kept. (The newton scheme: on this
    6-point mesh the reduced scheme's first step pushes a vertex into a sphere, a mesh
    failure that ends the run before the letting-go test.)"""
    out = tmp_path / "run"
    r = ev.dry(Colloids.uniform(3, 90.0), DryingSettings(engine="evolver", seed=1),
               out_dir=str(out), options={"line_points": 6, "etol": 1e-4, "settle": 0,
                                          "detach_radius": 10.0, "scheme": "newton"})
    assert r.status == "failed" and r.frames == []
    assert r.end_reason.startswith("the liquid let go of sphere ")
    assert r.end_reason.endswith(", before the critical volume")
    assert "(below detach_radius 10 a) (volume " in r.end_reason
    assert os.path.isfile(r.paths["evolver_failure"])
    fin = json.load(open(out / "final.json"))
    (least,) = fin["evolver"]["line_radius_min_per_step"]
    # runs/evolver_surface.py reads the same line radii back from the kept surface
    script = os.path.join(os.path.dirname(__file__), "..", "runs", "evolver_surface.py")
    shown = subprocess.run([sys.executable, script, r.paths["evolver_failure"]],
                           capture_output=True, text=True, check=True).stdout
    rows = [line.split() for line in shown.splitlines()[2:5]]
    assert [int(row[0]) for row in rows] == [1, 2, 3]
    assert min(float(row[1]) for row in rows) == pytest.approx(least, abs=1e-4)
    assert "degenerate facets" in shown and "inside a wetted core" in shown


def test_numbers_evolver_prints_as_nan_or_inf_are_read():
    """Evolver's printf writes a NaN as ``(NaN)``: read as nan (the finiteness checks then
    end the run as a mesh failure; before, ``float`` raised out of the engine)."""
    assert np.isnan(ev._number("(NaN)"))
    assert ev._number("-1.25e-3") == -1.25e-3


def test_contact_line_radius_and_detachment():
    """line_radii: a regular 8-gon of circumradius rho on a sphere gives rho; ``detached``
    names the sphere whose line is below the limit."""
    t = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    circle = lambda rho, c: c + np.column_stack([rho * np.cos(t), rho * np.sin(t),  # noqa: E731
                                                 np.full(8, np.sqrt(1 - rho ** 2))])
    pts = np.vstack([circle(0.4, np.zeros(3)), circle(0.01, np.array([3.0, 0, 0]))])
    radii = ev.line_radii(np.repeat([0, 2], 8), pts, 3)
    assert radii == pytest.approx([0.4, 0.0, 0.01])    # sphere 2 has no line vertex: 0
    assert ev.detached([0.4, 0.3], 0.02) is None
    msg = ev.detached([0.4, 0.3, 0.01], 0.02, before=[0.41, 0.3, 0.2])
    assert msg == ("the liquid let go of sphere 3: its contact line shrank from 0.2000 to "
                   "0.0100 a (below detach_radius 0.02 a)")


def test_a_jump_of_the_free_area_is_a_mesh_failure():
    """N = 4 at 150 deg: the free area fell from 1.24 to 0.30 a^2 over a few steps as the mesh
    folded; a smooth step changes it by ~1 %."""
    assert ev.area_jump(float("nan"), 1.24, 0.1) is None
    assert ev.area_jump(1.2604, 1.2420, 0.1) is None
    assert "1.241 to 0.3014" in ev.area_jump(1.2414, 0.3014, 0.1)


def test_a_wetting_energy_no_wetted_areas_give_is_a_folded_surface():
    """``folded``: W = U - |D| - U_R = -sum cos(theta_i) |DP_i| with each wetted area in
    [0, 4 pi a_i^2]. Session 23's folded first step of N = 4 at 150 deg (U = -6.939, free
    area 0.0273, U_R ~ 0) breaks it; a sound 150 deg state, a 30 deg state with large caps and
    any 90 deg state do not; a mixture's bound is the sum of its spheres' own."""
    c150, c30 = np.cos(np.deg2rad(150.0)), np.cos(np.deg2rad(30.0))
    assert ev.folded(0.30, 0.0273 + 0.0, 0.0, np.ones(4), [c150] * 4) is None
    msg = ev.folded(-6.939, 0.0273, 0.0, np.ones(4), [c150] * 4)
    assert msg.startswith("Surface Evolver mesh failure: the wetting energy") and "-6.966" in msg
    # 30 deg: W from -c30 * (all four whole spheres) to 0
    full = c30 * 4 * np.pi * 4
    assert ev.folded(3.0 - 0.99 * full, 3.0, 0.0, np.ones(4), [c30] * 4) is None
    assert ev.folded(3.0 - 1.01 * full, 3.0, 0.0, np.ones(4), [c30] * 4) is not None
    assert ev.folded(3.0 + 0.01 * full, 3.0, 0.0, np.ones(4), [c30] * 4) is not None
    # the repulsion is not wetting energy: U_R = 0.5 on top of a sound 150 deg state
    assert ev.folded(0.80, 0.0273, 0.5, np.ones(4), [c150] * 4) is None
    assert ev.folded(0.80, 0.0273, 0.0, np.ones(4), [c150] * 4) is None
    assert ev.folded(0.30, 0.0273, 0.5, np.ones(4), [c150] * 4) is not None
    # a non-finite energy or area is left to the finiteness checks
    assert ev.folded(0.30, float("nan"), 0.0, np.ones(4), [c150] * 4) is None
    # 90 deg: W is 0 whatever the surface
    assert ev.folded(5.0, 5.0, 0.0, np.ones(4), [np.cos(np.pi / 2)] * 4) is None
    # a mixture {1 at 160, 1 at 20} with radii 1 and 0.5: W in [-cos20 pi, -cos160 4 pi]
    cm = np.cos(np.deg2rad([160.0, 20.0]))
    lo, hi = -cm[1] * np.pi, -cm[0] * 4 * np.pi
    for w, ok in ((0.99 * lo, True), (0.99 * hi, True), (1.01 * lo, False), (1.01 * hi, False)):
        assert (ev.folded(1.0 + w, 1.0, 0.0, [1.0, 0.5], cm) is None) == ok


def test_repulsion_energy_is_the_datafile_s_quantity():
    """``repulsion_energy``: eps sum exp(p (1 - r/d0)), d0 = a_i + a_j; its derivative along
    a pair is the pair's ``contact_forces``."""
    pos = np.array([[0.0, 0, 0], [1.99, 0, 0], [0, 2.5, 0]])
    a = [1.0, 1.0, 1.0]
    u = ev.repulsion_energy(pos, a, 1e-3, 1000.0)
    assert u == pytest.approx(1e-3 * (np.exp(5.0) + np.exp(1000 * (1 - np.hypot(1.99, 2.5) / 2))
                                      + np.exp(-250.0)), rel=1e-12)
    h = 1e-6
    out, back = pos.copy(), pos.copy()
    out[1, 0] += h
    back[1, 0] -= h
    f = ev.contact_forces(pos, a, 1e-3, 1000.0)[0]
    du = ev.repulsion_energy(back, a, 1e-3, 1000.0) - ev.repulsion_energy(out, a, 1e-3, 1000.0)
    assert du / (2 * h) == pytest.approx(f, rel=1e-6)


#: the 150 deg two-sphere surfaces of the fold and pole tests
LINES_150 = {"line_points": 10, "etol": 1e-5}


def _set_pole(b, i, q):
    """Set sphere ``i``'s (1-based) reference pole in Evolver to ``q``."""
    b.session.run("; ".join(f"q{ax}{i} := {x:.17g}" for ax, x in zip("xyz", q)) + "; recalc")


@needs_evolver
def test_a_contact_line_turned_inside_out_is_a_mesh_failure():
    """On a relaxed 150 deg surface W / (-cos theta) is the wetted area, the two caps bounded
    by the contact lines (2 pi a^2 (1 - sqrt(1 - rho^2/a^2)) each, rho from ``line_radii``),
    so the bound ``folded`` tests is met; with sphere 2's reference pole turned outside its
    cap, its line integral gives minus the rest of the sphere, as a line turned inside out
    does, and the step's checks end it as a mesh failure."""
    col, b = _two_spheres(dict(LINES_150), 150.0, 1.2)
    try:
        e, area = b.session.values(["total_energy", "total_area"])
        ur = ev.repulsion_energy(b.centres, b.a, b.opt["eps"], b.opt["p"])
        wetted = (e - area - ur) / -np.cos(np.deg2rad(150.0))
        rho = b.line_radii
        caps = 2 * np.pi * (1 - np.sqrt(1 - rho ** 2))
        assert wetted == pytest.approx(caps.sum(), rel=2e-3)    # 2.6e-4 measured
        assert ev.folded(e, area, ur, b.a_wet, b.cth) is None
        _set_pole(b, 2, -np.array(b.session.values(["qx2", "qy2", "qz2"])))
        e = b.session.values(["total_energy"])[0]
        with pytest.raises(ev.EngineStop, match="a contact line turned inside out"):
            b._check_step(e)
    finally:
        b.close()


#: the sphere (centre, radius) and the line axis n of the pole tests
_POLE_C, _POLE_N = np.array([0.3, -1.0, 2.0]), np.array([1.0, 2.0, 2.0]) / 3.0


def _circle_line(rho_deg, points=16):
    """A contact line of ``points`` vertices at an angular radius ``rho_deg`` about
    ``_POLE_N`` on the sphere of radius 1.3 at ``_POLE_C``, and ``u``, a unit vector
    normal to ``_POLE_N``."""
    n = _POLE_N
    u = np.cross(n, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    t = np.linspace(0, 2 * np.pi, points, endpoint=False)[:, None]
    rho = np.deg2rad(rho_deg)
    return _POLE_C + 1.3 * (np.cos(rho) * n + np.sin(rho) * (np.cos(t) * u + np.sin(t) * v)), u


def test_centred_poles_puts_a_drifted_pole_at_its_line_s_centre():
    """``centred_poles``: a line of 16 points at an angular radius of 6 deg about n, on a
    sphere of radius 1.3 at c; a pole 3 deg off n (half the radius) moves to n with margin
    0.25, stays with margin 0.6; a pole 1 deg off stays at 0.25; a sphere without a line keeps
    its pole. ``pole_offsets`` gives the 6 and 3 deg, nan without a line."""
    c, n = _POLE_C, _POLE_N
    line, u = _circle_line(6.0)

    def tilted(deg):
        return np.cos(np.deg2rad(deg)) * n + np.sin(np.deg2rad(deg)) * u

    centres = np.array([c, [9.0, 9.0, 9.0]])
    far = np.array([0.0, 0.0, 1.0])
    which = np.zeros(16, int)
    q, moved = ev.centred_poles(centres, [tilted(3.0), far], which, line, 0.25)
    assert moved.tolist() == [True, False]
    np.testing.assert_allclose(q[0], n, atol=1e-12)
    np.testing.assert_array_equal(q[1], far)
    q, moved = ev.centred_poles(centres, [tilted(3.0), far], which, line, 0.6)
    assert not moved.any()
    np.testing.assert_allclose(q[0], tilted(3.0), atol=1e-15)
    q, moved = ev.centred_poles(centres, [tilted(1.0), far], which, line, 0.25)
    assert not moved.any()
    m, radius, off = ev.pole_offsets(centres, [tilted(3.0), far], which, line)
    np.testing.assert_allclose(np.degrees([radius[0], off[0]]), [6.0, 3.0], rtol=1e-9)
    assert np.isnan(radius[1]) and np.isnan(off[1]) and np.isnan(m[1]).all()


@pytest.mark.parametrize("rho_deg", [90.0, 126.0, 170.0])
def test_the_line_centre_of_a_cap_larger_than_a_hemisphere_is_on_the_wetted_side(rho_deg):
    """``pole_offsets`` on a line of angular radius ``rho`` >= 90 deg about n (a cap that
    covers more than half the sphere, as at 30 deg): the centre is n, the side of the pole,
    not the dry side the vertices' mean direction points to, the radius is rho, and
    ``centred_poles`` leaves a pole near n where it is (session 26: the mean put every pole
    of a 30 deg drying on the dry side, and its first step folded)."""
    c, n = _POLE_C, _POLE_N
    line, u = _circle_line(rho_deg)
    pole = np.cos(np.deg2rad(2.0)) * n + np.sin(np.deg2rad(2.0)) * u
    m, radius, off = ev.pole_offsets([c], [pole], np.zeros(16, int), line)
    np.testing.assert_allclose(m[0], n, atol=1e-12)
    np.testing.assert_allclose(np.degrees([radius[0], off[0]]), [rho_deg, 2.0], rtol=1e-9)
    q, moved = ev.centred_poles([c], [pole], np.zeros(16, int), line, 0.25)
    assert not moved.any()


@needs_evolver
def test_a_30_degree_surface_keeps_its_poles_in_the_wetted_caps():
    """Two spheres at 30 deg (wetted caps of ~137 deg radius): the poles set at the first
    step point into the droplet, the relaxed surface keeps the volume, and its wetting
    energy lies within what wetted areas allow (session 25's pole rule turned them to the
    dry side: the volume counted two spheres' volumes wrong and the first step folded)."""
    col, b = _two_spheres({"line_points": 12}, 30.0, 3.0)
    try:
        centres = b._read_centres()
        inward = -centres / np.linalg.norm(centres, axis=1)[:, None]
        assert np.all(np.sum(b._poles * inward, axis=1) > 0.99)
        which, points = ev.line_points(b.session)
        radius = ev.pole_offsets(centres, b._poles, which, points)[1]
        assert np.all(np.degrees(radius) > 120.0)
        e, area, vol = b.session.values(["total_energy", "total_area", "body[1].volume"])
        assert vol == pytest.approx(b.session.values(["body[1].target"])[0], rel=1e-9)
        assert ev.folded(e, area, ev.repulsion_energy(centres, b.a, b.opt["eps"], b.opt["p"]),
                         b.a_wet, b.cth) is None
    finally:
        b.close()


@needs_evolver
def test_a_reduced_round_moves_a_drifted_pole_back_to_its_line():
    """On a relaxed two-sphere surface at 150 deg, sphere 2's pole turned by half its line's
    angular radius: U moves by the line integrals' discretisation error only (not by a cap's
    area), and the next reduced step's rounds put the pole back at the line's centre."""
    col, b = _two_spheres(dict(LINES_150), 150.0, 1.2)
    try:
        e0 = b.session.values(["total_energy"])[0]
        which, pts = ev.line_points(b.session)
        q, _ = ev.centred_poles(b.centres, b._poles, which, pts)
        d = pts[which == 1] - b.centres[1]
        d /= np.linalg.norm(d, axis=1)[:, None]
        radius = np.arccos(d @ q[1]).min()
        side = np.cross(q[1], [0.0, 0.0, 1.0])
        side /= np.linalg.norm(side)
        tilted = np.cos(radius / 2) * q[1] + np.sin(radius / 2) * side
        b._poles[1] = tilted
        _set_pole(b, 2, tilted)
        e1 = b.session.values(["total_energy"])[0]
        cap = 2 * np.pi * (1 - np.cos(radius)) * -np.cos(np.deg2rad(150.0))
        assert 0 < abs(e1 - e0) < 0.05 * cap
        b.set_droplet(DropletState(1.19, col.a, col.theta_deg))   # moves it back already
        assert np.arccos(np.clip(b._poles[1] @ tilted, -1, 1)) > 0.4 * radius
        b._poles[1] = tilted
        _set_pole(b, 2, tilted)
        b.relax()
        which, pts = ev.line_points(b.session)
        q, moved = ev.centred_poles(b._read_centres(), b._poles, which, pts, 0.25)
        assert not moved.any()
        assert np.arccos(np.clip(b._poles[1] @ tilted, -1, 1)) > 0.2 * radius
    finally:
        b.close()


@needs_evolver
def test_a_round_that_folds_the_surface_ends_the_reduced_step_there():
    """The reduced scheme runs the fold test after every round's surface relaxation: with
    sphere 2's reference pole turned outside its cap before the step (as in the test above),
    the step ends as a mesh failure in its first round, not after ``max_rounds`` rounds of
    gradients of a folded surface (session 25: N = 4 at 150 deg used all 40 rounds of a
    step so), and the step is not counted."""
    col, b = _two_spheres({**LINES_150, "retry_splits": 0, "fallback_newton": False},
                          150.0, 1.2)
    try:
        rounds = list(b.rounds)
        b.set_droplet(DropletState(1.19, col.a, col.theta_deg))
        _set_pole(b, 2, -np.array(b.session.values(["qx2", "qy2", "qz2"])))
        with pytest.raises(ev.EngineStop, match=r"turned inside out, the surface folded \(in round 1 "
                                                r"of the reduced step\)"):
            b.relax()
        assert b.rounds == rounds
    finally:
        b.close()


@needs_evolver
def test_undoing_a_step_restores_the_curvature_estimate():
    """retry_splits' undo goes back to the BFGS estimate of the step before, not to what
    the failed step's rounds made of it."""
    col, b = _two_spheres({"line_points": 8, "etol": 1e-5, "retry_splits": 1})
    try:
        before = b._bfgs.copy()
        b.set_droplet(DropletState(1.47, col.a, col.theta_deg))
        b._bfgs[:] = 1e8
        b._restore(b._undo)
        assert np.array_equal(b._bfgs, before)
    finally:
        b.close()


def test_bad_scheme_is_refused_before_evolver_starts():
    with pytest.raises(ValueError, match="scheme: 'bogus' is not one of newton"):
        ev.Backend(Colloids.uniform(3, 90.0), DryingSettings(), {"scheme": "bogus"})


def _scripted_backend(options, energies):
    """A newton-scheme Backend for N = 4 at 90 deg (R = 2) whose Evolver is a stub: it
    records the commands sent and answers every value query with the next of ``energies``;
    the centres stay on the droplet at four fixed directions. Returns ``(backend, sent,
    state, directions)``."""
    col = Colloids.uniform(4, 90.0)
    st = DropletState(2.0, col.a, col.theta_deg)
    dirs = np.array([[0, 0, 1.0], [1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]])
    b = ev.Backend(col, DryingSettings(), {"scheme": "newton", **options})
    sent = []

    class Session:
        def run(self, cmd):
            sent.append(cmd)

        def values(self, expr):
            return [next(energies)]
    b.session, b.rounds = Session(), [1]
    b._read_centres = lambda: dirs * st.d[:, None]
    b._fit_droplet = lambda: setattr(b, "line_radii", np.full(4, 0.5))   # sound lines
    return b, sent, st, dirs


@needs_evolver
def test_rounds_gain_gradient_centre_iterations_after_the_critical_volume():
    """Newton rounds end with ``saddle_iters`` gradient iterations of the surface and the
    centres once the critical test has fired (and stay so: the flag is latched), not before."""
    b, sent, st, dirs = _scripted_backend({"saddle_iters": 7}, iter(lambda: 1.0, None))
    b.relax()
    assert sent[-1].endswith("hessian_seek")
    jammed = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(2)
    assert [b.is_critical(jammed, st) for _ in range(3)] == [False, False, True]
    assert not b.is_critical(dirs * st.d[:, None], st) and b.past_critical
    b.relax()
    assert sent[-1].endswith("hessian_seek; g 7") and b.n_iterations == 20 + 1 + 7


@needs_evolver
@pytest.mark.parametrize("newton_tol, rounds", [(1e-5, 1), (1e-7, 2), (0.0, 2)])
def test_a_newton_step_that_gains_nothing_ends_the_volume_step(newton_tol, rounds):
    """Round 1 after a volume step: the surface part lowers U by 0.1, the Newton step by
    1e-6. Below ``newton_tol`` that ends the step; otherwise a second round (gaining < etol)
    has to confirm it. The commands sent are the same round either way."""
    b, sent, _, _ = _scripted_backend({"newton_tol": newton_tol, "etol": 1e-5},
                                      iter([2.0, 1.9, 1.9 - 1e-6, 1.9 - 1.5e-6, 1.9 - 1.6e-6]))
    b.relax()
    assert b.n_rounds == rounds and b.converged
    assert "".join(sent).count("hessian_seek") == rounds


def test_penetration_of_the_free_surface_into_a_sphere():
    """Depth of the deepest point inside any sphere: positive inside, negative outside,
    against the distance computed by hand; the engine's mesh-failure threshold stops a run
    whose free surface dips 0.011 a into a sphere (as a collapsing N = 5 mesh did)."""
    centres = np.array([[0.0, 0, 0], [2.0, 0, 0], [0, 5.0, 0]])
    radii = np.array([1.0, 1.0, 0.5])
    out = np.array([[0.0, 0, 1.2], [1.0, 1.0, 0], [0, 5.0, 0.9]])
    assert ev.penetration(out, centres, radii) == pytest.approx(-0.2)   # the first point
    inside = np.vstack([out, [[2.0, 0, 0.989]]])
    assert ev.penetration(inside, centres, radii) == pytest.approx(0.011)
    assert ev.penetration(inside, centres, radii) > ev.EVOLVER_DEFAULTS["max_penetration"]
    # inside a large sphere, though nearer the centre of a small one
    big = ev.penetration(np.array([[2.9, 0, 0]]), np.array([[0.0, 0, 0], [3.6, 0, 0]]),
                         np.array([3.0, 0.5]))
    assert big == pytest.approx(0.1)


@needs_evolver
def test_interrupted_run_resumes_on_its_own_surface(tmp_path):
    """An interrupted Evolver run keeps its relaxed surface (checkpoint_evolver.fe) and the
    resumed run goes on from it: the same frames as a straight run, not a fresh mesh. Evolver
    runs in its own session, so that a signal to the whole process group (Ctrl-C in a
    terminal, ``timeout``) does not reach it before Python has dumped that surface."""
    import signal
    from omm_colloid.protocol import dry as protocol_dry

    class StopAfter(ev.Backend):     # a SIGINT during the second volume step's relaxation
        calls = 0

        def relax(self):
            StopAfter.calls += 1
            if StopAfter.calls == 3:
                assert os.getsid(self.session.proc.pid) != os.getsid(0)
                os.kill(os.getpid(), signal.SIGINT)
            return super().relax()

    col = Colloids.uniform(4, 90.0)
    opts = {"line_points": 6, "max_steps": 4, "etol": 1e-4, "steric_shell": 0.05}
    s = DryingSettings(engine="evolver", seed=1, engine_options=opts)
    straight = protocol_dry(col, s, out_dir=str(tmp_path / "a"), backend=ev.Backend(col, s))
    cut = protocol_dry(col, s, out_dir=str(tmp_path / "b"), backend=StopAfter(col, s))
    assert cut.status == "interrupted" and len(cut.frames) == 3
    for f in ev.Backend.checkpoint_files:
        assert (tmp_path / "b" / f).exists()
    fin = json.load(open(tmp_path / "b" / "final.json"))
    assert fin["parameters"]["engine_options"] == opts   # what --resume reads back
    resumed = protocol_dry(col, s, out_dir=str(tmp_path / "b"), resume=True,
                           backend=ev.Backend(col, s))
    # both end at the cap of 4 steps, before the critical volume
    assert resumed.status == straight.status == "failed" and len(resumed.frames) == len(straight.frames) == 5
    assert resumed.end_reason == straight.end_reason == "max_steps reached before the critical volume"
    np.testing.assert_allclose(resumed.positions, straight.positions, atol=1e-6)
    for a, b in zip(resumed.frames, straight.frames):
        assert a["second_moment"] == pytest.approx(b["second_moment"], abs=1e-6)
    fin = json.load(open(tmp_path / "b" / "final.json"))
    assert len(fin["evolver"]["rounds_per_step"]) == len(straight.evolver["rounds_per_step"])
    assert not any((tmp_path / "b" / f).exists() for f in ev.Backend.checkpoint_files)


@needs_evolver
def test_mesh_upkeep_with_character_constants_is_taken_and_runs(tmp_path):
    """Evolver reads 'c' as the code of the one character c ('"' is 34, '{' 123): mesh_upkeep
    with '"' had been refused as an unclosed quote, with '{' as unbalanced braces, and a long
    line with '"' was cut into a block as if its text ran on. Each is taken and runs in
    Evolver with the rest of the line after it, on one line and as a block."""
    cube = tmp_path / "cube.fe"
    cube.write_text(_CUBE)
    s = ev.EvolverSession(str(cube))
    try:
        for upkeep, code in (("""print '"'; u""", "34"), ("print '{'; V", "123"),
                             ("""print '}' + '"'; u""", "159"), ("print '/'; V", "47")):
            assert ev.check_options({"mesh_upkeep": upkeep}) is not None
            for line in (f'{upkeep}; print "TAIL"',
                         f'{upkeep}; ' + 'print "a; b"; ' * 80 + 'print "TAIL"'):
                assert (len(line) > ev.LINE_LIMIT) == ("a; b" in line)
                out = s.run(line)
                assert code in out and out[-2:] == ["TAIL", f'print "{ev._MARK}"'], out
                assert out.count("a; b") == line.count("a; b")   # each text as it is
        assert s.proc.poll() is None
    finally:
        s.close()
    for bad, word in (("print '{' }", "unbalanced braces"), ("""print '"; q'""", "unclosed")):
        with pytest.raises(ValueError, match=word):
            ev.check_options({"mesh_upkeep": bad})


@needs_evolver
def test_mesh_upkeep_with_escaped_quotes_is_taken_and_runs(tmp_path):
    """Evolver's text takes \" as a quote inside it ('print "a\"b"' prints a"b; a " right
    after a backslash never closes it, so "a\\" stays open): mesh_upkeep with one had been
    refused as an unclosed quote, or (with a quit behind it) as a quit, and a long line
    with one was cut into a block inside its text. Each is taken, runs in Evolver with the
    rest of the line after it, on one line and as a block; a real quit after it, or a text
    left open by it, is refused."""
    cube = tmp_path / "cube.fe"
    cube.write_text(_CUBE)
    s = ev.EvolverSession(str(cube))
    try:
        for upkeep, text in (('print "a\\"b"; u', 'a"b'), ('print "x\\"; q; \\"y"', 'x"; q; "y'),
                             ('print "e\\\\\\""; V', 'e\\"')):
            assert ev.check_options({"mesh_upkeep": upkeep}) is not None
            for line in (f'{upkeep}; print "TAIL"',                       # one line
                         f'{upkeep}; ' + "print 1; " * 120 + 'print "TAIL"'):   # a block
                assert (len(line) > ev.LINE_LIMIT) == ("print 1" in line)
                out = s.run(line)
                assert text in out and out[-2:] == ["TAIL", f'print "{ev._MARK}"'], out
        assert s.proc.poll() is None
    finally:
        s.close()
    for bad, word in (('print "a\\"', "unclosed double quote"),
                      ('print "a\\\\"; print "b"', "unclosed double quote"),
                      ('print "a\\""; q', "quits Surface Evolver")):
        with pytest.raises(ValueError, match=word):
            ev.check_options({"mesh_upkeep": bad})


def test_engine_options_are_checked_one_line_each(tmp_path):
    assert ev.check_options({"steric_shell": 0.05, "end_volume_ratio": 10, "kick": None,
                             "predict": False, "scheme": "split", "max_steps": 5}) is not None
    for upkeep in ("", "u; V", "u; V; g 5; hessian_seek", 'u; {V; print "} q"}',
                   "u /* tidy */; V", 'print "a // b /* c"; u', "V; g 5/2",
                   'u; print "a;q;b"', 'print "quit"; V',   # (quits in text: not quits)
                   "print 'q'; u", "qq := 1; u", "Q; V", "quitting := 2; V"):   # (nor these)
        assert ev.check_options({"mesh_upkeep": upkeep}) is not None
    for bad, word in (({"steric_shel": 0.05}, "unknown Evolver option 'steric_shel'"),
                      ({"line_points": 2.5}, "non-negative integer"),
                      ({"etol": "small"}, "finite number"),
                      ({"etol": float("nan")}, "finite number"),
                      ({"predict": 1}, "true or false"),
                      ({"scheme": "fast"}, "one of newton"),
                      ({"mesh_upkeep": "u; {"}, "mesh_upkeep: 'u; {' has unbalanced braces"),
                      ({"mesh_upkeep": "u }; V {"}, "unbalanced braces"),
                      ({"mesh_upkeep": 'print "u'}, "unclosed double quote"),
                      ({"mesh_upkeep": "u\nV"}, "more than one line"),
                      ({"mesh_upkeep": "u; q"}, "quits Surface Evolver"),
                      # the rest of the round's line commented out; an unclosed /* also
                      # swallowed the end mark on the next line: the run hung (SIGTERM too)
                      ({"mesh_upkeep": "u; V // tidy"}, r"has a comment \(//\) that runs to"),
                      ({"mesh_upkeep": "u; V /* tidy"}, r"has a comment \(/\*\) that runs to"),
                      ({"mesh_upkeep": "u; // {"}, r"comment \(//\)"),
                      # a quit beside a closed comment (it had been taken: the comment was
                      # part of the quit's token)
                      ({"mesh_upkeep": "u; /* tidy */ q"}, "quits Surface Evolver"),
                      ({"mesh_upkeep": "u; quit /* done */"}, "quits Surface Evolver"),
                      # quits Evolver takes that had been taken: exit, keywords in any case,
                      # quit with an exit code, a quit inside an if (all checked in Evolver)
                      ({"mesh_upkeep": "u; exit"}, "quits Surface Evolver"),
                      ({"mesh_upkeep": "u; QUIT"}, "quits Surface Evolver"),
                      ({"mesh_upkeep": "Bye"}, "quits Surface Evolver"),
                      ({"mesh_upkeep": "u; quit 1"}, "quits Surface Evolver"),
                      ({"mesh_upkeep": "V; if 1 then q"}, "quits Surface Evolver"),
                      ({"mesh_upkeep": "{u; q}"}, "quits Surface Evolver")):
        with pytest.raises(ValueError, match=word):
            ev.check_options(bad)
    for args, word in ((["--engine", "evolver", "--engine-option", "steric_shel=0.05"],
                        "steric_shel"),
                       (["--engine-option", "steric_shell=0.05"], "openmm engine takes no"),
                       (["--engine", "evolver", "--engine-option", "shell"], "KEY=VALUE")):
        p = subprocess.run([sys.executable, "-m", "omm_colloid.cli", "dry", "-n", "4", *args,
                            "--out", str(tmp_path / "x"), "--quiet"],
                           capture_output=True, text=True)
        last = p.stderr.strip().splitlines()[-1]
        assert p.returncode == 2 and "--engine-option" in last and word in last, p.stderr
        assert "Traceback" not in p.stderr and not (tmp_path / "x").exists()


def test_engine_options_reach_the_settings_and_resume(tmp_path):
    """--engine-option and a config's [engine_options] table become
    DryingSettings.engine_options (recorded in final.json); --resume reads them back, also
    from the evolver block of a run made before they were settings, and keeps what a run
    used where a default has changed since."""
    from dataclasses import asdict
    from omm_colloid import cli
    cfg = tmp_path / "c.toml"
    cfg.write_text('engine = "evolver"\n[engine_options]\nsteric_shell = 0.05\nkick = 0.001\n')
    parser = cli.build_parser()
    args = parser.parse_args(["dry", "--config", str(cfg), "--engine-option",
                              "end_volume_ratio=10", "--engine-option", "kick=null",
                              "--out", str(tmp_path / "o")])
    _, settings, _, _ = cli._parse_dry(args, args.parser)
    assert settings.engine_options == {"steric_shell": 0.05, "kick": None,
                                       "end_volume_ratio": 10}
    old = tmp_path / "old"
    old.mkdir()
    params = asdict(DryingSettings(engine="evolver"))
    del params["engine_options"]
    (old / "final.json").write_text(json.dumps({
        "status": "interrupted", "radii": [1.0] * 4, "contact_angles_deg": [90.0] * 4,
        "parameters": params,
        "evolver": {"options": {**ev.EVOLVER_DEFAULTS, "steric_shell": 0.05}}}))
    (old / "checkpoint.json").write_text("{}")
    args = parser.parse_args(["dry", "--resume", str(old)])
    col, settings, _ = cli._parse_resume(args, args.parser)
    assert col.n == 4 and settings.engine_options == {"steric_shell": 0.05}
    # a run of session 10 (engine_options recorded) made with the force test of V_c, the
    # default then: resumed with it, not with today's jam test
    params = asdict(DryingSettings(engine="evolver", engine_options={"scheme": "reduced"}))
    (old / "final.json").write_text(json.dumps({
        "status": "interrupted", "radii": [1.0] * 4, "contact_angles_deg": [90.0] * 4,
        "parameters": params, "evolver": {"options": {
            **ev.EVOLVER_DEFAULTS, "scheme": "reduced", "critical_force": 0.1}}}))
    col, settings, _ = cli._parse_resume(args, args.parser)
    assert settings.engine_options == {"scheme": "reduced", "critical_force": 0.1}
    # a run stored before the snap test existed: resumed without it
    made_before = {k: v for k, v in ev.EVOLVER_DEFAULTS.items() if k != "snap_fraction"}
    (old / "final.json").write_text(json.dumps({
        "status": "interrupted", "radii": [1.0] * 4, "contact_angles_deg": [90.0] * 4,
        "parameters": params, "evolver": {"options": made_before}}))
    col, settings, _ = cli._parse_resume(args, args.parser)
    assert settings.engine_options == {"scheme": "reduced", "snap_fraction": 0.0}
    from omm_colloid.protocol import make_backend
    with pytest.raises(ValueError, match="the numpy engine takes none"):
        make_backend(col, DryingSettings(engine="numpy", engine_options={"steric_shell": 0.05}))


def test_repulsion_hessian_is_the_second_derivative_of_the_excluded_volume():
    """:func:`repulsion_hessian` against central differences of the analytic gradient of
    ``U_R``, unequal radii, pairs near contact and one far apart."""
    eps, p = 1e-3, 1000.0
    radii = np.array([1.0, 0.7, 1.2])
    pos = np.array([[0, 0, 0], [1.699, 0.01, 0], [0.02, 2.203, 0.0]])

    def grad(x):
        x = x.reshape(3, 3)
        g = np.zeros_like(x)
        for i in range(3):
            for j in range(i + 1, 3):
                d = x[i] - x[j]
                r, d0 = np.linalg.norm(d), radii[i] + radii[j]
                f = -eps * p / d0 * np.exp(p * (1 - r / d0)) * d / r   # dU/dx_i
                g[i] += f
                g[j] -= f
        return g.ravel()

    H = ev.repulsion_hessian(pos, radii, eps, p)
    h = 1e-7
    fd = np.array([(grad(pos.ravel() + h * e) - grad(pos.ravel() - h * e)) / (2 * h)
                   for e in np.eye(9)])
    np.testing.assert_allclose(H, fd, rtol=1e-5, atol=1e-6 * np.abs(H).max())
    assert np.allclose(H, H.T) and np.abs(H[0:3, 3:6]).max() > 1.0


@needs_evolver
@pytest.mark.parametrize("failure, newton_fails_too",
                         [("mesh", False), ("mesh", True), ("let go", False)])
def test_a_step_the_reduced_scheme_fails_is_redone_with_the_newton_scheme(failure,
                                                                          newton_fails_too):
    """fallback_newton: a reduced step that fails, and fails again in its retry_splits
    halves, or that lets go of a sphere before the jam (no halves: not a failure of the
    step), is undone once more (the surface reloaded; spoiled here in a way no relaxation
    undoes) and redone with the newton scheme, which ends where a plain newton step ends;
    the scheme is reduced again afterwards. If the newton step fails too, the error names
    both failures."""
    ends = []
    for inject in (False, True):
        col, b = _two_spheres({"line_points": 8, "etol": 1e-5, "retry_splits": 1})
        try:
            b.set_droplet(DropletState(1.47, col.a, col.theta_deg))
            if not inject:        # the reference: the same step with the newton scheme
                b.opt["scheme"] = "newton"
            if inject:
                schemes = []
                real_relax = b._relax

                def failing_reduced():
                    b.session.run("cth2 := 0.5; recalc")
                    if failure == "let go":
                        raise ev.EngineEnd("injected: the liquid let go of sphere 2")
                    raise ev.EngineStop("injected mesh failure")

                def spy():
                    schemes.append(b.opt["scheme"])
                    if newton_fails_too and b.opt["scheme"] == "newton":
                        raise ev.EngineStop("injected newton failure")
                    return real_relax()
                b._relax_reduced, b._relax = failing_reduced, spy
                if newton_fails_too:
                    with pytest.raises(ev.EngineStop, match="injected mesh failure; redone "
                                       "with the newton scheme: injected newton failure"):
                        b.relax()
                    assert b.fallback_steps == 1 and b.opt["scheme"] == "reduced"
                    return
            pos, energy, _ = b.relax()
            assert b.session.values(["body[1].volume"])[0] == pytest.approx(b.volume, rel=1e-8)
            assert b.session.values(["cth2"])[0] == pytest.approx(0.0, abs=1e-12)  # 90 deg
            ends.append((pos, energy))
            if inject:
                halves = failure == "mesh"     # the step, its first half; then newton
                assert schemes == ["reduced"] * (1 + halves) + ["newton"]
                assert b.fallback_steps == 1 and b.split_steps == halves
                assert b.final_extras()["evolver"]["fallback_steps"] == 1
                assert b.opt["scheme"] == "reduced"
        finally:
            b.close()
    (p0, e0), (p1, e1) = ends
    assert e1 == pytest.approx(e0, rel=1e-6)
    np.testing.assert_allclose(p1, p0, atol=1e-4)


@needs_evolver
def test_a_first_step_the_reduced_scheme_fails_is_redone_on_the_start_mesh():
    """fallback_newton at the first step (no step before it to halve from): the start mesh,
    dumped when Evolver starts, is reloaded and relaxed with the newton scheme, settled
    first as a fresh mesh is; it ends where a newton first step ends."""
    ends = []
    for inject in (False, True):
        col = Colloids.uniform(2, 90.0)
        opts = {"line_points": 8, "etol": 1e-5, "retry_splits": 1}
        b = ev.Backend(col, DryingSettings(), {**opts, "scheme": "reduced" if inject
                                                else "newton"})
        try:
            st = DropletState(1.5, col.a, col.theta_deg)
            b.set_positions(np.array([[0, 0, 1.0], [1.0, 0, 0]]) * st.d[:, None])
            b.set_droplet(st)
            settled = []
            real_settle = b._settle
            b._settle = lambda e: settled.append(1) or real_settle(e)
            if inject:
                def failing_reduced():
                    b._settle(0.0)
                    b.session.run("cth2 := 0.5; recalc")
                    raise ev.EngineStop("injected mesh failure")
                b._relax_reduced = failing_reduced
            pos, energy, _ = b.relax()
            assert b.session.values(["cth2"])[0] == pytest.approx(0.0, abs=1e-12)
            assert len(settled) == (2 if inject else 1) and b.fallback_steps == inject
            assert b.opt["scheme"] == ("reduced" if inject else "newton")
            ends.append((pos, energy))
        finally:
            b.close()
    (p0, e0), (p1, e1) = ends
    assert e1 == pytest.approx(e0, rel=1e-6)
    # sphere 2 may turn about sphere 1's axis at no cost: compare what that leaves alone
    assert np.linalg.norm(p1, axis=1) == pytest.approx(np.linalg.norm(p0, axis=1), abs=1e-4)
    assert np.linalg.norm(p1[1] - p1[0]) == pytest.approx(np.linalg.norm(p0[1] - p0[0]),
                                                          abs=1e-4)


def test_repulsion_step_fraction_stops_a_move_at_the_excluded_volume_wall():
    """:func:`repulsion_step_fraction`: a pair driven into contact stops at an overlap of
    ``z_max / p`` of d0 (unequal radii, the move split between both spheres), a pair driven
    apart or sideways is not limited, and a pair already deeper than that is not pushed
    further in; random moves against brute force over a grid of fractions."""
    radii = np.array([1.0, 0.5, 1.5])
    pos = np.array([[0.0, 0, 0], [1.52, 0, 0], [0.0, 2.6, 0]])
    p = 1000.0
    step = np.array([[0.02, 0, 0], [-0.02, 0, 0], [0, 0, 0]])       # pair 1-2 closes 0.04
    alpha = ev.repulsion_step_fraction(pos, step, radii, p)
    r = np.linalg.norm((pos[1] + alpha * step[1]) - (pos[0] + alpha * step[0]))
    assert 0 < alpha < 1 and r == pytest.approx(1.5 * (1 - 5 / p), rel=1e-12)
    assert ev.repulsion_step_fraction(pos, -step, radii, p) == 1.0             # apart
    side = np.array([[0, 0, 0], [0, 0.03, 0], [0, 0, 0.0]])
    assert ev.repulsion_step_fraction(pos, side, radii, p) == 1.0              # sideways
    deep = pos.copy()
    deep[1, 0] = 1.5 * (1 - 8 / p)                                           # z = 8 > 5
    assert ev.repulsion_step_fraction(deep, step, radii, p) == 0.0
    rng = np.random.default_rng(3)
    for _ in range(20):
        move = rng.normal(scale=0.03, size=(3, 3))
        alpha = ev.repulsion_step_fraction(pos, move, radii, p)
        i, j = np.triu_indices(3, 1)
        d0 = radii[i] + radii[j]
        ok = [np.all(np.linalg.norm((pos + t * move)[i] - (pos + t * move)[j], axis=1)
                     >= d0 * (1 - 5 / p) - 1e-12) for t in np.linspace(0, alpha, 50)]
        assert all(ok)
        if alpha < 1:   # the limit is tight: a little further, some pair is past it
            t = min(1.0, alpha + 1e-6)
            assert np.any(np.linalg.norm((pos + t * move)[i] - (pos + t * move)[j], axis=1)
                          < d0 * (1 - 5 / p))


@needs_evolver
def test_reduced_gradient_is_the_relaxed_energy_s_derivative():
    """The reduced scheme's ``G = dU/dc - p dV/dc`` (centres moved with their contact lines,
    surface held) equals the derivative of the energy minimised over the surface at fixed
    volume, by central differences of relaxed energies (envelope theorem), on 3 spheres of a
    droplet off its spherical equilibrium (one sphere pulled 0.05 a outward: a radial
    restoring force of about 2 pi gamma_D x 0.05 a)."""
    col = Colloids.uniform(3, 90.0)
    dirs = np.array([[0, 0, 1.0], [1.0, 0, 0], [0, -0.6, -0.8]])
    b = ev.Backend(col, DryingSettings(), {"line_points": 8})
    fix, _ = ev._fix_commands(3)

    def relaxed():
        # to |dU| < 1e-10: a surface 6e-7 above its minimum still moved G by 0.35 %
        e_old = np.inf
        for _ in range(10):
            b.session.run(f"{fix}; conj_grad on; g 100; conj_grad off; " + "hessian_seek; " * 4)
            e = b.session.values(["total_energy"])[0]
            if abs(e - e_old) < 1e-10:
                return e
            e_old = e
        raise AssertionError("the surface did not relax")

    try:
        st = DropletState(1.6, col.a, col.theta_deg)
        b.set_positions(dirs * st.d[:, None])
        b.set_droplet(st)
        b._move(np.array([[0, 0, 0], [0.2, 0, 0], [0, 0, 0]]))   # sphere 2 off Young's place
        relaxed()
        G = b.reduced_gradient()
        assert G[0] > 0.01                        # sphere 2 (on the x axis) pulled back
        for k in (0, 3, 1):                       # sphere 2 x, sphere 3 x, sphere 2 y
            delta = np.zeros((3, 3))
            delta[1 + k // 3, k % 3] = 1e-3
            b._move(delta)
            e_plus = relaxed()
            b._move(-2 * delta)
            e_minus = relaxed()
            b._move(delta)
            relaxed()
            assert G[k] == pytest.approx((e_plus - e_minus) / 2e-3, rel=1e-3, abs=1e-5)
    finally:
        b.close()


@needs_evolver
def test_a_pulled_sphere_is_held_by_a_softer_spring_than_the_spherical_droplet_s():
    """Two spheres on opposite sides of a droplet (R = 2 a, 90 deg, fixed volume) pulled
    apart by 0.2 a (u = 0.1 a each): the free surface pulls them back (G > 0), and its
    energy rises by less than that of the droplet held spherical (geometry.interface_energy
    at the same volume), which is one of the surfaces it minimises over (a variational
    bound). runs/evolver_spring.py measures the whole curve: about half the linear law's
    stiffness at R = 2 a."""
    from scipy.optimize import brentq
    col = Colloids.uniform(2, 90.0)
    R, u = 2.0, 0.1
    b = ev.Backend(col, DryingSettings(), {"line_points": 8, "spacing": 0.3})
    fix, _ = ev._fix_commands(2)

    def relaxed():
        b.session.run(f"{fix}; conj_grad on; g 50; u; V; g 20; conj_grad off")
        e, _, _, converged = b._repeat(f"{fix}; conj_grad on; g 20; conj_grad off; "
                                       "hessian_seek", 40, np.inf, tol=1e-9)
        assert converged, "the surface did not relax"
        return e

    st = DropletState(R, col.a, col.theta_deg)
    try:
        b.set_positions(np.array([[0, 0, -1.0], [0, 0, 1.0]]) * st.d[:, None])
        b.set_droplet(st)
        e0 = relaxed()
        b._move(np.array([[0, 0, 0], [0, 0, 2 * u]]))
        b._recentre_poles(0.0, always=True)
        e1 = relaxed()
        G = b.reduced_gradient()
    finally:
        b.close()
    V = liquid_volume(R, col.a, col.theta_deg)
    d = st.d + u
    R1 = brentq(lambda r: liquid_volume(r, col.a, col.theta_deg, d) - V, 1.5, 2.5)
    rise_spherical = (interface_energy(R1, col.a, col.theta_deg, d)
                      - interface_energy(R, col.a, col.theta_deg))
    assert G[2] > 0.02                                   # pulled back (0.17 gamma_D a)
    assert e1 - e0 < rise_spherical                      # 0.008 < 0.068 gamma_D a^2


def test_spring_script_reads_its_cases_back_and_measures_them(tmp_path):
    """runs/evolver_spring.py on finished cases (no Evolver needed): a force G = 4 y - 20 y^2
    beyond the mesh equilibrium y = u - 0.03 > 0 (linear before) gives u0 = 0.03 a, the
    stiffness of the first 0.05 a beyond it 4 - 20 * 0.05 = 3 (least squares of y^2 on six
    evenly spaced y from 0 has slope 0.05) and the largest force 0.2 at y = 0.1; a last row
    without a surface (the mesh failed) is reported, not summarised; a contact line below
    detach_radius is the letting-go; the laws' stiffnesses are those of
    forces.capillary_hessian and geometry.spherical_hessian."""
    from omm_colloid.forces import capillary_hessian
    from omm_colloid.geometry import spherical_hessian
    fields = ["delta", "u", "energy", "force", "line_radius", "vertices", "wall_s"]

    def case(name, rows):
        with open(tmp_path / name, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(fields)
            w.writerows(rows)
    u = np.round(np.arange(0, 0.2001, 0.01), 12)
    y = u - 0.03
    G = 4 * y - 20 * np.maximum(y, 0) ** 2
    case("spring_octahedron_150_2_12.csv",
         [[2 * x, x, 1.0, g, 0.3 - x, 500, 10 * i] for i, (x, g) in enumerate(zip(u, G))]
         + [[0.42, 0.21, "nan", "nan", "nan", 500, "nan"]])
    case("spring_octahedron_150_2_16.csv",
         [[2 * x, x, 1.0, g, 0.3 - x, 600, 10 * i] for i, (x, g) in enumerate(zip(u, G))]
         + [[0.42, 0.21, 1.0, 0.1, 0.001, 600, 300]])
    script = os.path.join(os.path.dirname(__file__), "..", "runs", "evolver_spring.py")
    r = subprocess.run([sys.executable, script, "--angles", "150", "--line-points", "12,16",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    failed, let_go = json.loads((tmp_path / "spring_octahedron_2.json").read_text())
    assert (tmp_path / "spring_octahedron_2.png").stat().st_size > 0
    for c in (failed, let_go):
        s = c["summary"]
        assert s["u0"] == pytest.approx(0.03, abs=1e-9)
        assert s["stiffness"] == pytest.approx(3.0, rel=1e-9)
        assert (s["max_force"], s["u_at_max_force"]) == pytest.approx((0.2, 0.13))
    assert failed["summary"]["surface_failed_u"] == pytest.approx(0.21)
    assert failed["summary"]["let_go_u"] is None
    assert let_go["summary"]["let_go_u"] == pytest.approx(0.21)
    assert let_go["summary"]["surface_failed_u"] is None
    assert "(the surface failed at 0.210)" in r.stdout
    a, t = np.ones(6), np.full(6, 150.0)
    st = DropletState(2.0, a, t)
    H = capillary_hessian(st, "fd")
    assert failed["summary"]["k_fd"] == pytest.approx(H[0, 0] + H[0, 1])
    H = spherical_hessian(2.0, a, t)
    assert failed["summary"]["k_rigid"] == pytest.approx(H[0, 0] + H[0, 1])


def _spring_script():
    import importlib.util
    path = os.path.join(os.path.dirname(__file__), "..", "runs", "evolver_spring.py")
    spec = importlib.util.spec_from_file_location("evolver_spring_under_test", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@needs_evolver
@pytest.mark.parametrize("where, existing", [("_settle", False), ("_settle", True),
                                             ("reduced_gradient", False)])
def test_spring_script_failing_at_its_first_settle_leaves_no_result(tmp_path, capsys,
                                                                    monkeypatch, where,
                                                                    existing):
    """runs/evolver_spring.py whose Surface Evolver fails (a fake EngineStop) in the first
    settle of the start mesh, or at the first pull (delta 0: no curve): exit 1 and one line
    naming the case; no .part or .csv; the --out folders it made (here two levels) removed
    again, a folder that was there before kept with its files. It had left the folder it made
    and a traceback (and at the first pull a one-row nan CSV that every rerun read back and
    failed on)."""
    from omm_colloid.protocol import EngineStop
    spring = _spring_script()

    def broken(self, *args, **kwargs):
        raise EngineStop("Surface Evolver mesh failure: fake")
    monkeypatch.setattr(ev.Backend, where, broken)
    out = tmp_path / "new" / "spring"
    if existing:
        out.mkdir(parents=True)
        (out / "other.txt").write_text("mine")
    rc = spring.main(["--quiet", "--cluster", "pair", "--angles", "90", "--line-points", "6",
                      "--spacing", "0.6", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1, err
    assert "theta 90, 6-point lines: Surface Evolver failed: " in err[0]
    assert "fake" in err[0] and ("first pull" in err[0]) == (where == "reduced_gradient")
    if existing:
        assert sorted(os.listdir(out)) == ["other.txt"] and "no table written" in err[0]
    else:
        assert not (tmp_path / "new").exists() and "nothing written" in err[0]


def test_spring_script_names_a_finished_case_it_cannot_summarise(tmp_path, capsys):
    """A case file with no curve (one nan row, as a failure at the first pull had left):
    exit 1 and one line naming the file (it had been a ValueError traceback on every rerun)."""
    spring = _spring_script()
    path = tmp_path / "spring_pair_90_2_6_s0.6.csv"
    path.write_text("delta,u,energy,force,line_radius,vertices,wall_s\n"
                    "0.0,0.0,nan,nan,nan,0,1.0\n")
    rc = spring.main(["--quiet", "--cluster", "pair", "--angles", "90", "--line-points", "6",
                      "--spacing", "0.6", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1, err
    assert f"{path}: the surface failed at the first pull" in err[0] and "remove it" in err[0]


@needs_evolver
def test_reduced_scheme_follows_the_newton_scheme():
    """Three volume steps of N = 4 with the reduced scheme end within 1e-4 gamma_D a^2 of the
    newton scheme's energy, converged, each sphere at the same distance from the droplet's
    centre (Young's law) within 1e-3 a, with the polishing Newton steps recorded. (Not the
    same tangential places: on the spherical droplet above V_c no force holds them, and they
    drift on a mesh artefact, 0.004 a apart after 3 steps on this 6-point mesh.)"""
    col = Colloids.uniform(4, 90.0)
    runs = {}
    for scheme in ("newton", "reduced"):
        runs[scheme] = ev.dry(col, DryingSettings(engine="evolver", seed=1),
                              options={"line_points": 6, "max_steps": 3, "etol": 1e-6,
                                       "scheme": scheme})
    a, b = runs["newton"], runs["reduced"]
    assert b.evolver["unconverged_steps"] == 0 and len(b.frames) == 4
    assert len(b.evolver["polish_steps_per_step"]) == 4
    assert not a.evolver["polish_steps_per_step"]
    assert b.frames[-1]["energy"] == pytest.approx(a.frames[-1]["energy"], abs=1e-4)
    ra, rb = (np.linalg.norm(r.positions, axis=1) for r in (a, b))
    np.testing.assert_allclose(rb, ra, atol=1e-3)


def test_no_droplet_about_the_wetted_cores_is_an_engine_stop():
    """With a steric shell the liquid volume is re-inverted about the smaller wetted cores; a
    volume too small to tell from none there (geometry.radius_from_volume: None) ends the
    engine with a line, not a TypeError from DropletState(None, ...)."""
    from omm_colloid.protocol import EngineStop
    col = Colloids.uniform(4, 90.0)
    b = ev.Backend(col, DryingSettings(engine="evolver", engine_options={"steric_shell": 0.05}))
    R = 0.50380919094363     # V(R) ~ 5.6e-13 a^3: the liquid of four spheres gone
    with pytest.raises(EngineStop, match="about the wetted cores"):
        b._set_droplet(DropletState(R, col.a, col.theta_deg))


@needs_evolver
def test_a_capped_run_is_not_continued_with_another_engine_option(tmp_path, monkeypatch,
                                                                   capsys):
    """``dry --engine evolver --max-steps 2`` stopped at its cap; the command with a larger
    --max-steps and an --engine-option the run did not have is another run (one line, exit 2,
    the folder unchanged): it had gone on with steric_shell 0.05 from frames dried with 0, and
    final.json had recorded 0.05 for all of them."""
    from omm_colloid.cli import main
    monkeypatch.chdir(tmp_path)
    cmd = ["dry", "-n", "3", "--engine", "evolver", "--out", "o", "--quiet", "--max-steps"]
    assert main(cmd + ["2"]) == 1
    capsys.readouterr()
    before = {f.name: f.read_bytes() for f in (tmp_path / "o").iterdir()}
    assert "checkpoint_evolver.fe" in before
    with pytest.raises(SystemExit) as e:
        main(cmd + ["4", "--engine-option", "steric_shell=0.05"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(lines) == 1, lines
    assert ("is another (it was dried with settings.engine_options = {}, not "
            "{'steric_shell': 0.05})") in lines[0]
    assert {f.name: f.read_bytes() for f in (tmp_path / "o").iterdir()} == before
