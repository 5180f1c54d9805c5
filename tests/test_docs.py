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
