"""Every subscriber that reads a robot's pose from robot_state_t takes the pose the
message names in ``pose_source``: the encoder odometry, the firmware's SIP pose, or
none (dropped and counted). A default robot_state_t means what it always meant."""
from __future__ import annotations

import math

import lcm
import pytest

import lcmtypes
from mrobot_common.daemon import FakeClock
from mrobot_common.lcmbus import Bus
from mrobot_common.robot_pose import robot_pose

RS = lcmtypes.robot_state_t


def state(source, enc=(1.0, 2.0, 0.5), fw=(-3.0, 4.0, -1.0), rid=1, utime=1):
    m = RS()
    m.utime, m.robot_id, m.pose_source = utime, rid, source
    m.x_m, m.y_m, m.theta_rad = enc
    m.fw_x_m, m.fw_y_m, m.fw_theta_rad = fw
    return m


def test_robot_pose_follows_the_stated_source():
    assert robot_pose(state(RS.POSE_ENCODER)) == (1.0, 2.0, 0.5, RS.POSE_ENCODER)
    assert robot_pose(state(RS.POSE_FIRMWARE)) == (-3.0, 4.0, -1.0, RS.POSE_FIRMWARE)
    assert robot_pose(state(RS.POSE_NONE)) is None
    assert robot_pose(state(7)) is None                          # unknown source: no pose
    nan = (math.nan,) * 3
    assert robot_pose(state(RS.POSE_ENCODER, enc=nan)) is None
    # a firmware pose is not taken for the (NaN) encoder odometry, nor the reverse
    assert robot_pose(state(RS.POSE_FIRMWARE, enc=nan))[:3] == (-3.0, 4.0, -1.0)
    assert robot_pose(state(RS.POSE_ENCODER, fw=nan))[:3] == (1.0, 2.0, 0.5)
    assert RS().pose_source == RS.POSE_ENCODER                  # what the type meant before


def test_planner_uses_the_firmware_pose_when_stated():
    from host.planner.live import PlannerCore, TeamEntry
    from host.planner.params import P3DX, preset
    clock = FakeClock()
    bus = Bus(lcm.LCM("memq://"), clock.monotonic, clock.utime)
    core = PlannerCore(bus, clock, preset("ch4.3.3"), [TeamEntry(1, P3DX), TeamEntry(2, P3DX)])
    bus.publish("R1_STATE", state(RS.POSE_FIRMWARE, enc=(math.nan,) * 3, rid=1))
    bus.publish("R2_STATE", state(RS.POSE_NONE, rid=2))
    bus.drain(0)
    t1, t2 = core.tracks[1], core.tracks[2]
    assert (t1.x, t1.y) == (-3.0, 4.0) and t1.th == pytest.approx(-1.0)
    assert t2.received_at is None and core.count.bad_states == 1


def test_localizer_odometry_from_the_stated_source():
    from host.localizer.daemon import LocalizerCore
    clock = FakeClock()
    bus = Bus(lcm.LCM("memq://"), clock.monotonic, clock.utime)
    core = LocalizerCore(bus, clock, robot_ids=[1], initial_pose=(0.0, 0.0, 0.0))
    core.on_state("R1_STATE", state(RS.POSE_FIRMWARE, utime=1_000_000))
    tr = core.tracks[1]
    assert tr.filt.last_odom[1].tolist() == [-3.0, 4.0, -1.0]
    core.on_state("R1_STATE", state(RS.POSE_NONE, utime=1_100_000))
    assert tr.states_without_pose == 1
    # a change of source is a new odometry frame: no increment across it
    before = tr.filt.x.copy()
    core.on_state("R1_STATE", state(RS.POSE_ENCODER, utime=1_200_000))
    assert tr.filt.x.tolist() == before.tolist() and tr.pose_source == RS.POSE_ENCODER
    core.on_state("R1_STATE", state(RS.POSE_ENCODER, enc=(1.5, 2.0, 0.5), utime=1_300_000))
    moved = math.hypot(tr.filt.x[0] - before[0], tr.filt.x[1] - before[1])
    assert moved == pytest.approx(0.5, abs=1e-6)                  # the 0.5 m encoder increment


def test_replay_metrics_take_the_stated_pose(tmp_path):
    from host.replay.metrics import load_poses
    path = tmp_path / "run.lcmlog"
    log = lcm.EventLog(str(path), "w", overwrite=True)
    for k in range(5):
        ut = 1_000_000 + k * 200_000
        for rid, src in ((1, RS.POSE_FIRMWARE), (2, RS.POSE_NONE)):
            m = state(src, enc=(math.nan,) * 3, fw=(0.1 * k, 0.0, 0.0), rid=rid, utime=ut)
            log.write_event(ut, f"R{rid}_STATE", m.encode())
    log.close()
    counts = {}
    t, ids, x, y, th, rad, src = load_poses(str(path), dt=0.2, counts=counts)
    assert src == "R*_STATE" and ids == [1, 2]
    assert len(x) >= 4                                           # robot 1: the firmware pose
    assert x[:, 0].tolist() == pytest.approx([0.1 * k for k in range(len(x))])
    assert all(math.isnan(v) for v in x[:, 1])                   # robot 2: never a pose
    assert counts["bad_states"] == len(x)                         # each one counted


def test_console_team_view_shows_the_stated_pose():
    from host.console.teamview import TeamView
    clock = FakeClock()
    bus = Bus(lcm.LCM("memq://"), clock.monotonic, clock.utime)
    view = TeamView(bus, clock)
    view._on_state("R1_STATE", state(RS.POSE_FIRMWARE, enc=(math.nan,) * 3, rid=1))
    view._on_state("R2_STATE", state(RS.POSE_NONE, rid=2))
    assert (view.robots[1].state["x"], view.robots[1].state["y"]) == (-3.0, 4.0)
    assert math.isnan(view.robots[2].state["x"])          # no pose, not the NaN-free x_m
