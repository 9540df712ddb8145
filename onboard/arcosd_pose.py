"""arcosd's pose and ``R<id>_STATE``: wheel-encoder odometry from the ENCODERpac stream,
or the firmware's SIP pose when the peer sends none (MobileSim, AMRISim), the source
stated in ``robot_state_t.pose_source``; one robot_state_t on every SIP."""
from __future__ import annotations

import logging

import lcmtypes
from mrobot_common import channels
from onboard.arcos_messages import state_message
from onboard.arcos_sources import PoseSelector
from onboard.odometry import SipPoseUnwrapper

log = logging.getLogger("arcosd")

RS = lcmtypes.robot_state_t


class PoseKeeper:
    """The SIP and ENCODERpac intake of one robot. ``odo`` is the daemon's
    EncoderOdometry (its calibration is set from the CONFIGpac elsewhere)."""

    def __init__(self, bus, clock, robot_id: int, conn, odo, settings, counters: dict):
        self.bus, self.clock, self.robot_id = bus, clock, robot_id
        self.conn, self.odo, self.counters = conn, odo, counters
        self.ch_state = channels.channel("STATE", robot_id)
        self.fw_pose = SipPoseUnwrapper()
        self.pose = PoseSelector(log, settings.encoder_timeout_s, settings.encoder_timeout_s)
        self.last_sip = None

    def link_up(self, params):
        self.fw_pose.dist_conv = params.dist_conv
        self.fw_pose.angle_conv = params.angle_conv
        self.pose.link_up(self.clock.monotonic())

    def reseed(self):
        """A session ended: the next one starts both poses afresh."""
        self.odo.reseed()
        self.fw_pose.reseed()

    def on_encoder(self, lr):
        now = self.clock.monotonic()
        was_live = self.pose.encoder_live(now)
        if self.odo.update(*lr) is not None:
            if not was_live and self.pose.source == RS.POSE_FIRMWARE:
                # encoder odometry takes over from the firmware pose: start it there
                self.odo.reset(*self.fw_pose.pose)
            self.pose.encoder_step(now)

    def on_sip(self, sip):
        link = self.conn.link
        self.last_sip = sip
        now = self.clock.monotonic()
        fw = self.fw_pose.update(sip.xpos, sip.ypos, sip.thpos)
        src = self.pose.update(now, self.odo.calib is not None, link.encoder_given_up)
        odo = None
        if self.odo.calib is not None and self.pose.encoder_live(now):
            odo = (self.odo.x_mm, self.odo.y_mm, self.odo.theta)
        m = state_message(self.robot_id, self.clock.utime(), sip, link.params, fw, odo, src,
                          (self.odo.left_ticks, self.odo.right_ticks))
        self.counters["states"] += 1
        self.bus.publish(self.ch_state, m)
