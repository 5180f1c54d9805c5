"""Are two clusters the same packing, up to rotation, reflection and relabelling?

Two ``(N, 3)`` point sets ``X`` and ``Y`` (units of a, or unit vectors) are compared by

1. a fingerprint: the sorted list of the ``N(N-1)/2`` pair distances, invariant under every
   rotation, reflection and permutation; ``fingerprint_distance = max_k |dX_k - dY_k|``;
2. an alignment: the distance

   .. math::

       \\mathrm{rmsd}(X, Y) = \\min_{Q \\in O(3),\\ \\pi \\in S_N}
       \\Big( \\frac1N \\sum_i |Q x_i - y_{\\pi(i)}|^2 \\Big)^{1/2},

   found by seeding ``Q`` from every way of matching a reference triple of X (a point, its
   nearest neighbour and its second nearest, with the origin as a fourth point) onto a triple
   of Y with similar distances (from both handednesses where the two fit alike: a triple
   coplanar with the origin), then alternating the optimal assignment
   (``scipy.optimize.linear_sum_assignment`` on squared distances) with the optimal orthogonal
   ``Q`` (Kabsch / orthogonal Procrustes without the determinant correction, so reflections
   are allowed) until the assignment is stable. The best over the seeds is kept.

Before comparing, ``center=True`` subtracts each centroid (free clusters) and ``scale_free=True``
scales each set to unit RMS distance from its centre (so a uniform compression of soft contacts
is no difference); for packings on a droplet use ``center=False`` and unit vectors (the droplet
centre is the origin). Units of ``rmsd``: those of the (scaled) input. Two sets are the same
packing when ``rmsd <= tol``, default :data:`SAME_PACKING_TOL` = 0.02 (RMS radii).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist, pdist

__all__ = ["SAME_PACKING_TOL", "PackingComparison", "compare_packings", "same_packing",
           "pair_distance_fingerprint", "compare_run", "RUN_COMPARISON_KEYS"]

#: Largest RMS deviation (in RMS radii, i.e. ~radians for unit vectors) of the same packing.
#: A simulated critical packing deviates from its ideal circle packing by ~1e-3 (soft contacts)
#: plus the free motion of rattlers in their cages; distinct packings of the same N
#: (e.g. N = 5's square pyramid and triangular bipyramid) differ by 0.1 or more.
SAME_PACKING_TOL = 0.02


@dataclass
class PackingComparison:
    """Result of :func:`compare_packings`.

    Attributes
    ----------
    rmsd : float
        Minimal RMS deviation after the best orthogonal map and relabelling. Lengths here are
        those of the prepared clusters: with ``scale_free`` (the default) in units of each
        cluster's RMS radius about its centroid (dimensionless), else in the unit of the
        positions given (a for a run's).
    max_deviation : float
        Largest ``|Q x_i - y_pi(i)|`` at that alignment (same unit as ``rmsd``).
    fingerprint_distance : float
        Largest difference of the sorted pair distances (same unit as ``rmsd``).
    permutation : ndarray of int
        ``permutation[i]`` is the point of Y matched to point i of X.
    rotation : (3, 3) ndarray
        The orthogonal ``Q`` (``det = -1`` for a reflection), acting as ``x -> Q x``.
    same : bool
        ``rmsd <= tol``.
    tol : float
    """

    rmsd: float
    max_deviation: float
    fingerprint_distance: float
    permutation: np.ndarray
    rotation: np.ndarray
    same: bool
    tol: float

    def summary(self):
        return {"same": bool(self.same), "rmsd": self.rmsd, "max_deviation": self.max_deviation,
                "fingerprint_distance": self.fingerprint_distance, "tol": self.tol,
                "reflection": bool(np.linalg.det(self.rotation) < 0)}


def _checked_positions(p, name, center, scale_free):
    """:func:`_prepare` of the argument ``name``, or ValueError (one line) where it is not the
    positions of at least 2 spheres, shape (N, 3) or (3 N,) (a (3, N) array had been read as
    other points), or they are not finite numbers (NaN had been a LinAlgError), or, scaled,
    all at one point (nothing to scale: NaN)."""
    try:
        a = np.asarray(p, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: not an array of numbers: {p!r:.60}") from None
    if not (a.ndim == 1 and a.size % 3 == 0 or a.ndim == 2 and a.shape[1] == 3) or a.size < 6:
        raise ValueError(f"{name}: need the positions of at least 2 spheres, shape (N, 3) "
                         f"or (3 N,), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        k = int(np.nonzero(~np.all(np.isfinite(a.reshape(-1, 3)), axis=1))[0][0])
        raise ValueError(f"{name}: point {k} is not finite: {a.reshape(-1, 3)[k].tolist()}")
    with np.errstate(invalid="ignore", divide="ignore"):
        x = _prepare(a, center, scale_free)
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name}: all {len(x)} points at one point: no size to scale "
                         "(scale_free=True)")
    return x


def _prepare(p, center, scale_free):
    x = np.asarray(p, dtype=float).reshape(-1, 3)
    if center:
        x = x - x.mean(axis=0)
    if scale_free:
        x = x / np.sqrt(np.mean(np.einsum("ij,ij->i", x, x)))
    return x


def pair_distance_fingerprint(pos, center=True, scale_free=True):
    """Sorted pair distances of the prepared set (invariant under O(3) and relabelling): in
    units of the RMS radius about the centroid with ``scale_free``, else of ``pos``."""
    return np.sort(pdist(_prepare(pos, center, scale_free)))


def _procrustes(x, y, svd=False):
    """Orthogonal ``Q`` minimising ``sum |Q x_i - y_i|^2`` (reflections allowed): ``u vt`` of
    the SVD ``(u, s, vt)`` of ``y^T x``; with ``svd``, ``(Q, (u, s, vt))`` (:func:`_seed_maps`
    also takes the other handedness from it)."""
    u, s, vt = np.linalg.svd(y.T @ x)
    return (u @ vt, (u, s, vt)) if svd else u @ vt


def _seed_maps(ref, tgt, seed_tol):
    """The orthogonal maps to refine from for one seed (``ref`` onto ``tgt``, 4 points each,
    the last the origin): the best fit (:func:`_procrustes`), and the best of the other
    handedness where it fits within ``seed_tol`` too. A reference triple on a great circle
    with the origin (collinear with the centroid for ``center=True``) is coplanar with it:
    then both handednesses fit and the noise alone had chosen one, the mirror image for a
    chiral packing (N = 59's Tammes packing with 1e-3 noise: rmsd 0.05 instead of 0.0016)."""
    best, (u, s, vt) = _procrustes(ref, tgt, svd=True)
    # sum |Q x - y|^2 of the other handedness exceeds the best's by 4 s_3
    e = max(float(np.sum(ref * ref) + np.sum(tgt * tgt) - 2.0 * (s[0] + s[1] - s[2])), 0.0)
    if np.sqrt(e) > seed_tol:
        return (best,)
    return best, u @ np.diag([1.0, 1.0, -1.0]) @ vt


def _refine(x, y, q, max_iter=20):
    perm = None
    for _ in range(max_iter):
        cost = cdist(x @ q.T, y, "sqeuclidean")
        _, new = linear_sum_assignment(cost)
        if perm is not None and np.array_equal(new, perm):
            break
        perm = new
        q = _procrustes(x, y[perm])
    dev = np.linalg.norm(x @ q.T - y[perm], axis=1)
    return float(np.sqrt(np.mean(dev ** 2))), float(dev.max()), perm, q


def compare_packings(pos_a, pos_b, center=True, scale_free=True, tol=SAME_PACKING_TOL,
                     n_seeds=48, seed_tol=0.15, max_seeds=4000, exclude_a=()):
    """Compare two clusters up to rotation, reflection and relabelling (see module docstring).

    Parameters
    ----------
    pos_a, pos_b : (N, 3) array_like
        The two clusters (same N; a different N is never the same packing).
    center, scale_free : bool
        Subtract the centroids; scale to unit RMS radius.
    tol : float
        ``same`` when ``rmsd <= tol``.
    exclude_a : sequence of int
        Points of X left out of the alignment after the preparation (e.g. the rattlers of a
        reference packing, free to sit anywhere in their cages): each remaining point of X is
        matched to a distinct point of Y. The fingerprint is then not defined (NaN).
    n_seeds, seed_tol, max_seeds : int, float, int
        Starting alignments: every triple of Y whose summed distance mismatch with the
        reference triple of X is below ``seed_tol``, at least the ``n_seeds`` best ones and at
        most ``max_seeds``; the search stops early at ``rmsd <= 1e-3 tol``.

    Returns
    -------
    PackingComparison

    Raises
    ------
    ValueError
        In one line naming the argument: ``center`` or ``scale_free`` not True or False;
        positions that are not those of at least 2 spheres,
        shape (N, 3) or (3 N,) (a (3, N) array is refused, not read as other points), not
        finite, or with ``scale_free`` all at one point; a ``tol`` or ``seed_tol`` below 0,
        an ``n_seeds`` or ``max_seeds`` below 1; ``exclude_a`` items that are not distinct
        indices 0..N-1 of X, or all of them.
    """
    from .ranges import flag, number_in
    # ("no" or None had been taken as given)
    center, scale_free = flag(center, "center"), flag(scale_free, "scale_free")
    x, y = (_checked_positions(p, name, center, scale_free)
            for name, p in (("pos_a", pos_a), ("pos_b", pos_b)))
    tol = number_in(tol, "tol", lo=0.0, lo_in=True)
    n_seeds = number_in(n_seeds, "n_seeds", int, 1, True)
    seed_tol = number_in(seed_tol, "seed_tol", lo=0.0, lo_in=True)
    max_seeds = number_in(max_seeds, "max_seeds", int, 1, True)   # (0 had been a TypeError)
    # each an index of X, once (9 of 5 points had been an IndexError, 0.5 taken as 0)
    excluded = [number_in(k, f"exclude_a[{i}]", int, 0, True, len(x) - 1, True)
                for i, k in enumerate(exclude_a)]
    if len(set(excluded)) < len(excluded):
        raise ValueError(f"exclude_a: a point given twice: {list(exclude_a)!r}")
    if len(y) != len(x):
        return PackingComparison(np.inf, np.inf, np.inf, np.zeros(0, int), np.eye(3), False, tol)
    fp = float(np.max(np.abs(np.sort(pdist(x)) - np.sort(pdist(y))))) if len(x) > 1 else 0.0
    if excluded:
        if len(excluded) == len(x):
            raise ValueError(f"exclude_a: leaves none of the {len(x)} points of pos_a")
        x = np.delete(x, excluded, axis=0)
        fp = float("nan")
    n = len(x)
    if n < 3:
        return _small(x, y, fp, tol)
    dx, dy, m = cdist(x, x), cdist(y, y), len(y)
    i0 = 0
    order = np.argsort(dx[i0])
    j0, k0 = int(order[1]), int(order[2])
    target = np.array([dx[i0, j0], dx[i0, k0], dx[j0, k0]])
    # mismatch of every ordered triple (i, j, k) of Y against the reference triple of X
    mis = (np.abs(dy[:, :, None] - target[0]) + np.abs(dy[:, None, :] - target[1])
           + np.abs(dy[None, :, :] - target[2]))
    ii = np.arange(m)
    mis[ii, ii, :] = np.inf
    mis[ii, :, ii] = np.inf
    mis[:, ii, ii] = np.inf
    flat = np.argsort(mis, axis=None)
    # every triple within seed_tol of the reference triple (ties of symmetric packings), and
    # at least the n_seeds best ones
    flat = flat[:max(n_seeds, int(np.sum(mis < seed_tol)))][:max_seeds]
    ref = np.vstack([x[[i0, j0, k0]], np.zeros(3)])
    best = None
    for f in flat:
        i, j, k = np.unravel_index(f, mis.shape)
        for q in _seed_maps(ref, np.vstack([y[[i, j, k]], np.zeros(3)]), seed_tol):
            res = _refine(x, y, q)
            if best is None or res[0] < best[0]:
                best = res
        if best[0] <= 1e-3 * tol:
            break
    rmsd, dmax, perm, q = best
    return PackingComparison(rmsd, dmax, fp, perm, q, rmsd <= tol, tol)


def _small(x, y, fp, tol):
    """The best of every way to match the 1 or 2 points of X to distinct points of Y (more
    than 2 where ``exclude_a`` left X fewer: only Y's first two had been tried)."""
    import itertools
    best = None
    for perm in itertools.permutations(range(len(y)), len(x)):
        perm = np.array(perm)
        q = _procrustes(x, y[perm])
        dev = np.linalg.norm(x @ q.T - y[perm], axis=1)
        r = float(np.sqrt(np.mean(dev ** 2)))
        if best is None or r < best[0]:
            best = (r, float(dev.max()), perm, q)
    return PackingComparison(best[0], best[1], fp, best[2], best[3], best[0] <= tol, tol)


def same_packing(pos_a, pos_b, **kw):
    """``compare_packings(...).same``."""
    return compare_packings(pos_a, pos_b, **kw).same


#: Keys of :func:`compare_run`'s dict, in the order of ``omm-colloid compare``'s table.
RUN_COMPARISON_KEYS = ("run", "n", "status", "second_moment", "second_moment_at_contact",
                       "min_moment", "moment_excess", "moment_excess_at_contact",
                       "same_as_min_moment", "rmsd_to_min_moment", "critical_min_angle_deg",
                       "tammes_angle_deg", "angle_deficit", "same_as_tammes", "rmsd_to_tammes",
                       "note")


def compare_run(run_dir, min_moment=None):
    """A drying run's clusters against the known packings of identical spheres.

    The final cluster (final.json ``positions``) against the minimal-second-moment cluster of
    its N (:func:`omm_colloid.minmoment.min_moment_cluster`, computed once and cached;
    N = 2..32; times r^2 for spheres of radius r): ``moment_excess = M / M_2 - 1`` and ``compare_packings`` of the free clusters
    (``center=True``, scale-free); ``moment_excess_at_contact`` is the same for the cluster
    with its soft contacts closed (final.json ``second_moment_at_contact``), the M that
    compares with M_2's touching spheres free of the soft wall's overlaps and gaps
    (~1e-4 relative). The critical packing (final.json ``critical``) against the
    best-known Tammes packing of its N shipped with the package (N = 4..60):
    ``angle_deficit = 1 - theta_min / theta_Tammes`` and ``compare_packings`` of the
    directions seen from the droplet centre (``center=False``). A comparison that does not
    apply (a run that did not complete: failed, interrupted or still running, whose
    positions are no final cluster; unequal radii; unequal contact angles for the critical
    packing, whose spheres then sit at different heights; N out of range; no critical volume)
    is None, with the reason in ``note``; ``note`` also says where a critical packing that is
    not the Tammes one is it without the reference's mobile circles (N = 5's square pyramid,
    rattlers: :func:`_mobile_note`). ``min_moment``: a callable
    ``n -> min_moment_cluster dict`` (tests, caching).

    Returns a dict with the keys :data:`RUN_COMPARISON_KEYS` (lengths in a, angles in degrees).
    Raises ValueError (one line) for a folder without a readable final.json, or one whose
    fields are damaged (:func:`_final_problem`: wrong types, positions of the wrong shape).
    """
    from .packing import load_reference_packing, min_angle_deg, reference_angle_deg
    from .output import UNENDED, check_folder_path, read_final

    fin = read_final(check_folder_path(run_dir, "run_dir"))
    if not fin:
        raise ValueError(f"{run_dir}: not a drying run (no readable final.json)")
    problem = _final_problem(fin)
    if problem:
        raise ValueError(f"{os.path.join(run_dir, 'final.json')} is damaged: {problem}")
    n, pos = fin["n_particles"], np.asarray(fin["positions"], dtype=float)
    radii, angles = fin["radii"], fin["contact_angles_deg"]
    out = dict.fromkeys(RUN_COMPARISON_KEYS)
    out.update(run=run_dir, n=n, status=fin.get("status"), second_moment=fin.get("second_moment"),
               second_moment_at_contact=fin.get("second_moment_at_contact"))
    notes = []
    if len(set(radii)) > 1:
        out["note"] = "unequal radii: the known packings are for identical spheres"
        return out
    if min_moment is None:
        from .minmoment import MAX_N, min_moment_cluster as min_moment
    else:
        from .minmoment import MAX_N
    m = out["second_moment"]
    ended = out["status"] == "completed"     # failed, interrupted, running: no final cluster
    if not ended:
        from .protocol import resume_problem
        notes.append(f"run {out['status']}: no final cluster to compare"
                     + (" (dry --resume DIR finishes it)"   # (only where it can)
                        if out["status"] in UNENDED
                        and resume_problem(run_dir, fin) is None else ""))
    elif n > MAX_N:
        notes.append(f"no minimal-moment cluster beyond N = {MAX_N}")
    elif m is None or not np.all(np.isfinite(pos)):
        notes.append("no final second_moment" if m is None else
                     "final positions not finite (null or NaN)")
    else:
        ref = min_moment(n)
        m2 = ref["second_moment"] * radii[0] ** 2    # computed for unit spheres
        c = compare_packings(pos, ref["positions"], center=True, scale_free=True)
        mc = out["second_moment_at_contact"]
        out.update(min_moment=m2, moment_excess=m / m2 - 1.0,
                   moment_excess_at_contact=None if mc is None else mc / m2 - 1.0,
                   same_as_min_moment=bool(c.same), rmsd_to_min_moment=c.rmsd)
    crit = fin.get("critical")
    angle = reference_angle_deg(n)
    if crit is None:
        notes.append("no critical volume" + ("" if ended else " yet"))
    elif len(set(angles)) > 1:
        notes.append("mixed contact angles: the critical packing is not a Tammes packing")
    elif angle is None:
        notes.append("no best-known Tammes packing of this N shipped (4..60)")
    else:
        cpos = np.asarray(crit["positions"], dtype=float)
        c = compare_packings(load_reference_packing(n), cpos, center=False)
        theta = min_angle_deg(cpos)
        out.update(critical_min_angle_deg=theta, tammes_angle_deg=angle,
                   angle_deficit=1.0 - theta / angle, same_as_tammes=bool(c.same),
                   rmsd_to_tammes=c.rmsd)
        if not c.same:
            notes.extend(_mobile_note(n, cpos))
    out["note"] = "; ".join(notes) or None
    return out


def _mobile_note(n, cpos):
    """``[note]`` where the critical packing ``cpos`` is the best-known Tammes packing of its
    N but for the reference's mobile circles (rattlers, N = 5's circles in slots: free to sit
    elsewhere, so another packing as good; e.g. N = 5's square pyramid against the shipped
    bipyramid, rmsd 0.32 with them, 0.003 without), else ``[]``."""
    from .packing import load_reference_packing
    from .rigidity import rigidity
    ref = load_reference_packing(n)
    mobile = rigidity(ref).mobile
    if not mobile:
        return []
    c = compare_packings(ref, cpos, center=False, exclude_a=mobile)
    if not c.same:
        return []
    k = len(mobile)
    return [f"critical packing: the Tammes packing but for its {k} mobile circle"
            f"{'s' * (k != 1)}, which sit elsewhere (rmsd {c.rmsd:.4f} without them)"]


def _is_number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_positions(v, n):
    """``v`` is ``n`` x 3 coordinates (null for a NaN, as :func:`~omm_colloid.output.json_text`
    writes it)."""
    try:
        return np.asarray(v, dtype=float).shape == (n, 3)
    except (TypeError, ValueError):
        return False


def _final_problem(fin):
    """What makes a final.json (read as ``fin``) unusable by :func:`compare_run`, in a few
    words, or None: a field missing (n_particles, radii, contact_angles_deg, positions), a
    sphere count that is not a positive integer, radii or contact angles that are not that
    many numbers a run takes (:func:`~omm_colloid.output.final_spheres_problem`), positions
    (final or critical) that are not N x 3 numbers (the final ones may be null), final ones
    all at one point, critical ones not finite or at the droplet centre (they are
    directions), a critical that is not an object or null, a status that is not a string, a
    second moment that is not a finite number or null."""
    from .output import final_spheres_problem
    missing = [k for k in ("n_particles", "radii", "contact_angles_deg", "positions")
               if k not in fin]
    if missing:
        return f"no {', '.join(missing)}"
    n = fin["n_particles"]
    if not (isinstance(n, int) and not isinstance(n, bool) and n > 0):
        return f"n_particles: not a positive integer: {n!r}"
    problem = final_spheres_problem(fin, n)
    if problem:
        return problem
    if fin["positions"] is not None:
        if not _is_positions(fin["positions"], n):
            return f"positions: not {n} x 3 numbers"
        p = np.asarray(fin["positions"], dtype=float)
        if np.all(np.isfinite(p)) and not np.any(np.ptp(p, axis=0)):
            return f"positions: all {n} spheres at one point {fin['positions'][0]!r}"
    if not isinstance(fin.get("status"), (str, type(None))):
        return f"status: not a string: {fin['status']!r}"
    for key in ("second_moment", "second_moment_at_contact"):   # (a run writes NaN as null:
        v = fin.get(key)                                         # Infinity had been "+inf%")
        if v is not None and not (_is_number(v) and math.isfinite(v)):
            return f"{key}: not a finite number: {v!r}"
    crit = fin.get("critical")
    if crit is not None and not isinstance(crit, dict):
        return f"critical: not an object or null: {crit!r}"
    if crit is not None:
        if not _is_positions(crit.get("positions"), n):
            return f"critical positions: not {n} x 3 numbers"
        r = np.linalg.norm(np.asarray(crit["positions"], dtype=float), axis=1)
        bad = np.nonzero(~(r > 0) | ~np.isfinite(r))[0]     # (NaN too)
        if len(bad):
            k = int(bad[0])
            return (f"critical positions: sphere {k} at {crit['positions'][k]!r}, "
                    + ("not a number" if not np.isfinite(r[k]) else "the droplet centre"))
    return None
