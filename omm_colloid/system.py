"""The colloids, their OpenMM Topology and System, and random starting positions."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import openmm as mm
from openmm import app

from .forcefield import load_forcefield
from .forces import check_repulsion, configure_repulsion_cutoff
from .ranges import shown_value

__all__ = ["Colloids", "check_radii", "check_contact_angles", "check_colloids", "make_topology",
           "build_system", "random_start"]

RESIDUE = "COL"
ATOM = "QC"


#: the most spheres one run takes (a drying's memory is linear in N: ~150 MB at N = 1e4)
MAX_SPHERES = 1_000_000
#: the radii a run takes (a): the settings scale with the smallest radius L, its energies
#: with L^2 (``protocol.scaled_settings``), which must stay a normal float
RADIUS_RANGE = (1e-12, 1e12)


def _numbers(values, what):
    """``values`` as a float array; ValueError (one line naming ``what``) where an item is a
    bool (True had been radius 1 a, or a contact angle of 1 degree) or no number (None
    had been NaN: "got nan")."""
    if values is None or isinstance(values, (bool, np.bool_)):   # one for every sphere
        raise ValueError(f"{what}: not a number: {values!r}")   # (True had been taken as 1)
    if isinstance(values, np.ndarray) and values.dtype == bool and values.size:
        raise ValueError(f"{what}: not a number: {bool(values.flat[0])!r} (sphere 0)")
    if isinstance(values, (list, tuple)):
        for k, x in enumerate(values):
            if x is None or isinstance(x, (bool, np.bool_, str, bytes)):
                raise ValueError(f"{what}: not a number: {x!r:.40} (sphere {k})")
    try:
        if isinstance(values, (str, bytes)):
            raise TypeError
        return np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: not a list of numbers: {values!r:.60}") from None


def _per_sphere(values, n, name, what):
    """``values`` as a float array, one value or, where ``n`` is given, ``n`` of them (one
    is every sphere's; ValueError naming ``name`` otherwise); ``what`` names one value
    ("radius")."""
    v = _numbers(values, name)
    if n is not None:
        if v.ndim > 1:   # (a (2, 2) array had been "4 values for 4 spheres")
            raise ValueError(f"{name}: an array of shape {v.shape}, not one {what} or a list "
                             f"of {n}")
        if v.ndim == 1 and len(v) != n:
            raise ValueError(f"{name}: {len(v)} value{'s' * (len(v) != 1)} for {n} spheres")
        v = np.broadcast_to(v, (n,))
    return v


def check_radii(radii, n=None, name="radii"):
    """``radii`` (a) as a float array; ValueError (one line naming ``name``, the value and
    the sphere) unless each is a number (no bool) within :data:`RADIUS_RANGE` (NaN, 0 and
    -1 are refused) and, where ``n`` is given, there is one radius or ``n`` of them (one is
    every sphere's). The one check of radii: :class:`Colloids`, the analysis classes, the
    force field's ``createSystem``."""
    return _radii_in_range(_per_sphere(radii, n, name, "radius"), name)


def _radii_in_range(r, name):
    """The float array ``r`` itself; ValueError (one line) unless each radius lies within
    :data:`RADIUS_RANGE` (the range check of :func:`check_radii`, on numbers already
    converted)."""
    lo, hi = RADIUS_RANGE
    bad = np.nonzero(~((np.atleast_1d(r) >= lo) & (np.atleast_1d(r) <= hi)))[0]   # (NaN too)
    if len(bad):
        raise ValueError(f"{name} must lie in [{lo:g}, {hi:g}] a, got "
                         f"{np.atleast_1d(r)[bad[0]]:g} (sphere {bad[0]})")
    return r


def check_contact_angles(angles, n=None, name="contact angles"):
    """``angles`` (degrees, through the liquid) as a float array; ValueError (one line naming
    ``name``, the value and the sphere) unless each is a number (no bool) in (0, 180) and,
    where ``n`` is given, there is one angle or ``n`` of them. The one check of contact
    angles: :class:`Colloids`, the force field's ``createSystem``."""
    return _angles_in_range(_per_sphere(angles, n, name, "angle"), name)


def _angles_in_range(t, name):
    """The float array ``t`` itself; ValueError (one line) unless each angle lies in
    (0, 180) degrees (the range check of :func:`check_contact_angles`, on numbers already
    converted)."""
    bad = np.nonzero(~((np.atleast_1d(t) > 0) & (np.atleast_1d(t) < 180)))[0]   # (NaN too)
    if len(bad):
        raise ValueError(f"{name} must lie in (0, 180) degrees, got "
                         f"{np.atleast_1d(t)[bad[0]]:g} (sphere {bad[0]})")
    return t


@dataclass(frozen=True)
class Colloids:
    """N spheres: radii (units of a) and contact angles (degrees, through the liquid).

    ``Colloids.uniform(9, 90)`` gives nine identical spheres at 90 degrees.
    """

    radii: tuple
    contact_angles_deg: tuple

    def __post_init__(self):
        r = _numbers(self.radii, "radii")
        t = _numbers(self.contact_angles_deg, "contact angles")
        if r.ndim != 1 or r.shape != t.shape:
            raise ValueError("radii and contact angles must be two lists of the same length")
        if len(r) < 2:
            raise ValueError(f"need at least 2 particles, got {len(r)}")
        if len(r) > MAX_SPHERES:
            raise ValueError(f"need at most {MAX_SPHERES} particles, got {len(r)}")
        _radii_in_range(r, "radii")   # (r and t are float arrays already: no second
        _angles_in_range(t, "contact angles")   # conversion by check_radii's _numbers)
        object.__setattr__(self, "radii", tuple(float(x) for x in r))
        object.__setattr__(self, "contact_angles_deg", tuple(float(x) for x in t))

    @classmethod
    def uniform(cls, n, contact_angle_deg=90.0, radius=1.0):
        """``n`` identical spheres (a whole number from 2 to :data:`MAX_SPHERES`): radius
        ``radius`` (a, default 1) and contact angle ``contact_angle_deg`` (degrees through the
        liquid, in (0, 180), default 90). ValueError (one line) for another ``n``, radius or
        angle."""
        from .ranges import number_in
        n = number_in(n, "number of spheres n", int, 2, True, MAX_SPHERES, True)
        return cls((radius,) * n, (contact_angle_deg,) * n)   # (float(True) had been 1 deg)

    @property
    def n(self):
        """Number of spheres N."""
        return len(self.radii)

    @property
    def a(self):
        """Radii ``a_i`` as an ``(N,)`` float array (units of a), a new array each call."""
        return np.asarray(self.radii)

    @property
    def theta_deg(self):
        """Contact angles ``theta_i`` as an ``(N,)`` float array (degrees, through the liquid)."""
        return np.asarray(self.contact_angles_deg)

    @property
    def identical(self):
        """True when every sphere has the same radius and contact angle."""
        return len(set(self.radii)) == 1 and len(set(self.contact_angles_deg)) == 1


def check_colloids(colloids):
    """TypeError (one line naming what was given) unless ``colloids`` is a :class:`Colloids`
    (a number or list had been an AttributeError deep inside: 'int' object has no attribute
    'n')."""
    if not isinstance(colloids, Colloids):
        raise TypeError(f"colloids: need a Colloids, e.g. Colloids.uniform(9, 90.0), got "
                        f"{type(colloids).__name__}")


def make_topology(n):
    """One chain, one element-less atom ``QC`` in residue ``COL`` per colloid (``n`` from 1
    to :data:`MAX_SPHERES`)."""
    from .ranges import number_in
    # (0 and -1 had given an empty topology; 1e300 filled the memory)
    n = number_in(n, "n (spheres)", int, 1, True, MAX_SPHERES, True)
    top = app.Topology()
    chain = top.addChain("A")
    for _ in range(n):
        res = top.addResidue(RESIDUE, chain)
        top.addAtom(ATOM, None, res)
    return top


def build_system(colloids: Colloids, potential="exp", law="fd", regularization=0.05,
                 repulsion=None):
    """OpenMM ``System`` and ``Topology`` of the colloids, built from the force field XML.

    ``repulsion`` optionally overrides the excluded-volume global parameters
    (``{"eps": ..., "p": ...}``). Returns ``(system, topology)``.
    """
    check_colloids(colloids)
    repulsion = check_repulsion(repulsion or {})
    top = make_topology(colloids.n)
    ff = load_forcefield(potential)
    system = ff.createSystem(top, nonbondedMethod=app.CutoffNonPeriodic,
                             nonbondedCutoff=2.1 * max(colloids.radii), removeCMMotion=False,
                             radii=colloids.a, contact_angles=colloids.theta_deg,
                             capillary_law=law, regularization=regularization)
    if repulsion:
        for f in system.getForces():
            if isinstance(f, mm.CustomNonbondedForce):
                for i in range(f.getNumGlobalParameters()):
                    key = f.getGlobalParameterName(i).replace("_rep", "")
                    if key in repulsion:
                        f.setGlobalParameterDefaultValue(i, float(repulsion[key]))
                configure_repulsion_cutoff(f, colloids.radii)  # a new cut moves the cutoff
    return system, top


def _finite_per_sphere(values, n, name, what, zero=False):
    """``values`` as an ``(n,)`` float array, one value (every sphere's) or ``n``
    (:func:`_per_sphere`); ValueError (one line naming ``name``, the value and the sphere)
    unless each is finite and above 0 (at least 0 with ``zero``)."""
    v = _per_sphere(values, n, name, what)
    bad = np.nonzero(~(np.isfinite(v) & ((v >= 0) if zero else (v > 0))))[0]
    if len(bad):
        raise ValueError(f"{name} must be finite and {'at least' if zero else 'above'} 0, got "
                         f"{v[bad[0]]:g} (sphere {bad[0]})")
    return v


def _generator(rng):
    """``rng`` as a random generator: a ``numpy.random.Generator`` (or a legacy
    ``RandomState``) itself; None (fresh entropy, as ``build(seed=None)``), a seed (an
    integer at least 0), a ``SeedSequence`` or a ``BitGenerator`` through
    ``numpy.random.default_rng``; TypeError (one line) for anything else (None and 0 had
    been an AttributeError: "'NoneType' object has no attribute 'normal'")."""
    import numbers
    if isinstance(rng, (np.random.Generator, np.random.RandomState)):
        return rng
    if isinstance(rng, numbers.Integral) and not isinstance(rng, (bool, np.bool_)):
        if rng < 0:
            raise ValueError(f"rng: a seed must be at least 0, got {rng}")
        return np.random.default_rng(int(rng))
    if rng is None or isinstance(rng, (np.random.SeedSequence, np.random.BitGenerator)):
        return np.random.default_rng(rng)
    raise TypeError(f"rng: need a numpy.random.Generator, a seed (an integer at least 0) or "
                    f"None, got {type(rng).__name__}: {shown_value(rng)}")


def random_start(colloids: Colloids, d, psi, rng=None, max_tries=None, crowded_by=None):
    """Random non-overlapping directions, particle i at distance ``d[i]`` from the origin.

    Random sequential addition of the circles of influence (half-angles ``psi``, radians):
    candidate directions ``v`` are drawn uniformly on the unit sphere (``rng.normal(size=3)``,
    normalised) and particle ``i`` is accepted when its angle to every placed ``j`` is at
    least ``1.05 (psi_i + psi_j)`` (5 % clearance, so the first relaxation starts force-free).

    Conflicts are searched in a uniform 3-D cell grid of the unit vectors, cell edge
    ``h = 2 sin(min(pi, 2.1 max psi) / 2)`` (the largest forbidden chord), so only the 27
    cells around a candidate are examined: O(N) time and memory for a fixed coverage,
    instead of comparing each candidate with all placed particles. The candidates and the
    acceptance test are those of the plain rejection loop, so a seed gives the same start as
    before. ``d`` (a) and ``psi``: one value for every sphere or N of them, finite, ``d``
    above 0 and ``psi`` at least 0. ``rng``: a ``numpy.random.Generator``, or a seed or None
    (fresh entropy) for ``numpy.random.default_rng``. ``max_tries`` (default
    ``200000 + 100 N``) bounds the candidates drawn; raises ``RuntimeError`` if the droplet
    is too crowded, or, where ``crowded_by`` names the input that made it so
    (``"settings.start_coverage 0.6"``), ValueError (one line) naming it. Bad input is a
    one-line TypeError or ValueError naming it (a NaN psi had placed overlapping spheres).
    """
    from .ranges import number_in
    check_colloids(colloids)
    n = colloids.n
    d = _finite_per_sphere(d, n, "d", "distance")
    psi = _finite_per_sphere(psi, n, "psi", "angle", zero=True)
    rng = _generator(rng)
    max_tries = (200000 + 100 * n if max_tries is None
                 else number_in(max_tries, "max_tries", int, 0, True))
    h = 2.0 * math.sin(min(math.pi, 2.1 * float(np.max(psi))) / 2.0)
    h = max(h, 1e-6)
    cells: dict = {}
    dirs = np.zeros((n, 3))
    offsets = [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)]
    placed = 0
    tries = 0
    while placed < n:
        tries += 1
        if tries > max_tries:
            if crowded_by is not None:   # (bad input: the caller's, named)
                raise ValueError(f"{crowded_by}: could not place the {n} spheres without "
                                 f"overlap on the start droplet ({max_tries} random tries): "
                                 "the circles cover too much of it; give a smaller coverage")
            raise RuntimeError("could not place the particles without overlap")
        v = rng.normal(size=3)
        v /= np.linalg.norm(v)
        c = tuple(int(x) for x in np.floor(v / h))
        near = [j for o in offsets
                for j in cells.get((c[0] + o[0], c[1] + o[1], c[2] + o[2]), ())]
        if near:
            near = np.asarray(near)
            ang = np.arccos(np.clip(dirs[near] @ v, -1.0, 1.0))
            if np.any(ang < 1.05 * (psi[near] + psi[placed])):
                continue
        dirs[placed] = v
        cells.setdefault(c, []).append(placed)
        placed += 1
    return dirs * d[:, None]
