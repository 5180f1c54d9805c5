"""Droplet geometry against analytic limits and numerical integration."""
import numpy as np
import pytest
from scipy.integrate import quad

from omm_colloid import geometry as g
from omm_colloid.packing import load_reference_packing, reference_angle_deg


@pytest.mark.parametrize("R", [0.7, 1.5, 4.0])
def test_center_distance_limits(R):
    a = 0.8
    assert g.center_distance(R, a, 1e-9)[0] == pytest.approx(abs(R - a), abs=1e-8)
    assert g.center_distance(R, a, 90.0)[0] == pytest.approx(np.hypot(R, a))
    assert g.center_distance(R, a, 180.0 - 1e-9)[0] == pytest.approx(R + a, abs=1e-8)


@pytest.mark.parametrize("theta", [20.0, 90.0, 150.0])
def test_cos_beta_is_dd_dR(theta):
    R, a, h = 2.3, 1.1, 1e-6
    dd = (g.center_distance(R + h, a, theta) - g.center_distance(R - h, a, theta)) / (2 * h)
    assert dd[0] == pytest.approx(g.cos_beta(R, a, theta)[0], rel=1e-8)


def test_cap_area_limits():
    # 90 degrees, huge droplet: the replaced cap tends to the particle's cross-section pi a^2
    assert g.cap_area(1e4, 1.0, 90.0)[0] == pytest.approx(np.pi, rel=1e-6)
    # free area of a bare droplet is the sphere
    assert g.free_area(3.0, np.ones(0), np.ones(0)) == pytest.approx(4 * np.pi * 9)


@pytest.mark.parametrize("theta", [1e-7, 1e-3, 179.999, 180.0 - 1e-7])
def test_cap_area_of_a_sphere_just_inside_or_outside_the_droplet(theta):
    # theta -> 0 (180): the sphere sits inside (outside) the droplet, tangent to it, d = R -+ a;
    # its cap tends to 2 pi R^2 a^2 theta'^2 / (2 d^2) with theta' = theta or 180 - theta.
    # 1 - (R - a cos theta)/d cancels there to rounding (it had given 0 or < 0, and NaN forces)
    R, a = 2.5, 1.0
    t = np.deg2rad(min(theta, 180.0 - theta))
    d = R - a if theta < 90 else R + a
    limit = np.pi * R * R * (a * t / d) ** 2
    assert g.cap_area(R, a, theta)[0] == pytest.approx(limit, rel=1e-5, abs=0.0)
    assert g.DropletState(R, [a], [theta]).area[0] == g.cap_area(R, a, theta)[0]


def _lens_by_quadrature(R, a, d):
    # cross-section of the intersection along the axis of centres
    def area(z):
        r1 = R * R - z * z
        r2 = a * a - (z - d) ** 2
        return np.pi * max(0.0, min(r1, r2))
    pts = [(R * R - a * a + d * d) / (2 * d)] if d > 0 else None
    return quad(area, -R, R, points=pts, limit=200, epsabs=1e-12)[0]


@pytest.mark.parametrize("R,a,d", [(2.0, 1.0, 2.2), (1.0, 1.0, 1.3), (3.0, 0.5, 2.7),
                                   (0.5, 1.0, 0.8), (2.0, 1.0, 0.5), (2.0, 1.0, 3.5)])
def test_lens_volume_against_quadrature(R, a, d):
    assert g.lens_volume(R, a, d) == pytest.approx(_lens_by_quadrature(R, a, d), abs=1e-9)


def test_liquid_volume_monte_carlo():
    """V(R) for 6 mixed spheres at their equilibrium distances, against Monte Carlo."""
    R = 2.0
    radii = np.array([1.0, 0.8, 1.2, 1.0, 0.9, 1.1])
    angles = np.array([90.0, 40.0, 130.0, 70.0, 110.0, 90.0])
    dirs = load_reference_packing(6)  # octahedron: no two particles overlap
    centres = dirs * g.center_distance(R, radii, angles)[:, None]
    rng = np.random.default_rng(1)
    n = 400_000
    p = rng.uniform(-R, R, size=(n, 3))
    inside = np.einsum("ij,ij->i", p, p) < R * R
    for c, a in zip(centres, radii):
        inside &= np.einsum("ij,ij->i", p - c, p - c) > a * a
    mc = inside.mean() * (2 * R) ** 3
    err = (2 * R) ** 3 * np.sqrt(inside.mean() * (1 - inside.mean()) / n)
    assert abs(g.liquid_volume(R, radii, angles) - mc) < 4 * err


def test_radius_from_volume_round_trip():
    radii, angles = np.ones(9), np.full(9, 60.0)
    for R in [1.6, 2.5, 5.0]:
        V = g.liquid_volume(R, radii, angles)
        assert g.radius_from_volume(V, radii, angles, 10.0) == pytest.approx(R, rel=1e-10)



def test_radius_from_volume_at_a_volume_lost_to_rounding():
    """Four spheres at 90 deg hold no liquid below R ~ 0.5038 a, where V(R) is the difference
    of two volumes ~0.5 a^3: a volume of 5.7e-13 a^3 lies within the root's tolerance of it
    and had been refused as "above V(r_hi)" for the radius found one step before; now such a
    volume is the liquid gone (None), and one above V(r_hi) by its rounding gives r_hi."""
    radii, angles = np.ones(4), np.full(4, 90.0)
    r_hi = 0.5038091909436319     # the last radius of that drying
    assert g.radius_from_volume(5.670186778385274e-13, radii, angles, r_hi) is None
    V_hi = g.liquid_volume(0.55, radii, angles)
    assert g.radius_from_volume(V_hi * (1 + 1e-15), radii, angles, 0.55) == 0.55
    with pytest.raises(ValueError, match="is above V"):   # a real error of the caller
        g.radius_from_volume(V_hi * 1.01, radii, angles, 0.55)
    # a loose upper bound changes neither the root nor what counts as no liquid
    R1 = g.radius_from_volume(1.0, radii, angles, 3.0)
    for r_hi in (1e2, 1e4, 1e6):
        assert g.radius_from_volume(1.0, radii, angles, r_hi) == pytest.approx(R1, rel=1e-12)
    assert g.radius_from_volume(5.670186778385274e-13, radii, angles, 1e4) is None

@pytest.mark.parametrize("theta", [30.0, 90.0, 150.0])
def test_critical_radius(theta):
    ang = reference_angle_deg(9)
    Rc = g.critical_radius(ang, 1.0, theta)
    d = g.center_distance(Rc, 1.0, theta)[0]
    assert d == pytest.approx(1.0 / np.sin(np.deg2rad(ang) / 2))
    # the circles of influence of touching neighbours span the packing angle
    assert 2 * np.rad2deg(g.influence_angle(Rc, 1.0, theta)[0]) == pytest.approx(ang)
    # N = 9 at 90 degrees: d_c = sqrt(3), R_c = sqrt(2)
    if theta == 90.0:
        assert Rc == pytest.approx(np.sqrt(2.0), rel=1e-6)


def test_coverage_radius():
    radii, angles = np.ones(12), np.full(12, 90.0)
    R = g.radius_for_coverage(0.3, radii, angles)
    cov = np.sum(1 - np.cos(g.influence_angle(R, radii, angles))) / 2
    assert cov == pytest.approx(0.3)


def test_droplet_state_is_the_cut_of_two_spheres():
    # at d_i(R) the droplet and sphere i cut in the plane x = (d^2 + R^2 - a^2) / (2 d) from the
    # droplet centre (two spheres' radical plane): cos beta = x / R, A = 2 pi R (R - x), the
    # triangle of the two centres and a contact-line point has the angle theta there
    # (sin beta / a = sin theta / d); the sphere's rim is seen from the centre at asin(a / d)
    from omm_colloid.geometry import DropletState
    a = np.array([1.0, 0.5, 2.0, 1.3])
    th = np.array([90.0, 30.0, 150.0, 170.0])
    for R in (0.7, 1.9, 6.0):
        st = DropletState(R, a, th)
        d = st.d
        x = (d * d + R * R - a * a) / (2 * d)
        np.testing.assert_allclose(d * d, R * R + a * a - 2 * R * a * np.cos(np.deg2rad(th)),
                                   rtol=1e-14)
        np.testing.assert_allclose(st.cos_beta, x / R, rtol=1e-13)
        np.testing.assert_allclose(st.area, 2 * np.pi * R * (R - x), rtol=1e-12)
        np.testing.assert_allclose(np.sqrt(1 - st.cos_beta ** 2), a * np.sin(np.deg2rad(th)) / d,
                                   rtol=1e-12)          # the law of sines at the contact line
        np.testing.assert_allclose(np.sin(st.psi), np.minimum(a / d, 1.0), rtol=1e-14)
        assert st.free_area == pytest.approx(4 * np.pi * R * R - st.area.sum(), rel=1e-14)


def test_radius_for_gap_puts_the_closest_pair_at_the_gap():
    """Three spheres on orthogonal directions: the pair distance is sqrt(2) d(R), so the gap
    g is reached where d(R) = (1 + g) 2 a / sqrt(2), for equal and unequal spheres; above the
    start radius the answer is the start radius itself."""
    e = np.eye(3)
    R = g.radius_for_gap(e, 0.05, 1.0, 90.0, 10.0)
    assert g.center_distance(R, 1.0, 90.0)[0] == pytest.approx(1.05 * np.sqrt(2.0), rel=1e-10)
    radii, angles = np.array([1.0, 0.5, 1.0]), np.array([90.0, 120.0, 60.0])
    R = g.radius_for_gap(e, 0.1, radii, angles, 10.0)
    d = g.center_distance(R, radii, angles)
    gaps = [(np.hypot(d[i], d[j]) - radii[i] - radii[j]) / (radii[i] + radii[j])
            for i, j in ((0, 1), (0, 2), (1, 2))]
    assert min(gaps) == pytest.approx(0.1, rel=1e-9)
    assert g.radius_for_gap(e, 0.05, 1.0, 90.0, 1.05) == 1.05   # already closer than the gap


@pytest.mark.parametrize("theta, R", [(60.0, 1.5), (60.0, 3.0), (90.0, 0.4), (90.0, 1.5),
                                      (90.0, 3.0), (120.0, 0.4), (120.0, 1.5), (150.0, 0.3),
                                      (150.0, 3.0)])
def test_contact_line_clearance_between_touching_spheres(theta, R):
    """Two identical spheres touching at Young's distance on a droplet of radius R, in the
    plane of their centres: each contact line crosses that plane where the sphere's circle
    meets the droplet's. The arc of the droplet between the two inner crossings is twice the
    clearance; at 90 deg it is zero (the touching point lies on the droplet)."""
    a = 1.0
    d = float(g.center_distance(R, a, theta)[0])
    half = np.arcsin(a / d)                        # touching: |c1 - c2| = 2a
    c1 = d * np.array([np.cos(half), np.sin(half)])
    c2 = d * np.array([np.cos(half), -np.sin(half)])
    # intersections of |x| = R with |x - c1| = a: x . c1 = (R^2 + d^2 - a^2) / 2
    cos_b = (R * R + d * d - a * a) / (2 * R * d)
    ang1 = half - np.arccos(cos_b)                 # the crossing of line 1 nearer sphere 2
    x1 = R * np.array([np.cos(ang1), np.sin(ang1)])
    assert np.linalg.norm(x1 - c1) == pytest.approx(a, abs=1e-12)
    assert np.linalg.norm(c1 - c2) == pytest.approx(2 * a, abs=1e-12)
    arc = 2 * R * ang1                             # to the mirror crossing of line 2
    clear = float(g.contact_line_clearance(R, a, theta)[0])
    assert arc == pytest.approx(2 * clear, abs=1e-12)
    if theta == 90.0:
        assert abs(clear) < 1e-12
    else:
        assert abs(clear) > 1e-3


def test_contact_line_clearance_with_a_steric_shell():
    """Touching at the steric radius a while the liquid wets a core a_w < a: the contact lines
    stay apart at 90 deg (clearance ~ R (a - a_w) / sqrt(d^2 - a^2)), and touch_radii = radii
    is the plain clearance (zero at 90 deg)."""
    for R in (1.5, 3.0, 10.0):
        aw = 0.95
        c = np.ravel(g.contact_line_clearance(R, aw, 90.0, 1.0))[0]
        d = np.ravel(g.center_distance(R, aw, 90.0))[0]
        assert c == pytest.approx(R * (np.arcsin(1.0 / d) - np.arctan(aw / R)), rel=1e-12)
        assert c == pytest.approx(R * 0.05 / np.sqrt(d * d - 1.0), rel=0.03)
        plain = np.ravel(g.contact_line_clearance(R, aw, 90.0, aw))[0]
        assert plain == pytest.approx(0.0, abs=1e-12)


# The undeformed interface: the exact surface energy that the linear laws expand
_MIXED = (2.5, np.array([0.6, 1.0, 1.4, 1.0]), np.array([30.0, 90.0, 150.0, 160.0]))


def _fixed_radius_energy(R, a, th, d, p):
    """E - p V at droplet radius R, the Lagrangian of the volume constraint."""
    return g.interface_energy(R, a, th, d) - p * g.liquid_volume(R, a, th, d)


def test_interface_energy_is_stationary_at_young_s_law():
    """At d_i(R) the undeformed interface's E - p V is stationary in every centre distance
    and in R under the Laplace pressure p = 2/R: Young's law and Laplace's, from the areas."""
    R, a, th = _MIXED
    d0 = g.center_distance(R, a, th)
    h, p = 1e-5, 2.0 / R
    for i in range(len(a)):
        e = np.zeros(len(a))
        e[i] = h
        grad = (_fixed_radius_energy(R, a, th, d0 + e, p)
                - _fixed_radius_energy(R, a, th, d0 - e, p)) / (2 * h)
        assert abs(grad) < 1e-7
    grad_R = (_fixed_radius_energy(R + h, a, th, d0, p)
              - _fixed_radius_energy(R - h, a, th, d0, p)) / (2 * h)
    assert abs(grad_R) < 1e-7
    # off Young's distance it is not (the test can fail)
    e = np.zeros(len(a))
    e[0] = 0.05
    assert abs(_fixed_radius_energy(R, a, th, d0 + e + 1e-5, p)
               - _fixed_radius_energy(R, a, th, d0 + e - 1e-5, p)) / 2e-5 > 0.1


@pytest.mark.parametrize("R", [1.5, 4.0, 20.0])
def test_linear_law_spring_constant_is_the_curvature_at_fixed_droplet_radius(R):
    """The linear law's k_i = 2 pi gamma_D cos(beta_i) is exactly d^2 (E - p V) / d d_i^2 of
    the undeformed interface at fixed R and p = 2/R (the droplet held spherical, of fixed
    radius and pressure), for any size and contact angle."""
    _, a, th = _MIXED
    st = g.DropletState(R, a, th)
    h, p = 1e-3, 2.0 / R     # E ~ 4 pi R^2: a smaller h loses the curvature to rounding
    for i in range(len(a)):
        e = np.zeros(len(a))
        e[i] = h
        curv = (_fixed_radius_energy(R, a, th, st.d + e, p)
                - 2 * _fixed_radius_energy(R, a, th, st.d, p)
                + _fixed_radius_energy(R, a, th, st.d - e, p)) / h ** 2
        assert curv == pytest.approx(st.stiffness[i], rel=1e-5)


@pytest.mark.parametrize("case", [(2.0, [1.0, 1.0], [90.0, 90.0]),
                                  (2.0, [1.0] * 6, [30.0] * 6),
                                  _MIXED])
def test_spherical_hessian_is_the_fixed_volume_expansion(case):
    """spherical_hessian's closed form equals the finite-difference Hessian of the
    undeformed interface's energy at fixed liquid volume, R solved from the volume."""
    from scipy.optimize import brentq
    R, a, th = case
    a, th = np.asarray(a, float), np.asarray(th, float)
    d0 = g.center_distance(R, a, th)
    V = g.liquid_volume(R, a, th)

    def energy(d):
        Rd = brentq(lambda r: g.liquid_volume(r, a, th, d) - V, 0.8 * R, 1.2 * R, xtol=1e-15)
        return g.interface_energy(Rd, a, th, d)

    n, h = len(a), 1e-4
    H = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            def e(si, sj):
                d = d0.copy()
                d[i] += si * h
                d[j] += sj * h
                return energy(d)
            H[i, j] = (e(1, 1) - e(1, -1) - e(-1, 1) + e(-1, -1)) / (4 * h * h)
    np.testing.assert_allclose(g.spherical_hessian(R, a, th), H, atol=1e-5)


def test_interface_energy_refuses_a_sphere_off_the_interface():
    with pytest.raises(ValueError, match="must cut the droplet"):
        g.interface_energy(2.0, 1.0, 90.0, d=3.5)


def test_droplet_state_equals_the_functions_and_they_take_an_array_of_radii_R():
    # DropletState and the public functions share the formulas (bitwise); the functions take
    # an array of R that broadcasts with the spheres (it had raised TypeError for a while)
    a = np.array([1.0, 0.5, 2.0, 1.3])
    th = np.array([90.0, 30.0, 150.0, 170.0])
    for R in (0.7, 1.9, 6.0):
        st = g.DropletState(R, a, th)
        assert np.array_equal(st.d, g.center_distance(R, a, th))
        assert np.array_equal(st.cos_beta, g.cos_beta(R, a, th))
        assert np.array_equal(st.area, g.cap_area(R, a, th))
        assert np.array_equal(st.psi, g.influence_angle(R, a, th))
        assert st.free_area == g.free_area(R, a, th)
    Rs = np.array([2.0, 3.0])
    np.testing.assert_allclose(g.cos_beta(Rs, 1.0, 90.0), Rs / np.sqrt(Rs ** 2 + 1), rtol=1e-15)
    # (the equalities above share geometry's private helpers: they guard the refactoring
    # only; the values are checked here against the closed forms at 90 deg)
    np.testing.assert_allclose(g.cap_area(Rs, 1.0, 90.0),
                               [g.cap_area(R, 1.0, 90.0)[0] for R in Rs], rtol=1e-15)
    np.testing.assert_allclose(g.cap_area(Rs, 1.0, 90.0),
                               2 * np.pi * Rs ** 2 * (1 - Rs / np.sqrt(Rs ** 2 + 1)), rtol=1e-13)
    np.testing.assert_allclose(g.center_distance(Rs, 1.0, 90.0), np.hypot(Rs, 1.0), rtol=1e-15)
    np.testing.assert_allclose(g.influence_angle(Rs, 1.0, 90.0), np.arcsin(1 / np.sqrt(Rs ** 2 + 1)),
                               rtol=1e-15)


_PI = "3.14159265358979323846264338327950288419716939937510582097494459"


def _dec_cut(R, a, theta_deg):
    """The droplet cap, the wetted area and :func:`geometry.interface_energy` of one sphere
    at ``d_i(R)``, from their definitions in 60-digit decimal arithmetic (the double angle
    taken exactly; sin and cos of the small angle, theta/2 or (180 - theta)/2, by series)."""
    from decimal import Decimal as D, localcontext
    from math import factorial
    with localcontext() as ctx:
        ctx.prec = 60
        pi, R, a, t = D(_PI), D(R), D(a), D(theta_deg)
        small = t <= 90
        y = (t if small else D(180) - t) * pi / D(360)
        sin_y = sum((-1) ** k * y ** (2 * k + 1) / factorial(2 * k + 1) for k in range(12))
        cos_y = sum((-1) ** k * y ** (2 * k) / factorial(2 * k) for k in range(12))
        s, c = (sin_y, cos_y) if small else (cos_y, sin_y)   # sin, cos of theta / 2
        d = ((R - a) ** 2 + 4 * R * a * s * s).sqrt()
        x = (d * d + R * R - a * a) / (2 * d)
        cap, wet = 2 * pi * R * (R - x), 2 * pi * a * (a - d + x)
        return float(cap), float(wet), float(4 * pi * R * R - cap - (1 - 2 * s * s) * wet)


@pytest.mark.parametrize("R,a,theta", [(5.0, 1.0, 1e-4), (5.0, 1.0, 179.9999),
                                       (1.0, 3.0, 1e-4), (1.0, 3.0, 179.9999),
                                       (2.0, 2.0, 1e-4), (2.0, 2.0, 179.9999),
                                       (1.0, 1.0, 1e-3), (1.3, 0.7, 90.0)])
def test_interface_energy_keeps_its_digits_near_0_and_180_degrees(R, a, theta):
    """The cap and wetted areas against their definitions in 60-digit arithmetic: the
    differences R - x and a - d + x had lost up to 1e-4 of them as theta -> 0 or 180 deg (a
    sphere just inside or outside the droplet), and the energy of a sphere the size of the
    droplet (R = a, theta -> 0, where E -> 0) 7e-10 a^2, 1.4e-11 of 4 pi R^2."""
    cap_ref, wet_ref, e_ref = _dec_cut(R, a, theta)
    th = np.atleast_1d(np.deg2rad(theta))
    d = np.sqrt((R - a) ** 2 + 4.0 * R * a * np.sin(th / 2.0) ** 2)
    cap, wet = g._cut(R, np.atleast_1d(a), d, th)
    assert cap[0] == pytest.approx(cap_ref, rel=1e-12)
    assert wet[0] == pytest.approx(wet_ref, rel=1e-12)
    # E = 4 pi R^2 - cap - cos(theta) wet cancels where it is ~0: good to the terms' rounding
    assert abs(g.interface_energy(R, a, theta) - e_ref) <= 1e-14 * 4.0 * np.pi * R * R


# The flat-interface limit (R >> a): the droplet's surface is a plane through the sphere at
# height a cos(theta) above its centre (the liquid below), and the sphere's part below it is
# a spherical segment. Each quantity is checked against that limit with its 1/R correction
# bounded, at several radii, for unequal spheres.
_FLAT = (np.array([1.0, 0.6, 1.7, 1.0, 0.8]), np.array([30.0, 60.0, 90.0, 120.0, 150.0]))


def _segment(a, th_deg):
    """Volume of the ball of radius a below the plane a cos(theta) above its centre."""
    h = a * np.cos(np.deg2rad(th_deg))
    return np.pi * (a + h) ** 2 * (2.0 * a - h) / 3.0


@pytest.mark.parametrize("R", [1e2, 1e3, 1e4])
def test_flat_interface_limit_of_the_droplet_state(R):
    """R -> infinity: d -> R - a cos(theta) (the plane a cos(theta) from the centre),
    cos(beta) -> 1, the replaced cap -> the cut disc pi a^2 sin^2(theta), k -> 2 pi (a sphere
    in a flat interface), the contact-line clearance R (psi - beta) -> a (1 - sin theta) (the
    sphere's rim outside its contact circle); each off by O(a/R)."""
    a, th = _FLAT
    t = np.deg2rad(th)
    st = g.DropletState(R, a, th)
    tol = 5.0 * np.max(a) / R
    np.testing.assert_allclose(st.d - (R - a * np.cos(t)), 0.0, atol=tol * np.max(a))
    # the next order: d = R - a cos(theta) + a^2 sin^2(theta) / (2 R) + O(1/R^2)
    np.testing.assert_allclose((st.d - (R - a * np.cos(t))) * 2 * R / (a * np.sin(t)) ** 2,
                               1.0, rtol=tol)
    np.testing.assert_allclose(st.cos_beta, 1.0, atol=tol ** 2)
    np.testing.assert_allclose(st.area, np.pi * (a * np.sin(t)) ** 2, rtol=tol)
    np.testing.assert_allclose(st.stiffness, 2 * np.pi, rtol=tol ** 2)
    np.testing.assert_allclose(g.contact_line_clearance(R, a, th), a * (1 - np.sin(t)),
                               atol=tol * np.max(a))


@pytest.mark.parametrize("R", [1e2, 1e3, 1e4])
def test_flat_interface_limit_of_the_lens_volume(R):
    """The lens (the sphere's part inside the droplet) tends to the spherical segment below
    the plane, pi (a + h)^2 (2a - h) / 3 with h = a cos(theta): at 90 deg the half sphere
    2 pi a^3 / 3, so V(R) -> ball minus half-spheres only in this limit (two orthogonal
    spheres R = a = 1 share 0.486, not 2.094). The first correction, from the droplet's
    curvature (the surface falls rho^2 / 2R below the plane) and d's shift a^2 sin^2 / 2R,
    is -(3/4) pi a^4 sin^4(theta) / R."""
    a, th = _FLAT
    t = np.deg2rad(th)
    lens = g.lens_volume(R, a, g.center_distance(R, a, th))
    seg = _segment(a, th)
    np.testing.assert_allclose(lens, seg, rtol=3.0 * np.max(a) / R)
    first = -0.75 * np.pi * a ** 4 * np.sin(t) ** 4
    np.testing.assert_allclose((lens - seg) * R, first, rtol=10.0 * np.max(a) / R,
                               atol=1e-9 * R)
    if R <= 1e3:   # V(R) itself: 4/3 pi R^3 keeps 1e-16 of its 4e9 a^3 at R = 1e3
        V = g.liquid_volume(R, a, th)
        assert (4.0 / 3.0 * np.pi * R ** 3 - V - seg.sum()) * R == pytest.approx(
            first.sum(), rel=10.0 * np.max(a) / R)


@pytest.mark.parametrize("R", [0.7, 2.0, 5.0])
def test_liquid_volume_of_spheres_just_inside_or_outside_the_droplet(R):
    """theta -> 0: each sphere lies inside the droplet (d = R - a), V = ball - spheres;
    theta -> 180: outside (d = R + a), V = ball; at any R where they fit."""
    a = np.array([0.3, 0.5, 0.2])
    ball = 4.0 / 3.0 * np.pi * R ** 3
    inside = g.liquid_volume(R, a, np.full(3, 1e-9))
    assert inside == pytest.approx(ball - 4.0 / 3.0 * np.pi * np.sum(a ** 3), rel=1e-12)
    assert g.liquid_volume(R, a, np.full(3, 180.0 - 1e-9)) == pytest.approx(ball, rel=1e-12)
    # in between V falls monotonically with the depth of immersion
    vols = [g.liquid_volume(R, a, np.full(3, t)) for t in (10.0, 60.0, 90.0, 120.0, 170.0)]
    assert np.all(np.diff(vols) > 0)


def test_liquid_volume_derivatives_are_the_free_area_and_the_cut_discs():
    """dV/dR at fixed centres is the free area D (the droplet sphere outside the particles),
    dV/dd_i the cut disc pi rho_i^2 = pi R^2 sin^2(beta_i) (moving a sphere out frees that
    cross-section), so along the spherical state d_i(R), d d_i/dR = cos(beta_i):
    dV/dR = D + pi R^2 sum_i sin^2(beta_i) cos(beta_i). spherical_hessian's t_i = pi rho_i^2
    / D rests on these."""
    R, a, th = _MIXED
    st = g.DropletState(R, a, th)
    sin2 = 1.0 - st.cos_beta ** 2
    h = 1e-5

    def V(r, d=None):
        return g.liquid_volume(r, a, th, d)
    assert (V(R + h, st.d) - V(R - h, st.d)) / (2 * h) == pytest.approx(st.free_area, rel=1e-8)
    for i in range(len(a)):
        e = np.zeros(len(a))
        e[i] = h
        dv = (V(R, st.d + e) - V(R, st.d - e)) / (2 * h)
        assert dv == pytest.approx(np.pi * R * R * sin2[i], rel=1e-7)
    along = (V(R + h) - V(R - h)) / (2 * h)
    assert along == pytest.approx(st.free_area + np.pi * R * R * np.sum(sin2 * st.cos_beta),
                                  rel=1e-8)


@pytest.mark.parametrize("theta", [20.0, 60.0, 90.0, 120.0, 160.0])
def test_interface_energy_gives_pieranski_s_trapping_energy_on_a_flat_interface(theta):
    """The energy to take a sphere off the interface (Pieranski 1980): into the liquid,
    E_in - E = pi a^2 gamma (1 - cos theta)^2; out of it, E_out - E = pi a^2 gamma
    (1 + cos theta)^2; the smaller of the two is pi a^2 (1 - |cos theta|)^2. E (the paper's
    eq. (1) up to a constant) at Young's distance; E_in = 4 pi R^2 - cos(theta) 4 pi a^2 (the
    sphere wetted all over), E_out = 4 pi R^2, written out here (interface_energy refuses a
    sphere that does not cut the droplet); same droplet radius: moving a^3 of volume shifts
    4 pi R^2 by ~a^3 / R. On the droplet the 1/R terms cancel: off by 3e-4 (a/R)^2 measured.
    """
    a = 1.3
    c = np.cos(np.deg2rad(theta))
    for R in (1e2, 1e3):
        E = g.interface_energy(R, a, theta)
        E_in = 4 * np.pi * R * R - c * 4 * np.pi * a * a
        E_out = 4 * np.pi * R * R
        tol = dict(rel=20.0 * (a / R) ** 2, abs=1e-13 * E_out)   # (E's rounding)
        assert E_in - E == pytest.approx(np.pi * a * a * (1 - c) ** 2, **tol)
        assert E_out - E == pytest.approx(np.pi * a * a * (1 + c) ** 2, **tol)
        assert min(E_in, E_out) - E == pytest.approx(np.pi * a * a * (1 - abs(c)) ** 2, **tol)


def test_droplet_state_refuses_a_radius_that_is_no_droplet():
    """DropletState(-1, ...), (0, ...) and (nan, ...) had given coefficients of no droplet
    (d, cos beta, caps) without an error; now one ValueError naming the radius."""
    for R in (-1.0, 0.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match=r"DropletState: droplet radius R \(a\) must be a "
                                             r"finite number above 0, got"):
            g.DropletState(R, [1.0, 1.0], [90.0, 90.0])
    st = g.DropletState(3.0, [1.0, 1.0], [90.0, 90.0])
    assert st.d[0] == pytest.approx(np.sqrt(10.0)) and st.R == 3.0


@pytest.mark.parametrize("call, needle", [
    (lambda: g.center_distance(float("nan"), 1.0, 90.0),
     "center_distance: droplet radius R (a) must be a finite number above 0, got nan"),
    (lambda: g.center_distance([2.0, -1.0], 1.0, 90.0), "must be a finite number above 0, got -1"),
    (lambda: g.cos_beta(2.0, [1.0, -1.0], 90.0),
     "cos_beta: radii must be finite and above 0, got -1 (sphere 1)"),
    (lambda: g.cap_area(2.0, 1.0, 200.0),
     "cap_area: contact angles must be in (0, 180) degrees, got 200 (sphere 0)"),
    (lambda: g.free_area(-2.0, 1.0, 90.0), "free_area: droplet radius R (a) must be a finite"),
    (lambda: g.influence_angle(1e300, 1.0, 90.0),
     "influence_angle: droplet radius R (a) must be at most 1e+100, got 1e+300"),
    (lambda: g.lens_volume(2.0, 1.0, -1.0), "lens_volume: d must be finite and at least 0, got -1"),
    (lambda: g.lens_volume(2.0, [1.0, 1.0], [1.0, 1.0, 1.0]), "lens_volume: 2 radii a for 3 dis"),
    (lambda: g.liquid_volume(0.0, 1.0, 90.0), "liquid_volume: droplet radius R (a) must be a"),
    (lambda: g.liquid_volume(2.0, 1.0, 90.0, d=float("nan")),
     "liquid_volume: d must be finite and at least 0, got nan (sphere 0)"),
    (lambda: g.interface_energy(2.0, [1.0, 1.0], 90.0, d=[1.0, 2.0, 3.0]),
     "interface_energy: 3 values of d for 2 spheres"),
    (lambda: g.spherical_hessian(True, [1.0], [90.0]), "got True"),
    (lambda: g.radius_from_volume(float("nan"), 1.0, 90.0, 3.0),
     "radius_from_volume: V (a^3): not a finite number: nan"),   # (it had returned None)
    (lambda: g.radius_from_volume(float("inf"), 1.0, 90.0, 3.0), "V (a^3): not a finite number"),
    (lambda: g.radius_from_volume(5.0, 1.0, 90.0, -3.0),
     "radius_from_volume: r_hi (a) must be a finite number above 0, got -3"),
    (lambda: g.radius_from_volume(5.0, 1.0, 90.0, 3.0, r_lo=4.0), "r_lo (a): must lie in (0, 3)"),
    (lambda: g.critical_radius(200.0), "critical_radius: packing_angle_deg: must lie in (0, 180]"),
    (lambda: g.critical_radius(60.0, 1.0, 0.0), "critical_radius: contact angles must be in"),
    (lambda: g.critical_volume(60.0, 0), "critical_volume: n: must be at least 1, got 0"),
    (lambda: g.radius_for_coverage(0.0, [1.0, 1.0], 90.0),   # (it had looped to R = inf)
     "radius_for_coverage: fraction: must be above 0, got 0"),
    (lambda: g.radius_for_gap(np.zeros((3, 3)), 0.05, 1.0, 90.0, 5.0),
     "radius_for_gap: directions: need N finite non-zero vectors, shape (N, 3)"),
    (lambda: g.radius_for_gap(np.eye(3), -1.0, 1.0, 90.0, 5.0), "gap: must be at least 0"),
    (lambda: g.radius_for_gap(np.eye(3), 0.05, [1.0, 1.0], 90.0, 5.0), "2 radii for 3 directions"),
    (lambda: g.contact_line_clearance(2.0, 1.0, 90.0, touch_radii=-1.0),
     "contact_line_clearance: touch_radii must be finite and above 0, got -1 (sphere 0)")])
def test_the_public_functions_refuse_bad_arguments_in_one_line(call, needle):
    """Each public function of geometry (its __all__) checks its arguments as DropletState
    does, with its own name: NaN, negative or out-of-range ones had given numbers of no
    droplet (a negative R a centre distance, NaN a volume of None) without a word."""
    with pytest.raises(ValueError) as e:
        call()
    assert needle in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_every_public_function_is_checked():
    """Every function of geometry's __all__ refuses R = NaN (or its first argument NaN)."""
    import inspect
    for name in g.__all__:
        f = getattr(g, name)
        if not inspect.isfunction(f):
            continue
        args = {"R": float("nan"), "radii": 1.0, "contact_angles_deg": 90.0, "a": 1.0, "d": 1.0,
                "V": float("nan"), "r_hi": 3.0, "packing_angle_deg": float("nan"), "n": 4,
                "fraction": float("nan"), "directions": np.eye(3), "gap": float("nan")}
        params = [p for p in inspect.signature(f).parameters.values() if p.default is p.empty]
        with pytest.raises(ValueError, match="nan"):
            f(*[args[p.name] for p in params])
