"""Data board back end: a digital-I/O node on a CAN bus, through python-can.

Frame layout (11-bit identifiers in CANopen's style: function base + node id ``N``,
1..127, default 16; little-endian fields). Full description in docs/rmmt.md.

=========  ======  =====================================================================
COB-ID     dir     payload
=========  ======  =====================================================================
0x200+N    to      OUTPUT: byte0 line levels (bit0 = trigger); bytes1-2 pulse length in
                   ms (0 = hold the level; else the node raises the line and drops it
                   after that time by its own clock)
0x300+N    to      MOVE: byte0 bits0-5 sequence number (mod 64), bit6 MORE (the next
                   segment continues this one without a gap); bytes1-2 left wheel
                   quarter edges, int16 (CW +); bytes3-4 right wheel, int16; bytes5-6
                   duration in ms (1..65535); byte7 0. The node places each wheel's
                   edges evenly over the duration by its own timer (edge k of n at
                   (k + 1/2) D / n) and plays segments one after another.
0x400+N    to      CONFIG: byte0 opcode: 2 = reset (clear the queue and counters,
                   trigger low; the quadrature lines keep their state), 3 = status
                   request
0x180+N    from    STATUS: byte0 report seq (mod 256); byte1 segments queued (the one
                   playing included); byte2 lines (bits0-3 quadrature word, bit4
                   trigger); byte3 underruns (mod 256); byte4 MOVE sequence errors
                   (mod 256); byte5 flags (bit0 playing, bit1 trigger pulse running,
                   bit2 queue overflowed, bit3 a segment was refused); byte6 last MOVE
                   seq received; byte7 last MOVE seq played out. Sent on request, when
                   a movement has played out, on an underrun, overflow or refusal and
                   when a trigger pulse ends.
0x700+N    from    HEARTBEAT: byte0 = 0x05 (operational), once a second
=========  ======  =====================================================================
"""
from __future__ import annotations

import logging
import math
import select

from onboard.drivers.dio_board import DioBoard, DioError, check_segment

log = logging.getLogger(__name__)

OUTPUT, MOVE, CONFIG, STATUS, HEARTBEAT = 0x200, 0x300, 0x400, 0x180, 0x700
OP_RESET, OP_STATUS = 2, 3
MORE_FLAG = 0x40
SEQ_MOD = 64
QUEUE_SEGMENTS = 16          # the node's segment queue (documented figure of the node)
DEFAULT_NODE = 16
DEFAULT_BITRATE = 500_000
DEFAULT_RATE_HZ = 400.0      # cycles/s per wheel: quarter edges 625 us apart
TIMER_S = 1e-6               # the node's edge timer resolution


def _u16(v: int) -> bytes:
    return int(v).to_bytes(2, "little")


def pack_move(seq: int, left_q: int, right_q: int, duration_ms: int, more: bool) -> bytes:
    return (bytes([(seq % SEQ_MOD) | (MORE_FLAG if more else 0)])
            + int(left_q).to_bytes(2, "little", signed=True)
            + int(right_q).to_bytes(2, "little", signed=True) + _u16(duration_ms) + b"\x00")


def parse_status(data: bytes) -> dict:
    if len(data) < 8:
        raise ValueError(f"STATUS frame of {len(data)} bytes, expected 8")
    return {"seq": data[0], "queued": data[1], "lines": data[2] & 0x0F, "trigger": bool(data[2] & 0x10),
            "underruns": data[3], "seq_errors": data[4], "playing": bool(data[5] & 1),
            "pulse": bool(data[5] & 2), "overflow": bool(data[5] & 4), "refused": bool(data[5] & 8),
            "last_seq": data[6], "done_seq": data[7]}


class CanDioBoard(DioBoard):
    """The CAN digital-I/O node behind any python-can bus."""

    kind = "can"
    edge_resolution_s = TIMER_S

    def __init__(self, bus, node: int = DEFAULT_NODE, fd: bool = False, rate_hz: float = DEFAULT_RATE_HZ,
                 url: str = "", clock=None):
        super().__init__()
        if not 1 <= node <= 127:
            raise DioError(f"CAN node id must be 1..127, got {node}")
        if not (math.isfinite(rate_hz) and 1.0 <= rate_hz <= 2000.0):
            raise DioError(f"data board URL {url!r}: rate {rate_hz!r} outside 1..2000 cycles/s")
        self.bus = bus
        self.node = node
        self.fd = bool(fd)                # accepted for the adapter; MOVE frames fit classic CAN
        self.max_rate_hz = float(rate_hz)
        self.queue_size = QUEUE_SEGMENTS
        self.url = url
        self.clock = clock
        self._seq = 0
        self._last_sent = None            # seq of the last MOVE sent
        self._underruns_raw = None
        self.last_status = None
        self.seq_errors = 0
        self.rx_frames = 0
        self.rx_bad = 0
        self._configure()

    def _send(self, base: int, data: bytes):
        import can
        msg = can.Message(arbitration_id=base + self.node, data=data, is_extended_id=False)
        try:
            self.bus.send(msg)
        except (can.CanError, OSError, ValueError) as e:
            self.errors += 1
            self.last_error = f"CAN send failed: {e}"
            raise DioError(self.last_error) from e
        self.frames_sent += 1

    def _configure(self):
        self.reset()
        self.set_trigger(False)
        self.request_status()

    def reset(self):
        self._send(CONFIG, bytes([OP_RESET]))
        self._seq = 1                     # a fresh node reports seq 0: never taken for ours
        self._last_sent = None
        self.playing = self.pending = False

    def request_status(self):
        self._send(CONFIG, bytes([OP_STATUS]))

    def move(self, left_q: int, right_q: int, duration_s: float, more: bool = False):
        try:
            left_q, right_q, duration_s = check_segment(left_q, right_q, duration_s)
        except ValueError as e:
            raise DioError(str(e)) from None
        ms = max(1, int(math.ceil(duration_s * 1000 - 1e-9)))
        seq = self._seq % SEQ_MOD
        self._send(MOVE, pack_move(seq, left_q, right_q, ms, more))
        self._seq += 1
        self._last_sent = seq
        self.segments_sent += 1
        self.edges_sent += abs(left_q) + abs(right_q)
        self.pending = True
        self._bound_phase(left_q, right_q, ms / 1000.0)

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
        self.playing = st["playing"]
        self.last_word = st["lines"]
        self.trigger_active = st["trigger"] or st["pulse"]
        if st["overflow"] or st["refused"]:
            self.overflows += 1
        if self._last_sent is None or (st["queued"] == 0 and st["last_seq"] == st["done_seq"] == self._last_sent):
            self.pending = False
        self.last_status = st

    def close(self):
        try:
            self.bus.shutdown()
        except Exception:
            pass


def _bool(v) -> bool:
    return str(v).strip().lower() in ("1", "true", "yes", "on")


def parse_options(opts: dict, url: str = "") -> tuple[int, bool, float, dict]:
    """The node's own URL options, checked (``node``, ``fd``, ``rate``); the rest go to
    python-can."""
    opts = dict(opts)
    name = "node"
    try:
        node = int(str(opts.pop("node", DEFAULT_NODE)), 0)
        name = "fd"
        fd = _bool(opts.pop("fd", "0"))
        name = "rate"
        rate = float(opts.pop("rate", DEFAULT_RATE_HZ))
    except ValueError as e:
        raise DioError(f"data board URL {url!r}: option {name!r}: {e}") from None
    if not 1 <= node <= 127:
        raise DioError(f"data board URL {url!r}: option 'node': CAN node id must be 1..127, got {node}")
    if not (math.isfinite(rate) and 1.0 <= rate <= 2000.0):
        raise DioError(f"data board URL {url!r}: option 'rate': {rate!r} outside 1..2000 cycles/s")
    return node, fd, rate, opts


def open_can_board(interface: str, channel: str, opts: dict, url: str = "", clock=None) -> CanDioBoard:
    import can
    node, fd, rate, opts = parse_options(opts, url)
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
        return CanDioBoard(bus, node=node, fd=fd, rate_hz=rate, url=url, clock=clock)
    except DioError:
        bus.shutdown()
        raise
