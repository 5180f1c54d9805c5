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

from .ranges import shown_value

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


def _numbers(x, who, name):
    """``x`` as an array, or ValueError (one line naming ``who``, ``name`` and the value)
    unless it is one number or a list of numbers (not bools)."""
    v = np.asarray(x)
    if v.dtype == bool or v.dtype.kind not in "iuf" or v.ndim > 1:
        raise ValueError(f"{who}: {name}: need one number or a list of numbers, got "
                         f"{shown_value(v.tolist())}")
    return v


def _need(who, name, x, ok, need):
    """ValueError (one line naming ``who``, ``name``, the first value of ``x`` where ``ok``
    is False and its sphere) unless ``ok`` holds everywhere."""
    bad = np.flatnonzero(~ok)
    if len(bad):
        raise ValueError(f"{who}: {name} must be {need}, got {np.ravel(x)[bad[0]]:g} "
                         f"(sphere {bad[0]})")


def _spheres(radii, contact_angles_deg, who="DropletState"):
    """:func:`_arrays` of :class:`DropletState` and the public functions (``who``, named in
    the error), or ValueError (one line naming the value and the sphere) unless they are one
    value or a list each (not bools), of the same length, the radii finite and above 0, the
    angles in (0, 180) degrees (NaN, -1 or a 2-D array had given coefficients of no sphere
    without an error). Not :func:`system.check_radii`: a drying's reduced radii (divided by
    the smallest) may exceed its range."""
    v = [_numbers(x, who, name) for x, name in ((radii, "radii"),
                                                (contact_angles_deg, "contact angles"))]
    try:
        a, th = _arrays(*v)
    except ValueError:
        raise ValueError(f"{who}: {v[0].size} radii for {v[1].size} contact angles") from None
    _need(who, "radii", a, np.isfinite(a) & (a > 0), "finite and above 0")
    _need(who, "contact angles", np.rad2deg(th), (th > 0) & (th < np.pi), "in (0, 180) degrees")
    return a, th


def _droplet_radius(R, who="DropletState", array=False, name="droplet radius R (a)"):
    """``R`` as a float (with ``array``: a float array, an ``R`` of several radii that
    broadcasts with the spheres), or ValueError (one line naming ``who`` and the value)
    unless it is finite, above 0 and at most :data:`MAX_DROPLET_RADIUS` (True had been
    R = 1, "5" R = 5; -1, 0 and NaN had given coefficients of no droplet)."""
    given = R
    try:
        if isinstance(R, (bool, np.bool_, str, bytes)) or (
                array and np.asarray(R).dtype.kind not in "iuf"):
            raise TypeError
        R = np.asarray(R, dtype=float) if array and np.ndim(R) else float(R)
    except (TypeError, ValueError):
        R = np.nan
    if np.ndim(R):   # several radii: the first wrong one is named
        bad, big = ~(R > 0.0) | (R == np.inf), R > MAX_DROPLET_RADIUS
        wrong = bad if np.any(bad) else big if np.any(big) else None
        shown = None if wrong is None else f"{R.ravel()[np.argmax(wrong.ravel())]:g}"
        is_bad = wrong is bad
    else:   # (as given where it is no number; a float: DropletState's, at every volume step)
        is_bad = not R > 0.0 or R == np.inf
        shown = (shown_value(given) if is_bad
                 else f"{R:g}" if R > MAX_DROPLET_RADIUS else None)
    if shown is not None:
        need = "a finite number above 0" if is_bad else f"at most {MAX_DROPLET_RADIUS:g}"
        raise ValueError(f"{who}: {name} must be {need}, got {shown}")
    return R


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
    return 4.0 / 3.0 * np.pi * R ** 3 - float(np.sum(_lens(R, a, _d(R, a, cth))))


# The public functions check their arguments as DropletState does (_droplet_radius, _spheres:
# NaN, -1 or an angle of 200 deg had given numbers of no droplet) and then call the formulas
# above; the loops inside them (root searches), critical.contact_cosine and the drying's step
# (_radius_from_volume) call those, so the per-step cost is that of before the checks.
def center_distance(R, radii, contact_angles_deg):
    """Equilibrium centre distance ``d_i(R)`` (units of a)."""
    R = _droplet_radius(R, "center_distance", array=True)
    a, th = _spheres(radii, contact_angles_deg, "center_distance")
    return _d(R, a, np.cos(th))


def cos_beta(R, radii, contact_angles_deg):
    """``cos(beta_i) = (R - a_i cos theta_i) / d_i`` (dimensionless)."""
    R = _droplet_radius(R, "cos_beta", array=True)
    a, th = _spheres(radii, contact_angles_deg, "cos_beta")
    cth = np.cos(th)
    return _cos_beta(R, a, cth, _d(R, a, cth))


def cap_area(R, radii, contact_angles_deg):
    """Area ``A_i = 2 pi R^2 (1 - cos beta_i)`` of the droplet cap replaced by particle i (a^2)."""
    R = _droplet_radius(R, "cap_area", array=True)
    a, th = _spheres(radii, contact_angles_deg, "cap_area")
    cth = np.cos(th)
    d = _d(R, a, cth)
    return _cap(R, a, cth, np.sin(th), d, _cos_beta(R, a, cth, d))


def free_area(R, radii, contact_angles_deg):
    """Free area ``D = 4 pi R^2 - sum_i A_i`` (a^2). Negative once the caps would overlap."""
    R = _droplet_radius(R, "free_area")
    return 4.0 * np.pi * R * R - np.sum(cap_area(R, radii, contact_angles_deg))


def lens_volume(R, a, d):
    """Volume of the intersection of balls of radii ``R`` and ``a`` whose centres are ``d`` apart
    (a^3 for ``R``, ``a``, ``d`` in a).

    Exact for all ``d >= 0`` (disjoint, intersecting or nested balls); vectorised over ``a, d``.
    ValueError (one line) unless ``R``, ``a`` are finite and above 0, ``d`` finite and at
    least 0, ``a`` and ``d`` one number or a list each, of the same length.
    """
    R = _droplet_radius(R, "lens_volume")
    a, d = (_numbers(x, "lens_volume", name).astype(float) for x, name in ((a, "a"), (d, "d")))
    try:
        a, d = np.broadcast_arrays(a, d)
    except ValueError:
        raise ValueError(f"lens_volume: {a.size} radii a for {d.size} distances d") from None
    _need("lens_volume", "a", a, np.isfinite(a) & (a > 0), "finite and above 0")
    _need("lens_volume", "d", d, np.isfinite(d) & (d >= 0), "finite and at least 0")
    return _lens(R, a, d)


def _lens(R, a, d):
    """:func:`lens_volume` of checked arrays ``a``, ``d`` of one shape."""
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


def _lengths(x, a, who, name, zero=False):
    """``x`` (a), one per sphere of ``a`` (:func:`_spheres`), as a float array, or ValueError
    (one line) unless finite and above 0 (``zero``: at least 0)."""
    x = _numbers(x, who, name).astype(float)
    try:
        x = np.broadcast_to(x, a.shape)
    except ValueError:
        raise ValueError(f"{who}: {x.size} values of {name} for {a.size} "
                         f"sphere{'' if a.size == 1 else 's'}") from None
    _need(who, name, x, np.isfinite(x) & ((x >= 0) if zero else (x > 0)),
          f"finite and {'at least' if zero else 'above'} 0")
    return x


def liquid_volume(R, radii, contact_angles_deg, d=None):
    """Liquid volume ``V(R)`` of the spherical state, particles at ``d_i(R)`` (a^3); with
    ``d``, the particles' centres at those distances instead (the droplet still a sphere)."""
    R = _droplet_radius(R, "liquid_volume")
    a, th = _spheres(radii, contact_angles_deg, "liquid_volume")
    if d is None:
        return _volume(R, a, np.cos(th))
    d = _lengths(d, a, "liquid_volume", "d", zero=True)
    return 4.0 / 3.0 * np.pi * R ** 3 - float(np.sum(_lens(R, a, d)))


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
    R = _droplet_radius(R, "interface_energy")
    a, th = _spheres(radii, contact_angles_deg, "interface_energy")
    if d is None:   # d_i(R) in a form that keeps its digits where R ~ a and theta -> 0
        d = np.sqrt((R - a) ** 2 + 4.0 * R * a * np.sin(th / 2.0) ** 2)
        cap, wet = _cut(R, a, d, th)
    else:
        cap, wet = _cut(R, a, _lengths(d, a, "interface_energy", "d", zero=True))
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
    R = _droplet_radius(R, "spherical_hessian")
    a, th = _spheres(radii, contact_angles_deg, "spherical_hessian")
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
    further above, ValueError; and ValueError (one line) for a ``V`` that is not finite (a
    negative one is V(R) where the spheres' lenses overlap), an ``r_hi`` that is no droplet
    radius (:class:`DropletState`'s check), an ``r_lo`` outside ``(0, r_hi)`` or spheres
    that are none (NaN had given None, a negative ``r_hi`` a root of no droplet).
    """
    from .ranges import number_in
    who = "radius_from_volume"
    V = number_in(V, f"{who}: V (a^3)")
    hi = _droplet_radius(r_hi, who, name="r_hi (a)")
    if r_lo is not None:
        r_lo = number_in(r_lo, f"{who}: r_lo (a)", float, 0.0, False, hi, False)
    _spheres(radii, contact_angles_deg, who)
    return _radius_from_volume(V, radii, contact_angles_deg, hi, r_lo)


def _radius_from_volume(V, radii, contact_angles_deg, r_hi, r_lo=None):
    """:func:`radius_from_volume` without its checks: the drying's root search at every
    volume step, on its checked spheres (the checks would add ~10 % to it)."""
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
    R = _droplet_radius(R, "influence_angle", array=True)
    a, th = _spheres(radii, contact_angles_deg, "influence_angle")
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
    who = "contact_line_clearance"
    R = _droplet_radius(R, who, array=True)
    a, th = _spheres(radii, contact_angles_deg, who)
    cth = np.cos(th)
    d = _d(R, a, cth)
    beta = np.arccos(np.clip(_cos_beta(R, a, cth, d), -1.0, 1.0))
    if touch_radii is None:
        psi = _psi(a, d)
    else:
        t = _lengths(touch_radii, a, who, "touch_radii")
        psi = np.arcsin(np.clip(t / d, -1.0, 1.0))
    return R * (psi - beta)


def critical_radius(packing_angle_deg, radius=1.0, contact_angle_deg=90.0):
    """Droplet radius ``R_c`` (in the unit of ``radius``: a by default) at which identical
    circles of influence reach the packing angle ``packing_angle_deg`` (degrees; the
    contact angle in degrees through the liquid).

    Two neighbours at angle ``t`` touch when ``d(R) = a / sin(t / 2)``; solving
    ``R^2 - 2 R a cos(theta) + a^2 = d^2`` for its positive root gives
    ``R_c = a cos(theta) + sqrt(d^2 - a^2 sin^2(theta))``. ValueError (one line) for a
    packing angle outside (0, 180] degrees or a sphere that is none (:class:`DropletState`'s
    check).
    """
    from .ranges import number_in
    number_in(packing_angle_deg, "critical_radius: packing_angle_deg", float, 0.0, False, 180.0,
              True)
    _spheres(radius, contact_angle_deg, "critical_radius")
    d = radius / np.sin(np.deg2rad(packing_angle_deg) / 2.0)
    th = np.deg2rad(contact_angle_deg)
    return radius * np.cos(th) + np.sqrt(d * d - (radius * np.sin(th)) ** 2)


def critical_volume(packing_angle_deg, n, radius=1.0, contact_angle_deg=90.0):
    """Critical liquid volume ``V_c = V(R_c)`` for ``n`` identical spheres (a^3); ``n`` an
    integer of at least 1, else ValueError (one line), as for :func:`critical_radius`."""
    from .ranges import number_in
    n = number_in(n, "critical_volume: n", int, 1, True)
    R = critical_radius(packing_angle_deg, radius, contact_angle_deg)
    return liquid_volume(R, np.full(n, radius), np.full(n, contact_angle_deg))


def radius_for_coverage(fraction, radii, contact_angles_deg):
    """Droplet radius (a) at which the circles of influence cover ``fraction`` of the sphere
    (a fraction of its area, dimensionless).

    Coverage is ``sum_i (1 - cos psi_i) / 2``; it decreases with R. Used to start the drying
    well above the critical volume for any mixture of sizes and contact angles. Every bound
    and tolerance is relative to the smallest radius (as the run's length scale), so spheres
    of any size give the same droplet in their units. ValueError (one line) for a ``fraction``
    that is not finite and above 0 (0 had looped until R overflowed) or spheres that are
    none (:class:`DropletState`'s check).
    """
    from .ranges import number_in
    fraction = number_in(fraction, "radius_for_coverage: fraction", float, 0.0, False)
    a, th = _spheres(radii, contact_angles_deg, "radius_for_coverage")
    cth = np.cos(th)

    def g(r):
        return np.sum(1.0 - np.cos(_psi(a, _d(r, a, cth)))) / 2.0 - fraction
    a_max, a_min = float(np.max(a)), float(np.min(a))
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
    for the small N of the Surface Evolver engine. ValueError (one line) for ``directions``
    that are not N finite non-zero 3-vectors, a ``gap`` below 0, an ``r_hi`` that is no
    droplet radius or spheres that are none (:class:`DropletState`'s check), or not N.
    """
    from scipy.spatial.distance import pdist

    from .ranges import number_in
    who = "radius_for_gap"
    e = np.asarray(directions)
    norm = np.linalg.norm(e, axis=-1) if e.dtype.kind in "iuf" and e.ndim == 2 else None
    if norm is None or e.shape[1] != 3 or not np.all(np.isfinite(norm) & (norm > 0)):
        raise ValueError(f"{who}: directions: need N finite non-zero vectors, shape (N, 3), "
                         f"got {shown_value(e.tolist())}")
    e = e / norm[:, None]
    gap = number_in(gap, f"{who}: gap", float, 0.0, True)
    hi = _droplet_radius(r_hi, who, name="r_hi (a)")
    a, th = _spheres(radii, contact_angles_deg, who)
    try:
        a = np.broadcast_to(a, (len(e),))
    except ValueError:
        raise ValueError(f"{who}: {a.size} radii for {len(e)} directions") from None
    cth = np.broadcast_to(np.cos(th), (len(e),))
    if len(e) < 2:
        return hi
    d0 = pdist(a[:, None], lambda u, v: u[0] + v[0])

    def g(R):
        return float(np.min(pdist(e * _d(R, a, cth)[:, None]) / d0)) - 1.0 - gap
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
        R = _droplet_radius(R)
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
