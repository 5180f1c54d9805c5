"""Minimal-second-moment clusters (omm_colloid.minmoment) and their cache."""
import json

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


#: M_2 of the regular minimal clusters of unit spheres, closed forms: the triangle
#: (3 x (2/sqrt 3)^2), tetrahedron, triangular bipyramid (28/3), octahedron and pentagonal
#: bipyramid (5 R^2 + 2 h^2 with R = 1/sin 36 deg, h^2 = 4 - R^2: 14 + 6 sqrt(5) / 5)
EXACT_M2 = {3: 4.0, 4: 6.0, 5: 28.0 / 3.0, 6: 12.0, 7: 14.0 + 1.2 * np.sqrt(5.0)}


@pytest.mark.parametrize("n", [3, 4, 5, 6, 7, 8])
def test_small_clusters_match_table2(cache, n):
    """The search's M_2: the closed forms of the regular clusters to 1e-6; against the
    paper's Table 2 (3 decimals) within its rounding and the search's polish (6e-4)."""
    r = min_moment_cluster(n, QUICK)
    x = np.asarray(r["positions"])
    assert r["second_moment"] == pytest.approx(second_moment(x), abs=1e-9)
    if n in EXACT_M2:
        assert r["second_moment"] == pytest.approx(EXACT_M2[n], abs=1e-6)
    assert abs(r["second_moment"] - PAPER_TABLE2[n][2]) < 6e-4   # reference M_2, Table 2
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


def _no_search(monkeypatch):
    """Make any search fail: what follows must come from the cache."""
    import omm_colloid.minmoment as mmod

    def fail(*a, **k):
        raise AssertionError("searched instead of reading the cache")
    monkeypatch.setattr(mmod, "_search", fail)


def test_cache_hit(cache, monkeypatch):
    assert cache_dir() == str(cache)
    r1 = min_moment_cluster(5, QUICK)
    assert not r1["cached"]
    assert len(list((cache / "minmoment").glob("N005-*.json"))) == 1
    with monkeypatch.context() as m:
        _no_search(m)
        r2 = min_moment_cluster(5, QUICK)
    assert r2["cached"]
    assert r2["second_moment"] == r1["second_moment"] and r2["positions"] == r1["positions"]
    # other settings are another cache entry
    r3 = min_moment_cluster(5, MinMomentSettings(starts=1, hops=5))
    assert not r3["cached"]


def test_a_damaged_cache_entry_is_searched_again_and_an_unwritable_cache_is_one_line(
        cache, tmp_path, monkeypatch, capsys):
    # valid JSON without the result's keys had ended in KeyError after the table's header;
    # a cache path under a file, in NotADirectoryError with the search's result lost
    r1 = min_moment_cluster(5, QUICK)
    (entry,) = (cache / "minmoment").glob("N005-*.json")
    entry.write_text('{"n": 5}')
    r2 = min_moment_cluster(5, QUICK)
    assert not r2["cached"] and r2["second_moment"] == r1["second_moment"]
    assert json.loads(entry.read_text())["second_moment"] == r1["second_moment"]   # replaced
    capsys.readouterr()
    (tmp_path / "afile").write_text("")
    monkeypatch.setenv("OMM_COLLOID_CACHE", str(tmp_path / "afile"))
    r3 = min_moment_cluster(5, QUICK)
    assert r3["second_moment"] == r1["second_moment"]
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "the minimal-moment cache cannot be written" in line and "OMM_COLLOID_CACHE" in line


def test_cli_min_moment_cached(cache, capsys, monkeypatch):
    assert main(["reference", "min-moment", "-n", "3-4", "--json"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert [r["n"] for r in first] == [3, 4]
    assert [round(r["second_moment"], 6) for r in first] == [4.0, 6.0]
    _no_search(monkeypatch)
    assert main(["reference", "min-moment", "-n", "3,4", "--json"]) == 0
    second = json.loads(capsys.readouterr().out)
    assert all(r["cached"] for r in second)
    assert [r["second_moment"] for r in second] == [r["second_moment"] for r in first]


def test_bad_n():
    with pytest.raises(ValueError):
        min_moment_cluster(33)


def test_polish_gives_the_closed_forms_of_the_tetrahedron_and_the_bipyramid():
    """Distorted tetrahedron and triangular bipyramid (every centre moved 0.02 a, the cluster
    opened 3 %) polish back to their exact M: 6 and 28/3 (Table 2, N = 4 and 5), every
    contact at 2 a and no overlap."""
    t = 2 / np.sqrt(3)
    tbp = np.array([[t * np.cos(a), t * np.sin(a), 0] for a in (0, 2 * np.pi / 3, 4 * np.pi / 3)]
                   + [[0, 0, np.sqrt(4 - t * t)], [0, 0, -np.sqrt(4 - t * t)]])
    tet = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(2.0)
    rng = np.random.default_rng(5)
    for x, m, nc in ((tet, 6.0, 6), (tbp, 28.0 / 3.0, 9)):
        y, got = polish(1.03 * x + rng.normal(scale=0.02, size=x.shape))
        assert got == pytest.approx(m, abs=1e-7)
        assert second_moment(y) == pytest.approx(got, abs=1e-12)
        d = np.linalg.norm(y[:, None] - y[None], axis=-1)[np.triu_indices(len(y), 1)]
        assert d.min() >= 2.0 - 1e-9 and np.sum(d < 2.0 + 1e-5) == nc
