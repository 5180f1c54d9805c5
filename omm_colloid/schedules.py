"""Volume schedules: how the liquid volume is lowered from one relaxed step to the next.

A schedule is a small object with one method, ``next_volume(info) -> float``, called after
every relaxed step with a :class:`StepInfo`; it returns the next target volume (a^3). Its
mutable state must be a JSON-serialisable dict (``get_state`` / ``set_state``) so that an
interrupted run resumes exactly. Subclass :class:`VolumeSchedule` to write your own::

    class Halving(VolumeSchedule):
        def next_volume(self, info):
            return 0.5 * info.volume

The protocol stops when the volume reaches an end (liquid gone, packing unchanged), not the
schedule. Provided: :class:`Geometric` (fixed relative step, the paper's "1 % or less"; the
default), :class:`ConstantRate` (fixed absolute step) and :class:`Adaptive` (``dv`` wherever
the packing can change, larger steps only where it provably cannot; ``DryingSettings(
adaptive=True)``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .geometry import DropletState, liquid_volume
from .ranges import flag, number_in

__all__ = ["StepInfo", "VolumeSchedule", "Geometric", "ConstantRate", "Adaptive",
           "schedule_from_dict", "check_schedule"]


@dataclass
class StepInfo:
    """What a schedule may look at after a relaxed step.

    ``volume`` (a^3), ``droplet`` (:class:`~omm_colloid.geometry.DropletState` of that step),
    ``positions`` (N, 3; a), ``radii``, ``contact_angles_deg``, ``critical`` (True once the
    critical volume is passed), ``packing_changed`` (the packing left the last anchor shape;
    always True above V_c) and ``step_change`` (scale-free shape change since the previous
    frame, RMS radii; None for a schedule with ``uses_step_change = False``).
    """

    volume: float
    droplet: DropletState
    positions: np.ndarray
    radii: np.ndarray
    contact_angles_deg: np.ndarray
    critical: bool
    packing_changed: bool
    step_change: float


class VolumeSchedule:
    """Base class: ``next_volume(info)`` returns the next volume; stateless unless overridden.

    ``uses_step_change = False`` tells the protocol not to compute ``info.step_change`` (a
    Kabsch alignment per step); it is then ``None``.
    """

    uses_step_change = True

    def next_volume(self, info: StepInfo) -> float:  # pragma: no cover - interface
        raise NotImplementedError

    def get_state(self) -> dict:
        return {}

    def set_state(self, state: dict) -> None:
        pass

    def describe(self) -> dict:
        """A JSON description (type and parameters) recorded in final.json."""
        return {"type": type(self).__name__, **{k: v for k, v in vars(self).items()
                                                 if not k.startswith("_")}}


class Geometric(VolumeSchedule):
    """``V <- V (1 - dv)`` at every step (the paper: "by one percent or less")."""

    uses_step_change = False

    def __init__(self, dv=0.01):
        self.dv = number_in(dv, "Geometric: dv", float, 0.0, False, 1.0, False)

    def next_volume(self, info):
        return info.volume * (1.0 - self.dv)


class ConstantRate(VolumeSchedule):
    """``V <- V - dV`` (a^3 per step): a constant evaporation rate; ends at V = 0."""

    uses_step_change = False

    def __init__(self, dV):
        self.dV = number_in(dV, "ConstantRate: dV (a^3)", float, 0.0, False)

    def next_volume(self, info):
        return max(info.volume - self.dV, 0.0)


class Adaptive(VolumeSchedule):
    """``dv`` wherever the packing can change; larger steps (up to ``dv_max``) where it cannot.

    - Above the critical volume: the step is as large as the gaps between the circles of
      influence allow. With ``g = min_ij(angle_ij - psi_i - psi_j)`` over neighbours, the radius
      step keeps every psi from growing by more than ``g / 4`` (linearised,
      ``dpsi/dR = -a cos(beta) / (d^2 cos(psi))``); where circles touch (g <= 0) it is ``dv``.
    - Below it, only with ``grow_below_critical``: the step grows by 1.5x per step, up to
      ``dv_max``, while the scale-free shape changes by less than ``quiet_tol`` per step, and
      returns to ``dv`` at the first change. Off by default: a packing that is quiet for a long
      plateau can still rearrange later (N = 8 does at V ~ 0.06 V_c), and large steps can
      carry it over that instability into another final packing (measured: N = 8 ends at
      M = 21.654 instead of 21.156 for some seeds).
    """

    def __init__(self, dv=0.01, dv_max=0.1, quiet_tol=1e-5, grow_below_critical=False):
        # (each had been taken as given: dv 0.5 over dv_max 0.1 raised dv_max, dv -1 ran)
        self.dv = number_in(dv, "Adaptive: dv", float, 0.0, False, 1.0, False)
        self.dv_max = number_in(dv_max, "Adaptive: dv_max", float, self.dv, True, 1.0, False)
        self.quiet_tol = number_in(quiet_tol, "Adaptive: quiet_tol", float, 0.0, True)
        self.grow_below_critical = flag(grow_below_critical, "Adaptive: grow_below_critical")
        self._dv_now = self.dv

    def get_state(self):
        return {"dv_now": self._dv_now}

    def set_state(self, state):
        self._dv_now = float(state.get("dv_now", self.dv))

    def _clearance_step(self, info):
        st, pos = info.droplet, info.positions
        e = pos / np.linalg.norm(pos, axis=1)[:, None]
        k = min(len(pos), 7)
        dist, idx = cKDTree(e).query(e, k=k)
        ang = 2.0 * np.arcsin(np.clip(dist[:, 1:] / 2.0, 0.0, 1.0))
        gap = float(np.min(ang - st.psi[:, None] - st.psi[idx[:, 1:]]))
        if gap <= 0:
            return self.dv
        dpsi = np.abs(info.radii * st.cos_beta / (st.d ** 2 * np.cos(st.psi)))
        R_new = max(st.R - 0.25 * gap / float(np.max(dpsi)), 0.5 * st.R)
        V_new = liquid_volume(R_new, info.radii, info.contact_angles_deg)
        return float(np.clip(1.0 - V_new / info.volume, self.dv, self.dv_max))

    def next_volume(self, info):
        if not info.critical:
            self._dv_now = self._clearance_step(info)
        elif (not self.grow_below_critical or info.packing_changed
              or info.step_change >= self.quiet_tol):
            self._dv_now = self.dv
        else:
            self._dv_now = min(self.dv_max, 1.5 * self._dv_now)
        return info.volume * (1.0 - self._dv_now)


def check_schedule(schedule):
    """TypeError (one line naming it) unless ``schedule`` is a schedule object: an instance
    with ``next_volume``, ``get_state``, ``set_state`` and ``describe`` (a
    :class:`VolumeSchedule`), not a number, a name or a class."""
    methods = ("next_volume", "get_state", "set_state", "describe")
    if isinstance(schedule, type) or not all(callable(getattr(schedule, m, None))
                                             for m in methods):
        raise TypeError(f"schedule: {schedule!r:.60} is not a volume schedule (an object with "
                        "next_volume, e.g. Geometric(0.01); subclass VolumeSchedule)")


def schedule_from_dict(d):
    """Rebuild a provided schedule from its :meth:`VolumeSchedule.describe` dict."""
    kinds = {"Geometric": Geometric, "ConstantRate": ConstantRate, "Adaptive": Adaptive}
    d = dict(d)
    cls = kinds[d.pop("type")]
    return cls(**d)
