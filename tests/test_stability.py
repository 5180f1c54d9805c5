"""Saddle points: the Hessian check of a final packing and the symmetry-breaking kick."""
import numpy as np
import pytest

from omm_colloid.packing import second_moment_at_contact
from omm_colloid.protocol import DryingSettings, dry
from omm_colloid.stability import hessian, hessian_spectrum
from omm_colloid.system import Colloids


def test_hessian_of_a_quadratic_energy():
    K = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    K[0, 4] = K[4, 0] = 0.5
    H = hessian(lambda p: -(K @ p.ravel()).reshape(-1, 3), np.ones((2, 3)))
    np.testing.assert_allclose(H, K, atol=1e-8)


def test_spectrum_removes_rotations_and_finds_a_saddle():
    # rotation-invariant toy: radial springs k/2 (|r_i| - 1)^2 and pair springs of negative
    # stiffness -g/2 (|r_i - r_j| - s)^2 (rest length s = the side of the triangle), three
    # particles on the equator: the full Hessian has 3 rotational zeros and a negative mode
    k, g, s = 1.0, 1.0, np.sqrt(3.0)
    ang = np.deg2rad([0.0, 120.0, 240.0])
    pos = np.stack([np.cos(ang), np.sin(ang), np.zeros(3)], axis=1)

    def forces(p):
        r = np.linalg.norm(p, axis=1)[:, None]
        f = -k * (r - 1.0) * p / r
        for i in range(3):
            for j in range(3):
                if i != j:
                    d = p[i] - p[j]
                    L = np.linalg.norm(d)
                    f[i] += g * (L - s) * d / L
        return f

    full = np.linalg.eigvalsh(hessian(forces, pos))
    w = hessian_spectrum(forces, pos)
    # zero modes of the full Hessian: 3 rotations + the z translation (which changes every
    # |r_i| only at second order, so it is a zero mode of this toy, not a rotation)
    assert len(w) == 6
    assert np.sum(np.abs(full) < 1e-6) == 4
    assert np.sum(np.abs(w) < 1e-6) == 1         # the rotations are gone
    np.testing.assert_allclose(w[np.abs(w) > 1e-6], full[np.abs(full) > 1e-6], atol=1e-6)
    assert w[0] == pytest.approx(-2.0, abs=1e-6)  # the saddle is seen


def test_spectrum_of_spheres_on_one_line_through_the_centre():
    # N = 2 at opposite poles: the rotation about their axis moves nothing, so two rotations
    # are removed, not three. Radial springs k_i (|r_i| - 1)^2 / 2: the full Hessian has the
    # radial eigenvalues k_1, k_2 and four tangential zeros, two of them the rotations. The
    # first version dropped an arbitrary third direction and returned a mixed value.
    k = np.array([2.0, 5.0])
    pos = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])

    def forces(p):
        r = np.linalg.norm(p, axis=1)[:, None]
        return -k[:, None] * (r - 1.0) * p / r

    w = hessian_spectrum(forces, pos)
    assert len(w) == 4
    np.testing.assert_allclose(w, [0.0, 0.0, 2.0, 5.0], atol=1e-6)


def test_n8_without_kick_ends_on_saddles_only():
    """Without the kick some seeds end on the square antiprism (M ~ 21.65): every such end
    state has negative Hessian eigenvalues; every 21.16 end state is a minimum. With the
    default kick all seeds reach the minimum. At least one seed must end on the saddle
    (seeds 2 and 3 do), or the test would not show what the kick does: with none, the saddle
    checks below had not run and it passed all the same."""
    saddles = []
    for seed in range(4):
        r = dry(Colloids.uniform(8), DryingSettings(seed=seed, saddle_kick=0.0))
        assert r.status == "completed"
        assert r.stability["minimum"] == (r.second_moment < 21.4), (seed, r.second_moment,
                                                                    r.stability)
        if not r.stability["minimum"]:
            saddles.append(seed)
            assert r.stability["n_negative"] == 2 and r.stability["lowest_eigenvalue"] < -1.0
        k = dry(Colloids.uniform(8), DryingSettings(seed=seed))
        # the snub disphenoid: 18 contacts, Table 2's M_2 = 21.157 with the contacts closed
        assert k.stability["minimum"] and k.n_contacts == 18
        assert second_moment_at_contact(k.positions, k.colloids.a) == pytest.approx(21.157,
                                                                                    abs=6e-4)
    assert saddles, "no seed ended on the saddle without the kick"


def test_final_json_records_stability(tmp_path):
    import json
    dry(Colloids.uniform(5), DryingSettings(), out_dir=str(tmp_path))
    st = json.load(open(tmp_path / "final.json"))["stability"]
    assert st["minimum"] is True and st["lowest_eigenvalue"] > 0


def test_the_kick_is_tangential_with_the_rms_it_is_given():
    """``protocol._kick``: every sphere keeps its distance from the droplet centre, the
    displacement is (to first order) tangential, and its RMS over many spheres is sigma
    (within the sampling error ~ sigma / sqrt(N))."""
    from omm_colloid.protocol import _kick
    rng = np.random.default_rng(0)
    n, sigma = 20000, 1e-3
    pos = rng.normal(size=(n, 3))
    pos *= (3.0 + rng.uniform(size=n))[:, None] / np.linalg.norm(pos, axis=1)[:, None]
    q = _kick(pos, sigma, np.random.default_rng(1))
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), np.linalg.norm(pos, axis=1),
                               rtol=1e-14)
    d = q - pos
    e = pos / np.linalg.norm(pos, axis=1)[:, None]
    radial = np.abs(np.einsum("ij,ij->i", d, e))
    d2 = np.einsum("ij,ij->i", d, d)
    assert np.all(radial <= d2 / np.linalg.norm(pos, axis=1))   # second order: |d|^2 / (2 r)
    rms = np.sqrt(np.mean(d2))
    assert rms == pytest.approx(sigma, rel=5.0 / np.sqrt(n))


@pytest.mark.parametrize("law", ["fd", "volume"])
@pytest.mark.parametrize("u", [0.0, 0.04])
def test_spectrum_of_identical_spheres_displaced_together_is_the_hand_value(law, u):
    """Six identical spheres apart (the octahedron's directions, no contacts), each at
    d(R0) + u. The Hessian splits into the radial block, the law's H_u (eigenvalues k on the
    N - 1 modes with sum u = 0 and k (1 + N c) or k (1 + N c)^2 on the breathing mode), and
    the tangential one, g / r per direction with g = dU/du_i the same for all, which leaves
    2N - 3 modes once the rotations are removed: 0 at u = 0, a soft positive stiffness g / r
    when the spheres sit outside (u > 0). The finite-difference spectrum of the OpenMM
    engine's forces and the spectrum of its analytic Hessian both give it."""
    from omm_colloid.geometry import DropletState
    from omm_colloid.packing import load_reference_packing
    from omm_colloid.protocol import make_backend
    from omm_colloid.stability import spectrum
    n, R, theta = 6, 2.4, 120.0
    c = Colloids.uniform(n, theta)
    st = DropletState(R, c.a, c.theta_deg)
    b = make_backend(c, DryingSettings(law=law))
    b.set_droplet(st)
    r = st.d[0] + u
    pos = load_reference_packing(n) * r
    k = 2 * np.pi * st.cos_beta[0]
    nc = n * st.area[0] * st.cos_beta[0] / st.free_area
    breathing = k * (1 + nc) if law == "fd" else k * (1 + nc) ** 2
    g = breathing * u
    expected = np.sort(np.r_[np.full(n - 1, k), breathing, np.full(2 * n - 3, g / r)])
    np.testing.assert_allclose(hessian_spectrum(b.forces, pos), expected, atol=1e-6)
    np.testing.assert_allclose(spectrum(b.hessian(pos), pos), expected, rtol=1e-9, atol=1e-9)
