"""Reading LCM logs with the channel registry: decoded events, tolerant of a
truncated final record (a recorder killed mid-write) and of foreign channels."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import struct

from mrobot_common import channels


@dataclass
class Decoded:
    utime: int          # log timestamp (receive time) [us]
    channel: str
    robot_id: int | None
    msg: object         # decoded message, or None if undecodable/unknown
    size: int


@dataclass
class ReadStats:
    events: int = 0
    unknown_channel: int = 0
    decode_errors: int = 0
    resyncs: int = 0            # damaged records skipped
    truncated: bool = False


SYNC = 0xEDA1DA01
_HDR = struct.Struct(">IqqII")      # sync, event number, utime, channel length, data length
MAX_CHANNEL = 256
MAX_DATA = 1 << 30


@dataclass
class RawEvent:
    eventnum: int
    timestamp: int
    channel: str
    data: bytes


def raw_events(path, stats: ReadStats | None = None) -> Iterator[RawEvent]:
    """Every event of an LCM log file (the format lcm-logger and lcm.EventLog write).

    A truncated last record is reported in ``stats.truncated``; a damaged record in
    the middle is skipped by scanning for the next sync word (counted in
    ``stats.resyncs``). Never raises on bad content.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such log: {path}")
    stats = stats if stats is not None else ReadStats()
    with open(path, "rb") as f:
        buf = f.read()
    pos, n = 0, len(buf)
    while pos < n:
        if n - pos < _HDR.size:
            stats.truncated = True
            return
        sync, num, utime, clen, dlen = _HDR.unpack_from(buf, pos)
        if sync != SYNC or clen > MAX_CHANNEL or dlen > MAX_DATA:
            nxt = buf.find(_SYNC_BYTES, pos + 1)
            stats.resyncs += 1
            if nxt < 0:
                stats.truncated = True
                return
            pos = nxt
            continue
        end = pos + _HDR.size + clen + dlen
        if end > n:
            stats.truncated = True
            return
        body = pos + _HDR.size
        try:
            channel = buf[body:body + clen].decode("ascii")
        except UnicodeDecodeError:
            stats.resyncs += 1
            pos += 1
            continue
        stats.events += 1
        yield RawEvent(num, utime, channel, buf[body + clen:end])
        pos = end


_SYNC_BYTES = struct.pack(">I", SYNC)


def events(path, stats: ReadStats | None = None, only: set[str] | None = None,
           decode: bool = True) -> Iterator[Decoded]:
    """Events decoded by the registry type of their channel.

    ``only``: registry keys ("STATE", "SIM_GROUND_TRUTH") to keep; others are skipped
    without decoding.
    """
    stats = stats if stats is not None else ReadStats()
    keep = {channels.get(k).pattern for k in only} if only else None
    for ev in raw_events(path, stats):
        entry = channels.lookup(ev.channel)
        if entry is None:
            stats.unknown_channel += 1
            if keep is None:
                yield Decoded(ev.timestamp, ev.channel, None, None, len(ev.data))
            continue
        ch, rid = entry
        if keep is not None and ch.pattern not in keep:
            continue
        msg = None
        if decode:
            try:
                msg = ch.type.decode(ev.data)
            except Exception:
                stats.decode_errors += 1
        yield Decoded(ev.timestamp, ev.channel, rid, msg, len(ev.data))
