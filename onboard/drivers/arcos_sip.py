"""Decoders (and matching builders) for robot -> host packets.

* standard SIP, type 0x32 (stopped) / 0x33 (moving): 21 fields + optional tail
* CONFIGpac, type 0x20: field order of ARIA's config packet reader
* ENCODERpac, type 0x90: two signed 32-bit LE accumulated tick counts
* SYNC2 reply: name, class, subclass strings

Decoders take a payload as returned by :class:`PacketReader` (type byte first)
and raise :class:`PacketError` naming the field when a required field is
missing; optional tail fields are read only if bytes remain and are ``None``
otherwise. The builders exist for tests, benchmarks and firmware emulators.
"""
from __future__ import annotations

import dataclasses
import struct
from dataclasses import dataclass, field

from onboard.drivers.arcos_packet import FieldReader, FieldWriter, PacketError

SIP_STOPPED = 0x32
SIP_MOVING = 0x33
SIP_TYPES = (SIP_STOPPED, SIP_MOVING)
CONFIG_PAC = 0x20
ENCODER_PAC = 0x90
SYNC2_REPLY = 0x02


# --------------------------------------------------------------------------
# standard SIP
# --------------------------------------------------------------------------

@dataclass
class Sip:
    moving: bool
    xpos: int                 # 15-bit raw (encoder units, x DistConvFactor = mm)
    ypos: int
    thpos: int                # signed, 4096 units per turn
    l_vel: int                # wheel velocity units (x VelConvFactor = mm/s)
    r_vel: int
    battery_dv: int           # decivolts
    stall_bumpers: int
    control: int
    flags: int
    compass: int
    sonars: list = field(default_factory=list)   # [(number, raw range)]
    grip_state: int | None = None
    anport: int | None = None
    analog: int | None = None
    digin: int | None = None
    digout: int | None = None
    battery_x10: int | None = None
    charge_state: int | None = None
    rotvel: int | None = None     # 0.1 deg/s
    fault_flags: int | None = None
    latvel: int | None = None
    temperature: int | None = None
    state_of_charge: int | None = None
    uc_time: int | None = None
    flags3: int | None = None

    @property
    def motors_enabled(self) -> bool:
        return bool(self.flags & 0x01)

    @property
    def stall_left(self) -> bool:
        return bool(self.stall_bumpers & 0x0001)

    @property
    def stall_right(self) -> bool:
        return bool(self.stall_bumpers & 0x0100)

    @property
    def rear_bumpers(self) -> int:
        """Bits 1-7 of STALL AND BUMPERS (first bank = rear, per ARIA)."""
        return (self.stall_bumpers >> 1) & 0x7F

    @property
    def front_bumpers(self) -> int:
        """Bits 9-15 (second bank = front)."""
        return (self.stall_bumpers >> 9) & 0x7F

    @property
    def battery_volts(self) -> float:
        if self.battery_x10 is not None and self.battery_x10 > 0:
            return self.battery_x10 / 10.0
        return self.battery_dv / 10.0


_SIP_TAIL = (("grip_state", "u8"), ("anport", "u8"), ("analog", "u8"), ("digin", "u8"),
             ("digout", "u8"), ("battery_x10", "u16"), ("charge_state", "u8"),
             ("rotvel", "i16"), ("fault_flags", "u16"))
_SIP_EXTRA = (("latvel", "i16"), ("temperature", "i8"), ("state_of_charge", "u8"),
              ("uc_time", "u32"), ("flags3", "u32"))
_SIZES = {"u8": 1, "i8": 1, "u16": 2, "i16": 2, "u32": 4, "i32": 4}


_S_SIP_HEAD = struct.Struct("<BHHhhhBHhHBB")     # type .. SONAR COUNT: 20 bytes
_S_SONAR = struct.Struct("<BH")
_S_SIP_TAIL = struct.Struct("<BBBBBHBhH")       # GRIP_STATE .. FAULTFLAGS: 12 bytes


def decode_sip(payload: bytes) -> Sip:
    n = len(payload)
    if n >= 20 and payload[0] in SIP_TYPES:
        # fast path: struct for the fixed head, the sonar list and a complete tail
        (t, x, y, th, lv, rv, bat, sb, ctl, fl, comp, ns) = _S_SIP_HEAD.unpack_from(payload, 0)
        end = 20 + 3 * ns
        if n >= end:
            s = Sip(t == SIP_MOVING, x & 0x7FFF, y & 0x7FFF, th, lv, rv, bat, sb, ctl, fl, comp,
                    [_S_SONAR.unpack_from(payload, 20 + 3 * k) for k in range(ns)])
            if n == end + _S_SIP_TAIL.size:
                (s.grip_state, s.anport, s.analog, s.digin, s.digout, s.battery_x10,
                 s.charge_state, s.rotvel, s.fault_flags) = _S_SIP_TAIL.unpack_from(payload, end)
                return s
            if n == end:
                return s
    return _decode_sip_fields(payload)


def _decode_sip_fields(payload: bytes) -> Sip:
    r = FieldReader(payload)
    t = r.u8("type")
    if t not in SIP_TYPES:
        raise PacketError(f"not a standard SIP: type 0x{t:02x}")
    s = Sip(moving=(t == SIP_MOVING),
            xpos=r.u16("XPOS") & 0x7FFF, ypos=r.u16("YPOS") & 0x7FFF,
            thpos=r.i16("THPOS"), l_vel=r.i16("L VEL"), r_vel=r.i16("R VEL"),
            battery_dv=r.u8("BATTERY"), stall_bumpers=r.u16("STALL AND BUMPERS"),
            control=r.i16("CONTROL"), flags=r.u16("FLAGS"), compass=r.u8("COMPASS"))
    n = r.u8("SONAR COUNT")
    for i in range(n):
        s.sonars.append((r.u8(f"sonar {i} number"), r.u16(f"sonar {i} range")))
    for name, kind in _SIP_TAIL:
        if not r.has(_SIZES[kind]):
            return s
        setattr(s, name, getattr(r, kind)(name))
    # after FAULTFLAGS ARIA reads LATVEL, TEMPERATURE, STATE OF CHARGE, uC time
    # and FLAGS3 in this order whenever bytes remain, whatever the model
    # (processMotorPacket), so a firmware without lateral motion sends LATVEL 0
    for name, kind in _SIP_EXTRA:
        if not r.has(_SIZES[kind]):
            break
        setattr(s, name, getattr(r, kind)(name))
    return s


def build_sip(s: Sip) -> bytes:
    """Payload of a standard SIP; tail fields stop at the first ``None``."""
    w = FieldWriter(bytes((SIP_MOVING if s.moving else SIP_STOPPED,)))
    w.u16(s.xpos & 0x7FFF).u16(s.ypos & 0x7FFF).i16(s.thpos).i16(s.l_vel).i16(s.r_vel)
    w.u8(s.battery_dv).u16(s.stall_bumpers).i16(s.control).u16(s.flags).u8(s.compass)
    w.u8(len(s.sonars))
    for num, rng in s.sonars:
        w.u8(num).u16(rng)
    tail = _SIP_TAIL + _SIP_EXTRA
    for name, kind in tail:
        v = getattr(s, name)
        if v is None:
            break
        getattr(w, kind)(v, name)
    return w.getvalue()


# --------------------------------------------------------------------------
# CONFIGpac
# --------------------------------------------------------------------------

#: (attribute, kind) in wire order. Fields after ``REQUIRED_CONFIG_FIELDS``
#: are optional (newer firmware), read only while bytes remain.
CONFIG_FIELDS = (
    ("robot_class", "str0"), ("subclass", "str0"), ("serial_number", "str0"),
    ("four_mots", "u8"), ("rot_vel_top", "u16"), ("trans_vel_top", "u16"),
    ("rot_accel_top", "u16"), ("trans_accel_top", "u16"), ("pwm_max", "u16"),
    ("name", "str0"), ("sip_cycle_ms", "u8"), ("host_baud", "u8"), ("aux1_baud", "u8"),
    ("has_gripper", "u16"), ("front_sonar", "u16"), ("rear_sonar", "u8"),
    ("low_battery", "u16"), ("rev_count", "u16"), ("watchdog_ms", "u16"),
    ("normal_mpacs", "u8"), ("stall_val", "u16"), ("stall_count", "u16"),
    ("joy_vel", "u16"), ("joy_rot_vel", "u16"), ("rot_vel_max", "u16"),
    ("trans_vel_max", "u16"), ("rot_accel", "u16"), ("rot_decel", "u16"),
    ("rot_kp", "u16"), ("rot_kv", "u16"), ("rot_ki", "u16"),
    ("trans_accel", "u16"), ("trans_decel", "u16"),
    ("trans_kp", "u16"), ("trans_kv", "u16"), ("trans_ki", "u16"),
    ("front_bumps", "u8"), ("rear_bumps", "u8"), ("has_charger", "u8"),
    ("sonar_cycle", "u8"), ("reset_baud", "u8"), ("has_gyro", "u8"),
    ("drift_factor", "i16"), ("aux2_baud", "u8"), ("aux3_baud", "u8"),
    ("ticks_mm", "u16"),
    # optional tail
    ("shutdown_voltage", "u16"), ("firmware_version", "str0"),
    ("gyro_cw", "u16"), ("gyro_ccw", "u16"), ("kinematics_delay", "u8"),
    ("lat_vel_top", "u16"), ("lat_accel_top", "u16"), ("lat_vel_max", "u16"),
    ("lat_accel", "u16"), ("lat_decel", "u16"), ("powerbot_charge_threshold", "u16"),
    ("pdb_port", "u8"), ("gyro_rate_limit", "u16"), ("high_temperature_shutdown", "i8"),
    ("power_bits", "u16"), ("battery_type", "u8"), ("state_of_charge_low", "u16"),
    ("state_of_charge_shutdown", "u16"), ("bootloader_version", "str0"),
    ("config_flags", "u32"), ("gyro_fw_version", "i16"),
)
REQUIRED_CONFIG_FIELDS = 46   # through TicksMM

ConfigPac = dataclasses.make_dataclass(
    "ConfigPac", [(name, object, None) for name, _ in CONFIG_FIELDS])
ConfigPac.__doc__ = "Decoded CONFIGpac; missing optional tail fields are None."


def decode_config(payload: bytes):
    r = FieldReader(payload)
    t = r.u8("type")
    if t != CONFIG_PAC:
        raise PacketError(f"not a CONFIGpac: type 0x{t:02x}")
    c = ConfigPac()
    for i, (name, kind) in enumerate(CONFIG_FIELDS):
        if i >= REQUIRED_CONFIG_FIELDS and r.remaining() <= 0:
            break
        if i >= REQUIRED_CONFIG_FIELDS and kind != "str0" and not r.has(_SIZES[kind]):
            break
        setattr(c, name, getattr(r, kind)(f"CONFIGpac {name}"))
    return c


def build_config(c, upto: int | None = None) -> bytes:
    """Payload of a CONFIGpac with the first ``upto`` fields (default: until a None)."""
    w = FieldWriter(bytes((CONFIG_PAC,)))
    for i, (name, kind) in enumerate(CONFIG_FIELDS):
        if upto is not None and i >= upto:
            break
        v = getattr(c, name)
        if v is None:
            if i < REQUIRED_CONFIG_FIELDS:
                raise PacketError(f"CONFIGpac field {name} is required")
            break
        getattr(w, kind)(v, name)
    return w.getvalue()


# --------------------------------------------------------------------------
# ENCODERpac and SYNC2
# --------------------------------------------------------------------------

def decode_encoder(payload: bytes) -> tuple[int, int]:
    """(left, right) signed 32-bit accumulated encoder counts."""
    r = FieldReader(payload)
    t = r.u8("type")
    if t != ENCODER_PAC:
        raise PacketError(f"not an ENCODERpac: type 0x{t:02x}")
    return r.i32("left encoder"), r.i32("right encoder")


def build_encoder(left: int, right: int) -> bytes:
    def s32(v):
        return ((int(v) + 2**31) % 2**32) - 2**31
    return FieldWriter(bytes((ENCODER_PAC,))).i32(s32(left)).i32(s32(right)).getvalue()


@dataclass(frozen=True)
class RobotIdentity:
    name: str
    robot_class: str
    subclass: str


def decode_sync2(payload: bytes) -> RobotIdentity:
    """SYNC2 reply: three NUL-terminated strings (a missing last NUL is tolerated)."""
    r = FieldReader(payload)
    t = r.u8("type")
    if t != SYNC2_REPLY:
        raise PacketError(f"not a SYNC2 reply: type 0x{t:02x}")
    return RobotIdentity(r.str0("robot name"), r.str0("robot class"), r.str0("robot subclass"))


def build_sync2(name: str, robot_class: str, subclass: str) -> bytes:
    return FieldWriter(bytes((SYNC2_REPLY,))).str0(name).str0(robot_class).str0(subclass).getvalue()
