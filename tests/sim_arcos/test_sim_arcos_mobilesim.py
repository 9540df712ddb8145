"""MobileSim emulation: the simulated laser as ARIA's ArSimulatedLaser drives and reads
it, SIMSTAT, SIM_SET_POSE and SIM_RESET; and the serial number ARIA keys on."""
from __future__ import annotations

import math
import struct

import pytest

from onboard.drivers.arcos_packet import frame
from onboard.drivers.arcos_sip import decode_config

from sim_arcos_helpers import CONFIG, PULSE, FakeRig

LRF_ENABLE, LRF_START, LRF_END, LRF_INC = 35, 36, 37, 38       # what ArSimulatedLaser sends
SIM_LRF_ENABLE, SIM_RESET, SIM_SET_POSE, SIM_STAT = 230, 225, 224, 237


class AriaSimLaser:
    """What ARIA's ArSimulatedLaser::simPacketHandler does with 0x60/0x61 packets
    (AriaCoda src/ArSimulatedLaser.cpp), restated: 0x60 starts with a pose it
    ignores (3 x int16); then total readings (int16), index of the first reading
    in this packet (int16), readings in it (uint8), and per reading the range
    (uint16, mm) plus, in 0x61, reflectance and two bytes it skips. Reading k lies
    at begin + k * increment degrees; a scan is complete when first + count >= total."""

    def __init__(self, begin, end, inc):
        self.begin, self.end, self.inc = begin, end, inc
        self.assembling = {}
        self.scans = []

    def handle(self, payload):
        pid = payload[0]
        if pid not in (0x60, 0x61):
            return False
        off = 1 + (6 if pid == 0x60 else 0)
        total, first = struct.unpack_from("<hh", payload, off)
        count = payload[off + 4]
        off += 5
        for k in range(count):
            (rng,) = struct.unpack_from("<H", payload, off)
            off += 2 + (3 if pid == 0x61 else 0)
            self.assembling[first + k] = (self.begin + (first + k) * self.inc, rng)
        if first + count >= total:
            self.scans.append([self.assembling[k] for k in sorted(self.assembling)])
            self.assembling = {}
        return True


def walls_world(tmp_path):
    """A 6 m x 4 m box; the robot at (1, 0.5) facing +x."""
    w = tmp_path / "box.toml"
    w.write_text('[world]\nwalls = [[-2, -1.5, 4, -1.5], [4, -1.5, 4, 2.5], [4, 2.5, -2, 2.5],'
                 ' [-2, 2.5, -2, -1.5]]\n[[robot]]\nstart = [1.0, 0.5, 0.0]\n')
    from sim.arcos.config import load_world
    return load_world(str(w))


def expected_range_mm(x, y, th, deg, laser_x=0.021):
    """Distance from the laser to the box walls along one ray (analytic)."""
    ox, oy = x + laser_x * math.cos(th), y + laser_x * math.sin(th)
    a = th + math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    ts = []
    if c > 1e-12:
        ts.append((4 - ox) / c)
    if c < -1e-12:
        ts.append((-2 - ox) / c)
    if s > 1e-12:
        ts.append((2.5 - oy) / s)
    if s < -1e-12:
        ts.append((-1.5 - oy) / s)
    return 1000 * min(t for t in ts if t > 0)


@pytest.mark.parametrize("enable_cmd", [LRF_ENABLE, SIM_LRF_ENABLE])
def test_scan_sequence_aria_accepts_with_ranges_matching_the_walls(tmp_path, enable_cmd):
    rig = FakeRig(n=1, world=walls_world(tmp_path))
    try:
        rig.handshake()
        # what ArSimulatedLaser::blockingConnect sends for an LMS2xx (-90..90, 0.5 deg)
        rig.send(LRF_START, -90)
        rig.send(LRF_END, 90)
        rig.send(LRF_INC, 50)
        if enable_cmd == LRF_ENABLE:
            rig.send(LRF_ENABLE, 2)
        else:   # SIM_LRF_ENABLE: int, then the laser index byte
            rig.write(frame(bytes((SIM_LRF_ENABLE, 0x3B, 2, 0, 0))))
        rig.run(0.35)
        laser = AriaSimLaser(-90, 90, 0.5)
        pkts = [p for _, p in rig.take()]
        assert sum(laser.handle(p) for p in pkts) >= 12         # 361 readings: 12 packets a scan
        assert all(p[0] == 0x61 for p in pkts if p[0] in (0x60, 0x61))   # extended (arg 2)
        assert len(laser.scans) >= 2
        scan = laser.scans[-1]
        assert len(scan) == 361 and scan[0][0] == -90 and scan[-1][0] == 90
        t = rig.sim.truth(0)
        err = [abs(r - expected_range_mm(t["x_m"], t["y_m"], t["theta_rad"], deg))
               for deg, r in scan]
        print(f"{len(scan)} readings, largest error against the walls {max(err):.2f} mm")
        assert max(err) <= 1.0
    finally:
        rig.close()


def test_laser_plain_packets_and_off(tmp_path):
    rig = FakeRig(n=1, world=walls_world(tmp_path))
    try:
        rig.handshake()
        rig.send(LRF_ENABLE, 1)                  # plain 0x60 packets, default 1 deg
        rig.run(0.25)
        laser = AriaSimLaser(-90, 90, 1.0)
        pkts = [p for _, p in rig.take() if p[0] in (0x60, 0x61)]
        assert pkts and all(p[0] == 0x60 for p in pkts)
        for p in pkts:
            laser.handle(p)
        assert len(laser.scans[-1]) == 181
        t = rig.sim.truth(0)
        assert laser.scans[-1][90][1] == pytest.approx(
            expected_range_mm(t["x_m"], t["y_m"], t["theta_rad"], 0), abs=1)
        rig.send(LRF_ENABLE, 0)
        rig.run(0.05)
        rig.take()
        rig.run(0.3)
        assert not [p for _, p in rig.take() if p[0] in (0x60, 0x61)]
    finally:
        rig.close()


def test_simstat_set_pose_and_reset():
    rig = FakeRig(n=1, starts=[(1.0, 2.0, 0.0)])
    try:
        rig.handshake()
        rig.send(SIM_STAT, 1)
        rig.run(0.15)
        stats = [p for _, p in rig.take() if p[0] == 0x62]
        assert len(stats) == 1
        p = stats[0]
        assert p[1:3] == b"\0\0"                          # two empty legacy strings
        flags, sim_ms, real_ms, last_ms = struct.unpack_from("<IHHH", p, 3)
        x, y, z, th = struct.unpack_from("<iiii", p, 13)
        assert (x, y, z, th) == (1000, 2000, 0, 0) and sim_ms == 100
        rig.write(frame(bytes((SIM_SET_POSE, 0x3B)) + struct.pack("<iii", -500, 300, 90)))
        rig.send(SIM_STAT, 2)
        rig.run(0.25)
        stats = [p for _, p in rig.take() if p[0] == 0x62]
        assert len(stats) >= 2
        assert struct.unpack_from("<iiii", stats[-1], 13) == (-500, 300, 0, 90)
        rig.send(SIM_RESET)
        rig.run(0.05)
        t = rig.sim.truth(0)
        assert (t["x_m"], t["y_m"]) == (1.0, 2.0)
        assert rig.sim.fleet.odo_x[0] == 0.0
    finally:
        rig.close()


def config_serial(rig):
    rig.send(CONFIG, 1)
    rig.run(0.05)
    return decode_config([p for _, p in rig.take() if p[0] == 0x20][-1]).serial_number


def test_serial_is_sim_only_when_emulating_mobilesim(tmp_path):
    w = tmp_path / "w.toml"
    w.write_text("[[robot]]\n[[robot]]\nmobilesim = false\n[[robot]]\nmobilesim = false\n"
                 'serial = "P3DX-0007"\n')
    from sim.arcos.config import load_world
    world = load_world(str(w))
    for robot, serial, laser in ((0, "SIM", True), (1, "ARCOS-SIM-1", False),
                                 (2, "P3DX-0007", False)):
        rig = FakeRig(n=3, robot=robot, world=world)
        try:
            rig.handshake()
            assert config_serial(rig) == serial
            rig.send(LRF_ENABLE, 1)
            rig.send(PULSE)
            rig.run(0.25)
            got = any(p[0] in (0x60, 0x61) for _, p in rig.take())
            assert got == laser
        finally:
            rig.close()
