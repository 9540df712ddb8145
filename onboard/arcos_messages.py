"""arcosd's outgoing messages: ``robot_state_t`` from a SIP, ``firmware_config_t``
from a CONFIGpac (or from the model when the firmware sends none).

Unit conversions follow ARIA's ``ArRobot::processMotorPacket`` (protocol notes
§6.1): wheel speeds x VelConvFactor (mm/s), ROTVEL in 0.1 deg/s (else
``(R - L) / 2 * DiffConvFactor`` rad/s), sonar ranges x RangeConvFactor (mm),
battery in volts x 10 (BATTERYX10 when present, else BATTERY).
"""
from __future__ import annotations

import math

import lcmtypes

LS = lcmtypes.link_status_t
RS = lcmtypes.robot_state_t


def state_message(robot_id: int, utime: int, sip, params, fw_pose_mm, odo_pose_mm,
                  pose_source: int, ticks) -> "lcmtypes.robot_state_t":
    """``odo_pose_mm`` is the encoder odometry (x mm, y mm, th rad) or None when the
    daemon has none: then x_m, y_m, theta_rad are NaN."""
    m = RS()
    m.utime = utime
    m.robot_id = robot_id
    if odo_pose_mm is not None:
        m.x_m, m.y_m, m.theta_rad = odo_pose_mm[0] / 1000.0, odo_pose_mm[1] / 1000.0, odo_pose_mm[2]
    else:
        m.x_m = m.y_m = m.theta_rad = math.nan
    m.fw_x_m, m.fw_y_m, m.fw_theta_rad = fw_pose_mm[0] / 1000.0, fw_pose_mm[1] / 1000.0, fw_pose_mm[2]
    m.pose_source = pose_source
    lv, rv = sip.l_vel * params.vel_conv, sip.r_vel * params.vel_conv
    m.left_wheel_mps, m.right_wheel_mps = lv / 1000.0, rv / 1000.0
    m.v_mps = (lv + rv) / 2000.0
    if sip.rotvel is not None:
        m.omega_radps = math.radians(sip.rotvel / 10.0)
    else:
        m.omega_radps = (rv - lv) / 2.0 * params.diff_conv
    m.left_ticks, m.right_ticks = ticks
    m.battery_v = sip.battery_volts
    m.motors_enabled = sip.motors_enabled
    m.stall_left, m.stall_right = sip.stall_left, sip.stall_right
    m.front_bumpers, m.rear_bumpers = sip.front_bumpers, sip.rear_bumpers
    m.fw_flags = sip.flags
    m.link_state = LS.STATE_UP
    m.n_sonar = len(sip.sonars)
    m.sonar_id = [n for n, _ in sip.sonars]
    m.sonar_range_m = [r * params.range_conv / 1000.0 for _, r in sip.sonars]
    return m


def config_message(robot_id: int, config, identity, resolved) -> "lcmtypes.firmware_config_t":
    """``config`` is the decoded CONFIGpac or None (none came: identity from SYNC2,
    the CONFIGpac fields 0); ``resolved`` the calibration in use with its sources."""
    m = lcmtypes.firmware_config_t()
    m.robot_id = robot_id
    m.configpac_received = config is not None
    if config is not None:
        c = config
        m.robot_name = (c.name or (identity.name if identity else "")) or ""
        m.robot_class = c.robot_class or ""
        m.robot_subclass = c.subclass or ""
        m.serial_number = c.serial_number or ""
        m.firmware_version = c.firmware_version or ""
        m.sip_cycle_ms = c.sip_cycle_ms or 0
        m.watchdog_ms = c.watchdog_ms or 0
        m.ticks_mm, m.drift_factor, m.rev_count = c.ticks_mm, c.drift_factor, c.rev_count
        m.trans_vel_max_mmps, m.trans_accel_mmps2, m.trans_decel_mmps2 = (
            c.trans_vel_max, c.trans_accel, c.trans_decel)
        m.rot_vel_max_degps, m.rot_accel_degps2, m.rot_decel_degps2 = (
            c.rot_vel_max, c.rot_accel, c.rot_decel)
        m.trans_vel_top_mmps, m.rot_vel_top_degps = c.trans_vel_top, c.rot_vel_top
        m.low_battery_dv = c.low_battery
        m.front_sonar, m.rear_sonar = c.front_sonar, c.rear_sonar
    elif identity is not None:
        m.robot_name, m.robot_class, m.robot_subclass = (
            identity.name, identity.robot_class, identity.subclass)
    v, s = resolved.values, resolved.sources
    m.used_ticks_mm, m.used_drift_factor, m.used_rev_count = (
        v["ticks_mm"], v["drift_factor"], v["rev_count"])
    m.ticks_mm_source, m.drift_factor_source, m.rev_count_source = (
        s["ticks_mm"], s["drift_factor"], s["rev_count"])
    return m


def config_key(m) -> tuple:
    """Everything but utime and seq: a FW_CONFIG is published when this changes."""
    return tuple(getattr(m, f) for f in m.__slots__ if f not in ("utime", "seq"))
