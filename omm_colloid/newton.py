"""Relaxation of a volume step by damped Newton steps on the model's sparse Hessian.

``DryingSettings(minimizer="newton")`` (``omm-colloid dry --minimizer newton``) relaxes each
volume step with this instead of OpenMM's L-BFGS. The energy and forces still come from the
OpenMM Context (the force field's one definition; double precision, so the Reference
platform); only the second derivatives are computed here, in NumPy (reduced units: length a,
energy gamma_D a^2, Hessian gamma_D).

The Hessian of ``U = U_cap + U_R`` over the centres (3N coordinates) is ``H = S + U C U^T``:

- ``S``, sparse, 3x3 blocks:

  - capillary, per sphere, with ``e_i = r_i / |r_i|``, ``u_i = |r_i| - d_i`` and
    ``g_i = dU_cap/du_i = (H_u u)_i``: ``k_i e_i e_i^T + (g_i / |r_i|) (1 - e_i e_i^T)``;
    ``H_u = diag(k) + L C L^T`` is the law's Hessian in the ``u_i``
    (:func:`omm_colloid.forces.capillary_hessian_parts`);
  - excluded volume, per pair closer than ``cut d0``, with ``n`` the unit pair vector and
    ``phi(r)`` the pair energy (:func:`omm_colloid.forces.repulsion_pair`):
    ``B = phi'' n n^T + (phi' / r) (1 - n n^T)``, added to the blocks ``ii`` and ``jj`` and
    subtracted from ``ij`` and ``ji``;

- ``U C U^T``: the law's collective part, rank 1 (``fd``) or 2 (``volume``), ``U`` the
  columns ``L_im e_i`` (3N, m).

Each iteration (Levenberg-Marquardt damping with a line search):

1. stop when the largest force ``max_i |F_i|`` is below the tolerance;
2. factor ``S + lambda 1`` (SuperLU, symmetric mode: the signs of the pivots are its inertia)
   and raise ``lambda`` tenfold until it is positive definite;
3. solve ``(S + lambda 1 + U C U^T) s = F`` by the Woodbury identity; raise ``lambda`` if
   ``s`` is not a descent direction (possible with the rank-2 part of law ``volume``);
4. step ``x + alpha s``, ``alpha`` at most 1, at most ``max_move`` (a) for any sphere, and
   at most what takes no pair deeper into the wall than ``z_max``
   (:func:`omm_colloid.forces.repulsion_step_fraction`); then backtracking (x0.3) until
   the energy falls by the Armijo condition;
5. ``lambda`` /5 after a full step, x5 after a step cut below 0.1.

Why: after the critical volume each step rearranges a jammed shell whose contacts are ~1e3
to 1e4 times stiffer than the capillary spring; L-BFGS needs thousands of iterations there
(benchmarks/README.md, "Where a large drying spends its time"), an exact Hessian far fewer.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from .forces import (REPULSION_DEFAULTS, capillary_hessian_parts, repulsion_pair,
                     repulsion_step_fraction)
from .packing import _pairs

__all__ = ["model_hessian", "newton_relax"]

#: smallest damping (gamma_D): keeps the three rotations (zero modes) out of the solve
LAMBDA_MIN = 1e-6
#: first damping of a relaxation (gamma_D)
LAMBDA_START = 1e-3
#: the relaxation gives up (returns where it is) when the damping would exceed this (gamma_D)
LAMBDA_MAX = 1e12
#: largest move of one sphere in one iteration (units of the smallest sphere radius)
MAX_MOVE = 0.05
#: deepest excluded-volume exponent a step may reach (repulsion_step_fraction)
Z_MAX = 8.0


def model_hessian(pos, state, radii, law="fd", regularization=0.05, form="exp",
                  repulsion=None):
    """The Hessian of ``U_cap + U_R`` at ``pos`` (N, 3; a) as ``(S, U, C)``: ``S`` a sparse
    (3N, 3N) CSC matrix, ``U`` (3N, m), ``C`` (m, m) (gamma_D), ``H = S + U C U^T``
    (module docstring). ``state``: the :class:`~omm_colloid.geometry.DropletState` of the
    step; the other arguments as in :class:`~omm_colloid.protocol.DryingSettings`."""
    rep = {**REPULSION_DEFAULTS, **(repulsion or {})}
    x = np.asarray(pos, dtype=float)
    n = len(x)
    a = np.broadcast_to(np.asarray(radii, dtype=float), (n,))
    k, L, C = capillary_hessian_parts(state, law, regularization)
    rr = np.sqrt(np.einsum("ij,ij->i", x, x))
    e = x / rr[:, None]
    u = rr - state.d
    g = k * u + L @ (C @ (L.T @ u))
    eye = np.eye(3)
    ee = e[:, :, None] * e[:, None, :]
    blocks = [k[:, None, None] * ee + (g / rr)[:, None, None] * (eye - ee)]
    bi = [np.arange(n)]
    bj = [np.arange(n)]
    pairs, r, d0 = _pairs(x, a, rep["cut"] - 1.0)       # within cut * 2 max(a)
    near = r < rep["cut"] * d0
    if np.any(near):
        i, j, r, d0 = pairs[near, 0], pairs[near, 1], r[near], d0[near]
        dv = x[i] - x[j]
        _, d1, d2 = repulsion_pair(r / d0, form, rep["eps"], rep["p"], rep["cut"], hessian=True)
        d1, d2 = d1 / d0, d2 / d0 ** 2
        nn = dv[:, :, None] * dv[:, None, :] / (r * r)[:, None, None]
        B = d2[:, None, None] * nn + (d1 / r)[:, None, None] * (eye - nn)
        blocks += [B, B, -B, -B]
        bi += [i, j, i, j]
        bj += [i, j, j, i]
    blk = np.concatenate(blocks)
    bi, bj = np.concatenate(bi), np.concatenate(bj)
    rows = np.broadcast_to((3 * bi)[:, None, None] + np.arange(3)[None, :, None], blk.shape)
    cols = np.broadcast_to((3 * bj)[:, None, None] + np.arange(3)[None, None, :], blk.shape)
    S = sp.csc_matrix((blk.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * n, 3 * n))
    U = (L[:, None, :] * e[:, :, None]).reshape(3 * n, -1)
    return S, U, C


def _factor(S, lam):
    """SuperLU of ``S + lam 1`` in symmetric mode, or None unless it is positive definite."""
    A = S + lam * sp.identity(S.shape[0], format="csc")
    try:
        lu = splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                  options={"SymmetricMode": True})
    except RuntimeError:             # exactly singular
        return None
    return lu if bool(np.all(lu.U.diagonal() > 0.0)) else None


def _solve(lu, U, C, b):
    """``(A + U C U^T)^{-1} b`` by the Woodbury identity, ``lu`` the factor of A."""
    y = lu.solve(b)
    Z = lu.solve(U)
    M = np.linalg.inv(C) + U.T @ Z
    return y - Z @ np.linalg.solve(M, U.T @ y)


def newton_relax(evaluate, hessian, pos, radii, tol, max_iterations, p, form="exp"):
    """Relax ``pos`` (N, 3; a) by damped Newton steps (module docstring).

    ``evaluate(x)`` returns ``(energy, forces (N, 3))``, ``hessian(x)`` the ``(S, U, C)`` of
    :func:`model_hessian`; ``tol`` the largest force to reach (gamma_D a), ``max_iterations``
    the Newton iterations allowed; ``p``, ``form``: the excluded volume's steepness and form
    (the step limit). Returns ``(positions, energy, largest force, iterations)``.
    """
    x = np.array(pos, dtype=float)
    n = len(x)
    r_min = float(np.min(radii))
    energy, f = evaluate(x)
    lam = LAMBDA_START
    it = 0
    while it < max_iterations:
        fmax = float(np.sqrt(np.max(np.einsum("ij,ij->i", f, f))))
        if not math.isfinite(fmax) or fmax < tol:
            break
        it += 1
        S, U, C = hessian(x)
        fl = f.ravel()
        s = None
        while lam <= LAMBDA_MAX:
            lu = _factor(S, lam)
            if lu is not None:
                s = _solve(lu, U, C, fl)
                if fl @ s > 0.0:
                    break
            lam = max(10.0 * lam, LAMBDA_MIN)
        if lam > LAMBDA_MAX:          # no descent step at any damping (non-finite input)
            break
        s = s.reshape(n, 3)
        move = float(np.sqrt(np.max(np.einsum("ij,ij->i", s, s))))
        alpha = min(1.0, MAX_MOVE * r_min / move,
                    repulsion_step_fraction(x, s, radii, p, Z_MAX, form))
        slope = -(fl @ s.ravel())
        while True:
            x_new = x + alpha * s
            e_new, f_new = evaluate(x_new)
            if e_new <= energy + 1e-4 * alpha * slope or alpha < 1e-12:
                break
            alpha *= 0.3
        x, energy, f = x_new, e_new, f_new
        if alpha == 1.0:
            lam = max(lam / 5.0, LAMBDA_MIN)
        elif alpha < 0.1:
            lam *= 5.0
    fmax = float(np.sqrt(np.max(np.einsum("ij,ij->i", f, f))))
    return x, float(energy), fmax, it
