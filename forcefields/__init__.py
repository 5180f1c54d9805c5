"""Force field XML files of omm-colloid (installed as ``omm_colloid.forcefields``)."""
