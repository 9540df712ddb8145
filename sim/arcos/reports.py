"""What one emulated controller reports of its state: the standard SIP's fields and the
CONFIG packet's values (protocol notes; the packets themselves are :mod:`sipgen`'s)."""
from __future__ import annotations

from sim.arcos import sipgen
from sim.arcos.physics import DEG, MODE_POS, wrap_pi


def _signed_12(units: int) -> int:
    return units - 4096 if units >= 2048 else units


def sip_fields(f, i: int, m, stall: int, sonar_on: bool, sonar_readings) -> sipgen.SipFields:
    """Robot ``i`` of fleet ``f`` (model ``m``) in SIP units; ``stall``: the stall and
    bumper bits."""
    vl, vr = f.wheel_vel_mm()
    vl, vr = vl[i], vr[i]
    track = f.fw_track_mm()[i]
    flags = (sipgen.FLAG_MOTORS if f.enabled[i] else 0) | (
        sipgen.FLAG_SONAR_ALL if sonar_on else 0)
    th_units = _signed_12(int(round(f.odo_th[i] / m.angle_conv)))
    # CONTROL: the heading servo's setpoint in THPOS units (ARIA reports it
    # as CONTROL - THPOS); with no heading goal the setpoint is the heading
    control = th_units
    if f.rmode[i] == MODE_POS:
        control = _signed_12(int(round(wrap_pi(f.head_goal[i]) / m.angle_conv)))
    return sipgen.SipFields(
        xpos=int(round(f.odo_x[i] / m.dist_conv)), ypos=int(round(f.odo_y[i] / m.dist_conv)),
        thpos=th_units, lvel=int(round(vl / m.vel_conv)), rvel=int(round(vr / m.vel_conv)),
        battery=m.battery_dv, stall_bumpers=stall, control=control, flags=flags,
        sonars=sonar_readings, battery_x10=m.battery_dv,
        rotvel=int(round((vr - vl) / track / DEG * 10)),
        moving=bool(abs(vl) > 0.5 or abs(vr) > 0.5))


def config_values(fw) -> dict:
    """The CONFIG packet's values of controller ``fw``: its model's FLASH and the working
    values the client set."""
    f, i, m = fw.fleet, fw.i, fw.model
    v = dict(
        robot_class=m.robot_class, subclass=m.subclass, serial=fw.serial,
        rot_vel_top=m.rot_vel_top, trans_vel_top=m.trans_vel_top,
        rot_accel_top=m.rot_accel_top, trans_accel_top=m.trans_accel_top,
        pwm_max=1000, name=fw.name, sip_cycle_ms=int(round(fw.sip_cycle_s * 1000)),
        host_baud=fw.host_baud, has_gripper=0, front_sonar=m.front_sonar,
        rear_sonar=m.rear_sonar, low_battery=115, rev_count=int(f.rev_count[i]),
        watchdog_ms=int(round(fw.watchdog_s * 1000)), normal_mpacs=0, stall_val=300,
        stall_count=200, joy_vel=300, joy_rot_vel=50, rot_vel_max=int(f.rvmax[i]),
        trans_vel_max=int(f.vmax[i]), rot_accel=int(f.racc[i]), rot_decel=int(f.rdec[i]),
        trans_accel=int(f.acc[i]), trans_decel=int(f.dec[i]),
        front_bumps=m.front_bumps, rear_bumps=m.rear_bumps, has_charger=0,
        sonar_cycle=40, reset_baud=0, has_gyro=0, drift_factor=int(f.drift[i]),
        ticks_mm=int(f.ticks_mm[i]), shutdown_voltage=105,
        firmware_version=m.firmware_version, kinematics_delay=0)
    v.update(fw.pids)
    return v
