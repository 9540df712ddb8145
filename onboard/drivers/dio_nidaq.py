"""Data board back end: NI USB-6501 (the thesis's board) through NI's ``nidaqmx``.

URL ``nidaq:Dev1/port0`` (options ``?trigger_line=4&rate=50``): lines 0-3 of the port
carry A_left, B_left, A_right, B_right, ``trigger_line`` (4..7) the trigger. One task,
one channel over ``line0:<trigger_line>`` (``LineGrouping.CHAN_FOR_ALL_LINES``), written
one line word at a time.

**Software-timed.** The USB-6501 has no buffered or clocked digital output, so the
board's timer is a player thread of this process: it takes the movements (segments) the
host queues, places each wheel's edges at the scheduled times of
:func:`~onboard.drivers.dio_board.edge_offsets` and writes each word when its time has
come. Its limits:

* every write is a USB round trip (about 1 ms) and the thread shares the laptop's CPU,
  so an edge lands up to a few ms late; at ``rate`` cycles/s a quarter is
  ``1 / (4 rate)`` apart, and an edge late by half of that is a 45-degree phase error.
  The default 50 cycles/s (quarters 5 ms apart) tolerates 2.5 ms; a tile (582 cycles)
  then takes 11.6 s to play and the scanner waits for it before triggering;
* the player measures what it wrote: an edge written more than half a quarter after its
  time is counted as an **underrun** (the box may see an illegal phase), and the phase
  error of the written edge times is ``max_phase_error_deg``; the USB latency after the
  write is not seen (one underrun per segment with late edges; ``late_edges`` counts them);
* the trigger pulse is timed by the same thread (``pulse_trigger``), to within the same
  few ms.

One writer: only the player thread calls ``task.write`` while the board is open; the
other calls change the state it plays under one lock (a condition it waits on) and the
thread writes the result at once. ``last_word`` is the quadrature word last written.

Needs the ``nidaqmx`` Python package and NI-DAQmx (NI's driver); without them opening
the board raises :class:`~onboard.drivers.dio_board.DioError` saying what to install.
"""
from __future__ import annotations

import collections
import math
import threading
import time

import numpy as np

from onboard.drivers.dio_board import DioBoard, DioError, check_segment, edge_offsets, word_of

INSTALL_HINT = ("the nidaq data-board back end needs NI's 'nidaqmx' Python package "
                "(pip install nidaqmx) and the NI-DAQmx driver (ni.com/downloads); "
                "or use a CAN digital-I/O node: --dio slcan:/dev/ttyACM0")
OPTIONS = {"trigger_line": (int, 4, 7, 4), "rate": (float, 1.0, 100.0, 50.0)}
STOP_S = 0.02                   # edges further apart are a stop, not a running cycle


def parse_options(opts: dict, url: str = "") -> dict:
    """The URL's options, checked: ``{"trigger_line": int, "rate_hz": float}``."""
    out = {}
    for name in opts:
        if name not in OPTIONS:
            raise DioError(f"data board URL {url!r}: unknown option {name!r} "
                           f"(the nidaq back end takes {', '.join(OPTIONS)})")
    for name, (kind, lo, hi, default) in OPTIONS.items():
        text = opts.get(name, str(default))
        try:
            v = kind(text)
        except ValueError:
            raise DioError(f"data board URL {url!r}: option {name!r}: {text!r} is not "
                           f"{'an integer' if kind is int else 'a number'}") from None
        if not (math.isfinite(v) and lo <= v <= hi):
            raise DioError(f"data board URL {url!r}: option {name!r}: {text!r} outside {lo:g}..{hi:g}")
        out["rate_hz" if name == "rate" else name] = v
    return out


def _import_nidaqmx():
    try:
        import nidaqmx
        from nidaqmx.constants import LineGrouping
    except ImportError as e:
        raise DioError(f"{INSTALL_HINT} ({e})") from None
    return nidaqmx, LineGrouping


def open_nidaq(device: str, opts: dict, url: str = "", clock=None) -> "NiDaqBoard":
    return NiDaqBoard(device, url=url, clock=clock, **parse_options(opts, url))


class _Playing:
    """The segment being played: absolute edge times per distinct instant."""

    def __init__(self, left: int, right: int, duration_s: float, more: bool, start: float):
        self.more, self.end = more, start + duration_s
        self.sep = duration_s / max(1, abs(left), abs(right))     # a wheel's quarter, at most
        self.late = False
        t, d = [], []
        for w, n in ((0, left), (1, right)):
            t.append(start + edge_offsets(n, duration_s))
            d.append(np.full(abs(n), (1 if n > 0 else -1) * (1 + w)))   # +-1 left, +-2 right
        t, d = np.concatenate(t), np.concatenate(d)
        order = np.argsort(t, kind="stable")
        self.t, self.d, self.i = t[order], d[order], 0


class NiDaqBoard(DioBoard):
    kind = "nidaq"

    def __init__(self, device: str, url: str = "", clock=None, trigger_line: int = 4,
                 rate_hz: float = 50.0):
        super().__init__()
        nidaqmx, LineGrouping = _import_nidaqmx()
        self.url = url
        self.clock = clock
        self.max_rate_hz = float(rate_hz)
        port = device.rstrip("/")
        self._trigger_bit = 1 << int(trigger_line)
        try:
            self.task = nidaqmx.Task()
            self.task.do_channels.add_do_chan(f"{port}/line0:{int(trigger_line)}",
                                              line_grouping=LineGrouping.CHAN_FOR_ALL_LINES)
            self.task.start()
        except Exception as e:   # DaqNotFoundError, DaqError: no driver or no device
            raise DioError(f"cannot open NI board {port}: {e}; {INSTALL_HINT}") from None
        self._cv = threading.Condition()
        self._segments = collections.deque()      # (left, right, duration, more)
        self._cur: _Playing | None = None
        self._q = [0, 0]                          # quarter positions (the lines' Gray code)
        self._trigger = False
        self._pulse_until = None
        self._stop = False
        self._written = None                      # the word on the port
        self._hist = ([], [])                     # per wheel: (time, direction) of recent edges
        self.late_edges = 0
        self._thread = threading.Thread(target=self._player, name="nidaq-player", daemon=True)
        self._thread.start()                      # its first write sets the lines low

    # -- the one writer ------------------------------------------------------------
    def _write(self, word: int):
        self.task.write(int(word))
        self._written = int(word)
        self.last_word = int(word) & 0x0F

    def _player(self):
        try:
            while True:
                with self._cv:
                    if self._stop:
                        return
                    word, wake = self._step(time.monotonic())
                    if word == self._written:
                        self._cv.wait(max(0.0, wake - time.monotonic()))
                        continue
                self._write(word)
        except Exception as e:                    # the device went away: say so, stop
            self.errors += 1
            self.last_error = f"NI write failed: {e}"

    def _step(self, now: float) -> tuple[int, float]:
        """Under the lock: the word due now and when to look again."""
        if self._pulse_until is not None and now >= self._pulse_until:
            self._pulse_until = None
            self._trigger = False
        cur = self._cur
        if cur is None and self._segments:
            self._cur = cur = _Playing(*self._segments.popleft(), start=now)
            self.playing = True
        if cur is not None and cur.i < len(cur.t) and cur.t[cur.i] <= now:
            t0 = cur.t[cur.i]
            while cur.i < len(cur.t) and cur.t[cur.i] == t0:       # one instant: one word
                d = int(cur.d[cur.i])
                self._q[abs(d) - 1] += 1 if d > 0 else -1
                self._edge(abs(d) - 1, d > 0, t0, now)
                cur.i += 1
        if cur is not None and cur.i >= len(cur.t) and now >= cur.end:
            self._cur = None
            if self._segments:
                self._cur = _Playing(*self._segments.popleft(), start=cur.end)
            else:
                self.playing = self.pending = False
                if cur.more:
                    self.underruns += 1                  # its continuation came too late
        wake = now + 0.1
        for t in ((self._cur.t[self._cur.i] if self._cur.i < len(self._cur.t) else self._cur.end)
                  if self._cur is not None else None, self._pulse_until):
            if t is not None:
                wake = min(wake, t)
        trig = self._trigger_bit if self._trigger else 0
        return word_of(self._q[0], self._q[1], trig), wake

    def _edge(self, wheel: int, up: bool, scheduled: float, now: float):
        """Check an edge written at ``now`` against its schedule and its neighbours."""
        hist = self._hist[wheel]
        if now - scheduled > 0.5 * self._cur.sep:       # written too late: the phase broke
            self.late_edges += 1
            if not self._cur.late:
                self._cur.late = True
                self.underruns += 1                      # one per segment
        hist.append((now, up))
        del hist[:-5]
        if len(hist) == 5 and all(u == up for _, u in hist):
            t = np.array([h[0] for h in hist])
            seps = np.diff(t)
            if seps.max() < STOP_S and t[4] > t[0]:
                err = float(np.max(np.abs(360.0 * seps / (t[4] - t[0]) - 90.0)))
                self.max_phase_error_deg = max(self.max_phase_error_deg, err)

    # -- the interface ---------------------------------------------------------------
    def move(self, left_q: int, right_q: int, duration_s: float, more: bool = False):
        try:
            left_q, right_q, duration_s = check_segment(left_q, right_q, duration_s)
        except ValueError as e:
            raise DioError(str(e)) from None
        if max(abs(left_q), abs(right_q)) / duration_s > 4.0 * self.max_rate_hz * 1.001:
            raise DioError(f"segment of {left_q}, {right_q} edges in {duration_s:g} s is faster "
                           f"than the NI board's {self.max_rate_hz:g} cycles/s")
        with self._cv:
            self._segments.append((left_q, right_q, duration_s, bool(more)))
            self.pending = True
            self._cv.notify()
        self.segments_sent += 1
        self.edges_sent += abs(left_q) + abs(right_q)

    def pulse_trigger(self, seconds: float):
        if not (math.isfinite(seconds) and 0.001 <= seconds <= 65.535):
            raise DioError(f"trigger pulse {seconds!r} s outside 1 ms..65.5 s")
        with self._cv:
            self._trigger = True
            self._pulse_until = time.monotonic() + seconds
            self._cv.notify()
        self.trigger_pulses += 1
        self.trigger_active = True

    def set_trigger(self, level: bool):
        with self._cv:
            self._pulse_until = None
            self._trigger = bool(level)
            self._cv.notify()
        self.trigger_active = bool(level)

    @property
    def busy(self) -> bool:
        with self._cv:
            return self.pending or self._cur is not None or bool(self._segments)

    def poll(self) -> int:
        with self._cv:
            self.trigger_active = self._trigger
        if self.clock is not None and self._thread.is_alive():
            self.last_rx = self.clock.monotonic()
        if self.last_error and not self._thread.is_alive():
            raise DioError(self.last_error)
        return 0

    def reset(self):
        with self._cv:
            self._segments.clear()
            self._cur = None
            self.playing = self.pending = False
            self._pulse_until = None
            self._trigger = False
            self._cv.notify()

    def close(self):
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(2.0)
        try:
            if not self._thread.is_alive():      # still the one writer: the thread has ended
                self._write(self._written & 0x0F if self._written is not None else 0)
            self.task.close()
        except Exception:
            pass
