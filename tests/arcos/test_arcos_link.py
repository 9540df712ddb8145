"""ArcosLink session state machine, driven byte-exactly with a FakeClock."""
from __future__ import annotations

import pytest

from mrobot_common.daemon import FakeClock
from onboard.drivers import arcos_commands as C
from onboard.drivers.arcos_link import (CLOSING, OPENING, SYNCING, UP, ArcosLink, LinkDown,
                                        SerialTransport, check_url)
from onboard.drivers.arcos_packet import PacketReader, frame, parse_command
from onboard.drivers.arcos_params import UnknownRobotError
from onboard.drivers.arcos_sip import Sip, build_config, build_encoder, build_sip, build_sync2
from arcos_fw_peer import default_config


def sip():
    return Sip(moving=False, xpos=0, ypos=0, thpos=0, l_vel=0, r_vel=0, battery_dv=130,
               stall_bumpers=0, control=0, flags=1, compass=0)


class Wire:
    def __init__(self):
        self.reader = PacketReader()
        self.sent = []

    def write(self, data):
        self.sent += [parse_command(p) for p in self.reader.feed(data)]

    def cmds(self):
        out = [(c, v) for c, _, v in self.sent]
        self.sent.clear()
        return out


def make(**kw):
    clock, wire = FakeClock(), Wire()
    link = ArcosLink(wire.write, clock, **kw)
    return link, clock, wire


def handshake(link, wire, subclass="p3dx-sh"):
    link.start()
    link.feed(frame(b"\x00"))
    link.feed(frame(b"\x01"))
    link.feed(frame(build_sync2("r", "Pioneer", subclass)))
    events = link.feed(frame(build_sip(sip())))
    return events


def test_happy_path_bytes_and_events():
    link, clock, wire = make()
    events = handshake(link, wire)
    assert link.phase == UP
    assert [e[0] for e in events] == ["up", "sip"]
    assert wire.cmds() == [(0, None), (1, None), (2, None), (C.OPEN, 1), (C.ENABLE, 1),
                           (C.CONFIG, 1), (C.ENCODER, 2)]
    ev = link.feed(frame(build_encoder(10, -10)) + frame(build_config(default_config())))
    assert [e[0] for e in ev] == ["encoder", "config"] and ev[0][1] == (10, -10)
    assert link.config.ticks_mm == 128


def test_sync_timeouts_then_no_robot_responding():
    link, clock, wire = make(sync_timeout=1.0, max_sync_attempts=4)
    link.start()
    for _ in range(3):
        clock.advance(1.01)
        link.tick()
    with pytest.raises(LinkDown, match="no robot responding after 4"):
        clock.advance(1.01)
        link.tick()
    sent = [c for c, _ in wire.cmds()]
    assert sent.count(0) == 4
    assert C.CLOSE in sent                       # the third restart dislodges with CLOSE


def test_wrong_reply_restarts_at_sync0():
    link, clock, wire = make()
    link.start()
    link.feed(frame(b"\x00"))
    wire.cmds()
    link.feed(frame(b"\x02"))                    # expected 1
    assert link.phase == SYNCING and wire.cmds() == [(0, None)]


def test_left_open_controller_close_pause_resync():
    link, clock, wire = make(close_wait=0.3)
    link.start()
    wire.cmds()
    link.feed(frame(build_sip(sip())))
    assert link.phase == CLOSING and wire.cmds() == [(C.CLOSE, 1)]
    link.feed(frame(build_sip(sip())))           # trailing SIPs are ignored while closing
    assert wire.cmds() == []
    clock.advance(0.31)
    link.tick()
    assert link.phase == SYNCING and wire.cmds() == [(0, None)]
    assert link.left_open_closes == 1


def test_open_without_sip_times_out_and_resyncs():
    link, clock, wire = make(open_timeout=2.0)
    link.start()
    link.feed(frame(b"\x00") + frame(b"\x01") + frame(build_sync2("r", "Pioneer", "amigo")))
    assert link.phase == OPENING and link.params.subclass == "amigo"
    wire.cmds()
    clock.advance(2.01)
    link.tick()
    assert link.phase == SYNCING and wire.cmds() == [(0, None)]


def test_unknown_subclass_raises_named_error():
    link, clock, wire = make()
    with pytest.raises(UnknownRobotError, match="seekur"):
        handshake(link, wire, subclass="seekur")


def test_model_override():
    link, clock, wire = make(model="p3dx")
    handshake(link, wire, subclass="seekur")
    assert link.params.subclass == "p3dx"


def test_config_retry_zero_values_and_encoder_rerequest():
    link, clock, wire = make(config_timeout=1.0, encoder_timeout=1.5, pulse_s=10)
    handshake(link, wire)
    wire.cmds()
    clock.advance(1.01)
    link.feed(frame(build_sip(sip())))
    link.tick()
    assert (C.CONFIG, 1) in wire.cmds()          # lost CONFIGpac re-requested
    zero = default_config(ticks_mm=0, rev_count=0)
    assert link.feed(frame(build_config(zero))) == []
    assert link.config_invalid == 1 and link.config is None
    clock.advance(0.21)
    link.feed(frame(build_sip(sip())))
    link.tick()
    assert wire.cmds() == [(C.CONFIG, 1)]       # zero values: re-requested after 0.2 s
    clock.advance(0.3)                           # 1.52 s without an ENCODERpac
    link.feed(frame(build_sip(sip())))
    link.tick()
    assert (C.ENCODER, 2) in wire.cmds()


def test_pulse_when_idle_and_sip_timeout():
    link, clock, wire = make(pulse_s=0.5, sip_timeout=2.0, config_timeout=100, encoder_timeout=100)
    handshake(link, wire)
    wire.cmds()
    clock.advance(0.3)
    link.tick()
    assert wire.cmds() == []
    clock.advance(0.25)
    link.tick()
    assert wire.cmds() == [(C.PULSE, None)]
    clock.advance(1.5)
    with pytest.raises(LinkDown, match="no SIP"):
        link.tick()


def test_undecodable_packets_counted_not_raised():
    link, clock, wire = make()
    handshake(link, wire)
    ev = link.feed(frame(b"\x32\x01\x02") + frame(b"\x90\x01") + frame(b"\x20Pioneer\0"))
    assert ev == [] and link.undecodable == 3
    assert link.feed(frame(b"\xb0xyz")) == [("packet", b"\xb0xyz")]


def test_check_url_and_transport_errors():
    assert check_url("socket://127.0.0.1:8101")
    assert check_url("/dev/ttyS0")
    for bad, msg in (("socket://localhost", "HOST:PORT"), ("foo://x", "scheme"),
                     ("ttyS0", "absolute"), ("", "device path")):
        with pytest.raises(ValueError, match=msg):
            check_url(bad)
    with pytest.raises(LinkDown, match="cannot open /no/such/port"):
        SerialTransport("/no/such/port")
    t = SerialTransport("loop://")
    t.write(b"abc")
    assert t.read() == b"abc"
    t.close()
