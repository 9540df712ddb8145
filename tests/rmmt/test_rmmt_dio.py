"""The data board: the documented CAN frame layout, the driver against the simulated I/O
node through python-can's virtual bus and through its real slcan driver on a pty, and
the NI back end's error when nidaqmx is missing."""
from __future__ import annotations

import importlib.util
import select
import threading
import time
import uuid

import can
import numpy as np
import pytest

from onboard.drivers import dio_board, dio_can
from onboard.drivers.dio_board import DioError
from onboard.rmmt_daq.mimicker import WaveGenerator
from sim.rmmt.dio_node import DioNode
from sim.rmmt.quadrature import QuadratureDecoder
from sim.rmmt.slcan import SlcanAdapter, VirtualCanPort


def test_wave_frame_layout_by_hand():
    # seq 5, END, three words 0x1 0x3 0x2: two per byte, first in the low nibble
    assert dio_can.pack_wave(5, np.array([1, 3, 2]), True) == bytes([0x85, 3, 0x31, 0x02])
    assert dio_can.pack_wave(70, np.array([0xF]), False) == bytes([6, 1, 0x0F])
    st = dio_can.parse_status(bytes([7, 0x00, 0x20, 0x13, 2, 0, 0x03, 9]))
    assert st == {"seq": 7, "fifo_free": 8192, "lines": 3, "trigger": True, "underruns": 2,
                  "seq_errors": 0, "playing": True, "pulse": True, "overflow": False,
                  "last_wave_seq": 9}
    with pytest.raises(ValueError):
        dio_can.parse_status(bytes(5))


def _node_and_decoder():
    dec = QuadratureDecoder()
    trig = []
    node = DioNode(16, on_words=dec.feed, on_trigger=lambda level, t: trig.append((level, t)))
    return node, dec, trig


def test_node_plays_words_on_its_clock_and_times_the_trigger():
    node, dec, trig = _node_and_decoder()
    node.handle(0x410, bytes([1]) + (500).to_bytes(2, "little"), 0.0)   # step 500 us
    words = np.array([0b01, 0b11, 0b10, 0b00] * 5, np.uint8)           # A (bit0) leads B: 5 CW cycles
    node.handle(0x310, dio_can.pack_wave(0, words[:12], False), 1.0)
    node.handle(0x310, dio_can.pack_wave(1, words[12:], True), 1.001)
    node.advance(1.0 + 19 * 0.0005 - 1e-9)                             # words 0..18 played
    assert dec.counts == (19, 0)
    node.advance(2.0)
    assert dec.counts == (20, 0) and node.words_played == 20 and node.underruns == 0
    node.handle(0x210, bytes([1]) + (2000).to_bytes(2, "little"), 3.0)   # a 2 s pulse
    node.advance(4.999)
    assert node.trigger
    node.advance(5.0001)
    assert trig == [(True, 3.0), (False, 5.0)]
    frames = dict(node.take_outbox())
    status = dio_can.parse_status(frames[0x190])
    assert status["fifo_free"] == 8192 and not status["trigger"]


def test_node_counts_underruns_and_lost_frames_but_not_a_closed_stream():
    node, dec, _ = _node_and_decoder()
    node.handle(0x310, dio_can.pack_wave(0, np.array([1, 3]), False), 0.0)
    node.advance(1.0)
    assert node.underruns == 1                  # no END: the stream ran dry
    node.handle(0x310, dio_can.pack_wave(2, np.array([2, 0]), True), 2.0)   # seq 1 lost
    node.advance(3.0)
    assert node.seq_errors == 1 and node.underruns == 1
    node.handle(0x310, bytes([0x43, 0]) + (400).to_bytes(2, "little"), 3.0)  # HOLD 400 steps
    node.handle(0x310, dio_can.pack_wave(4, np.array([1]), True), 3.0)
    node.advance(3.0 + 400 * 250e-6)                                   # the hold, not the word after
    assert dec.counts == (4, 0)
    node.advance(3.2)
    assert dec.counts == (5, 0) and node.underruns == 1


def test_node_overflow_drops_the_frame_and_reports_it():
    node, dec, _ = _node_and_decoder()
    node.handle(0x310, bytes([0x40, 0]) + (8192).to_bytes(2, "little"), 0.0)
    node.handle(0x310, dio_can.pack_wave(1, np.array([1, 3, 2]), False), 0.0)
    assert node.overflowed and node.fifo_len == 8192
    assert any(cid == 0x190 for cid, _ in node.take_outbox())


def _stream(board, targets, pump):
    """Send the waveform as fast as the node plays it, one block ahead."""
    g = WaveGenerator()
    for tgt in targets:
        g.set_target_cycles(*tgt)
        ahead = 0.0
        while not g.idle:
            blk = g.next_blocks(4)
            board.write_states(blk, end=g.idle)
            pump(ahead)
            ahead = len(blk) * 250e-6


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
        pump(0.0)
        _stream(board, [(582, -582), (0, -810)], pump)
        pump(3.0)
        assert dec.counts == (0, -3240) and dec.left.illegal == dec.right.illegal == 0
        board.pulse_trigger(2.0)
        pump(0.5)
        assert trig[-1][0] is True
        pump(2.0)
        assert trig[-1][0] is False
        board.request_status()
        pump(0.01)
        board.poll()
        assert board.status_seq > 0 and board.fifo_free == 8192 and not board.playing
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
        # real time here: keep the FIFO ahead of the node's playback
        g = WaveGenerator()
        g.set_target_cycles(100, -100)
        t_next = time.monotonic() - sim.t0
        while not g.idle:
            blk = g.next_blocks(20)
            board.write_states(blk, end=g.idle)
            t_next += len(blk) * 250e-6
            time.sleep(max(0.0, t_next - (time.monotonic() - sim.t0) - 0.1))
        time.sleep(0.4)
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
                                        ("slcan:/nonexistent/tty", "cannot open CAN bus")])
def test_bad_board_urls(url, needle):
    with pytest.raises(DioError, match=needle.replace(".", r"\.")):
        dio_board.open_dio(url)
