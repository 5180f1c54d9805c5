"""Force balance and rearrangement modes of a critical packing (Lauga & Brenner, Table 1).

At the critical volume every particle ``i`` sits at the unit direction ``e_i`` (seen from the
droplet centre). Just below ``V_c`` the capillary force is radial, ``F_i e_i``, and it must be
balanced by contact forces along ``e_i - e_j`` (the paper's eq. (equilibrium)):

.. math::

    F_i \\mathbf e_i + \\sum_{j \\in C(i)} f_{ij} (\\mathbf e_i - \\mathbf e_j) = 0,
    \\qquad i = 1..N,

``f_ij = f_ji`` (one unknown per contact, positive when it pushes i and j apart; units of
gamma_D a, but only ranks matter here). Unknowns: ``N`` magnitudes ``F_i`` and ``n_c`` contact
magnitudes; ``3N`` equations. Written ``A x = 0`` with the compatibility (equilibrium) matrix
``A`` of shape ``(3N, N + n_c)``.

Counts (:func:`rigidity`):

- ``n_s = dim ker A``: independent equilibrium states (self-stresses).
- ``n_f``: the number of ``F_i`` that can be chosen independently = the rank of the projection of
  ``ker A`` onto the F-components (paper: "the rank of the compatibility matrix").
  ``sum_i F_i e_i = 0`` gives ``n_f <= N - 3``.
- ``n_m = 2N - 2 + n_f - n_c``: admissible rearrangement modes (the paper's count).
- ``n_d``: continuous freedoms of the circle packing, from the kinematic side: tangent
  displacements ``t_i`` (``t_i . e_i = 0``) that keep every contact angle to first order,
  ``e_j . t_i + e_i . t_j = 0``, minus the 3 rotations. With the rigidity matrix ``Rm``
  (``n_c x 2N``, tangent coordinates): ``n_d = 2N - 3 - rank(Rm)``.

  ``A`` is the transpose of the rigidity matrix of the framework "contact bars + radial bars to
  the centre", so ``ker A^T`` = the contact-preserving tangent motions and ``n_s = n_c - rank(Rm)``.
  Hence ``n_m = 1 + n_d - (n_s - n_f)``: the paper's empirical ``n_m = 1 + n_d`` holds exactly
  when no self-stress has all ``F_i = 0``. :attr:`Rigidity.check` tests it with ``n_d`` computed
  independently of ``n_f``.
- ``rattlers``: particles with no load-bearing contact, a contact being load-bearing when its
  ``f_ij`` is non-zero in some self-stress (includes particles with no contact at all).
- ``mobile``: particles that move with respect to the rigid backbone in a contact-preserving
  motion (the paper's "free to rattle"; N = 5 has none of the first kind but two of this):
  the backbone is the largest set of particles whose pairwise angles are unchanged by every
  first-order motion; ``freedoms[i]`` is 2 (free), 1 (in a slot) or 0 (moves only together
  with other mobile particles) with all other particles held fixed.

Ranks count singular values above :data:`RANK_TOLERANCE`; a contact (or an F_i, or a pair
angle under a flex) counts as non-zero on a subspace when its projection exceeds it too.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

__all__ = ["PACKING_ANGLE_TOLERANCE", "RANK_TOLERANCE", "JAM_TOLERANCE", "jam_residual",
           "unit_directions", "packing_contacts", "equilibrium_matrix", "rigidity_matrix",
           "Rigidity", "rigidity"]

#: Two circles of a packing given by unit vectors touch when their angular separation is within
#: ``(1 + tol)`` of the packing's minimal separation. The reference (Tammes) files have 12
#: digits: touching pairs sit within 4e-11 of the minimum, the nearest non-touching pair of
#: N = 4..29 at 4.3e-7 (N = 28), so 1e-9 separates them for every N.
PACKING_ANGLE_TOLERANCE = 1e-9

#: Singular-value threshold of every rank (the matrices have O(1) entries). The reference
#: packings (12 digits) give exact zeros below 1e-10; the simulated critical packings of
#: N = 4..29 give zeros below 1e-15 and their smallest non-zero singular value is 4e-2, so
#: the counts do not depend on this value over many decades.
RANK_TOLERANCE = 1e-7


def unit_directions(pos):
    """Unit vectors ``e_i = r_i / |r_i|`` from the droplet centre (the origin); ValueError
    (one line) for positions not of shape (N, 3) (a (3, N) array had been a NumPy broadcast
    error) or one at the origin (no direction: NaN had been taken for it)."""
    from .packing import _positions
    p = _positions(pos, "directions")
    norm = np.linalg.norm(p, axis=1)
    if not np.all(norm > 0.0):
        k = int(np.flatnonzero(~(norm > 0.0))[0])
        raise ValueError(f"directions: sphere {k} is at the droplet centre (or not finite): "
                         f"{p[k].tolist()}, no direction")
    return p / norm[:, None]


def _angles(e):
    c = np.clip(e @ e.T, -1.0, 1.0)
    return np.arccos(c)


def packing_contacts(directions, tol=PACKING_ANGLE_TOLERANCE):
    """Contacts of a circle packing of equal circles given by its directions.

    Pairs ``(i, j)``, ``i < j``, whose angle ``theta_ij <= (1 + tol) min_kl theta_kl``
    (circles of equal angular radius touch at the minimal separation). Returns ``(n_c, 2)`` ints.
    """
    e = unit_directions(directions)
    th = _angles(e)
    iu = np.triu_indices(len(e), 1)
    t = th[iu]
    keep = t <= (1.0 + tol) * t.min()
    return np.stack([iu[0][keep], iu[1][keep]], axis=1).astype(int)


def equilibrium_matrix(directions, pairs, centres=None):
    """Compatibility matrix ``A`` (``3N x (N + n_c)``) of ``F_i e_i + sum_j f_ij (e_i - e_j) = 0``.

    Column ``i < N`` holds ``e_i`` in the rows of particle i; column ``N + k`` for contact
    ``(i, j)`` holds ``e_i - e_j`` in the rows of i and ``e_j - e_i`` in those of j. With
    ``centres`` (N, 3; a cluster in 3D) the contact columns hold the unit centre line
    ``(r_i - r_j) / |r_i - r_j|`` instead.
    """
    e = unit_directions(directions)
    n, pairs = len(e), np.asarray(pairs, dtype=int).reshape(-1, 2)
    A = np.zeros((3 * n, n + len(pairs)))
    for i in range(n):
        A[3 * i:3 * i + 3, i] = e[i]
    for k, (i, j) in enumerate(pairs):
        if centres is None:
            line = e[i] - e[j]
        else:
            line = np.asarray(centres[i], float) - np.asarray(centres[j], float)
            line = line / np.linalg.norm(line)
        A[3 * i:3 * i + 3, n + k] = line
        A[3 * j:3 * j + 3, n + k] = -line
    return A


def _tangent_basis(e):
    """Two orthonormal tangent vectors per direction, shape ``(N, 2, 3)``."""
    ref = np.where(np.abs(e[:, [0]]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(e, ref)
    t1 /= np.linalg.norm(t1, axis=1)[:, None]
    t2 = np.cross(e, t1)
    return np.stack([t1, t2], axis=1)


def rigidity_matrix(directions, pairs):
    """First-order contact constraints on the sphere, ``n_c x 2N`` in tangent coordinates.

    Row of contact ``(i, j)``: ``d(e_i . e_j) = e_j . t_i + e_i . t_j`` for tangent
    displacements ``t_i = sum_a x_ia T_ia`` (``T`` from an orthonormal tangent basis).
    """
    e = unit_directions(directions)
    T = _tangent_basis(e)
    pairs = np.asarray(pairs, dtype=int).reshape(-1, 2)
    Rm = np.zeros((len(pairs), 2 * len(e)))
    for k, (i, j) in enumerate(pairs):
        Rm[k, 2 * i:2 * i + 2] = T[i] @ e[j]
        Rm[k, 2 * j:2 * j + 2] = T[j] @ e[i]
    return Rm, T


def _null_space(M, rtol, scale=None):
    """Orthonormal basis of the numerical null space (columns) and the rank."""
    if M.size == 0:
        return np.eye(M.shape[1]), 0
    _, s, vt = np.linalg.svd(M)
    ref = scale if scale is not None else (s[0] if len(s) else 1.0)
    rank = int(np.sum(s > rtol * ref))
    return vt[rank:].T, rank


def _rank(M, rtol, scale=1.0):
    if M.size == 0:
        return 0
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > rtol * scale))


@dataclass
class Rigidity:
    """Counts of one packing (see the module docstring for every definition)."""

    n: int
    n_c: int
    n_f: int
    n_s: int
    n_m: int
    n_d: int
    rattlers: list = field(default_factory=list)
    mobile: list = field(default_factory=list)
    freedoms: list = field(default_factory=list)
    min_angle_deg: float = 0.0
    pairs: list = field(default_factory=list)

    @property
    def check(self):
        """The paper's relation ``n_m = 1 + n_d``."""
        return self.n_m == 1 + self.n_d

    def summary(self):
        """JSON-ready dict (no pair list)."""
        d = asdict(self)
        d.pop("pairs")
        d["check"] = self.check
        return d


def _backbone(e, K, T, rtol):
    """Largest set of particles whose pairwise angles no flex in ``K`` (2N x k) changes."""
    n = len(e)
    if K.shape[1] == 0:
        return list(range(n))
    rigid = np.eye(n, dtype=bool)
    for i in range(n):
        for j in range(i + 1, n):
            g = np.zeros(2 * n)
            g[2 * i:2 * i + 2] = T[i] @ e[j]
            g[2 * j:2 * j + 2] = T[j] @ e[i]
            rigid[i, j] = rigid[j, i] = np.linalg.norm(g @ K) <= rtol
    best = []
    for i in np.argsort(-rigid.sum(axis=1), kind="stable"):
        clique = [i]
        for j in np.argsort(-rigid.sum(axis=1), kind="stable"):
            if j != i and all(rigid[j, k] for k in clique):
                clique.append(j)
        if len(clique) > len(best):
            best = clique
    return sorted(int(x) for x in best)


def _checked_pairs(pairs, n):
    """``pairs`` as an ``(n_c, 2)`` int array; ValueError (one line) unless each is two
    distinct sphere indices 0..n-1 (99 of 9 spheres had been an IndexError, 1.5 taken as 1)."""
    try:
        p = np.asarray(pairs, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"pairs: not an array of sphere indices: {pairs!r:.60}") from None
    if p.size and (p.ndim != 2 or p.shape[1] != 2):
        raise ValueError(f"pairs: need shape (n_c, 2), got shape {p.shape}")
    p = p.reshape(-1, 2)
    bad = ~(np.isfinite(p) & (p == np.round(p)) & (p >= 0) & (p < n)).all(axis=1) \
        | (p[:, 0] == p[:, 1])
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(f"pairs[{k}]: {p[k].tolist()} is not two distinct sphere indices "
                         f"0..{n - 1}")
    return p.astype(int)


def rigidity(directions, pairs=None, tol=PACKING_ANGLE_TOLERANCE, rank_tol=RANK_TOLERANCE):
    """Contacts, independent forces, modes and rattlers of a packing on the sphere.

    Parameters
    ----------
    directions : (N, 3) array
        Particle positions or directions from the droplet centre (normalised here).
    pairs : (n_c, 2) int array, optional
        Contacts; default :func:`packing_contacts` with ``tol``.
    tol : float
        Relative angular tolerance of :func:`packing_contacts`.
    rank_tol : float
        Relative singular-value threshold of every rank.

    Returns
    -------
    Rigidity
    """
    from .ranges import number_in
    e = unit_directions(directions)
    n = len(e)
    tol = number_in(tol, "tol", lo=0.0, lo_in=True)   # (-1 had found no contact, silently)
    rank_tol = number_in(rank_tol, "rank_tol", lo=0.0)
    pairs = packing_contacts(e, tol) if pairs is None else _checked_pairs(pairs, n)
    nc = len(pairs)
    A = equilibrium_matrix(e, pairs)
    # every column has norm 1 (F) or |e_i - e_j| sqrt(2) (contacts): scale-free threshold
    Z, _ = _null_space(A, rank_tol, scale=1.0)
    n_s = Z.shape[1]
    n_f = _rank(Z[:n], rank_tol) if n_s else 0
    n_m = 2 * n - 2 + n_f - nc
    load = np.linalg.norm(Z[n:], axis=1) > rank_tol if n_s else np.zeros(nc, bool)
    bearing = np.zeros(n, bool)
    for (i, j), ld in zip(pairs, load):
        if ld:
            bearing[i] = bearing[j] = True
    Rm, T = rigidity_matrix(e, pairs)
    K, rank_r = _null_space(Rm, rank_tol, scale=1.0) if nc else (np.eye(2 * n), 0)
    n_d = 2 * n - 3 - rank_r
    backbone = _backbone(e, K, T, rank_tol) if n_d > 0 else list(range(n))
    mobile = [i for i in range(n) if i not in backbone]
    freedoms = []
    for m in mobile:
        rows = np.any(pairs == m, axis=1)
        freedoms.append(2 - _rank(Rm[rows][:, 2 * m:2 * m + 2], rank_tol))
    th = _angles(e)[np.triu_indices(n, 1)]
    return Rigidity(n=n, n_c=nc, n_f=int(n_f), n_s=int(n_s), n_m=int(n_m), n_d=int(n_d),
                    rattlers=[int(i) for i in np.flatnonzero(~bearing)], mobile=mobile,
                    freedoms=[int(f) for f in freedoms],
                    min_angle_deg=float(np.rad2deg(th.min())), pairs=pairs.tolist())


#: :func:`jam_residual` below this: the contacts hold the cluster. The balance is either exact
#: (a solution exists: residuals of 1e-16 on every jammed frame of the Evolver and OpenMM runs)
#: or off by at least ~1e-5 (N = 9 at 90 deg, Evolver, whose packing never closed), mostly 1e-2.
JAM_TOLERANCE = 1e-6


def jam_residual(positions, radii=1.0, tol=None, centre=None):
    """How far the contacts of a cluster are from holding it against a pull toward its centre.

    The statics behind the critical volume (the paper's eq. (equilibrium), with sign
    constraints and the contacts of the 3D cluster): each sphere ``i`` is pulled toward the
    centre ``c`` (default: the centroid of ``positions``) with ``F_i >= 0`` along
    ``e_i = (r_i - c) / |r_i - c|``; each contact (centre distance below ``(1 + tol)
    (a_i + a_j)``, ``tol`` default :data:`~omm_colloid.packing.CONTACT_TOLERANCE`) pushes its
    spheres apart with ``f_ij >= 0`` along ``n_ij = (r_i - r_j) / |r_i - r_j|``:

    .. math::

        -F_i \\mathbf e_i + \\sum_{j \\in C(i)} f_{ij} \\mathbf n_{ij} = 0,
        \\qquad F_i, f_{ij} \\ge 0, \\qquad \\sum_i F_i = 1.

    Returns the least force imbalance ``min |A x|`` (non-negative least squares; in units of
    the total pull, dimensionless): 0 when the contacts can carry an inward pull, i.e. the
    cluster jammed around the droplet, as at and below the critical volume; of order 1e-2..1
    for a loose cluster, whose spheres the pull can still move. It does not depend on the
    size of the capillary force, so it is the same test at every contact angle. Counting
    (torques vanish identically: every force is central or along a centre line): ``N + n_c``
    unknowns, fixed only up to their scale, against ``3N - 3`` equations, so balance needs
    ``n_c >= 2N - 2`` contacts among the loaded spheres (the tetrahedron's 6 at N = 4), and
    the signs decide.
    """
    from scipy.optimize import nnls

    from .packing import CONTACT_TOLERANCE, contact_pairs

    p = np.asarray(positions, dtype=float)
    n = len(p)
    pairs = contact_pairs(p, radii, CONTACT_TOLERANCE if tol is None else tol)
    if n < 2 or len(pairs) == 0:
        return 1.0
    c = p.mean(axis=0) if centre is None else np.asarray(centre, dtype=float)
    A = equilibrium_matrix(p - c, pairs, centres=p)
    A[:, :n] *= -1.0        # the pulls point inward: -F_i e_i with F_i >= 0
    w = 1e3   # weight of the normalisation row sum_i F_i = 1 (exact where a balance exists)
    row = np.r_[np.ones(n), np.zeros(len(pairs))]
    x, _ = nnls(np.vstack([A, w * row]), np.r_[np.zeros(3 * n), w])
    total = x[:n].sum()
    return float(np.linalg.norm(A @ x) / total) if total > 0 else 1.0
