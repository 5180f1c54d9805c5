"""Minimal-second-moment clusters (omm_colloid.minmoment) and their cache."""
import json
import time

import numpy as np
import pytest

from omm_colloid.cli import main
from omm_colloid.minmoment import MinMomentSettings, cache_dir, min_moment_cluster, polish
from omm_colloid.packing import second_moment
from omm_colloid.reference import PAPER_TABLE2

#: A smaller search than the default: enough for N <= 8, keeps the tests short.
QUICK = MinMomentSettings(starts=2, hops=15)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("OMM_COLLOID_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.mark.parametrize("n", [3, 4, 5, 6, 7, 8])
def test_small_clusters_match_table2(cache, n):
    r = min_moment_cluster(n, QUICK)
    x = np.asarray(r["positions"])
    assert r["second_moment"] == pytest.approx(second_moment(x), abs=1e-9)
    assert abs(r["second_moment"] - PAPER_TABLE2[n][2]) < 0.01   # reference M_2, Table 2
    iu, ju = np.triu_indices(n, 1)
    assert np.linalg.norm(x[iu] - x[ju], axis=1).min() > 2.0 - 1e-7  # no overlaps
    expected_contacts = {3: 3, 4: 6, 6: 12}
    if n in expected_contacts:
        assert r["n_contacts"] == expected_contacts[n]


def test_polish_octahedron():
    """A distorted octahedron of touching spheres polishes to M = 12 exactly."""
    octa = np.sqrt(2.0) * np.vstack([np.eye(3), -np.eye(3)])
    rng = np.random.default_rng(0)
    y, m = polish(octa * 1.02 + rng.normal(scale=0.01, size=octa.shape))
    assert m == pytest.approx(12.0, abs=1e-7)


def test_cache_hit(cache):
    assert cache_dir() == str(cache)
    r1 = min_moment_cluster(5, QUICK)
    assert not r1["cached"]
    assert len(list((cache / "minmoment").glob("N005-*.json"))) == 1
    t0 = time.time()
    r2 = min_moment_cluster(5, QUICK)
    assert r2["cached"] and time.time() - t0 < 0.5
    assert r2["second_moment"] == r1["second_moment"] and r2["positions"] == r1["positions"]
    # other settings are another cache entry
    r3 = min_moment_cluster(5, MinMomentSettings(starts=1, hops=5))
    assert not r3["cached"]


def test_cli_min_moment_cached(cache, capsys):
    assert main(["reference", "min-moment", "-n", "3-4", "--json"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert [r["n"] for r in first] == [3, 4]
    assert [round(r["second_moment"], 6) for r in first] == [4.0, 6.0]
    t0 = time.time()
    assert main(["reference", "min-moment", "-n", "3,4", "--json"]) == 0
    second = json.loads(capsys.readouterr().out)
    assert time.time() - t0 < 1.0 and all(r["cached"] for r in second)
    assert [r["second_moment"] for r in second] == [r["second_moment"] for r in first]


def test_bad_n():
    with pytest.raises(ValueError):
        min_moment_cluster(33)
