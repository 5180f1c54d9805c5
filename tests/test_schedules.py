"""Volume schedules."""
import numpy as np
import pytest

from omm_colloid.geometry import DropletState, liquid_volume
from omm_colloid.packing import load_reference_packing
from omm_colloid.protocol import DryingSettings, dry
from omm_colloid.schedules import (Adaptive, ConstantRate, Geometric, StepInfo, VolumeSchedule,
                                   schedule_from_dict)
from omm_colloid.system import Colloids


def _info(R, pos, critical=False, changed=True, step_change=np.inf, V=10.0):
    n = len(pos)
    st = DropletState(R, np.ones(n), np.full(n, 90.0))
    return StepInfo(volume=V, droplet=st, positions=pos, radii=np.ones(n),
                    contact_angles_deg=np.full(n, 90.0), critical=critical,
                    packing_changed=changed, step_change=step_change)


def test_geometric_and_constant_rate():
    info = _info(3.0, load_reference_packing(6) * 3.0)
    assert Geometric(0.02).next_volume(info) == pytest.approx(9.8)
    assert ConstantRate(4.0).next_volume(info) == pytest.approx(6.0)
    assert ConstantRate(40.0).next_volume(info) == 0.0
    with pytest.raises(ValueError):
        Geometric(1.5)


def test_adaptive_is_dv_where_circles_touch_and_larger_where_they_cannot():
    dirs = load_reference_packing(6)
    sched = Adaptive(0.01, 0.1, grow_below_critical=True)
    # octahedron at its critical radius: neighbouring circles touch -> dv
    Rc = 1.0  # d = sqrt(2) = 1 / sin(45 deg): touching
    assert sched.next_volume(_info(Rc, dirs * np.sqrt(2.0))) == pytest.approx(10.0 * 0.99)
    # a large droplet: wide gaps -> a larger step, capped at dv_max
    V6 = liquid_volume(6.0, np.ones(6), np.full(6, 90.0))
    big = sched.next_volume(_info(6.0, dirs * np.hypot(6.0, 1.0), V=V6))
    assert big == pytest.approx(0.9 * V6)
    # below V_c: grows while nothing changes, back to dv at a change
    assert sched.next_volume(_info(1.0, dirs, critical=True, changed=True)) == pytest.approx(9.9)
    v = [sched.next_volume(_info(1.0, dirs, critical=True, changed=False, step_change=0.0))
         for _ in range(3)]
    assert 9.9 > v[0] > v[1] > v[2] >= 9.0
    assert sched.next_volume(_info(1.0, dirs, critical=True, changed=True)) == pytest.approx(9.9)
    plain = Adaptive(0.01, 0.1)
    assert plain.next_volume(_info(1.0, dirs, critical=True, changed=False,
                                   step_change=0.0)) == pytest.approx(9.9)
    state = sched.get_state()
    again = schedule_from_dict(sched.describe())
    again.set_state(state)
    assert again.get_state() == state


def test_dry_accepts_a_user_schedule():
    class Halving(VolumeSchedule):
        def next_volume(self, info):
            return 0.97 * info.volume

    r = dry(Colloids.uniform(4, 90.0), DryingSettings(seed=0), schedule=Halving())
    assert r.status == "completed"
    assert r.second_moment == pytest.approx(6.0, rel=5e-3)
    vols = [f["volume"] for f in r.frames]
    np.testing.assert_allclose(np.array(vols[1:]) / np.array(vols[:-1]), 0.97)
    assert r.schedule["type"] == "Halving"
