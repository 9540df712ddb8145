"""The data board: the documented CAN frame layout, the driver against the simulated I/O
node through python-can's virtual bus and through its real slcan driver on a pty, the
node's timer (edges at their scheduled times however late the simulator runs, underruns
when the host feeds late), and the NI back end's error when nidaqmx is missing."""
from __future__ import annotations

import importlib.util
import math
import select
import threading
import time
import uuid

import can
import numpy as np
import pytest

from onboard.drivers import dio_board, dio_can
from onboard.drivers.dio_board import DioError
from sim.rmmt.dio_node import DioNode
from sim.rmmt.quadrature import QuadratureDecoder
from sim.rmmt.slcan import SlcanAdapter, VirtualCanPort
from sim.rmmt.tmapr import TmaprModel


def _move(seq, left, right, ms, more=False):
    """A MOVE frame written by hand from docs/rmmt.md (not with the driver's packer)."""
    return bytes([seq | (0x40 if more else 0)]) + left.to_bytes(2, "little", signed=True) \
        + right.to_bytes(2, "little", signed=True) + ms.to_bytes(2, "little") + b"\x00"


def test_move_frame_layout_by_hand():
    # seq 5, MORE, left +2328 (0x0918), right -2328 (0xF6E8), 1455 ms (0x05AF)
    assert dio_can.pack_move(5, 2328, -2328, 1455, True) == bytes(
        [0x45, 0x18, 0x09, 0xE8, 0xF6, 0xAF, 0x05, 0x00])
    assert dio_can.pack_move(70, 0, -3240, 2025, False) == _move(6, 0, -3240, 2025)
    st = dio_can.parse_status(bytes([7, 2, 0x13, 2, 0, 0x0B, 9, 8]))
    assert st == {"seq": 7, "queued": 2, "lines": 3, "trigger": True, "underruns": 2,
                  "seq_errors": 0, "playing": True, "pulse": True, "overflow": False,
                  "refused": True, "last_seq": 9, "done_seq": 8}
    with pytest.raises(ValueError):
        dio_can.parse_status(bytes(5))


def _node_and_decoder(keep_phases=False):
    dec = QuadratureDecoder(keep_phases=keep_phases)
    trig = []
    node = DioNode(16, on_words=dec.feed, on_trigger=lambda level, t: trig.append((level, t)))
    return node, dec, trig


def test_node_places_edges_on_its_timer_and_times_the_trigger():
    node, dec, trig = _node_and_decoder()
    times = []
    node.on_words = lambda w, t: (dec.feed(w, t), times.extend(t))
    node.handle(0x310, _move(1, 20, 0, 10), 1.0)             # 20 CW edges in 10 ms: 0.5 ms apart
    node.advance(1.0 + 0.00975 - 1e-9)                        # edges k at 1 + (k + 1/2) 0.5 ms
    assert dec.counts == (19, 0)
    node.advance(2.0)
    assert dec.counts == (20, 0) and node.edges_played == 20 and node.underruns == 0
    assert np.allclose(np.diff(times), 0.0005) and times[0] == pytest.approx(1.00025)
    assert dec.left.illegal == 0 and dec.left.max_phase_error_deg < 0.5
    node.handle(0x210, bytes([1]) + (2000).to_bytes(2, "little"), 3.0)   # a 2 s pulse
    node.advance(4.999)
    assert node.trigger
    node.advance(5.0001)
    assert trig == [(True, 3.0), (False, 5.0)]
    frames = dict(node.take_outbox())
    status = dio_can.parse_status(frames[0x190])
    assert status["queued"] == 0 and not status["trigger"] and status["done_seq"] == 1


def _one_tile(advance_every):
    """A tile forward, a left turn, a tile forward, with the simulator advancing the node every
    ``advance_every`` seconds (a starved process: rarely)."""
    node, dec, _ = _node_and_decoder(keep_phases=True)
    tm = TmaprModel((2, 2), 0)
    node.on_words = lambda w, t: (dec.feed(w, t), tm.update(dec.counts))
    node.handle(0x310, _move(1, 2328, -2328, 1455), 0.0)
    node.handle(0x310, _move(2, 0, -3240, 2025), 0.0)
    node.handle(0x310, _move(3, 2328, -2328, 1455), 0.0)
    t = 0.0
    while t < 6.0:
        t += advance_every
        node.advance(t)
    return node, dec, (tm.x, tm.y, tm.th)


def test_a_starved_simulator_does_not_change_what_the_decoder_measures():
    quick, dq, pq = _one_tile(0.001)
    starved, ds, ps = _one_tile(1.7)                # the process ran every 1.7 s
    assert dq.counts == ds.counts == (4656, -2 * 2328 - 3240)
    assert dq.stats() == ds.stats()
    # IBM's software sees one movement at a time however late: the same pose, a tile's
    # centre (the end of a tile and the start of a turn never arrive as one change)
    assert ps == pytest.approx(pq, abs=1e-9) and ps == pytest.approx((3.5 * 609.6, 3.5 * 609.6, math.pi / 2))
    assert dq.left.phase_errors == ds.left.phase_errors
    assert max(ds.left.max_phase_error_deg, ds.right.max_phase_error_deg) < 1.0
    assert starved.underruns == quick.underruns == 0


def test_a_host_that_feeds_late_is_an_underrun():
    node, dec, _ = _node_and_decoder()
    node.handle(0x310, _move(1, 40, 0, 20, more=True), 0.0)       # a continuation is promised
    node.handle(0x310, _move(2, 40, 0, 20, more=False), 0.019)    # ... and comes in time
    node.advance(1.0)
    assert node.underruns == 0 and dec.counts == (80, 0)
    node.handle(0x310, _move(3, 40, 0, 20, more=True), 1.0)
    node.advance(1.5)
    node.handle(0x310, _move(4, -40, 0, 20), 1.5)                  # 480 ms late
    node.advance(2.0)
    assert node.underruns == 1 and node.underrun_at == [1.02] and dec.counts == (80, 0)
    node.handle(0x310, _move(5, 8, 0, 4), 3.0)                     # a new movement later: fine
    node.advance(4.0)
    assert node.underruns == 1 and node.seq_errors == 0


def test_node_queue_overflow_lost_frames_and_refusals_are_reported():
    node, dec, _ = _node_and_decoder()
    for i in range(16):
        node.handle(0x310, _move(i + 1, 4, 0, 1000), 0.0)
    node.handle(0x310, _move(17, 4, 0, 1000), 0.0)
    assert node.overflowed and len(node.queue) == 16
    node.handle(0x310, _move(19, 4, 0, 0), 0.0)                    # seq 18 lost; 0 ms refused
    assert node.seq_errors == 1 and node.refused
    st = [dio_can.parse_status(d) for cid, d in node.take_outbox() if cid == 0x190]
    assert st[0]["overflow"] and st[-1]["refused"] and st[-1]["queued"] == 16


def test_reset_keeps_the_lines():
    node, dec, _ = _node_and_decoder()
    node.handle(0x310, _move(1, 3, 0, 3), 0.0)
    node.advance(1.0)
    lines = node.lines
    node.handle(0x310, _move(2, 400, 0, 1000), 1.0)
    node.handle(0x410, bytes([2]), 1.5)
    node.advance(3.0)
    node.handle(0x310, _move(1, -203, 0, 100), 3.0)
    node.advance(4.0)
    assert lines != 0 and dec.counts == (0, 0) and dec.left.illegal == 0


def test_driver_and_node_over_the_virtual_bus():
    chan = f"t-{uuid.uuid4().hex[:6]}"
    node, dec, trig = _node_and_decoder()
    port = VirtualCanPort([node], chan)
    clock = [0.0]
    board = dio_board.open_dio(f"virtual:{chan}?fd=1&node=16")
    try:
        def pump(dt):
            clock[0] += dt
            port.poll(clock[0])
            board.poll()
        pump(0.0)
        board.move(2328, -2328, 1.455)
        board.move(0, -3240, 2.025)
        assert board.busy and board.edges_sent == 2 * 2328 + 3240
        pump(0.01)
        assert board.busy
        pump(3.4)                                    # both end at 0.01 + 1.455 + 2.025
        pump(0.01)
        assert board.busy, "the second movement is still playing"
        pump(0.2)
        pump(0.01)
        assert not board.busy
        assert dec.counts == (2328, -5568) and dec.left.illegal == dec.right.illegal == 0
        assert board.max_phase_error_deg < 1.0 and board.last_word == node.lines
        board.pulse_trigger(2.0)
        pump(0.5)
        assert trig[-1][0] is True
        pump(2.0)
        assert trig[-1][0] is False
        with pytest.raises(DioError, match="32767"):
            board.move(40000, 0, 10.0)
        with pytest.raises(DioError, match="duration"):
            board.move(4, 0, float("nan"))
        assert board.underruns == 0
    finally:
        board.close()
        port.close()


class _Adapter:
    """The simulated SLCAN adapter served from a thread on a pty."""

    def __init__(self):
        self.node, self.dec, self.trig = _node_and_decoder()
        self.ad = SlcanAdapter([self.node])
        self.t0 = time.monotonic()
        self.stop = False
        self.th = threading.Thread(target=self._run, daemon=True)
        self.th.start()

    def _run(self):
        while not self.stop:
            r, _, _ = select.select([self.ad.fileno()], [], [], 0.002)
            now = time.monotonic() - self.t0
            if r:
                self.ad.on_readable(now)
            self.ad.pump(now)

    def close(self):
        self.stop = True
        self.th.join(2)
        self.ad.close()


@pytest.mark.parametrize("fd", [0, 1])
def test_driver_through_python_can_slcan_on_a_pty(fd):
    sim = _Adapter()
    board = dio_board.open_dio(f"slcan:{sim.ad.path}?fd={fd}")
    try:
        assert isinstance(board.bus, can.interfaces.slcan.slcanBus)
        end = time.monotonic() + 2.0
        while not sim.ad.open and time.monotonic() < end:
            time.sleep(0.01)
        assert sim.ad.open and sim.ad.bitrate_code == "6"              # python-can sent S6 and O
        board.move(400, -400, 0.25)                   # the node times it: nothing to keep fed
        time.sleep(0.6)
        assert sim.dec.counts == (400, -400)
        assert sim.dec.left.illegal == 0 and sim.node.seq_errors == 0
        board.pulse_trigger(0.2)
        time.sleep(0.5)
        board.request_status()
        end = time.monotonic() + 2.0
        while board.status_seq == 0 or board.trigger_active:
            assert time.monotonic() < end, "no status frame through SLCAN"
            select.select([board.fileno()], [], [], 0.05)
            board.poll()
        assert [lv for lv, _ in sim.trig][-2:] == [True, False]
        assert sim.ad.errors == 0 and sim.ad.frames_to_host >= 1
    finally:
        board.close()
        sim.close()


def test_slcan_adapter_answers_the_lawicel_commands():
    node, _, _ = _node_and_decoder()
    ad = SlcanAdapter([node])
    try:
        assert ad._command("V", 0.0) == b"V1013\r"
        assert ad._command("t2101000000", 0.0) == b"\a"          # channel closed
        assert ad._command("S6", 0.0) == b"\r" and ad._command("O", 0.0) == b"\r"
        assert ad._command("t210301D007", 0.0) == b"z\r"            # trigger for 2000 ms
        assert node.trigger and node.pulse_end == pytest.approx(2.0)
        assert ad._command("t2103", 0.0) == b"\a"                  # payload shorter than DLC
        assert ad._command("Q", 0.0) == b"\a"
    finally:
        ad.close()


@pytest.mark.skipif(importlib.util.find_spec("nidaqmx") is not None, reason="nidaqmx is installed here")
def test_nidaq_back_end_says_what_to_install():
    with pytest.raises(DioError) as e:
        dio_board.open_dio("nidaq:Dev1/port0")
    msg = str(e.value)
    assert "nidaqmx" in msg and "NI-DAQmx" in msg and "slcan" in msg


@pytest.mark.parametrize("url,needle", [("nocolon", "INTERFACE:CHANNEL"),
                                        ("notabus:x", "cannot open CAN bus"),
                                        ("virtual:x?node=200", "1..127"),
                                        ("virtual:x?rate=fast", "'rate'"),
                                        ("virtual:x?rate=0", "rate"),
                                        ("slcan:/nonexistent/tty", "cannot open CAN bus")])
def test_bad_board_urls(url, needle):
    with pytest.raises(DioError, match=needle.replace(".", r"\.")):
        dio_board.open_dio(url)
    if "?" in url:                                   # the daemon's --dio check names it too
        with pytest.raises(ValueError, match=needle.replace(".", r"\.")):
            dio_board.check_url(url)
