"""Streaming reader of LCM logs (the format lcm-logger and ``lcm.EventLog`` write).

A log is a sequence of records: sync word ``0xEDA1DA01``, event number (int64), timestamp
(int64, microseconds: the recorder's receive time), channel length (int32), data length
(int32), channel, data; all big-endian.  The reader

- streams the file in chunks (memory stays at a few MiB on a multi-GB log, plus the
  largest single record);
- skips a damaged record by scanning for the next sync word that starts a plausible
  record, counting the resyncs, the bytes skipped and the records lost (gaps in the
  event numbers across the damage);
- stops at a truncated last record (a recorder killed mid-write) and says so;
- refuses a file that holds no LCM record at all (:class:`LogError`), instead of reporting
  it as an empty, truncated log;
- seeks by time (:func:`offset_at`: a bisection over the file, a few dozen reads whatever
  the size), so ``--start`` on a long log does not read what comes before.

:func:`events` decodes each record with the registry type of its channel
(``mrobot_common.channels``; :mod:`host.replay.fastdecode` gives instances of the generated
classes, faster), so new channels and types need no code here.
"""
from __future__ import annotations

import os
import re
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, NamedTuple

from mrobot_common import channels
from host.replay import fastdecode

SYNC = 0xEDA1DA01
_SYNC_BYTES = struct.pack(">I", SYNC)
_HDR = struct.Struct(">IqqII")      # sync, event number, timestamp, channel length, data length
HEADER = _HDR.size
MAX_CHANNEL = 256
MAX_DATA = 64 << 20                 # bounds memory on a damaged length field
CHUNK = 1 << 20
#: a file whose first record is damaged must show a valid one within this many bytes
PROBE_BYTES = 4 << 20
_CHANNEL_RE = re.compile(rb"^[\x21-\x7e]+$")


class LogError(ValueError):
    """The file cannot be read as an LCM log (not one, or unreadable). Exit code 1."""


class RawEvent(NamedTuple):
    eventnum: int
    timestamp: int      # [us] receive time written by the recorder
    channel: str
    data: bytes
    offset: int         # byte offset of the record in the file


class Decoded(NamedTuple):
    utime: int          # log timestamp (receive time) [us]
    channel: str
    robot_id: int | None
    msg: object         # decoded message, or None if undecodable/unknown
    size: int
    data: bytes = b""   # the record's bytes as logged


@dataclass
class ReadStats:
    events: int = 0
    unknown_channel: int = 0
    decode_errors: int = 0
    resyncs: int = 0            # times the framing was lost and found again
    bytes_skipped: int = 0      # damaged bytes skipped while resynchronising
    records_lost: int = 0       # event-number gap across damaged regions
    truncated: bool = False     # the last record is incomplete
    truncated_bytes: int = 0
    file_bytes: int = 0
    position: int = 0           # byte offset reached, updated once per chunk (progress)
    decode_errors_by_channel: dict = field(default_factory=dict)

    @property
    def damaged(self) -> bool:
        return bool(self.resyncs or self.truncated)


def open_log(path):
    """Open a log for reading; raises FileNotFoundError / LogError with the path."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no such log: {path}")
    if path.is_dir():
        raise LogError(f"{path} is a folder, not an LCM log")
    try:
        return open(path, "rb")
    except OSError as e:
        raise LogError(f"cannot read {path}: {e.strerror or e}") from None


def _plausible(buf: bytes, pos: int) -> tuple | None:
    """(event number, timestamp, channel length, data length) of a header at ``pos``."""
    sync, num, ts, clen, dlen = _HDR.unpack_from(buf, pos)
    if sync != SYNC or not 0 < clen <= MAX_CHANNEL or dlen > MAX_DATA or num < 0:
        return None
    return num, ts, clen, dlen


class _Scanner:
    """Chunked buffer over an open file: ``buf[pos:]`` is the unread part."""

    def __init__(self, f, start: int, chunk: int):
        self.f, self.chunk = f, chunk
        f.seek(start)
        self.base, self.buf, self.pos, self.eof = start, b"", 0, False

    def avail(self) -> int:
        return len(self.buf) - self.pos

    @property
    def offset(self) -> int:
        return self.base + self.pos

    def _compact(self):
        if self.pos:
            self.base += self.pos
            self.buf = self.buf[self.pos:]
            self.pos = 0

    def more(self) -> bool:
        """Read one more chunk; False at the end of the file."""
        self._compact()
        data = self.f.read(self.chunk)
        if not data:
            self.eof = True
            return False
        self.buf += data
        return True

    def fill(self, need: int) -> bool:
        """Make at least ``need`` bytes available; False if the file ends first."""
        if len(self.buf) - self.pos >= need:
            return True
        self._compact()
        while len(self.buf) < need:
            data = self.f.read(max(self.chunk, need - len(self.buf)))
            if not data:
                self.eof = True
                return False
            self.buf += data
        return True

    def record_here(self):
        """(header fields, complete) of a plausible record at ``pos``, else None.

        A record is complete when all its bytes are there and the next record's sync
        word (or the end of the file) follows it: a damaged length field fails that."""
        if not self.fill(HEADER):
            rest = self.buf[self.pos:self.pos + 4]
            return (None, False) if _SYNC_BYTES.startswith(rest) else None
        hdr = _plausible(self.buf, self.pos)
        if hdr is None:
            return None
        clen = hdr[2]
        if not self.fill(HEADER + clen):
            return hdr, False
        if not _CHANNEL_RE.match(self.buf[self.pos + HEADER:self.pos + HEADER + clen]):
            return None
        need = HEADER + clen + hdr[3]
        if not self.fill(need):
            return hdr, False
        if self.fill(need + 4) and not self.buf.startswith(_SYNC_BYTES, self.pos + need):
            # no sync word after it: either the next record is damaged, or this one's
            # length is, and then a record starts inside what it claims
            i = self.buf.find(_SYNC_BYTES, self.pos + HEADER, self.pos + need)
            while i >= 0:
                if i + HEADER <= len(self.buf) and _plausible(self.buf, i) is not None:
                    return None
                i = self.buf.find(_SYNC_BYTES, i + 1, self.pos + need)
        return hdr, True

    def resync(self) -> bool:
        """Advance past the current position to the next plausible record (False: none)."""
        self.pos += 1
        while True:
            i = self.buf.find(_SYNC_BYTES, self.pos)
            if i < 0:
                self.pos = max(self.pos, len(self.buf) - 3)   # a sync word may straddle
                if not self.more():
                    self.pos = len(self.buf)
                    return False
                continue
            self.pos = i
            if self.record_here() is not None:
                return True
            self.pos += 1


def _records(path, stats: ReadStats, start_offset: int = 0, chunk: int = CHUNK):
    """(event number, timestamp, channel, data, offset) of every record, in file order."""
    unpack, sync_b, hdr_n = _HDR.unpack_from, _SYNC_BYTES, HEADER
    with open_log(path) as f:
        size = os.fstat(f.fileno()).st_size
        stats.file_bytes = size
        if start_offset == 0 and size:
            _first_record_or_fail(path, f, size)
        sc = _Scanner(f, start_offset, chunk)
        names: dict[bytes, str] = {}
        last_num = None
        lost_at = None                  # event number before the damage
        while True:
            # fast path: whole records inside the buffer, each followed by a sync word
            buf, pos, n = sc.buf, sc.pos, len(sc.buf)
            while pos + hdr_n <= n:
                sync, num, ts, clen, dlen = unpack(buf, pos)
                body = pos + hdr_n
                end = body + clen + dlen
                if sync != SYNC or end + 4 > n or not buf.startswith(sync_b, end) \
                        or not 0 < clen <= MAX_CHANNEL or dlen > MAX_DATA or num < 0:
                    break
                cb = buf[body:body + clen]
                name = names.get(cb)
                if name is None:
                    if not _CHANNEL_RE.match(cb):
                        break
                    name = names[cb] = cb.decode("ascii")
                if lost_at is not None:
                    if num > lost_at + 1:
                        stats.records_lost += num - lost_at - 1
                    lost_at = None
                last_num = num
                stats.events += 1
                yield num, ts, name, buf[body + clen:end], sc.base + pos
                pos = end
            sc.pos = pos
            stats.position = sc.offset          # progress, once per chunk
            # slow path: chunk boundary, the last record, damage
            if not sc.fill(1):
                return
            rec = sc.record_here()
            if rec is not None and not rec[1]:
                # incomplete: the end of a killed recording, unless its length field is
                # damaged and complete records follow
                here = sc.offset
                if sc.resync() and sc.record_here()[1]:
                    lost_at = last_num if lost_at is None else lost_at
                    stats.resyncs += 1
                    stats.bytes_skipped += sc.offset - here
                    continue
                stats.truncated, stats.truncated_bytes = True, size - here
                return
            if rec is None:
                here = sc.offset
                lost_at = last_num if lost_at is None else lost_at
                stats.resyncs += 1
                found = sc.resync()
                stats.bytes_skipped += sc.offset - here
                if not found:
                    return
                continue
            (num, ts, clen, dlen), _ = rec
            if lost_at is not None and num > lost_at + 1:
                stats.records_lost += num - lost_at - 1
            lost_at = None
            last_num = num
            pos, buf = sc.pos, sc.buf
            stats.events += 1
            yield (num, ts, buf[pos + HEADER:pos + HEADER + clen].decode("ascii"),
                   buf[pos + HEADER + clen:pos + HEADER + clen + dlen], sc.offset)
            sc.pos = pos + HEADER + clen + dlen


def raw_events(path, stats: ReadStats | None = None, start_offset: int = 0,
               chunk: int = CHUNK) -> Iterator[RawEvent]:
    """Every record of an LCM log, in file order (see the module doc for damage)."""
    stats = stats if stats is not None else ReadStats()
    for rec in _records(path, stats, start_offset, chunk):
        yield RawEvent(*rec)


def _first_record_or_fail(path, f, size: int):
    """A log must show a plausible record near its start; else it is not a log."""
    f.seek(0)
    head = f.read(min(size, PROBE_BYTES))
    f.seek(0)
    if head[:4] == _SYNC_BYTES:
        return
    i = head.find(_SYNC_BYTES)
    while 0 <= i <= len(head) - HEADER:
        hdr = _plausible(head, i)
        if hdr is not None:
            cb = head[i + HEADER:i + HEADER + hdr[2]]
            if len(cb) == hdr[2] and _CHANNEL_RE.match(cb):
                return
        i = head.find(_SYNC_BYTES, i + 1)
    raise LogError(f"{path} is not an LCM log: no LCM record in its first "
                   f"{len(head)} bytes")


# ---------------------------------------------------------------------- seeking
def record_at_or_after(path, offset: int, limit: int = PROBE_BYTES) -> RawEvent | None:
    """The first plausible record starting at or after byte ``offset`` (None if none)."""
    with open_log(path) as f:
        f.seek(offset)
        head = f.read(limit)
    i = head.find(_SYNC_BYTES)
    while 0 <= i <= len(head) - HEADER:
        hdr = _plausible(head, i)
        if hdr is not None:
            num, ts, clen, dlen = hdr
            cb = head[i + HEADER:i + HEADER + clen]
            if len(cb) == clen and _CHANNEL_RE.match(cb):
                return RawEvent(num, ts, cb.decode("ascii"), b"", offset + i)
        i = head.find(_SYNC_BYTES, i + 1)
    return None


def offset_at(path, utime: int) -> int:
    """Byte offset of a record at or shortly before the first one with timestamp >= utime.

    Bisection over the file (records are in receive order); read from the offset and
    drop records older than ``utime``."""
    size = os.path.getsize(path)
    lo, hi = 0, size
    while hi - lo > CHUNK:
        mid = (lo + hi) // 2
        r = record_at_or_after(path, mid, CHUNK)
        if r is None or r.timestamp >= utime:
            hi = mid
        else:
            lo = r.offset
    first = record_at_or_after(path, lo)
    return first.offset if first is not None else lo


def first_timestamp(path) -> int | None:
    r = record_at_or_after(path, 0)
    return None if r is None else r.timestamp


# ---------------------------------------------------------------------- decoding
def _channel_table(only_patterns, regex):
    cache: dict[str, tuple] = {}

    def entry(name: str):
        hit = channels.lookup(name)
        keep = regex is None or regex.search(name) is not None
        if hit is None:
            e = (None, None, keep and only_patterns is None)
        else:
            ch, rid = hit
            keep = keep and (only_patterns is None or ch.pattern in only_patterns)
            e = (fastdecode.decoder(ch.type), rid, keep)
        cache[name] = e
        return e
    return cache, entry


def events(path, stats: ReadStats | None = None, only: set[str] | None = None,
           decode: bool = True, channel_regex: str | None = None,
           start_us: int | None = None, end_us: int | None = None) -> Iterator[Decoded]:
    """Records decoded by the registry type of their channel.

    ``only``: registry keys ("STATE", "SIM_GROUND_TRUTH") to keep; ``channel_regex``: keep
    channels it matches (``re.search``); ``start_us``/``end_us``: keep records with
    ``start_us <= timestamp < end_us`` (the reader seeks to ``start_us``; records are in
    receive order, so reading stops at the first one at or after ``end_us``). Unknown
    channels are yielded with ``msg=None`` unless ``only`` is given; undecodable messages
    too, counted in ``stats.decode_errors`` (per channel in ``decode_errors_by_channel``).
    """
    stats = stats if stats is not None else ReadStats()
    keep_patterns = {channels.get(k).pattern for k in only} if only else None
    rx = re.compile(channel_regex) if channel_regex else None
    cache, entry = _channel_table(keep_patterns, rx)
    start_off = offset_at(path, start_us) if start_us is not None else 0
    lo = -(1 << 63) if start_us is None else start_us
    hi = (1 << 63) - 1 if end_us is None else end_us
    bad = stats.decode_errors_by_channel
    make = tuple.__new__            # Decoded without namedtuple's Python-level __new__
    for _, ts, name, data, off in _records(path, stats, start_off):
        if ts < lo:
            continue
        if ts >= hi:
            break
        e = cache.get(name) or entry(name)
        dec = e[0]
        if dec is None:
            stats.unknown_channel += 1
            if e[2]:
                yield make(Decoded, (ts, name, None, None, len(data), data))
            continue
        if not e[2]:
            continue
        msg = None
        if decode:
            try:
                msg = dec(data)
            except Exception:
                stats.decode_errors += 1
                bad[name] = bad.get(name, 0) + 1
        yield make(Decoded, (ts, name, e[1], msg, len(data), data))
