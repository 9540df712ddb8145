"""The programs of Ch. 2.3-2.5 and the analysis (Eq. 2.1, Eq. 2.2, onset, crossing) on
known inputs."""
import math

import numpy as np
import pytest

from onboard import motion_programs as mp


def test_linear_program():
    p = mp.program("linear")
    assert [s.duration_s for s in p.stages] == [4, 4, 8, 4, 4] and p.duration_s == 24
    assert [s.accel_mmps2 for s in p.stages] == [10, -10, 0, 10, -10]
    assert p.setpoint(2.0)[:3] == (0, 20.0, 0.0)
    assert p.setpoint(4.0)[:3] == (1, 40.0, 0.0)
    assert p.setpoint(12.0)[:3] == (2, 0.0, 0.0)
    assert p.setpoint(18.0)[:3] == (3, 20.0, 0.0)
    assert p.setpoint(24.0)[0] == 5
    assert p.stages[p.repeat_of_first] == p.stages[0]


def test_rotational_program():
    p = mp.program("rotational")
    assert len(p.stages) == 7 and p.duration_s == 28
    ends = [p.stages[0].w0_degps] + [s.w1_degps for s in p.stages]
    assert ends == [0, 40, -40, 80, 40, 80, 0, -40]
    assert [s.alpha_degps2 for s in p.stages] == [10, -20, 30, -10, 10, -20, -10]
    assert all(s.v0_mmps == s.v1_mmps == 0 for s in p.stages)
    rep = p.stages[p.repeat_of_first]
    assert rep.w0_degps == 0 and abs(rep.alpha_degps2) == p.stages[0].alpha_degps2


def test_mixed_program():
    p = mp.program("mixed")
    assert len(p.stages) == 6 and p.duration_s == 24
    assert p.setpoint(2.0)[1:3] == (40.0, 0.0)
    assert p.setpoint(10.0)[1:3] == (0.0, 20.0)
    assert p.setpoint(22.0)[1:3] == (40.0, 0.0)


def test_stage_seconds_scale_the_program():
    p = mp.program("linear", 1.5)
    assert p.duration_s == pytest.approx(9.0) and p.stages[0].accel_mmps2 == pytest.approx(40 / 1.5)
    with pytest.raises(ValueError, match="unknown program"):
        mp.program("zigzag")


def test_differences_and_accumulated_average():
    t = np.arange(0, 2.05, 0.1)
    v = np.where(t < 1.0, 10 * t, 10 - 5 * (t - 1.0))        # two stages: +10, -5 mm/s^2
    stage = (t >= 1.0 - 1e-9).astype(int)
    a = mp.differences(t, v)
    assert math.isnan(a[0])
    assert np.allclose(a[1:10], 10) and np.allclose(a[12:], -5)
    acc = mp.accumulated_average(t, v, stage)
    assert math.isnan(acc[0]) and np.allclose(acc[1:10], 10)
    s1 = np.flatnonzero(stage == 1)
    assert math.isnan(acc[s1[0]]) and np.allclose(acc[s1[1:]], -5)


def test_accumulated_average_approaches_the_setting_with_noise():
    rng = np.random.default_rng(1)
    t = np.arange(0, 4.01, 0.1)
    v = 10 * t + rng.normal(0, 1.0, len(t))
    acc = mp.accumulated_average(t, v, np.zeros(len(t), int))
    a = mp.differences(t, v)
    # the per-cycle differences are noisy, Eq. 2.1 converges (Fig. 2.4)
    assert np.nanstd(a) > 5
    assert abs(acc[-1] - 10) < 1.0 and abs(acc[-1] - 10) < abs(acc[5] - 10) + 1.0


def test_eq22_integrates_a_circle():
    t = np.arange(0, 10.001, 0.1)
    v = np.full(len(t), 100.0)
    w = np.full(len(t), 18.0)                             # deg/s: half a turn in 10 s
    x, y, th = mp.integrate_eq22(t, v, w)
    r = 100.0 / math.radians(18.0)
    assert th[-1] == pytest.approx(math.pi)
    assert x[-1] == pytest.approx(0.0, abs=0.5) and y[-1] == pytest.approx(2 * r, rel=1e-3)
    # Eq. 2.2 itself: d = (v_s + v_e) dt / 2
    t2, v2 = np.array([0.0, 0.1]), np.array([10.0, 30.0])
    x2, _, _ = mp.integrate_eq22(t2, v2, np.zeros(2))
    assert x2[-1] == pytest.approx((10 + 30) * 0.1 / 2)


def test_onset_and_crossing():
    t = np.arange(0, 3, 0.1)
    v = np.clip((t - 1.25) * 100.0, 0, 100)                 # starts moving at 1.25 s
    assert mp.onset(t, v, 0.0, 1.0, 2.0) == pytest.approx(1.3)
    assert mp.onset(-v * 0, v, 0.0, -1.0, 2.0) is None
    assert mp.crossing(t, v, 10.0, 0.0) == pytest.approx(1.35)
    assert mp.crossing(t, -v, 10.0, 0.0, -1.0) == pytest.approx(1.35)
    assert mp.crossing(t, v, 500.0, 0.0) is None
