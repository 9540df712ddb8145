"""A receiver's replay state on disk, written before every accepted command acts.

The file holds two slots (at 0 and at ``SLOT`` bytes); each write goes to the slot not
holding the newest copy, as one ``pwrite`` of ``JSON\\nSHA\\n`` with a generation
number inside. A receiver killed (kill -9) in the middle of a write leaves the other
slot intact, and the loader takes the newest slot whose checksum matches. A write
reaches the page cache, which outlives the process: no fsync is needed against a kill,
only against a power cut -- :meth:`StateFile.sync` does that at most once a second.
Measured in ``bench/bench_auth.py``: a write-and-rename of the file per command costs
milliseconds on ext4 (the rename forces the data out), one ``pwrite`` microseconds.

A file of the older format (one JSON document, written once a second) is still read.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

SLOT = 1 << 15          # 32 KiB per slot: 64 senders of 64-character ids fit many times


class StateFile:
    def __init__(self, path):
        self.path = Path(path)
        self._fd: int | None = None
        self._gen = 0
        self._slot = 1          # the slot holding the newest copy

    def load(self) -> dict | None:
        """The newest intact copy, or None (no file). Raises ValueError if unreadable."""
        try:
            raw = self.path.read_bytes()
        except FileNotFoundError:
            return None
        best = None
        for slot in (0, 1):
            data = _parse_slot(raw[slot * SLOT:(slot + 1) * SLOT])
            if data is not None and (best is None or data["gen"] > best[1]["gen"]):
                best = (slot, data)
        if best is None:
            data = json.loads(raw.decode())             # the older, single-document format
            if not isinstance(data, dict):
                raise ValueError("not a JSON object")
            return data
        self._slot, data = best
        self._gen = int(data["gen"])
        return data

    def write(self, data: dict) -> None:
        """Write ``data`` into the other slot (one pwrite; raises OSError)."""
        if self._fd is None:
            self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o600)
        self._gen += 1
        body = json.dumps({**data, "gen": self._gen}, separators=(",", ":"))
        blob = (body + "\n" + hashlib.sha256(body.encode()).hexdigest()[:16] + "\n").encode()
        if len(blob) > SLOT:
            raise OSError(f"replay state of {len(blob)} bytes exceeds its slot ({SLOT})")
        slot = 1 - self._slot
        os.pwrite(self._fd, blob, slot * SLOT)
        self._slot = slot

    def sync(self) -> None:
        if self._fd is not None:
            os.fsync(self._fd)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def _parse_slot(chunk: bytes) -> dict | None:
    lines = chunk.split(b"\n", 2)
    if len(lines) < 3:
        return None
    body, digest = lines[0], lines[1]
    if hashlib.sha256(body).hexdigest()[:16].encode() != digest:
        return None
    try:
        data = json.loads(body.decode())
    except ValueError:
        return None
    return data if isinstance(data, dict) and isinstance(data.get("gen"), int) else None
