"""Is a relaxed packing a minimum? The Hessian of ``U_cap + U_R`` at a droplet state.

A minimiser stops wherever the forces vanish, at saddle points too (a symmetric packing has
zero force by symmetry along its unstable modes). The Hessian ``H = d^2 U / dr dr`` (gamma_D,
3N x 3N) tells them apart: at a minimum every eigenvalue is >= 0 (three are zero, the global
rotations, since U depends only on distances from the droplet centre and between particles);
a negative eigenvalue is a direction in which the packing can still lower its energy.

``H`` is built by central differences of the engine's forces,
``H[:, k] = -(F(r + h e_k) - F(r - h e_k)) / (2 h)``, ``h = 1e-6 a`` (6N force evaluations:
for small N; :data:`MAX_N`), then symmetrised. On a single-precision platform (OpenMM's CPU
platform, whose pair forces are float) such differences are noise: a position rounded to
1e-7 a moves a contact force by ~1e-3 gamma_D a, 1e3 gamma_D in ``H``. A drying there takes
the analytic Hessian of the model instead (:func:`omm_colloid.newton.model_hessian`, through
``OpenMMBackend.hessian``), and :func:`spectrum` gives its eigenvalues.
"""
from __future__ import annotations

import numpy as np

__all__ = ["hessian", "hessian_spectrum", "spectrum", "MAX_N"]

#: Largest N for which final.json records the spectrum (6N force evaluations, 3N x 3N eigvalsh).
MAX_N = 100


def hessian(force_fn, positions, h=1e-6):
    """Central-difference Hessian (gamma_D) of the energy whose forces are ``force_fn(pos)``.

    Parameters
    ----------
    force_fn : callable
        ``(N, 3) positions (a) -> (N, 3) forces (gamma_D a)``, at a fixed droplet state.
    positions : (N, 3) array
        The relaxed packing (a).
    h : float
        Finite-difference step (a).
    """
    pos = np.asarray(positions, dtype=float)
    n = pos.size
    H = np.empty((n, n))
    for k in range(n):
        d = np.zeros(n)
        d[k] = h
        d = d.reshape(pos.shape)
        H[:, k] = -(np.ravel(force_fn(pos + d)) - np.ravel(force_fn(pos - d))) / (2.0 * h)
    return 0.5 * (H + H.T)


def hessian_spectrum(force_fn, positions, h=1e-6):
    """Eigenvalues of :func:`hessian` without the three rotational zero modes (gamma_D).

    The rotations ``omega x r_i`` are projected out exactly (they are zero modes of the exact
    Hessian); the remaining ``3N - 3`` eigenvalues (``3N - 2`` for spheres on one line
    through the centre, :func:`spectrum`) are returned in ascending order, so
    ``spectrum[0] < 0`` means the packing is a saddle, not a minimum.
    """
    return spectrum(hessian(force_fn, positions, h), positions)


def spectrum(H, positions):
    """Eigenvalues (ascending, gamma_D) of the Hessian ``H`` (3N x 3N) of the packing at
    ``positions`` (N, 3; a), without its three rotational zero modes
    (:func:`hessian_spectrum`; ``H`` from differences or from
    :func:`omm_colloid.newton.model_hessian`). Spheres all on one line through the droplet
    centre (N = 2 at opposite poles) have two rotations, not three: ``3N - 2`` values then."""
    pos = np.asarray(positions, dtype=float)
    # orthonormal basis of the complement of the rotations, by the rank of their span
    rot = np.stack([np.cross(np.eye(3)[a], pos).ravel() for a in range(3)], axis=1)
    u, sv, _ = np.linalg.svd(rot, full_matrices=True)
    rank = int(np.sum(sv > 1e-9 * max(float(sv[0]), 1e-300)))
    comp = u[:, rank:]
    return np.linalg.eigvalsh(comp.T @ H @ comp)
