"""Simulated MMT interface box on a pty, speaking the SCPI-style protocol of docs/rmmt.md.

The protocol follows RS-232 data-acquisition units (Keysight 34970A/DAQ970A style):
one command per line (``;`` separates several), LF-terminated both ways, mnemonics in
short or long form, case-insensitive; a query that cannot be answered gives no reply
and pushes an error onto the queue read by ``SYST:ERR?``.

======================================  =================================================
``*IDN?``                               ``IBM,MMT-INTERFACE-BOX-SIM,<serial>,<firmware>``
``*RST`` / ``*CLS`` / ``*OPC?``         reset settings / clear errors / ``1``
``CONF:TEMP TC,K,(@101:172)``           K thermocouples on channels 101..172
``CONF?``                               ``"TEMP TC,K,(@101:172)"``
``TRIG:SOUR EXT|BUS|IMM`` (``?``)       where scans are triggered (the data board's
                                        line: EXT)
``INIT`` / ``*TRG`` / ``READ?``         arm (accepted) / bus trigger / immediate scan
``FETC?``                               the last scan: one NR3 value per channel in degC,
                                        ``+9.91000000E+37`` open thermocouple,
                                        ``+9.90000000E+37`` / ``-9.90000000E+37`` over /
                                        under range
``FETC:ENC?``                           ``<scan>,<left>,<right>``: scan number (1, 2, ...
                                        since power-up; 0 = none yet) and the x4 encoder
                                        counts latched at its trigger, CW positive
``MEAS:ENC?``                           ``<left>,<right>``: the counts now
``DIAG:ENC?``                           ``<illegal left>,<illegal right>`` transitions
``SYST:ERR?``                           ``+0,"No error"`` or ``<code>,"<text>"``
======================================  =================================================

External trigger: the line must stay high for ``debounce_s`` (50 ms) to count; the
box then latches the encoder counts and samples the thermocouples, and the scan is
fetchable ``convert_s`` later (72 channels at 5 ms). Fault knobs: open or overloaded
sensors (fixed or intermittent) and garbled replies (a field dropped or added, a bad
character, a missing terminator, a junk line, an out-of-range number).
"""
from __future__ import annotations

import re

import numpy as np

from sim.rmmt.cart import N_SENSORS
from sim.ptyport import LinePort

OPEN_CODE = "+9.91000000E+37"
OVER_CODE = "+9.90000000E+37"
UNDER_CODE = "-9.90000000E+37"
ERRORS = {-100: "Command error", -102: "Syntax error", -108: "Parameter not allowed",
          -109: "Missing parameter", -113: "Undefined header", -221: "Settings conflict",
          -222: "Data out of range", -224: "Illegal parameter value",
          -230: "Data corrupt or stale", -350: "Queue overflow"}
FIRST_CHANNEL = 101
QUEUE_MAX = 20
GARBLE_MODES = ("drop", "extra", "char", "noterm", "junk", "range")


def _match(token: str, pattern: str) -> bool:
    """SCPI mnemonic: the short form (the upper-case part) or the whole word."""
    short = "".join(c for c in pattern if c.isupper() or c in "*?")
    t = token.upper()
    return t == short.upper() or t == pattern.upper()


class InterfaceBox:
    """The box's logic: settings, scans, error queue. Transport-free."""

    def __init__(self, sensors, decoder, rng: np.random.Generator, serial: str = "SIM0001",
                 debounce_s: float = 0.05, convert_s: float = 0.36):
        self.sensors = sensors
        self.decoder = decoder
        self.rng = rng
        self.serial = serial
        self.debounce_s = debounce_s
        self.convert_s = convert_s
        self.channels: list[int] = []
        self.source = "IMM"
        self.errors: list[int] = []
        self.scans: list[dict] = []           # completed scans
        self.pending: dict | None = None      # scan converting
        self.trigger_high_since = None
        self.trigger_taken = False
        self.glitches = 0
        self.ignored_triggers = 0
        # fault knobs
        self.open_sensors: set[int] = set()
        self.overload_sensors: set[int] = set()
        self.open_prob = 0.0
        self.garble_prob = 0.0
        self.garbled = 0
        self.on_scan = None                   # callback(scan dict) when a scan is latched
        self.scan_count = 0
        self.commands = 0

    # -- errors -----------------------------------------------------------
    def push_error(self, code: int):
        if len(self.errors) >= QUEUE_MAX:
            self.errors[-1] = -350
        else:
            self.errors.append(code)

    # -- trigger ------------------------------------------------------------
    def on_trigger(self, level: bool, t: float):
        if level:
            self.trigger_high_since = t
            self.trigger_taken = False
        else:
            if self.trigger_high_since is not None and not self.trigger_taken:
                self.glitches += 1
            self.trigger_high_since = None

    def advance(self, now: float):
        if (self.trigger_high_since is not None and not self.trigger_taken
                and now >= self.trigger_high_since + self.debounce_s):
            self.trigger_taken = True
            if self.source == "EXT":
                self._latch(self.trigger_high_since + self.debounce_s)
            else:
                self.ignored_triggers += 1
        if self.pending is not None and now >= self.pending["ready_t"]:
            self.scans.append(self.pending)
            self.pending = None

    def _latch(self, t: float):
        if not self.channels:
            self.push_error(-221)
            return
        temps = self.sensors.read(t)
        opened = set(self.open_sensors)
        if self.open_prob > 0:
            opened |= set(np.nonzero(self.rng.random(N_SENSORS) < self.open_prob)[0].tolist())
        values = []
        for ch in self.channels:
            i = ch - FIRST_CHANNEL
            if i in opened:
                values.append(OPEN_CODE)
            elif i in self.overload_sensors:
                values.append(OVER_CODE)
            else:
                values.append(f"{temps[i]:+.8E}")
        self.scan_count += 1
        scan = {"number": self.scan_count, "t": t,
                "values": values, "counts": self.decoder.counts, "open": sorted(opened),
                "true_c": temps.tolist()}
        if self.pending is not None:            # a new trigger while converting: finish that one
            self.scans.append(self.pending)
        self.pending = dict(scan, ready_t=t + self.convert_s)
        if self.on_scan:
            self.on_scan(scan)

    # -- commands -------------------------------------------------------------
    def handle_line(self, line: str, now: float) -> list[str]:
        """Replies (without terminator) to one input line."""
        self.advance(now)
        out = []
        for part in line.split(";"):
            part = part.strip()
            if part:
                self.commands += 1
                r = self._command(part, now)
                if r is not None:
                    out.append(r)
        return out

    def _command(self, text: str, now: float) -> str | None:
        head, _, args = text.partition(" ")
        args = args.strip()
        nodes = [n for n in head.lstrip(":").split(":") if n]
        if not nodes:
            self.push_error(-102)
            return None
        query = nodes[-1].endswith("?")
        table = [
            (["*IDN?"], lambda: f"IBM,MMT-INTERFACE-BOX-SIM,{self.serial},1.0"),
            (["*RST"], self._rst), (["*CLS"], lambda: self.errors.clear()),
            (["*OPC?"], lambda: "1"), (["*TRG"], lambda: self._soft_trigger("BUS", now)),
            (["CONFigure", "TEMPerature"], lambda: self._conf(args)),
            (["CONFigure?"], lambda: self._conf_query()),
            (["TRIGger", "SOURce"], lambda: self._source(args)),
            (["TRIGger", "SOURce?"], lambda: self.source),
            (["INITiate"], lambda: None),
            (["READ?"], lambda: self._read(now)),
            (["FETCh?"], lambda: self._fetch()),
            (["FETCh", "ENCoder?"], lambda: self._fetch_enc()),
            (["MEASure", "ENCoder?"], lambda: "{:+d},{:+d}".format(*self.decoder.counts)),
            (["DIAGnostic", "ENCoder?"], lambda: f"{self.decoder.left.illegal},{self.decoder.right.illegal}"),
            (["SYSTem", "ERRor?"], self._err),
            (["SYSTem", "VERSion?"], lambda: "1999.0"),
        ]
        for pattern, fn in table:
            if len(pattern) == len(nodes) and all(_match(t, p) for t, p in zip(nodes, pattern)):
                takes_args = pattern[-1] in ("TEMPerature", "SOURce")
                if args and not takes_args:
                    self.push_error(-108)
                    return None
                reply = fn()
                if not query:
                    return None
                return self._maybe_garble(reply) if reply is not None else None
        self.push_error(-113)
        return None

    def _rst(self):
        self.channels, self.source = [], "IMM"

    def _conf(self, args: str):
        m = re.fullmatch(r"TC\s*,\s*([A-Za-z])\s*,\s*\(@([0-9:,\s]+)\)", args, re.I)
        if not args:
            self.push_error(-109)
            return
        if not m:
            self.push_error(-102)
            return
        if m.group(1).upper() != "K":
            self.push_error(-224)              # the cart's thermocouples are type K
            return
        chans = []
        for item in m.group(2).split(","):
            a, _, b = item.strip().partition(":")
            lo, hi = int(a), int(b or a)
            if lo > hi or lo < FIRST_CHANNEL or hi >= FIRST_CHANNEL + N_SENSORS:
                self.push_error(-222)
                return
            chans += range(lo, hi + 1)
        self.channels = sorted(set(chans))

    def _conf_query(self):
        if not self.channels:
            return '"NONE"'
        return f'"TEMP TC,K,(@{self.channels[0]}:{self.channels[-1]})"'

    def _source(self, args: str):
        for name in ("EXTernal", "BUS", "IMMediate"):
            if _match(args, name):
                self.source = name[:3].upper()
                return
        self.push_error(-224 if args else -109)

    def _soft_trigger(self, source: str, now: float):
        if self.source != source:
            self.push_error(-221)
            return
        self._latch(now)
        self.advance(now + self.convert_s)

    def _read(self, now):
        if self.source != "IMM":
            self.push_error(-221)
            return None
        self._latch(now)
        self.scans.append(self.pending)
        self.pending = None
        return ",".join(self.scans[-1]["values"])

    def _fetch(self):
        if not self.scans:
            self.push_error(-230)
            return None
        return ",".join(self.scans[-1]["values"])

    def _fetch_enc(self):
        if not self.scans:
            return "0,+0,+0"
        s = self.scans[-1]
        return "{},{:+d},{:+d}".format(s["number"], *s["counts"])

    def _err(self):
        if not self.errors:
            return '+0,"No error"'
        code = self.errors.pop(0)
        return f'{code:+d},"{ERRORS.get(code, "Error")}"'

    # -- fault knob -------------------------------------------------------------
    def _maybe_garble(self, reply: str) -> str:
        if self.garble_prob <= 0 or self.rng.random() >= self.garble_prob:
            return reply
        self.garbled += 1
        mode = GARBLE_MODES[int(self.rng.integers(len(GARBLE_MODES)))]
        fields = reply.split(",")
        if mode == "drop" and len(fields) > 1:
            return ",".join(fields[:-1])
        if mode == "extra":
            return reply + ",+2.00000000E+01"
        if mode == "char" and reply:
            i = int(self.rng.integers(len(reply)))
            return reply[:i] + "#" + reply[i + 1:]
        if mode == "noterm":
            return "\x00NOTERM\x00" + reply
        if mode == "range":
            return ",".join(["+1.23450000E+05"] + fields[1:])
        return "".join(chr(int(c)) for c in self.rng.integers(33, 126, 12))


class BoxPort(LinePort):
    """The box on a pty: LF-terminated lines in, replies out."""

    def __init__(self, box: InterfaceBox, link_name: str | None = None, max_line: int = 4096):
        super().__init__(link_name, max_line)
        self.box = box
        self.lines_in = 0
        self.overlong = 0

    def on_line(self, line: bytes, now: float):
        self.lines_in += 1
        text = line.decode("ascii", "replace").strip("\r\x00 ")
        for reply in self.box.handle_line(text, now):
            if reply.startswith("\x00NOTERM\x00"):
                self.port.write(reply[8:].encode("ascii", "replace"))
            else:
                self.port.write(reply.encode("ascii", "replace") + b"\n")

    def on_overlong(self):
        self.overlong += 1
        self.box.push_error(-102)
