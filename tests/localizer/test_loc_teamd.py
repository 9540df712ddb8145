"""The team localisation daemon over a real LCM bus (memq://): odometry, board fixes and
sightings in, every robot's team pose out; malformed messages dropped and counted."""
from __future__ import annotations

import math

import lcm
import numpy as np
import pytest

import lcmtypes
from mrobot_common import channels
from mrobot_common.daemon import FakeClock
from mrobot_common.lcmbus import Bus
from host.localizer import teamd
from host.localizer.fusion import compose, relative


def _state(rid, utime, pose):
    m = lcmtypes.robot_state_t()
    m.utime, m.robot_id = utime, rid
    m.pose_source = lcmtypes.robot_state_t.POSE_ENCODER
    m.x_m, m.y_m, m.theta_rad = pose
    return m


def _fix(rid, utime, pose, sigma=(0.01, 0.01, 0.005)):
    m = lcmtypes.board_fix_t()
    m.utime, m.robot_id, m.board_id = utime, rid, 1
    m.x_m, m.y_m, m.theta_rad = pose
    m.covariance = np.diag(np.square(sigma)).reshape(-1).tolist()
    return m


def _sight(obs, tgt, utime, rel, sigma=(0.02, 0.01, 0.03)):
    m = lcmtypes.robot_sighting_t()
    m.utime, m.observer_id, m.target_id = utime, obs, tgt
    m.dx_m, m.dy_m, m.dtheta_rad = rel
    m.covariance = np.diag(np.square(sigma)).reshape(-1).tolist()
    return m


def test_team_pose_of_a_robot_seen_only_by_another():
    lc = lcm.LCM("memq://")
    clock = FakeClock()
    bus = Bus(lc, clock.monotonic, clock.utime)
    core = teamd.TeamCore(bus, clock, initial={1: (1.0, 1.0, 0.0)})
    out = {}
    bus.subscribe(channels.get("TEAM_POSE").regex(), lambda ch, m: out.__setitem__(m.robot_id, m),
                  lcmtypes.team_pose_t)
    rng = np.random.default_rng(1)
    truth = {1: np.array([1.0, 1.0, 0.0]), 2: np.array([3.0, 1.2, 0.3])}
    odom = {1: np.zeros(3), 2: np.zeros(3)}
    t0 = clock.utime()
    for k in range(1, 601):                       # 60 s at 10 Hz
        t = t0 + k * 100_000
        for rid, w in ((1, 0.02), (2, -0.03)):
            d = np.array([0.02, 0.0, w * 0.1])
            truth[rid] = compose(truth[rid], d)
            odom[rid] = compose(odom[rid], d * np.array([1.04, 1.0, 1.0]) + [0, 0, 0.0006])
            bus.publish(channels.channel("STATE", rid), _state(rid, t, odom[rid]))
        if k % 20 == 0:
            bus.publish(channels.channel("BOARD_FIX", 1),
                        _fix(1, t, truth[1] + rng.normal(0, [0.01, 0.01, 0.005])))
        if k % 10 == 0:
            rel = relative(truth[1], truth[2]) + rng.normal(0, [0.02, 0.01, 0.03])
            bus.publish(channels.channel("SIGHTING", 1), _sight(1, 2, t, rel))
            bus.drain(0.0)
            clock.advance(1.0)
            core.tick(t)
    bus.drain(0.0)
    assert set(out) == {1, 2}
    for rid in (1, 2):
        m = out[rid]
        assert math.hypot(m.x_m - truth[rid][0], m.y_m - truth[rid][1]) < 0.05, (rid, m.x_m, m.y_m)
        C = np.array(m.covariance).reshape(3, 3)
        assert np.all(np.isfinite(C)) and 0 < C[0, 0] < 0.05 ** 2
    assert out[1].board_accepted >= 25 and out[1].sighting_accepted >= 55
    dead = np.hypot(*(compose(np.array([3.0, 1.2, 0.3]), odom[2]) - truth[2])[:2])
    assert dead > 0.3                              # its odometry alone would be far off


def test_malformed_messages_are_dropped_and_counted():
    lc = lcm.LCM("memq://")
    clock = FakeClock()
    bus = Bus(lc, clock.monotonic, clock.utime)
    core = teamd.TeamCore(bus, clock, initial={1: (0.0, 0.0, 0.0)})
    bus.publish(channels.channel("BOARD_FIX", 1), _fix(1, 1, (float("nan"), 0.0, 0.0)))
    bad_cov = _fix(1, 1, (0.0, 0.0, 0.0))
    bad_cov.covariance = [1.0, 2.0, 0, 2.0, 1.0, 0, 0, 0, 1.0]          # not positive definite
    bus.publish(channels.channel("BOARD_FIX", 1), bad_cov)
    bus.publish(channels.channel("BOARD_FIX", 2), _fix(1, 1, (0.0, 0.0, 0.0)))  # id mismatch
    bus.publish(channels.channel("SIGHTING", 1), _sight(1, 1, 1, (1.0, 0.0, 0.0)))  # itself
    bus.publish(channels.channel("SIGHTING", 1), _sight(1, 2, 1, (math.inf, 0.0, 0.0)))
    bus.drain(0.0)
    assert sum(core.dropped.values()) == 5 and core.ts.queue == []


@pytest.mark.parametrize("spec", ["1:abc", "1:1,2", "x:1,2,3", "1:1,nan,0"])
def test_bad_initial_pose_is_a_usage_error(spec, capsys):
    assert teamd.main(["--initial-pose", spec, "--lcm-url", "memq://"]) == 2
    assert "--initial-pose" in capsys.readouterr().err


@pytest.mark.parametrize("args", [["--lag", "0"], ["--lag", "inf"], ["--rate", "-1"]])
def test_bad_rate_or_lag_is_a_usage_error(args, capsys):
    with pytest.raises(SystemExit) as e:                 # refused by the parser
        teamd.main(args + ["--lcm-url", "memq://"])
    assert e.value.code == 2 and args[0] in capsys.readouterr().err
