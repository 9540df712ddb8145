"""Byte transports of the simulator: one pty and one TCP port per robot.

* **pty**: the simulator keeps both ends open (the slave in raw mode, so a
  client opening and closing the device never produces EIO or echo). Bytes
  nobody reads pile up in the slave's input queue like on a real port; when
  more than ``STALE_LIMIT`` bytes are pending the queue is flushed, so a new
  client sees at most about two seconds of old SIPs.
* **TCP**: MobileSim-style listener on 127.0.0.1, one client at a time; a new
  connection is a new session (the firmware restarts at SYNC0); a second
  simultaneous connection is refused (closed at once).

:class:`RobotLink` joins them to one firmware: input bytes -> fault filter ->
:class:`~sim.arcos.wire.Scanner` -> firmware; firmware output -> fault filter -> the TCP
client if one is connected, else the pty. Writes never block: bytes a full
buffer does not take are dropped and counted, as a serial line would lose them.
"""
from __future__ import annotations

import logging
import socket

from sim.arcos.wire import Scanner
from sim.ptyport import PtyPort

log = logging.getLogger(__name__)

STALE_LIMIT = 2048
READ_SIZE = 4096        # bytes per pty read (the fault filter delays each chunk read)


class TcpPort:
    def __init__(self, host: str, port: int):
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.listener.bind((host, port))
        except OSError as e:
            self.listener.close()
            raise OSError(f"cannot listen on {host}:{port}: {e}") from None
        self.listener.listen(2)
        self.listener.setblocking(False)
        self.host, self.port = self.listener.getsockname()[:2]
        self.conn: socket.socket | None = None
        self.refused = 0

    def accept(self):
        """Accept a pending connection; returns the new socket or None if refused."""
        try:
            conn, addr = self.listener.accept()
        except (BlockingIOError, InterruptedError):
            return None
        if self.conn is not None:
            self.refused += 1
            log.warning("port %d: refusing second client %s", self.port, addr)
            conn.close()
            return None
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.conn = conn
        return conn

    def read(self):
        """Bytes from the client; None when it has gone away."""
        try:
            data = self.conn.recv(4096)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:
            return None
        return data if data else None

    def write(self, data: bytes) -> int:
        try:
            n = self.conn.send(data)
        except (BlockingIOError, InterruptedError):
            return len(data)
        except OSError:
            return len(data)
        return len(data) - n

    def drop_client(self):
        if self.conn is not None:
            try:
                self.conn.close()
            except OSError:
                pass
            self.conn = None

    def close(self):
        self.drop_client()
        self.listener.close()


class RobotLink:
    """The host link of one robot: transports, fault filter, packet reader."""

    def __init__(self, firmware, faults, pty: PtyPort | None, tcp: TcpPort | None):
        self.fw = firmware
        self.faults = faults
        self.pty = pty
        self.tcp = tcp
        self.pty_reader = Scanner()
        self.tcp_reader = Scanner()
        self.bytes_out = 0
        self.bytes_overflow = 0
        self.stale_flushed = 0

    # -- output --------------------------------------------------------------
    def send(self, packet: bytes, now: float):
        data = self.faults.outbound(packet, now) if self.faults.active else packet
        if data:
            self._write(data)

    def flush_due(self, now: float):
        data = self.faults.due(now)
        if data:
            self._write(data)
        for reader, chunk in self.faults.due_in(now):
            self._feed(reader, chunk, now)

    def _write(self, data: bytes):
        self.bytes_out += len(data)
        if self.tcp is not None and self.tcp.conn is not None:
            self.bytes_overflow += self.tcp.write(data)
        elif self.pty is not None:
            self.bytes_overflow += self.pty.write(data)

    # -- input -----------------------------------------------------------------
    def _deliver(self, reader: Scanner, data: bytes, now: float):
        if not self.faults.active:
            self._feed(reader, data, now)
            return
        for rd, chunk in self.faults.inbound(data, now, tag=reader):
            self._feed(rd, chunk, now)

    def _feed(self, reader: Scanner, data: bytes, now: float):
        if reader is self.tcp_reader or reader is self.pty_reader:   # not a stale session
            for payload in reader.feed(data):
                self.fw.handle(payload, now)

    def on_pty_readable(self, now: float):
        data = self.pty.read()
        if data:
            self._deliver(self.pty_reader, data, now)

    def on_tcp_accept(self, now: float) -> bool:
        conn = self.tcp.accept()
        if conn is None:
            return False
        self.tcp_reader = Scanner()
        self.fw.reset_session("new TCP connection")
        log.info("robot %d: TCP client connected on port %d", self.fw.i, self.tcp.port)
        return True

    def on_tcp_readable(self, now: float) -> bool:
        """Returns False when the client has gone (caller unregisters the fd)."""
        data = self.tcp.read()
        if data is None:
            self.tcp.drop_client()
            self.fw.reset_session("TCP client disconnected")
            return False
        if data:
            self._deliver(self.tcp_reader, data, now)
        return True

    def close(self):
        if self.pty is not None:
            self.pty.close()
        if self.tcp is not None:
            self.tcp.close()
