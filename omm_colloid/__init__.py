"""omm-colloid: evaporation-driven assembly of colloidal spheres on a droplet, on OpenMM."""
__version__ = "0.1.0"
