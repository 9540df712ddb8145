"""A burst of motion commands that reaches arcosd while its loop is busy is kept whole: on a
udpm bus LCM's receive thread queues at most 30 messages per subscription by default and
drops the rest without a word, so a rogue's burst went partly uncounted and could push the
planner's commands out with it. arcosd here is the real daemon core on the test's udpm
group, its LCM opened as its ``main`` opens it (a 2 MiB socket receive buffer: with the
kernel's default, 13 of the 300 datagrams were dropped beside two CPU hogs before LCM's
thread read them); the burst comes from another LCM instance, as another process's would."""
from __future__ import annotations

import time

import lcm

import lcmtypes
from mrobot_common import auth, channels
from mrobot_common.lcmbus import DEFAULT_RECV_BUF, Bus, open_lcm
from onboard.arcosd import ArcosDaemon, Settings
from test_safe_auth import keyfile

MC = lcmtypes.motion_cmd_t
ROBOT = 2
BURST = 300


def _forged(i: int) -> MC:
    m = MC()
    m.robot_id = ROBOT
    m.mode = MC.MODE_VELOCITY
    m.v_mps = 0.5
    m.auth.key_id = 1
    m.auth.counter = i + 1
    m.auth.mac = bytes(32)
    return m


def test_a_burst_of_forged_commands_is_counted_whole(udpm_url, tmp_path):
    ver = auth.Verifier(auth.KeySource(keyfile(tmp_path)), name="arcosd")
    bus = Bus(open_lcm(udpm_url, DEFAULT_RECV_BUF))
    d = ArcosDaemon(bus, ROBOT, "tcp://127.0.0.1:9", settings=Settings(calib_dir=None),
                    verifier=ver)
    d.start()
    try:
        pub = lcm.LCM(udpm_url)
        ch = channels.channel("MOTION_CMD", ROBOT)
        for i in range(BURST):                  # all of it before arcosd handles one
            pub.publish(ch, _forged(i).encode())
        deadline = time.monotonic() + 10
        while ver.counters["bad_mac"] < BURST and time.monotonic() < deadline:
            bus.drain(0.1)
        print(f"counted {ver.counters['bad_mac']} of {BURST} forged commands")
        assert ver.counters["bad_mac"] == BURST
        assert ver.counters["accepted"] == 0 and d.counters["cmd_accepted"] == 0
    finally:
        d.shutdown()
        d.loop.close()
