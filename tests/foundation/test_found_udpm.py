"""mrobot_common.udpm: reading LCM's udpm datagrams without LCM's receive thread. The
sender is the lcm library itself (lcm.LCM.publish), on a real udpm group inside the test
namespace; an lcm.LCM subscriber on the same port must keep receiving beside it."""
from __future__ import annotations

import select
import socket
import time

import lcm

import lcmtypes
from mrobot_common.udpm import ChannelReader, UdpmReceiver, parse_udpm


def _until(cond, timeout_s=5.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.005)
    return False


def test_parse_udpm_urls():
    assert parse_udpm("udpm://239.255.76.67:8667?ttl=0&recv_buf_size=4096") == ("239.255.76.67", 8667, 4096)
    assert parse_udpm("udpm://239.255.76.67:8667") == ("239.255.76.67", 8667, 0)
    assert parse_udpm("memq://") is None and UdpmReceiver.for_url("memq://") is None


def test_receives_what_lcm_publishes_beside_an_lcm_subscriber(udpm_url):
    group, port, _ = parse_udpm(udpm_url)
    rx = UdpmReceiver(group, port)
    pub = lcm.LCM(udpm_url)
    sub = lcm.LCM(udpm_url)
    heard = []
    sub.subscribe("SIM_CLOCK", lambda ch, data: heard.append(data))
    got = []
    msgs = []
    for i in range(3):
        m = lcmtypes.sim_clock_t()
        m.sim_us, m.seq, m.slowest = 10_000 * i, i, f"p[{i}]"
        msgs.append(m.encode())
        pub.publish("SIM_CLOCK", msgs[-1])
    pub.publish("OTHER", b"x")
    # (an lcm instance that subscribes first sends LCM_SELF_TEST to itself: not ours)
    assert _until(lambda: got.extend(m for m in rx.pending() if m[0] != "LCM_SELF_TEST")
                  or len(got) >= 4)
    while sub.handle_timeout(100) > 0 and len(heard) < 3:
        pass
    rx.close()
    assert got[:3] == [("SIM_CLOCK", d) for d in msgs] and got[3] == ("OTHER", b"x")
    assert lcmtypes.sim_clock_t.decode(got[2][1]).slowest == "p[2]"
    assert heard == msgs                           # the lcm subscriber still gets every one


def test_foreign_datagrams_are_dropped_and_counted(udpm_url):
    group, port, _ = parse_udpm(udpm_url)
    rx = UdpmReceiver(group, port)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 0)
    for junk in (b"hello world, not lcm", b"LC02\0\0\0\1no-nul-ends-this-channel", b"LC"):
        s.sendto(junk, (group, port))
    s.close()
    assert _until(lambda: rx.pending() == [] and rx.dropped == 3), rx.dropped
    rx.close()


def test_channel_reader_hands_over_only_its_channel(udpm_url, memq_lcm):
    seen = []
    reader = ChannelReader(udpm_url, "SIM_CLOCK_ACK", lambda ch, data: seen.append((ch, data)))
    assert reader.rx is not None                       # a socket of its own, no lcm instance
    pub = lcm.LCM(udpm_url)
    pub.publish("SIM_CLOCK", b"a")
    pub.publish("SIM_CLOCK_ACK", b"b")
    assert select.select([reader], [], [], 5.0)[0]
    assert _until(lambda: reader.handle_pending() or seen == [("SIM_CLOCK_ACK", b"b")])
    reader.close()
    mem = ChannelReader("memq://", "SIM_CLOCK_ACK", lambda ch, data: seen.append((ch, data)),
                        lc=memq_lcm)                   # no socket: the given lcm instance
    memq_lcm.publish("SIM_CLOCK_ACK", b"c")
    mem.handle_pending()
    mem.close()
    assert seen[-1] == ("SIM_CLOCK_ACK", b"c")
