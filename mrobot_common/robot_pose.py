"""The robot's pose from a ``robot_state_t``, by the source the message states.

``robot_state_t`` carries two poses: the daemon's encoder odometry
(``x_m, y_m, theta_rad``) and the firmware's SIP pose (``fw_*``).
``pose_source`` says which one is the robot's pose (docs/foundation.md,
"Pose source"). Every subscriber that wants "where the robot is" reads it
through :func:`robot_pose`, so none silently takes one for the other.
"""
from __future__ import annotations

import math

import lcmtypes

RS = lcmtypes.robot_state_t


def robot_pose(msg):
    """``(x_m, y_m, theta_rad, source)`` of a robot_state_t, or None when it states
    no pose (POSE_NONE, an unknown source, or non-finite values). A message
    without ``pose_source`` (e.g. fused_pose_t) gives its own x_m, y_m, theta_rad
    with source None."""
    src = getattr(msg, "pose_source", None)
    if src is None:
        pose = (msg.x_m, msg.y_m, msg.theta_rad)
    elif src == RS.POSE_ENCODER:
        pose = (msg.x_m, msg.y_m, msg.theta_rad)
    elif src == RS.POSE_FIRMWARE:
        pose = (msg.fw_x_m, msg.fw_y_m, msg.fw_theta_rad)
    else:
        return None
    if not all(math.isfinite(v) for v in pose):
        return None
    return pose + (src,)
