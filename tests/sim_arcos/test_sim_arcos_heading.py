"""Heading control (HEAD, DHEAD, DCHEAD) settles without overshoot and within the
CONFIGpac's rotational limits, with the motors' first-order lag in the loop."""
from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.drivers.arcos_sip import decode_config

from sim_arcos_helpers import CONFIG, DHEAD, HEAD, PULSE, SETRA, SETRV, FakeRig

DCHEAD = 22


def turn(rig, cmd, arg, seconds=6.0):
    """Send one heading command; return the unwrapped odometry and true headings
    (deg) and the true yaw rate (deg/s) sampled every physics step."""
    f = rig.sim.fleet
    odo, true, rate = [math.degrees(f.odo_th[0])], [math.degrees(f.th[0])], [0.0]
    rig.send(cmd, arg)
    t = 0.0
    while t < seconds:
        if int(t / 0.5) != int((t + rig.sim.dt) / 0.5):
            rig.send(PULSE)
        rig.run(rig.sim.dt)
        t += rig.sim.dt
        for lst, v in ((odo, math.degrees(f.odo_th[0])), (true, math.degrees(f.th[0]))):
            lst.append(lst[-1] + math.remainder(v - lst[-1], 360.0))
        rate.append(math.degrees(f.w_true[0]))
    return np.array(odo), np.array(true), np.array(rate)


def overshoot(path, start, target):
    """How far past the target the path went, in the direction of travel (deg)."""
    sign = 1.0 if target >= start else -1.0
    return max(0.0, float(((path - target) * sign).max()))


@pytest.fixture
def rig():
    r = FakeRig(n=1)
    r.handshake()
    r.run(0.1)
    yield r
    r.close()


LIMITS = [(100, 300), (300, 100), (1000, 500), (50, 60)]   # (deg/s^2, deg/s)


@pytest.mark.parametrize("racc,rvmax", LIMITS)
@pytest.mark.parametrize("delta", [-45, 90, -170, 5, 1])
def test_relative_heading_no_overshoot_within_limits(rig, racc, rvmax, delta):
    rig.send(SETRA, racc)
    rig.send(SETRA, -racc)
    rig.send(SETRV, rvmax)
    rig.run(0.05)
    f = rig.sim.fleet
    start = math.degrees(f.odo_th[0])
    odo, true, rate = turn(rig, DHEAD, delta)
    target = start + delta
    print(f"DHEAD {delta:+d} (accel {racc}, max {rvmax}): odometry overshoot "
          f"{overshoot(odo, start, target):.3f} deg, final {odo[-1] - target:+.3f} deg, "
          f"true overshoot {overshoot(true, true[0], true[0] + delta):.3f} deg")
    assert overshoot(odo, start, target) <= 1.0
    assert abs(odo[-1] - target) <= 0.5
    # --ideal robot: truth follows odometry
    assert overshoot(true, true[0], true[0] + delta) <= 1.0
    # limits: yaw rate never above RotVelMax, yaw acceleration never above RotAccel
    dt = rig.sim.dt
    assert np.abs(rate).max() <= rvmax * 1.01 + 0.5
    assert np.abs(np.diff(rate) / dt).max() <= racc * 1.02 + 1.0
    # the working values the servo used are the ones the CONFIGpac reports
    rig.send(CONFIG, 1)
    rig.run(0.05)
    c = decode_config([p for _, p in rig.take() if p[0] == 0x20][-1])
    assert (c.rot_accel, c.rot_decel, c.rot_vel_max) == (racc, racc, rvmax)


@pytest.mark.parametrize("goal", [270, 45, 180])
def test_absolute_heading_no_overshoot(rig, goal):
    f = rig.sim.fleet
    start = math.degrees(f.odo_th[0])
    odo, true, _ = turn(rig, HEAD, goal)
    target = start + math.remainder(goal - start, 360.0)
    assert overshoot(odo, start, target) <= 1.0
    assert abs(math.remainder(odo[-1] - goal, 360.0)) <= 0.5


def test_dchead_adds_to_the_last_goal_without_overshoot(rig):
    f = rig.sim.fleet
    start = math.degrees(f.odo_th[0])
    rig.send(DHEAD, 30)
    rig.run(0.3)
    odo, _, _ = turn(rig, DCHEAD, 30)       # goal: start + 60, not heading-now + 30
    assert overshoot(odo, start, start + 60) <= 1.0
    assert abs(odo[-1] - (start + 60)) <= 0.5


def test_before_the_fix_a_lagging_servo_overshoots():
    """The same turn servoed on the measured heading (what the simulator did
    before) overshoots by several degrees: the test above can fail."""
    from sim.arcos import physics, physics_one
    r = FakeRig(n=1)
    try:
        r.handshake()
        r.run(0.1)
        keep, keep_one = physics.Fleet._lag_carry, physics_one.lag_carry
        physics.Fleet._lag_carry = lambda self, dt: np.zeros(self.n)
        physics_one.lag_carry = lambda f, dt: 0.0           # the one-robot step's
        try:
            start = math.degrees(r.sim.fleet.odo_th[0])
            odo, _, _ = turn(r, DHEAD, -45)
        finally:
            physics.Fleet._lag_carry, physics_one.lag_carry = keep, keep_one
        assert overshoot(odo, start, start - 45) > 2.0
    finally:
        r.close()
