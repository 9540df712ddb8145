"""Decoders on hand-built packets; robot parameter tables."""
from __future__ import annotations

import struct

import pytest

from onboard.drivers.arcos_packet import PacketError
from onboard.drivers.arcos_params import MODELS, UnknownRobotError, params_for
from onboard.drivers.arcos_sip import (CONFIG_FIELDS, REQUIRED_CONFIG_FIELDS, Sip,
                                       build_config, build_sip, decode_config, decode_encoder,
                                       decode_sip, decode_sync2)


def hand_sip(tail=True, sonars=((2, 800), (9, 4000))):
    """A SIP written field by field with struct, independent of the builders."""
    b = bytes([0x33])
    b += struct.pack("<HHhhhBHhHB", 0x7FF0, 100, -1024, 250, -250, 121, 0x8103, 5, 0x0003, 90)
    b += bytes([len(sonars)]) + b"".join(struct.pack("<BH", n, r) for n, r in sonars)
    if tail:
        b += bytes([1, 2, 3, 0xF0, 0x0F]) + struct.pack("<HBhH", 1234, 3, -455, 2)
    return b


def test_decode_standard_sip_fields():
    s = decode_sip(hand_sip())
    assert s.moving
    assert (s.xpos, s.ypos, s.thpos) == (0x7FF0, 100, -1024)
    assert (s.l_vel, s.r_vel, s.battery_dv, s.control, s.flags, s.compass) == (250, -250, 121, 5, 3, 90)
    assert s.sonars == [(2, 800), (9, 4000)]
    assert (s.grip_state, s.anport, s.analog, s.digin, s.digout) == (1, 2, 3, 0xF0, 0x0F)
    assert (s.battery_x10, s.charge_state, s.rotvel, s.fault_flags) == (1234, 3, -455, 2)
    assert s.temperature is None and s.uc_time is None
    # STALL AND BUMPERS 0x8103: left stall, rear bit0, right stall, front bit 6
    assert s.stall_left and s.stall_right
    assert s.rear_bumpers == 0x01 and s.front_bumpers == 0x40
    assert s.motors_enabled
    assert s.battery_volts == pytest.approx(123.4)


def test_decode_sip_without_tail_and_with_extras():
    s = decode_sip(hand_sip(tail=False))
    assert s.grip_state is None and s.rotvel is None
    assert s.battery_volts == pytest.approx(12.1)
    # a partial tail: fields stop at the first one that does not fit
    p = hand_sip(tail=False) + bytes([7, 8, 9, 10, 11]) + b"\x01"
    s = decode_sip(p)
    assert s.digout == 11 and s.battery_x10 is None
    # optional extras after FAULTFLAGS, in ARIA's order whatever the model:
    # LATVEL, temperature, state of charge, uC time
    p = hand_sip() + struct.pack("<hbBI", 0, -127, 80, 123456)
    s = decode_sip(p)
    assert (s.latvel, s.temperature, s.state_of_charge, s.uc_time, s.flags3) == (
        0, -127, 80, 123456, None)
    s = decode_sip(hand_sip() + struct.pack("<hb", -30, 25))
    assert (s.latvel, s.temperature) == (-30, 25)


def test_decode_sip_errors_name_the_field():
    with pytest.raises(PacketError, match="THPOS"):
        decode_sip(hand_sip()[:5])
    with pytest.raises(PacketError, match="sonar 1 range"):
        decode_sip(hand_sip(tail=False)[:-1])
    with pytest.raises(PacketError, match="not a standard SIP"):
        decode_sip(b"\x20" + bytes(30))


def test_sip_builder_round_trip():
    s = Sip(moving=False, xpos=1, ypos=2, thpos=-3, l_vel=4, r_vel=5, battery_dv=130,
            stall_bumpers=0, control=0, flags=1, compass=0, sonars=[(0, 5000)],
            grip_state=0, anport=0, analog=0, digin=255, digout=255, battery_x10=130,
            charge_state=0, rotvel=15, fault_flags=0, latvel=0, temperature=-127)
    assert decode_sip(build_sip(s)) == s
    assert build_sip(decode_sip(hand_sip())) == hand_sip()


def _config_values():
    vals = {}
    for i, (name, kind) in enumerate(CONFIG_FIELDS):
        vals[name] = {"str0": f"s{i}", "u8": i, "i8": -i, "u16": 1000 + i, "i16": -100 - i,
                      "u32": 70000 + i}[kind]
    vals["drift_factor"], vals["ticks_mm"], vals["rev_count"] = -33, 128, 16570
    return vals


def hand_config(upto=None):
    fmt = {"u8": "<B", "i8": "<b", "u16": "<H", "i16": "<h", "u32": "<I"}
    vals = _config_values()
    b = b"\x20"
    for i, (name, kind) in enumerate(CONFIG_FIELDS):
        if upto is not None and i >= upto:
            break
        v = vals[name]
        b += v.encode() + b"\0" if kind == "str0" else struct.pack(fmt[kind], v)
    return b


def test_decode_config_full_and_field_order():
    c = decode_config(hand_config())
    v = _config_values()
    for name, _ in CONFIG_FIELDS:
        assert getattr(c, name) == v[name], name
    assert c.robot_class == "s0" and c.subclass == "s1" and c.name == "s9"
    assert (c.rev_count, c.drift_factor, c.ticks_mm) == (16570, -33, 128)
    assert build_config(c) == hand_config()


def test_decode_config_tolerates_missing_tail():
    # AMRISim stops after PowerbotChargeThreshold (field 57); older firmware after TicksMM
    for upto in (REQUIRED_CONFIG_FIELDS, 48, 57):
        c = decode_config(hand_config(upto))
        assert c.ticks_mm == 128
        assert getattr(c, CONFIG_FIELDS[upto][0]) is None
    # a partial optional uint16 at the end is ignored, not an error
    c = decode_config(hand_config(REQUIRED_CONFIG_FIELDS) + b"\x01")
    assert c.shutdown_voltage is None
    with pytest.raises(PacketError, match="ticks_mm"):
        decode_config(hand_config(REQUIRED_CONFIG_FIELDS - 1))


def test_decode_encoder_and_sync2():
    p = b"\x90" + struct.pack("<ii", -5, 2**31 - 1)
    assert decode_encoder(p) == (-5, 2**31 - 1)
    with pytest.raises(PacketError, match="right encoder"):
        decode_encoder(p[:-1])
    ident = decode_sync2(b"\x02MyRobot\0Pioneer\0p3dx-sh\0")
    assert (ident.name, ident.robot_class, ident.subclass) == ("MyRobot", "Pioneer", "p3dx-sh")
    assert decode_sync2(b"\x02A\0B\0c").subclass == "c"     # last NUL missing
    with pytest.raises(PacketError, match="robot subclass"):
        decode_sync2(b"\x02A\0B\0")


def test_params_tables_and_lookup():
    assert params_for("p3dx").dist_conv == 0.485
    assert params_for("P3DX-SH").dist_conv == 1.0
    assert params_for("p3dx-sh-lms1xx") is MODELS["p3dx-sh"]
    assert params_for("p3dx-sh-lms500") is MODELS["p3dx-sh"]
    assert params_for("amigo").vel_conv == pytest.approx(0.6154)
    assert params_for("amigo-sh").dist_conv == 1.0
    assert params_for("patrolbot").track_mm == params_for("patrolbot-sh").track_mm
    for key in ("p3dx", "p3dx-sh", "amigo", "amigo-sh", "patrolbot", "patrolbot-sh"):
        p = params_for(key)
        assert p.angle_conv == pytest.approx(0.001534, abs=1e-6)
        assert p.vel2_divisor == 20 and len(p.sonars) in (8, 16)
    assert params_for("p3dx-sh").ticks_mm == 128 and params_for("p3dx-sh").rev_count == 16570
    with pytest.raises(UnknownRobotError, match="'p3at-sh'"):
        params_for("p3at-sh", "Pioneer")
    with pytest.raises(UnknownRobotError):
        params_for("p3dx-shx")


def test_sip_fast_path_equals_field_by_field_decoder():
    import random

    from onboard.drivers.arcos_sip import _decode_sip_fields
    rnd = random.Random(3)
    for _ in range(300):
        ns = rnd.randint(0, 16)
        p = hand_sip(tail=rnd.random() < 0.7,
                     sonars=[(rnd.randrange(32), rnd.randrange(65536)) for _ in range(ns)])
        p += bytes(rnd.randrange(256) for _ in range(rnd.choice([0, 0, 1, 2, 6, 10])))
        try:
            slow = _decode_sip_fields(p)
        except PacketError:
            with pytest.raises(PacketError):
                decode_sip(p)
            continue
        assert decode_sip(p) == slow
