"""OpenMM forces of the model: excluded volume and the linear capillary law.

Reduced units (MODEL.md): length ``a`` = OpenMM nm, energy ``gamma_D a^2`` = OpenMM kJ/mol,
force ``gamma_D a`` = kJ/mol/nm. OpenMM Python subclasses lose their class inside a System,
so the forces are built by functions and found again by name (``Force.getName()``).
"""
from __future__ import annotations

import math

import numpy as np
import openmm as mm

from .geometry import DropletState

__all__ = [
    "REPULSION_NAME", "CAPILLARY_NAME", "REPULSION_DEFAULTS", "CAPILLARY_LAWS",
    "repulsion_expression", "repulsion_pair", "make_repulsion_force", "make_capillary_force",
    "set_capillary_state", "effective_free_area", "capillary_hessian", "capillary_hessian_parts",
    "find_force", "repulsion_step_fraction",
    "ALL_PAIRS_MAX", "all_pairs_repulsion", "use_all_pairs_repulsion",
]

REPULSION_NAME = "ExcludedVolume"
CAPILLARY_NAME = "Capillary"

#: Default excluded-volume parameters, the same for every N, size and contact angle.
#: ``eps`` (gamma_D a^2), ``p`` (dimensionless steepness), ``cut`` (cutoff in units of d0).
#: The force at exact contact is eps p / d0 = 5 gamma_D a for d0 = 2a; it grows e-fold every
#: 0.01 % of overlap, so contact forces of up to ~1e5 gamma_D a compress a contact by < 0.1 %.
REPULSION_DEFAULTS = {"eps": 0.001, "p": 10000.0, "cut": 1.01}


def check_repulsion(params):
    """``params`` (a dict of :data:`REPULSION_DEFAULTS`' keys) as floats; ValueError (one line)
    for another key or a value that is not a finite number with eps > 0, p > 0 and cut > 1
    (the cutoff lies beyond contact, in units of d0)."""
    from .ranges import number_in
    if not isinstance(params, dict):   # (a string had been an AttributeError: no .items)
        raise ValueError(f"repulsion: need a dict of {', '.join(REPULSION_DEFAULTS)}, got "
                         f"{params!r:.60}")
    out = {}
    for key, value in params.items():
        if key not in REPULSION_DEFAULTS:
            raise ValueError(f"repulsion.{key}: unknown (known: {', '.join(REPULSION_DEFAULTS)})")
        out[key] = number_in(value, f"repulsion.{key}", lo=1.0 if key == "cut" else 0.0)
    return out


#: Beyond this exponent (an overlap of 0.1 % of d0, force ~1e5 gamma_D a, 100 times any contact
#: force of a drying) the exponential is continued by its second-order Taylor polynomial, so a
#: trial step of the minimiser into a deep overlap meets a stiff but finite force instead of
#: exp(250) and an overflow to NaN. The force still grows without bound (1e7 at 1 % overlap).
REPULSION_TAYLOR_EXPONENT = 10.0


def repulsion_expression(form: str) -> str:
    """Pair energy of the excluded-volume force, smooth at the cutoff (shifted force).

    With ``x = r / d0``, ``d0 = radius1 + radius2`` (a), ``c`` the cutoff in units of d0 and
    ``E(z) = exp(z)`` (continued as ``exp(Z) (1 + (z-Z) + (z-Z)^2/2)`` above ``Z``,
    :data:`REPULSION_TAYLOR_EXPONENT`):

    - ``exp``:   ``U = eps [E(p (1 - x)) - exp(p (1 - c)) (1 - p (x - c))]``, i.e.
      ``eps exp(p (1 - r/d0))`` shifted;
    - ``power``: ``U = eps [E(-p ln x) - c^-p + p c^(-p-1) (x - c)]``, i.e. ``eps (d0/r)^p`` shifted;

    for ``x < c`` and 0 beyond; ``U`` and ``dU/dr`` both vanish at ``x = c``, so the minimiser
    converges (a sharp cutoff stalls it, OPENMM_NOTES.md). Global parameters: ``eps_rep``
    (gamma_D a^2), ``p_rep``, ``cut_rep``.

    The exponent ``z`` is floored at its value at the cutoff (``p (1 - c)``, ``-p ln c``).
    Inside the cutoff this changes nothing, and beyond it the ``step`` factor zeroes the pair
    anyway. The CPU platform evaluates the expression for every pair of its neighbour blocks,
    including pairs far beyond the cutoff, and without the floor ``exp`` of their exponents
    (~ -1e3 with p = 1e4) underflows through subnormal floats: one evaluation at N = 1000
    cost 2.5 times as much (benchmarks/README.md, "Session 30").
    """
    if form == "exp":
        z = "max(p_rep*(1-x), p_rep*(1-cut_rep))"
        shift = "exp(p_rep*(1-cut_rep))*(1 - p_rep*(x-cut_rep))"
    elif form == "power":
        z = "max(-p_rep*log(x), -p_rep*log(cut_rep))"
        shift = "cut_rep^(-p_rep) - p_rep*cut_rep^(-p_rep-1)*(x-cut_rep)"
    else:
        raise ValueError(f"unknown repulsion form {form!r} (expected 'exp' or 'power')")
    Z = repr(REPULSION_TAYLOR_EXPONENT)
    return (f"step(cut_rep - x)*eps_rep*(exp(zm)*(1 + dz + 0.5*dz*dz) - ({shift})); "
            f"dz = z - zm; zm = min(z, {Z}); z = {z}; x = r/(radius1 + radius2)")


def repulsion_pair(x, form="exp", eps=None, p=None, cut=None, hessian=False):
    """The pair energy of :func:`repulsion_expression` and its derivatives, in NumPy.

    ``x = r / d0`` (array, pairs with ``x < cut``; the caller selects them). With ``z(x)`` =
    ``p (1 - x)`` (``exp``) or ``-p ln x`` (``power``), ``E(z)`` the Taylor-continued
    exponential (``E' = exp(zm) (1 + z - zm)``, ``E'' = exp(zm)``) and ``s(x)`` the linear
    shift: ``U = eps [E(z) - s(x)]`` (gamma_D a^2), ``dU/dx = eps [E'(z) z' - s']``,
    ``d2U/dx2 = eps [E''(z) z'^2 + E'(z) z'']`` (``z' = -p``, ``z'' = 0`` for ``exp``;
    ``-p / x``, ``p / x^2`` for ``power``). Derivatives in r: divide by ``d0`` and ``d0^2``.
    Returns ``(U, dU/dx)``, and ``d2U/dx2`` too when ``hessian``.
    """
    eps = REPULSION_DEFAULTS["eps"] if eps is None else float(eps)
    p = REPULSION_DEFAULTS["p"] if p is None else float(p)
    c = REPULSION_DEFAULTS["cut"] if cut is None else float(cut)
    x = np.asarray(x, dtype=float)
    if form == "exp":
        z, dz1, dz2 = p * (1.0 - x), -p, 0.0
        s, ds = math.exp(p * (1.0 - c)) * (1.0 - p * (x - c)), -p * math.exp(p * (1.0 - c))
    elif form == "power":
        z, dz1, dz2 = -p * np.log(x), -p / x, p / (x * x)
        s, ds = c ** (-p) - p * c ** (-p - 1.0) * (x - c), -p * c ** (-p - 1.0)
    else:
        raise ValueError(f"unknown repulsion form {form!r} (expected 'exp' or 'power')")
    zm = np.minimum(z, REPULSION_TAYLOR_EXPONENT)
    dz = z - zm
    ez = np.exp(zm)
    energy = eps * (ez * (1.0 + dz + 0.5 * dz * dz) - s)
    d1 = eps * (ez * (1.0 + dz) * dz1 - ds)
    if not hessian:
        return energy, d1
    return energy, d1, eps * (ez * dz1 * dz1 + ez * (1.0 + dz) * dz2)


def repulsion_step_fraction(pos, step, radii, p, z_max=5.0, form="exp"):
    """Largest fraction ``alpha`` in (0, 1] of the centre move ``step`` (N, 3; a) from ``pos``
    (N, 3; a) after which no pair of the excluded volume has its exponent ``z`` (``p (1 -
    r/d0)`` for ``exp``, ``-p ln(r/d0)`` for ``power``) above ``max(z_max, z now)``: no pair
    is pushed deeper than the overlap where ``z = z_max`` (force ``~e^z_max eps p / d0``: for
    ``z_max`` = 5, 148 times the wall's force at contact), and a pair already deeper is not
    pushed further in. Exact: the smallest positive root of ``|r_ij + alpha s_ij|^2 =
    r_min^2`` over the pairs that the move can bring that close (cKDTree above a few dozen
    spheres, so O(N)).

    A Newton step models the wall by its Hessian at ``pos``, valid over a move of ~d0 / p
    only; an exponential wall crossed in one step gives energies of ``exp(p x)`` (an overflow
    at p = 1e4 and an overlap of 7 % of d0). Used by the Surface Evolver engine's reduced
    scheme and by :mod:`omm_colloid.newton`."""
    from .packing import _candidate_pairs
    pos, step = np.asarray(pos, float), np.asarray(step, float)
    a = np.broadcast_to(np.asarray(radii, float), (len(pos),))
    reach = 2.0 * float(a.max()) + 2.0 * float(np.sqrt(np.max(np.einsum("ij,ij->i", step, step))))
    pairs = _candidate_pairs(pos, reach)
    if len(pairs) == 0:
        return 1.0
    i, j = pairs[:, 0], pairs[:, 1]
    d, s = pos[i] - pos[j], step[i] - step[j]
    r2 = np.einsum("ij,ij->i", d, d)
    d0 = a[i] + a[j]
    x_min = 1.0 - z_max / p if form == "exp" else math.exp(-z_max / p)
    r_min = np.minimum(d0 * x_min, np.sqrt(r2))
    # |d + alpha s|^2 - r_min^2 = A alpha^2 + 2 B alpha + C, C >= 0; a root in (0, 1] only
    # when the pair approaches (B < 0)
    A, B, C = np.einsum("ij,ij->i", s, s), np.einsum("ij,ij->i", d, s), r2 - r_min ** 2
    disc = B * B - A * C
    hit = (B < 0) & (disc >= 0) & (A > 0)
    if not np.any(hit):
        return 1.0
    roots = (-B[hit] - np.sqrt(disc[hit])) / A[hit]
    return float(min(1.0, max(0.0, roots.min())))


def make_repulsion_force(radii, form="exp", eps=None, p=None, cut=None):
    """Excluded volume between sphere centres as a ``CustomNonbondedForce``.

    Energy per pair: :func:`repulsion_expression`. Per-particle parameter ``radius`` (a).
    Cutoff ``cut * max(d0)`` with a neighbour list (CutoffNonPeriodic); the step in the
    expression applies the per-pair cutoff ``cut * d0`` for unequal spheres.
    The same force is declared in ``forcefields/colloids.xml`` for ``ForceField.createSystem``.

    Parameters
    ----------
    radii : (N,) array_like
        Sphere radii (a); per-particle parameter ``radius``.
    form : {"exp", "power"}
        ``eps exp(p (1 - r/d0))`` or ``eps (d0/r)^p``, both shifted to vanish at ``cut d0``.
    eps : float, optional
        Prefactor (gamma_D a^2), global parameter ``eps_rep``; default 0.001.
    p : float, optional
        Steepness (dimensionless), global parameter ``p_rep``; default 10000.
    cut : float, optional
        Cutoff in units of d0, global parameter ``cut_rep``; default 1.01.

    Returns
    -------
    openmm.CustomNonbondedForce
        Named ``"ExcludedVolume"`` (:data:`REPULSION_NAME`).
    """
    from .system import check_radii
    # (a radius of -1 or NaN had made a force of no meaning, a 2-D array a NumPy TypeError)
    radii = check_radii(radii, name="radii")
    if radii.ndim != 1 or len(radii) == 0:
        raise ValueError(f"radii: need one radius per sphere, a list, got shape {radii.shape}")
    given = check_repulsion({k: v for k, v in (("eps", eps), ("p", p), ("cut", cut))
                             if v is not None})
    eps, p, cut = ({**REPULSION_DEFAULTS, **given}[k] for k in ("eps", "p", "cut"))
    f = mm.CustomNonbondedForce(repulsion_expression(form))
    f.addGlobalParameter("eps_rep", eps)
    f.addGlobalParameter("p_rep", p)
    f.addGlobalParameter("cut_rep", cut)
    f.addPerParticleParameter("radius")
    for a in radii.tolist():
        f.addParticle([a])
    configure_repulsion_cutoff(f, radii)
    f.setName(REPULSION_NAME)
    return f


def configure_repulsion_cutoff(force, radii):
    """Set the neighbour-list cutoff of an excluded-volume force to ``cut * 2 max(a)``."""
    cut = REPULSION_DEFAULTS["cut"]
    for i in range(force.getNumGlobalParameters()):
        if force.getGlobalParameterName(i) == "cut_rep":
            cut = force.getGlobalParameterDefaultValue(i)
    force.setNonbondedMethod(mm.CustomNonbondedForce.CutoffNonPeriodic)
    force.setCutoffDistance(cut * 2.0 * float(np.max(radii)) * 1.0001)
    force.setUseSwitchingFunction(False)
    force.setUseLongRangeCorrection(False)


#: Largest N for which the Reference platform evaluates the excluded volume over all pairs
#: (:func:`all_pairs_repulsion`) instead of the neighbour-listed ``CustomNonbondedForce``, whose
#: fixed cost per call dominates at small N. Measured per evaluation at the critical volume
#: (``benchmarks/bench_small.py --pairs``, session 32): all pairs / neighbour list = 0.04 /
#: 0.48 / 0.88 / 1.2 / 1.5 / 2.1 at N = 9 / 60 / 100 / 120 / 150 / 200, so the two cost the same
#: near N = 110 (an earlier run of that benchmark, at a random start only, had put it near 200;
#: today's random-start column does not reproduce that). Dryings to 6 steps past
#: V_c took 1.4-2.0 times less with the neighbour list at N = 150 and 200
#: (``benchmarks/bench_all_pairs.py``).
ALL_PAIRS_MAX = 110


def all_pairs_repulsion(nonbonded):
    """The excluded-volume force of ``nonbonded`` as a ``CustomBondForce`` over all N(N-1)/2 pairs.

    Same energy expression (:func:`repulsion_expression`), same global parameters (their
    current default values) and the per-particle radii as per-bond parameters ``radius1``,
    ``radius2``; the ``step(cut_rep - x)`` factor of the expression is the cutoff, so no
    neighbour list is needed. The energy is identical pair by pair; only the cost differs
    (:data:`ALL_PAIRS_MAX`). O(N^2) pairs: for small N only.

    Parameters
    ----------
    nonbonded : openmm.CustomNonbondedForce
        The excluded-volume force (:func:`make_repulsion_force` or the force field's).

    Returns
    -------
    openmm.CustomBondForce
        Named ``"ExcludedVolume"``, in the same force group.
    """
    bond = mm.CustomBondForce(nonbonded.getEnergyFunction())
    for i in range(nonbonded.getNumGlobalParameters()):
        bond.addGlobalParameter(nonbonded.getGlobalParameterName(i),
                                nonbonded.getGlobalParameterDefaultValue(i))
    bond.addPerBondParameter("radius1")
    bond.addPerBondParameter("radius2")
    radii = [nonbonded.getParticleParameters(i)[0] for i in range(nonbonded.getNumParticles())]
    for i, ai in enumerate(radii):
        for j in range(i + 1, len(radii)):
            bond.addBond(i, j, [ai, radii[j]])
    bond.setName(REPULSION_NAME)
    bond.setForceGroup(nonbonded.getForceGroup())
    return bond


def use_all_pairs_repulsion(system):
    """Replace the excluded-volume force of ``system`` by :func:`all_pairs_repulsion` (in place)."""
    idx, nb = find_force(system, REPULSION_NAME)
    bond = all_pairs_repulsion(nb)
    system.removeForce(idx)
    system.addForce(bond)
    return bond


#: The two linear capillary laws. Both give ``F_i = -k_i (u_i + c sum_j u_j)`` for identical
#: particles, but with different collective coefficients; see make_capillary_force.
CAPILLARY_LAWS = ("fd", "volume")


def make_capillary_force(n, law="fd"):
    """Capillary pull toward the droplet surface: the linear law of the paper's eq. (fd).

    Let ``u_i = |r_i| - d_i(R0)`` (a) be the radial displacement of particle i from its place on
    the undeformed droplet of radius ``R0``, ``k_i = 2 pi gamma_D cos(beta_i)`` (gamma_D),
    ``A_i`` its cap area and ``D`` the free area (a^2), all from :mod:`omm_colloid.geometry`.

    ``law="fd"`` (default): the energy whose gradient is exactly eq. (fd) for identical spheres,

        ``U = sum_i k_i u_i^2 / 2 + W^2 / (2 D)``,  ``W = sum_i w_i u_i``,
        ``w_i = sqrt(k_i A_i cos(beta_i))``,

    so ``F_i = -k (u_i + c sum_j u_j)`` with ``c = A cos(beta) / D`` (paper eq. fd). For unequal
    spheres eq. (fd)'s force field ``-k_i (u_i + cos(beta_i) S / D)`` is not a gradient; this
    symmetric form is the conservative law that reduces to it.

    ``law="volume"``: MODEL.md's energy ``U = sum_i k_i/2 (u_i - cos(beta_i) dR)^2`` with the
    volume-conserving shift ``dR = -S/D``, ``S = sum_i A_i u_i``; in collective variables
    ``U = P + Q S / D + K S^2 / (2 D^2)``, ``P = sum k_i u_i^2/2``, ``Q = sum k_i cos(beta_i) u_i``,
    ``K = sum k_i cos(beta_i)^2``. Its gradient for identical spheres is
    ``-k (u_i + (2c + N c^2) sum_j u_j)``, not eq. (fd): the dependence of dR on the positions
    adds the pressure terms. MODEL.md says this form "reduces exactly to eq. fd"; it does not.

    Implemented as a ``CustomCVForce`` over ``CustomExternalForce`` collective variables with
    per-particle parameters ``dd`` (d_i, a) and the weights (``kk``, ``ww``, ``qq``, ``aa``), set
    by :func:`set_capillary_state`. Global parameters: ``Dfree`` (the regularised free area D,
    a^2) and ``Kcoll`` (K, gamma_D; law "volume" only).

    Parameters
    ----------
    n : int
        Number of spheres: particles ``0 .. n-1`` of the System.
    law : {"fd", "volume"}
        Which energy (above).

    Returns
    -------
    openmm.CustomCVForce
        Named ``"Capillary"`` (:data:`CAPILLARY_NAME`); its coefficients are meaningless until
        :func:`set_capillary_state` loads a droplet state into the Context.
    """
    from .ranges import number_in
    from .system import MAX_SPHERES
    # (0 and -1 had made an empty force; 1e300 filled the memory)
    n = number_in(n, "n (spheres)", int, 1, True, MAX_SPHERES, True)
    if law not in CAPILLARY_LAWS:
        raise ValueError(f"unknown capillary law {law!r} (expected one of {CAPILLARY_LAWS})")

    def cv(weight):
        e = mm.CustomExternalForce(f"{weight}*(sqrt(x*x + y*y + z*z) - dd)" if weight != "kk"
                                   else "0.5*kk*(sqrt(x*x + y*y + z*z) - dd)^2")
        e.addPerParticleParameter("dd")
        e.addPerParticleParameter(weight)
        for i in range(n):
            e.addParticle(i, [1.0, 0.0])
        return e

    if law == "fd":
        f = mm.CustomCVForce("P + W*W/(2*Dfree)")
        f.addCollectiveVariable("P", cv("kk"))
        f.addCollectiveVariable("W", cv("ww"))
    else:
        f = mm.CustomCVForce("P + Q*S/Dfree + Kcoll*S*S/(2*Dfree*Dfree)")
        f.addCollectiveVariable("P", cv("kk"))
        f.addCollectiveVariable("Q", cv("qq"))
        f.addCollectiveVariable("S", cv("aa"))
        f.addGlobalParameter("Kcoll", 0.0)
    f.addGlobalParameter("Dfree", 1.0)
    f.setName(CAPILLARY_NAME)
    return f


def effective_free_area(state: DropletState, regularization: float) -> float:
    """Regularised free area ``D_eff = max(D, delta 4 pi R0^2)`` (a^2).

    D -> 0 (and below: the spherical-state caps overlap) as the cluster compacts, where the
    collective coefficient ``c = A cos(beta) / D`` diverges. The floor ``delta`` is the
    model's one regularisation parameter (documented, measured in the README).
    """
    return max(state.free_area, regularization * 4.0 * math.pi * state.R ** 2)


def capillary_weights(state: DropletState):
    """Per-particle coefficients of both laws at a droplet state, clamped where cos(beta) < 0.

    Returns ``k, w, q, A, K`` with ``k_i = 2 pi cos(beta_i)``, ``w_i = sqrt(k_i A_i cos(beta_i))``,
    ``q_i = k_i cos(beta_i)``, ``A_i`` and law "volume"'s ``K = sum_i k_i cos(beta_i)^2``
    (gamma_D, a float). Where ``cos(beta_i) <= 0`` (strongly wetting spheres on a
    tiny droplet) the linear law means nothing; ``k_i``, ``w_i`` and ``q_i`` are set to 0
    there (law "fd": no force on the sphere), while ``A_i`` is kept (law "volume": the
    sphere's move still changes the droplet through ``S``), and the protocol ends the drying
    before it happens (``settings.min_cos_beta``, see protocol).
    """
    cb = np.clip(state.cos_beta, 0.0, None)
    k = 2.0 * np.pi * cb
    q = k * cb
    return k, np.sqrt(k * state.area * cb), q, state.area, float(np.sum(q * cb))


def capillary_hessian_parts(state: DropletState, law="fd", regularization=0.0):
    """The law's Hessian in the radial displacements ``u_i`` as ``diag(k) + L C L^T``.

    Returns ``k`` (N,), ``L`` (N, m) and ``C`` (m, m) (gamma_D): ``L = w``, ``C = 1/D`` for
    ``"fd"``; ``L = [q, A]``, ``C = [[0, 1/D], [1/D, K/D^2]]`` for ``"volume"``
    (:func:`make_capillary_force`; D the regularised free area). The collective part has
    rank 1 or 2, which the Newton relaxation (:mod:`omm_colloid.newton`) keeps apart."""
    if law not in CAPILLARY_LAWS:
        raise ValueError(f"unknown capillary law {law!r} (expected one of {CAPILLARY_LAWS})")
    k, w, q, A, K = capillary_weights(state)
    D = effective_free_area(state, regularization)
    if law == "fd":
        return k, w[:, None], np.array([[1.0 / D]])
    return k, np.stack([q, A], axis=1), np.array([[0.0, 1.0 / D], [1.0 / D, K / D ** 2]])


def capillary_hessian(state: DropletState, law="fd", regularization=0.0):
    """Second derivatives (gamma_D, (N, N)) of the law's energy (:func:`make_capillary_force`)
    in the radial displacements ``u_i``: ``diag(k) + w w^T / D`` (``"fd"``) or
    ``diag(k) + (q A^T + A q^T) / D + K A A^T / D^2`` (``"volume"``), D the regularised free
    area (:func:`capillary_hessian_parts`). Beside :func:`omm_colloid.geometry.spherical_hessian`,
    the exact expansion of the surface energy that both approximate (README, the laws'
    "Against the exact expansion")."""
    k, L, C = capillary_hessian_parts(state, law, regularization)
    return np.diag(k) + L @ C @ L.T


def set_capillary_state(context, force, state: DropletState, regularization: float,
                        store=False):
    """Load the coefficients of droplet radius ``state.R`` into ``force`` inside ``context``.

    The per-sphere coefficients go into the force's inner Context and ``Dfree`` (``Kcoll``)
    into ``context``'s parameters, so ``force`` itself keeps the placeholders of
    :func:`make_capillary_force` unless ``store``: then they are written into ``force`` too
    (its collective variables' particle parameters and its global parameters' default
    values), so that ``XmlSerializer.serialize(system)``, a new Context of the System and
    ``context.reinitialize()`` carry this droplet state (:func:`omm_colloid.set_droplet_radius`
    stores; the drying protocol, which never serializes, does not: one more SWIG call per
    sphere and collective variable).

    A ``force`` that is no CustomCVForce or a ``state`` that is no DropletState is a TypeError,
    a ``regularization`` outside ``[0, 1)`` (NaN, -1: the forces of no droplet; 0: no
    floor) or a ``store`` that is not True or False (``"no"`` had stored) a ValueError, each
    in one line.

    Parameters
    ----------
    context : openmm.Context
        A Context of the System holding ``force``.
    force : openmm.CustomCVForce
        The capillary force (:func:`make_capillary_force`).
    state : DropletState
        Droplet state at the radius ``R0`` of the current volume.
    regularization : float
        Floor ``delta`` of the free area (:func:`effective_free_area`).
    store : bool
        Write the state into ``force`` (its System) as well (above).
    """
    from .ranges import flag, number_in
    if not isinstance(force, mm.CustomCVForce):   # (they had been AttributeErrors deep in)
        raise TypeError(f"force: need the capillary CustomCVForce (make_capillary_force), got "
                        f"{type(force).__name__}")
    if not isinstance(state, DropletState):
        raise TypeError(f"state: need a DropletState, got {type(state).__name__}")
    regularization = number_in(regularization, "regularization", float, 0.0, True, 1.0)
    store = flag(store, "store")
    k, w, q, A, K = capillary_weights(state)
    inner = force.getInnerContext(context)
    inner_system = inner.getSystem()
    names = [force.getCollectiveVariableName(i) for i in range(force.getNumCollectiveVariables())]
    weights = {"P": k, "W": w, "Q": q, "S": A}
    d = state.d.tolist()
    for idx, name in enumerate(names):
        cvf = inner_system.getForce(idx)
        # one SWIG call per particle is the floor (~3 us each: ~60 ms per droplet state at
        # N = 1e4 for law fd, a few % of a volume step there); plain floats from tolist()
        # and a bound method save the rest of the Python overhead (~30 %)
        params = list(zip(d, weights[name].tolist()))
        for target in (cvf, force.getCollectiveVariable(idx)) if store else (cvf,):
            setp = target.setParticleParameters
            for i, p in enumerate(params):
                setp(i, i, p)
        cvf.updateParametersInContext(inner)
    D = effective_free_area(state, regularization)
    context.setParameter("Dfree", D)
    if "Q" in names:
        context.setParameter("Kcoll", K)
    if store:
        values = {"Dfree": D, "Kcoll": K}
        for i in range(force.getNumGlobalParameters()):
            name = force.getGlobalParameterName(i)
            if name in values:
                force.setGlobalParameterDefaultValue(i, values[name])


def find_force(system, name):
    """The force of ``system`` named ``name`` (and its index)."""
    for i, f in enumerate(system.getForces()):
        if f.getName() == name:
            return i, f
    raise KeyError(f"no force named {name!r} in the system")
