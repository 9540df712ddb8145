"""The NI back end (software-timed) against a stand-in ``nidaqmx`` with the real API's
signatures (tests/rmmt/nidaqmx_standin): the line states it writes (every quadrature
transition legal, the counts of the movement, the trigger held 2 s), one writer thread,
``last_word``, late writes counted, URL options checked."""
from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from onboard.drivers import dio_board
from onboard.drivers.dio_board import DioError
from sim.rmmt.quadrature import QuadratureDecoder

STANDIN = Path(__file__).parent / "nidaqmx_standin"


@pytest.fixture
def ni(monkeypatch):
    """The stand-in module, imported fresh, its records empty."""
    for name in [m for m in sys.modules if m == "nidaqmx" or m.startswith("nidaqmx.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.syspath_prepend(str(STANDIN))
    import nidaqmx
    assert nidaqmx.__file__.startswith(str(STANDIN))
    nidaqmx.WRITES.clear()
    nidaqmx.WRITE_DELAY_S.clear()
    yield nidaqmx
    for name in [m for m in sys.modules if m == "nidaqmx" or m.startswith("nidaqmx.")]:
        sys.modules.pop(name, None)


def _wait(pred, timeout):
    end = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.01)


def _lines(writes):
    t = np.array([w[0] for w in writes])
    v = np.array([w[2] for w in writes])
    return t, v


def test_the_lines_written_are_legal_exact_and_the_trigger_is_held_2_s(ni):
    board = dio_board.open_dio("nidaq:Dev1/port0?rate=50&trigger_line=4")
    try:
        assert board.max_rate_hz == 50.0
        board.move(120, -120, 0.6)                       # 30 cycles at 50/s
        time.sleep(0.2)
        board.pulse_trigger(2.0)                         # from another thread, mid-movement
        board.move(0, 80, 0.4, more=False)
        _wait(lambda: not board.busy, 5.0)
        _wait(lambda: ni.WRITES and not ni.WRITES[-1][2] & 0x10, 5.0)
    finally:
        board.close()
    writes = list(ni.WRITES)
    assert {tid for _, tid, _ in writes[:-1]} == {board._thread.ident}   # one writer (close: after it)
    t, v = _lines(writes)
    assert v[0] == 0 and np.all(v < 32)
    dec = QuadratureDecoder()
    dec.feed(v & 0x0F, t)
    assert dec.counts == (120, -40) and dec.left.illegal == dec.right.illegal == 0
    ch = (v[1:] ^ v[:-1]) & 0x0F
    assert np.all(((ch & 3) != 3) & (((ch >> 2) & 3) != 3))
    high = t[np.nonzero(v & 0x10)[0]]
    rise = high[0]
    fall = t[np.nonzero((v[1:] & 0x10 == 0) & (v[:-1] & 0x10 != 0))[0] + 1][0]
    assert fall - rise == pytest.approx(2.0, abs=0.05)
    assert board.last_word == v[-1] & 0x0F and v[-1] & 0x10 == 0
    assert board.edges_sent == 320 and board.trigger_pulses == 1


def test_last_word_follows_the_lines_and_a_new_movement_starts_from_them(ni):
    board = dio_board.open_dio("nidaq:Dev1/port0?rate=100")
    try:
        board.move(3, -1, 0.03)
        _wait(lambda: not board.busy, 2.0)
        _wait(lambda: board.last_word == ni.WRITES[-1][2] & 0x0F, 1.0)
        assert board.last_word == (0b10 | (0b10 << 2))     # left at quarter 3, right at -1
        board.move(-3, 1, 0.03)
        _wait(lambda: not board.busy, 2.0)
    finally:
        board.close()
    t, v = _lines(ni.WRITES)
    dec = QuadratureDecoder()
    dec.feed(v & 0x0F, t)
    assert dec.counts == (0, 0) and dec.left.illegal == dec.right.illegal == 0


def test_a_write_later_than_half_a_quarter_is_counted_as_an_underrun(ni):
    ni.WRITE_DELAY_S[10] = 0.05                          # one USB round trip takes 50 ms
    board = dio_board.open_dio("nidaq:Dev1/port0?rate=100")
    try:
        board.move(40, 0, 0.1)
        _wait(lambda: not board.busy, 3.0)
        assert board.underruns == 1 and board.late_edges >= 1
    finally:
        board.close()


def test_a_continuation_that_comes_late_is_an_underrun(ni):
    board = dio_board.open_dio("nidaq:Dev1/port0?rate=10")       # quarters 25 ms apart
    try:
        board.move(8, 0, 0.2, more=True)
        _wait(lambda: not board.busy, 2.0)
        # the missing continuation is one underrun; a loaded machine may also write an
        # edge late, which is one more for the segment (late_edges says so)
        assert board.underruns == 1 + (1 if board.late_edges else 0)
    finally:
        board.close()


@pytest.mark.parametrize("query,needle", [("speed=3", "unknown option 'speed'"),
                                          ("trigger_line=2", "'trigger_line': '2' outside 4..7"),
                                          ("rate=abc", "'rate': 'abc' is not a number"),
                                          ("rate=nan", "'rate'"), ("rate=500", "outside 1..100")])
def test_url_options_are_checked_and_named(ni, query, needle):
    with pytest.raises(DioError, match=needle.replace(".", r"\.")):
        dio_board.open_dio(f"nidaq:Dev1/port0?{query}")
    with pytest.raises(ValueError, match=needle.replace(".", r"\.")):
        dio_board.check_url(f"nidaq:Dev1/port0?{query}")       # the daemon's --dio check


def test_a_missing_device_and_a_too_fast_movement_are_refused(ni):
    with pytest.raises(DioError, match="cannot open NI board Dev9/port0"):
        dio_board.open_dio("nidaq:Dev9/port0")
    board = dio_board.open_dio("nidaq:Dev1/port0")
    try:
        with pytest.raises(DioError, match="faster than the NI board's 50 cycles/s"):
            board.move(400, 0, 1.0)
        with pytest.raises(DioError, match="duration"):
            board.move(4, 0, float("inf"))
        assert not board.busy and threading.active_count() >= 2
    finally:
        board.close()
