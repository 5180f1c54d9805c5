r"""The critical packing: dry down to the critical volume, with restarts against kinetic traps.

Above the critical volume ``V_c`` the spheres feel no capillary force; they are pushed around
only by their excluded volume as the droplet shrinks: sphere i sits at ``d_i(R) e_i``
(:mod:`omm_colloid.geometry`, ``e_i`` a unit vector) and two spheres touch when
``|d_i e_i - d_j e_j| = a_i + a_j``, i.e. when the angle between their directions reaches

.. math::

    \cos t_{ij}(R) = \frac{d_i^2 + d_j^2 - (a_i + a_j)^2}{2 d_i d_j}

(for identical spheres ``t = 2 psi``, ``psi = asin(a / d)`` the circle of influence, so the
packing is a packing of equal circles on the sphere; for unequal spheres at unequal depths it
is not exactly ``psi_i + psi_j``). ``V_c`` is reached when they jam and one sphere must leave
the interface: the critical packing is a jammed packing, and for identical spheres the best it
can be is the best-known Tammes packing (``omm_colloid/data/tammes``). A deterministic
compression from random positions can jam in a worse packing (a kinetic trap).

What :func:`critical_packing` does, with one parameter set for every N, size and contact angle
(:class:`CriticalSettings`):

1. **Drying.** :func:`omm_colloid.protocol.dry` with ``stop_at_critical=True`` and a tangential
   ``shake`` (random kicks of RMS ``shake`` a before every relaxation above ``V_c``: thermal
   agitation that lets the spheres escape loose jams). The protocol's critical frame is the
   first volume step at which ``max_i |u_i| > 10^-3 a``.
2. **Refinement to the continuous ramp (dv -> 0).** A volume step ``dv`` moves the droplet radius
   by about ``dv / 3`` and the contact angle ``t`` by about as much, so the critical frame is
   compressed by up to ``~dv/3`` (0.3 % at ``dv = 0.01``): too coarse for a 0.3 % test. The
   limit ``dv -> 0`` of the same jam is the smallest droplet radius ``R_c`` at which the
   spheres, moved continuously from the critical frame, still fit on the interface:

   .. math::

       R_c = \min_{R,\, e_i} R \quad \text{s.t.}\quad
       e_i \cdot e_j \le \cos t_{ij}(R),\quad |e_i| = 1,

   solved locally (SLSQP, :func:`refine_jammed`) from the critical frame's directions. It is the
   slow ramp near ``V_c`` done exactly: the jammed packing of that run's basin, not a global
   search. The RMS angular displacement of the directions is reported
   (``refinement.rms_shift_deg``); the drying's own numbers are kept in ``drying``.
   ``V_c = V(R_c)`` (geometry, exact), the positions are ``d_i(R_c) e_i`` (a), and the minimal
   angular separation is ``min_{i<j} acos(e_i . e_j)`` (degrees). Where the refinement fails
   (:func:`_refinement_failure`: no radius fits, the spheres it returns do not jam
   (``refinement.jam_residual``; a start SLSQP cannot improve that already jams, e.g. a
   frame whose contacts all close at once, is kept: ``refinement.success`` false,
   ``failed`` None), or it stops at the geometry's smallest radius ``2 a_i cos(theta_i)``,
   below which a drying at a small contact angle can jam) the seed's result is the
   drying's own critical frame (``refined`` false, ``refinement.failed`` says why; contacts
   within 1 % of d0, no annealing); seeds are compared at their refined ``R_c``, or at the
   drying frame's raised by dv/3 (the compression of its soft contacts).
3. **Restarts.** Seeds ``seed, seed + 1, ...`` are dried in turn. The search stops when the
   smallest ``R_c`` found (the densest jam) has been found by ``confirm`` different seeds
   (``R_c`` equal to a relative ``same_tol``), or after ``max_seeds`` seeds, or once
   ``budget_s`` seconds are spent (at least ``min_seeds`` seeds are always run). No reference
   value is used by the search: the best-known angle only appears in the report.

Contacts (``n_c``, :func:`touching_pairs`) are counted on the refined packing: pairs with
``|r_i - r_j| < (1 + CONTACT_TOL) (a_i + a_j)`` at ``R_c``; ``n_f`` and ``n_m`` come from
:func:`omm_colloid.rigidity.rigidity` on these pairs.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.optimize import brentq, minimize

from .geometry import _arrays, _cos_beta, _d, center_distance, liquid_volume
from .packing import contact_pairs, max_overlap, min_angle_deg
from .protocol import DryingSettings, dry_or_stop
from .rigidity import JAM_TOLERANCE, jam_residual, unit_directions as _unit
from .system import Colloids

__all__ = ["CONTACT_TOL", "CriticalSettings", "critical_packing", "refine_jammed",
           "touching_pairs", "contact_cosine", "min_separation_deg", "rigidity_counts"]

#: Two spheres of the refined packing touch when ``|r_i - r_j| < (1 + CONTACT_TOL)(a_i + a_j)``.
#: SLSQP holds the active contacts to ~1e-10; the nearest non-touching pair of the best-known
#: packings N = 4..29 is 4.3e-7 (relative, N = 28; see omm_colloid.rigidity), so 1e-7 keeps
#: such near-misses out of the contact graph.
CONTACT_TOL = 1e-7


@dataclass
class CriticalSettings:
    """One parameter set for all N, sizes and contact angles (see the module docstring)."""

    dv: float = 0.01              #: relative volume step of the drying (protocol default)
    shake: float = 0.02           #: RMS tangential kick above V_c (units of a)
    start_coverage: float = 0.3   #: coverage of the sphere by the circles at the start
    min_seeds: int = 3            #: always run at least this many seeds
    max_seeds: int = 40           #: never run more
    confirm: int = 2              #: stop once the best jam was found by this many seeds
    same_tol: float = 1e-6        #: relative tolerance on R_c for "the same jam"
    budget_s: float = 120.0       #: stop starting new seeds after this wall time (s)
    refine: bool = True           #: refine the critical frame to dv -> 0 (SLSQP)
    anneal_sigma: float = 0.15    #: kick of the annealing at V_c, RMS, in contact angles
    anneal_patience: int = 15     #: stop annealing after this many kicks without gain
    anneal_budget_s: float = 60.0  #: no new annealing kick after this wall time (s)
    drying: dict = field(default_factory=dict)  #: further DryingSettings overrides


def min_separation_deg(dirs):
    """Smallest angle between two of the directions ``dirs`` (any lengths), degrees."""
    return min_angle_deg(dirs)


def _r_min(a, th):
    """Smallest droplet radius at which every ``d_i(R) >= a_i`` (the model's range):
    ``R >= 2 a_i cos(theta_i)`` and ``R > 0``; a relative margin of 1e-9 (units of a)."""
    a = np.asarray(a, float) * np.ones(len(np.atleast_1d(th)))
    lo = float(np.max(np.maximum(2.0 * a * np.cos(np.deg2rad(th)), 1e-6 * a)))
    return lo * (1.0 + 1e-9)


def contact_cosine(R, a, th, i, j):
    """``cos t_ij(R) = (d_i^2 + d_j^2 - (a_i + a_j)^2) / (2 d_i d_j)`` of the pairs ``(i, j)``
    and its derivative in R (1/a), with ``d d_i / dR = cos(beta_i)``:
    ``dc/dR = (d_i d_i' + d_j d_j') / (d_i d_j) - c (d_i'/d_i + d_j'/d_j)``. The formulas of
    :func:`~omm_colloid.geometry.center_distance` and ``cos_beta`` without their checks: the
    solvers call this in their loops, with a Colloids' radii and angles."""
    ar, t = _arrays(a, th)
    cth = np.cos(t)
    d = _d(R, ar, cth)
    dp = _cos_beta(R, ar, cth, d)
    a = np.asarray(a, float) * np.ones(len(d))
    di, dj, s = d[i], d[j], a[i] + a[j]
    c = (di * di + dj * dj - s * s) / (2.0 * di * dj)
    dc = (di * dp[i] + dj * dp[j]) / (di * dj) - c * (dp[i] / di + dp[j] / dj)
    return c, dc


def _fit_radius(e, a, th, pairs, r_hi):
    """Smallest R at which the directions ``e`` are a valid packing: the root of
    ``min_pairs [cos t_ij(R) - e_i . e_j] = 0`` (the margin grows with R), or the model's
    lower limit of R when they fit there; ``inf`` when no radius up to 1000 r_hi fits."""
    i, j = pairs[:, 0], pairs[:, 1]
    dots = np.einsum("ij,ij->i", e[i], e[j])

    def gap(R):
        return float(np.min(contact_cosine(R, a, th, i, j)[0] - dots))

    lo = _r_min(a, th)
    hi = max(float(r_hi), lo)
    while gap(hi) < 0:
        hi *= 1.5
        if hi > 1e3 * max(float(r_hi), lo) or not np.isfinite(hi):
            return np.inf   # (nearly) coincident directions: no radius fits
    if gap(lo) >= 0:
        return lo
    return brentq(gap, lo, hi, xtol=1e-14, rtol=1e-14)


def _near_pairs(e, a, th, R, all_pairs, factor=1.5):
    """Pairs whose angle is below ``factor`` times their contact angle at R."""
    i, j = all_pairs[:, 0], all_pairs[:, 1]
    ang = np.arccos(np.clip(np.einsum("ij,ij->i", e[i], e[j]), -1.0, 1.0))
    t = np.arccos(np.clip(contact_cosine(R, a, th, i, j)[0], -1.0, 1.0))
    return ang < factor * t


def refine_jammed(positions, colloids: Colloids, R_start, max_rounds=4, ftol=1e-13, maxiter=100):
    """Local limit ``dv -> 0`` of a critical frame: the smallest ``R`` at which the spheres fit.

    Solves ``min R`` over the droplet radius ``R`` (a) and unit directions ``e_i`` subject to
    ``e_i . e_j <= cos t_ij(R)`` (:func:`contact_cosine`: spheres at ``d_i(R) e_i`` do not
    overlap) for the pairs closer than 1.5 contact angles at ``min(R_start, R_0)`` (checked against all pairs
    afterwards, and re-solved with the new ones added) and ``|e_i|^2 = 1``, by SLSQP started
    from the directions of ``positions`` (units of a) and the smallest radius at which they fit.

    Returns ``(e, R_c, info)``: unit directions ``(N, 3)``, the critical droplet radius (a) and
    ``{"success", "message", "iterations", "rms_shift_deg", "max_overlap", "jam_residual"}``
    (``max_overlap``: largest ``1 - |r_i - r_j| / (a_i + a_j)`` at ``R_c``, >= 0;
    ``jam_residual``: :func:`omm_colloid.rigidity.jam_residual` of the returned spheres, its
    contacts within :data:`CONTACT_TOL`, pulled toward the droplet centre: below
    ``rigidity.JAM_TOLERANCE`` where they jam, i.e. no smaller droplet takes them; 1.0 where
    no radius fits). ``R_c`` is always the radius at which the returned directions fit exactly
    (root of the tightest pair), never the optimiser's unchecked value; if SLSQP does not
    improve it, the start is returned (``success = False``; ``message`` is SLSQP's own).
    """
    a, th = colloids.a, colloids.theta_deg
    n = colloids.n
    e0 = _unit(positions)
    iu, ju = np.triu_indices(n, 1)
    all_pairs = np.stack([iu, ju], axis=1)
    R0 = _fit_radius(e0, a, th, all_pairs, R_start)
    if not np.isfinite(R0):
        return e0, R0, {"success": False, "message": "directions coincide", "iterations": 0,
                        "rms_shift_deg": 0.0, "max_overlap": 1.0, "jam_residual": 1.0}
    # pairs that can come into contact: near at the smaller of R0 and R_start (a kicked or
    # loose start has R0 >> R_c, where every contact angle is too small to select them)
    sel = _near_pairs(e0, a, th, min(R0, float(R_start)), all_pairs)
    pairs = all_pairs[sel]
    x0 = np.concatenate([e0.ravel(), [R0]])
    info = {"success": False, "message": "", "iterations": 0}
    best = (e0, R0)
    r_lo = _r_min(a, th)
    for _ in range(max_rounds):
        i, j = pairs[:, 0], pairs[:, 1]
        m = len(pairs)
        rows = np.arange(m)

        def ineq(x):
            e = x[:-1].reshape(n, 3)
            return contact_cosine(x[-1], a, th, i, j)[0] - np.einsum("ij,ij->i", e[i], e[j])

        def ineq_jac(x):
            e = x[:-1].reshape(n, 3)
            J = np.zeros((m, 3 * n + 1))
            for k in range(3):
                J[rows, 3 * i + k] = -e[j, k]
                J[rows, 3 * j + k] = -e[i, k]
            J[:, -1] = contact_cosine(x[-1], a, th, i, j)[1]
            return J

        def eq(x):
            e = x[:-1].reshape(n, 3)
            return np.einsum("ij,ij->i", e, e) - 1.0

        def eq_jac(x):
            e = x[:-1].reshape(n, 3)
            J = np.zeros((n, 3 * n + 1))
            for k in range(3):
                J[np.arange(n), 3 * np.arange(n) + k] = 2.0 * e[:, k]
            return J

        grad = np.zeros(3 * n + 1)
        grad[-1] = 1.0
        res = minimize(lambda x: x[-1], x0, jac=lambda x: grad.copy(), method="SLSQP",
                       constraints=[{"type": "ineq", "fun": ineq, "jac": ineq_jac},
                                    {"type": "eq", "fun": eq, "jac": eq_jac}],
                       bounds=[(-1.5, 1.5)] * (3 * n) + [(r_lo, None)],
                       options={"maxiter": maxiter, "ftol": ftol})
        info["iterations"] += int(res.nit)
        info["message"] = str(res.message)
        e = _unit(res.x[:-1].reshape(n, 3))
        # the radius at which the normalised directions really fit, over all pairs
        if not np.all(np.isfinite(res.x)):
            break
        R = _fit_radius(e, a, th, all_pairs, max(res.x[-1], r_lo) * 1.01)
        if not np.isfinite(R):
            break
        near = _near_pairs(e, a, th, R, all_pairs)
        missing = near & ~sel
        if R < best[1]:
            best = (e, R)
            info["success"] = True
        if not np.any(missing):
            break
        sel |= near
        pairs = all_pairs[sel]
        x0 = np.concatenate([e.ravel(), [R]])
    e, R = best
    dots = np.clip(np.einsum("ij,ij->i", e, e0), -1.0, 1.0)
    info["rms_shift_deg"] = float(np.rad2deg(np.sqrt(np.mean(np.arccos(dots) ** 2))))
    p = e * center_distance(R, a, th)[:, None]
    info["max_overlap"] = max_overlap(p, a)
    info["jam_residual"] = jam_residual(p, a, tol=CONTACT_TOL, centre=np.zeros(3))
    return e, float(R), info


def touching_pairs(positions, colloids: Colloids, tol=CONTACT_TOL):
    """Index pairs ``(i, j)``, i < j, of touching spheres: ``|r_i - r_j| < (1 + tol)(a_i + a_j)``
    (positions in a; :func:`omm_colloid.packing.contact_pairs` at the refined packing's
    tolerance)."""
    return contact_pairs(positions, colloids.a, tol)


def rigidity_counts(positions, colloids: Colloids, tol=CONTACT_TOL):
    """``(n_c, n_f, n_m, source)`` of a critical packing (positions in a, on the interface).

    The contacts are :func:`touching_pairs` within ``tol`` (so unequal spheres are handled
    too); ``n_f`` and ``n_m = 2N - 2 + n_f - n_c`` come from
    :func:`omm_colloid.rigidity.rigidity`.
    """
    from .rigidity import rigidity
    pairs = touching_pairs(positions, colloids, tol)
    src = f"touching pairs (tol {tol:g})"
    r = rigidity(_unit(positions), pairs=pairs)
    return int(r.n_c), int(r.n_f), int(r.n_m), src + "; omm_colloid.rigidity.rigidity"


def anneal_jammed(e, colloids: Colloids, R, sigma=0.15, patience=15, budget_s=60.0,
                  same_tol=1e-6, rng=None):
    """Thermal agitation at the critical volume: kick the jammed packing, recompress, keep gains.

    Each kick moves every direction tangentially by a Gaussian of RMS ``sigma t_min``
    (``t_min`` the smallest angle between two directions, radians), which opens overlaps; the
    exact compression :func:`refine_jammed` then finds the smallest droplet radius of the
    kicked packing. The result replaces the current one when its ``R_c`` is smaller by more
    than the relative ``same_tol`` and its spheres jam there (``jam_residual`` below
    ``rigidity.JAM_TOLERANCE``: a denser jam). It stops after ``patience`` kicks in a row
    without gain or when ``budget_s`` seconds are spent. This is the annealing of a jammed
    packing at ``V ~ V_c`` (noise plus a slow ramp, both done exactly), a monotonic basin
    hopping over jams; it never accepts a looser packing.

    Returns ``(e, R, record)``, record = ``{"kicks", "accepted", "R_start", "wall_s"}``.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    a, th = colloids.a, colloids.theta_deg
    t0 = time.time()
    rec = {"kicks": 0, "accepted": 0, "R_start": float(R)}
    fails = 0
    while fails < patience and time.time() - t0 < budget_s:
        t_min = float(np.deg2rad(min_angle_deg(e)))
        k = rng.normal(scale=sigma * t_min / np.sqrt(2.0), size=e.shape)
        k -= np.einsum("ij,ij->i", k, e)[:, None] * e
        trial = _unit(e + k)
        e2, R2, info = refine_jammed(trial * center_distance(R, a, th)[:, None], colloids, R)
        rec["kicks"] += 1
        if R2 < R * (1.0 - same_tol) and info["jam_residual"] < JAM_TOLERANCE:
            e, R = e2, R2
            rec["accepted"] += 1
            fails = 0
        else:
            fails += 1
    rec["wall_s"] = time.time() - t0
    return e, float(R), rec


def _one_seed(colloids, cs: CriticalSettings, seed, platform):
    ds = DryingSettings(dv=cs.dv, shake=cs.shake, start_coverage=cs.start_coverage,
                        stop_at_critical=True, seed=seed, platform=platform, **cs.drying)
    t0 = time.time()
    r = dry_or_stop(colloids, ds)     # Ctrl-C ends the search, not one seed
    c = r.critical
    rec = {"seed": seed, "status": r.status, "end_reason": r.end_reason,
           "frames": len(r.frames)}
    if c is None:
        rec.update({"ok": False, "wall_s": time.time() - t0})
        return rec, None
    pos = np.asarray(c["positions"])
    rec["drying"] = {"frame": c["frame"], "volume": c["volume"],
                     "droplet_radius": c["droplet_radius"], "min_angle_deg": c["min_angle_deg"]}
    if cs.refine:
        e, R, info = refine_jammed(pos, colloids, c["droplet_radius"])
        info["failed"] = _refinement_failure(info, R, colloids, c["droplet_radius"])
    else:
        e, R, info = (_unit(pos), c["droplet_radius"],
                      {"success": False, "message": "off", "failed": None})
    rec["from_drying"] = bool(cs.refine and info["failed"])
    if rec["from_drying"]:    # the drying's own frame stands (finite dv, soft contacts)
        e, R = _unit(pos), c["droplet_radius"]
    rec["refinement"] = info
    rec["R_c"] = R
    rec["min_angle_deg"] = min_separation_deg(e)
    rec["ok"] = True
    rec["wall_s"] = time.time() - t0
    return rec, (pos if rec["from_drying"] else e)


def _jam_radius(rec, cs):
    """The radius at which a seed's record is compared with the others (the densest jam
    wins): its R_c, refined, or its drying frame's raised by the ~dv/3 that the soft contacts
    of a finite step compress it by."""
    return rec["R_c"] * (1.0 + cs.dv / 3.0) if rec["from_drying"] else rec["R_c"]


def _refinement_failure(info, R, colloids, R_drying):
    """Why :func:`refine_jammed`'s result is no critical packing, in a few words, or None:
    no radius fits, the spheres it returns do not jam (improved on the start or not: a
    smaller radius would take them; every refinement of N = 5..13 at 30, 90 and 150 deg
    jammed, residuals below 2e-12, session 41), or the packing fits down to the geometry's
    smallest radius ``2 a_i cos(theta_i)`` (:func:`_r_min`: nothing jams there; the drying's
    frame can lie below it, which the refinement cannot reach). A start that SLSQP could not
    improve but that is already jammed (``info["jam_residual"]`` below
    ``rigidity.JAM_TOLERANCE``: its exact contacts hold it against the pull toward the droplet
    centre, so no smaller radius takes it) is a critical packing: None (``info["success"]``
    stays False)."""
    lo = _r_min(colloids.a, colloids.theta_deg)
    if not np.isfinite(R):
        return f"no droplet radius fits the frame's directions ({info['message']})"
    if R <= lo * (1.0 + 1e-9):
        return (f"it stopped at R = {R:.6g} a, the smallest radius its geometry takes "
                f"(2 a cos theta), where nothing jams; the drying's frame is at "
                f"R = {R_drying:.6g} a")
    if not info["jam_residual"] < JAM_TOLERANCE:   # (a smaller radius would take them)
        if not info["success"]:
            return (f"SLSQP found no smaller radius than the start's ({info['message']}), "
                    f"and the start's spheres do not jam there (jam residual "
                    f"{info['jam_residual']:.3g})")
        return (f"SLSQP stopped at R = {R:.6g} a ({info['message']}), where its spheres do not "
                f"jam (jam residual {info['jam_residual']:.3g})")
    return None


def critical_packing(colloids: Colloids, settings: CriticalSettings | None = None, seed=0,
                     platform="auto", progress=None):
    """Critical packing of ``colloids``: best of several drying runs (see module docstring).

    Parameters
    ----------
    colloids : Colloids
        Radii (a) and contact angles (degrees).
    settings : CriticalSettings, optional
        The restart and drying parameters (defaults: the documented set).
    seed : int
        First seed; seeds ``seed, seed + 1, ...`` are tried.
    platform : str
        OpenMM platform of the drying runs.
    progress : callable, optional
        Called with each seed's record as it finishes.

    Returns
    -------
    dict
        ``n``, ``min_angle_deg`` (minimal angular separation of the directions, degrees),
        ``reference_angle_deg`` (best-known Tammes angle for identical spheres where shipped,
        else None), ``volume`` (``V_c = V(R_c)``, a^3), ``droplet_radius`` (``R_c``, a),
        ``positions`` (``d_i(R_c) e_i``, a), ``n_c``, ``n_f``, ``n_m``, ``best_seed``,
        ``seeds_run``, ``times_found`` (seeds that reached the best jam), ``refined`` (False:
        the refinement failed and the result is the best seed's drying frame), ``drying`` and
        ``refinement`` of the best seed (``refinement.failed``: why, or None; ``success``
        False with ``failed`` None: SLSQP found no smaller radius, and the start, already
        jammed by ``refinement.jam_residual``, is the result), ``restarts``
        (one record per seed), ``settings``, ``wall_s``.
    """
    from .packing import reference_angle_deg
    cs = settings or CriticalSettings()
    t0 = time.time()
    records, best, best_e = [], None, None
    for k in range(cs.max_seeds):
        if k >= cs.min_seeds and time.time() - t0 > cs.budget_s:
            break
        rec, e = _one_seed(colloids, cs, seed + k, platform)
        records.append(rec)
        if progress:
            progress(rec)
        if not rec["ok"]:
            continue
        # a drying's frame is compared at R_c (1 + dv/3), above its soft contacts' bias: a
        # refined packing had always beaten it, also one 1.2 % looser (the review, N = 11)
        if best is None or _jam_radius(rec, cs) < _jam_radius(best, cs) * (1.0 - cs.same_tol):
            best, best_e = rec, e
        found = sum(1 for r in records
                    if r["ok"] and r["from_drying"] == best["from_drying"]
                    and abs(r["R_c"] - best["R_c"]) <= cs.same_tol * best["R_c"])
        best["times_found"] = found
        if k + 1 >= cs.min_seeds and found >= cs.confirm:
            break
    ref = reference_angle_deg(colloids.n) if colloids.identical else None
    out = {"n": colloids.n, "radii": list(colloids.radii),
           "contact_angles_deg": list(colloids.contact_angles_deg)}
    if best is None:
        out.update({"min_angle_deg": None, "reference_angle_deg": ref, "volume": None,
                    "positions": None, "n_c": None, "n_f": None, "n_m": None,
                    "restarts": records, "seeds_run": len(records),
                    "settings": asdict(cs), "wall_s": time.time() - t0})
        return out
    anneal = None
    R = best["R_c"]
    if best["from_drying"]:   # positions as dried; no annealing (it needs the refinement)
        from .packing import CONTACT_TOLERANCE
        pos = best_e
        volume = best["drying"]["volume"]
        n_c, n_f, n_m, src = rigidity_counts(pos, colloids, CONTACT_TOLERANCE)
    else:
        if cs.anneal_patience > 0:
            best_e, R, anneal = anneal_jammed(best_e, colloids, R, cs.anneal_sigma,
                                              cs.anneal_patience, cs.anneal_budget_s,
                                              cs.same_tol, np.random.default_rng([seed, 1]))
            anneal["min_angle_deg_start"] = best["min_angle_deg"]
        pos = best_e * center_distance(R, colloids.a, colloids.theta_deg)[:, None]
        volume = float(liquid_volume(R, colloids.a, colloids.theta_deg))
        n_c, n_f, n_m, src = rigidity_counts(pos, colloids)
    theta = min_separation_deg(best_e)
    out.update({
        "min_angle_deg": theta,
        "min_angle_deg_seeds": best["min_angle_deg"],
        "reference_angle_deg": ref,
        "relative_deficit": (None if ref is None else 1.0 - theta / ref),   # of the final packing
        "volume": volume,
        "droplet_radius": R,
        "refined": not best["from_drying"],
        "positions": pos.tolist(),
        "n_c": n_c, "n_f": n_f, "n_m": n_m, "counts_from": src,
        "best_seed": best["seed"], "seeds_run": len(records),
        "times_found": best.get("times_found", 1),
        "drying": best["drying"], "refinement": best["refinement"], "annealing": anneal,
        "restarts": [{k: v for k, v in r.items() if k != "refinement"} for r in records],
        "settings": asdict(cs), "wall_s": time.time() - t0,
        "units": {"length": "a", "volume": "a^3", "angle": "degrees"},
    })
    return out
