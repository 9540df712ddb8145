"""The simulated clock's two messages on the wire without lcm-gen's per-call buffers.

Every participant decodes each ``sim_clock_t`` (some fifty a simulated second) and
encodes most of its ``sim_clock_ack_t``; the master encodes every ``sim_clock_t`` and
decodes every ack. lcm-gen's Python
codec builds a ``BytesIO`` and packs field by field; these do the same bytes with one
precompiled ``struct`` each (the layouts of lcmtypes/sim_clock_t.lcm and
sim_clock_ack_t.lcm, the fingerprints taken from the generated classes). What lcm-gen's
``decode`` refuses these refuse too (``ValueError``: wrong fingerprint or too short);
tests/foundation/test_found_clockwire.py checks both against the generated codec.
"""
from __future__ import annotations

import struct
from typing import NamedTuple

import lcmtypes

_CLOCK = struct.Struct(">8sqqqqqiqI")      # fingerprint, the fixed fields, slowest's length
_CLOCK_HEAD = struct.Struct(">8sqqqqqiq")   # the same without the length (encode_clock)
_ACK_HEAD = struct.Struct(">8sqqqqiI")     # fingerprint, utime .. pid, name's length
_ACK_TAIL = struct.Struct(">qb")           # instance, leaving
CLOCK_FP = lcmtypes.sim_clock_t._get_packed_fingerprint()
ACK_FP = lcmtypes.sim_clock_ack_t._get_packed_fingerprint()


class Tick(NamedTuple):
    """The fields of a ``sim_clock_t`` a participant uses."""
    utime: int
    seq: int
    sim_us: int
    scale_milli: int
    lookahead_us: int


class Ack(NamedTuple):
    utime: int
    seq: int
    sim_us: int
    next_us: int
    pid: int
    name: str
    instance: int
    leaving: bool


def decode_clock(data: bytes) -> Tick:
    """A ``sim_clock_t``'s time fields; ValueError where ``sim_clock_t.decode`` fails."""
    if len(data) < _CLOCK.size:
        raise ValueError("sim_clock_t: short message")
    fp, utime, seq, sim_us, scale_milli, lookahead_us, _n, _slow_us, _len = _CLOCK.unpack_from(data)
    if fp != CLOCK_FP:
        raise ValueError("sim_clock_t: wrong fingerprint")
    return Tick(utime, seq, sim_us, scale_milli, lookahead_us)


def encode_clock(utime: int, seq: int, sim_us: int, scale_milli: int, lookahead_us: int,
                 participants: int, slowest_us: int, slowest_part: bytes) -> bytes:
    """``sim_clock_t(...).encode()``, ``slowest_part`` from :func:`ack_name_part` (the
    master's path, once a step)."""
    return _CLOCK_HEAD.pack(CLOCK_FP, utime, seq, sim_us, scale_milli, lookahead_us,
                            participants, slowest_us) + slowest_part


def ack_name_part(name: str) -> bytes:
    """The encoded ``name`` field (length, UTF-8, NUL), made once per clock."""
    raw = name.encode("utf-8")
    return struct.pack(">I", len(raw) + 1) + raw + b"\0"


def encode_ack(utime: int, seq: int, sim_us: int, next_us: int, pid: int, name_part: bytes,
               instance: int, leaving: bool) -> bytes:
    """``sim_clock_ack_t(...).encode()``, ``name_part`` from :func:`ack_name_part`."""
    return (struct.pack(">8sqqqqi", ACK_FP, utime, seq, sim_us, next_us, pid) + name_part
            + _ACK_TAIL.pack(instance, leaving))


def decode_ack(data: bytes) -> Ack:
    """A ``sim_clock_ack_t``; ValueError where ``sim_clock_ack_t.decode`` fails."""
    try:
        fp, utime, seq, sim_us, next_us, pid, n = _ACK_HEAD.unpack_from(data)
        end = _ACK_HEAD.size + n
        instance, leaving = _ACK_TAIL.unpack_from(data, end)
    except struct.error as e:
        raise ValueError(f"sim_clock_ack_t: {e}") from None
    if fp != ACK_FP:
        raise ValueError("sim_clock_ack_t: wrong fingerprint")
    name = data[_ACK_HEAD.size:end][:-1].decode("utf-8", "replace")
    return Ack(utime, seq, sim_us, next_us, pid, name, instance, bool(leaving))
