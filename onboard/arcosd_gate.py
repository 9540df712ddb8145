"""What every command to arcosd passes before it acts.

In this order: the robot id, the verifier (mrobot_common.auth: signature, replay,
freshness on this machine's clock; rejections published on ``R<id>_ARCOS_AUTH``), then
every field (mrobot_common.cmdcheck: finite, in range, known mode; a bad command is
rejected whole and counted by reason on ``R<id>_ARCOS_CMD_CHECK``). See docs/safety.md.
"""
from __future__ import annotations

import logging

from mrobot_common import auth, cmdcheck

log = logging.getLogger("arcosd")


class CommandGate:
    """The verifier and the field checks of one daemon, shared by every command channel."""

    def __init__(self, robot_id: int, verifier: auth.Verifier):
        self.robot_id = robot_id
        self.auth = verifier
        self.checks = cmdcheck.Counts("arcosd")         # field checks, by reason

    def verified(self, msg, ch) -> bool:
        """The signature, counter and freshness of ``msg`` (rejections counted in auth)."""
        return self.auth.check(msg, ch) is None

    def bad_fields(self, msg, ch) -> bool:
        """Check every field of an authenticated command; a bad one is counted by reason
        and the command rejected whole (the robot keeps its state until its watchdog)."""
        p = self.checks.check(msg, ch)
        if p is None:
            return False
        n = self.checks.by_reason[p.key]
        if n in (1, 10, 100) or n % 1000 == 0:
            log.warning("command rejected on %s from %r: %s (%d so far)", ch, msg.auth.sender_id,
                        p, n)
        return True

    def admits(self, msg, ch) -> bool:
        """For this robot, verified, then every field usable: all three or nothing."""
        return msg.robot_id == self.robot_id and self.verified(msg, ch) \
            and not self.bad_fields(msg, ch)
