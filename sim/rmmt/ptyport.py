"""A pty the simulator serves a device on: the client opens the slave path.

Both ends stay open (the slave in raw mode without echo), so a client opening and
closing the device never sees EIO; writes never block (bytes a full buffer does not
take are dropped and counted, as on a serial line). With ``link_name`` a symlink to
the slave is made (and removed on close), so a fixed path can be configured.
"""
from __future__ import annotations

import errno
import os
import termios
import tty


class PtyPort:
    def __init__(self, link_name: str | None = None):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        attrs = termios.tcgetattr(self.slave)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(self.slave, termios.TCSANOW, attrs)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.link_name = link_name
        self.dropped = 0
        if link_name:
            if os.path.islink(link_name) or os.path.exists(link_name):
                os.unlink(link_name)
            os.symlink(self.path, link_name)

    def fileno(self) -> int:
        return self.master

    def read(self) -> bytes:
        try:
            return os.read(self.master, 65536)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as e:
            if e.errno == errno.EIO:
                return b""
            raise

    def write(self, data: bytes) -> int:
        try:
            n = os.write(self.master, data)
        except (BlockingIOError, InterruptedError, OSError):
            n = 0
        self.dropped += len(data) - n
        return len(data) - n

    def flush_input(self):
        """Discard what the client has not read yet (a fresh session)."""
        termios.tcflush(self.slave, termios.TCIFLUSH)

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
