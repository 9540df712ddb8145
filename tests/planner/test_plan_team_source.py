"""``--source team``: the planner runs on odometry corrected by the team localiser's
R<id>_TEAM_POSE (mrobot_common.team_correction), over memq:// with a FakeClock."""
from __future__ import annotations

import math

import lcm
import numpy as np
import pytest

import lcmtypes
from mrobot_common import channels
from mrobot_common.daemon import FakeClock
from mrobot_common.lcmbus import Bus
from mrobot_common.team_correction import compose, inverse
from host.planner.live import PlannerCore, TeamEntry, build_parser
from host.planner.params import P3DX, preset
from host.planner.placement import place

N = 6
MC = lcmtypes.motion_cmd_t


def poses():
    pl = place(N, np.full(N, P3DX.radius_m), 2.0, np.random.default_rng(4), max_gap=0.7)
    return [(float(x), float(y), float(t)) for x, y, t in zip(pl.x, pl.y, pl.theta)]


# each robot's odometry frame in the common frame: a different drift per robot
DRIFTS = [(0.4 * k - 1.0, 0.25 * (k % 3), 0.15 * k - 0.3) for k in range(N)]


def core(source):
    clock = FakeClock()
    bus = Bus(lcm.LCM("memq://"), clock.monotonic, clock.utime)
    c = PlannerCore(bus, clock, preset("ch4.3.3"), [TeamEntry(i + 1, P3DX) for i in range(N)],
                    source=source, team_stale_s=5.0)
    cmds = {}
    bus.subscribe(channels.get("MOTION_CMD").regex(),
                  lambda ch, m: cmds.__setitem__(m.robot_id, m), MC)
    nbrs = {}
    bus.subscribe(channels.get("LAYER_DEPTH").regex(),
                  lambda ch, m: nbrs.__setitem__(m.robot_id, sorted(m.neighbour_id)),
                  lcmtypes.layer_depth_t)
    return clock, bus, c, cmds, nbrs


def publish_states(bus, clock, true, drift, utime, robots=range(N)):
    for k in robots:
        m = lcmtypes.robot_state_t()
        m.robot_id, m.utime, m.v_mps, m.omega_radps = k + 1, utime, 0.1, 0.02 * k
        m.x_m, m.y_m, m.theta_rad = compose(inverse(drift[k]), true[k]) if drift else true[k]
        bus.publish(f"R{k + 1}_STATE", m)
    bus.drain(0)


def publish_team(bus, true, utime, robots=range(N)):
    for k in robots:
        m = lcmtypes.team_pose_t()
        m.robot_id, m.utime = k + 1, utime
        m.x_m, m.y_m, m.theta_rad = true[k]
        bus.publish(f"R{k + 1}_TEAM_POSE", m)
    bus.drain(0)


def commands(cmds):
    return {rid: (m.mode, m.accel_mps2, m.alpha_radps2) for rid, m in sorted(cmds.items())}


def test_team_source_commands_equal_those_from_the_true_poses():
    true = poses()
    # reference: a planner given the true poses directly
    clock0, bus0, ref, ref_cmds, ref_nbrs = core("state")
    publish_states(bus0, clock0, true, None, 2_000_000)
    ref.tick(); bus0.drain(0)
    assert all(m.mode == MC.MODE_ACCEL for m in ref_cmds.values()) and len(ref_cmds) == N
    assert any(ref_nbrs.values())

    # the same robots whose odometry drifted: the team poses take the drift out
    clock, bus, c, cmds, nbrs = core("team")
    publish_states(bus, clock, true, DRIFTS, 1_000_000)
    c.tick(); bus.drain(0)
    assert {m.mode for m in cmds.values()} == {MC.MODE_STOP}     # no team pose yet
    assert c.count.awaiting_team == N and c.count.missing_drops == N
    publish_team(bus, true, 1_000_000)
    assert c.count.team_poses == N
    publish_states(bus, clock, true, DRIFTS, 2_000_000)
    cmds.clear(); nbrs.clear()
    c.tick(); bus.drain(0)
    got, want = commands(cmds), commands(ref_cmds)
    assert got.keys() == want.keys()
    for rid in want:
        assert got[rid] == pytest.approx(want[rid], abs=1e-9), rid
    assert nbrs == ref_nbrs
    for k, tr in sorted(c.tracks.items()):
        assert (tr.x, tr.y, tr.th) == pytest.approx(true[k - 1], abs=1e-12)

    # the drifted odometry alone (--source state) gives other commands
    clock2, bus2, raw, raw_cmds, _ = core("state")
    publish_states(bus2, clock2, true, DRIFTS, 2_000_000)
    raw.tick(); bus2.drain(0)
    assert max(abs(a[1] - b[1]) + abs(a[2] - b[2])
               for a, b in zip(commands(raw_cmds).values(), want.values())) > 1e-3


def test_stale_unmatched_bad_and_restarted():
    true = poses()
    clock, bus, c, cmds, _ = core("team")
    publish_states(bus, clock, true, DRIFTS, 1_000_000)
    publish_team(bus, true, 1_000_000)
    publish_team(bus, true, 9_000_000, robots=[0])        # no odometry at that time
    assert c.count.team_unmatched == 1
    bad = lcmtypes.team_pose_t(); bad.robot_id = 2; bad.x_m = math.nan
    bus.publish("R2_TEAM_POSE", bad)
    other = lcmtypes.team_pose_t(); other.robot_id = 3
    bus.publish("R4_TEAM_POSE", other)                    # id does not match the channel
    bus.drain(0)
    assert c.count.bad_team_poses == 2
    for step in range(60):                                # 6 s of odometry, no new team pose
        clock.advance(0.1)
        publish_states(bus, clock, true, DRIFTS, 1_100_000 + 100_000 * step)
        c.tick(); bus.drain(0)
    assert c.count.team_stale > 0 and c.count.team_stale % N == 0
    assert cmds[1].mode == MC.MODE_ACCEL                  # still used when stale
    # robot 1's state stream restarts: its correction is void until the next team pose
    m = lcmtypes.robot_state_t(); m.robot_id, m.utime, m.seq = 1, 7_000_000, 0
    bus.publish("R1_STATE", m, stamp=False); bus.drain(0)
    c.tick(); bus.drain(0)
    assert c.count.team_resets == 1 and cmds[1].mode == MC.MODE_STOP
    assert cmds[2].mode == MC.MODE_ACCEL


def test_cli_accepts_team_source():
    a = build_parser().parse_args(["--source", "team", "--team-stale-after", "3"])
    assert a.source == "team" and a.team_stale_after == 3.0
