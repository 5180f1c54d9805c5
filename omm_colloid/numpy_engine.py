"""A dense NumPy/SciPy engine of the same model: the hand-written baseline and a cross-check.

``DryingSettings(engine="numpy")`` (``omm-colloid dry --engine numpy``) relaxes each volume
step with SciPy's L-BFGS-B on the energy below instead of OpenMM. It is the code a user
would write by hand: all pair distances by broadcasting (O(N^2) time and memory per
evaluation: about 0.1 GB of temporaries at N = 1000; do not use it beyond a few thousand
spheres), no neighbour list. It uses the coefficients of :mod:`omm_colloid.forces`, so the
two engines minimise the same function.

Energy (reduced units: length a, energy gamma_D a^2, force gamma_D a), ``U = U_cap + U_R``:

- capillary, with ``u_i = |r_i| - d_i(R0)`` and the coefficients of
  :func:`omm_colloid.forces.capillary_weights` (``k_i, w_i, q_i, A_i, K``) and the regularised
  free area ``D`` of :func:`omm_colloid.forces.effective_free_area`:

  - law ``fd``: ``U_cap = sum_i k_i u_i^2 / 2 + W^2 / (2 D)``, ``W = sum_i w_i u_i``;
  - law ``volume``: ``U_cap = P + Q S / D + K S^2 / (2 D^2)``, ``P = sum_i k_i u_i^2 / 2``,
    ``Q = sum_i q_i u_i``, ``S = sum_i A_i u_i``, ``K = sum_i q_i max(cos beta_i, 0)``;

  its gradient is ``dU/dr_i = (dU/du_i) r_i / |r_i|``;
- excluded volume, over pairs with ``x = r_ij / d0 < c``, ``d0 = a_i + a_j``
  (:func:`omm_colloid.forces.repulsion_expression`): ``U_R = eps [E(z) - s(x)]`` with
  ``z = p (1 - x)`` (``exp``) or ``z = -p ln x`` (``power``), the Taylor-continued exponential
  ``E(z) = exp(zm) (1 + (z - zm) + (z - zm)^2 / 2)``, ``zm = min(z, Z)``,
  ``Z = REPULSION_TAYLOR_EXPONENT``, and the shifted-force term
  ``s(x) = exp(p (1 - c)) (1 - p (x - c))`` (``exp``) or ``c^-p - p c^(-p-1) (x - c)``
  (``power``), so that ``U_R`` and ``dU_R/dr`` vanish at ``x = c``. Parameters ``eps``
  (gamma_D a^2), ``p``, ``c`` (units of d0) from :data:`omm_colloid.forces.REPULSION_DEFAULTS`
  updated with ``settings.repulsion``.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize

from .forces import (REPULSION_DEFAULTS, capillary_weights, effective_free_area,
                     repulsion_pair)
from .system import make_topology

__all__ = ["Backend", "capillary_energy", "repulsion_energy", "total_energy"]


def capillary_energy(pos, state, law="fd", regularization=0.05):
    """Capillary energy (gamma_D a^2) and its gradient (N, 3) (gamma_D a) at a droplet state.

    ``pos`` (N, 3) in a; ``state`` a :class:`omm_colloid.geometry.DropletState`; ``law``
    "fd" or "volume"; ``regularization`` the floor delta of ``D`` (fraction of 4 pi R0^2).
    The formulas are those of the module docstring (the same as
    :func:`omm_colloid.forces.make_capillary_force`).
    """
    p = np.asarray(pos, dtype=float)
    k, w, q, A, K = capillary_weights(state)
    D = effective_free_area(state, regularization)
    r = np.sqrt(np.einsum("ij,ij->i", p, p))
    u = r - state.d
    if law == "fd":
        W = float(w @ u)
        energy = 0.5 * float(k @ (u * u)) + W * W / (2.0 * D)
        dudr = k * u + w * (W / D)
    elif law == "volume":
        Q = float(q @ u)
        S = float(A @ u)
        energy = 0.5 * float(k @ (u * u)) + Q * S / D + K * S * S / (2.0 * D * D)
        dudr = k * u + q * (S / D) + A * (Q / D) + A * (K * S / (D * D))
    else:
        raise ValueError(f"unknown capillary law {law!r} (expected 'fd' or 'volume')")
    return energy, (dudr / r)[:, None] * p


def repulsion_energy(pos, radii, form="exp", eps=None, p=None, cut=None):
    """Excluded-volume energy (gamma_D a^2) and gradient (N, 3) (gamma_D a), all pairs dense.

    Pair distances by broadcasting, ``(N, N)`` arrays. Pair energy (module docstring) and
    its derivative ``dU/dx`` from :func:`omm_colloid.forces.repulsion_pair`;
    ``dU/dr = (dU/dx) / d0``.
    """
    eps = REPULSION_DEFAULTS["eps"] if eps is None else float(eps)
    p_ = REPULSION_DEFAULTS["p"] if p is None else float(p)
    c = REPULSION_DEFAULTS["cut"] if cut is None else float(cut)
    x_ = np.asarray(pos, dtype=float)
    n = len(x_)
    a = np.broadcast_to(np.asarray(radii, dtype=float), (n,))
    diff = x_[:, None, :] - x_[None, :, :]
    r = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    d0 = a[:, None] + a[None, :]
    np.fill_diagonal(r, np.inf)
    x = r / d0
    i, j = np.nonzero(x < c)
    grad = np.zeros_like(x_)
    if len(i) == 0:
        return 0.0, grad
    pair_u, dudx = repulsion_pair(x[i, j], form, eps, p_, c)
    energy = 0.5 * float(np.sum(pair_u))            # each pair twice
    dudr = dudx / d0[i, j]
    # sum_j dU(r_ij)/dr_ij (r_i - r_j) / r_ij over ordered pairs (i, j): the full gradient
    # (coincident spheres, r = 0: no direction, no force, as OpenMM's pair force gives)
    g = (dudr / np.where(r[i, j] > 0.0, r[i, j], np.inf))[:, None] * diff[i, j]
    np.add.at(grad, i, g)
    return energy, grad


def total_energy(pos, state, radii, law="fd", regularization=0.05, form="exp", repulsion=None):
    """``U_cap + U_R`` (gamma_D a^2) and its gradient (N, 3) (gamma_D a)."""
    rep = {**REPULSION_DEFAULTS, **(repulsion or {})}
    e1, g1 = capillary_energy(pos, state, law, regularization)
    e2, g2 = repulsion_energy(pos, radii, form, rep["eps"], rep["p"], rep["cut"])
    return e1 + e2, g1 + g2


class Backend:
    """The NumPy engine, with the interface of :class:`omm_colloid.protocol.OpenMMBackend`.

    ``relax()`` calls SciPy's L-BFGS-B (``gtol = 0.1 force_tol`` on the largest gradient
    component, at most ``max_iterations`` iterations per call, at most ``max_relax_rounds``
    calls) until the largest per-particle force ``max_i |dU/dr_i|`` is below
    ``settings.force_tol`` (gamma_D a), and returns ``(positions (N, 3) in a, energy in
    gamma_D a^2, largest force in gamma_D a)``. Everything is double precision, on one
    thread (the BLAS and OpenMP pools limited to ``settings.threads``, which is 1).
    """

    def __init__(self, colloids, settings):
        self.colloids = colloids
        self.settings = settings
        self.radii = colloids.a
        self.topology = make_topology(colloids.n)
        self.repulsion = {**REPULSION_DEFAULTS, **(settings.repulsion or {})}
        self.state = None
        self.positions = None
        self.n_evaluations = 0
        from threadpoolctl import ThreadpoolController
        # one thread (settings.threads: this engine runs one): the BLAS and OpenMP pools that
        # NumPy and SciPy's L-BFGS-B call into, whose threads, one per core by default, made a
        # drying of N = 4 8-12 times slower on a 2-core machine with other work beside it
        self._threads = ThreadpoolController()

    def set_positions(self, pos):
        self.positions = np.array(pos, dtype=float).reshape(self.colloids.n, 3)

    def set_droplet(self, state):
        self.state = state

    def energy(self, pos):
        """``(U, dU/dr)`` at ``pos`` (N, 3) for the current droplet state."""
        s = self.settings
        return total_energy(pos, self.state, self.radii, s.law, s.regularization,
                            s.potential, self.repulsion)

    def forces(self, pos):
        """Forces (N, 3; gamma_D a) at ``pos`` for the current droplet state."""
        return -self.energy(np.asarray(pos, dtype=float))[1]

    def _fun(self, flat):
        self.n_evaluations += 1
        e, g = self.energy(flat.reshape(-1, 3))
        return e, g.ravel()

    def relax(self):
        s = self.settings
        if self.state is None or self.positions is None:
            raise RuntimeError("set_positions and set_droplet before relax")
        with self._threads.limit(limits=s.threads):
            return self._relax()

    def _relax(self):
        s = self.settings
        x = self.positions.ravel()
        for _ in range(s.max_relax_rounds):
            res = minimize(self._fun, x, jac=True, method="L-BFGS-B",
                           options={"maxiter": s.max_iterations, "gtol": 0.1 * s.force_tol,
                                    "ftol": 0.0, "maxls": 40})
            x = res.x
            energy, g = self.energy(x.reshape(-1, 3))
            fmax = float(np.sqrt(np.max(np.einsum("ij,ij->i", g, g))))
            if not math.isfinite(fmax) or fmax < s.force_tol:
                break
        self.positions = x.reshape(-1, 3).copy()
        return self.positions.copy(), float(energy), fmax
