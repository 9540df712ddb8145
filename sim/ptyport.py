"""A pty the simulators serve a device on: the client opens the slave path.

Both ends stay open (the slave in raw mode without echo), so a client opening and
closing the device never sees EIO; writes never block (bytes a full buffer does not
take are dropped and counted, as on a serial line). With ``link_name`` a symlink to
the slave is made (and removed on close), so a fixed path can be configured.

:class:`LinePort` is a device on such a pty that takes terminated command lines
(the RMMT interface box, the SLCAN adapter).
"""
from __future__ import annotations

import errno
import fcntl
import os
import struct
import termios
import tty


class PtyPort:
    def __init__(self, link_name: str | None = None, read_size: int = 65536):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        attrs = termios.tcgetattr(self.slave)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(self.slave, termios.TCSANOW, attrs)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.link_name = link_name
        self.read_size = read_size
        self.dropped = 0
        if link_name:
            try:
                if os.path.islink(link_name) or os.path.exists(link_name):
                    os.unlink(link_name)
                os.symlink(self.path, link_name)
            except OSError as e:
                raise OSError(f"cannot create pty symlink {link_name}: {e}") from None

    def fileno(self) -> int:
        return self.master

    def read(self) -> bytes:
        """What the client wrote (at most ``read_size`` bytes); b"" when nothing is there."""
        try:
            return os.read(self.master, self.read_size)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as e:
            if e.errno == errno.EIO:
                return b""
            raise

    def write(self, data: bytes) -> int:
        """Write without blocking; returns the bytes dropped (also added to ``dropped``)."""
        try:
            n = os.write(self.master, data)
        except OSError:                 # BlockingIOError, InterruptedError, a gone client
            n = 0
        self.dropped += len(data) - n
        return len(data) - n

    def pending_unread(self) -> int:
        """Bytes written to the client that it has not read yet."""
        buf = fcntl.ioctl(self.slave, termios.FIONREAD, struct.pack("i", 0))
        return struct.unpack("i", buf)[0]

    def flush_input(self):
        """Discard what the client has not read yet (a fresh session)."""
        termios.tcflush(self.slave, termios.TCIFLUSH)

    def flush_stale(self, limit: int) -> int:
        """Discard the client's unread bytes when more than ``limit`` are pending;
        returns how many were discarded."""
        n = self.pending_unread()
        if n > limit:
            self.flush_input()
            return n
        return 0

    def close(self):
        if self.link_name and os.path.islink(self.link_name):
            try:
                os.unlink(self.link_name)
            except OSError:
                pass
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


class LinePort:
    """A device on a :class:`PtyPort` that takes ``terminator``-ended lines.

    Subclasses answer each line in :meth:`on_line`; an unterminated tail longer than
    ``max_line`` bytes is discarded and reported to :meth:`on_overlong`; after each
    read that brought bytes :meth:`after_input` runs.
    """

    terminator = b"\n"

    def __init__(self, link_name: str | None = None, max_line: int = 4096):
        self.port = PtyPort(link_name)
        self.max_line = max_line
        self._buf = b""

    @property
    def path(self) -> str:
        return self.port.path

    def fileno(self) -> int:
        return self.port.fileno()

    def on_readable(self, now: float):
        data = self.port.read()
        if not data:
            return
        self._buf += data
        while self.terminator in self._buf:
            line, self._buf = self._buf.split(self.terminator, 1)
            self.on_line(line, now)
        if len(self._buf) > self.max_line:
            self._buf = b""
            self.on_overlong()
        self.after_input(now)

    def on_line(self, line: bytes, now: float):
        raise NotImplementedError

    def on_overlong(self):
        pass

    def after_input(self, now: float):
        pass

    def close(self):
        self.port.close()
