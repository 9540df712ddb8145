"""A receiver of small LCM datagrams on a udpm group, read in the caller's own thread.

``lcm.LCM`` on a udpm URL reads its socket in a receive thread of its own and hands each
datagram to the thread that calls ``handle()`` through a pipe: per message, two thread
wake-ups, a pipe write and read, and the selects around them. The simulated clock sends
some fifty small messages per simulated second to every process and a few acks per step
to the master; this receiver takes them straight from a socket joined to the same group
and port (one ``recvmsg`` per datagram, no thread), so the loop that selects on its
:meth:`~UdpmReceiver.fileno` is the only thread woken.

Wire format (LCM's UDP multicast protocol, a message that fits one datagram): the magic
``LC02`` (``0x4c433032``, big-endian), a 32-bit sequence number, the channel name ended
by a NUL byte, the encoded message. Fragmented messages (magic ``LC03``, larger than a
datagram) are never sent on the clock's channels; they are counted and dropped, as are
datagrams that are not LCM at all.
"""
from __future__ import annotations

import re
import select
import socket
import struct

MAGIC_SHORT = 0x4C433032
_HEAD = struct.Struct(">II")
_MAGIC_BYTES = _HEAD.pack(MAGIC_SHORT, 0)[:4]
#: largest datagram read (LCM's short messages fit one UDP datagram)
MAX_DATAGRAM = 65536


def parse_udpm(url: str) -> tuple[str, int, int] | None:
    """(group, port, receive buffer bytes or 0) of a ``udpm://GROUP:PORT?...`` URL, or None."""
    m = re.fullmatch(r"udpm://([0-9.]+):(\d+)(?:\?(.*))?", url or "")
    if not m:
        return None
    opts = dict(kv.split("=", 1) for kv in (m.group(3) or "").split("&") if "=" in kv)
    try:
        rcvbuf = int(opts.get("recv_buf_size", "0"))
    except ValueError:
        rcvbuf = 0
    return m.group(1), int(m.group(2)), rcvbuf


class UdpmReceiver:
    """Non-blocking reader of one udpm group and port (what ``lcm.LCM(url)`` receives)."""

    def __init__(self, group: str, port: int, rcvbuf: int = 0):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        try:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)   # as LCM on Linux
            if rcvbuf > 0:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
            s.bind(("", port))
            mreq = struct.pack("=4s4s", socket.inet_aton(group), socket.inet_aton("0.0.0.0"))
            s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
            s.setblocking(False)
        except OSError:
            s.close()
            raise
        self.sock = s
        self.group, self.port = group, port
        self.received = 0
        self.dropped = 0            # not LCM, fragmented, or damaged

    @classmethod
    def for_url(cls, url: str) -> "UdpmReceiver | None":
        """A receiver for a udpm URL; None for any other kind (memq://, file://)."""
        parsed = parse_udpm(url)
        return cls(*parsed) if parsed else None

    def fileno(self) -> int:
        return self.sock.fileno()

    def _waiting(self, most: int):
        """The datagrams waiting now (at most ``most``), oldest first, without blocking."""
        recv = self.sock.recv
        for _ in range(most):
            try:
                yield recv(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return

    def pending(self, most: int = 1000):
        """Every (channel, payload) waiting now, oldest first, without blocking."""
        out = []
        for data in self._waiting(most):
            msg = self._parse(data)
            if msg is not None:
                out.append(msg)
        return out

    def dispatch(self, channel: str, callback, most: int = 1000) -> None:
        """``callback(channel, payload)`` for every datagram of ``channel`` waiting now, oldest
        first, without blocking: what ``for ch, data in pending(most): if ch == channel:
        callback(ch, data)`` does, counted the same, but each datagram handed on as it is
        read, its channel compared as bytes (no list, no name decoded; the clock's path,
        once a clock message in every participant and once an ack in the master)."""
        want = channel.encode("ascii") + b"\0"
        recv = self.sock.recv
        for _ in range(most):
            try:
                data = recv(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return
            self._hand_on(data, channel, want, callback)

    def _hand_on(self, data: bytes, channel: str, want: bytes, callback) -> None:
        """One datagram of :meth:`dispatch`: counted, and handed on if it is ``channel``'s
        (``want``: its name as bytes with the NUL)."""
        if len(data) < 9 or not data.startswith(_MAGIC_BYTES):
            self.dropped += 1
        elif data.startswith(want, 8):
            self.received += 1
            callback(channel, data[8 + len(want):])
        elif data.find(b"\0", 8) < 0:
            self.dropped += 1
        else:
            self.received += 1

    def set_wait(self, timeout_s: float) -> None:
        """How a read waits: ``timeout_s`` > 0, blocking up to that long (the kernel's receive
        timeout: one ``recv`` per datagram, no ``select`` before it); 0, not at all (the
        mode :meth:`pending` and :meth:`dispatch` need; the default)."""
        if timeout_s > 0:
            self.sock.setblocking(True)
            sec = int(timeout_s)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO,
                                 struct.pack("ll", sec, int((timeout_s - sec) * 1e6)))
        else:
            self.sock.setblocking(False)

    def dispatch_one(self, channel: str, callback) -> bool:
        """One datagram, waiting as :meth:`set_wait` says, handled as :meth:`dispatch` handles
        each; False if none came (a thread that only follows a channel: one system call a
        datagram, where a ``select`` and :meth:`dispatch` take three)."""
        try:
            data = self.sock.recv(MAX_DATAGRAM)
        except (BlockingIOError, InterruptedError, TimeoutError):
            return False
        self._hand_on(data, channel, channel.encode("ascii") + b"\0", callback)
        return True

    def _parse(self, data: bytes):
        if len(data) < 9:
            self.dropped += 1
            return None
        magic, _seq = _HEAD.unpack_from(data)
        end = data.find(b"\0", 8) if magic == MAGIC_SHORT else -1
        if end < 0:
            self.dropped += 1
            return None
        self.received += 1
        return data[8:end].decode("ascii", "replace"), data[end + 1:]

    def close(self) -> None:
        self.sock.close()


class ChannelReader:
    """The messages of one channel at ``url``, handed to ``callback(channel, data)`` in the
    thread that calls :meth:`handle_pending`: from a :class:`UdpmReceiver` on a udpm URL,
    else from an LCM instance (``lc``, or one opened here: ``memq://`` has no socket)."""

    def __init__(self, url: str, channel: str, callback, lc=None):
        self.channel, self.callback = channel, callback
        self.rx = UdpmReceiver.for_url(url)
        self.lc, self._sub = None, None
        if self.rx is None:
            from mrobot_common.lcmbus import open_lcm
            self.lc = lc if lc is not None else open_lcm(url)
            self._sub = self.lc.subscribe(channel, callback)

    def fileno(self) -> int:
        return self.rx.fileno() if self.rx is not None else self.lc.fileno()

    def handle_pending(self, most: int = 1000) -> None:
        """Every message waiting now, without blocking."""
        if self.rx is None:
            for _ in range(most):
                if self.lc.handle_timeout(0) <= 0:
                    return
            return
        self.rx.dispatch(self.channel, self.callback, most)

    def wait(self, timeout_s: float) -> None:
        """Block up to ``timeout_s`` for messages, then handle what came."""
        if self.rx is None:
            self.lc.handle_timeout(max(0, int(timeout_s * 1000)))
            return
        ready, _, _ = select.select([self.rx.sock], [], [], timeout_s)
        if ready:
            self.handle_pending()

    def close(self) -> None:
        if self.rx is not None:
            self.rx.close()
        elif self._sub is not None:
            try:
                self.lc.unsubscribe(self._sub)
            except Exception:                       # an instance already torn down
                pass
