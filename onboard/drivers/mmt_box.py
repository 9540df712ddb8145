"""Driver of the MMT interface box: 72 thermocouples and the cart's encoder counts.

The real box's protocol is not public; the project defines one in the convention of
RS-232 data-acquisition units (SCPI, as a Keysight 34970A/DAQ970A speaks it), fully
described in docs/rmmt.md ("Interface box protocol"). :class:`InterfaceBox` is the
interface the acquisition daemon uses; :class:`ScpiBox` is the SCPI back end. A real
box with another protocol is one more subclass.

Every operation is a generator: it yields :class:`Request` (send a line, wait for one
reply line) or :class:`Send` (send a line), receives the reply (``None`` on timeout)
and returns the parsed value, so the daemon runs it inside its select loop while a
command-line tool runs it with :func:`run_sync`. Every reply is validated (terminator,
field count, number format, ranges, scan number); a malformed one is counted in
``replies_bad`` and the query retried, never passed on.
"""
from __future__ import annotations

import math
import re
import select
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

N_CHANNELS = 72
FIRST_CHANNEL = 101
MAX_LINE = 4096
TC_K_RANGE_C = (-270.0, 1372.0)        # what a type-K thermocouple can measure
PLAUSIBLE_C = (-40.0, 125.0)           # outside: a fault, not the air of a data centre
OPEN_CODE = 9.91e37
OVER_CODE = 9.90e37

OK, OPEN, OVER, UNDER, IMPLAUSIBLE = "ok", "open", "over", "under", "implausible"
_NUM_RE = re.compile(r"^[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]{1,3})?$")
_INT_RE = re.compile(r"^[+-]?[0-9]{1,12}$")


class BoxError(Exception):
    """The box does not answer usefully (link down, errors it reports, no valid reply)."""


class BoxReplyError(ValueError):
    """One malformed reply (counted and retried)."""


@dataclass(frozen=True)
class Request:
    line: str
    timeout_s: float


@dataclass(frozen=True)
class Send:
    line: str


@dataclass
class Readings:
    """72 temperatures (None where invalid) and a status per channel."""
    values: list
    status: list

    @property
    def valid(self) -> list[bool]:
        return [s == OK for s in self.status]

    @property
    def n_valid(self) -> int:
        return sum(self.valid)


@dataclass(frozen=True)
class ScanInfo:
    number: int            # scans since the box's power-up (0 = none yet)
    counts_left: int       # x4 quadrature counts latched at the scan's trigger, CW positive
    counts_right: int


# ---------------------------------------------------------------------------
# reply parsers
# ---------------------------------------------------------------------------

def _clean(line: str) -> str:
    if len(line) > MAX_LINE:
        raise BoxReplyError(f"reply of {len(line)} characters (limit {MAX_LINE})")
    if any(not (32 <= ord(c) < 127) for c in line):
        raise BoxReplyError("reply contains non-printable characters")
    return line.strip()


def _number(text: str, what: str) -> float:
    t = text.strip()
    if not _NUM_RE.match(t):
        raise BoxReplyError(f"{what}: {t!r} is not a number")
    v = float(t)
    if not math.isfinite(v):
        raise BoxReplyError(f"{what}: {t!r} is not finite")
    return v


def parse_readings(line: str, n: int = N_CHANNELS) -> Readings:
    fields = _clean(line).split(",")
    if len(fields) != n:
        raise BoxReplyError(f"FETC?: {n} values expected, got {len(fields)}")
    values, status = [], []
    for i, f in enumerate(fields):
        v = _number(f, f"channel {FIRST_CHANNEL + i}")
        if abs(v - OPEN_CODE) < 1e35:
            values.append(None), status.append(OPEN)
        elif abs(abs(v) - OVER_CODE) < 1e35:
            values.append(None), status.append(OVER if v > 0 else UNDER)
        elif not TC_K_RANGE_C[0] <= v <= TC_K_RANGE_C[1]:
            raise BoxReplyError(f"channel {FIRST_CHANNEL + i}: {v:g} C is outside a type-K "
                                f"thermocouple's range")
        elif not PLAUSIBLE_C[0] <= v <= PLAUSIBLE_C[1]:
            values.append(None), status.append(IMPLAUSIBLE)
        else:
            values.append(v), status.append(OK)
    return Readings(values, status)


def _ints(line: str, n: int, what: str) -> list[int]:
    fields = _clean(line).split(",")
    if len(fields) != n:
        raise BoxReplyError(f"{what}: {n} integers expected, got {len(fields)}")
    out = []
    for f in fields:
        if not _INT_RE.match(f.strip()):
            raise BoxReplyError(f"{what}: {f.strip()!r} is not an integer")
        out.append(int(f))
    return out


def parse_scan_info(line: str) -> ScanInfo:
    num, left, right = _ints(line, 3, "FETC:ENC?")
    if num < 0:
        raise BoxReplyError(f"FETC:ENC?: negative scan number {num}")
    return ScanInfo(num, left, right)


def parse_counts(line: str) -> tuple[int, int]:
    left, right = _ints(line, 2, "MEAS:ENC?")
    return left, right


_ERR_RE = re.compile(r'^([+-]?[0-9]{1,4}),"([^"]*)"$')


def parse_error(line: str) -> tuple[int, str]:
    m = _ERR_RE.match(_clean(line))
    if not m:
        raise BoxReplyError(f"SYST:ERR?: {line.strip()[:40]!r} is not <code>,\"<text>\"")
    return int(m.group(1)), m.group(2)


def parse_idn(line: str) -> str:
    t = _clean(line)
    if len(t.split(",")) != 4 or not t.split(",")[0]:
        raise BoxReplyError(f"*IDN?: {t[:60]!r} is not MAKER,MODEL,SERIAL,FIRMWARE")
    return t


# ---------------------------------------------------------------------------
# the interface and the SCPI back end
# ---------------------------------------------------------------------------

@dataclass
class BoxCounters:
    replies_ok: int = 0
    replies_bad: int = 0
    timeouts: int = 0
    retries: int = 0
    box_errors: int = 0          # entries read from the box's error queue
    last_bad: str = ""
    last_box_error: str = ""


class InterfaceBox(ABC):
    """What the acquisition daemon needs from an interface box."""

    n_channels = N_CHANNELS

    def __init__(self):
        self.counters = BoxCounters()
        self.ident = ""

    @abstractmethod
    def identify(self):
        """-> identification string."""

    @abstractmethod
    def configure(self):
        """Set up 72 K-type channels and the external (data-board) trigger."""

    @abstractmethod
    def scan_info(self):
        """-> :class:`ScanInfo` of the last completed scan."""

    @abstractmethod
    def fetch(self):
        """-> :class:`Readings` of the last completed scan."""

    @abstractmethod
    def live_counts(self):
        """-> (left, right) x4 encoder counts now."""

    @abstractmethod
    def check_errors(self):
        """-> list of (code, text) the box reported since the last check."""


class ScpiBox(InterfaceBox):
    def __init__(self, timeout_s: float = 1.0, retries: int = 3):
        super().__init__()
        self.timeout_s = timeout_s
        self.retries = retries

    def _query(self, line: str, parse):
        c = self.counters
        last = "no reply"
        for attempt in range(self.retries + 1):
            if attempt:
                c.retries += 1
            reply = yield Request(line, self.timeout_s)
            if reply is None:
                c.timeouts += 1
                last = f"no reply within {self.timeout_s:g} s"
                continue
            try:
                value = parse(reply)
            except BoxReplyError as e:
                c.replies_bad += 1
                c.last_bad = str(e)
                last = str(e)
                continue
            c.replies_ok += 1
            return value
        raise BoxError(f"{line}: no valid reply after {self.retries + 1} tries ({last})")

    def identify(self):
        self.ident = yield from self._query("*IDN?", parse_idn)
        return self.ident

    def configure(self):
        yield Send("*CLS")
        yield Send(f"CONF:TEMP TC,K,(@{FIRST_CHANNEL}:{FIRST_CHANNEL + N_CHANNELS - 1})")
        yield Send("TRIG:SOUR EXT")
        yield Send("INIT")
        errs = yield from self.check_errors()
        if errs:
            raise BoxError("box refused its configuration: " + "; ".join(f"{c} {t}" for c, t in errs))
        src = yield from self._query("TRIG:SOUR?", lambda r: _clean(r).upper())
        if src != "EXT":
            raise BoxError(f"box trigger source is {src!r} after TRIG:SOUR EXT")

    def scan_info(self):
        return (yield from self._query("FETC:ENC?", parse_scan_info))

    def fetch(self):
        return (yield from self._query("FETC?", parse_readings))

    def live_counts(self):
        return (yield from self._query("MEAS:ENC?", parse_counts))

    def check_errors(self):
        out = []
        for _ in range(25):
            code, text = yield from self._query("SYST:ERR?", parse_error)
            if code == 0:
                break
            out.append((code, text))
            self.counters.box_errors += 1
            self.counters.last_box_error = f"{code:+d},{text}"
        return out


# ---------------------------------------------------------------------------
# the byte link
# ---------------------------------------------------------------------------

class LineLink:
    """LF-terminated lines over a pyserial port (non-blocking reads)."""

    def __init__(self, port):
        self.port = port
        self._buf = b""
        self.lines: list[str] = []
        self.overlong = 0
        self.bytes_in = 0

    def fileno(self) -> int:
        return self.port.fileno()

    def feed(self) -> int:
        """Read what is there; returns complete lines now queued."""
        data = self.port.read(self.port.in_waiting or 1)
        if data:
            self.bytes_in += len(data)
            self._buf += data
            while b"\n" in self._buf:
                raw, self._buf = self._buf.split(b"\n", 1)
                self.lines.append(raw.decode("ascii", "replace").rstrip("\r"))
            if len(self._buf) > MAX_LINE:
                self._buf = b""
                self.overlong += 1
        return len(self.lines)

    def send(self, line: str):
        """Send one command; discards anything not yet read (a late or broken reply
        must not be taken for the answer to this command)."""
        self.discard()
        self.port.write(line.encode("ascii") + b"\n")

    def discard(self):
        self.lines.clear()
        self._buf = b""
        try:
            waiting = self.port.in_waiting
            if waiting:
                self.port.read(waiting)
        except OSError:
            pass

    def take(self) -> str | None:
        return self.lines.pop(0) if self.lines else None

    def close(self):
        self.port.close()


def open_box_link(url: str, baud: int = 115200) -> LineLink:
    import serial
    try:
        port = serial.serial_for_url(url, baudrate=baud, timeout=0)
    except (serial.SerialException, ValueError, OSError) as e:
        raise BoxError(f"cannot open interface box at {url}: {e}") from None
    return LineLink(port)


def run_sync(op, link: LineLink):
    """Drive a box operation with blocking waits (command-line tools, tests)."""
    reply = None
    try:
        while True:
            req = op.send(reply)
            reply = None
            if isinstance(req, Send):
                link.send(req.line)
            elif isinstance(req, Request):
                link.send(req.line)
                end = time.monotonic() + req.timeout_s
                while reply is None:
                    reply = link.take()
                    if reply is not None:
                        break
                    left = end - time.monotonic()
                    if left <= 0:
                        break
                    select.select([link.fileno()], [], [], left)
                    link.feed()
            else:
                raise TypeError(f"box operation yielded {req!r}")
    except StopIteration as stop:
        return stop.value
