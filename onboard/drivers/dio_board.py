"""The data board: one trigger line and four quadrature lines to the MMT interface box.

One interface, :class:`DioBoard`, two back ends:

* ``INTERFACE:CHANNEL[?opts]`` - a digital-I/O node on a CAN bus through python-can
  (any python-can interface: ``slcan:/dev/ttyACM0``, ``socketcan:can0``,
  ``virtual:rmmt``...); frame layout in :mod:`onboard.drivers.dio_can` and docs/rmmt.md;
* ``nidaq:DEVICE/PORT`` - NI's USB-6501 (the thesis's board) through ``nidaqmx``
  (:mod:`onboard.drivers.dio_nidaq`); a clear error when the package or NI's driver is
  missing.

Line word (both back ends): bit0 A_left, bit1 B_left, bit2 A_right, bit3 B_right; the
trigger is a line of its own.

**Movements, not words.** The host never streams line words: it hands the board one
command per movement (segment): signed quarter-cycle edges per wheel (x4 counts, CW
positive) and a duration. The board places the edges itself, by its own clock, evenly
over the duration (:func:`edge_offsets`): wheel edge ``k`` of ``n`` at ``(k + 1/2) D / n``
after the segment starts, each wheel's lines stepping through the Gray sequence (A leads
B for CW), so every edge is a legal transition and, at a constant rate, every cycle's
four edge separations are equal. A segment flagged ``more`` is continued by the next
one without a gap (same rate); if that one has not arrived when it ends, the board
counts an **underrun** (the host fed late) and the lines hold.
"""
from __future__ import annotations

import math
import sys
from abc import ABC, abstractmethod
from urllib.parse import parse_qsl

#: Gray sequence of one wheel's (A, B) lines by quarter position mod 4: increasing
#: position = A leads B = CW.
GRAY_AB = ((0, 0), (1, 0), (1, 1), (0, 1))
GRAY_BITS = tuple(a | (b << 1) for a, b in GRAY_AB)        # wire bits: A bit0, B bit1
MAX_SEGMENT_QUARTERS = 32767                                 # per wheel and segment


class DioError(Exception):
    """The board cannot be opened or used (link or configuration problem)."""


def edge_offsets(n: int, duration_s: float):
    """Times (s from the segment's start) of a wheel's ``|n|`` edges over ``duration_s``
    (a numpy array; numpy is imported here, as the NI back end alone uses this: the
    acquisition daemon's start-up, repeated on every restart, does without it)."""
    import numpy as np
    k = np.arange(abs(int(n)), dtype=float)
    return (k + 0.5) * (duration_s / max(1, abs(int(n))))


def word_of(qleft: int, qright: int, trigger_bit: int = 0) -> int:
    """Line word of both wheels' quarter positions (plus the trigger bit, if any)."""
    return GRAY_BITS[qleft % 4] | (GRAY_BITS[qright % 4] << 2) | trigger_bit


def _is_integer(v) -> bool:
    """An ``int`` or a numpy integer (one can exist only once numpy is imported)."""
    if isinstance(v, int):
        return True
    np = sys.modules.get("numpy")
    return np is not None and isinstance(v, np.integer)


def check_segment(left_q: int, right_q: int, duration_s: float) -> tuple[int, int, float]:
    """A segment the board can play, or ValueError (nothing reaches the lines)."""
    if not (_is_integer(left_q) and _is_integer(right_q)):
        raise ValueError(f"segment edges must be integers, got {left_q!r}, {right_q!r}")
    if max(abs(int(left_q)), abs(int(right_q))) > MAX_SEGMENT_QUARTERS:
        raise ValueError(f"segment of {left_q}, {right_q} edges: at most "
                         f"{MAX_SEGMENT_QUARTERS} per wheel")
    if not (math.isfinite(duration_s) and 0.001 <= duration_s <= 65.535):
        raise ValueError(f"segment duration {duration_s!r} s outside 1 ms..65.535 s")
    return int(left_q), int(right_q), float(duration_s)


class DioBoard(ABC):
    """A board that plays movements on the quadrature lines and raises the trigger."""

    url: str = ""
    kind: str = ""
    max_rate_hz: float = 400.0      # cycles/s per wheel the board's edge timing allows
    edge_resolution_s: float = 1e-6 # how exactly an edge lands on its scheduled time

    def __init__(self):
        self.frames_sent = 0
        self.segments_sent = 0
        self.edges_sent = 0         # quarter edges commanded (both wheels)
        self.underruns = 0          # a segment ran out before its continuation (board's count)
        self.overflows = 0
        self.trigger_pulses = 0
        self.last_rx = None         # clock.monotonic() of the last word from the board
        self.playing = False
        self.pending = False        # segments sent that the board has not reported played
        self.trigger_active = False
        self.status_seq = 0         # status reports received
        self.errors = 0
        self.last_error = ""
        self.last_word = 0          # the quadrature lines as last known (bits0-3)
        self.max_phase_error_deg = 0.0   # worst edge-separation error the board can have made

    @abstractmethod
    def move(self, left_q: int, right_q: int, duration_s: float, more: bool = False) -> None:
        """Queue a segment: ``left_q``/``right_q`` quarter edges (CW +) over
        ``duration_s``, timed by the board; ``more``: the next segment continues it."""

    @property
    def busy(self) -> bool:
        """Segments are queued or playing (as far as the board has reported)."""
        return self.pending or self.playing

    def _bound_phase(self, left_q: int, right_q: int, duration_s: float):
        """Worst phase error of a segment from the board's edge resolution alone."""
        n = max(abs(left_q), abs(right_q))
        if n:
            sep = duration_s / n
            self.max_phase_error_deg = max(self.max_phase_error_deg,
                                           90.0 * 2 * self.edge_resolution_s / sep)

    @abstractmethod
    def pulse_trigger(self, seconds: float) -> None:
        """Raise the trigger line for ``seconds`` (timed by the board where it can)."""

    @abstractmethod
    def set_trigger(self, level: bool) -> None:
        """Hold the trigger line high or low."""

    def request_status(self) -> None:
        """Ask the board for a status report (queue, underruns)."""

    def poll(self) -> int:
        """Handle what the board sent; returns the number of reports handled."""
        return 0

    def fileno(self) -> int | None:
        """A descriptor to select on for board input, or None (then call poll())."""
        return None

    def reset(self) -> None:
        """Stop any movement, clear the board's queue, trigger low (lines hold)."""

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
        from onboard.drivers.dio_nidaq import open_nidaq
        return open_nidaq(chan, opts, url=url, clock=clock)
    from onboard.drivers.dio_can import open_can_board
    return open_can_board(scheme, chan, opts, url=url, clock=clock)


def check_url(url: str) -> None:
    """Raise ValueError for a URL that cannot name a board (without opening it)."""
    try:
        scheme, chan, opts = split_url(url)
        if scheme == "nidaq":
            from onboard.drivers.dio_nidaq import parse_options
            parse_options(opts, url)
        else:
            from onboard.drivers.dio_can import parse_options
            parse_options(opts, url)
    except DioError as e:
        raise ValueError(str(e)) from None
    if not scheme or not chan:
        raise ValueError(f"data board URL {url!r}: need INTERFACE:CHANNEL")
