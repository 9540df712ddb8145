"""Firmware-side packet encoders: SYNC replies, standard SIP, CONFIGpac, ENCODERpac.

Payload layouts follow the protocol notes (§3.1, §6.1, §6.2, §6.3), ARIA's
``ArRobot::processMotorPacket`` / ``ArRobotConfigPacketReader`` and AMRISim's
``EmulatePioneer``; framing is the simulator's own (:mod:`sim.arcos.wire`). All
data fields are little-endian; strings in SYNC2 and CONFIGpac are NUL-terminated.

MobileSim packets (:func:`laser_packets`, :func:`simstat_payload`) follow AMRISim's
``LaserPacketGenerator::getPacket`` / ``sendSIMSTAT`` and ARIA's
``ArSimulatedLaser::simPacketHandler``.
"""
from __future__ import annotations

import struct
from dataclasses import dataclass, field

from sim.arcos.wire import frame

SIP_STOPPED = 0x32
SIP_MOVING = 0x33
CONFIG_PAC = 0x20
ENCODER_PAC = 0x90

# SIP FLAGS bits (§6.1 field 9)
FLAG_MOTORS = 0x0001
FLAG_SONAR_ALL = 0x001E     # sonar arrays 1-4 enabled
FLAG_ESTALL = 0x0040

_SIP_HEAD = struct.Struct("<BHHhhhBHhHBB")
_SIP_TAIL = struct.Struct("<BBBBBHBhH")
_SONAR = struct.Struct("<BH")
_ENC = struct.Struct("<Bii")


def sync_reply(n: int, name: str = "", robot_class: str = "", subclass: str = "") -> bytes:
    """Framed reply to SYNC0/1/2; SYNC2 carries name, class, subclass (NUL-terminated)."""
    if n == 2:
        body = b"".join(s.encode("latin-1") + b"\0" for s in (name, robot_class, subclass))
        return frame(bytes((2,)) + body)
    return frame(bytes((n,)))


def _clip16(v: int) -> int:
    return -32768 if v < -32768 else (32767 if v > 32767 else v)


@dataclass
class SipFields:
    """Values of one standard SIP, already in wire units."""

    xpos: int = 0            # encoder units, low 15 bits sent
    ypos: int = 0
    thpos: int = 0           # 2pi/4096 units, -2048..2047
    lvel: int = 0            # mm/s (/VelConvFactor)
    rvel: int = 0
    battery: int = 130       # volts x 10 (one byte; ARIA: x 0.1 V)
    stall_bumpers: int = 0
    control: int = 0
    flags: int = 0
    compass: int = 0
    sonars: list = field(default_factory=list)   # [(number, range_mm), ...]
    grip_state: int = 0
    anport: int = 0
    analog: int = 0
    digin: int = 0xFF
    digout: int = 0xFF
    battery_x10: int = 130   # volts x 10 again, 16 bits (ARIA: x 0.1 V; 13.0 V = 130)
    charge_state: int = 0
    rotvel: int = 0          # 0.1 deg/s
    fault_flags: int = 0
    moving: bool = False


def sip_payload(f: SipFields) -> bytes:
    """Standard SIP payload (type 0x32 stopped / 0x33 moving), fields 1-21 of §6.1."""
    parts = [_SIP_HEAD.pack(
        SIP_MOVING if f.moving else SIP_STOPPED,
        f.xpos & 0x7FFF, f.ypos & 0x7FFF, _clip16(f.thpos),
        _clip16(f.lvel), _clip16(f.rvel), max(0, min(255, f.battery)),
        f.stall_bumpers & 0xFFFF, _clip16(f.control), f.flags & 0xFFFF,
        f.compass & 0xFF, len(f.sonars))]
    for num, rng in f.sonars:
        parts.append(_SONAR.pack(num, max(0, min(0xFFFF, int(rng)))))
    parts.append(_SIP_TAIL.pack(
        f.grip_state & 0xFF, f.anport & 0xFF, f.analog & 0xFF, f.digin & 0xFF,
        f.digout & 0xFF, max(0, min(0xFFFF, f.battery_x10)), f.charge_state & 0xFF,
        _clip16(f.rotvel), f.fault_flags & 0xFFFF))
    return b"".join(parts)


def sip_packet(f: SipFields) -> bytes:
    return frame(sip_payload(f))


def encoder_payload(left: int, right: int) -> bytes:
    """ENCODERpac (0x90): left then right accumulated ticks, signed 32-bit LE (wrapping)."""
    def wrap32(v):
        return ((int(v) + 0x80000000) & 0xFFFFFFFF) - 0x80000000
    return _ENC.pack(ENCODER_PAC, wrap32(left), wrap32(right))


def encoder_packet(left: int, right: int) -> bytes:
    return frame(encoder_payload(left, right))


# CONFIGpac field order (§6.2): (name, struct code). "s" = NUL-terminated string.
CONFIG_FIELDS = (
    ("robot_class", "s"), ("subclass", "s"), ("serial", "s"), ("four_mots", "B"),
    ("rot_vel_top", "H"), ("trans_vel_top", "H"), ("rot_accel_top", "H"),
    ("trans_accel_top", "H"), ("pwm_max", "H"), ("name", "s"), ("sip_cycle_ms", "B"),
    ("host_baud", "B"), ("aux1_baud", "B"), ("has_gripper", "H"), ("front_sonar", "H"),
    ("rear_sonar", "B"), ("low_battery", "H"), ("rev_count", "H"), ("watchdog_ms", "H"),
    ("normal_mpacs", "B"), ("stall_val", "H"), ("stall_count", "H"), ("joy_vel", "H"),
    ("joy_rot_vel", "H"), ("rot_vel_max", "H"), ("trans_vel_max", "H"),
    ("rot_accel", "H"), ("rot_decel", "H"), ("rot_kp", "H"), ("rot_kv", "H"),
    ("rot_ki", "H"), ("trans_accel", "H"), ("trans_decel", "H"), ("trans_kp", "H"),
    ("trans_kv", "H"), ("trans_ki", "H"), ("front_bumps", "B"), ("rear_bumps", "B"),
    ("has_charger", "B"), ("sonar_cycle", "B"), ("reset_baud", "B"), ("has_gyro", "B"),
    ("drift_factor", "h"), ("aux2_baud", "B"), ("aux3_baud", "B"), ("ticks_mm", "H"),
    ("shutdown_voltage", "H"), ("firmware_version", "s"), ("gyro_cw", "H"),
    ("gyro_ccw", "H"), ("kinematics_delay", "B"), ("lat_vel_top", "H"),
    ("lat_accel_top", "H"), ("lat_vel_max", "H"), ("lat_accel", "H"), ("lat_decel", "H"),
    ("powerbot_charge_threshold", "H"),
)

_RANGES = {"B": (0, 255), "H": (0, 65535), "h": (-32768, 32767)}


def config_payload(values: dict) -> bytes:
    """CONFIGpac payload (type 0x20), fields 1-57 in order; missing numbers are 0.

    Out-of-range numbers are clamped to the field's width (a working value set
    by a client beyond the field cannot be represented on the wire).
    """
    out = bytearray((CONFIG_PAC,))
    for name, code in CONFIG_FIELDS:
        v = values.get(name, "" if code == "s" else 0)
        if code == "s":
            out += str(v).encode("latin-1").replace(b"\0", b"") + b"\0"
        else:
            lo, hi = _RANGES[code]
            out += struct.pack("<" + code, max(lo, min(hi, int(v))))
    return bytes(out)


def config_packet(values: dict) -> bytes:
    return frame(config_payload(values))


# --------------------------------------------------------------------------
# MobileSim extensions
# --------------------------------------------------------------------------

LASER_PAC = 0x60            # x, y, th (int16), then the readings (range uint16)
LASER_EXT_PAC = 0x61        # no pose; range uint16 + reflectance + 2 reserved bytes each
SIMSTAT_PAC = 0x62
LASER_PER_PACKET = 32       # AMRISim's MaxReadingsPerPacket


def laser_packets(ranges_mm, extended: bool, pose_units=(0, 0, 0)) -> bytes:
    """One scan as framed packets of at most 32 readings, first reading first.

    Each packet: total readings (int16), index of its first reading (int16),
    readings in it (uint8), then per reading the range in mm (uint16) and, in
    the extended form, reflectance and two reserved bytes; the extended form
    ends with the laser index and a flags byte (AMRISim). ARIA places reading
    k at ``start + k * increment`` degrees.
    """
    total = len(ranges_mm)
    out = []
    for first in range(0, total, LASER_PER_PACKET):
        chunk = ranges_mm[first:first + LASER_PER_PACKET]
        if extended:
            body = bytearray(struct.pack("<BhhB", LASER_EXT_PAC, total, first, len(chunk)))
            for r in chunk:
                body += struct.pack("<HBBB", max(0, min(0xFFFF, int(r))), 0, 0, 0)
            body += bytes((0, 0))
        else:
            x, y, th = pose_units
            body = bytearray(struct.pack("<BhhhhhB", LASER_PAC, _clip16(x), _clip16(y),
                                         _clip16(th), total, first, len(chunk)))
            for r in chunk:
                body += struct.pack("<H", max(0, min(0xFFFF, int(r))))
        out.append(frame(bytes(body)))
    return b"".join(out)


def simstat_payload(sim_ms: int, real_ms: int, last_ms: int, true_pose_mm_deg) -> bytes:
    """SIMSTAT (0x62): two empty legacy strings, flags (uint32), simulated, real
    and last cycle intervals (ms, uint16), true pose x, y, z (mm) and th (deg)
    (int32 each), latitude/longitude/altitude/DOP (int32; no map origin: 0, 0, 0,
    -1) and the odometry error x, y, th (int32, 0: not modelled)."""
    x, y, th = true_pose_mm_deg
    return (bytes((SIMSTAT_PAC,)) + b"\0\0"
            + struct.pack("<IHHH", 0, *(max(0, min(0xFFFF, int(v))) for v in
                                          (sim_ms, real_ms, last_ms)))
            + struct.pack("<iiii", int(x), int(y), 0, int(th))
            + struct.pack("<iiii", 0, 0, 0, -1)
            + struct.pack("<iii", 0, 0, 0))
