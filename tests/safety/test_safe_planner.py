"""The planner's fault handling in-process (memq://, FakeClock): re-anchoring a robot whose
daemon restarted, the command repeat, signed commands, and the state queue that keeps a
large team's states through a long control cycle."""
from __future__ import annotations

import math

import lcm
import pytest

import lcmtypes
from host.planner.live import PlannerCore, TeamEntry
from host.planner.params import P3DX, preset
from mrobot_common import auth
from mrobot_common.daemon import FakeClock
from mrobot_common.lcmbus import Bus

RS = lcmtypes.robot_state_t


def state(rid, seq, x, y, th, fw=(0.0, 0.0, 0.0), v=0.0):
    m = RS()
    m.utime, m.seq, m.robot_id = 1, seq, rid
    m.x_m, m.y_m, m.theta_rad = x, y, th
    m.fw_x_m, m.fw_y_m, m.fw_theta_rad = fw
    m.v_mps, m.omega_radps = v, 0.0
    m.pose_source = RS.POSE_ENCODER
    return m


@pytest.fixture
def rig():
    clock = FakeClock()
    lc = lcm.LCM("memq://")
    bus = Bus(lc, clock.monotonic, clock.utime)
    team = [TeamEntry(1, P3DX, (1.0, 2.0, math.pi / 2)), TeamEntry(2, P3DX, (3.0, 2.0, 0.0))]
    core = PlannerCore(bus, clock, preset("ch4.3.3"), team)
    return clock, lc, bus, core


def test_restarted_daemon_is_reanchored_with_the_firmware_displacement(rig):
    clock, lc, bus, core = rig
    for k in range(5):     # robot 1 drove 0.5 m along its odometry x (common +y)
        lc.publish("R1_STATE", state(1, 10 + k, 0.1 * k + 0.1, 0.0, 0.0,
                                     fw=(5.0 + 0.1 * k + 0.1, 7.0, 0.3)).encode())
        bus.drain(0)
    tr = core.tracks[1]
    assert (tr.x, tr.y) == pytest.approx((1.0, 2.5))
    # the daemon restarts: its odometry starts at zero; the firmware kept integrating and
    # says the robot went on 0.2 m and turned 0.1 rad meanwhile
    lc.publish("R1_STATE", state(1, 0, 0.0, 0.0, 0.0, fw=(5.5 + 0.2 * math.cos(0.3),
                                                        7.0 + 0.2 * math.sin(0.3), 0.4)).encode())
    bus.drain(0)
    assert core.count.reanchors == 1 and core.count.reanchors_blind == 0
    assert (tr.x, tr.y) == pytest.approx((1.0, 2.7), abs=1e-9)
    assert tr.th == pytest.approx(math.pi / 2 + 0.1)
    # later odometry moves on from there
    lc.publish("R1_STATE", state(1, 1, 0.1, 0.0, 0.0, fw=(0, 0, 0)).encode())
    bus.drain(0)
    assert (tr.x, tr.y) == pytest.approx((1.0 + 0.1 * math.cos(math.pi / 2 + 0.1),
                                          2.7 + 0.1 * math.sin(math.pi / 2 + 0.1)))


def test_restart_without_a_usable_firmware_pose_assumes_no_motion(rig):
    clock, lc, bus, core = rig
    lc.publish("R2_STATE", state(2, 5, 1.0, 0.0, 0.0, fw=(1.0, 0.0, 0.0)).encode())
    bus.drain(0)
    lc.publish("R2_STATE", state(2, 0, 0.0, 0.0, 0.0, fw=(math.nan, 0.0, 0.0)).encode())
    bus.drain(0)
    tr = core.tracks[2]
    assert core.count.reanchors == 1 and core.count.reanchors_blind == 1
    assert (tr.x, tr.y) == pytest.approx((4.0, 2.0))


def test_commands_are_signed_and_repeated_with_fresh_counters(rig, tmp_path):
    clock, lc, bus, core = rig
    key = tmp_path / "k"
    auth.write_keyring(key, auth.Keyring(key, {1: b"\x07" * 32}, 1))
    core.signer = auth.Signer("planner@base", auth.KeySource(key), wall=clock.time,
                              mono=clock.monotonic)
    ver = auth.Verifier(auth.KeySource(key), clock=clock.monotonic)
    got = []
    bus.subscribe("R1_MOTION_CMD", lambda ch, m: got.append(m), lcmtypes.motion_cmd_t)
    for rid in (1, 2):
        lc.publish(f"R{rid}_STATE", state(rid, 1, 0.0, 0.0, 0.0).encode())
    bus.drain(0)
    core.tick()
    bus.drain(0)
    clock.advance(0.1)
    core.resend(0.2)
    bus.drain(0)
    clock.advance(0.3)
    core.resend(0.2)                     # older than the period: not repeated
    bus.drain(0)
    assert len(got) == 2 and got[0].mode == got[1].mode == got[0].MODE_ACCEL
    assert got[1].accel_mps2 == got[0].accel_mps2 and got[1].auth.counter > got[0].auth.counter
    assert [ver.check(m) for m in got] == [None, None]
    assert core.count.commands_resent == 2 and got[0].valid_for_s == pytest.approx(0.4)


@pytest.mark.parametrize("capacity,lost", [(30, True), (2000, False)])
def test_state_queue_keeps_a_large_teams_states_through_a_long_cycle(capacity, lost, udpm_url):
    """500 states arrive over udpm while the planner is busy (one 1 s cycle of 50 robots at
    10 Hz): LCM's receive thread keeps only 30 per subscription by default and drops the
    rest, silently; the planner's queue keeps them."""
    import time
    clock = FakeClock()
    lc = lcm.LCM(udpm_url + "&recv_buf_size=4194304")
    bus = Bus(lc, clock.monotonic, clock.utime)
    core = PlannerCore(bus, clock, preset("ch4.3.3"), [TeamEntry(i, P3DX) for i in range(50)],
                       state_queue=capacity)
    tx = lcm.LCM(udpm_url)
    for k in range(10):
        for i in range(50):
            tx.publish(f"R{i}_STATE", state(i, k, float(i), 0.0, 0.0).encode())
        time.sleep(0.01)
    time.sleep(0.5)                      # the planner is busy: nothing handled yet
    while bus.drain(0.05):
        pass
    if lost:                             # only the first 30 arrivals were kept
        assert core.count.states == capacity
    else:
        assert core.count.states == 500 and core.count.lost_states == 0
