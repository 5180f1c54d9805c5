"""Descriptors of a cluster of spheres: second moment, contacts, angles, shape distance.

Positions are ``(N, 3)`` arrays in units of ``a``; nothing here is O(N^2) in memory except
where a dense matrix is asked for explicitly (pairs come from ``scipy.spatial.cKDTree``).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["CONTACT_TOLERANCE", "second_moment", "contact_pairs", "max_overlap",
           "min_angle_deg", "shape_distance", "overlap_and_contacts", "load_reference_packing",
           "reference_angle_deg", "close_contacts", "is_rigid"]

#: Two spheres are in contact when their centre distance is below ``(1 + tol) (a_i + a_j)``.
#: 1 % of d0: where the excluded-volume force is cut off (forces.py; ~2e-4 gamma_D a at a 0.1 %
#: gap), far below the capillary forces of a packed cluster; contacts under load sit within 0.5 %.
CONTACT_TOLERANCE = 0.01


def _positions(pos, name="pos"):
    """``pos`` as a float ``(N, 3)`` array; ValueError (one line naming ``name`` and the
    shape) for another shape: a ``(3, N)`` array had been read as three points in N
    dimensions (a second moment, contacts and angles of no meaning, without an error), a
    ``(3 N,)`` one had been a NumPy einsum error."""
    p = np.asarray(pos, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        hint = " (a (3, N) array? give its transpose)" if p.ndim == 2 and p.shape[0] == 3 else ""
        raise ValueError(f"{name}: need positions of shape (N, 3), got shape {p.shape}{hint}")
    return p


def second_moment(pos):
    """``M = sum_i |r_i - r_0|^2``, ``r_0`` the centroid (units of a^2), summed, not averaged.

    The paper's M (identical spheres) is about the centre of mass, which is the centroid there.
    For spheres of other sizes this stays the unweighted sum about the centroid (what the
    minimal-moment tables rank), not a mass-weighted moment."""
    p = _positions(pos)
    c = p - p.mean(axis=0)
    return float(np.einsum("ij,ij->", c, c))


def second_moment_at_contact(pos, radii, tol=CONTACT_TOLERANCE):
    """M of the same shape with its contacts closed: ``M (mean_c d0_ij / r_ij)^2`` over the
    contact pairs (:func:`contact_pairs`), a^2; nan without contacts. The soft excluded volume
    leaves loaded contacts slightly open or overlapped (Evolver engine: 2.008 a at 150 deg,
    where the contacts carry < 0.003 gamma_D a, so the tetrahedron's M is 6.048; 1.9989 a
    at 90 deg, M 5.9934); this separates that from a difference in the packing itself. The
    cluster is scaled about its centroid, so the scaled contacts touch on average."""
    p = _positions(pos)
    cand, dist, d0 = _pairs(p, radii, tol)
    touching = _touching(dist, d0, tol)
    if not np.any(touching):
        return float("nan")
    return second_moment(p) * float(np.mean(d0[touching] / dist[touching])) ** 2


#: Up to this many particles pairs are found by dense distances (all N(N-1)/2; cheaper than
#: building a cKDTree, ~25 us at N = 9), above it by a cKDTree (O(N) for a packing).
DENSE_MAX = 64


def _all_pairs(p):
    """All index pairs ``i < j`` and their squared distances (dense; small N only)."""
    i, j = np.triu_indices(len(p), 1)
    d = p[i] - p[j]
    return i, j, np.einsum("ij,ij->i", d, d)


def _candidate_pairs(p, cutoff):
    """Index pairs ``(i, j)``, i < j, of points closer than ``cutoff`` (dense or cKDTree)."""
    if len(p) <= DENSE_MAX:
        i, j, d2 = _all_pairs(p)
        near = d2 < cutoff * cutoff
        return np.stack([i[near], j[near]], axis=1)
    return cKDTree(p).query_pairs(cutoff, output_type="ndarray")


def _pairs(pos, radii, tol):
    p = np.asarray(pos, dtype=float)
    r = np.asarray(radii, dtype=float) * np.ones(len(p))
    cand = _candidate_pairs(p, 2.0 * r.max() * (1.0 + tol))
    if len(cand) == 0:
        return cand.reshape(0, 2), np.zeros(0), np.zeros(0)
    dist = np.linalg.norm(p[cand[:, 0]] - p[cand[:, 1]], axis=1)
    d0 = r[cand[:, 0]] + r[cand[:, 1]]
    return cand, dist, d0


def _touching(dist, d0, tol):
    """Which of the pairs (centre distances ``dist``, contact distances ``d0``) are in contact:
    ``dist < (1 + tol) d0`` (:data:`CONTACT_TOLERANCE`); the one place of that test."""
    return dist < (1.0 + tol) * d0


def _largest_overlap(dist, d0):
    """``max(0, 1 - dist / d0)`` over the pairs (at least one), as a fraction of d0."""
    return float(max(0.0, np.max(1.0 - dist / d0)))


def overlap_and_contacts(pos, radii, tol=CONTACT_TOLERANCE):
    """``(max_overlap(pos, radii), len(contact_pairs(pos, radii, tol)))`` from one neighbour search.

    The per-frame numbers of a drying; one cKDTree instead of two.
    """
    cand, dist, d0 = _pairs(_positions(pos), radii, tol)
    if len(dist) == 0:
        return 0.0, 0
    return _largest_overlap(dist, d0), int(np.count_nonzero(_touching(dist, d0, tol)))


def contact_pairs(pos, radii, tol=CONTACT_TOLERANCE):
    """Index pairs ``(i, j)``, i < j, whose centre distance is below ``(1 + tol) (a_i + a_j)``."""
    cand, dist, d0 = _pairs(_positions(pos), radii, tol)
    return cand[_touching(dist, d0, tol)]


def max_overlap(pos, radii):
    """Largest overlap ``max(0, 1 - r_ij / d0_ij)`` over all pairs, as a fraction of d0."""
    cand, dist, d0 = _pairs(_positions(pos), radii, 0.0)
    if len(dist) == 0:
        return 0.0
    return _largest_overlap(dist, d0)


def min_angle_deg(pos):
    """Smallest angle between two particle directions seen from the origin (degrees).

    On a droplet centred at the origin this is the angular separation of the circle packing.
    """
    p = _positions(pos)
    u = p / np.linalg.norm(p, axis=1)[:, None]
    if len(u) <= DENSE_MAX:
        chord = float(np.sqrt(np.min(_all_pairs(u)[2])))
    else:
        dist, _ = cKDTree(u).query(u, k=2)
        chord = float(np.min(dist[:, 1]))
    return float(np.rad2deg(2.0 * np.arcsin(min(1.0, chord / 2.0))))


def _kabsch_rmsd(x, y):
    """RMSD between centred point sets after the best rotation or reflection (same labels)."""
    h = x.T @ y
    s = np.linalg.svd(h, compute_uv=False)
    e = np.einsum("ij,ij->", x, x) + np.einsum("ij,ij->", y, y) - 2.0 * s.sum()
    return float(np.sqrt(max(e, 0.0) / len(x)))


def shape_distance(pos_a, pos_b, scale_free=True):
    """Distance between two labelled clusters up to translation, rotation and reflection.

    With ``scale_free`` both are first scaled to unit RMS radius, so a uniform compression of the
    soft contacts does not count as a change of packing. Units: a (or RMS radii if scale-free).
    """
    x, y = _positions(pos_a, "pos_a"), _positions(pos_b, "pos_b")
    if x.shape != y.shape:   # (another N had been a NumPy broadcast error)
        raise ValueError(f"pos_a, pos_b: {len(x)} and {len(y)} spheres: the same labelled "
                         "spheres are needed (compare_packings relabels)")
    x, y = x - x.mean(axis=0), y - y.mean(axis=0)
    if scale_free:
        x = x / np.sqrt(np.mean(np.einsum("ij,ij->i", x, x)))
        y = y / np.sqrt(np.mean(np.einsum("ij,ij->i", y, y)))
    return _kabsch_rmsd(x, y)


def close_contacts(pos, radii, tol=CONTACT_TOLERANCE, iterations=20, rtol=1e-12):
    """The configuration nearest ``pos`` in which every contact pair (:func:`contact_pairs`)
    is at exactly ``d0 = a_i + a_j``; a.

    Gauss-Newton on the residuals ``|r_i - r_j| - d0_ij``, each step the least-squares step of
    least norm (sparse LSQR, O(N) for a packing), so no sphere moves much more than the
    contacts are off (a floppy packing's free modes are not driven) and a rigid one becomes
    the hard-sphere packing of its contact graph. Unlike :func:`second_moment_at_contact`'s
    uniform scaling, this also removes *non-uniform* compression of soft contacts: the
    Evolver engine's loaded contacts close unevenly as the droplet shrinks (overlaps
    1.1e-3 -> 1.6e-3 of d0 at 30 deg), a scale-free shape change of ~1e-3 with the packing
    itself unchanged. A gap within ``tol`` is closed
    too: a contact that opens by less than that is not a change here. Stops when the largest
    residual is below ``rtol * max d0`` or after ``iterations`` steps."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.linalg import lsqr
    p = np.array(_positions(pos), dtype=float)   # (a copy: moved below)
    cand, dist, d0 = _pairs(p, radii, tol)
    touching = _touching(dist, d0, tol)
    if not np.any(touching):
        return p
    (i, j), d0 = cand[touching].T, d0[touching]
    m, n = len(i), len(p)
    rows = np.repeat(np.arange(m), 6)
    for _ in range(iterations):
        d = p[i] - p[j]
        r = np.linalg.norm(d, axis=1)
        res = r - d0
        if np.max(np.abs(res)) < rtol * np.max(d0):
            break
        e = d / r[:, None]
        cols = np.concatenate([3 * i[:, None] + np.arange(3), 3 * j[:, None] + np.arange(3)],
                              axis=1).ravel()
        jac = coo_matrix((np.concatenate([e, -e], axis=1).ravel(), (rows, cols)),
                         shape=(m, 3 * n)).tocsr()
        p -= lsqr(jac, res, atol=1e-14, btol=1e-14, iter_lim=50 * n)[0].reshape(n, 3)
    return p


def is_rigid(pos, radii, tol=CONTACT_TOLERANCE, rtol=1e-8):
    """True when the cluster's contact network (pairs within ``tol`` of d0) is infinitesimally
    rigid in 3D: no motion but the rigid-body ones keeps every contact distance to first order.

    Rigidity matrix: one row per contact ``ij``, ``(r_i - r_j)`` in particle ``i``'s three
    columns and ``-(r_i - r_j)`` in ``j``'s (``3N`` columns); rigid when its rank is ``3N - 6``
    (``3N - 5`` for N = 2, collinear), singular values counted above ``rtol`` times the largest.
    The tetrahedron, octahedron, triangular and pentagonal bipyramids are rigid; the square
    pyramid (8 contacts for 3N - 6 = 9; its square folds, the path to the bipyramid) and any
    cluster with a rattler are not. Dense SVD, O(N^3): for the small clusters of an end test."""
    p = _positions(pos)
    n = len(p)
    if n < 2:
        return True
    i, j = contact_pairs(p, radii, tol).T
    need = 3 * n - (5 if n == 2 else 6)
    if len(i) < need:
        return False
    m = np.zeros((len(i), 3 * n))
    d = p[i] - p[j]
    rows = np.arange(len(i))
    for k in range(3):
        m[rows, 3 * i + k] = d[:, k]
        m[rows, 3 * j + k] = -d[:, k]
    sv = np.linalg.svd(m, compute_uv=False)
    return int(np.sum(sv > rtol * sv[0])) >= need


def _tammes_dir():
    from importlib import resources
    return resources.files("omm_colloid.data.tammes")


def _whole(n):
    """``n`` as an int; ValueError (one line) unless a whole number (4.5 had been N = 4's
    packing and angle, "x" an unnamed ``int()`` error)."""
    from .ranges import number_in
    return number_in(n, "n (spheres)", int)


def load_reference_packing(n):
    """Best-known Tammes packing of ``n`` circles (unit vectors), shipped with the package.

    Sources: Lai, Yue, Hao, Glover & Lv, Computers & Operations Research 151, 106121 (2023)
    for N = 6..60; Hardin, Sloane & Smith, Tables of spherical codes, for N = 4, 5
    (see ``omm_colloid/data/tammes/README.md``). KeyError for another whole ``n``,
    ValueError (one line) for one that is not a whole number.
    """
    n = _whole(n)
    f = _tammes_dir().joinpath(f"tammes_N{n:03d}.xyz")
    if not f.is_file():
        raise KeyError(f"no reference packing for N={n} (available: 4..60)")
    return np.loadtxt(str(f), comments="#")


def reference_angle_deg(n):
    """Best-known minimal angular separation of ``n`` circles (degrees), or None where none
    is shipped; ValueError (one line) for an ``n`` that is not a whole number."""
    n = _whole(n)
    f = _tammes_dir().joinpath("angles_N004-060.txt")
    for line in f.read_text().splitlines():
        if line.startswith("#") or not line.strip():
            continue
        k, ang = line.split()[:2]
        if int(k) == n:
            return float(ang)
    return None
