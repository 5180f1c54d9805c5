"""The newton minimizer (omm_colloid.newton): its Hessian against OpenMM's forces, its step
limit, and its dryings against OpenMM's L-BFGS."""
import math

import numpy as np
import openmm as mm
import pytest

from omm_colloid.forces import repulsion_step_fraction
from omm_colloid.geometry import DropletState
from omm_colloid.newton import model_hessian, newton_relax
from omm_colloid.comparison import compare_packings
from omm_colloid.protocol import DryingSettings, dry
from omm_colloid.system import Colloids, build_system


def _context(colloids, state, law, form, reg):
    system, _ = build_system(colloids, form, law, reg, {})
    ctx = mm.Context(system, mm.VerletIntegrator(1e-3), mm.Platform.getPlatformByName("Reference"))
    from omm_colloid.forces import CAPILLARY_NAME, find_force, set_capillary_state
    set_capillary_state(ctx, find_force(system, CAPILLARY_NAME)[1], state, reg)
    return ctx


def _energy_forces(ctx, x):
    ctx.setPositions(x)
    st = ctx.getState(getEnergy=True, getForces=True)
    return st.getPotentialEnergy()._value, st.getForces(asNumpy=True)._value


def _cluster():
    """Five unequal spheres with mixed contact angles near a droplet of radius 2.5: one pair
    pressed in to z = 5 (the exponential), one to z = 15 (its Taylor continuation, beyond
    z = 10), one just inside the cutoff (x = 1.005), the rest apart."""
    col = Colloids((1.0, 0.8, 1.2, 0.9, 1.1), (60.0, 90.0, 120.0, 150.0, 30.0))
    st = DropletState(2.5, col.a, col.theta_deg)
    p = 1e4
    x = np.zeros((5, 3))
    x[0] = [st.d[0], 0.0, 0.0]
    x[1] = x[0] + (col.a[0] + col.a[1]) * (1 - 5 / p) * np.array([0.0, 1.0, 0.0])
    x[2] = x[1] + (col.a[1] + col.a[2]) * (1 - 15 / p) * np.array([-0.6, 0.0, 0.8])
    x[3] = x[0] + (col.a[0] + col.a[3]) * 1.005 * np.array([0.0, -0.6, 0.8])
    x[4] = [-st.d[4], 0.3, -0.2]
    return col, st, x


@pytest.mark.parametrize("law,form", [("fd", "exp"), ("volume", "exp"), ("fd", "power"),
                                      ("volume", "power")])
def test_model_hessian_is_the_derivative_of_openmm_s_forces(law, form):
    """``S + U C U^T`` equals central differences of the OpenMM Reference forces, on unequal
    spheres with pairs in the exponential, in its Taylor continuation and near the cutoff."""
    col, st, x = _cluster()
    reg = 0.05
    ctx = _context(col, st, law, form, reg)
    S, U, C = model_hessian(x, st, col.a, law, reg, form)
    H = S.toarray() + U @ C @ U.T
    h = 2e-7
    fd = np.zeros_like(H)
    for k in range(x.size):
        e = np.zeros(x.size)
        e[k] = h
        fp = _energy_forces(ctx, x + e.reshape(5, 3))[1]
        fm = _energy_forces(ctx, x - e.reshape(5, 3))[1]
        fd[:, k] = -(fp - fm).ravel() / (2 * h)
    np.testing.assert_allclose(H, fd, rtol=1e-4, atol=1e-6 * np.abs(H).max())
    assert np.abs(H[3:6, 6:9]).max() > 1e3          # the z = 15 pair is in it
    assert U.shape[1] == (1 if law == "fd" else 2)


@pytest.mark.parametrize("form", ["exp", "power"])
def test_the_step_limit_stops_a_pair_at_the_deepest_allowed_overlap(form):
    """repulsion_step_fraction: a pair driven head-on stops where its exponent is z_max, for
    both forms of the wall; a move apart or sideways is not limited."""
    p, z_max = 1e4, 8.0
    pos = np.array([[0.0, 0.0, 0.0], [2.01, 0.0, 0.0]])
    step = np.array([[0.0, 0.0, 0.0], [-0.1, 0.0, 0.0]])
    alpha = repulsion_step_fraction(pos, step, [1.0, 1.0], p, z_max, form)
    r = 2.01 - 0.1 * alpha
    z = p * (1 - r / 2) if form == "exp" else -p * math.log(r / 2)
    assert z == pytest.approx(z_max, rel=1e-9)
    assert repulsion_step_fraction(pos, -step, [1.0, 1.0], p, z_max, form) == 1.0
    side = np.array([[0.0, 0.0, 0.0], [0.0, 0.1, 0.0]])
    assert repulsion_step_fraction(pos, side, [1.0, 1.0], p, z_max, form) == 1.0


def test_newton_relax_returns_a_shaken_tetrahedron_to_its_minimum():
    """The jammed tetrahedron at the end of an N = 4 drying, each centre moved 0.02 a at
    random: the relaxation ends below 1e-8 gamma_D a, back in the same packing, in a
    minimum (no negative Hessian eigenvalue beyond the three rotations' zeros)."""
    c = Colloids.uniform(4, 90.0)
    r = dry(c, DryingSettings())
    st = DropletState(r.frames[-1]["droplet_radius"], c.a, c.theta_deg)
    ctx = _context(c, st, "fd", "exp", 0.05)
    start = r.positions + np.random.default_rng(1).normal(scale=0.02 / math.sqrt(3), size=(4, 3))
    pos, energy, fmax, it = newton_relax(
        lambda y: _energy_forces(ctx, y), lambda y: model_hessian(y, st, c.a),
        start, c.a, 1e-8, 500, 1e4)
    assert fmax < 1e-8 and 0 < it < 500
    assert energy == pytest.approx(_energy_forces(ctx, pos)[0], rel=1e-12)
    assert energy < _energy_forces(ctx, start)[0]
    assert compare_packings(pos, r.positions).same
    S, U, C = model_hessian(pos, st, c.a)
    w = np.linalg.eigvalsh(S.toarray() + U @ C @ U.T)
    assert w[0] > -1e-6 * w[-1] and w[3] > 1e-2


@pytest.mark.parametrize("n,angle", [(4, 90.0), (6, 150.0), (9, 90.0), (12, 30.0)])
def test_newton_dries_to_the_same_packing_as_lbfgs(n, angle):
    """The two minimizers of the OpenMM engine end a small drying in the same packing with
    the same second moment; the newton run's every frame is relaxed below force_tol."""
    c = Colloids.uniform(n, angle)
    ref = dry(c, DryingSettings())
    new = dry(c, DryingSettings(minimizer="newton"))
    assert new.status == ref.status == "completed"
    assert new.second_moment == pytest.approx(ref.second_moment, rel=1e-5)
    assert new.n_contacts == ref.n_contacts
    assert compare_packings(new.positions, ref.positions).same
    assert max(f["max_force"] for f in new.frames) < DryingSettings().force_tol
    assert new.to_json()["parameters"]["minimizer"] == "newton"


def test_newton_relax_gives_up_on_a_hessian_without_descent():
    """A Hessian that gives no descent direction at any damping (here nan) ends the
    relaxation where it is, above the tolerance, instead of looping."""
    col, st, x = _cluster()
    ctx = _context(col, st, "fd", "exp", 0.05)

    def bad(y):
        S, U, C = model_hessian(y, st, col.a)
        return S * np.nan, U, C

    pos, energy, fmax, it = newton_relax(lambda y: _energy_forces(ctx, y), bad, x, col.a,
                                         1e-8, 50, 1e4)
    assert it == 1 and fmax > 1e-8 and np.array_equal(pos, x)


def test_newton_is_refused_where_it_cannot_run():
    """The Python API refuses what the CLI refuses: newton with another engine or on a
    single-precision platform (one-line ValueError, before any work)."""
    c = Colloids.uniform(4, 90.0)
    with pytest.raises(ValueError, match="only for the openmm engine"):
        dry(c, DryingSettings(engine="numpy", minimizer="newton"))
    with pytest.raises(ValueError, match="needs the Reference platform"):
        dry(c, DryingSettings(platform="CPU", minimizer="newton"))
    with pytest.raises(ValueError, match="is not one of lbfgs, newton"):
        dry(c, DryingSettings(minimizer="cg"))


@pytest.mark.parametrize("law,form", [("fd", "exp"), ("volume", "power")])
@pytest.mark.parametrize("reg", [0.05, 0.95])
def test_model_hessian_turns_a_rotation_into_the_rotated_gradient(law, form, reg):
    """U is invariant under rotations about the droplet centre, G(Q r) = Q G(r) for its
    gradient, so at any configuration (not only at a minimum) the exact Hessian maps the
    infinitesimal rotation (omega x r_i)_i to (omega x g_i)_i; at a minimum that is zero (the
    three zero modes). Checked for the three axes with the gradient from the OpenMM forces,
    the free area above and below its floor."""
    from omm_colloid.forces import effective_free_area
    col, st, x = _cluster()
    assert (effective_free_area(st, reg) > st.free_area) == (reg == 0.95)
    ctx = _context(col, st, law, form, reg)
    S, U, C = model_hessian(x, st, col.a, law, reg, form)
    H = S.toarray() + U @ C @ U.T
    g = -_energy_forces(ctx, x)[1]
    assert np.abs(g).max() > 1e2                          # far from a minimum
    for w in np.eye(3):
        lhs = (H @ np.cross(w, x).ravel()).reshape(-1, 3)
        np.testing.assert_allclose(lhs, np.cross(w, g), rtol=1e-8, atol=1e-9 * np.abs(g).max())
