"""The daemon's motion commands to onboard.arcosd on ``R<id>_MOTION_CMD``: velocity
set-points and stops, each checked (mrobot_common.cmdcheck) before it is signed; one
that fails the check is never sent: a stop goes instead."""
from __future__ import annotations

import logging

import lcmtypes
from mrobot_common import cmdcheck

log = logging.getLogger("rmmt_daq")
MC = lcmtypes.motion_cmd_t


class MotionSender:
    def __init__(self, bus, signer, channel: str, robot_id: int, clock, limits):
        self.bus, self.signer, self.channel = bus, signer, channel
        self.robot_id = robot_id
        self.clock = clock
        self.lim = limits                                # valid_for_s of each set-point
        self.checks = cmdcheck.Counts("rmmt_daq sender")   # its own motion commands

    def velocity(self, v, w):
        m = MC()
        m.utime = self.clock.utime()
        m.robot_id = self.robot_id
        m.mode = MC.MODE_VELOCITY
        m.v_mps, m.omega_radps = float(v), float(w)
        m.valid_for_s = self.lim.valid_for_s
        p = self.checks.check(m, self.channel)          # what it is about to sign
        if p is not None:
            log.error("refusing to send a motion command: %s; stopping instead", p)
            self.stop()
            return
        self.signer.publish(self.bus, self.channel, m)

    def stop(self):
        m = MC()
        m.utime = self.clock.utime()
        m.robot_id = self.robot_id
        m.mode = MC.MODE_STOP
        self.signer.publish(self.bus, self.channel, m)
