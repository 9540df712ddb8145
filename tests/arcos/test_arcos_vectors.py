"""Byte vectors for every SIP and CONFIGpac field, with the values and units ARIA reads.

The vectors are written here by hand (hex, one field per line) and packed with
``struct`` in ARIA's read order, never with the project's builders. Each is
checked three ways:

* ``aria_motor_packet`` / ``aria_config_packet`` below re-state what ARIA's
  ``ArRobot::processMotorPacket`` and ``ArRobotConfigPacketReader::packetHandler``
  read, in their order, with their conversions (AriaCoda ``src/ArRobot.cpp``,
  ``src/ArRobotConfigPacketReader.cpp``): the expected values in ARIA's units;
* the host driver decodes the vector and arcosd publishes it: every field must
  equal ARIA's value in the message's units;
* the simulator, given the same raw values, must emit exactly these bytes, so the
  simulator and the driver can no longer agree by construction.
"""
from __future__ import annotations

import math
import struct

import pytest

import lcmtypes
from onboard.arcos_messages import config_message, state_message
from onboard.arcos_sources import CalibrationSources
from onboard.drivers.arcos_params import params_for
from onboard.drivers.arcos_sip import decode_config, decode_encoder, decode_sip, decode_sync2
from onboard.odometry import SipPoseUnwrapper
from sim.arcos import sipgen
from sim.arcos.wire import frame as sim_frame

SIP = bytes.fromhex("".join("""
33
34 12
65 87
00 fc
06 ff
2c 01
7d
03 82
00 02
1f 00
2d
02
03 dc 05
0c e8 fd
11
02
c8
a5
5a
83 00
03
39 fe
02 01
00 00
fb
57
04 03 02 01
01 00 00 80
""".split()))
# type 0x33 (moving); XPOS 0x1234; YPOS 0x8765 (15 bits: 0x0765); THPOS -1024;
# L VEL -250; R VEL 300; BATTERY 125; STALL AND BUMPERS 0x8203; CONTROL 512;
# FLAGS 0x001F; COMPASS 45; 2 sonar readings (3: 1500, 12: 65000); GRIP_STATE
# 0x11; ANPORT 2; ANALOG 200; DIGIN 0xA5; DIGOUT 0x5A; BATTERYX10 131;
# CHARGESTATE 3; ROTVEL -455; FAULTFLAGS 0x0102; LATVEL 0; TEMPERATURE -5;
# STATE OF CHARGE 87; uC time 0x01020304; FLAGS3 0x80000001


class Buf:
    """ARIA's ArRobotPacket reads: bufToUByte, bufToByte, bufToUByte2, ..."""

    def __init__(self, payload):
        self.b, self.i = payload, 1          # after the packet id

    def left(self):
        return len(self.b) - self.i

    def _f(self, fmt):
        v = struct.unpack_from("<" + fmt, self.b, self.i)[0]
        self.i += struct.calcsize(fmt)
        return v

    def ubyte(self): return self._f("B")
    def byte(self): return self._f("b")
    def ubyte2(self): return self._f("H")
    def byte2(self): return self._f("h")
    def ubyte4(self): return self._f("I")

    def str(self):
        j = self.b.index(0, self.i)
        s = self.b[self.i:j].decode()
        self.i = j + 1
        return s


def aria_motor_packet(payload, p):
    """processMotorPacket's reads and conversions for the first SIP of a session
    (ARIA's encoder pose then starts at DistConv * x, DistConv * y, AngleConv * th)."""
    r = Buf(payload)
    out = {}
    x, y, th = r.ubyte2() & 0x7FFF, r.ubyte2() & 0x7FFF, r.byte2()
    out["x_mm"], out["y_mm"] = p.dist_conv * x, p.dist_conv * y
    out["th_deg"] = math.degrees(p.angle_conv * th)
    out["left_mmps"], out["right_mmps"] = p.vel_conv * r.byte2(), p.vel_conv * r.byte2()
    out["vel_mmps"] = (out["left_mmps"] + out["right_mmps"]) / 2
    out["battery_v"] = r.ubyte() * 0.1
    out["stall"] = r.byte2() & 0xFFFF
    out["control_deg"] = math.degrees(p.angle_conv * (r.byte2() - th))
    out["flags"] = r.ubyte2()
    out["compass_deg"] = 2 * r.ubyte()
    out["sonar"] = []
    for _ in range(r.byte()):
        n = r.byte()
        out["sonar"].append((n, round(r.ubyte2() * p.range_conv)))
    if r.left() > 0:
        out["anport_grip"], out["analog"], out["digin"], out["digout"] = (
            r.ubyte2(), r.byte() & 0xFF, r.byte() & 0xFF, r.byte() & 0xFF)
    out["real_battery_v"] = r.ubyte2() * 0.1 if r.left() > 0 else out["battery_v"]
    out["charge_state"] = r.ubyte() if r.left() > 0 else None
    out["rotvel_degps"] = (r.byte2() / 10.0 if r.left() > 0 else
                           math.degrees((out["right_mmps"] - out["left_mmps"]) / 2 * p.diff_conv))
    out["fault_flags"] = r.ubyte2() if r.left() > 0 else 0
    out["latvel"] = r.byte2() if r.left() > 0 else None
    out["temperature"] = r.byte() if r.left() > 0 else None
    out["state_of_charge"] = r.byte() if r.left() > 0 else None
    out["uc_time"] = r.ubyte4() if r.left() > 0 else None
    out["flags3"] = r.ubyte4() if r.left() > 0 else None
    return out


@pytest.mark.parametrize("model", ["p3dx-sh", "p3dx", "amigo"])
def test_sip_vector_every_field_in_arias_units(model):
    p = params_for(model)
    aria = aria_motor_packet(SIP, p)
    s = decode_sip(SIP)
    # raw fields, as ARIA reads them
    assert (s.moving, s.xpos, s.ypos, s.thpos, s.l_vel, s.r_vel) == (True, 0x1234, 0x0765,
                                                                     -1024, -250, 300)
    assert (s.battery_dv, s.stall_bumpers, s.control, s.flags, s.compass) == (
        125, 0x8203, 512, 0x1F, 45)
    assert s.sonars == [(3, 1500), (12, 65000)]
    assert (s.grip_state, s.anport) == (aria["anport_grip"] & 0xFF, aria["anport_grip"] >> 8)
    assert (s.analog, s.digin, s.digout) == (aria["analog"], aria["digin"], aria["digout"])
    assert (s.battery_x10, s.charge_state, s.rotvel, s.fault_flags) == (131, 3, -455, 0x0102)
    assert (s.latvel, s.temperature, s.state_of_charge, s.uc_time, s.flags3) == (
        aria["latvel"], aria["temperature"], aria["state_of_charge"], aria["uc_time"],
        aria["flags3"])
    # what arcosd publishes, in the message's units, equals ARIA's reading
    fw = SipPoseUnwrapper(p.dist_conv, p.angle_conv).update(s.xpos, s.ypos, s.thpos)
    m = state_message(1, 0, s, p, fw, None, lcmtypes.robot_state_t.POSE_FIRMWARE, (0, 0))
    assert m.fw_x_m * 1000 == pytest.approx(aria["x_mm"])
    assert m.fw_y_m * 1000 == pytest.approx(aria["y_mm"])
    assert math.degrees(m.fw_theta_rad) == pytest.approx(aria["th_deg"])
    assert m.left_wheel_mps * 1000 == pytest.approx(aria["left_mmps"])
    assert m.right_wheel_mps * 1000 == pytest.approx(aria["right_mmps"])
    assert m.v_mps * 1000 == pytest.approx(aria["vel_mmps"])
    assert math.degrees(m.omega_radps) == pytest.approx(aria["rotvel_degps"])
    assert m.battery_v == pytest.approx(aria["real_battery_v"]) == pytest.approx(13.1)
    assert m.fw_flags == aria["flags"] and m.motors_enabled
    assert m.stall_left and not m.stall_right           # bits 0 and 8
    assert (m.rear_bumpers, m.front_bumpers) == ((0x8203 >> 1) & 0x7F, (0x8203 >> 9) & 0x7F)
    assert [(i, round(r * 1000)) for i, r in zip(m.sonar_id, m.sonar_range_m)] == aria["sonar"]
    assert math.isnan(m.x_m) and m.pose_source == lcmtypes.robot_state_t.POSE_FIRMWARE


def test_sip_without_rotvel_uses_arias_diffconv_formula():
    p = params_for("p3dx-sh")
    short = SIP[:SIP.index(bytes.fromhex("83 00 03 39 fe"))]      # stops after DIGOUT
    aria = aria_motor_packet(short, p)
    s = decode_sip(short)
    m = state_message(1, 0, s, p, (0, 0, 0), None, 0, (0, 0))
    assert s.rotvel is None
    assert math.degrees(m.omega_radps) == pytest.approx(aria["rotvel_degps"])   # (R-L)/2*Diff
    assert m.battery_v == pytest.approx(aria["real_battery_v"]) == pytest.approx(12.5)


def test_simulator_emits_exactly_the_vector():
    f = sipgen.SipFields(xpos=0x1234, ypos=0x8765, thpos=-1024, lvel=-250, rvel=300,
                         battery=125, stall_bumpers=0x8203, control=512, flags=0x1F,
                         compass=45, sonars=[(3, 1500), (12, 65000)], grip_state=0x11,
                         anport=2, analog=200, digin=0xA5, digout=0x5A, battery_x10=131,
                         charge_state=3, rotvel=-455, fault_flags=0x0102, moving=True)
    ours = sipgen.sip_payload(f)
    n = len(ours)                 # the simulator sends fields 1-21, through FAULTFLAGS
    # it sends the 15 bits of XPOS/YPOS that ARIA reads (bit 15 of YPOS 0x8765 is 0)
    expected = SIP[:3] + bytes.fromhex("65 07") + SIP[5:n]
    assert ours == expected and n == len(SIP) - 12
    assert sim_frame(ours) == b"\xfa\xfb" + bytes((n + 2,)) + ours + struct.pack(
        ">H", _checksum_by_hand(ours))


def _checksum_by_hand(b):
    c = 0
    for i in range(0, len(b) - 1, 2):
        c = (c + b[i] * 256 + b[i + 1]) % 65536
    return c ^ b[-1] if len(b) % 2 else c


def test_checksum_examples_of_the_manual():
    # Manual-AROS: OPEN = FA FB 03 01 00 01; ENABLE 1 = FA FB 06 04 3B 01 00 05 3B
    assert sim_frame(b"\x01") == bytes.fromhex("fafb03010001")
    assert sim_frame(bytes.fromhex("043b0100")) == bytes.fromhex("fafb06043b0100053b")


# --------------------------------------------------------------------------
# CONFIGpac: every field, in ArRobotConfigPacketReader's order
# --------------------------------------------------------------------------

ARIA_CONFIG = [   # (name, ARIA read, value)
    ("robot_class", "str", "Pioneer"), ("subclass", "str", "p3dx-sh"),
    ("serial_number", "str", "P3DX-4711"), ("four_mots", "ubyte", 1),
    ("rot_vel_top", "ubyte2", 501), ("trans_vel_top", "ubyte2", 2202),
    ("rot_accel_top", "ubyte2", 1003), ("trans_accel_top", "ubyte2", 2004),
    ("pwm_max", "ubyte2", 1005), ("name", "str", "alpha"),
    ("sip_cycle_ms", "ubyte", 100), ("host_baud", "ubyte", 2), ("aux1_baud", "ubyte", 3),
    ("has_gripper", "ubyte2", 1), ("front_sonar", "ubyte2", 1), ("rear_sonar", "ubyte", 1),
    ("low_battery", "ubyte2", 115), ("rev_count", "ubyte2", 16570),
    ("watchdog_ms", "ubyte2", 2001), ("normal_mpacs", "ubyte", 0),
    ("stall_val", "ubyte2", 301), ("stall_count", "ubyte2", 201), ("joy_vel", "ubyte2", 302),
    ("joy_rot_vel", "ubyte2", 51), ("rot_vel_max", "ubyte2", 303),
    ("trans_vel_max", "ubyte2", 1204), ("rot_accel", "ubyte2", 105),
    ("rot_decel", "ubyte2", 106), ("rot_kp", "ubyte2", 41), ("rot_kv", "ubyte2", 21),
    ("rot_ki", "ubyte2", 2), ("trans_accel", "ubyte2", 307), ("trans_decel", "ubyte2", 308),
    ("trans_kp", "ubyte2", 42), ("trans_kv", "ubyte2", 32), ("trans_ki", "ubyte2", 3),
    ("front_bumps", "ubyte", 5), ("rear_bumps", "ubyte", 4), ("has_charger", "ubyte", 1),
    ("sonar_cycle", "ubyte", 40), ("reset_baud", "ubyte", 2), ("has_gyro", "ubyte", 1),
    ("drift_factor", "byte2", -123), ("aux2_baud", "ubyte", 4), ("aux3_baud", "ubyte", 0),
    ("ticks_mm", "ubyte2", 128), ("shutdown_voltage", "ubyte2", 105),
    ("firmware_version", "str", "2.1"), ("gyro_cw", "ubyte2", 7), ("gyro_ccw", "ubyte2", 8),
    ("kinematics_delay", "ubyte", 9), ("lat_vel_top", "ubyte2", 10),
    ("lat_accel_top", "ubyte2", 11), ("lat_vel_max", "ubyte2", 12), ("lat_accel", "ubyte2", 13),
    ("lat_decel", "ubyte2", 14), ("powerbot_charge_threshold", "ubyte2", 15),
]
_PACK = {"ubyte": "<B", "byte": "<b", "ubyte2": "<H", "byte2": "<h", "ubyte4": "<I"}


def config_vector():
    b = bytearray(b"\x20")
    for _, kind, v in ARIA_CONFIG:
        b += v.encode() + b"\0" if kind == "str" else struct.pack(_PACK[kind], v)
    return bytes(b)


def aria_config_packet(payload):
    r = Buf(payload)
    return {name: getattr(r, kind)() for name, kind, _ in ARIA_CONFIG}


def test_configpac_vector_every_field():
    vec = config_vector()
    assert len(vec) == 1 + sum(len(v) + 1 if k == "str" else struct.calcsize(_PACK[k])
                               for _, k, v in ARIA_CONFIG)
    aria = aria_config_packet(vec)
    assert aria == {n: v for n, _, v in ARIA_CONFIG}
    c = decode_config(vec)
    for name, _, v in ARIA_CONFIG:
        assert getattr(c, name) == aria[name], name
    # what arcosd publishes
    p = params_for("p3dx-sh")
    res = CalibrationSources(__import__("logging").getLogger("t")).resolve(c, p)
    m = config_message(1, c, None, res)
    FC = lcmtypes.firmware_config_t
    assert (m.robot_class, m.robot_subclass, m.serial_number, m.robot_name,
            m.firmware_version) == ("Pioneer", "p3dx-sh", "P3DX-4711", "alpha", "2.1")
    assert (m.sip_cycle_ms, m.watchdog_ms) == (100, 2001)
    assert (m.ticks_mm, m.drift_factor, m.rev_count) == (128, -123, 16570)
    assert (m.trans_vel_max_mmps, m.trans_accel_mmps2, m.trans_decel_mmps2) == (1204, 307, 308)
    assert (m.rot_vel_max_degps, m.rot_accel_degps2, m.rot_decel_degps2) == (303, 105, 106)
    assert (m.trans_vel_top_mmps, m.rot_vel_top_degps) == (2202, 501)
    assert (m.low_battery_dv, m.front_sonar, m.rear_sonar) == (115, 1, 1)
    assert (m.used_ticks_mm, m.used_rev_count, m.used_drift_factor) == (128, 16570, -123)
    assert (m.ticks_mm_source, m.rev_count_source, m.drift_factor_source) == (
        FC.SOURCE_FIRMWARE,) * 3


def test_simulator_configpac_is_exactly_the_vector():
    vals = {n: v for n, _, v in ARIA_CONFIG}
    vals["serial"] = vals.pop("serial_number")
    assert sipgen.config_payload(vals) == config_vector()


def test_configpac_newer_firmware_tail_is_read_as_aria_does():
    tail = struct.pack("<BHbHBHH", 1, 300, 55, 0x0103, 2, 20, 10) + b"B1.2\0" + struct.pack(
        "<Ih", 0x1F, -7)
    c = decode_config(config_vector() + tail)
    r = Buf(config_vector() + tail)
    [getattr(r, k)() for _, k, _ in ARIA_CONFIG]
    aria = (r.ubyte(), r.ubyte2(), r.byte(), r.ubyte2(), r.ubyte(), r.ubyte2(), r.ubyte2(),
            r.str(), r.ubyte4(), r.byte2())
    assert (c.pdb_port, c.gyro_rate_limit, c.high_temperature_shutdown, c.power_bits,
            c.battery_type, c.state_of_charge_low, c.state_of_charge_shutdown,
            c.bootloader_version, c.config_flags, c.gyro_fw_version) == aria


def test_encoder_and_sync2_vectors():
    assert decode_encoder(bytes.fromhex("90 10270000 f0d8ffff")) == (10000, -10000)
    ident = decode_sync2(b"\x02AMRISim\0Pioneer\0p3dx-sh\0")
    assert (ident.name, ident.robot_class, ident.subclass) == ("AMRISim", "Pioneer", "p3dx-sh")
    assert sipgen.encoder_payload(10000, -10000) == bytes.fromhex("90 10270000 f0d8ffff")
    assert sipgen.sync_reply(2, "AMRISim", "Pioneer", "p3dx-sh") == sim_frame(
        b"\x02AMRISim\0Pioneer\0p3dx-sh\0")
