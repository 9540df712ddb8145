"""World geometry on hand-computed layouts: sonar ranges, collisions, ground truth on LCM."""
from __future__ import annotations

import math

import lcm
import numpy as np

import lcmtypes
from mrobot_common.daemon import FakeClock
from onboard.drivers.arcos_sip import decode_sip
from sim.arcos import Simulator
from sim.arcos.world import World

from sim_arcos_helpers import VEL, FakeRig, make_config


def test_ray_ranges_hand_computed():
    w = World([[3.0, -5.0, 3.0, 5.0]])
    x = np.array([0.0, 2.0])
    y = np.array([0.0, 0.0])
    r = np.array([0.3, 0.3])
    rng = w.ray_ranges(np.array([0.0, 0.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.5, 0.0]),
                       np.array([0.0, math.pi / 4, 0.0, math.pi]), np.array([0, 0, 0, 0]),
                       x, y, r, 5.0)
    assert abs(rng[0] - 1.7) < 1e-9                     # disc of robot 1 before the wall
    assert abs(rng[1] - 3 * math.sqrt(2)) < 1e-9        # wall at 45 degrees
    assert abs(rng[2] - 3.0) < 1e-9                     # passes above the disc
    assert rng[3] == 5.0                                # nothing behind: max range


def test_wall_distance_and_blocking():
    w = World([[0.0, -1.0, 0.0, 1.0]])
    d = w.wall_distance(np.array([0.5, 0.0, 0.3]), np.array([0.0, 2.0, -1.4]))
    assert np.allclose(d[:, 0], [0.5, 1.0, 0.5])
    b = w.blocked(np.array([0.31, 0.31]), np.array([0.0, 0.0]),
                  np.array([0.29, 0.33]), np.array([0.0, 0.0]), np.array([0.3, 0.3]))
    assert b.tolist() == [True, False]                  # deeper in: blocked; away: free


def sonar_map(rig, seconds=0.35):
    rig.run(seconds)
    got = {}
    for _, p in rig.take():
        if p[0] in (0x32, 0x33):
            got.update(dict(decode_sip(p).sonars))
    return got


def test_sonar_ranges_against_wall_and_robot_in_sips():
    world = {"world": {"walls": [[2.0, -5.0, 2.0, 5.0]]},
             "robot": [{"start": [0, 0, 0]}, {"start": [0, 2.0, 0]}]}
    rig = FakeRig(n=2, world=world)
    try:
        rig.handshake()
        s = sonar_map(rig)
        assert len(s) == 16
        expect3 = round((2.0 - 0.166) / math.cos(math.radians(10)) * 1000)
        expect2 = round((2.0 - 0.148) / math.cos(math.radians(30)) * 1000)
        assert abs(s[3] - expect3) <= 1 and abs(s[4] - expect3) <= 1
        assert abs(s[2] - expect2) <= 1
        # sonar 0 at (69, 136) mm looking +y meets robot 1's disc (r = 0.3 m)
        expect0 = round((2.0 - math.sqrt(0.3 ** 2 - 0.069 ** 2) - 0.136) * 1000)
        assert abs(s[0] - expect0) <= 1
        assert s[11] == 5000 and s[12] == 5000           # rear: nothing within range
    finally:
        rig.close()


def test_sonar_follows_robot_heading():
    world = {"world": {"walls": [[-5.0, 1.5, 5.0, 1.5]]}, "robot": [{"start": [0, 0, 90]}]}
    rig = FakeRig(n=1, world=world)
    try:
        rig.handshake()
        s = sonar_map(rig)
        expect = round((1.5 - 0.166) / math.cos(math.radians(10)) * 1000)
        assert abs(s[3] - expect) <= 1 and abs(s[4] - expect) <= 1
    finally:
        rig.close()


def test_robots_collide_and_stop_with_stall_bits():
    world = {"robot": [{"start": [0, 0, 0]}, {"start": [2.0, 0, 180], "radius_m": 0.1}]}
    rig = FakeRig(n=2, world=world)
    try:
        rig.handshake()
        rig.send(VEL, 300)
        rig.pulse_run(8.0)
        f = rig.sim.fleet
        gap = math.hypot(f.x[1] - f.x[0], f.y[1] - f.y[0])
        assert 0.4 - 0.005 < gap < 0.4 + 0.01             # radii 0.3 + 0.1
        assert rig.sim.world.collisions_now == 1
        assert rig.sim.world.contact_events == 1
        s = decode_sip([p for _, p in rig.take() if p[0] in (0x32, 0x33)][-1])
        assert s.stall_bumpers & 0x0101 == 0x0101         # both wheels stalled
        assert s.stall_bumpers & 0x3E00                   # front bumpers
        rig.send(VEL, -200)                               # backing away is allowed
        rig.pulse_run(2.0)
        gap2 = math.hypot(f.x[1] - f.x[0], f.y[1] - f.y[0])
        assert gap2 > gap + 0.1
        assert rig.sim.world.collisions_now == 0
    finally:
        rig.close()


def test_robot_stops_at_wall():
    world = {"world": {"walls": [[1.0, -2.0, 1.0, 2.0]]}, "robot": [{"start": [0, 0, 0]}]}
    rig = FakeRig(n=1, world=world)
    try:
        rig.handshake()
        rig.send(VEL, 400)
        rig.pulse_run(5.0)
        x = rig.sim.fleet.x[0]
        assert 1.0 - 0.3 - 0.01 < x <= 1.0 - 0.3 + 1e-9
        assert rig.sim.fleet.stalled[0]
    finally:
        rig.close()


def test_ground_truth_on_lcm_memq():
    lc = lcm.LCM("memq://")
    got = []
    lc.subscribe("SIM_GROUND_TRUTH",
                 lambda ch, data: got.append(lcmtypes.sim_ground_truth_t.decode(data)))
    clock = FakeClock()
    cfg = make_config(2, world={"robot": [{"start": [0, 0, 0]}, {"start": [1.0, 2.0, 90],
                                                                 "radius_m": 0.1}]})
    sim = Simulator(cfg, clock=clock, lcm=lc)
    try:
        sim.start()
        sim.advance(1.0)
        while lc.handle_timeout(0) > 0:
            pass
        assert 9 <= len(got) <= 11                        # 10 Hz
        m = got[-1]
        assert m.n == 2 and list(m.robot_id) == [0, 1]
        assert abs(m.x_m[1] - 1.0) < 1e-9 and abs(m.y_m[1] - 2.0) < 1e-9
        assert abs(m.theta_rad[1] - math.pi / 2) < 1e-9
        assert list(m.radius_m) == [0.3, 0.1]
        assert m.seq == got[0].seq + len(got) - 1
        assert abs(m.sim_time_s - 0.9) < 0.11
    finally:
        sim.close()


def test_head_on_robots_never_interpenetrate():
    from onboard.drivers.arcos_packet import command
    world = {"robot": [{"start": [0, 0, 0]}, {"start": [1.5, 0, 180]}]}
    rig = FakeRig(n=2, world=world)
    other = None
    try:
        import serial
        other = serial.serial_for_url(rig.eps[1]["pty"], timeout=0)
        rig.handshake()
        for n in (0, 1, 2, 1):
            other.write(command(n))
            rig.run(0.02)
        other.write(command(4, 1) + command(VEL, 800))
        rig.send(VEL, 800)
        f = rig.sim.fleet
        min_gap = 9.0
        for _ in range(30):
            rig.send(0)
            other.write(command(0))
            rig.run(0.1)
            other.read(65536)
            min_gap = min(min_gap, math.hypot(f.x[1] - f.x[0], f.y[1] - f.y[0]))
        assert 0.6 - 1e-6 <= min_gap < 0.6 + 0.02
        assert rig.sim.world.collisions_now == 1 and rig.sim.world.contact_events == 1
    finally:
        if other is not None:
            other.close()
        rig.close()
