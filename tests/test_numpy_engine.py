"""The dense NumPy engine against the OpenMM engine: same energy, same forces, same packings."""
import numpy as np
import openmm as mm
import pytest

from omm_colloid import numpy_engine as ne
from omm_colloid.forces import (CAPILLARY_NAME, REPULSION_DEFAULTS, REPULSION_NAME, find_force,
                                set_capillary_state)
from omm_colloid.geometry import DropletState
from omm_colloid.protocol import DryingSettings, dry
from omm_colloid.system import Colloids, build_system


def _openmm_parts(colloids, state, pos, law, potential, repulsion=None, reg=0.05):
    """(E_cap, F_cap, E_rep, F_rep) from OpenMM's Reference platform, forces in groups 0/1."""
    system, _ = build_system(colloids, potential, law, reg, repulsion)
    _, cap = find_force(system, CAPILLARY_NAME)
    find_force(system, REPULSION_NAME)[1].setForceGroup(1)
    ctx = mm.Context(system, mm.VerletIntegrator(1e-3), mm.Platform.getPlatformByName("Reference"))
    set_capillary_state(ctx, cap, state, reg)
    ctx.setPositions(pos)
    out = []
    for g in (0, 1):
        st = ctx.getState(getEnergy=True, getForces=True, groups={g})
        out += [st.getPotentialEnergy()._value, st.getForces(asNumpy=True)._value]
    return out


def _random_config(rng, n, state, radii, gaps=(1.003, 0.9995, 0.997)):
    """Random directions near the interface, with a near-contact, a 0.05 % and a 0.3 % overlap
    (the last beyond the Taylor exponent Z = 10, i.e. beyond 0.1 % of d0)."""
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    pos = v * (state.d + rng.normal(scale=0.05, size=n))[:, None]
    for (i, j), gap in zip([(0, 1), (2, 3), (4, 5)], gaps):
        e = pos[j] - pos[i]
        pos[j] = pos[i] + e / np.linalg.norm(e) * (radii[i] + radii[j]) * gap
    return pos


@pytest.mark.parametrize("law", ["fd", "volume"])
@pytest.mark.parametrize("potential", ["exp", "power"])
def test_energy_and_forces_match_openmm(law, potential):
    rng = np.random.default_rng(7)
    for trial in range(3):
        n = 12
        c = Colloids(tuple(rng.uniform(0.8, 1.2, n)), tuple(rng.uniform(30.0, 150.0, n)))
        state = DropletState(rng.uniform(2.0, 4.0), c.a, c.theta_deg)
        pos = _random_config(rng, n, state, c.a)
        e_cap, f_cap, e_rep, f_rep = _openmm_parts(c, state, pos, law, potential)
        ec, gc = ne.capillary_energy(pos, state, law, 0.05)
        er, gr = ne.repulsion_energy(pos, c.a, potential)
        assert e_rep > 0 and np.max(np.abs(f_rep)) > 1e3  # the overlaps are really there
        assert ec == pytest.approx(e_cap, rel=1e-8, abs=1e-12)
        np.testing.assert_allclose(-gc, f_cap, rtol=1e-8, atol=1e-10 * np.max(np.abs(f_cap)))
        assert er == pytest.approx(e_rep, rel=1e-6)
        np.testing.assert_allclose(-gr, f_rep, rtol=1e-6, atol=1e-8 * np.max(np.abs(f_rep)))


def test_repulsion_overrides_and_cutoff():
    """settings.repulsion reaches both engines; U_R and F vanish at the cutoff c d0."""
    rep = {"eps": 0.002, "p": 5000.0}
    c = Colloids.uniform(6, 90.0)
    state = DropletState(2.2, c.a, c.theta_deg)
    pos = _random_config(np.random.default_rng(3), 6, state, c.a)
    _, _, e_rep, f_rep = _openmm_parts(c, state, pos, "fd", "exp", rep)
    b = ne.Backend(c, DryingSettings(engine="numpy", repulsion=rep))
    b.set_droplet(state)
    er, gr = ne.repulsion_energy(pos, c.a, "exp", **{k: b.repulsion[k] for k in ("eps", "p", "cut")})
    assert er == pytest.approx(e_rep, rel=1e-6)
    np.testing.assert_allclose(-gr, f_rep, rtol=1e-6, atol=1e-8 * np.max(np.abs(f_rep)))
    cut = REPULSION_DEFAULTS["cut"]
    for form in ("exp", "power"):
        two = np.array([[0.0, 0.0, 0.0], [2.0 * cut * (1 - 1e-9), 0.0, 0.0]])
        e, g = ne.repulsion_energy(two, [1.0, 1.0], form)
        assert abs(e) < 1e-12 and np.max(np.abs(g)) < 1e-8
        e, g = ne.repulsion_energy(two * 1.01, [1.0, 1.0], form)
        assert e == 0.0 and not np.any(g)


def test_gradient_is_the_derivative_of_the_energy():
    """Central differences of the NumPy total energy (law volume, power form)."""
    rng = np.random.default_rng(15)
    c = Colloids(tuple(rng.uniform(0.9, 1.1, 8)), tuple(rng.uniform(40.0, 140.0, 8)))
    state = DropletState(6.0, c.a, c.theta_deg)
    # a near contact and a 0.05 % overlap, no other: the energy stays small, so differences
    # with h = 1e-7 a stay accurate
    pos = _random_config(rng, 8, state, c.a, gaps=(1.003, 0.9995))
    e0, g = ne.total_energy(pos, state, c.a, "volume", 0.05, "power")
    assert 0.01 < ne.repulsion_energy(pos, c.a, "power")[0] < 1e3
    h = 1e-7
    for i, k in [(0, 0), (1, 2), (3, 1), (7, 2)]:
        p1, p2 = pos.copy(), pos.copy()
        p1[i, k] += h
        p2[i, k] -= h
        fd = (ne.total_energy(p1, state, c.a, "volume", 0.05, "power")[0]
              - ne.total_energy(p2, state, c.a, "volume", 0.05, "power")[0]) / (2 * h)
        assert fd == pytest.approx(g[i, k], rel=1e-4, abs=1e-3)


def test_backend_relaxes_below_force_tol():
    c = Colloids.uniform(5, 90.0)
    s = DryingSettings(engine="numpy")
    b = ne.Backend(c, s)
    state = DropletState(2.0, c.a, c.theta_deg)
    b.set_droplet(state)
    rng = np.random.default_rng(0)
    v = rng.normal(size=(5, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    b.set_positions(v * (state.d[:, None] + 0.1))
    pos, energy, fmax = b.relax()
    assert fmax < s.force_tol
    _, g = b.energy(pos)
    assert np.sqrt(np.max(np.sum(g * g, axis=1))) == pytest.approx(fmax)
    assert b.topology.getNumAtoms() == 5


def test_backend_relaxes_on_one_thread(monkeypatch):
    """The BLAS and OpenMP pools run one thread in relax() (settings.threads, 1 for this
    engine), whatever the process had, and the process's own settings come back after it.
    Their default, a thread per core, had made a drying of N = 4 six times slower with two
    of them side by side on a 2-core machine (49 s against 8 s)."""
    from threadpoolctl import threadpool_info, threadpool_limits
    seen = []
    minimize = ne.minimize

    def recording(*args, **kwargs):
        seen.append({p["internal_api"]: p["num_threads"] for p in threadpool_info()})
        return minimize(*args, **kwargs)
    monkeypatch.setattr(ne, "minimize", recording)
    c = Colloids.uniform(4, 90.0)
    b = ne.Backend(c, DryingSettings(engine="numpy"))
    state = DropletState(2.0, c.a, c.theta_deg)
    b.set_droplet(state)
    b.set_positions(np.eye(4, 3) * 3.0 + np.array([0.0, 0.0, 0.1]))
    with threadpool_limits(limits=2):   # as on a machine of two cores or more
        before = {p["internal_api"]: p["num_threads"] for p in threadpool_info()}
        b.relax()
        after = {p["internal_api"]: p["num_threads"] for p in threadpool_info()}
    assert before and set(before.values()) == {2} and after == before
    assert seen and all(set(pools.values()) == {1} for pools in seen), seen


@pytest.mark.parametrize("n", [4, 5, 6, 7, 8, 9])
def test_engines_give_the_same_packing(n):
    from omm_colloid.comparison import same_packing
    r_omm = dry(Colloids.uniform(n, 90.0), DryingSettings(seed=0))
    r_np = dry(Colloids.uniform(n, 90.0), DryingSettings(seed=0, engine="numpy"))
    assert r_omm.status == r_np.status == "completed"
    # the same model: 5e-8 apart in M measured (the volume law instead of eq. (fd) moves M
    # by 5e-4, another regularisation by 3e-4, so this tells a wrong law apart)
    assert r_np.second_moment == pytest.approx(r_omm.second_moment, rel=1e-6)
    assert same_packing(r_np.positions, r_omm.positions)   # up to rotation and relabelling
    assert r_np.stability["minimum"] and r_omm.stability["minimum"]
    assert r_np.n_contacts == r_omm.n_contacts
    assert r_np.critical["min_angle_deg"] == pytest.approx(r_omm.critical["min_angle_deg"],
                                                           abs=2e-3)


def _backends(colloids, law, potential, reg):
    """The two engines as a drying makes them (make_backend of the scaled settings, so the
    OpenMM one holds the Context in units of the smallest radius and the all-pairs bond
    form of the excluded volume)."""
    from omm_colloid.protocol import make_backend, scaled_settings
    out = []
    for engine in ("openmm", "numpy"):
        s = scaled_settings(DryingSettings(engine=engine, law=law, potential=potential,
                                           regularization=reg), colloids)
        out.append(make_backend(colloids, s))
    return out


def _energy(backend, pos):
    if hasattr(backend, "energy_forces"):
        return backend.energy_forces(pos)
    e, g = backend.energy(pos)
    return e, -g


@pytest.mark.parametrize("reg", [0.05, 0.95])
@pytest.mark.parametrize("law", ["fd", "volume"])
@pytest.mark.parametrize("potential", ["exp", "power"])
def test_both_engines_forces_are_minus_the_energy_gradient_and_equal(law, potential, reg):
    """For each law and potential, unequal spheres (the smallest 0.7 a: the OpenMM engine
    runs in its units) at mixed contact angles with pairs near contact, in the exponential
    and in its Taylor continuation, and the free area above its floor (reg 0.05) or below
    it (0.95): each engine's forces are minus the central differences of its own energy in
    every coordinate, and the two engines' energies and forces are the same."""
    rng = np.random.default_rng(21)
    n = 8
    c = Colloids(tuple(rng.uniform(0.7, 1.3, n - 1)) + (0.7,), tuple(rng.uniform(30.0, 150.0, n)))
    state = DropletState(3.0, c.a, c.theta_deg)
    floor = reg * 4 * np.pi * 9.0
    assert (state.free_area < floor) == (reg == 0.95) and state.free_area > 0
    pos = _random_config(rng, n, state, c.a)
    omm, npy = _backends(c, law, potential, reg)
    results = []
    for b in (omm, npy):
        b.set_droplet(state)
        e0, F = _energy(b, pos)
        h = 1e-7
        fd = np.zeros_like(pos)
        for i in range(n):
            for k in range(3):
                p1, p2 = pos.copy(), pos.copy()
                p1[i, k] += h
                p2[i, k] -= h
                fd[i, k] = -(_energy(b, p1)[0] - _energy(b, p2)[0]) / (2 * h)
        big = np.max(np.abs(F))
        assert big > 1e3                      # the overlaps are in it
        np.testing.assert_allclose(F, fd, rtol=1e-5, atol=1e-7 * big)
        results.append((e0, F))
    (e_omm, f_omm), (e_np, f_np) = results
    assert e_np == pytest.approx(e_omm, rel=1e-9)
    np.testing.assert_allclose(f_np, f_omm, rtol=1e-8, atol=1e-10 * np.max(np.abs(f_omm)))


def test_engines_agree_where_cos_beta_is_negative_and_after_a_second_droplet_state():
    """A strongly wetting large sphere on a small droplet (R < a cos theta: cos beta < 0):
    its k, w, q are clamped to 0 (the linear law means nothing there; the protocol ends the
    drying first). Both engines agree, and agree again after the droplet state is changed
    (the Context's per-particle parameters are updated, not kept). Under law fd the sphere
    feels no capillary force; under law volume its cap A_i (not clamped) still enters
    S = sum A_j u_j, so it is pulled by -A_i (Q + K S / D) / D along e_i (written out)."""
    c = Colloids((1.0, 0.3, 0.35, 0.3), (20.0, 90.0, 60.0, 120.0))
    st = DropletState(0.8, c.a, c.theta_deg)
    assert st.cos_beta[0] < 0 < st.cos_beta[1:].min()
    rng = np.random.default_rng(4)
    v = rng.normal(size=(4, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    pos = v * (st.d + 0.05)[:, None]
    pos[0] = [0.0, 0.0, 5.0]                  # far from the others: no pair with sphere 0
    for law in ("fd", "volume"):
        omm, npy = _backends(c, law, "exp", 0.05)
        for state in (DropletState(1.5, c.a, c.theta_deg), st):
            omm.set_droplet(state)
            npy.set_droplet(state)
            e1, f1 = _energy(omm, pos)
            e2, f2 = _energy(npy, pos)
            assert e2 == pytest.approx(e1, rel=1e-10)
            np.testing.assert_allclose(f2, f1, rtol=1e-9, atol=1e-12)
        assert np.max(np.abs(f1[1:])) > 1e-2
        if law == "fd":
            assert np.all(f1[0] == 0.0) and np.all(f2[0] == 0.0)   # clamped: no pull
        else:
            from omm_colloid.forces import capillary_weights, effective_free_area
            k, w, q, A, K = capillary_weights(st)
            D = effective_free_area(st, 0.05)
            u = np.linalg.norm(pos, axis=1) - st.d
            Q, S = q @ u, A @ u
            assert k[0] == q[0] == 0.0 and A[0] > 0
            np.testing.assert_allclose(f1[0], -A[0] * (Q + K * S / D) / D * pos[0] / 5.0,
                                       rtol=1e-9)


@pytest.mark.parametrize("law", ["fd", "volume"])
def test_numpy_energy_is_invariant_under_rotation_and_relabelling(law):
    """U depends only on distances from the droplet centre and between spheres: rotating all
    of them about the droplet centre (and reflecting) leaves U and turns the gradient with
    them; relabelling (radii, angles and positions permuted together) permutes it."""
    from scipy.spatial.transform import Rotation
    rng = np.random.default_rng(8)
    n = 10
    c = Colloids(tuple(rng.uniform(0.8, 1.2, n)), tuple(rng.uniform(30.0, 150.0, n)))
    state = DropletState(3.0, c.a, c.theta_deg)
    pos = _random_config(rng, n, state, c.a)
    e0, g0 = ne.total_energy(pos, state, c.a, law)
    assert ne.repulsion_energy(pos, c.a)[0] > 0
    for q in (Rotation.random(random_state=3).as_matrix(), np.diag([1.0, -1.0, 1.0])):
        e, g = ne.total_energy(pos @ q.T, state, c.a, law)
        assert e == pytest.approx(e0, rel=1e-12)
        np.testing.assert_allclose(g, g0 @ q.T, rtol=1e-9, atol=1e-9 * np.abs(g0).max())
    perm = rng.permutation(n)
    sp = DropletState(3.0, c.a[perm], c.theta_deg[perm])
    e, g = ne.total_energy(pos[perm], sp, c.a[perm], law)
    assert e == pytest.approx(e0, rel=1e-12)
    np.testing.assert_allclose(g, g0[perm], rtol=1e-12, atol=1e-12 * np.abs(g0).max())
