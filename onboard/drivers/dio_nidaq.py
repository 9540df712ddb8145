"""Data board back end: NI USB-6501 (the thesis's board) through NI's ``nidaqmx``.

URL ``nidaq:Dev1/port0`` (options ``?trigger_line=4&step_us=2000``): lines 0-3 of the
port carry A_left, B_left, A_right, B_right, line 4 the trigger. The USB-6501 has
software-timed digital I/O only (no buffered output), so waveforms are written word by
word from a player thread at ``step_us`` (default 2 ms: USB round trips take about
1 ms), which caps the pulse rate the mimicker may use; the trigger pulse is timed by
the host. Needs the ``nidaqmx`` Python package and NI-DAQmx (NI's driver); without
them :class:`NiDaqBoard` raises :class:`~onboard.drivers.dio_board.DioError` saying
what to install. Not exercised by the test suite (no NI hardware here).
"""
from __future__ import annotations

import collections
import threading
import time

import numpy as np

from onboard.drivers.dio_board import DioBoard, DioError

INSTALL_HINT = ("the nidaq data-board back end needs NI's 'nidaqmx' Python package "
                "(pip install nidaqmx) and the NI-DAQmx driver (ni.com/downloads); "
                "or use a CAN digital-I/O node: --dio slcan:/dev/ttyACM0")


def _import_nidaqmx():
    try:
        import nidaqmx
        from nidaqmx.constants import LineGrouping
    except ImportError as e:
        raise DioError(f"{INSTALL_HINT} ({e})") from None
    return nidaqmx, LineGrouping


class NiDaqBoard(DioBoard):
    kind = "nidaq"

    def __init__(self, device: str, url: str = "", clock=None, trigger_line="4", step_us="2000"):
        super().__init__()
        nidaqmx, LineGrouping = _import_nidaqmx()
        self.url = url
        self.step_s = float(step_us) * 1e-6
        self.fifo_size = 1 << 16
        self.clock = clock
        port = device.rstrip("/")
        self._trigger_bit = 1 << int(trigger_line)
        try:
            self.task = nidaqmx.Task()
            self.task.do_channels.add_do_chan(f"{port}/line0:{int(trigger_line)}",
                                              line_grouping=LineGrouping.CHAN_FOR_ALL_LINES)
            self.task.start()
        except Exception as e:   # DaqNotFoundError, DaqError: no driver or no device
            raise DioError(f"cannot open NI board {port}: {e}; {INSTALL_HINT}") from None
        self._word = 0
        self._queue = collections.deque()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._pulse_until = None
        self._thread = threading.Thread(target=self._player, name="nidaq-player", daemon=True)
        self._write(0)
        self._thread.start()

    def _write(self, word: int):
        self.task.write(int(word))

    def _player(self):
        next_t = time.monotonic()
        while not self._stop.is_set():
            with self._lock:
                word = self._queue.popleft() if self._queue else None
                pulse_end = self._pulse_until
            now = time.monotonic()
            if pulse_end is not None and now >= pulse_end:
                with self._lock:
                    self._pulse_until = None
                self.trigger_active = False
                self._word &= ~self._trigger_bit
                self._write(self._word)
            if word is None:
                self.playing = False
                time.sleep(self.step_s)
                next_t = time.monotonic()
                continue
            self._word = (self._word & self._trigger_bit) | int(word)
            self._write(self._word)
            next_t += self.step_s
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def write_states(self, states, end: bool = False):
        w = np.asarray(states, dtype=np.uint8) & 0x0F
        with self._lock:
            self._queue.extend(int(v) for v in w)
        self.states_sent += len(w)
        self.playing = len(w) > 0

    def pulse_trigger(self, seconds: float):
        with self._lock:
            self._word |= self._trigger_bit
            self._pulse_until = time.monotonic() + seconds
        self._write(self._word)
        self.trigger_pulses += 1
        self.trigger_active = True

    def set_trigger(self, level: bool):
        with self._lock:
            self._pulse_until = None
            self._word = (self._word | self._trigger_bit) if level else (self._word & ~self._trigger_bit)
        self._write(self._word)
        self.trigger_active = bool(level)

    def poll(self) -> int:
        with self._lock:
            self.fifo_free = self.fifo_size - len(self._queue)
        if self.clock is not None:
            self.last_rx = self.clock.monotonic()
        return 0

    def reset(self):
        with self._lock:
            self._queue.clear()
        self.set_trigger(False)

    def close(self):
        self._stop.set()
        self._thread.join(1.0)
        try:
            self._write(0)
            self.task.close()
        except Exception:
            pass
