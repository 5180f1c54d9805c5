"""Forces: finite differences, eq. (fd), smoothness of the repulsion, the force field XML."""
import xml.etree.ElementTree as ET

import numpy as np
import openmm as mm
import pytest

from omm_colloid.forcefield import forcefield_path
from omm_colloid.forces import (CAPILLARY_NAME, REPULSION_DEFAULTS, REPULSION_NAME,
                                capillary_hessian, effective_free_area, find_force,
                                make_capillary_force,
                                make_repulsion_force, repulsion_expression, set_capillary_state)
from omm_colloid.geometry import DropletState, spherical_hessian
from omm_colloid.system import Colloids, build_system

REF = mm.Platform.getPlatformByName("Reference")


def _context(system):
    return mm.Context(system, mm.VerletIntegrator(1e-3), REF)


def _energy_forces(ctx, pos):
    ctx.setPositions(pos)
    st = ctx.getState(getEnergy=True, getForces=True)
    return st.getPotentialEnergy()._value, st.getForces(asNumpy=True)._value


def _capillary_context(colloids, R, law, reg=0.05):
    s = mm.System()
    for _ in range(colloids.n):
        s.addParticle(1.0)
    f = make_capillary_force(colloids.n, law)
    s.addForce(f)
    ctx = _context(s)
    state = DropletState(R, colloids.a, colloids.theta_deg)
    set_capillary_state(ctx, f, state, reg)
    return ctx, state


def _positions_near_interface(state, rng, scale=0.2):
    dirs = rng.normal(size=(len(state.d), 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    return dirs * (state.d + scale * rng.uniform(-1, 1, len(state.d)))[:, None]


@pytest.mark.parametrize("law", ["fd", "volume"])
def test_capillary_finite_differences_mixed(law):
    col = Colloids((1.0, 0.7, 1.3, 1.0, 0.9), (20.0, 90.0, 160.0, 60.0, 120.0))
    ctx, state = _capillary_context(col, 2.5, law)
    rng = np.random.default_rng(3)
    pos = _positions_near_interface(state, rng)
    _, F = _energy_forces(ctx, pos)
    h = 1e-5
    for i in range(col.n):
        for k in range(3):
            p1, p2 = pos.copy(), pos.copy()
            p1[i, k] += h
            p2[i, k] -= h
            fd = -(_energy_forces(ctx, p1)[0] - _energy_forces(ctx, p2)[0]) / (2 * h)
            assert F[i, k] == pytest.approx(fd, rel=1e-6, abs=1e-8)


@pytest.mark.parametrize("theta", [30.0, 90.0, 150.0])
def test_fd_law_is_paper_eq_fd_for_identical_spheres(theta):
    n, R = 7, 2.2
    col = Colloids.uniform(n, theta)
    ctx, st = _capillary_context(col, R, "fd")
    pos = _positions_near_interface(st, np.random.default_rng(5))
    _, F = _energy_forces(ctx, pos)
    r = np.linalg.norm(pos, axis=1)
    u = r - st.d
    k = 2 * np.pi * st.cos_beta[0]
    A = st.area[0]
    D = effective_free_area(st, 0.05)
    assert D == pytest.approx(4 * np.pi * R * R - n * A)  # no regularisation here
    c = A * st.cos_beta[0] / D
    expected = -k * (u + c * u.sum())[:, None] * pos / r[:, None]
    np.testing.assert_allclose(F, expected, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("law", ["fd", "volume"])
def test_capillary_law_of_unequal_spheres_written_out(law):
    """Unequal radii and contact angles: OpenMM's forces equal the documented laws written
    out here from the geometry (``geometry.cos_beta``, ``cap_area``, ``free_area``), not from
    the weights the force is loaded with. fd: ``F_i = -(k_i u_i + w_i W / D) e_i``,
    ``w_i = sqrt(k_i A_i cos beta_i)``, ``W = sum_j w_j u_j``; volume: the gradient of
    ``sum_i k_i/2 (u_i + cos beta_i S / D)^2``, ``S = sum_j A_j u_j``."""
    from omm_colloid.geometry import cap_area, center_distance, cos_beta, free_area
    a = np.array([1.0, 0.7, 1.3, 1.0, 0.9, 1.6])
    th = np.array([20.0, 90.0, 160.0, 60.0, 120.0, 45.0])
    R = 2.7
    ctx, st = _capillary_context(Colloids(tuple(a), tuple(th)), R, law, reg=0.0)
    pos = _positions_near_interface(st, np.random.default_rng(11))
    _, F = _energy_forces(ctx, pos)
    cb, A = cos_beta(R, a, th), cap_area(R, a, th)
    D = free_area(R, a, th)
    assert D > 0 and np.all(cb > 0)
    r = np.linalg.norm(pos, axis=1)
    u = r - center_distance(R, a, th)
    k = 2 * np.pi * cb
    if law == "fd":
        w = np.sqrt(k * A * cb)
        fr = -(k * u + w * np.dot(w, u) / D)
    else:
        v = u + cb * np.dot(A, u) / D
        fr = -(k * v + A / D * np.dot(k * v, cb))
    np.testing.assert_allclose(F, fr[:, None] * pos / r[:, None], rtol=1e-9, atol=1e-12)


def test_volume_law_collective_coefficient():
    """MODEL.md's energy gives -k (u + (2c + N c^2) sum u): documented, not eq. (fd)."""
    n, R = 6, 2.0
    col = Colloids.uniform(n, 90.0)
    ctx, st = _capillary_context(col, R, "volume")
    pos = _positions_near_interface(st, np.random.default_rng(7))
    _, F = _energy_forces(ctx, pos)
    r = np.linalg.norm(pos, axis=1)
    u = r - st.d
    k, cb, A = 2 * np.pi * st.cos_beta[0], st.cos_beta[0], st.area[0]
    c = A * cb / (4 * np.pi * R * R - n * A)
    expected = -k * (u + (2 * c + n * c * c) * u.sum())[:, None] * pos / r[:, None]
    np.testing.assert_allclose(F, expected, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("law", ["fd", "volume"])
def test_capillary_hessian_is_the_law_s_second_derivative(law):
    """capillary_hessian against finite differences of the OpenMM force's energy in the radial
    displacements (the energy is quadratic in u, so central differences are exact), on
    unequal spheres with the free area above its floor and below it."""
    col = Colloids(np.array([0.6, 1.0, 1.4, 1.0, 0.8]), np.array([30.0, 90.0, 150.0, 60.0, 120.0]))
    rng = np.random.default_rng(3)
    dirs = rng.normal(size=(col.n, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    for R, reg in ((2.5, 0.05), (2.5, 0.9)):      # D = 0.83 and 0.9 of 4 pi R^2
        ctx, st = _capillary_context(col, R, law, reg)
        assert (effective_free_area(st, reg) > st.free_area) == (reg == 0.9)

        def energy(u):
            return _energy_forces(ctx, dirs * (st.d + u)[:, None])[0]

        h, H = 1e-3, np.zeros((col.n, col.n))
        for i in range(col.n):
            for j in range(col.n):
                def e(si, sj):
                    u = np.zeros(col.n)
                    u[i] += si * h
                    u[j] += sj * h
                    return energy(u)
                H[i, j] = (e(1, 1) - e(1, -1) - e(-1, 1) + e(-1, -1)) / (4 * h * h)
        np.testing.assert_allclose(capillary_hessian(st, law, reg), H, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("theta", [30.0, 90.0, 150.0])
def test_eq_fd_has_half_the_exact_collective_coefficient_for_small_particles(theta):
    """For a << R both laws have the exact diagonal 2 pi gamma_D of the undeformed interface
    (geometry.spherical_hessian: its expansion at fixed volume), but eq. (fd)'s pair
    coefficient k c is half the exact 4 pi A/D: it moves each sphere with the interface's
    shift and misses the pressure's change; MODEL.md's law (volume) has the exact one."""
    n, R = 6, 60.0
    st = DropletState(R, np.ones(n), np.full(n, theta))
    exact = spherical_hessian(R, np.ones(n), np.full(n, theta))
    pair = exact[0, 1]
    assert pair == pytest.approx(4 * np.pi * st.area[0] / st.free_area, rel=0.02)
    for law, ratio in (("fd", 0.5), ("volume", 1.0)):
        H = capillary_hessian(st, law)
        assert H[0, 0] == pytest.approx(exact[0, 0], rel=2e-3)
        assert H[0, 1] / pair == pytest.approx(ratio, rel=0.01)


def test_regularisation_floor():
    st = DropletState(1.1, np.ones(9), np.full(9, 90.0))
    assert st.free_area < 0
    assert effective_free_area(st, 0.05) == pytest.approx(0.05 * 4 * np.pi * 1.1 ** 2)


def _pair_energy(form, r, a1=1.0, a2=1.0):
    s = mm.System()
    s.addParticle(1.0)
    s.addParticle(1.0)
    s.addForce(make_repulsion_force([a1, a2], form))
    ctx = _context(s)
    e, F = _energy_forces(ctx, np.array([[0, 0, 0], [r, 0, 0]]))
    return e, F[1, 0]


@pytest.mark.parametrize("form", ["exp", "power"])
def test_repulsion_smooth_at_cutoff(form):
    cut = REPULSION_DEFAULTS["cut"]
    for a1, a2 in [(1.0, 1.0), (0.6, 1.4)]:
        rc = cut * (a1 + a2)
        e_in, f_in = _pair_energy(form, rc * (1 - 1e-7), a1, a2)
        e_out, f_out = _pair_energy(form, rc * (1 + 1e-7), a1, a2)
        assert e_out == 0.0 and f_out == 0.0
        assert abs(e_in) < 1e-12 and abs(f_in) < 1e-8


@pytest.mark.parametrize("form", ["exp", "power"])
def test_repulsion_exponent_floor_changes_nothing_inside_cutoff(form):
    """The expression floors its exponent at the cutoff's value (a speed fix on the CPU
    platform). Inside the cutoff the pair energy and force are still those of
    forces.repulsion_pair, which has no floor; beyond the cutoff they are exactly zero."""
    from omm_colloid.forces import repulsion_pair
    eps, p, cut = (REPULSION_DEFAULTS[k] for k in ("eps", "p", "cut"))
    for x in [0.995, 0.9995, 1.0, 1.002, 1.006, 1.009, cut * (1 - 1e-6)]:
        e, f = _pair_energy(form, 2.0 * x)
        e_ref, d1 = repulsion_pair(x, form)
        scale = eps * (np.exp(p * (1 - x)) if form == "exp" else x ** -p)  # unshifted term
        assert e == pytest.approx(e_ref, rel=1e-9, abs=1e-9 * scale)
        assert f == pytest.approx(-d1 / 2.0, rel=1e-9, abs=1e-9 * p * scale)
    for x in [cut * (1 + 1e-6), 1.02, 1.5, 3.0]:
        assert _pair_energy(form, 2.0 * x) == (0.0, 0.0)


@pytest.mark.parametrize("form", ["exp", "power"])
def test_repulsion_force_is_gradient_and_dominates_at_one_percent(form):
    h = 1e-7
    for r in [1.990, 1.998, 2.003, 2.015]:
        e, f = _pair_energy(form, r)
        fd = -(_pair_energy(form, r + h)[0] - _pair_energy(form, r - h)[0]) / (2 * h)
        assert f == pytest.approx(fd, rel=1e-4, abs=1e-9)
    # at 1 % overlap the contact force exceeds any capillary force of the model (k u < 2 pi a)
    assert _pair_energy(form, 1.98)[1] > 1e3


def test_forcefield_xml_matches_python():
    for form, name in [("exp", "colloids.xml"), ("power", "colloids_power.xml")]:
        root = ET.parse(forcefield_path(form)).getroot()
        nb = root.find("CustomNonbondedForce")
        assert nb.attrib["energy"] == repulsion_expression(form)
        defaults = {p.attrib["name"]: float(p.attrib["defaultValue"])
                    for p in nb.findall("GlobalParameter")}
        assert defaults == {f"{k}_rep": v for k, v in REPULSION_DEFAULTS.items()}
        assert root.find("CapillaryForce") is not None


def test_create_system_polydisperse():
    col = Colloids((1.0, 0.5, 2.0), (90.0, 30.0, 150.0))
    system, top = build_system(col)
    assert top.getNumAtoms() == 3
    _, rep = find_force(system, REPULSION_NAME)
    assert [rep.getParticleParameters(i)[0] for i in range(3)] == [1.0, 0.5, 2.0]
    assert rep.getCutoffDistance()._value >= REPULSION_DEFAULTS["cut"] * 4.0
    find_force(system, CAPILLARY_NAME)
    assert not any(isinstance(f, mm.CMMotionRemover) for f in system.getForces())


@pytest.mark.parametrize("potential", ["exp", "power"])
def test_all_pairs_repulsion_equals_neighbour_listed(potential):
    """The all-pairs bond form used on Reference for small N: same energy and forces."""
    from omm_colloid.forces import all_pairs_repulsion
    radii = np.array([1.0, 0.5, 2.0, 1.0, 1.3, 0.8])
    nb = make_repulsion_force(radii, potential)
    bond = all_pairs_repulsion(nb)
    assert isinstance(bond, mm.CustomBondForce) and bond.getName() == REPULSION_NAME
    assert bond.getNumBonds() == 15
    rng = np.random.default_rng(3)
    # pairs straddling contact and the cutoff: place 0 at the origin, others near d0 from it
    pos = np.zeros((6, 3))
    for i in range(1, 6):
        v = rng.normal(size=3)
        pos[i] = v / np.linalg.norm(v) * (radii[0] + radii[i]) * rng.uniform(0.9995, 1.012)
    results = []
    for f in (nb, bond):
        s = mm.System()
        for _ in radii:
            s.addParticle(1.0)
        s.addForce(f)
        results.append(_energy_forces(_context(s), pos))
    (e0, f0), (e1, f1) = results
    assert e0 > 0
    assert e1 == pytest.approx(e0, rel=1e-12)
    np.testing.assert_allclose(f1, f0, rtol=1e-10, atol=1e-12 * np.abs(f0).max())


def _force_field_context(col, state, law, potential, reg):
    """The force field's System (forcefields/*.xml, CustomNonbondedForce) on Reference,
    loaded with a droplet state."""
    system, _ = build_system(col, potential, law, reg)
    ctx = _context(system)
    set_capillary_state(ctx, find_force(system, CAPILLARY_NAME)[1], state, reg)
    return ctx


def _near_contact(state, radii, rng):
    """Directions at random, then three pairs put at 1.003, 0.9995 and 0.998 of contact."""
    pos = _positions_near_interface(state, rng, scale=0.05)
    for (i, j), gap in zip([(0, 1), (2, 3), (4, 5)], (1.003, 0.9995, 0.998)):
        e = pos[j] - pos[i]
        pos[j] = pos[i] + e / np.linalg.norm(e) * (radii[i] + radii[j]) * gap
    return pos


@pytest.mark.parametrize("potential", ["exp", "power"])
def test_force_field_repulsion_is_the_gradient_for_unequal_spheres_in_3d(potential):
    """The XML force field's excluded volume (the CustomNonbondedForce, neighbour-listed,
    cutoff at cut * 2 max(a)) between unequal spheres, pairs off every axis: forces are
    minus the central differences of its energy, and each pair's force lies along its
    centre line with the magnitude -dU/dr of forces.repulsion_pair at x = r / (a_i + a_j)."""
    from omm_colloid.forces import repulsion_pair
    a = np.array([0.6, 1.4, 1.0, 0.8, 1.2, 0.7])
    col = Colloids(tuple(a), (90.0,) * 6)
    system, _ = build_system(col, potential)
    system.removeForce(find_force(system, CAPILLARY_NAME)[0])
    ctx = _context(system)
    rng = np.random.default_rng(2)
    pos = np.zeros((6, 3))
    for i, (j, gap) in enumerate([(0, 1.0008), (1, 0.9996), (0, 1.004)], start=1):
        v = rng.normal(size=3)
        pos[i] = pos[j] + v / np.linalg.norm(v) * (a[i] + a[j]) * gap
    n45 = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    pos[4] = [20.0, 0.0, 0.0]
    pos[5] = pos[4] + n45 * (a[4] + a[5]) * 0.9993
    e0, F = _energy_forces(ctx, pos)
    h = 1e-7
    for i in range(6):
        for k in range(3):
            p1, p2 = pos.copy(), pos.copy()
            p1[i, k] += h
            p2[i, k] -= h
            fd = -(_energy_forces(ctx, p1)[0] - _energy_forces(ctx, p2)[0]) / (2 * h)
            assert F[i, k] == pytest.approx(fd, rel=1e-5, abs=1e-6 * np.abs(F).max())
    # the isolated pair (4, 5): a central force of magnitude -dU/dr
    x = np.linalg.norm(pos[5] - pos[4]) / (a[4] + a[5])
    _, d1 = repulsion_pair(x, potential)
    np.testing.assert_allclose(F[5], -d1 / (a[4] + a[5]) * n45, rtol=1e-9)
    np.testing.assert_allclose(F[4], -F[5], rtol=1e-12)


@pytest.mark.parametrize("law", ["fd", "volume"])
@pytest.mark.parametrize("potential", ["exp", "power"])
def test_force_field_energy_is_invariant_under_rotation_and_relabelling(law, potential):
    """The whole force field (capillary + excluded volume) on Reference: rotating or
    reflecting all spheres about the droplet centre leaves the energy and turns the forces;
    permuting the spheres (radii, angles, positions together) permutes the forces."""
    from scipy.spatial.transform import Rotation
    a = np.array([1.0, 0.7, 1.3, 1.0, 0.9, 1.1, 0.8])
    th = np.array([20.0, 90.0, 160.0, 60.0, 120.0, 45.0, 135.0])
    R = 3.0
    st = DropletState(R, a, th)
    pos = _near_contact(st, a, np.random.default_rng(9))
    ctx = _force_field_context(Colloids(tuple(a), tuple(th)), st, law, potential, 0.05)
    e0, f0 = _energy_forces(ctx, pos)
    assert np.abs(f0).max() > 1e3
    for q in (Rotation.random(random_state=5).as_matrix(), np.diag([-1.0, 1.0, 1.0])):
        e, f = _energy_forces(ctx, pos @ q.T)
        assert e == pytest.approx(e0, rel=1e-10)
        np.testing.assert_allclose(f, f0 @ q.T, rtol=1e-7, atol=1e-9 * np.abs(f0).max())
    perm = np.random.default_rng(1).permutation(len(a))
    ctx_p = _force_field_context(Colloids(tuple(a[perm]), tuple(th[perm])),
                                 DropletState(R, a[perm], th[perm]), law, potential, 0.05)
    e, f = _energy_forces(ctx_p, pos[perm])
    assert e == pytest.approx(e0, rel=1e-12)
    np.testing.assert_allclose(f, f0[perm], rtol=1e-10, atol=1e-12 * np.abs(f0).max())


@pytest.mark.parametrize("theta", [30.0, 150.0])
def test_eq_fd_holds_with_the_regularised_free_area(theta):
    """Below the floor (D < delta 4 pi R0^2) the law is still eq. (fd), with c = A cos(beta)
    / D_eff, D_eff = delta 4 pi R0^2: the regularisation replaces D, nothing else."""
    n, R = 9, 2.2
    col = Colloids.uniform(n, theta)
    bare = DropletState(R, col.a, col.theta_deg)
    reg = 0.5 * (1.0 + bare.free_area / (4 * np.pi * R * R))   # a floor above D
    ctx, st = _capillary_context(col, R, "fd", reg)
    D = effective_free_area(st, reg)
    assert st.free_area < D == pytest.approx(reg * 4 * np.pi * R * R)
    pos = _positions_near_interface(st, np.random.default_rng(6))
    _, F = _energy_forces(ctx, pos)
    r = np.linalg.norm(pos, axis=1)
    u = r - st.d
    k, c = 2 * np.pi * st.cos_beta[0], st.area[0] * st.cos_beta[0] / D
    np.testing.assert_allclose(F, -k * (u + c * u.sum())[:, None] * pos / r[:, None],
                               rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("theta", [30.0, 90.0, 150.0])
def test_capillary_hessian_spectrum_of_identical_spheres(theta):
    """Identical spheres: the Hessian in the u_i is k 1 + k c 1 1^T (eq. fd) or
    k 1 + k (2c + N c^2) 1 1^T (law volume): eigenvalue k on the N - 1 modes with
    sum u = 0 (the free surface does not move) and k (1 + N c) or k (1 + N c)^2 on the
    breathing mode (all u equal)."""
    n, R = 8, 2.4
    st = DropletState(R, np.ones(n), np.full(n, theta))
    k = 2 * np.pi * st.cos_beta[0]
    c = st.area[0] * st.cos_beta[0] / st.free_area
    for law, breathing in (("fd", k * (1 + n * c)), ("volume", k * (1 + n * c) ** 2)):
        w, v = np.linalg.eigh(capillary_hessian(st, law))
        np.testing.assert_allclose(w[:-1], k, rtol=1e-12)
        assert w[-1] == pytest.approx(breathing, rel=1e-12)
        np.testing.assert_allclose(np.abs(v[:, -1]), 1 / np.sqrt(n), rtol=1e-10)


@pytest.mark.parametrize("form", ["exp", "power"])
def test_repulsion_pair_is_the_shifted_wall_and_its_taylor_continuation_is_c2(form):
    """forces.repulsion_pair (the one NumPy form of the wall, used by both the NumPy engine
    and the Newton Hessian): below the Taylor exponent it is eps exp(p (1 - x)) or
    eps x^-p less the linear shift that zeroes U and U' at the cutoff c; at z = Z (x = 1 - Z/p
    or exp(-Z/p)) U, U' and U'' are continuous (the continuation is the second-order
    Taylor polynomial of exp in z); everywhere its U' and U'' are the central differences of
    U and U'."""
    from omm_colloid.forces import REPULSION_TAYLOR_EXPONENT as Z, repulsion_pair
    eps, p, c = (REPULSION_DEFAULTS[k] for k in ("eps", "p", "cut"))
    if form == "exp":
        bare, x_Z = (lambda x: eps * np.exp(p * (1 - x))), 1 - Z / p
    else:
        bare, x_Z = (lambda x: eps * x ** -p), np.exp(-Z / p)
    db = (bare(c * (1 + 1e-7)) - bare(c * (1 - 1e-7))) / (2e-7 * c)
    for x in (0.9995, 1.0, 1.004, 1.009):
        assert x > x_Z
        shift = bare(c) + db * (x - c)
        assert repulsion_pair(x, form)[0] == pytest.approx(bare(x) - shift, rel=1e-6,
                                                           abs=1e-9 * bare(x))
    u_c, d1_c = repulsion_pair(c, form)
    assert abs(u_c) < 1e-15 and abs(d1_c) < 1e-12 * eps * p
    dx = 1e-9
    below, above = (repulsion_pair(x_Z + s * dx, form, hessian=True) for s in (-1, 1))
    for lo, hi in zip(below, above):
        assert lo == pytest.approx(hi, rel=1e-4)        # C2: jumps only in U'''
    for x in (x_Z - 3e-3, x_Z - 1e-4, x_Z + 1e-4, 1.0, 1.008):
        h = 1e-8
        (up, dp, ddp), (um, dm, ddm) = (repulsion_pair(x + s * h, form, hessian=True)
                                        for s in (1, -1))
        _, d1, d2 = repulsion_pair(x, form, hessian=True)
        assert d1 == pytest.approx((up - um) / (2 * h), rel=1e-6)
        assert d2 == pytest.approx((dp - dm) / (2 * h), rel=1e-6)


def test_force_builders_refuse_bad_sizes_and_radii_in_one_line():
    """make_repulsion_force with a radius of -1 or NaN had built a force of no meaning, with a
    (4, 1) array a NumPy TypeError ("only 0-dimensional arrays ..."); make_capillary_force and
    make_topology with 0 or -1 spheres had built an empty force or topology, with 2.5 a
    TypeError from range(). Each is one ValueError naming the value."""
    from omm_colloid.system import make_topology
    cases = [(lambda: make_repulsion_force([1.0, -1.0]), "got -1 (sphere 1)"),
             (lambda: make_repulsion_force([1.0, float("nan")]), "got nan (sphere 1)"),
             (lambda: make_repulsion_force(np.ones((4, 1))), "got shape (4, 1)"),
             (lambda: make_repulsion_force(1.0), "got shape ()"),
             (lambda: make_capillary_force(0), "n (spheres): must lie in [1, 1e+06], got 0"),
             (lambda: make_capillary_force(2.5), "n (spheres): not an integer: 2.5"),
             (lambda: make_topology(-1), "n (spheres): must lie in [1, 1e+06], got -1"),
             (lambda: make_topology(2.5), "n (spheres): not an integer: 2.5")]
    for call, needle in cases:
        with pytest.raises(ValueError) as e:
            call()
        assert needle in str(e.value) and "\n" not in str(e.value), (needle, str(e.value))
    f = make_repulsion_force(np.array([1.0, 2.0]))
    assert [f.getParticleParameters(i)[0] for i in range(2)] == [1.0, 2.0]
    assert make_capillary_force(np.int64(3)).getCollectiveVariable(0).getNumParticles() == 3
    assert make_topology(np.int64(2)).getNumAtoms() == 2
