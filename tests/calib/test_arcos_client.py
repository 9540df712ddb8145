"""The tools' commands: one publish function per type, sequence numbers and the auth block
filled before a signer sees the message, so a MAC covers what goes on the wire."""
import hashlib
import hmac

import lcm

import lcmtypes
from mrobot_common.daemon import FakeClock
from mrobot_common.lcmbus import Bus
from onboard.arcos_client import ArcosClient, publish_motor_enable

KEY = b"k" * 32


def sign(msg):
    msg.auth.key_id = 7
    msg.auth.mac = bytes(32)
    msg.auth.mac = hmac.new(KEY, msg.encode(), hashlib.sha256).digest()


def verify(msg) -> bool:
    mac = bytes(msg.auth.mac)
    msg.auth.mac = bytes(32)
    ok = hmac.compare_digest(mac, hmac.new(KEY, msg.encode(), hashlib.sha256).digest())
    msg.auth.mac = mac
    return ok


def test_every_command_is_sequenced_and_signed_as_sent():
    lc = lcm.LCM("memq://")
    clock = FakeClock()
    got = []
    for ch, t in (("R3_MOTION_CMD", lcmtypes.motion_cmd_t),
                  ("R3_CALIB_WRITE", lcmtypes.calibration_write_t),
                  ("R3_MOTOR_ENABLE", lcmtypes.motor_enable_t)):
        lc.subscribe(ch, lambda c, d, t=t: got.append((c, t.decode(d))))
    client = ArcosClient(Bus(lc, clock.monotonic, clock.utime), 3, clock, pump=lambda t: None,
                         sender="onboard.calibrate", signer=sign)
    client.velocity(0.1, 0.0)
    client.velocity(0.2, 0.0)
    client.stop()
    client.request_config()
    m = lcmtypes.motor_enable_t()
    publish_motor_enable(client.bus, "R3_MOTOR_ENABLE", client._stamp(m), client.signer)
    while lc.handle_timeout(0) > 0:
        pass
    assert [c for c, _ in got] == ["R3_MOTION_CMD"] * 3 + ["R3_CALIB_WRITE", "R3_MOTOR_ENABLE"]
    cmds = [m for c, m in got if c == "R3_MOTION_CMD"]
    assert [m.seq for m in cmds] == [0, 1, 2]
    counters = [m.auth.counter for _, m in got]
    assert counters == sorted(counters) and len(set(counters)) == len(counters)
    for _, m in got:
        assert m.robot_id == 3 and m.utime == clock.utime()
        assert m.auth.sender_id == "onboard.calibrate" and m.auth.key_id == 7
        assert verify(m), m
    # tampering is detected: the MAC covers the whole message, seq included
    m = cmds[1]
    m.seq += 1
    assert not verify(m)


def test_unsigned_without_a_signer():
    lc = lcm.LCM("memq://")
    clock = FakeClock()
    got = []
    lc.subscribe("R0_MOTION_CMD", lambda c, d: got.append(lcmtypes.motion_cmd_t.decode(d)))
    ArcosClient(Bus(lc, clock.monotonic, clock.utime), 0, clock, pump=lambda t: None).stop()
    lc.handle_timeout(0)
    assert got[0].auth.key_id == 0 and bytes(got[0].auth.mac) == bytes(32)
    assert got[0].mode == lcmtypes.motion_cmd_t.MODE_STOP
