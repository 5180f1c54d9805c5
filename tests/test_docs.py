"""The Sphinx documentation builds with warnings as errors (CI builds it too, .ci/run)."""
import subprocess
import sys
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parent.parent / "docs"


def test_docs_build_without_warnings(tmp_path):
    pytest.importorskip("sphinx")
    proc = subprocess.run([sys.executable, "-m", "sphinx", "-W", "-q", "-b", "html", str(DOCS),
                           str(tmp_path / "html")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    html = tmp_path / "html"
    for page in ("physics", "tutorial", "examples", "reproduction", "cli", "api"):
        assert (html / f"{page}.html").is_file(), page
    cli = (html / "cli.html").read_text()
    assert "omm-colloid dry" in cli and "--contact-angle" in cli   # generated from the parser
    api = (html / "api.html").read_text()
    assert "add_colloid_forces" in api and "set_droplet_volume" in api


def test_result_and_state_docstrings_name_every_field_with_its_unit():
    """DryingResult's and DropletState's docstrings name each field (with its unit);
    Colloids.uniform has one."""
    import dataclasses
    import re

    from omm_colloid.geometry import DropletState
    from omm_colloid.protocol import DryingResult
    from omm_colloid.system import Colloids
    for cls, names in ((DryingResult, [f.name for f in dataclasses.fields(DryingResult)]),
                       (DropletState, list(DropletState.__slots__))):
        doc = cls.__doc__
        for name in names:
            assert f"``{name}``" in doc, (cls.__name__, name)
        assert re.search(r"\ba\^2\b", doc) and "(a" in doc, cls.__name__
    doc = Colloids.uniform.__doc__ or ""
    assert "(a" in doc and "degrees" in doc


def test_sources_compile_without_warnings():
    """No source has an invalid escape sequence (a DeprecationWarning in Python 3.11, a
    SyntaxWarning from 3.12, an error later): radius_from_volume's docstring had ``\\pi`` and
    ``\\sum`` in a plain string."""
    import glob
    import os
    import warnings

    root = os.path.join(os.path.dirname(__file__), "..")
    files = [p for d in ("omm_colloid", "runs", "tests")
             for p in sorted(glob.glob(os.path.join(root, d, "*.py")))]
    assert len(files) > 20
    for path in files:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            compile(text, path, "exec")


def test_every_option_with_a_default_names_it_in_its_help():
    """--help gives each option's default (the README quotes them from there): critical's
    --seed, sweep's --dv and rigidity's --source had had defaults (0, 0.01, reference) that
    only the code and the README named."""
    import argparse
    from omm_colloid import cli

    missing = []

    def walk(parser, name):
        for a in parser._actions:
            if isinstance(a, argparse._SubParsersAction):
                for sub, p in a.choices.items():
                    walk(p, f"{name} {sub}")
            elif (a.default not in (None, False, argparse.SUPPRESS) and not a.required
                  and "default" not in (a.help or "")):
                missing.append(f"{name} {'/'.join(a.option_strings)} (default {a.default!r})")

    walk(cli.build_parser(), "omm-colloid")
    assert not missing, missing
