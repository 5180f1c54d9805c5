"""Geometry of spheres adsorbed on a spherical droplet.

Everything here is plain NumPy and is the one place where the droplet geometry is computed;
the forces and the protocol take their coefficients from these functions.

Units: lengths in the particle radius ``a`` of the reference sphere (OpenMM's nm), areas in
``a^2``, volumes in ``a^3``, angles in radians unless a name ends in ``_deg``.

Conventions (see ``docs``/README and MODEL.md): the droplet free surface is a sphere of radius
``R`` centred at the origin; particle ``i`` has radius ``a_i`` and contact angle ``theta_i``
measured through the liquid (Young's law), so ``theta -> 0`` is fully wetted.

- ``d_i(R) = sqrt(R^2 + a_i^2 - 2 R a_i cos(theta_i))``: equilibrium distance of the centre from
  the droplet centre (``theta = 0``: ``R - a``; 90 deg: ``sqrt(R^2 + a^2)``; 180 deg: ``R + a``).
- ``cos(beta_i) = (R - a_i cos(theta_i)) / d_i``: ``beta_i`` is the angle, seen from the droplet
  centre, between the particle centre and its contact line; ``d d_i / dR = cos(beta_i)``.
- ``A_i = 2 pi R^2 (1 - cos(beta_i))``: the cap of the droplet sphere replaced by particle ``i``.
- ``D = 4 pi R^2 - sum_i A_i``: the free (liquid-gas) area.
- ``psi_i = asin(a_i / d_i)``: half-angle of the cone (circle) of influence.
- ``V(R) = 4/3 pi R^3 - sum_i lens(R, a_i, d_i)``: liquid volume, exact (particles do not
  overlap, so neither do their lenses).
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

__all__ = [
    "center_distance", "cos_beta", "cap_area", "free_area", "lens_volume", "liquid_volume",
    "interface_energy", "spherical_hessian",
    "radius_from_volume", "influence_angle", "critical_radius", "critical_volume",
    "radius_for_coverage", "radius_for_gap", "contact_line_clearance", "DropletState",
    "droplet_state",
]


def _arrays(radii, contact_angles_deg):
    a = np.atleast_1d(np.asarray(radii, dtype=float))
    th = np.deg2rad(np.atleast_1d(np.asarray(contact_angles_deg, dtype=float)))
    a, th = np.broadcast_arrays(a, th)
    return a, th


#: the largest droplet radius (a) a state takes: its volume, 4 pi R^3 / 3, stays a float
#: (R = 1e300 had been an OverflowError deep in the free-area floor)
MAX_DROPLET_RADIUS = 1e100


def _spheres(radii, contact_angles_deg):
    """:func:`_arrays` of :class:`DropletState`, or ValueError (one line naming the value and
    the sphere) unless they are one value or a list each (not bools), of the same length,
    the radii finite and above 0, the angles in (0, 180) degrees (NaN, -1 or a 2-D array
    had given coefficients of no sphere without an error). Not :func:`system.check_radii`:
    a drying's reduced radii (divided by the smallest) may exceed its range."""
    v = [np.asarray(x) for x in (radii, contact_angles_deg)]
    for name, x in zip(("radii", "contact angles"), v):
        if x.dtype == bool or x.dtype.kind not in "iuf" or x.ndim > 1:
            raise ValueError(f"DropletState: {name}: need one number or a list of numbers, got "
                             f"{' '.join(repr(x.tolist()).split()):.60}")
    try:
        a, th = _arrays(*v)
    except ValueError:
        raise ValueError(f"DropletState: {v[0].size} radii for {v[1].size} contact "
                         "angles") from None
    deg = np.rad2deg(th)
    for name, x, ok, need in (("radii", a, np.isfinite(a) & (a > 0), "finite and above 0"),
                              ("contact angles", deg, (th > 0) & (th < np.pi),
                               "in (0, 180) degrees")):
        bad = np.nonzero(~ok)[0]
        if len(bad):
            raise ValueError(f"DropletState: {name} must be {need}, got {x[bad[0]]:g} "
                             f"(sphere {bad[0]})")
    return a, th


# The formulas, on validated arrays (a, cos theta; R a number or an array that broadcasts with
# them): the one place of each. The public functions below, the root search of
# radius_from_volume and DropletState (one per volume step) call these.
def _d(R, a, cth):
    return np.sqrt(R * R + a * a - 2.0 * R * a * cth)


def _cos_beta(R, a, cth, d):
    with np.errstate(divide="ignore", invalid="ignore"):   # d = 0: R = a at theta = 0
        return (R - a * cth) / d


def _psi(a, d):
    with np.errstate(divide="ignore"):   # d = 0: a sphere centred on the droplet's, pi/2
        return np.arcsin(np.clip(a / d, -1.0, 1.0))


def _cap(R, a, cth, sth, d, cb):
    """``A_i = 2 pi R^2 (1 - cos beta_i)`` (``cb``: :func:`_cos_beta`). Where ``1 - cos beta`` is
    below 1e-6 it has lost digits to rounding (theta -> 0 or 180 deg: a sphere just inside or
    outside the droplet, its cap ~theta^2; it came out <= 0 there), and the same quantity is
    taken as ``a^2 sin^2(theta) / (d (d + R - a cos theta))``, which does not cancel (at the
    switch the old form is off by its rounding, ~1e-10 relative, up to ~1e-6 where R is
    within a hair of a: a jump of ~1e-10 a^2; above it every cap is the one of earlier
    versions, to the bit, so recorded trajectories are unchanged)."""
    one_minus = 1.0 - cb
    with np.errstate(divide="ignore", invalid="ignore"):   # d = 0: R = a at theta = 0
        small = one_minus < 1e-6
        if np.any(small):
            s = R - a * cth
            exact = a * a * sth * sth / (d * (d + np.abs(s)))
            one_minus = np.where(small & (s > 0), exact, one_minus)
    return 2.0 * np.pi * R * R * one_minus


def _volume(R, a, cth):
    return 4.0 / 3.0 * np.pi * R ** 3 - float(np.sum(lens_volume(R, a, _d(R, a, cth))))


def center_distance(R, radii, contact_angles_deg):
    """Equilibrium centre distance ``d_i(R)`` (units of a)."""
    a, th = _arrays(radii, contact_angles_deg)
    return _d(R, a, np.cos(th))


def cos_beta(R, radii, contact_angles_deg):
    """``cos(beta_i) = (R - a_i cos theta_i) / d_i`` (dimensionless)."""
    a, th = _arrays(radii, contact_angles_deg)
    cth = np.cos(th)
    return _cos_beta(R, a, cth, _d(R, a, cth))


def cap_area(R, radii, contact_angles_deg):
    """Area ``A_i = 2 pi R^2 (1 - cos beta_i)`` of the droplet cap replaced by particle i (a^2)."""
    a, th = _arrays(radii, contact_angles_deg)
    cth = np.cos(th)
    d = _d(R, a, cth)
    return _cap(R, a, cth, np.sin(th), d, _cos_beta(R, a, cth, d))


def free_area(R, radii, contact_angles_deg):
    """Free area ``D = 4 pi R^2 - sum_i A_i`` (a^2). Negative once the caps would overlap."""
    return 4.0 * np.pi * R * R - np.sum(cap_area(R, radii, contact_angles_deg))


def lens_volume(R, a, d):
    """Volume of the intersection of balls of radii ``R`` and ``a`` whose centres are ``d`` apart
    (a^3 for ``R``, ``a``, ``d`` in a).

    Exact for all ``d >= 0`` (disjoint, intersecting or nested balls); vectorised over ``a, d``.
    """
    a = np.asarray(a, dtype=float)
    d = np.asarray(d, dtype=float)
    a, d = np.broadcast_arrays(a, d)
    nested = d <= np.abs(R - a)
    cross = (~nested) & (d < R + a)
    if cross.all():  # the drying's case: every sphere straddles the interface (no masking)
        return _lens_cross(R, a, d)
    out = np.zeros(a.shape)
    out[nested] = 4.0 / 3.0 * np.pi * np.minimum(R, a[nested]) ** 3
    out[cross] = _lens_cross(R, a[cross], d[cross])
    return out


def _lens_cross(R, a, d):
    """Lens volume of intersecting balls (``|R - a| < d < R + a``)."""
    return (np.pi * (R + a - d) ** 2
            * (d * d + 2.0 * d * a - 3.0 * a * a + 2.0 * d * R + 6.0 * a * R - 3.0 * R * R)
            / (12.0 * d))


def liquid_volume(R, radii, contact_angles_deg, d=None):
    """Liquid volume ``V(R)`` of the spherical state, particles at ``d_i(R)`` (a^3); with
    ``d``, the particles' centres at those distances instead (the droplet still a sphere)."""
    a, th = _arrays(radii, contact_angles_deg)
    if d is None:
        return _volume(R, a, np.cos(th))
    return 4.0 / 3.0 * np.pi * R ** 3 - float(np.sum(lens_volume(R, a, d)))


def _cut(R, a, d, th=None):
    """Where sphere (radius ``a``, centre ``d`` from the droplet centre) cuts the droplet
    sphere: the droplet cap inside the ball, ``2 pi R (R - x)``, and the sphere's area inside
    the droplet, ``2 pi a (a - d + x)``, with ``x = (d^2 + R^2 - a^2) / (2 d)`` the plane's
    distance from the droplet centre. Taken as the products ``pi R g p / d`` and
    ``pi a g q / d`` (``g = R + a - d``, ``p = a + d - R``, ``q = R + d - a``), which do not
    cancel: near 180 deg (``g -> 0``) and 0 deg (``p`` or ``q -> 0``) the differences had
    lost digits (7e-4 relative at 179.9999 deg). With ``th`` (radians; ``d = d_i(R)``) the
    small factors come from the half angles, ``g = 4 R a cos^2(th/2) / (R + a + d)`` and
    ``d - |R - a| = 4 R a sin^2(th/2) / (d + |R - a|)``, not from ``d``'s rounding."""
    d = np.asarray(d, dtype=float)
    if np.any(d <= np.abs(R - a)) or np.any(d >= R + a):
        raise ValueError("interface_energy: every sphere must cut the droplet's surface "
                         f"(|R - a| < d < R + a; R = {R:g})")
    if th is None:
        g, p, q = R + a - d, a + d - R, R + d - a
    else:
        g = 4.0 * R * a * np.cos(th / 2.0) ** 2 / (R + a + d)
        low = 4.0 * R * a * np.sin(th / 2.0) ** 2 / (d + np.abs(R - a))
        p = np.where(R >= a, low, d + (a - R))
        q = np.where(R >= a, d + (R - a), low)
    return np.pi * R * g * p / d, np.pi * a * g * q / d


def interface_energy(R, radii, contact_angles_deg, d=None):
    """Surface energy (gamma_D a^2) of the undeformed interface: a spherical droplet of radius
    ``R`` with the particles' centres at distances ``d`` from its centre (default ``d_i(R)``),

    ``E = D - sum_i cos(theta_i) W_i``, ``D = 4 pi R^2 - sum_i 2 pi R (R - x_i)`` the free area,
    ``W_i = 2 pi a_i (a_i - d_i + x_i)`` the wetted area, ``x_i = (d_i^2 + R^2 - a_i^2)/(2 d_i)``,

    the paper's eq. (1) up to a constant (Young's law; the particles' dry area enters as
    ``-W_i``). At ``d_i(R)`` it is stationary under the Laplace pressure ``2/R`` (Young's law);
    :func:`spherical_hessian` is its expansion at fixed volume."""
    a, th = _arrays(radii, contact_angles_deg)
    if d is None:   # d_i(R) in a form that keeps its digits where R ~ a and theta -> 0
        d = np.sqrt((R - a) ** 2 + 4.0 * R * a * np.sin(th / 2.0) ** 2)
        cap, wet = _cut(R, a, d, th)
    else:
        cap, wet = _cut(R, a, d)
    return 4.0 * np.pi * R * R - float(np.sum(cap + np.cos(th) * wet))


def spherical_hessian(R, radii, contact_angles_deg):
    """Second derivatives (gamma_D, an (N, N) matrix) of :func:`interface_energy` at fixed
    liquid volume (:func:`liquid_volume` with ``d``) in the centres' radial displacements
    ``u_i`` from ``d_i(R)``, the droplet staying a sphere whose radius the volume sets: the
    exact quadratic form that the linear laws approximate.

    ``H = diag(k_i) + 2 pi (t 1^T + 1 t^T) + L_RR t t^T``, with ``k_i = 2 pi cos(beta_i)``
    (the spring constant of the linear law: the curvature at a droplet of fixed radius and
    pressure), ``t_i = pi rho_i^2 / D`` (``dR/du_i = -t_i`` keeps the volume: the cut circle of
    radius ``rho_i = R sin(beta_i)`` and the free area ``D``), ``-2 pi`` the mixed
    derivative in R and d_i under the pressure ``p = 2/R``, and
    ``L_RR = -8 pi - sum_i [4 pi - 6 pi R/d_i + 2 pi a_i cos(theta_i)/d_i - p A'_i]``,
    ``A'_i = 4 pi R - 2 pi x_i - 2 pi R^2/d_i``, the curvature in R at fixed centres.

    For small particles (``a << R``) the pair coefficient is ``4 pi A/D``, twice eq. (fd)'s
    ``k c = 2 pi cos(beta) A cos(beta) / D``; MODEL.md's law (``--law volume``) has ``2 k c``."""
    a, th = _arrays(radii, contact_angles_deg)
    cth = np.cos(th)
    d = _d(R, a, cth)
    cb = _cos_beta(R, a, cth, d)
    D = 4.0 * np.pi * R * R - float(np.sum(_cap(R, a, cth, np.sin(th), d, cb)))
    x = R * cb                      # the cut plane's distance from the droplet centre
    t = np.pi * R * R * (1.0 - cb * cb) / D
    p = 2.0 / R
    dcap = 4.0 * np.pi * R - 2.0 * np.pi * x - 2.0 * np.pi * R * R / d
    L_RR = -8.0 * np.pi - float(np.sum(4.0 * np.pi - 6.0 * np.pi * R / d
                                       + 2.0 * np.pi * a * cth / d - p * dcap))
    one = np.ones_like(t)
    return (np.diag(2.0 * np.pi * cb) + 2.0 * np.pi * (np.outer(t, one) + np.outer(one, t))
            + L_RR * np.outer(t, t))


def _volume_resolution(R, a_min):
    """How far V(R) (a^3) near the radius ``R`` may lie off, computed: the rounding of the
    ball 4 pi R^3 / 3 less the lenses (a few units of 1e-16 of it) and the tolerance of
    :func:`radius_from_volume`'s root (1e-13 a_min + 1e-14 R in R) times dV/dR <= 4 pi R^2."""
    return 4.0 * np.pi * R * R * (1e-13 * a_min + 1e-14 * R) + 1e-15 * 4.0 / 3.0 * np.pi * R ** 3


def radius_from_volume(V, radii, contact_angles_deg, r_hi, r_lo=None):
    """Invert ``V(R) = V`` for the largest root below ``r_hi``: the droplet radius (a) of the
    liquid volume ``V`` (a^3); ``r_hi``, ``r_lo`` and the radii in a.

    The drying goes from large to small R, so the physically continued branch is the largest
    root under the previous radius ``r_hi``. Returns ``None`` when no root exists down to
    ``r_lo`` (default ``1e-6`` times the smallest radius): the liquid volume cannot be that
    small in the spherical state; and when ``|V|`` is below 1000 times the resolution of V(R)
    near the root (:func:`_volume_resolution` at ``r_hi`` or, below it, at the radius
    :math:`(3|V|/4\\pi + \\sum a^3)^{1/3}` that bounds the root), where no radius can be
    told to hold it (a drying whose critical volume never came had gone on to such a volume
    and failed there, "volume ... is above V(r_hi)"). A ``V`` above V(r_hi) by no more than
    that resolution (the rounding of the root found for a previous volume) gives ``r_hi``;
    further above, ValueError.
    """
    a, th = _arrays(radii, contact_angles_deg)
    cth = np.cos(th)

    def f(r):
        return _volume(r, a, cth) - V
    hi = float(r_hi)
    a_min = float(np.min(a))
    # the root lies below (3 |V| / 4 pi + sum a^3)^(1/3), the lenses being at most the
    # spheres: V's resolution is that of this radius where r_hi is a looser bound (at
    # r_hi = 1e4 a, V = 1 a^3 had been taken for the liquid gone)
    R_root = min(hi, (3.0 * abs(V) / (4.0 * np.pi) + float(np.sum(a ** 3))) ** (1.0 / 3.0))
    if abs(V) <= 1e3 * _volume_resolution(R_root, a_min):   # (a negative V(R), of lenses
        return None                                            # beyond the ball: as before)
    resolution = _volume_resolution(hi, a_min)
    f_hi = f(hi)
    if f_hi < 0:
        if -f_hi <= resolution:
            return hi
        raise ValueError(f"volume {V} is above V(r_hi={hi})")
    lo_limit = 1e-6 * a_min if r_lo is None else float(r_lo)
    # a small volume step: secant iterations from hi and the bare-sphere estimate
    # (dV/dR = 4 pi R^2) converge in ~3 evaluations; accepted only if the root lies within
    # ten times that estimate below hi (the nearest root, i.e. the largest one; the lenses
    # make dV/dR smaller than 4 pi R^2 on a droplet smaller than the spheres). Otherwise walk
    # down in steps of 2 % so that the first sign change found is the largest root.
    est = f_hi / (4.0 * np.pi * hi * hi)
    r0, f0, r1 = hi, f_hi, hi - est
    if r1 > lo_limit:
        for _ in range(8):
            f1 = f(r1)
            if f1 == f0:
                break
            r0, f0, r1 = r1, f1, r1 - f1 * (r1 - r0) / (f1 - f0)
            if abs(r1 - r0) <= 1e-13 * hi:
                if hi - 10.0 * est <= r1 <= hi:
                    return r1
                break
    step = 0.02 * hi
    r = hi
    while r > lo_limit:
        r_next = max(r - step, lo_limit)
        if f(r_next) <= 0:
            return brentq(f, r_next, r, xtol=1e-13 * a_min, rtol=1e-14)
        r = r_next
    return None


def influence_angle(R, radii, contact_angles_deg):
    """Half-angle ``psi_i = asin(a_i / d_i)`` of the circle of influence (radians)."""
    a, th = _arrays(radii, contact_angles_deg)
    return _psi(a, _d(R, a, np.cos(th)))


def contact_line_clearance(R, radii, contact_angles_deg, touch_radii=None):
    """``R (psi_i - beta_i)`` (a): how far sphere i's contact line stays from the point where it
    touches a neighbour, measured along the spherical droplet of radius ``R`` (two touching
    identical spheres leave a free-surface strip of twice this between their contact lines).
    ``touch_radii``: the radii at which spheres touch when the liquid wets only a core of
    ``radii`` (a steric shell; default ``radii``): then ``psi_i = asin(touch_i / d_i)`` and the
    clearance is about ``R (touch_i - a_i) / sqrt(d_i^2 - touch_i^2)`` even at 90 deg.

    Zero at 90 deg for every R (``d^2 = R^2 + a^2``, so the touching point lies on the droplet):
    there touching spheres' contact lines meet, and a meshed free surface (the Surface Evolver
    engine) must pinch to nothing between them. Negative: the contact lines would cross before
    the spheres touch. For ``a >= d`` (a sphere engulfing the droplet's centre) the touching
    angle is clipped to 90 deg and the value means little."""
    beta = np.arccos(np.clip(cos_beta(R, radii, contact_angles_deg), -1.0, 1.0))
    if touch_radii is None:
        psi = influence_angle(R, radii, contact_angles_deg)
    else:
        a, th = _arrays(radii, contact_angles_deg)
        psi = np.arcsin(np.clip(np.asarray(touch_radii, float)
                                / center_distance(R, a, np.rad2deg(th)), -1.0, 1.0))
    return R * (psi - beta)


def critical_radius(packing_angle_deg, radius=1.0, contact_angle_deg=90.0):
    """Droplet radius ``R_c`` (in the unit of ``radius``: a by default) at which identical
    circles of influence reach the packing angle ``packing_angle_deg`` (degrees; the
    contact angle in degrees through the liquid).

    Two neighbours at angle ``t`` touch when ``d(R) = a / sin(t / 2)``; solving
    ``R^2 - 2 R a cos(theta) + a^2 = d^2`` for its positive root gives
    ``R_c = a cos(theta) + sqrt(d^2 - a^2 sin^2(theta))``.
    """
    d = radius / np.sin(np.deg2rad(packing_angle_deg) / 2.0)
    th = np.deg2rad(contact_angle_deg)
    return radius * np.cos(th) + np.sqrt(d * d - (radius * np.sin(th)) ** 2)


def critical_volume(packing_angle_deg, n, radius=1.0, contact_angle_deg=90.0):
    """Critical liquid volume ``V_c = V(R_c)`` for ``n`` identical spheres (a^3)."""
    R = critical_radius(packing_angle_deg, radius, contact_angle_deg)
    return liquid_volume(R, np.full(n, radius), np.full(n, contact_angle_deg))


def radius_for_coverage(fraction, radii, contact_angles_deg):
    """Droplet radius (a) at which the circles of influence cover ``fraction`` of the sphere
    (a fraction of its area, dimensionless).

    Coverage is ``sum_i (1 - cos psi_i) / 2``; it decreases with R. Used to start the drying
    well above the critical volume for any mixture of sizes and contact angles. Every bound
    and tolerance is relative to the smallest radius (as the run's length scale), so spheres
    of any size give the same droplet in their units.
    """
    def g(r):
        return np.sum(1.0 - np.cos(influence_angle(r, radii, contact_angles_deg))) / 2.0 - fraction
    a_max, a_min = float(np.max(radii)), float(np.min(radii))
    lo = a_max * (1.0 + 1e-9)
    while g(lo) < 0:  # tiny droplet still under-covered (few particles): shrink further
        lo *= 0.5
        if lo < 1e-6 * a_min:
            raise ValueError("coverage fraction cannot be reached")
    hi = 1e4 * a_min
    while g(hi) > 0:  # many or large spheres: a droplet of more than 1e4 L
        hi *= 4.0
    return brentq(g, lo, hi, xtol=1e-12 * a_min)


def radius_for_gap(directions, gap, radii, contact_angles_deg, r_hi):
    """Largest droplet radius ``R <= r_hi`` at which spheres on the fixed ``directions`` (unit
    vectors, centres at ``d_i(R)``) come within ``gap`` of contact: the smallest surface gap
    ``(|d_i e_i - d_j e_j| - a_i - a_j) / (a_i + a_j)`` over pairs equals ``gap``.

    Above that radius no two spheres touch, so the spherical state with the spheres on those
    directions is an exact equilibrium of the full surface energy as well as of the linear law
    (no lateral capillary force on a spherical droplet): nothing moves but the radial heights.
    Returns ``r_hi`` when the gap there is already smaller. Dense pairs (O(N^2) memory): meant
    for the small N of the Surface Evolver engine.
    """
    from scipy.spatial.distance import pdist

    e = np.asarray(directions, float)
    e = e / np.linalg.norm(e, axis=1)[:, None]
    a, th = _arrays(radii, contact_angles_deg)
    a = np.broadcast_to(a, (len(e),))
    cth = np.broadcast_to(np.cos(th), (len(e),))
    if len(e) < 2:
        return float(r_hi)
    d0 = pdist(a[:, None], lambda u, v: u[0] + v[0])

    def g(R):
        return float(np.min(pdist(e * _d(R, a, cth)[:, None]) / d0)) - 1.0 - gap
    hi = float(r_hi)
    if g(hi) <= 0:
        return hi
    a_min = float(np.min(a))
    lo = hi
    while g(lo) > 0:
        lo *= 0.5
        if lo < 1e-6 * a_min:
            return hi
    return brentq(g, lo, hi, xtol=1e-12 * a_min)


class DropletState:
    """All per-particle coefficients of the linear capillary law at droplet radius ``R``.

    Attributes (arrays over particles unless noted; lengths in a, the sphere radius unit):

    - ``R``: the droplet radius (a, scalar);
    - ``d``: d_i, the equilibrium distance of sphere i's centre from the droplet centre (a);
    - ``cos_beta``: cos(beta_i), beta_i the angle between a centre and its contact line seen
      from the droplet centre (dimensionless);
    - ``area``: A_i, the cap of the droplet sphere that sphere i replaces (a^2);
    - ``stiffness``: k_i = 2 pi gamma_D cos(beta_i), gamma_D = 1 (gamma_D, i.e. energy
      gamma_D a^2 per a^2 of displacement);
    - ``free_area``: D = 4 pi R^2 - sum_i A_i (a^2, scalar; not floored: the regularisation
      is applied where the force is set, :func:`omm_colloid.forces.set_capillary_state`);
    - ``psi``: psi_i = asin(a_i / d_i), the half-angle of the circle of influence (radians).
    """

    __slots__ = ("R", "d", "cos_beta", "area", "stiffness", "free_area", "psi")

    def __init__(self, R, radii, contact_angles_deg):
        # the formulas above with d computed once (tested equal to the public functions)
        given = R
        try:   # (True had been R = 1, "5" R = 5)
            R = np.nan if isinstance(R, (bool, np.bool_, str, bytes)) else float(R)
        except (TypeError, ValueError):
            R = np.nan
        if not R > 0.0 or R == np.inf:   # (-1, 0 and NaN had given coefficients of no droplet)
            raise ValueError(f"DropletState: droplet radius R (a) must be a finite number "
                             f"above 0, got {' '.join(repr(given).split()):.60}")
        if R > MAX_DROPLET_RADIUS:
            raise ValueError(f"DropletState: droplet radius R (a) must be at most "
                             f"{MAX_DROPLET_RADIUS:g}, got {R:g}")
        a, th = _spheres(radii, contact_angles_deg)
        cth = np.cos(th)
        self.R = R
        self.d = _d(R, a, cth)
        self.cos_beta = _cos_beta(R, a, cth, self.d)
        self.psi = _psi(a, self.d)
        self.area = _cap(R, a, cth, np.sin(th), self.d, self.cos_beta)
        self.stiffness = 2.0 * np.pi * self.cos_beta
        self.free_area = 4.0 * np.pi * R * R - float(np.sum(self.area))


def droplet_state(R, radii, contact_angles_deg):
    """Shortcut for :class:`DropletState`."""
    return DropletState(R, radii, contact_angles_deg)
