"""The public API: a plain OpenMM System + Simulation driven by hand gives dry()'s packing."""
import doctest
import io
import os

import numpy as np
import openmm as mm
import pytest
from openmm import app

import omm_colloid as oc
from omm_colloid import (Colloids, DryingSettings, Geometric, SecondMomentReporter, StepInfo,
                         add_colloid_forces, build, compare_packings, dry, make_topology,
                         relax, report, set_droplet_radius, set_droplet_volume)
from omm_colloid.geometry import liquid_volume
from omm_colloid.packing import second_moment

N, SEED = 6, 2


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """dry() with the fixed geometric ramp (no adaptive steps), written to disk."""
    out = tmp_path_factory.mktemp("dry")
    settings = DryingSettings(adaptive=False, seed=SEED)
    return dry(Colloids.uniform(N, 90.0), settings, out_dir=str(out)), settings


def test_public_names():
    for name in oc.__all__:
        assert getattr(oc, name) is not None, name
    assert oc.dry is oc.protocol.dry
    assert oc.Colloids is oc.system.Colloids
    with pytest.raises(AttributeError):
        oc.no_such_name


def test_build_matches_dry_start(reference):
    res, _ = reference
    b = build(res.colloids, seed=SEED)
    u = oc.load_run(os.path.dirname(str(res.paths["trajectory"])))
    assert b.system.getNumParticles() == N
    assert b.topology.getNumAtoms() == N
    assert b.capillary_force.getName() == "Capillary"
    assert b.repulsion_force.getName() == "ExcludedVolume"
    # the start is dry()'s start: the first relaxed frame differs from it by < 1e-3 a
    # (above V_c the spheres only settle onto the interface)
    first = u.trajectory[0].positions / 10.0
    assert np.max(np.abs(first - b.xyz)) < 1e-3
    assert b.droplet.R == pytest.approx(res.frames[0]["droplet_radius"], rel=1e-12)


def test_plain_openmm_simulation_reproduces_dry(reference):
    res, settings = reference
    col = res.colloids
    # a System made with the plain OpenMM API
    system = mm.System()
    for _ in range(col.n):
        system.addParticle(1.0)
    repulsion, capillary = add_colloid_forces(system, col, potential=settings.potential,
                                              law=settings.law)
    assert system.getNumForces() == 2
    assert repulsion.getName() == "ExcludedVolume" and capillary.getName() == "Capillary"
    sim = app.Simulation(make_topology(col.n), system, mm.VerletIntegrator(1e-3),
                         mm.Platform.getPlatformByName("Reference"))
    log = io.StringIO()
    reporter = SecondMomentReporter(file=log)
    sim.reporters.append(reporter)

    start = build(col, seed=SEED)          # same rng, same start as dry()
    sim.context.setPositions(start.positions)
    schedule = Geometric(settings.dv)      # dry()'s ramp with adaptive=False
    V = liquid_volume(start.droplet.R, col.a, col.theta_deg)
    state = set_droplet_radius(sim.context, capillary, col, start.droplet.R,
                               settings.regularization)
    for k, row in enumerate(res.frames):
        if k > 0:
            state = set_droplet_volume(sim.context, capillary, col, V, settings.regularization,
                                       previous_radius=state.R)
        assert V == pytest.approx(row["volume"], rel=1e-12)
        assert state.R == pytest.approx(row["droplet_radius"], rel=1e-10)
        fmax = relax(sim, settings.force_tol, settings.max_relax_rounds, settings.max_iterations)
        assert fmax < settings.force_tol
        reporter.current_volume = V
        report(sim)
        pos = sim.context.getState(getPositions=True).getPositions(asNumpy=True)._value
        V = schedule.next_volume(StepInfo(
            volume=V, droplet=state, positions=pos, radii=col.a,
            contact_angles_deg=col.theta_deg, critical=True, packing_changed=True,
            step_change=0.0))

    final = np.asarray(pos)
    assert len(reporter.second_moment) == len(res.frames)
    assert len(log.getvalue().splitlines()) == len(res.frames)
    M = reporter.second_moment[-1]
    assert M == pytest.approx(second_moment(final), rel=1e-12)
    assert M == pytest.approx(res.second_moment, rel=1e-3)
    # the whole M(V) curve follows dry()'s
    np.testing.assert_allclose(reporter.second_moment,
                               [r["second_moment"] for r in res.frames], rtol=1e-3)
    np.testing.assert_allclose(reporter.volume, [r["volume"] for r in res.frames], rtol=1e-12)
    cmp = compare_packings(final, res.positions)
    assert cmp.same, cmp.summary()
    # N = 6 ends as the octahedron, M = 12 a^2 (paper Table 2)
    assert M == pytest.approx(12.0, rel=1e-3)


def test_add_colloid_forces_checks_particle_count():
    system = mm.System()
    for _ in range(3):
        system.addParticle(1.0)
    with pytest.raises(ValueError, match="3 particles"):
        add_colloid_forces(system, Colloids.uniform(4, 90.0))


def test_add_colloid_forces_takes_openmm_s_force_groups_only():
    """Group 32 or -1 had been an OpenMMException from setForceGroup, 1.5 was taken as 1."""
    col = Colloids.uniform(3, 90.0)
    system = mm.System()
    for _ in range(col.n):
        system.addParticle(1.0)
    for kw, needle in [({"repulsion_group": 32}, "repulsion_group: must lie in [0, 31], got 32"),
                       ({"capillary_group": -1}, "capillary_group: must lie in [0, 31], got -1"),
                       ({"repulsion_group": 1.5}, "repulsion_group: not an integer: 1.5"),
                       ({"capillary_group": True}, "capillary_group: not an integer: True")]:
        with pytest.raises(ValueError) as e:
            add_colloid_forces(system, col, **kw)
        assert needle in str(e.value) and "\n" not in str(e.value), needle
    assert system.getNumForces() == 0   # nothing added by a refused call
    rep, cap = add_colloid_forces(system, col, repulsion_group=31, capillary_group=2)
    assert (rep.getForceGroup(), cap.getForceGroup()) == (31, 2)


def test_set_droplet_volume_inverts_volume():
    col = Colloids((1.0, 1.2, 0.8, 1.0), (90.0, 60.0, 120.0, 150.0))
    system = mm.System()
    for _ in range(col.n):
        system.addParticle(1.0)
    _, cap = add_colloid_forces(system, col, law="volume")
    ctx = mm.Context(system, mm.VerletIntegrator(1e-3), mm.Platform.getPlatformByName("Reference"))
    V = liquid_volume(4.0, col.a, col.theta_deg)
    st = set_droplet_volume(ctx, cap, col, V)
    assert st.R == pytest.approx(4.0, rel=1e-10)
    # spheres placed on the undeformed interface feel no capillary force
    e = np.random.default_rng(0).normal(size=(col.n, 3))
    e /= np.linalg.norm(e, axis=1)[:, None]
    e *= 4.0  # far apart: no repulsion either
    ctx.setPositions(e / np.linalg.norm(e, axis=1)[:, None] * st.d[:, None])
    f = ctx.getState(getForces=True).getForces(asNumpy=True)._value
    assert np.max(np.abs(f)) < 1e-9
    with pytest.raises(ValueError, match="liquid is gone"):
        set_droplet_volume(ctx, cap, col, -1.0)


@pytest.mark.parametrize("radius", [1e-6, 1.0, 1e3])
def test_set_droplet_volume_takes_small_spheres_in_a_large_droplet(radius):
    """Spheres of radius 1e-6 a in V = 10 had been refused ("volume 10.0 is above
    V(r_hi=1.33...)"): the default bound's margin, the spheres' volume, was below the
    rounding of V."""
    col = Colloids.uniform(4, 90.0, radius=radius)
    system = mm.System()
    for _ in range(col.n):
        system.addParticle(1.0)
    _, cap = add_colloid_forces(system, col)
    ctx = mm.Context(system, mm.VerletIntegrator(1e-3), mm.Platform.getPlatformByName("Reference"))
    # (V = 10 with spheres of 1e3 a is the rounding of a ball of 4e9: no test of the bound)
    for V in (10.0 * radius ** 3, 1e4 * radius ** 3, 3.7e12) + ((10.0,) if radius < 1 else ()):
        st = set_droplet_volume(ctx, cap, col, V)
        assert liquid_volume(st.R, col.a, col.theta_deg) == pytest.approx(V, rel=1e-9), V


def test_set_droplet_radius_refuses_other_spheres_or_another_system_s_force():
    """Colloids other than those the capillary force was made for: with fewer, the last
    particle had silently felt no capillary force; with more, an OpenMM assertion; the force
    of another System, an OpenMMException. Each is now one ValueError."""
    col = Colloids.uniform(4, 90.0)

    def context_and_force():
        system = mm.System()
        for _ in range(col.n):
            system.addParticle(1.0)
        _, cap = add_colloid_forces(system, col)
        return mm.Context(system, mm.VerletIntegrator(1e-3),
                          mm.Platform.getPlatformByName("Reference")), cap
    (ctx, cap), (_, other) = context_and_force(), context_and_force()
    for n in (3, 5):
        with pytest.raises(ValueError, match=f"colloids: {n} spheres, but capillary_force "
                                             "acts on 4 particles"):
            oc.set_droplet_radius(ctx, cap, Colloids.uniform(n, 90.0), 2.0)
    with pytest.raises(ValueError, match="capillary_force: not one of this context's forces"):
        oc.set_droplet_radius(ctx, other, col, 2.0)
    assert oc.set_droplet_radius(ctx, cap, col, 2.0).R == 2.0


def test_api_doctest():
    """The example in omm_colloid.api's docstring runs and gives what it says."""
    import omm_colloid.api
    res = doctest.testmod(omm_colloid.api, verbose=False)
    assert res.attempted >= 8 and res.failed == 0


def test_compare_packings_refuses_bad_input_in_one_line():
    """NaN positions had been a LinAlgError, max_seeds=0 a TypeError, exclude_a=[9] an
    IndexError; a (3, N) array had been reshaped into other points and compared, and
    exclude_a=[0.5] taken as [0]."""
    rng = np.random.default_rng(0)
    x = rng.normal(size=(5, 3))
    nan = x.copy()
    nan[2, 1] = np.nan
    cases = [
        (lambda: compare_packings(nan, x), "pos_a: point 2 is not finite"),
        (lambda: compare_packings(x, np.inf * x), "pos_b: point 0 is not finite"),
        (lambda: compare_packings(rng.normal(size=(6, 3)), rng.normal(size=(6, 3)).T),
         "pos_b: need the positions of at least 2 spheres, shape (N, 3) or (3 N,), "
         "got shape (3, 6)"),
        (lambda: compare_packings(np.ones((4, 3)), x[:4]), "pos_a: all 4 points at one point"),
        (lambda: compare_packings(x, x, max_seeds=0), "max_seeds: must be at least 1, got 0"),
        (lambda: compare_packings(x, x, n_seeds=-1), "n_seeds: must be at least 1, got -1"),
        (lambda: compare_packings(x, x, tol=float("nan")), "tol: not a finite number: nan"),
        (lambda: compare_packings(x, x, exclude_a=[9]), "exclude_a[0]: must lie in [0, 4], got 9"),
        (lambda: compare_packings(x, x, exclude_a=[1, 0.5]), "exclude_a[1]: not an integer: 0.5"),
        (lambda: compare_packings(x, x, exclude_a=[True]), "exclude_a[0]: not an integer: True"),
        (lambda: compare_packings(x, x, exclude_a=[1, 1]), "exclude_a: a point given twice"),
        (lambda: compare_packings(x, x, exclude_a=range(5)), "exclude_a: leaves none of the 5"),
    ]
    for call, needle in cases:
        with pytest.raises(ValueError) as e:
            call()
        assert needle in str(e.value) and "\n" not in str(e.value), needle
    # what is good still goes through: a flat (3 N,) array, and X left with one point, which
    # had been matched to Y's first point only
    assert compare_packings(x.ravel(), x[::-1]).same
    c = compare_packings(x, x, center=False, scale_free=False, exclude_a=[0, 1, 2, 3])
    assert c.same and c.permutation.tolist() == [4]



def test_colloids_refuse_booleans_as_radii_or_contact_angles():
    """True had passed as radius 1 a and as a contact angle of 1 degree."""
    for call, needle in [(lambda: Colloids((True, 1.0), (90.0, 90.0)),
                          "radii: not a number: True (sphere 0)"),
                         (lambda: Colloids((1.0, 1.0), (90.0, False)),
                          "contact angles: not a number: False (sphere 1)"),
                         (lambda: Colloids(np.ones(3, bool), (90.0,) * 3),
                          "radii: not a number: True (sphere 0)"),
                         (lambda: Colloids.uniform(3, True), "contact angles: not a number: True"),
                         (lambda: Colloids.uniform(3, 90.0, radius=True),
                          "radii: not a number: True"),
                         (lambda: Colloids((1.0, "2"), (90.0, 90.0)),
                          "radii: not a number: '2' (sphere 1)")]:
        with pytest.raises(ValueError) as e:
            call()
        assert needle in str(e.value) and "\n" not in str(e.value), needle
    c = Colloids(np.array([1, 2]), [90, 45.5])   # integers and arrays are numbers
    assert c.radii == (1.0, 2.0) and c.contact_angles_deg == (90.0, 45.5)


def test_colloids_check_shapes_before_ranges_naming_the_sphere():
    """Colloids' own checks, in their order: two lists of one length (before any range), then
    the radii's range, then the angles' (each naming the first sphere out of it)."""
    for radii, angles, message in [
            ((1.0, -1.0, 1.0), (90.0, 200.0), "radii and contact angles must be two lists of "
                                             "the same length"),
            ((1.0, -1.0, 0.0), (90.0, 200.0, 90.0), "radii must lie in [1e-12, 1e+12] a, got -1 "
                                                    "(sphere 1)"),
            ((1.0, 1.0, float("nan")), (90.0, 90.0, 90.0), "radii must lie in [1e-12, 1e+12] a, "
                                                           "got nan (sphere 2)"),
            ((1.0, 1.0, 1.0), (90.0, 0.0, 180.0), "contact angles must lie in (0, 180) degrees, "
                                                  "got 0 (sphere 1)")]:
        with pytest.raises(ValueError) as e:
            Colloids(radii, angles)
        assert str(e.value) == message


def _energy(context):
    return context.getState(getEnergy=True).getPotentialEnergy()._value


@pytest.mark.parametrize("law", ["fd", "volume"])
def test_serialized_system_keeps_the_droplet_state(law):
    """XmlSerializer round trip (and a new Context, and reinitialize) of a System after
    set_droplet_volume: the same energy to the last bit. The per-sphere coefficients and
    Dfree (Kcoll) had lived only in the Context, so the copy had had a capillary energy of
    0 (dd = 1, weights 0, Dfree = 1)."""
    col = Colloids((1.0, 1.2, 0.8, 1.0, 1.1), (90.0, 120.0, 60.0, 90.0, 100.0))
    b = build(col, seed=0)
    system = mm.System()
    for _ in range(col.n):
        system.addParticle(1.0)
    _, cap = add_colloid_forces(system, col, law=law)
    ref = mm.Platform.getPlatformByName("Reference")
    ctx = mm.Context(system, mm.VerletIntegrator(1e-3), ref)
    x = b.xyz * 1.02      # off the interface: a capillary energy of its own
    ctx.setPositions(x)
    st = set_droplet_radius(ctx, cap, col, b.droplet.R)
    set_droplet_volume(ctx, cap, col, 0.7 * liquid_volume(st.R, col.a, col.theta_deg),
                       previous_radius=st.R)
    e0 = _energy(ctx)
    assert e0 > 1e-3
    copy = mm.XmlSerializer.deserialize(mm.XmlSerializer.serialize(system))
    ctx2 = mm.Context(copy, mm.VerletIntegrator(1e-3), ref)
    ctx2.setPositions(x)
    assert _energy(ctx2) == e0
    assert ctx2.getParameter("Dfree") == ctx.getParameter("Dfree")
    ctx.reinitialize(preserveState=True)
    assert _energy(ctx) == e0


def test_restored_state_needs_the_droplet_reloaded():
    """What set_droplet_radius's docstring says: loadCheckpoint (setState alike) after a
    later set_droplet_volume restores Dfree, not the per-sphere coefficients (a mixed
    energy); set_droplet_radius with the saved radius gives the saved energy again."""
    col = Colloids.uniform(5, 90.0)
    b = build(col, seed=1)
    ctx = mm.Context(b.system, mm.VerletIntegrator(1e-3),
                     mm.Platform.getPlatformByName("Reference"))
    ctx.setPositions(b.xyz * 1.02)
    cap = b.capillary_force
    st = set_droplet_radius(ctx, cap, col, b.droplet.R)
    e0, checkpoint = _energy(ctx), ctx.createCheckpoint()
    set_droplet_volume(ctx, cap, col, 0.5 * liquid_volume(st.R, col.a, col.theta_deg),
                       previous_radius=st.R)
    e1 = _energy(ctx)
    ctx.loadCheckpoint(checkpoint)
    mixed = _energy(ctx)
    assert abs(mixed - e0) > 1e-3 * e0 and abs(mixed - e1) > 1e-3 * e1
    set_droplet_radius(ctx, cap, col, st.R)
    assert _energy(ctx) == e0


def test_forcefield_xml_on_your_own_topology_gives_add_colloid_forces_energy():
    """README's force field route: oc.forcefield_path() (top-level since it was only
    omm_colloid.forcefield's), createSystem on a topology of one's own (other residue and
    atom names, element-less), the capillary force found by name and loaded: the energy of
    add_colloid_forces' System at the same droplet."""
    col = Colloids((1.0, 1.1, 0.9, 1.0), (90.0, 110.0, 70.0, 90.0))
    b = build(col, seed=3)
    top = app.Topology()
    chain = top.addChain()
    for _ in range(col.n):
        top.addAtom("S", None, top.addResidue("SPH", chain))
    ff = app.ForceField(oc.forcefield_path())
    system = ff.createSystem(top, radii=col.a, contact_angles=col.theta_deg,
                             removeCMMotion=False)
    cap = next(f for f in system.getForces() if f.getName() == "Capillary")
    mine = mm.System()
    for _ in range(col.n):
        mine.addParticle(1.0)
    _, cap2 = add_colloid_forces(mine, col)
    ref = mm.Platform.getPlatformByName("Reference")
    energies = []
    for s, c in ((system, cap), (mine, cap2)):
        ctx = mm.Context(s, mm.VerletIntegrator(1e-3), ref)
        ctx.setPositions(b.xyz * 1.03)
        set_droplet_radius(ctx, c, col, b.droplet.R)
        energies.append(_energy(ctx))
    assert energies[0] > 1e-3 and energies[0] == pytest.approx(energies[1], rel=1e-12)
    assert oc.load_forcefield is oc.forcefield.load_forcefield


@pytest.mark.parametrize("kwargs, message", [
    ({"radii": [1.0, -1.0, 1.0]}, "radii must lie in [1e-12, 1e+12] a, got -1 (sphere 1)"),
    ({"radii": [True, 1.0, 1.0]}, "radii: not a number: True (sphere 0)"),
    ({"radii": [1.0, 1.0]}, "radii: 2 values for 3 spheres"),
    ({"contact_angles": [90.0, 200.0, 90.0]}, "contact_angles must lie in (0, 180) degrees"),
    ({"regularization": -1.0}, "regularization: must lie in"),
    # one bool or None for every sphere (True had been radius 1 a or an angle of 1 deg,
    # taken without a word; None "got nan")
    ({"radii": True}, "radii: not a number: True"),
    ({"contact_angles": np.True_}, "contact_angles: not a number: np.True_"),
    ({"contact_angles": None}, "contact_angles: not a number: None"),
    ({"radii": [1.0, None, 1.0]}, "radii: not a number: None (sphere 1)"),
])
def test_forcefield_create_system_refuses_bad_keywords(kwargs, message):
    """createSystem's radii, contact_angles and regularization are checked (a negative
    radius, True, 200 deg or a negative regularization had made a System without a word)."""
    with pytest.raises(ValueError) as err:
        oc.load_forcefield().createSystem(make_topology(3), **kwargs)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_set_droplet_radius_defaults_to_the_systems_own_regularization():
    """build(regularization=0.9) and createSystem(regularization=0.9) record the floor in the
    force (delta_reg); set_droplet_radius/volume without one use it (they had used 0.05 for
    every System, so the keyword changed nothing): the energy of regularization=0.9 given,
    not 0.05's. add_colloid_forces' force records none: 0.05."""
    col = Colloids.uniform(6, 90.0)
    ref = mm.Platform.getPlatformByName("Reference")
    b = build(col, seed=0, regularization=0.9)
    ff_system = oc.load_forcefield().createSystem(make_topology(col.n), radii=col.a,
                                                  regularization=0.9, removeCMMotion=False)
    mine = mm.System()
    for _ in range(col.n):
        mine.addParticle(1.0)
    _, own_cap = add_colloid_forces(mine, col)
    for system, cap, reg in ((b.system, b.capillary_force, 0.9),
                             (ff_system, next(f for f in ff_system.getForces()
                                              if f.getName() == "Capillary"), 0.9),
                             (mine, own_cap, 0.05)):
        ctx = mm.Context(system, mm.VerletIntegrator(1e-3), ref)
        ctx.setPositions(b.xyz * 1.05)
        energies = {}
        for given in (None, 0.05, 0.9):
            set_droplet_radius(ctx, cap, col, b.droplet.R, regularization=given)
            energies[given] = _energy(ctx)
        assert energies[0.9] != pytest.approx(energies[0.05], rel=1e-3)
        assert energies[None] == energies[reg]
        V = 0.9 * liquid_volume(b.droplet.R, col.a, col.theta_deg)
        set_droplet_volume(ctx, cap, col, V, regularization=reg)
        e = _energy(ctx)
        set_droplet_volume(ctx, cap, col, V)
        assert _energy(ctx) == e


def test_forcefield_contact_angles_are_checked_only():
    """createSystem's contact_angles are checked, and change nothing in the System (as its
    docstring and the README say: the angles that act are the Colloids' given to
    set_droplet_radius); the docstring had listed them with the keywords the System is
    made from."""
    ff, top = oc.load_forcefield(), make_topology(4)
    xml = {t: mm.XmlSerializer.serialize(ff.createSystem(top, contact_angles=[t] * 4,
                                                         removeCMMotion=False))
           for t in (30.0, 90.0)}
    assert xml[30.0] == xml[90.0]
    assert "checked only" in oc.forcefield.__doc__
    with pytest.raises(ValueError, match="contact_angles must lie in"):
        ff.createSystem(top, contact_angles=[200.0] * 4)


def test_result_keeps_the_settings_it_ran_with():
    """A DryingResult records a copy of the settings: changing the DryingSettings given to
    dry() afterwards (a loop over seeds reusing one object) leaves the result's settings and
    to_json() those of final.json (they had been the caller's object, so every result of such
    a loop reported the last seed and repulsion)."""
    s = DryingSettings(seed=1, max_steps=2, repulsion={"p": 5000.0})
    r = dry(Colloids.uniform(3, 90.0), s)
    s.seed, s.repulsion["p"] = 7, 1000.0
    assert r.settings.seed == 1 and r.settings.repulsion == {"p": 5000.0}
    assert r.to_json()["parameters"]["seed"] == 1
    assert r.to_json()["config"]["repulsion"] == {"p": 5000.0}


def test_api_calls_refuse_wrong_types_in_one_line():
    """A list for the colloids, None for the System or Context, a string for the repulsion or
    for previous_radius: each had been an AttributeError deep in (``'list' object has no
    attribute 'n'``), a many-line SWIG TypeError (relax(None)) or an unnamed "could not
    convert string to float"; now one line naming the argument."""
    col = Colloids.uniform(3, 90.0)
    system = mm.System()
    for _ in range(col.n):
        system.addParticle(1.0)
    _, cap = add_colloid_forces(system, col)
    ctx = mm.Context(system, mm.VerletIntegrator(1e-3), mm.Platform.getPlatformByName("Reference"))
    V = liquid_volume(3.0, col.a, col.theta_deg)
    cases = [
        (lambda: build([1.0, 1.0, 1.0]), TypeError, "colloids: need a Colloids"),
        (lambda: build(col, repulsion="p=100"), ValueError, "repulsion: need a dict"),
        (lambda: add_colloid_forces(None, col), TypeError, "system: need an openmm.System"),
        (lambda: add_colloid_forces(system, [1.0] * 3), TypeError, "colloids: need a Colloids"),
        (lambda: add_colloid_forces(system, col, repulsion=["eps"]), ValueError,
         "repulsion: need a dict"),
        (lambda: set_droplet_radius(ctx, cap, (1.0,) * 3, 3.0), TypeError,
         "colloids: need a Colloids"),
        (lambda: set_droplet_radius(None, cap, col, 3.0), TypeError,
         "context: need an openmm.Context"),
        (lambda: set_droplet_volume(ctx, cap, [1.0] * 3, V), TypeError,
         "colloids: need a Colloids"),
        (lambda: set_droplet_volume(ctx, cap, col, V, previous_radius="x"), ValueError,
         "previous_radius (a): not a finite number: 'x'"),
        (lambda: set_droplet_volume(ctx, cap, col, V, previous_radius=2.0), ValueError,
         "previous_radius (a): volume"),
        (lambda: relax(None), TypeError, "target: need an openmm.Context"),
        (lambda: oc.max_force("ctx"), TypeError, "context: need an openmm.Context"),
        (lambda: report(ctx), TypeError, "simulation: need an openmm.app.Simulation"),
    ]
    for call, kind, needle in cases:
        with pytest.raises(kind) as e:
            call()
        assert needle in str(e.value) and "\n" not in str(e.value), (needle, str(e.value))
    assert system.getNumForces() == 2   # nothing added by a refused call
    assert set_droplet_volume(ctx, cap, col, V, previous_radius=3.5).R == pytest.approx(3.0)


def test_result_of_numpy_numbers_in_the_settings_is_plain_json():
    """Settings of NumPy numbers (a seed from np.arange, an np.float32 dv or repulsion value)
    had left them in DryingResult.settings and to_json(), which json.dumps refused
    ("Object of type int64 is not JSON serializable"), while final.json held plain numbers."""
    import json
    s = DryingSettings(seed=np.arange(3)[2], dv=np.float32(0.02), max_steps=2,
                       repulsion={"p": np.float32(5000.0)}, adaptive=np.bool_(False))
    r = dry(Colloids.uniform(3, 90.0), s)
    assert type(r.settings.seed) is int and r.settings.seed == 2
    assert type(r.settings.dv) is float and r.settings.dv == float(np.float32(0.02))
    assert type(r.settings.repulsion["p"]) is float and r.settings.adaptive is False
    parsed = json.loads(json.dumps(r.to_json()))
    assert parsed["parameters"]["seed"] == 2 and parsed["config"]["repulsion"] == {"p": 5000.0}
    assert type(s.seed) is np.int64   # the caller's object is left as it was


def test_the_run_readers_refuse_a_run_dir_that_is_no_path(tmp_path):
    """load_run, analyze_run and compare_run of None, 5, b"dir" or a list had been os.path's
    TypeError ("expected str, bytes or os.PathLike object", "Can't mix strings and bytes"),
    naming neither the argument nor what it got: now one TypeError naming run_dir (the
    check of dry's out_dir, output.check_folder_path); a pathlib.Path still reads."""
    import pathlib
    from omm_colloid import analyze_run, compare_run, load_run
    for read in (load_run, analyze_run, compare_run):
        for bad, shown in ((None, "None"), (5, "5"), (b"dir", "b'dir'"), (["d"], "['d']")):
            with pytest.raises(TypeError) as e:
                read(bad)
            assert str(e.value) == ("run_dir: need a folder path (str or os.PathLike), got "
                                    + shown), (read, e.value)
        with pytest.raises(FileNotFoundError if read is not compare_run else ValueError,
                           match="not a drying run"):
            read(pathlib.Path(tmp_path))


def test_dry_refuses_an_out_dir_that_is_no_path(tmp_path, monkeypatch):
    """out_dir=5 had been os.makedirs' TypeError ("expected str, bytes or os.PathLike
    object"), not naming out_dir; b"dir" had made the folder and then failed joining str and
    bytes. Now one TypeError naming out_dir, before anything is made; a pathlib.Path works."""
    col = Colloids.uniform(3, 90.0)
    monkeypatch.chdir(tmp_path)
    for bad in (5, b"bytes_dir", ["x"]):
        with pytest.raises(TypeError, match=r"out_dir: need a folder path \(str or "
                                            r"os.PathLike\), got"):
            dry(col, DryingSettings(max_steps=1), out_dir=bad)
    assert os.listdir(tmp_path) == []
    r = dry(col, DryingSettings(max_steps=1), out_dir=tmp_path / "run")
    assert os.path.isfile(r.paths["final"])
