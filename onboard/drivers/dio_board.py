"""The data board: one trigger line and four quadrature lines to the MMT interface box.

One interface, :class:`DioBoard`, two back ends:

* ``INTERFACE:CHANNEL[?opts]`` - a digital-I/O node on a CAN bus through python-can
  (any python-can interface: ``slcan:/dev/ttyACM0``, ``socketcan:can0``,
  ``virtual:rmmt``...); frame layout in :mod:`onboard.drivers.dio_can` and docs/rmmt.md;
* ``nidaq:DEVICE/PORT`` - NI's USB-6501 (the thesis's board) through ``nidaqmx``
  (:mod:`onboard.drivers.dio_nidaq`); a clear error when the package or NI's driver is
  missing.

Line word (both back ends): bit0 A_left, bit1 B_left, bit2 A_right, bit3 B_right; the
trigger is a line of its own. The quadrature lines are written as a waveform: a
sequence of line words, one per output step (``step_s``), played by the board.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from urllib.parse import parse_qsl

import numpy as np


class DioError(Exception):
    """The board cannot be opened or used (link or configuration problem)."""


class DioBoard(ABC):
    """A board that plays quadrature waveforms and raises the trigger line."""

    url: str = ""
    kind: str = ""
    step_s: float = 250e-6          # waveform output step
    fifo_size: int = 0              # states the board buffers (0 = unbuffered)

    def __init__(self):
        self.frames_sent = 0
        self.states_sent = 0
        self.underruns = 0          # waveform ran dry before its end (board's count)
        self.overflows = 0
        self.trigger_pulses = 0
        self.last_rx = None         # clock.monotonic() of the last word from the board
        self.fifo_free = None       # last reported free FIFO space (states)
        self.playing = False
        self.trigger_active = False
        self.status_seq = 0         # status reports received
        self.errors = 0
        self.last_error = ""
        self.last_word = 0          # the last line word queued

    @abstractmethod
    def write_states(self, states: np.ndarray, end: bool = False) -> None:
        """Queue line words (uint8, low nibble) to play one per ``step_s``; ``end``
        marks the last block of a stream (the lines then hold)."""

    def write_hold(self, steps: int) -> None:
        """Queue ``steps`` output steps of the lines as they are (a delay in a stream)."""
        self.write_states(np.full(int(steps), self.last_word, dtype=np.uint8))

    @abstractmethod
    def pulse_trigger(self, seconds: float) -> None:
        """Raise the trigger line for ``seconds`` (timed by the board where it can)."""

    @abstractmethod
    def set_trigger(self, level: bool) -> None:
        """Hold the trigger line high or low."""

    def request_status(self) -> None:
        """Ask the board for a status report (FIFO level, underruns)."""

    def poll(self) -> int:
        """Handle what the board sent; returns the number of reports handled."""
        return 0

    def fileno(self) -> int | None:
        """A descriptor to select on for board input, or None (then call poll())."""
        return None

    def reset(self) -> None:
        """Stop any waveform, clear the board's buffer, lines low."""

    @abstractmethod
    def close(self) -> None:
        ...


def split_url(url: str) -> tuple[str, str, dict]:
    """``"slcan:/dev/pts/3?fd=1&node=16"`` -> ``("slcan", "/dev/pts/3", {"fd": "1", ...})``."""
    if ":" not in url:
        raise DioError(f"data board URL {url!r}: expected INTERFACE:CHANNEL (e.g. slcan:/dev/ttyACM0, "
                       "virtual:rmmt, socketcan:can0) or nidaq:Dev1/port0")
    scheme, rest = url.split(":", 1)
    chan, _, query = rest.partition("?")
    if scheme.startswith("//") or chan.startswith("//"):
        chan = chan[2:] if chan.startswith("//") else chan
    return scheme.strip().lower(), chan, dict(parse_qsl(query, keep_blank_values=True))


def open_dio(url: str, clock=None) -> DioBoard:
    """Open a data board from its URL (see the module docstring)."""
    scheme, chan, opts = split_url(url)
    if not scheme:
        raise DioError(f"data board URL {url!r}: no interface before ':'")
    if scheme == "nidaq":
        from onboard.drivers.dio_nidaq import NiDaqBoard
        return NiDaqBoard(chan, url=url, clock=clock, **opts)
    from onboard.drivers.dio_can import open_can_board
    return open_can_board(scheme, chan, opts, url=url, clock=clock)


def check_url(url: str) -> None:
    """Raise ValueError for a URL that cannot name a board (without opening it)."""
    try:
        scheme, chan, _ = split_url(url)
    except DioError as e:
        raise ValueError(str(e)) from None
    if not scheme or not chan:
        raise ValueError(f"data board URL {url!r}: need INTERFACE:CHANNEL")
