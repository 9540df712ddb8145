"""Every command the console sends goes through :meth:`CommandPublisher.publish`.

It hands the command to an :class:`mrobot_common.auth.Signer`, which stamps ``seq`` and
``utime`` and fills the ``auth_t`` block (sender, a per-sender counter that keeps
increasing across restarts, key id, HMAC-SHA256 over the message as sent). Without a
signer the commands go out unsigned (``key_id`` 0, MAC all zero): receivers then
reject them unless they run ``--insecure`` (docs/safety.md).
"""
from __future__ import annotations

from collections import Counter

from mrobot_common import auth, channels

SENDER = "console@base"
#: the stop the console repeats to every robot while stop-all is engaged
STOP_MODE_NAME = "estop"


class CommandPublisher:
    def __init__(self, bus, clock, sender: str = SENDER, signer: auth.Signer | None = None):
        import lcmtypes
        self._lt = lcmtypes
        self.bus = bus
        self.clock = clock
        self.signer = signer or auth.Signer(sender, None, wall=clock.time, mono=clock.monotonic)
        self.sender = self.signer.sender_id
        self.sent: Counter = Counter()

    def publish(self, channel: str, msg) -> None:
        """Stamp, sign and publish one command message."""
        if msg.utime == 0:
            msg.utime = self.clock.utime()
        self.signer.publish(self.bus, channel, msg)
        self.sent[channel] += 1

    def stop_robot(self, robot_id: int, estop: bool = True) -> None:
        """A stop (``MODE_ESTOP``, or ``MODE_STOP`` = decelerate) to one robot."""
        mc = self._lt.motion_cmd_t()
        mc.robot_id = robot_id
        mc.mode = mc.MODE_ESTOP if estop else mc.MODE_STOP
        self.publish(channels.channel("MOTION_CMD", robot_id), mc)
