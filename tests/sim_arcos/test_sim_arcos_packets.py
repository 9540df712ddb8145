"""SIP cadence and fields, CONFIGpac, ENCODERpac — decoded with the driver's decoders."""
from __future__ import annotations

import math
import struct

import pytest

from onboard.drivers.arcos_sip import decode_config, decode_encoder, decode_sip
from sim.arcos.sipgen import CONFIG_FIELDS, config_payload

from sim_arcos_helpers import (CONFIG, ENCODER, HEAD, SETA, SETO, SETRA, SETRV, SETV, SONAR,
                               VEL, FakeRig)


@pytest.fixture
def rig():
    r = FakeRig(n=1, models=["p3dx-sh"])
    yield r
    r.close()


def sips_of(packets):
    return [(t, decode_sip(p)) for t, p in packets if p[0] in (0x32, 0x33)]


def test_sip_cadence_100ms_in_sim_time(rig):
    rig.handshake()
    rig.pulse_run(3.0)
    times = [t for t, _ in sips_of(rig.take())]
    assert len(times) in (29, 30, 31)
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert all(abs(g - 0.1) < 0.011 for g in gaps), gaps


def test_sip_has_all_21_fields(rig):
    rig.handshake()
    rig.run(0.25)
    payload = [p for _, p in rig.take() if p[0] in (0x32, 0x33)][-1]
    n_sonar = payload[19]
    # 1 type + 18 bytes (fields 1-10) + count + 3/reading + 12 bytes (fields 13-21)
    assert len(payload) == 1 + 18 + 1 + 3 * n_sonar + 12
    s = decode_sip(payload)
    for name in ("grip_state", "anport", "analog", "digin", "digout", "battery_x10",
                 "charge_state", "rotvel", "fault_flags"):
        assert getattr(s, name) is not None, name
    # both battery fields are volts x 10 (ARIA: x 0.1 V): 13.0 V is 130 in each
    assert s.battery_dv == 130 and s.battery_x10 == 130
    assert s.flags & 1                       # ENABLE 1 was sent
    assert s.flags & 0x1E                    # sonar on by default
    assert n_sonar == 8 and all(0 <= k < 16 for k, _ in s.sonars)


def test_xpos_low_15_bits_and_thpos_units(rig):
    rig.handshake()
    rig.sim.fleet.odo_x[0] = 40000.0        # beyond 15 bits (p3dx-sh: 1 mm units)
    rig.sim.fleet.odo_y[0] = -5.0
    rig.run(0.15)
    s = sips_of(rig.take())[-1][1]
    assert s.xpos == 40000 & 0x7FFF
    assert s.ypos == (-5) & 0x7FFF
    rig.send(HEAD, 90)
    rig.pulse_run(4.0)
    s = sips_of(rig.take())[-1][1]
    assert abs(s.thpos - 1024) <= 3          # 90 deg = 1024 units of 2pi/4096
    rig.send(SETO)
    rig.run(0.25)
    s = sips_of(rig.take())[-1][1]
    assert (s.xpos, s.ypos, s.thpos) == (0, 0, 0)


def test_p3dx_position_units_are_dist_conv():
    r = FakeRig(n=1, models=["p3dx"])
    try:
        r.handshake()
        r.send(VEL, 200)
        r.pulse_run(2.0)
        r.send(VEL, 0)
        r.pulse_run(1.5)
        s = sips_of(r.take())[-1][1]
        odo_mm = r.sim.fleet.odo_x[0]
        assert odo_mm > 200
        assert abs(s.xpos * 0.485 - odo_mm) < 1.0
    finally:
        r.close()


def test_configpac_fields(rig):
    rig.handshake()
    rig.send(CONFIG, 1)
    rig.run(0.05)
    cfgs = [p for _, p in rig.take() if p[0] == 0x20]
    assert len(cfgs) == 1
    c = decode_config(cfgs[0])
    assert (c.robot_class, c.subclass, c.serial_number, c.name) == ("Pioneer", "p3dx-sh", "SIM", "robot0")
    assert c.sip_cycle_ms == 100 and c.watchdog_ms == 2000
    assert (c.ticks_mm, c.drift_factor, c.rev_count) == (128, 0, 16570)
    assert c.trans_vel_top == 2200 and c.rot_vel_top == 500
    assert c.powerbot_charge_threshold is not None          # all 57 fields sent
    assert c.pdb_port is None                               # and no more
    assert c.firmware_version == "S.0"
    rig.send(SETV, 500)
    rig.send(SETRV, 90)
    rig.send(SETA, 200)
    rig.send(SETA, -400)
    rig.send(SETRA, 50)
    rig.send(SETRA, -70)
    rig.send(SETV, 9000)                                    # clamped to the top
    rig.send(CONFIG)
    rig.run(0.05)
    c = decode_config([p for _, p in rig.take() if p[0] == 0x20][0])
    assert (c.trans_vel_max, c.rot_vel_max) == (2200, 90)
    assert (c.trans_accel, c.trans_decel, c.rot_accel, c.rot_decel) == (200, 400, 50, 70)


def test_config_payload_field_layout_independent():
    """Walk the CONFIGpac bytes with our own field table (no driver code)."""
    vals = {"robot_class": "Pioneer", "subclass": "x", "serial": "SIM", "name": "n",
            "rev_count": 16570, "drift_factor": -12, "ticks_mm": 128, "rear_sonar": 1,
            "firmware_version": "S.0", "powerbot_charge_threshold": 77}
    p = config_payload(vals)
    pos, got = 1, {}
    for name, code in CONFIG_FIELDS:
        if code == "s":
            j = p.index(b"\0", pos)
            got[name] = p[pos:j].decode()
            pos = j + 1
        else:
            (got[name],) = struct.unpack_from("<" + code, p, pos)
            pos += struct.calcsize(code)
    assert pos == len(p) and len(CONFIG_FIELDS) == 57
    for k, v in vals.items():
        assert got[k] == v, k


def test_encoderpac_stream_follows_sip_and_is_monotonic(rig):
    rig.handshake()
    rig.send(ENCODER, 2)
    rig.send(VEL, 300)
    rig.pulse_run(2.0)
    pk = rig.take()
    types = [p[0] for _, p in pk]
    # every ENCODERpac comes right after a standard SIP
    for k, t in enumerate(types):
        if t == 0x90:
            assert types[k - 1] in (0x32, 0x33)
    enc = [decode_encoder(p) for _, p in pk if p[0] == 0x90]
    assert len(enc) >= 18
    lefts = [e[0] for e in enc]
    rights = [e[1] for e in enc]
    assert all(b >= a for a, b in zip(lefts, lefts[1:]))
    assert all(b >= a for a, b in zip(rights, rights[1:]))
    assert lefts[-1] > lefts[0] + 128 * 200                  # > 200 mm of wheel travel
    rig.send(ENCODER, 0)
    rig.run(0.05)
    rig.take()
    rig.run(0.5)
    assert not any(p[0] == 0x90 for _, p in rig.take())
    rig.send(ENCODER, 1)
    rig.run(0.5)
    assert sum(p[0] == 0x90 for _, p in rig.take()) == 1


def test_sonar_off_sends_no_readings(rig):
    rig.handshake()
    rig.send(SONAR, 0)
    rig.run(0.3)
    s = sips_of(rig.take())[-1][1]
    assert s.sonars == [] and not (s.flags & 0x1E)
    rig.send(SONAR, 1)
    rig.run(0.3)
    s = sips_of(rig.take())[-1][1]
    assert len(s.sonars) == 8


def test_rotvel_and_wheel_velocities_reported(rig):
    rig.handshake()
    rig.send(21, 30)                                         # RVEL 30 deg/s
    rig.pulse_run(3.0)
    s = sips_of(rig.take())[-1][1]
    assert abs(s.rotvel - 300) <= 5                          # 0.1 deg/s units
    track = rig.sim.fleet.fw_track_mm()[0]
    expect = math.radians(30) * track / 2
    assert abs(s.r_vel - expect) <= 2 and abs(s.l_vel + expect) <= 2


def test_world_file_name_and_serial_reach_sync2_and_configpac():
    from onboard.drivers.arcos_sip import decode_sync2
    r = FakeRig(n=1, world={"robot": [{"name": "alpha", "serial": "P3-0042", "model": "amigo"}]})
    try:
        got = r.handshake()
        ident = decode_sync2(got[2][1])
        assert (ident.name, ident.subclass) == ("alpha", "amigo")
        r.send(CONFIG)
        r.run(0.05)
        c = decode_config([p for _, p in r.take() if p[0] == 0x20][0])
        assert (c.serial_number, c.name, c.ticks_mm, c.rev_count) == ("P3-0042", "alpha", 33, 3629)
    finally:
        r.close()
