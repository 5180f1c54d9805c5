"""Critical packings (omm_colloid.critical) and the critical / reference command lines."""
import json
import math

import numpy as np
import pytest

from omm_colloid.cli import main
from omm_colloid.critical import (CriticalSettings, critical_packing, refine_jammed,
                                  touching_pairs)
from omm_colloid.geometry import (center_distance, critical_radius, critical_volume,
                                  influence_angle)
from omm_colloid.packing import load_reference_packing, reference_angle_deg
from omm_colloid.system import Colloids

#: Lauga & Brenner Table 1: n_c, n_f, n_m of the critical packings.
TABLE1 = {4: (6, 1, 1), 6: (12, 3, 1), 12: (30, 9, 1)}


def _unit(p):
    p = np.asarray(p, float)
    return p / np.linalg.norm(p, axis=1)[:, None]


def _same_directions(e, ref):
    """RMS distance of two sets of unit vectors after the best rotation/reflection and
    relabelling (omm_colloid.comparison if present, else a local sorted-angle check)."""
    try:
        from omm_colloid.comparison import compare_packings
    except ImportError:
        compare_packings = None
    if compare_packings is not None:
        return compare_packings(e, ref, center=False, scale_free=False).rmsd
    # local fallback: sorted pair angles are invariant under rotation, reflection, relabelling
    a = np.sort(np.arccos(np.clip((e @ e.T)[np.triu_indices(len(e), 1)], -1, 1)))
    b = np.sort(np.arccos(np.clip((ref @ ref.T)[np.triu_indices(len(ref), 1)], -1, 1)))
    return float(np.max(np.abs(a - b)))


#: no wall-clock budgets: the seeds and the annealing's patience alone decide, so a slow
#: machine gets the same packings
NO_CLOCK = {"budget_s": math.inf, "anneal_budget_s": math.inf}


@pytest.fixture(scope="module")
def platonic():
    cs = CriticalSettings(min_seeds=2, max_seeds=4, **NO_CLOCK)
    return {n: critical_packing(Colloids.uniform(n, 90.0), cs) for n in (4, 6, 12)}


@pytest.mark.parametrize("n", [4, 6, 12])
def test_tetrahedron_octahedron_icosahedron(platonic, n):
    r = platonic[n]
    ref = load_reference_packing(n)
    e = _unit(r["positions"])
    assert r["min_angle_deg"] == pytest.approx(reference_angle_deg(n), rel=1e-6)
    assert r["reference_angle_deg"] == pytest.approx(reference_angle_deg(n))
    assert _same_directions(e, ref) < 1e-4
    # the same check must reject a different packing (the octahedron is not a distorted one)
    if n == 6:
        wrong = e.copy()
        wrong[0] = _unit((e[0] + np.array([0.3, -0.2, 0.25]))[None])[0]
        assert _same_directions(wrong, ref) > 1e-2
    assert (r["n_c"], r["n_f"], r["n_m"]) == TABLE1[n]
    # positions sit on the interface at R_c and the nearest spheres just touch (t = 2 psi)
    d = np.linalg.norm(r["positions"], axis=1)
    assert np.allclose(d, center_distance(r["droplet_radius"], 1.0, 90.0))
    psi = influence_angle(r["droplet_radius"], 1.0, 90.0)[0]
    assert r["min_angle_deg"] == pytest.approx(np.rad2deg(2 * psi), rel=1e-7)
    assert r["seeds_run"] == len(r["restarts"]) >= 2
    # V_c of the best-known packing: the circles' radius R_c from its angle, V(R_c)
    assert r["volume"] == pytest.approx(critical_volume(reference_angle_deg(n), n), rel=1e-6)


def test_deficit_is_that_of_the_reported_packing():
    """N = 13: the seeds jam at 56.81 deg and the annealing reaches the best-known 57.137; the
    deficit printed and in the JSON is that of the annealed packing (it was the seeds', 0.57 %,
    beside the annealed angle)."""
    r = critical_packing(Colloids.uniform(13, 90.0), CriticalSettings(max_seeds=3, **NO_CLOCK))
    assert r["min_angle_deg_seeds"] < r["min_angle_deg"] - 0.1
    assert r["relative_deficit"] == pytest.approx(
        1.0 - r["min_angle_deg"] / r["reference_angle_deg"], abs=1e-15)
    assert abs(r["relative_deficit"]) < 1e-6


def test_refinement_recovers_a_compressed_packing():
    """A slightly scrambled icosahedron at too small a droplet refines back to the exact one."""
    ref = load_reference_packing(12)
    rng = np.random.default_rng(3)
    e = _unit(ref + rng.normal(scale=5e-3, size=ref.shape))
    c = Colloids.uniform(12, 90.0)
    R_guess = 1.6
    e2, R, info = refine_jammed(e * center_distance(R_guess, 1.0, 90.0), c, R_guess)
    # icosahedron: psi = (1/2) acos(1/sqrt 5), sin psi = 1/sqrt(R^2+1)
    R_exact = np.sqrt(1.0 / np.sin(0.5 * np.arccos(1 / np.sqrt(5))) ** 2 - 1.0)
    assert R == pytest.approx(R_exact, rel=1e-7)
    assert info["max_overlap"] < 1e-12 and info["success"]
    assert len(touching_pairs(e2 * center_distance(R, 1.0, 90.0), c)) == 30


@pytest.mark.parametrize("theta", [30.0, 90.0, 150.0])
def test_an_unimproved_start_that_already_jams_is_the_critical_packing(monkeypatch, theta):
    """A critical frame whose contacts all close at once (the exact tetrahedron): SLSQP finds
    no smaller radius (success false), but the start's spheres, fitted exactly, touch in all
    6 pairs, overlap nowhere and jam (their contacts hold them against the pull toward the
    droplet centre). That had counted as a failed refinement, and the drying frame (with
    its soft contacts, compared at R (1 + dv/3)) had been the result; now it is the refined
    packing, ``refinement.success`` false and ``failed`` None."""
    from omm_colloid import critical
    from omm_colloid.critical import _one_seed, _refinement_failure
    c = Colloids.uniform(4, theta)
    e = _unit(load_reference_packing(4))
    R_exact = critical_radius(np.degrees(np.arccos(-1.0 / 3.0)), 1.0, theta)
    pos = e * center_distance(8.0, 1.0, theta)   # (a frame's spheres, fitted exactly first)
    e2, R, info = refine_jammed(pos, c, 8.0)
    assert not info["success"] and R == pytest.approx(R_exact, rel=1e-12)
    assert info["jam_residual"] < 1e-10 and info["max_overlap"] < 1e-12
    assert len(touching_pairs(e2 * center_distance(R, 1.0, theta), c)) == 6
    assert _refinement_failure(info, R, c, 8.0) is None

    class Dried:   # the drying's critical frame: this exact packing
        status, end_reason, frames = "completed", "critical volume reached", [{}]
        critical = {"frame": 1, "volume": 1.0, "droplet_radius": 8.0,
                    "min_angle_deg": 109.47, "positions": pos.tolist()}
    monkeypatch.setattr(critical, "dry_or_stop", lambda *a, **k: Dried())
    rec, e3 = _one_seed(c, CriticalSettings(), 0, "auto")
    assert not rec["from_drying"] and rec["refinement"]["failed"] is None
    assert not rec["refinement"]["success"] and rec["R_c"] == R


def test_an_unimproved_start_that_does_not_jam_is_still_a_failure():
    """No smaller radius from SLSQP and a start that its contacts do not hold (one pair
    touching): no critical packing, and the reason says both."""
    from omm_colloid.critical import _refinement_failure
    c = Colloids.uniform(12, 90.0)
    rng = np.random.default_rng(1)
    e = _unit(load_reference_packing(12) + rng.normal(scale=0.05, size=(12, 3)))
    pos = e * center_distance(1.7, 1.0, 90.0)
    _, R, info = refine_jammed(pos, c, 1.7, maxiter=1)
    assert info["jam_residual"] > 1e-2      # SLSQP stopped at its first iteration: loose
    info["success"] = False                 # (as if it had not improved on the start)
    why = _refinement_failure(info, R, c, 1.7)
    assert why.startswith("SLSQP found no smaller radius than the start's")
    assert "do not jam there (jam residual 0." in why
    info["success"] = True                  # improved on the start, but still loose
    why = _refinement_failure(info, R, c, 1.7)
    assert why.startswith(f"SLSQP stopped at R = {R:.6g} a") and "do not jam" in why


@pytest.mark.parametrize("radii,angles", [
    ((1.0,) * 5 + (1.5,) * 4, (90.0,) * 9),
    ((1.0,) * 8, (160.0,) * 4 + (20.0,) * 4),
])
def test_unequal_circles_do_not_overlap(radii, angles):
    c = Colloids(radii, angles)
    r = critical_packing(c, CriticalSettings(min_seeds=1, max_seeds=2, confirm=1, **NO_CLOCK))
    assert r["min_angle_deg"] is not None and r["reference_angle_deg"] is None
    R = r["droplet_radius"]
    p = np.asarray(r["positions"])
    assert np.allclose(np.linalg.norm(p, axis=1), center_distance(R, c.a, c.theta_deg))
    iu, ju = np.triu_indices(c.n, 1)
    gap = np.linalg.norm(p[iu] - p[ju], axis=1) / (c.a[iu] + c.a[ju]) - 1.0
    assert gap.min() > -1e-9                      # no overlapping spheres at R_c
    assert np.sum(gap < 1e-7) == r["n_c"] >= 3    # but jammed: several exact contacts
    # ... and the jam is real: at a 0.1 % smaller droplet the same directions overlap
    e = _unit(p)
    p2 = e * center_distance(0.999 * R, c.a, c.theta_deg)[:, None]
    assert np.min(np.linalg.norm(p2[iu] - p2[ju], axis=1) / (c.a[iu] + c.a[ju])) < 1.0
    assert r["volume"] < r["drying"]["volume"] * 1.05


def test_cli_critical_json(capsys):
    assert main(["critical", "-n", "4", "--max-seeds", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("n", "min_angle_deg", "reference_angle_deg", "volume", "positions",
                "n_c", "n_f", "n_m", "restarts", "seeds_run"):
        assert key in out
    assert out["n"] == 4 and out["seeds_run"] == 1 and out["n_c"] == 6
    assert out["min_angle_deg"] == pytest.approx(109.4712206, rel=1e-7)
    assert out["refined"] and out["refinement"]["failed"] is None


@pytest.mark.parametrize("angles", ["90,30,90,90", "170,10,90,90"])
def test_a_failed_refinement_reports_the_drying_frame(capsys, angles):
    """A small contact angle jams the drying below 2 a cos(theta), the smallest radius the
    refinement's geometry takes: the refinement stopped there (success false) and that loose
    packing had been reported as R_c (1.732 a for 30 deg against the frame's 1.188, n_c = 0).
    Now the drying's own frame is the result, and stderr says why in one line."""
    assert main(["critical", "-n", "4", "--contact-angles", angles, "--max-seeds", "1",
                 "--budget", "0", "--json"]) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    (note,) = [ln for ln in cap.err.splitlines() if "refinement" in ln]
    assert "seed 0's critical frame failed (it stopped at R = " in note
    assert "the smallest radius its geometry takes" in note
    assert not out["refined"] and "2 a cos theta" in out["refinement"]["failed"]
    assert out["droplet_radius"] == out["drying"]["droplet_radius"] < 1.5
    assert out["volume"] == out["drying"]["volume"]
    assert out["min_angle_deg"] == pytest.approx(out["drying"]["min_angle_deg"], rel=1e-12)
    assert out["n_c"] >= 3 and out["annealing"] is None   # contacts within 1 % of d0
    assert np.linalg.norm(out["positions"], axis=1).min() < 1.0   # a sphere round the centre
    if angles == "90,30,90,90":   # the summary: no "0 kicks, 0 accepted" of an annealing
        assert main(["critical", "-n", "4", "--contact-angles", angles, "--max-seeds", "1",
                     "--budget", "0"]) == 0
        text = capsys.readouterr().out
        assert "(the drying frame, not refined)" in text
        assert "no annealing, which needs the refinement" in text and "kicks" not in text


def test_a_drying_frame_denser_than_a_refined_seed_is_the_result():
    """Seeds whose refinement failed (their drying jammed just below 2 a cos theta) against
    one refined seed 1.2 % looser: the refined one had always won, the looser jam reported
    (the review). Drying frames are now compared at R_c (1 + dv/3): seed 1's rigid frame
    wins, confirmed by a second seed."""
    from omm_colloid.critical import CriticalSettings, critical_packing
    col = Colloids((1.0,) * 11, (30.0,) + (90.0,) * 10)
    out = critical_packing(col, CriticalSettings(max_seeds=8))
    assert not out["refined"] and out["best_seed"] == 1 and out["times_found"] >= 2
    assert out["droplet_radius"] == pytest.approx(1.7320, abs=2e-4) and out["n_m"] == 1
    refined = [r for r in out["restarts"] if r["ok"] and not r["from_drying"]]
    assert all(r["R_c"] > out["droplet_radius"] * (1 + 0.01 / 3) for r in refined)


def test_cli_reference_tammes(capsys):
    assert main(["reference", "tammes", "-n", "12", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n"] == 12 and len(out["positions"]) == 12
    assert out["min_angle_deg"] == pytest.approx(63.4349488, rel=1e-8)


@pytest.mark.parametrize("argv,msg", [
    (["critical", "-n", "x"], "-n: not an integer"),
    (["critical", "-n", "3_0"], "-n: not an integer: '3_0'"),        # (int() read 30)
    (["critical", "-n", "4", "--max-seeds", "1_0"], "--max-seeds: not an integer: '1_0'"),
    (["rigidity", "-n", "1_0"], "not a range of integers: '1_0'"),
    (["rigidity", "-n", "10", "--source", "simulated", "--seed", "1_0"],
     "--seed: not an integer: '1_0'"),
    # the reference packings have no seed or angle: they had been ignored without a word
    (["rigidity", "-n", "10", "--seed", "1"], "--seed: only --source simulated dries runs"),
    (["rigidity", "-n", "10", "--contact-angle", "30"], "--contact-angle: only --source simu"),
    (["reference", "min-moment", "-n", "3_0"], "not a range of integers: '3_0'"),
    (["dry", "-n", "3_0", "--out", "/nonexistent/x"], "-n: not an integer: '3_0'"),
    (["dry", "-n", "4", "--seed", "+1", "--out", "/nonexistent/x"], "--seed: not an integer: '+1'"),
    (["sweep", "-n", "3_0", "--out", "/nonexistent/x"], "-n: not a range of integers: '3_0'"),
    (["critical", "-n", "1"], "at least 3"),
    (["critical", "-n", "2"], "-n: must be at least 3, got 2"),
    (["critical", "-n", "3", "--contact-angles", "90,90"], "expected 3 values"),
    (["critical", "-n", "3", "--contact-angles", "90,180,90"], "outside the open interval"),
    (["critical", "-n", "3", "--contact-angle", "0"], "outside the open interval"),
    (["critical", "-n", "3", "--contact-angle", "abc"],
     "--contact-angle: 'abc' is not a number (in 'abc', a comma-separated list)"),
    (["critical", "-n", "3", "--radii", "1,1,-1"], "not a positive radius"),
    (["critical", "-n", "3", "--radii", "1"], "expected 3 values"),
    # values beginning with "-" reach the options' checks (argparse: "expected one argument")
    (["critical", "-n", "4", "--radii", "-1,1,1,1"], "--radii: -1.0 is not a positive radius"),
    (["dry", "-n", "2", "--radii", "-1,1", "--out", "/nonexistent/x"],
     "--radii: -1.0 is not a positive radius"),
    (["dry", "-n", "2", "--contact-angles", "-30,90", "--out", "/nonexistent/x"],
     "--contact-angles: -30.0 is outside the open interval"),
    (["dry", "--dv", "-1e-3", "--out", "/nonexistent/x"], "--dv: must lie in [1e-09, 0.1]"),
    (["dry", "--dv", "-nan", "--out", "/nonexistent/x"], "--dv: not a finite number"),   # (-n an)
    (["critical", "-n", "3", "--radii", "1e300,1e300,1e300"], "--radii: radii must lie in"),
    # a start the PDB topology cannot hold: a ValueError traceback from the first seed's drying
    (["critical", "-n", "4", "--radii", "1,1,1,1e6"], "--radii: radii up to 1e+06 a"),
    (["critical", "-n", "99999999999999999999999"], "-n: must be at most 1000000"),
    (["rigidity", "-n", "4-3000000000"], "more than 1000000 values in '4-3000000000'"),
    (["critical", "-n", "3", "--budget", "-3"], "--budget"),
    (["reference", "tammes", "-n", "70"], "4..60"),
    (["reference", "min-moment", "-n", "4-x"], "not a range of integers"),
    (["reference", "min-moment", "-n", "3-40"], "outside 2..32"),
    (["reference", "min-moment", "-n", "9-4"], "empty range"),
    (["reference"], "required"),
])
def test_cli_errors(capsys, argv, msg):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert msg in err[-1] and "Traceback" not in "\n".join(err)


def test_annealing_keeps_an_optimal_packing_and_never_loosens():
    """Kicks + exact recompression at V_c: the best-known N = 8 packing (square antiprism)
    cannot be improved, and a loose N = 8 jam is never replaced by a looser one."""
    from omm_colloid.critical import anneal_jammed, _fit_radius
    c = Colloids.uniform(8, 90.0)
    ref = load_reference_packing(8)
    iu, ju = np.triu_indices(8, 1)
    R_ref = _fit_radius(ref, c.a, c.theta_deg, np.stack([iu, ju], 1), 2.0)
    e, R, rec = anneal_jammed(ref, c, R_ref, patience=5, budget_s=math.inf,
                              rng=np.random.default_rng(2))
    assert rec["kicks"] == 5 and rec["accepted"] == 0 and R == R_ref
    assert np.rad2deg(2 * influence_angle(R, 1.0, 90.0)[0]) == pytest.approx(
        reference_angle_deg(8), rel=1e-8)
