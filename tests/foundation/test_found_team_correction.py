"""The team estimate as a correction of odometry (mrobot_common.team_correction): a
known odometry drift, carried over a real LCM bus (memq://), is corrected back to the
team pose."""
from __future__ import annotations

import math

import lcm
import pytest

import lcmtypes
from mrobot_common import channels
from mrobot_common.daemon import FakeClock
from mrobot_common.lcmbus import Bus
from mrobot_common.robot_pose import robot_pose
from mrobot_common.team_correction import TeamCorrection, compose, inverse

DRIFT = (0.5, -0.3, 0.1)        # odometry frame seen from the common frame, inverted below


def true_pose(t):                # straight line at constant heading: odometry linear in time
    return (1.0 + 0.2 * t, 2.0 + 0.1 * t, math.atan2(0.1, 0.2))


def odo_pose(t):
    return compose(inverse(DRIFT), true_pose(t))


def wire():
    clock = FakeClock()
    bus = Bus(lcm.LCM("memq://"), clock.monotonic, clock.utime)
    tc = TeamCorrection(stale_s=5.0)
    got = []

    def on_state(ch, m):
        tc.odometry(m.robot_id, m.utime, robot_pose(m)[:3])
        got.append(tc.pose(m.robot_id, robot_pose(m)[:3]))

    def on_team(ch, m):
        tc.team(m.robot_id, m.utime, (m.x_m, m.y_m, m.theta_rad), clock.monotonic())
    bus.subscribe(channels.get("STATE").regex(), on_state, lcmtypes.robot_state_t)
    bus.subscribe(channels.get("TEAM_POSE").regex(), on_team, lcmtypes.team_pose_t)
    return clock, bus, tc, got


def state(t, rid=3):
    m = lcmtypes.robot_state_t()
    m.robot_id, m.utime = rid, int(round((t + 1.0) * 1e6))    # never 0: Bus stamps 0
    m.x_m, m.y_m, m.theta_rad = odo_pose(t)
    return m


def team(t, rid=3):
    m = lcmtypes.team_pose_t()
    m.robot_id, m.utime = rid, int(round((t + 1.0) * 1e6))    # never 0: Bus stamps 0
    m.x_m, m.y_m, m.theta_rad = true_pose(t)
    return m


def test_drift_corrected_back_to_the_team_pose():
    clock, bus, tc, got = wire()
    for k in range(10):                                # 0.0 .. 0.9 s at 10 Hz
        bus.publish("R3_STATE", state(0.1 * k)); bus.drain(0)
    assert got == [None] * 10                          # no team pose yet: no pose
    bus.publish("R3_TEAM_POSE", team(0.45)); bus.drain(0)     # between two states
    assert tc.applied == 1 and tc.unmatched == 0
    assert tc.robots[3].T == pytest.approx(DRIFT, abs=1e-12)
    for k in range(10, 30):                            # odometry alone for two more seconds
        clock.advance(0.1)
        bus.publish("R3_STATE", state(0.1 * k)); bus.drain(0)
        assert got[-1] == pytest.approx(true_pose(0.1 * k), abs=1e-12)
        # the raw odometry is off by the drift
        assert math.dist(odo_pose(0.1 * k)[:2], true_pose(0.1 * k)[:2]) > 0.1
    assert not tc.stale(3, clock.monotonic())
    clock.advance(3.5)                                 # 5.5 s after the team pose
    assert tc.stale(3, clock.monotonic())
    assert tc.pose(3, odo_pose(3.0)) == pytest.approx(true_pose(3.0), abs=1e-12)  # still used


def test_team_pose_outside_the_history_is_counted_and_changes_nothing():
    clock, bus, tc, got = wire()
    for k in range(5):
        bus.publish("R3_STATE", state(0.1 * k)); bus.drain(0)
    bus.publish("R3_TEAM_POSE", team(0.2)); bus.drain(0)
    T = tc.robots[3].T
    bus.publish("R3_TEAM_POSE", team(0.9)); bus.drain(0)     # newer than any odometry
    bus.publish("R4_TEAM_POSE", team(0.2, rid=4)); bus.drain(0)  # no odometry of robot 4
    assert tc.unmatched == 2 and tc.applied == 1 and tc.robots[3].T == T
    assert tc.pose(4, (0.0, 0.0, 0.0)) is None
    tc.reset(3)                                        # odometry restarted: unknown again
    assert tc.pose(3, odo_pose(0.4)) is None


def test_interpolation_wraps_the_heading():
    tc = TeamCorrection()
    tc.odometry(1, 0, (0.0, 0.0, math.pi - 0.1))
    tc.odometry(1, 1000, (1.0, 0.0, -math.pi + 0.1))
    x, y, th = tc.odometry_at(1, 500)
    assert (x, y) == pytest.approx((0.5, 0.0)) and abs(abs(th) - math.pi) < 1e-12
