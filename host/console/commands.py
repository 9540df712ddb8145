"""Every command the console sends goes through :meth:`CommandPublisher.publish`.

It fills the ``auth_t`` block of the command (sender, a per-sender counter that
keeps increasing across restarts, key and MAC), so signing is one change here:
pass a ``signer`` (a callable that sets ``auth.key_id`` and ``auth.mac`` on the
message, e.g. the HMAC signer of ``mrobot_common.auth`` when it exists). Without
one, commands go out unsigned (``key_id`` 0, MAC all zero), as every other
sender's do today.
"""
from __future__ import annotations

from collections import Counter
from typing import Callable

from mrobot_common import channels

SENDER = "console@base"
#: the stop the console repeats to every robot while stop-all is engaged
STOP_MODE_NAME = "estop"


class CommandPublisher:
    def __init__(self, bus, clock, sender: str = SENDER,
                 signer: Callable[[object], None] | None = None):
        import lcmtypes
        self._lt = lcmtypes
        self.bus = bus
        self.clock = clock
        self.sender = sender
        self.signer = signer
        self._counter = 0
        self.sent: Counter = Counter()

    def _next_counter(self) -> int:
        # the wall clock in microseconds, strictly increasing: a restarted
        # console never reuses a counter a receiver has already seen
        self._counter = max(self._counter + 1, self.clock.utime())
        return self._counter

    def publish(self, channel: str, msg) -> None:
        """Stamp, authenticate and publish one command message."""
        if msg.utime == 0:
            msg.utime = self.clock.utime()
        a = msg.auth
        a.sender_id = self.sender
        a.counter = self._next_counter()
        if self.signer is not None:
            self.signer(msg)
        else:
            a.key_id = 0
            a.mac = bytes(32)
        self.bus.publish(channel, msg)
        self.sent[channel] += 1

    def stop_robot(self, robot_id: int, estop: bool = True) -> None:
        """A stop (``MODE_ESTOP``, or ``MODE_STOP`` = decelerate) to one robot."""
        mc = self._lt.motion_cmd_t()
        mc.robot_id = robot_id
        mc.mode = mc.MODE_ESTOP if estop else mc.MODE_STOP
        self.publish(channels.channel("MOTION_CMD", robot_id), mc)
