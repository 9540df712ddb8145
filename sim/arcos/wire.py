"""The firmware side of the ARCOS wire format, written from the protocol facts.

This module is the simulator's own: it shares no code with the host driver
(``onboard.drivers``), so a mistake in one is caught by the other in the
integration tests and by the byte vectors of ``tests/arcos``. Facts used
(protocol notes §2, AMRISim ``EmulatePioneer``, ARIA ``ArRobotPacket``):

* packet = ``0xFA 0xFB COUNT payload CK_HI CK_LO``, ``COUNT = len(payload) + 2``;
* checksum over the payload: byte pairs added as ``hi << 8 | lo`` modulo 2^16,
  a lone last byte XORed in; sent high byte first;
* client-command argument: type byte 0x3B (positive int, LE 16-bit value),
  0x1B (negative int, LE 16-bit magnitude), 0x2B (string: length byte, data).
"""
from __future__ import annotations

HDR0, HDR1 = 0xFA, 0xFB
POSINT, NEGINT, STRING = 0x3B, 0x1B, 0x2B
MAX_OUT_COUNT = 200        # design limit for what we send (ARIA, AMRISim)


class WireError(ValueError):
    """A command payload the firmware cannot interpret."""


def checksum(payload) -> int:
    total = 0
    n = len(payload)
    i = 0
    while i + 1 < n:
        total = (total + ((payload[i] << 8) | payload[i + 1])) & 0xFFFF
        i += 2
    if i < n:
        total ^= payload[i]
    return total


def frame(payload: bytes) -> bytes:
    """A complete packet around ``payload`` (type byte first)."""
    count = len(payload) + 2
    if not payload or count > MAX_OUT_COUNT:
        raise WireError(f"payload of {len(payload)} bytes cannot be sent")
    ck = checksum(payload)
    return bytes((HDR0, HDR1, count)) + bytes(payload) + bytes((ck >> 8, ck & 0xFF))


def s16(value: int) -> int:
    """``value`` folded into a signed 16-bit integer."""
    v = int(value) & 0xFFFF
    return v - 0x10000 if v & 0x8000 else v


def int_arg(payload: bytes):
    """The integer argument of a command payload, or None if it has none / not an int.

    A NEGINT magnitude is negated and the result folded to 16 bits, so VEL2
    (-1, 0) sent by ARIA as ``1B 00 01`` gives 0xFF00 = -256, whose bytes are
    (-1, 0) again. Raises :class:`WireError` for a truncated integer.
    """
    if len(payload) < 2:
        return None
    kind = payload[1]
    if kind not in (POSINT, NEGINT):
        return None
    if len(payload) < 4:
        raise WireError(f"command {payload[0]}: integer argument cut short")
    mag = payload[2] + 256 * payload[3]
    return s16(-mag if kind == NEGINT else mag)


def check_args(payload: bytes) -> None:
    """Raise :class:`WireError` if the argument after the command byte is malformed
    (truncated int, string longer than the packet). Unknown type bytes pass."""
    if len(payload) < 2:
        return
    kind = payload[1]
    if kind in (POSINT, NEGINT) and len(payload) < 4:
        raise WireError(f"command {payload[0]}: integer argument cut short")
    if kind == STRING and (len(payload) < 3 or payload[2] > len(payload) - 3):
        raise WireError(f"command {payload[0]}: string argument cut short")


def arg_kind(payload: bytes):
    return payload[1] if len(payload) >= 2 else None


def two_bytes(value: int) -> tuple[int, int]:
    """(high, low) signed bytes of a 16-bit argument (VEL2: left, right)."""
    v = int(value) & 0xFFFF
    hi, lo = v >> 8, v & 0xFF
    return (hi - 256 if hi >= 128 else hi), (lo - 256 if lo >= 128 else lo)


class Scanner:
    """Byte stream -> verified payloads, resynchronising on the 0xFA 0xFB header.

    A bad COUNT or checksum discards only the first header byte, so a packet
    hidden in damaged bytes is still found. Counters: ``packets_ok``,
    ``bad_checksum``, ``bad_length``, ``bytes_skipped``, ``bytes_fed``.
    """

    def __init__(self):
        self.buf = bytearray()
        self.packets_ok = 0
        self.bad_checksum = 0
        self.bad_length = 0
        self.bytes_skipped = 0
        self.bytes_fed = 0

    def feed(self, data) -> list[bytes]:
        self.bytes_fed += len(data)
        self.buf.extend(data)
        out = []
        buf = self.buf
        while True:
            start = buf.find(b"\xfa\xfb")
            if start < 0:
                keep = 1 if buf[-1:] == b"\xfa" else 0
                self.bytes_skipped += len(buf) - keep
                del buf[:len(buf) - keep]
                break
            if start:
                self.bytes_skipped += start
                del buf[:start]
            if len(buf) < 3:
                break
            count = buf[2]
            if count < 3:
                self.bad_length += 1
                self.bytes_skipped += 1
                del buf[:1]
                continue
            if len(buf) < 3 + count:
                break
            payload = bytes(buf[3:1 + count])
            ck = (buf[1 + count] << 8) | buf[2 + count]
            if checksum(payload) != ck:
                self.bad_checksum += 1
                self.bytes_skipped += 1
                del buf[:1]
                continue
            del buf[:3 + count]
            self.packets_ok += 1
            out.append(payload)
        return out
