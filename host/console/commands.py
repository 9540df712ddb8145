"""Every command the console sends goes through :meth:`CommandPublisher.publish`.

It hands the command to an :class:`mrobot_common.auth.Signer`, which stamps ``seq`` and
``utime`` and fills the ``auth_t`` block (sender, a per-sender counter that keeps
increasing across restarts, key id, HMAC-SHA256 over the message as sent). Without a
signer the commands go out unsigned (``key_id`` 0, MAC all zero): receivers then
reject them unless they run ``--insecure`` (docs/safety.md).

``rmmt_cmd_t`` numbers itself (its ``seq`` is the command's sequence number, which the
acquisition daemon's acceptance uses): :meth:`CommandPublisher.scanner` publishes it
with ``stamp_seq=False``, so the seq is left as given and the MAC covers it as sent.
:meth:`CommandPublisher.next_seq` gives a fresh command seq from the signer's counter
(increasing across restarts).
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

    @property
    def signed(self) -> bool:
        """Whether commands go out signed (False: ``--insecure`` without a key)."""
        return not self.signer.insecure

    def publish(self, channel: str, msg, stamp_seq: bool = True) -> None:
        """Stamp, sign and publish one command message (``stamp_seq`` False: the message's
        own ``seq`` is kept)."""
        if msg.utime == 0:
            msg.utime = self.clock.utime()
        if stamp_seq:
            self.signer.publish(self.bus, channel, msg)
        else:
            self.signer.sign(msg)
            self.bus.publish(channel, msg, stamp=False)
        self.sent[channel] += 1

    def next_seq(self) -> int:
        """A fresh command sequence number (``rmmt_cmd_t.seq``): from the signer's
        increasing counter, so a restarted sender never reuses one."""
        return self.signer.next_counter()

    def scanner(self, robot_id: int, command: int, seq: int, **fields):
        """One ``rmmt_cmd_t`` to the robot's acquisition daemon (``R<id>_RMMT_CMD``).
        Re-sending a command is calling this again with the same ``seq`` (the daemon
        ignores a duplicate; utime and the auth counter are fresh)."""
        m = self._lt.rmmt_cmd_t()
        m.robot_id = robot_id
        m.command = command
        m.seq = seq
        for k, v in fields.items():
            setattr(m, k, v)
        self.publish(channels.channel("RMMT_CMD", robot_id), m, stamp_seq=False)
        return m

    def stop_robot(self, robot_id: int, estop: bool = True) -> None:
        """A stop (``MODE_ESTOP``, or ``MODE_STOP`` = decelerate) to one robot."""
        mc = self._lt.motion_cmd_t()
        mc.robot_id = robot_id
        mc.mode = mc.MODE_ESTOP if estop else mc.MODE_STOP
        self.publish(channels.channel("MOTION_CMD", robot_id), mc)
