"""ForceField XML support: ``ForceField("colloids.xml").createSystem(topology)``.

The XML files in ``forcefields/`` (installed as ``omm_colloid.forcefields``) declare one atom
type ``colloid``, a one-atom residue ``COL``, the excluded-volume ``CustomNonbondedForce`` and a
``<CapillaryForce law=... regularization=.../>`` tag handled by :class:`CapillaryForceGenerator`,
registered here with OpenMM's ForceField parser table.

Extra ``createSystem`` keywords read by the generator: ``radii`` (N floats, a; default 1),
``contact_angles`` (N floats, degrees; default 90: checked only, the System is the same for
any; the angles that act are those of the Colloids given to
:func:`omm_colloid.set_droplet_radius`), ``capillary_law`` (``fd``, ``volume``) and
``regularization`` (recorded in the capillary force as ``delta_reg``, the default of
:func:`omm_colloid.set_droplet_radius`). The generator sets the per-particle radius of the
excluded-volume force, names it, sets its cutoff (``nonbondedMethod`` and ``nonbondedCutoff``
are not used), and adds the capillary force. Any one-atom residue without element and bonds matches the ``COL``
template (OpenMM matches templates by element and bonds, not names).

The ``<CapillaryForce>`` tag is known to OpenMM only once this module is imported (by
:func:`forcefield_path` or :func:`load_forcefield`, ``omm_colloid.forcefield_path`` too):
``app.ForceField("colloids.xml")`` in a process that has not imported it skips the tag without
a word and gives a System with the excluded volume only.

Example (the capillary force is a placeholder until the droplet is loaded)::

    import openmm, openmm.app as app
    import omm_colloid as oc
    col = oc.Colloids.uniform(6, 90.0)
    ff = app.ForceField(oc.forcefield_path())          # or oc.load_forcefield("power")
    system = ff.createSystem(oc.make_topology(col.n), radii=col.a,
                             contact_angles=col.theta_deg, removeCMMotion=False)
    context = openmm.Context(system, openmm.VerletIntegrator(1e-3))
    capillary = next(f for f in system.getForces() if f.getName() == "Capillary")
    oc.set_droplet_radius(context, capillary, col, 2.6)
"""
from __future__ import annotations

import os
from importlib import resources

from openmm import app
import openmm as mm

from .forces import (REPULSION_NAME, configure_repulsion_cutoff,
                     make_capillary_force)

__all__ = ["forcefield_path", "load_forcefield", "CapillaryForceGenerator", "POTENTIAL_FILES"]

#: Excluded-volume form -> force field file.
POTENTIAL_FILES = {"exp": "colloids.xml", "power": "colloids_power.xml"}


def _forcefield_dir():
    """``omm_colloid.forcefields`` when installed; the repository's ``forcefields/`` when the
    package is imported from a source checkout (where that subpackage is not mapped)."""
    try:
        return resources.files("omm_colloid.forcefields")
    except ModuleNotFoundError:
        return resources.files("omm_colloid").joinpath("..", "forcefields")


def forcefield_path(potential="exp") -> str:
    """Path of the installed force field file for a repulsion form (``exp`` or ``power``)."""
    if potential not in POTENTIAL_FILES:
        raise ValueError(f"unknown potential {potential!r} (expected 'exp' or 'power')")
    return os.path.normpath(str(_forcefield_dir().joinpath(POTENTIAL_FILES[potential])))


def load_forcefield(potential="exp") -> app.ForceField:
    """An OpenMM ForceField for the colloids with the given repulsion form."""
    return app.ForceField(forcefield_path(potential))


class CapillaryForceGenerator:
    """ForceField generator for ``<CapillaryForce law="fd|volume" regularization="delta"/>``."""

    def __init__(self, forcefield, law, regularization):
        self.ff = forcefield
        self.law = law
        self.regularization = regularization
        self._params = None

    @staticmethod
    def parseElement(element, forcefield):
        law = element.attrib.get("law", "fd")
        reg = float(element.attrib.get("regularization", "0.05"))
        gen = CapillaryForceGenerator(forcefield, law, reg)
        forcefield.registerGenerator(gen)

    def createForce(self, system, data, nonbondedMethod, nonbondedCutoff, args):
        from .protocol import check_setting
        from .system import check_contact_angles, check_radii
        n = system.getNumParticles()
        # one-line ValueErrors (a negative radius, a bool, an angle of 200 deg or a negative
        # regularization had been accepted, and made a System of no meaning)
        radii = check_radii(args.get("radii", 1.0), n, "radii")
        # (the angles enter with the droplet state, set_droplet_radius: checked here only)
        check_contact_angles(args.get("contact_angles", 90.0), n, "contact_angles")
        reg = check_setting("regularization", args.get("regularization", self.regularization),
                            "regularization")
        law = args.get("capillary_law", self.law)
        force = make_capillary_force(n, law)
        # the regularisation and per-particle data travel with the System for the protocol
        force.addGlobalParameter("delta_reg", float(reg))
        system.addForce(force)
        self._params = radii

    def postprocessSystem(self, system, data, args):
        radii = self._params
        for f in system.getForces():
            if isinstance(f, mm.CustomNonbondedForce):
                f.setName(REPULSION_NAME)
                for i in range(f.getNumParticles()):
                    f.setParticleParameters(i, [float(radii[i])])
                configure_repulsion_cutoff(f, radii)


app.forcefield.parsers["CapillaryForce"] = CapillaryForceGenerator.parseElement
