r"""The public Python API: build the model's OpenMM System, or add its forces to your own.

Everything here is a thin layer over the modules that do the work
(:mod:`omm_colloid.geometry`, :mod:`omm_colloid.forces`, :mod:`omm_colloid.system`,
:mod:`omm_colloid.protocol`); the command line (``omm-colloid``) is a layer over the same calls.

Units (reduced): length :math:`a` (the radius of a reference sphere) = OpenMM nm; energy
:math:`\gamma_D a^2` = OpenMM kJ/mol; force :math:`\gamma_D a` = kJ/mol/nm; volume :math:`a^3`.

Three ways in, from the most to the least automatic:

- :func:`omm_colloid.dry` runs the whole drying protocol and returns a
  :class:`~omm_colloid.protocol.DryingResult`;
- :func:`build` returns a ready :class:`BuiltSystem` (System, Topology, start positions and the
  droplet state of the start), to drive with your own loop;
- :func:`add_colloid_forces` adds the excluded-volume and capillary forces to a
  :class:`openmm.System` you made yourself; :func:`set_droplet_radius` or
  :func:`set_droplet_volume` then load the droplet into a Context, and :func:`relax` minimises
  to the protocol's force tolerance.

Examples
--------
>>> import openmm
>>> from omm_colloid import Colloids, add_colloid_forces, set_droplet_radius, relax
>>> col = Colloids.uniform(4, 90.0)
>>> system = openmm.System()
>>> for _ in range(col.n):
...     _ = system.addParticle(1.0)
>>> repulsion, capillary = add_colloid_forces(system, col)
>>> context = openmm.Context(system, openmm.VerletIntegrator(1e-3),
...                          openmm.Platform.getPlatformByName("Reference"))
>>> state = set_droplet_radius(context, capillary, col, 3.0)
>>> round(float(state.d[0]), 6)   # centre distance sqrt(R^2 + a^2) at 90 degrees
3.162278
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import openmm as mm
from openmm import unit

from .forces import (CAPILLARY_NAME, REPULSION_NAME, check_repulsion, find_force,
                     make_capillary_force,
                     make_repulsion_force, set_capillary_state)
from .geometry import MAX_DROPLET_RADIUS, DropletState, radius_for_coverage, radius_from_volume
from .packing import second_moment
from .protocol import check_setting
from .ranges import number_in, shown_value
from .system import Colloids, build_system, check_colloids, make_topology, random_start

__all__ = ["BuiltSystem", "build", "add_colloid_forces", "set_droplet_radius",
           "set_droplet_volume", "relax", "max_force", "SecondMomentReporter",
           "report", "make_topology", "START_COVERAGE"]

#: Fraction of the droplet covered by the circles of influence at the start of a drying
#: (the default ``DryingSettings.start_coverage``).
START_COVERAGE = 0.3


def _check_type(value, kind, name, example):
    """TypeError (one line naming ``name`` and what it got) unless ``value`` is a ``kind``
    (a list of radii for the colloids, or None for the Context, had been an AttributeError or
    a many-line SWIG TypeError deep in)."""
    if not isinstance(value, kind):
        raise TypeError(f"{name}: need {example}, got {type(value).__name__}")


def _context_of(target, name="context"):
    """The ``openmm.Context`` of ``target`` (a Context, or a Simulation's); TypeError (one
    line) for anything else."""
    context = getattr(target, "context", target)
    _check_type(context, mm.Context, name, "an openmm.Context or an openmm.app.Simulation")
    return context


@dataclass
class BuiltSystem:
    """An OpenMM model of colloids on a droplet, as returned by :func:`build`.

    Attributes
    ----------
    system : openmm.System
        One particle per sphere, with the excluded-volume force (name ``"ExcludedVolume"``)
        and the capillary force (name ``"Capillary"``).
    topology : openmm.app.Topology
        One element-less atom ``QC`` in residue ``COL`` per sphere.
    positions : openmm.unit.Quantity
        ``(N, 3)`` start positions in nm (= units of a): the same random start as
        :func:`omm_colloid.dry` with the same seed.
    droplet : omm_colloid.geometry.DropletState
        The droplet at the start (radius ``droplet.R`` in a).
    colloids : omm_colloid.system.Colloids
    regularization : float
        Floor :math:`\\delta` of the free area (fraction of :math:`4\\pi R_0^2`).
    """

    system: mm.System
    topology: object
    positions: unit.Quantity
    droplet: DropletState
    colloids: Colloids
    regularization: float

    @property
    def xyz(self):
        """Start positions as a plain ``(N, 3)`` NumPy array (units of a)."""
        return np.asarray(self.positions.value_in_unit(unit.nanometer))

    @property
    def capillary_force(self):
        """The capillary ``CustomCVForce`` of :attr:`system`."""
        return find_force(self.system, CAPILLARY_NAME)[1]

    @property
    def repulsion_force(self):
        """The excluded-volume ``CustomNonbondedForce`` of :attr:`system`."""
        return find_force(self.system, REPULSION_NAME)[1]


def build(colloids: Colloids, potential="exp", law="fd", regularization=0.05, seed=0,
          start_coverage=START_COVERAGE, repulsion=None) -> BuiltSystem:
    """Build the OpenMM System, Topology and start positions of a drying run.

    The System is made by ``ForceField("colloids.xml").createSystem`` exactly as in
    :func:`omm_colloid.dry`; the start is the droplet radius at which the circles of influence
    cover ``start_coverage`` of the sphere, with the spheres at random non-overlapping places
    on the undeformed interface (:func:`omm_colloid.system.random_start` with
    ``numpy.random.default_rng(seed)``), so ``build(c, seed=s).positions`` is the first frame
    of ``dry(c, DryingSettings(seed=s))``.

    Parameters
    ----------
    colloids : Colloids
        Radii (a) and contact angles (degrees, through the liquid).
    potential : {"exp", "power"}
        Excluded-volume form, see :func:`add_colloid_forces`.
    law : {"fd", "volume"}
        Capillary law, see :func:`add_colloid_forces`.
    regularization : float
        Floor :math:`\\delta` of the free area, :math:`D \\ge \\delta\\, 4\\pi R_0^2`.
    seed : int
        Seed of the random start.
    start_coverage : float
        Fraction of the sphere covered by the circles of influence at the start.
    repulsion : dict, optional
        Overrides of the excluded-volume parameters ``eps``, ``p``, ``cut``.

    Returns
    -------
    BuiltSystem
        The capillary coefficients are not in a Context yet: after creating one, call
        :func:`set_droplet_radius` (e.g. with ``built.droplet.R``).
    """
    check_colloids(colloids)
    check_setting("regularization", regularization, "regularization")
    check_setting("start_coverage", start_coverage, "start_coverage")
    if seed is not None:   # None: numpy's fresh entropy
        check_setting("seed", seed, "seed")
    system, topology = build_system(colloids, potential, law, regularization, repulsion)
    a, th = colloids.a, colloids.theta_deg
    state = DropletState(radius_for_coverage(start_coverage, a, th), a, th)
    pos = random_start(colloids, state.d, state.psi, np.random.default_rng(seed),
                       crowded_by=f"start_coverage {float(start_coverage):g}")
    return BuiltSystem(system=system, topology=topology, positions=pos * unit.nanometer,
                       droplet=state, colloids=colloids, regularization=float(regularization))


def add_colloid_forces(system: mm.System, colloids: Colloids, potential="exp", law="fd",
                       repulsion=None, repulsion_group=0, capillary_group=0):
    r"""Add the model's two forces to a System you made; the colloids are its particles 0..N-1.

    **Excluded volume** (``CustomNonbondedForce``, name ``"ExcludedVolume"``), per pair with
    :math:`d_0 = a_i + a_j`, :math:`x = r/d_0`:

    .. math::

        U_R = \epsilon\, e^{p(1 - r/d_0)} \quad (\texttt{"exp"}), \qquad
        U_R = \epsilon\, (d_0/r)^{p} \quad (\texttt{"power"}),

    shifted so that energy and force vanish at :math:`x = c`, and zero beyond
    (:func:`omm_colloid.forces.repulsion_expression`). Parameters: :math:`\epsilon` = global
    ``eps_rep`` = 0.001 :math:`\gamma_D a^2`; :math:`p` = ``p_rep`` = 10000 (dimensionless);
    :math:`c` = ``cut_rep`` = 1.01 (units of :math:`d_0`); per-particle ``radius`` (a). The force
    at contact is :math:`\epsilon p / d_0` = 5 :math:`\gamma_D a` for :math:`d_0 = 2a`.

    **Capillary force** (``CustomCVForce``, name ``"Capillary"``), with
    :math:`u_i = |\mathbf r_i| - d_i(R_0)` the radial displacement (a) of sphere i from the
    undeformed droplet of radius :math:`R_0`, :math:`k_i = 2\pi\gamma_D\cos\beta_i`
    (:math:`\gamma_D`), :math:`A_i` the cap area and :math:`D` the regularised free area
    (:math:`a^2`):

    .. math::

        U_{fd} = \sum_i \frac{k_i u_i^2}{2} + \frac{W^2}{2D}, \qquad
        W = \sum_i w_i u_i, \qquad w_i = \sqrt{k_i A_i \cos\beta_i}

    (``law="fd"``: for identical spheres its force is the paper's eq. (fd),
    :math:`F_i = -k\,(u_i + \frac{A\cos\beta}{D}\sum_j u_j)`), or MODEL.md's

    .. math::

        U_{vol} = \sum_i \frac{k_i}{2}\,(u_i - \cos\beta_i\,\delta R)^2, \qquad
        \delta R = -\frac{\sum_j A_j u_j}{D}

    (``law="volume"``; *not* eq. (fd), see :doc:`/physics`). Context parameters: ``Dfree``
    (:math:`D`, :math:`a^2`) and, for ``"volume"``, ``Kcoll``
    (:math:`\sum_i k_i\cos^2\beta_i`); per-particle ``dd`` (:math:`d_i`, a) and weights, all
    loaded by :func:`set_droplet_radius`. Until then the force is not meaningful.

    Parameters
    ----------
    system : openmm.System
        Must hold exactly ``colloids.n`` particles (the spheres, in order), non-periodic.
    colloids : Colloids
    potential : {"exp", "power"}
        Excluded-volume form.
    law : {"fd", "volume"}
        Capillary law.
    repulsion : dict, optional
        Overrides of ``eps``, ``p``, ``cut`` (defaults :data:`omm_colloid.forces.REPULSION_DEFAULTS`).
    repulsion_group, capillary_group : int
        Force groups of the two forces (OpenMM's 0..31).

    Returns
    -------
    repulsion_force : openmm.CustomNonbondedForce
    capillary_force : openmm.CustomCVForce
        Keep it: :func:`set_droplet_radius` needs it.

    Raises
    ------
    ValueError
        If the System does not have ``colloids.n`` particles, or a force group is not an
        integer 0..31.
    TypeError
        If ``system`` is not an ``openmm.System`` or ``colloids`` not a :class:`Colloids`.
    """
    _check_type(system, mm.System, "system", "an openmm.System")
    check_colloids(colloids)
    if system.getNumParticles() != colloids.n:
        raise ValueError(f"the System has {system.getNumParticles()} particles; the colloids are "
                         f"{colloids.n} (they must be all its particles, in order)")
    # OpenMM's force groups are 0..31 (32 had been an OpenMMException, 1.5 taken as 1)
    repulsion_group = number_in(repulsion_group, "repulsion_group", int, 0, True, 31, True)
    capillary_group = number_in(capillary_group, "capillary_group", int, 0, True, 31, True)
    rep = check_repulsion(repulsion or {})
    repulsion_force = make_repulsion_force(colloids.a, potential, rep.get("eps"), rep.get("p"),
                                           rep.get("cut"))
    repulsion_force.setForceGroup(repulsion_group)
    capillary_force = make_capillary_force(colloids.n, law)
    capillary_force.setForceGroup(capillary_group)
    system.addForce(repulsion_force)
    system.addForce(capillary_force)
    return repulsion_force, capillary_force


def _system_regularization(capillary_force, default=0.05) -> float:
    """The floor :math:`\\delta` the System of ``capillary_force`` was made with: its global
    parameter ``delta_reg`` (:func:`build`, the force field's ``createSystem``), else
    ``default`` (:func:`add_colloid_forces`, which records none)."""
    for i in range(capillary_force.getNumGlobalParameters()):
        if capillary_force.getGlobalParameterName(i) == "delta_reg":
            return capillary_force.getGlobalParameterDefaultValue(i)
    return default


def set_droplet_radius(context: mm.Context, capillary_force, colloids: Colloids, R,
                       regularization=None) -> DropletState:
    """Load the droplet of radius ``R`` (a) into the capillary force of a Context.

    Computes the :class:`~omm_colloid.geometry.DropletState` at ``R`` and writes its
    coefficients (:math:`d_i`, :math:`k_i`, the weights, the regularised free area
    :math:`\\max(D, \\delta 4\\pi R^2)`) into ``context``
    (:func:`omm_colloid.forces.set_capillary_state`), and into ``capillary_force`` itself, so
    that the System carries the droplet state: ``XmlSerializer.serialize(system)`` and back, a
    new Context of the System or ``context.reinitialize()`` give the same energies.

    A Context's ``getState``/``setState``, ``Simulation.saveState``/``loadState`` and
    ``createCheckpoint``/``loadCheckpoint`` restore ``Dfree`` (a Context parameter) but not the
    per-sphere coefficients, which live in the capillary force's inner Context: after
    restoring a state saved at another droplet radius the two disagree (no error, a force of
    neither droplet). Call this again with the saved state's radius (keep the returned
    :class:`~omm_colloid.geometry.DropletState`) after every restore.

    Parameters
    ----------
    context : openmm.Context
    capillary_force : openmm.CustomCVForce
        The force returned by :func:`add_colloid_forces` (or ``BuiltSystem.capillary_force``).
    colloids : Colloids
    R : float
        Droplet radius (a).
    regularization : float, optional
        Floor :math:`\\delta` of the free area. Default: the one the System was made with
        (:func:`build`'s, the force field's ``createSystem(regularization=...)``, recorded in
        the force as ``delta_reg``), else 0.05 (:func:`add_colloid_forces`' force).

    Returns
    -------
    DropletState
    """
    _check_type(context, mm.Context, "context", "an openmm.Context (a Simulation's .context)")
    check_colloids(colloids)
    if not isinstance(capillary_force, mm.CustomCVForce):
        raise ValueError(f"capillary_force: need the CustomCVForce that add_colloid_forces "
                         f"returns (BuiltSystem.capillary_force), got "
                         f"{type(capillary_force).__name__}")
    R = number_in(R, "droplet radius R (a)", lo=0.0)
    if regularization is None:   # (0.05 had been taken for a System built with another)
        regularization = _system_regularization(capillary_force)
    check_setting("regularization", regularization, "regularization")
    n_force = capillary_force.getCollectiveVariable(0).getNumParticles()
    if n_force != colloids.n:   # (fewer had left the rest without a capillary force)
        raise ValueError(f"colloids: {colloids.n} spheres, but capillary_force acts on "
                         f"{n_force} particles: give the colloids it was made for")
    state = DropletState(R, colloids.a, colloids.theta_deg)
    try:
        set_capillary_state(context, capillary_force, state, regularization, store=True)
    except mm.OpenMMException as e:   # e.g. the force of another System
        raise ValueError(f"capillary_force: not one of this context's forces "
                         f"({str(e).strip().splitlines()[-1]})") from None
    return state


def set_droplet_volume(context: mm.Context, capillary_force, colloids: Colloids, V,
                       regularization=None, previous_radius=None) -> DropletState:
    """Load the droplet of liquid volume ``V`` (a^3) into the capillary force of a Context.

    The radius is the largest root of :math:`V(R) = V` below ``previous_radius``
    (:func:`omm_colloid.geometry.radius_from_volume`): pass the radius of the previous step
    when drying, so that the continued branch is followed as in :func:`omm_colloid.dry`.

    Parameters
    ----------
    context : openmm.Context
    capillary_force : openmm.CustomCVForce
    colloids : Colloids
    V : float
        Liquid volume (a^3).
    regularization : float, optional
        Floor :math:`\\delta` of the free area; default as :func:`set_droplet_radius`.
    previous_radius : float, optional
        Upper bound of the radius (a). Default: a radius whose volume surely exceeds ``V``,
        :math:`(3V/4\\pi + \\sum_i a_i^3)^{1/3}`, times :math:`1 + 10^{-9}` (against rounding).

    Returns
    -------
    DropletState

    Raises
    ------
    ValueError
        If no spherical droplet state has that volume (the liquid is gone), or ``V`` lies
        above the volume at ``previous_radius``.
    """
    try:
        V = number_in(V, "liquid volume V (a^3)", lo=0.0)
    except ValueError as e:
        raise ValueError(f"{e} (at 0 the liquid is gone)") from None
    check_colloids(colloids)
    a, th = colloids.a, colloids.theta_deg
    given_bound = previous_radius is not None
    if given_bound:   # (a string had been "could not convert string to float", unnamed)
        previous_radius = number_in(previous_radius, "previous_radius (a)", lo=0.0,
                                    hi=MAX_DROPLET_RADIUS, hi_in=True)   # (1e300: overflow)
    else:
        # V(R) = 4 pi R^3 / 3 - (the lenses, at most the spheres' volume) exceeds V at this R
        # by at most 4 pi sum a^3 / 3, which rounding loses beside V for small spheres (radius
        # 1e-6 a, V = 10 had been refused, "volume above V(r_hi)"): 1e-9 more keeps it above
        # V, far beyond the rounding of V(R) (~1e-15 of the ball)
        previous_radius = (1.0 + 1e-9) * (3.0 * V / (4.0 * math.pi)
                                          + float(np.sum(a ** 3))) ** (1.0 / 3.0)
    try:
        R = radius_from_volume(float(V), a, th, previous_radius)
    except ValueError as e:   # V above the volume at the bound: the caller's bound, named
        if not given_bound:
            raise
        raise ValueError(f"previous_radius (a): {e} (the radius bounds the droplet from "
                         "above: give the previous step's, or None)") from None
    if R is None:
        raise ValueError(f"no spherical droplet state of volume {V} (the liquid is gone)")
    return set_droplet_radius(context, capillary_force, colloids, R, regularization)


def max_force(context: mm.Context) -> float:
    """Largest force on any particle of the Context (gamma_D a)."""
    f = _context_of(context).getState(getForces=True).getForces(asNumpy=True).value_in_unit(
        unit.kilojoule_per_mole / unit.nanometer)
    return float(np.sqrt(np.max(np.einsum("ij,ij->i", f, f))))


def relax(target, force_tol=1e-4, max_rounds=20, max_iterations=2000) -> float:
    """Minimise with L-BFGS until the largest force is below ``force_tol``, as the protocol does.

    OpenMM's minimiser does not report failure, so the largest force is checked and the
    minimiser called again, up to ``max_rounds`` times, each with tolerance
    ``0.1 force_tol`` and ``max_iterations`` iterations (the settings of
    :class:`~omm_colloid.protocol.DryingSettings`; double precision, i.e. the Reference
    platform, is assumed). It works in the Simulation's own units (nm = a): OpenMM's
    minimiser limits each step to 1 nm, which for spheres far from radius 1 a is not the
    step a drying takes (``omm_colloid.dry`` works in units of the smallest radius, and
    scales ``force_tol`` with it).

    Parameters
    ----------
    target : openmm.app.Simulation or openmm.Context
    force_tol : float
        Largest force allowed (gamma_D a).
    max_rounds, max_iterations : int

    Returns
    -------
    float
        The largest force after the last round (gamma_D a).
    """
    force_tol = check_setting("force_tol", force_tol, "force_tol")
    max_rounds = check_setting("max_relax_rounds", max_rounds, "max_rounds")   # (1.0 had failed
    max_iterations = check_setting("max_iterations", max_iterations, "max_iterations")  # in range)
    context = _context_of(target, "target")
    for _ in range(max_rounds):
        mm.LocalEnergyMinimizer.minimize(context, 0.1 * force_tol, int(max_iterations))
        fmax = max_force(context)
        if not math.isfinite(fmax) or fmax < force_tol:
            break
    return fmax


class SecondMomentReporter:
    """An OpenMM reporter recording the second moment of the colloids.

    :math:`M = \\sum_i |\\mathbf r_i - \\mathbf r_0|^2` (a^2, summed over the spheres,
    :math:`\\mathbf r_0` their centroid), with the potential energy (gamma_D a^2). It follows
    the reporter interface of ``openmm.app.Simulation`` (``describeNextReport``/``report``),
    so it reports every ``reportInterval`` MD steps; a drying loop made of minimisations,
    where no step is taken, calls :func:`report` after each one.

    Parameters
    ----------
    reportInterval : int
        MD steps between reports (when the Simulation is stepped).
    file : file-like, optional
        If given, one line ``volume second_moment energy`` is written per report.

    Attributes
    ----------
    second_moment, energy, volume : list of float
        One entry per report; ``volume`` is :attr:`current_volume` at the time of the report
        (set it from the drying loop; NaN when unknown).
    current_volume : float
    """

    def __init__(self, reportInterval=1, file=None):
        # (0 had failed in describeNextReport: ZeroDivisionError; -2 gave negative steps)
        self._interval = number_in(reportInterval, "reportInterval", int, 1, True)
        if file is not None and not callable(getattr(file, "write", None)):
            # (a path had failed at the first report, in the middle of a simulation)
            raise TypeError(f"file: need a file-like object (open(path, 'w')) or None, got "
                            f"{type(file).__name__}: {shown_value(file)}")
        self._file = file
        self.current_volume = float("nan")
        self.second_moment: list = []
        self.energy: list = []
        self.volume: list = []

    def describeNextReport(self, simulation):
        steps = self._interval - simulation.currentStep % self._interval
        return {"steps": steps, "periodic": None, "include": ["positions", "energy"]}

    def report(self, simulation, state):
        pos = state.getPositions(asNumpy=True).value_in_unit(unit.nanometer)
        m = second_moment(np.asarray(pos))
        e = state.getPotentialEnergy().value_in_unit(unit.kilojoule_per_mole)
        self.second_moment.append(float(m))
        self.energy.append(float(e))
        self.volume.append(self.current_volume)
        if self._file is not None:
            print(f"{self.current_volume:.8g} {m:.8f} {e:.8g}", file=self._file)


def report(simulation) -> None:
    """Call every reporter of ``simulation`` now, with the state it asks for.

    ``Simulation.minimizeEnergy`` takes no MD step, so reporters attached to
    ``simulation.reporters`` are not called by it; call this after each minimisation of a
    drying loop. Reporters that describe their needs as a dict (OpenMM >= 8.1, key
    ``include``) or as the older tuple are both understood.
    """
    if not (isinstance(getattr(simulation, "context", None), mm.Context)
            and isinstance(getattr(simulation, "reporters", None), list)):
        raise TypeError(f"simulation: need an openmm.app.Simulation, got "
                        f"{type(simulation).__name__}")
    for r in simulation.reporters:
        desc = r.describeNextReport(simulation)
        if isinstance(desc, dict):
            inc = set(desc.get("include", ()))
        else:
            names = ["positions", "velocities", "forces", "energy"]
            inc = {n for n, flag in zip(names, desc[1:5]) if flag}
        state = simulation.context.getState(
            getPositions="positions" in inc, getVelocities="velocities" in inc,
            getForces="forces" in inc, getEnergy="energy" in inc)
        r.report(simulation, state)

