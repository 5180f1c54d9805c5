"""omm-colloid: evaporation-driven assembly of colloidal spheres on a droplet, on OpenMM.

The public API (imported lazily, so ``import omm_colloid`` stays cheap):

========================  ===============================================================
colloids and droplet      :class:`Colloids`, :class:`DropletState`, :mod:`geometry`
                          (``center_distance``, ``liquid_volume``, ``radius_from_volume``, ...)
building a System         :func:`build` -> :class:`BuiltSystem`; :func:`add_colloid_forces`,
                          :func:`set_droplet_radius`, :func:`set_droplet_volume`,
                          :func:`relax`, :class:`SecondMomentReporter`, :func:`report`
forces                    :func:`make_repulsion_force`, :func:`make_capillary_force`,
                          :func:`set_capillary_state`
force field XML           :func:`forcefield_path`, :func:`load_forcefield`
                          (``openmm.app.ForceField``; importing either registers the
                          ``<CapillaryForce>`` tag, without which OpenMM skips it silently)
volume schedules          :class:`VolumeSchedule`, :class:`Geometric`, :class:`ConstantRate`,
                          :class:`Adaptive`, :class:`StepInfo`
the drying protocol       :func:`dry` -> :class:`DryingResult`; :class:`DryingSettings`
analysis (MDAnalysis)     :class:`SecondMoment`, :class:`Contacts`, :class:`AngularPacking`,
                          :func:`load_run`, :func:`analyze_run`
comparing packings        :func:`compare_packings`, :func:`same_packing`, :func:`compare_run`
========================  ===============================================================
"""
__version__ = "0.1.0"

#: public name -> module that defines it
_EXPORTS = {
    "Colloids": "system", "make_topology": "system", "random_start": "system",
    "build_system": "system",
    "forcefield_path": "forcefield", "load_forcefield": "forcefield",
    "DropletState": "geometry", "droplet_state": "geometry",
    "BuiltSystem": "api", "build": "api", "add_colloid_forces": "api",
    "set_droplet_radius": "api", "set_droplet_volume": "api", "relax": "api",
    "max_force": "api", "SecondMomentReporter": "api", "report": "api",
    "make_repulsion_force": "forces", "make_capillary_force": "forces",
    "set_capillary_state": "forces",
    "VolumeSchedule": "schedules", "Geometric": "schedules", "ConstantRate": "schedules",
    "Adaptive": "schedules", "StepInfo": "schedules",
    "dry": "protocol", "DryingSettings": "protocol", "DryingResult": "protocol",
    "SecondMoment": "analysis", "Contacts": "analysis", "AngularPacking": "analysis",
    "load_run": "analysis", "analyze_run": "analysis",
    "compare_packings": "comparison", "same_packing": "comparison", "compare_run": "comparison",
}

_SUBMODULES = ("api", "geometry", "forces", "system", "schedules", "protocol", "analysis",
               "comparison", "packing", "rigidity", "forcefield")

__all__ = ["__version__", *_EXPORTS, *_SUBMODULES]


def __getattr__(name):
    import importlib
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
