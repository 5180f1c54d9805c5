"""Sphinx configuration of the omm-colloid documentation.

Build (warnings are errors)::

    pip install ".[docs]"
    python -m sphinx -W -b html docs docs/_build/html
"""
import os
import sys

sys.path.insert(0, os.path.abspath("_ext"))
sys.path.insert(0, os.path.abspath(".."))

import omm_colloid  # noqa: E402

project = "omm-colloid"
author = "omm-colloid developers"
copyright = "2024, omm-colloid developers"
release = version = omm_colloid.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "cli_reference",
]

# numpydoc-style docstrings, read by napoleon
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "show-inheritance": False}
autodoc_typehints = "none"
# OpenMM's SWIG classes and C++ docstrings are not ours to document
autodoc_mock_imports = []
nitpicky = False

exclude_patterns = ["_build"]
templates_path = []
html_theme = "alabaster"
html_static_path = []
html_theme_options = {"description": "Evaporation-driven colloidal assembly on OpenMM"}
