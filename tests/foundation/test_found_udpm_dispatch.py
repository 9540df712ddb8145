"""mrobot_common.udpm.UdpmReceiver.dispatch (the clock's receive path) against pending():
two receivers on one real udpm group inside the test namespace hear the same datagrams
(what lcm.LCM publishes on several channels, and foreign datagrams sent by hand); the one
that dispatches must hand on exactly what the other's pending() gives for the channel,
in order, and count received and dropped datagrams the same."""
from __future__ import annotations

import socket
import struct
import time

import lcm

from mrobot_common.udpm import UdpmReceiver, parse_udpm


def _sent(group, port, pub):
    """The datagrams of the test: LCM messages on the clock's channel, on others named like
    it, and foreign ones (not LCM, fragmented magic, no NUL after the channel)."""
    for i in range(5):
        pub.publish("SIM_CLOCK", bytes([i]) * (i + 3))
        pub.publish("SIM_CLOCK_ACK", b"ack%d" % i)
        pub.publish("SIM_CLOC", b"short")
    pub.publish("SIM_CLOCK", b"")
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
    for junk in (b"hello world, not lcm", b"LC02\0\0\0\1SIM_CLOCK", b"LC",
                 struct.pack(">II", 0x4C433033, 1) + b"SIM_CLOCK\0frag",
                 struct.pack(">II", 0x4C433032, 9) + b"SIM_CLOCK\0by hand"):
        s.sendto(junk, (group, port))
    s.close()


def test_dispatch_hands_on_what_pending_gives_for_the_channel_counted_the_same(udpm_url):
    group, port, _ = parse_udpm(udpm_url)
    by_pending, by_dispatch = UdpmReceiver(group, port), UdpmReceiver(group, port)
    pub = lcm.LCM(udpm_url)
    _sent(group, port, pub)
    listed, handed = [], []
    end = time.monotonic() + 5.0
    while time.monotonic() < end and (len(handed) < 7 or len(listed) < 7):
        listed.extend(m for m in by_pending.pending() if m[0] == "SIM_CLOCK")
        by_dispatch.dispatch("SIM_CLOCK", lambda ch, data: handed.append((ch, data)))
        time.sleep(0.01)
    time.sleep(0.1)                                     # anything late reaches both
    listed.extend(m for m in by_pending.pending() if m[0] == "SIM_CLOCK")
    by_dispatch.dispatch("SIM_CLOCK", lambda ch, data: handed.append((ch, data)))
    assert handed == listed
    assert [d for _, d in handed] == [bytes([i]) * (i + 3) for i in range(5)] + [b"", b"by hand"]
    assert (by_dispatch.received, by_dispatch.dropped) == (by_pending.received, by_pending.dropped)
    assert by_dispatch.dropped == 4 and by_dispatch.received >= 17
    by_pending.close()
    by_dispatch.close()


def test_dispatch_one_blocking_hands_on_the_same_and_times_out(udpm_url):
    """The bus clock's receiver thread: one blocking read a datagram (``set_wait``), the
    same datagrams handed on and counted as dispatch(); False once none comes within the
    receive timeout; back to non-blocking for the loop that reads the socket after it."""
    group, port, _ = parse_udpm(udpm_url)
    by_pending, one = UdpmReceiver(group, port), UdpmReceiver(group, port)
    one.set_wait(0.2)
    pub = lcm.LCM(udpm_url)
    _sent(group, port, pub)
    handed = []
    t0 = time.monotonic()
    while one.dispatch_one("SIM_CLOCK", lambda ch, data: handed.append((ch, data))):
        t0 = time.monotonic()
    waited = time.monotonic() - t0
    assert 0.15 <= waited < 2.0, waited                  # it blocked for the timeout
    listed = [m for m in by_pending.pending() if m[0] == "SIM_CLOCK"]
    assert handed == listed
    assert [d for _, d in handed] == [bytes([i]) * (i + 3) for i in range(5)] + [b"", b"by hand"]
    assert (one.received, one.dropped) == (by_pending.received, by_pending.dropped)
    one.set_wait(0)
    t0 = time.monotonic()
    assert not one.dispatch_one("SIM_CLOCK", lambda ch, data: handed.append((ch, data)))
    assert time.monotonic() - t0 < 0.1                   # non-blocking again
    one.dispatch("SIM_CLOCK", lambda ch, data: None)     # what the owning loop calls
    by_pending.close()
    one.close()
