"""Data board back end: a digital-I/O node on a CAN bus, through python-can.

Frame layout (11-bit identifiers in CANopen's style: function base + node id ``N``,
1..127, default 16; little-endian fields). Full description in docs/rmmt.md.

=========  ======  =====================================================================
COB-ID     dir     payload
=========  ======  =====================================================================
0x200+N    to      OUTPUT: byte0 line levels (bit0 = trigger); bytes1-2 pulse length in
                   ms (0 = hold the level; else the node raises the lines and drops them
                   after that time by its own clock)
0x300+N    to      WAVE: byte0 bit7 END (last frame of a stream), bit6 HOLD, bits0-5
                   sequence number (mod 64); byte1 number of line words n; then n line
                   words packed two per byte, first word in the low nibble. Played one per
                   output step from the node's FIFO. Classic frames carry up to 12 words,
                   CAN FD frames up to 124. With HOLD, bytes 2-3 are a number of steps to
                   keep the lines as they are (a delay inside a stream; n = 0).
0x400+N    to      CONFIG: byte0 opcode: 1 = set output step (bytes1-2, microseconds),
                   2 = reset (clear FIFO, lines low, counters zero), 3 = status request
0x180+N    from    STATUS: byte0 report seq (mod 256); bytes1-2 FIFO free (words);
                   byte3 lines (bits0-3 quadrature word, bit4 trigger); byte4 underruns
                   (mod 256); byte5 WAVE sequence errors (mod 256); byte6 flags (bit0
                   playing, bit1 trigger pulse running, bit2 FIFO overflowed); byte7 last
                   WAVE sequence number received. Sent on request, when a stream has
                   played out, on an underrun or overflow and when a trigger pulse ends.
0x700+N    from    HEARTBEAT: byte0 = 0x05 (operational), once a second
=========  ======  =====================================================================
"""
from __future__ import annotations

import logging
import select

import numpy as np

from onboard.drivers.dio_board import DioBoard, DioError

log = logging.getLogger(__name__)

OUTPUT, WAVE, CONFIG, STATUS, HEARTBEAT = 0x200, 0x300, 0x400, 0x180, 0x700
OP_STEP, OP_RESET, OP_STATUS = 1, 2, 3
END_FLAG = 0x80
HOLD_FLAG = 0x40
SEQ_MOD = 64
WORDS_CLASSIC = 12
WORDS_FD = 124
FIFO_WORDS = 8192            # the node's buffer (documented figure of the node)
DEFAULT_NODE = 16
DEFAULT_BITRATE = 500_000
FD_SIZES = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def _u16(v: int) -> bytes:
    return int(v).to_bytes(2, "little")


def pack_wave(seq: int, words: np.ndarray, end: bool) -> bytes:
    w = np.asarray(words, dtype=np.uint8) & 0x0F
    n = len(w)
    if len(w) % 2:
        w = np.concatenate((w, np.zeros(1, np.uint8)))
    packed = (w[0::2] | (w[1::2] << 4)).astype(np.uint8).tobytes()
    return bytes([(seq % SEQ_MOD) | (END_FLAG if end else 0), n]) + packed


def parse_status(data: bytes) -> dict:
    if len(data) < 8:
        raise ValueError(f"STATUS frame of {len(data)} bytes, expected 8")
    return {"seq": data[0], "fifo_free": int.from_bytes(data[1:3], "little"),
            "lines": data[3] & 0x0F, "trigger": bool(data[3] & 0x10),
            "underruns": data[4], "seq_errors": data[5], "playing": bool(data[6] & 1),
            "pulse": bool(data[6] & 2), "overflow": bool(data[6] & 4), "last_wave_seq": data[7]}


class CanDioBoard(DioBoard):
    """The CAN digital-I/O node behind any python-can bus."""

    kind = "can"

    def __init__(self, bus, node: int = DEFAULT_NODE, fd: bool = False, step_s: float = 250e-6,
                 url: str = "", clock=None):
        super().__init__()
        if not 1 <= node <= 127:
            raise DioError(f"CAN node id must be 1..127, got {node}")
        self.bus = bus
        self.node = node
        self.fd = bool(fd)
        self.step_s = float(step_s)
        self.fifo_size = FIFO_WORDS
        self.url = url
        self.clock = clock
        self._seq = 0
        self._underruns_raw = None
        self.last_status = None
        self.seq_errors = 0
        self.rx_frames = 0
        self.rx_bad = 0
        self.words_per_frame = WORDS_FD if self.fd else WORDS_CLASSIC
        self._configure()

    def _send(self, base: int, data: bytes, fd: bool = False):
        import can
        if fd:                                   # CAN FD lengths: 0-8, 12, 16, 20, 24, 32, 48, 64
            size = next(n for n in FD_SIZES if n >= len(data))
            data = data + bytes(size - len(data))
        msg = can.Message(arbitration_id=base + self.node, data=data, is_extended_id=False,
                          is_fd=fd, bitrate_switch=False)
        try:
            self.bus.send(msg)
        except (can.CanError, OSError, ValueError) as e:
            self.errors += 1
            self.last_error = f"CAN send failed: {e}"
            raise DioError(self.last_error) from e
        self.frames_sent += 1

    def _configure(self):
        self.reset()
        us = int(round(self.step_s * 1e6))
        if not 10 <= us <= 65535:
            raise DioError(f"output step {self.step_s * 1e6:g} us outside 10..65535 us")
        self._send(CONFIG, bytes([OP_STEP]) + _u16(us))
        self.set_trigger(False)
        self.request_status()

    def reset(self):
        self._send(CONFIG, bytes([OP_RESET]))
        self._seq = 0
        self.playing = False

    def request_status(self):
        self._send(CONFIG, bytes([OP_STATUS]))

    def write_states(self, states, end: bool = False):
        w = np.asarray(states, dtype=np.uint8)
        per = self.words_per_frame
        if len(w) == 0:
            if end:
                self._send(WAVE, pack_wave(self._seq, w, True), fd=False)
                self._seq += 1
            return
        for i in range(0, len(w), per):
            chunk = w[i:i + per]
            last = end and i + per >= len(w)
            self._send(WAVE, pack_wave(self._seq, chunk, last), fd=self.fd and len(chunk) > WORDS_CLASSIC)
            self._seq += 1
        self.states_sent += len(w)
        self.last_word = int(w[-1])
        self.playing = not end

    def write_hold(self, steps: int):
        steps = int(steps)
        while steps > 0:
            n = min(steps, 65535)
            self._send(WAVE, bytes([(self._seq % SEQ_MOD) | HOLD_FLAG, 0]) + _u16(n))
            self._seq += 1
            steps -= n
        self.playing = True

    def pulse_trigger(self, seconds: float):
        ms = int(round(seconds * 1000))
        if not 1 <= ms <= 65535:
            raise DioError(f"trigger pulse {seconds:g} s outside 1 ms..65.5 s")
        self._send(OUTPUT, bytes([0x01]) + _u16(ms))
        self.trigger_pulses += 1
        self.trigger_active = True

    def set_trigger(self, level: bool):
        self._send(OUTPUT, bytes([0x01 if level else 0x00]) + _u16(0))
        self.trigger_active = bool(level)

    def fileno(self):
        try:
            return self.bus.fileno()
        except Exception:
            return None

    def _readable(self) -> bool:
        fd = self.fileno()
        if fd is None:
            return False
        try:
            return bool(select.select([fd], [], [], 0)[0])
        except (OSError, ValueError):
            return False

    def poll(self, max_reads: int = 10_000) -> int:
        """Handle everything the bus has; an adapter's own answers (SLCAN acks) read
        as no message, so a readable descriptor keeps the loop going."""
        import can
        n = 0
        for _ in range(max_reads):
            try:
                msg = self.bus.recv(0.0)
            except (can.CanError, OSError, ValueError) as e:
                self.errors += 1
                self.last_error = f"CAN receive failed: {e}"
                raise DioError(self.last_error) from e
            if msg is None:
                if self._readable():
                    continue
                return n
            if msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
                continue
            cid = msg.arbitration_id
            if cid == STATUS + self.node:
                try:
                    st = parse_status(bytes(msg.data))
                except ValueError as e:
                    self.rx_bad += 1
                    self.last_error = str(e)
                    continue
                self._on_status(st)
                n += 1
            elif cid == HEARTBEAT + self.node:
                self._stamp()
            else:
                continue
            self.rx_frames += 1
        return n

    def _stamp(self):
        if self.clock is not None:
            self.last_rx = self.clock.monotonic()

    def _on_status(self, st: dict):
        self._stamp()
        self.status_seq += 1
        if self._underruns_raw is not None:
            self.underruns += (st["underruns"] - self._underruns_raw) % 256
        self._underruns_raw = st["underruns"]
        self.seq_errors = st["seq_errors"]
        self.fifo_free = st["fifo_free"]
        self.playing = st["playing"]
        self.trigger_active = st["trigger"] or st["pulse"]
        if st["overflow"]:
            self.overflows += 1
        self.last_status = st

    def close(self):
        try:
            self.bus.shutdown()
        except Exception:
            pass


def _bool(v) -> bool:
    return str(v).strip().lower() in ("1", "true", "yes", "on")


def open_can_board(interface: str, channel: str, opts: dict, url: str = "", clock=None) -> CanDioBoard:
    import can
    opts = dict(opts)
    try:
        node = int(str(opts.pop("node", DEFAULT_NODE)), 0)
        fd = _bool(opts.pop("fd", "0"))
        step_s = float(opts.pop("step_us", "250")) * 1e-6
    except ValueError as e:
        raise DioError(f"data board URL {url!r}: {e}") from None
    kwargs = {}
    for k, v in opts.items():
        kwargs[k] = int(v) if v.isdigit() else v
    if interface == "slcan":
        kwargs.setdefault("bitrate", DEFAULT_BITRATE)
        kwargs.setdefault("sleep_after_open", 0)
    elif interface in ("socketcan", "virtual") and fd:
        kwargs.setdefault("fd", True)
    try:
        bus = can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError, TypeError) as e:
        raise DioError(f"cannot open CAN bus {interface}:{channel}: {e}") from None
    try:
        return CanDioBoard(bus, node=node, fd=fd, step_s=step_s, url=url, clock=clock)
    except DioError:
        bus.shutdown()
        raise
