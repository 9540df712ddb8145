"""arcosd's command path: ``R<id>_MOTION_CMD`` and ``R<id>_MOTOR_ENABLE`` to the firmware.

Every command passes the gate (onboard/arcosd_gate.py: robot id, verifier, field checks)
before it acts; the latest accepted one wins and goes out at once. Velocity ->
VEL/RVEL, acceleration -> velocity set-points integrated and re-sent every cycle (thesis
Ch. 2.7), wheel speeds -> VEL2, stop -> STOP, e-stop -> ESTOP. Every set-point passes
``finite_clamp`` to the model's limits where it is sent. The command watchdog stops the
robot when no fresh command comes in time; STOP/ESTOP go out again every cycle until a
SIP shows the wheels at rest. Enabling the motors sends the empty standing command
(VEL 0, RVEL 0; thesis Ch. 2.6). See docs/arcos.md and docs/safety.md.
"""
from __future__ import annotations

import logging
import math

import lcmtypes
from mrobot_common import cmdcheck
from onboard.arcosd_guard import guard
from onboard.drivers import arcos_commands as cmds
from onboard.drivers.arcos_link import LinkDown

log = logging.getLogger("arcosd")

MC = lcmtypes.motion_cmd_t
MOVING = (MC.MODE_VELOCITY, MC.MODE_ACCEL, MC.MODE_WHEEL)


class MotionControl:
    """The motion state of one robot: mode, set-points, command expiry and stops.

    ``last_sip()`` gives the latest SIP (or None): the measured velocity where ACCEL
    starts from rest, and the wheel speeds that end a stop's re-sending."""

    def __init__(self, conn, clock, loop, settings, gate, counters: dict, last_sip):
        self.conn, self.clock, self.loop, self.settings = conn, clock, loop, settings
        self.gate, self.counters, self.last_sip = gate, counters, last_sip
        self.mode = None                 # None (idle) or an MC.MODE_* value
        self.sp_v = 0.0                  # mm/s
        self.sp_w = 0.0                  # deg/s
        self.accel = (0.0, 0.0, 0.0, 0.0)  # mm/s^2, deg/s^2, max mm/s, max deg/s
        self.wheels = (0.0, 0.0)         # mm/s
        self.cmd_expires = None
        self.cmd_received_at = None
        self.watchdog_at = None
        self._watchdog_tid = None
        self._last_integrate = None
        self._stop_key = None            # which stop is being re-sent, since when, done
        self._stop_since = 0.0
        self._stop_done = False

    # -- R<id>_MOTION_CMD ----------------------------------------------------
    def on_motion_cmd(self, ch, msg):
        if not self._admit(ch, msg):
            return
        now = self.clock.monotonic()
        self._arm_watchdog(msg, now)
        prev = self.mode
        self.mode = msg.mode
        if msg.mode == MC.MODE_VELOCITY:
            self.sp_v = msg.v_mps * 1000.0
            self.sp_w = math.degrees(msg.omega_radps)
        elif msg.mode == MC.MODE_ACCEL:
            s = self.settings
            max_v = (msg.max_v_mps or s.default_max_v_mps) * 1000.0
            max_w = math.degrees(msg.max_omega_radps or s.default_max_omega_radps)
            self.accel = (msg.accel_mps2 * 1000.0, math.degrees(msg.alpha_radps2), max_v, max_w)
            if prev != MC.MODE_ACCEL:
                self._enter_accel(prev, now)
        elif msg.mode == MC.MODE_WHEEL:
            self.wheels = (msg.left_mps * 1000.0, msg.right_mps * 1000.0)
        self.send(once=True)

    def _admit(self, ch, msg) -> bool:
        """The gate in its order, each rejection counted by its kind."""
        c = self.counters
        if msg.robot_id != self.gate.robot_id:
            c["cmd_wrong_robot"] += 1
            return False
        if not self.gate.verified(msg, ch):          # forged, altered, replayed, stale...
            c["cmd_rejected"] += 1
            return False
        if self.gate.bad_fields(msg, ch):              # NaN, inf, out of range, unknown mode
            c["cmd_bad_mode" if msg.mode not in cmdcheck.MOTION_MODES else "cmd_bad_field"] += 1
            return False
        c["cmd_accepted"] += 1
        return True

    def _arm_watchdog(self, msg, now: float):
        """The command is valid for ``cmd_watchdog_s`` or its shorter ``valid_for_s``;
        a one-shot timer fires at that deadline."""
        valid = self.settings.cmd_watchdog_s
        if msg.valid_for_s > 0:
            valid = min(valid, msg.valid_for_s)
        self.cmd_expires = now + valid
        self.cmd_received_at = now
        if self._watchdog_tid is not None:
            self.loop.cancel(self._watchdog_tid)
        self._watchdog_tid = self.loop.call_at(self.cmd_expires, guard(self.check_watchdog))

    def _enter_accel(self, prev, now: float):
        """ACCEL continues from the velocity set-point, else from the last SIP's
        measured velocity, else from rest."""
        link, sip = self.conn.link, self.last_sip()
        if prev == MC.MODE_VELOCITY:
            pass                                  # continue from the set-point
        elif sip is not None and link is not None and link.params:
            pv = link.params.vel_conv
            self.sp_v = (sip.l_vel + sip.r_vel) * pv / 2.0
            self.sp_w = (sip.rotvel / 10.0) if sip.rotvel is not None else 0.0
        else:
            self.sp_v = self.sp_w = 0.0
        self._last_integrate = now

    # -- to the firmware -----------------------------------------------------
    def stop_state(self):
        """Idle: no mode, zero set-points, no command pending."""
        self.mode = None
        self.sp_v = self.sp_w = 0.0
        self.cmd_expires = None

    def send(self, once: bool = False):
        """The current mode's packet; STOP/ESTOP only ``once`` (their re-send decides)."""
        link = self.conn.link
        if link is None or not link.up:
            return
        p = link.params
        if self.mode == MC.MODE_STOP:
            if once:
                link.send(cmds.stop())
            return
        if self.mode == MC.MODE_ESTOP:
            if once:
                link.send(cmds.estop())
            return
        try:
            if self.mode in (MC.MODE_VELOCITY, MC.MODE_ACCEL):
                v = cmdcheck.finite_clamp(self.sp_v, -p.max_vel_mm_s, p.max_vel_mm_s)
                w = cmdcheck.finite_clamp(self.sp_w, -p.max_rvel_deg_s, p.max_rvel_deg_s)
                link.send(cmds.vel(v) + cmds.rvel(w))
            elif self.mode == MC.MODE_WHEEL:
                lim = p.max_vel_mm_s
                left = cmdcheck.finite_clamp(self.wheels[0], -lim, lim)
                right = cmdcheck.finite_clamp(self.wheels[1], -lim, lim)
                link.send(cmds.vel2(left, right, p.vel2_divisor))
        except ValueError as e:
            self._nonfinite_stop(str(e))

    def _nonfinite_stop(self, why: str):
        """A set-point that is not finite where it acts (it never comes from an accepted
        command): stop as the watchdog does instead of sending a bound."""
        self.gate.checks.internal_stop(why)
        log.error("%s: stopping", why)
        self.stop_state()
        self.mode = MC.MODE_ESTOP if self.settings.watchdog_action == "estop" else MC.MODE_STOP
        self.send(once=True)

    # -- every control cycle -------------------------------------------------
    def cycle(self):
        """Watchdog backstop, ACCEL integration and set-point re-send, stop re-send."""
        now = self.clock.monotonic()
        if self.mode in MOVING:
            if self.check_watchdog():
                return
            if self.mode == MC.MODE_ACCEL and not self._integrate(now):
                return
            self.send()
        elif self.mode in (MC.MODE_STOP, MC.MODE_ESTOP):
            self._resend_stop(now)

    def _integrate(self, now: float) -> bool:
        """v += a*dt, w += alpha*dt within the command's limits; False when that is not
        finite (the robot was stopped instead)."""
        dt = now - (self._last_integrate if self._last_integrate is not None else now)
        self._last_integrate = now
        a, alpha, max_v, max_w = self.accel
        try:
            self.sp_v = cmdcheck.finite_clamp(self.sp_v + a * dt, -max_v, max_v)
            self.sp_w = cmdcheck.finite_clamp(self.sp_w + alpha * dt, -max_w, max_w)
        except ValueError as e:
            self._nonfinite_stop(str(e))
            return False
        return True

    def _resend_stop(self, now: float):
        """STOP / ESTOP go out again every cycle until a SIP shows both wheels at rest
        (at most ``stop_resend_s``): one lost packet must not leave the last velocity
        running, since PULSE keeps the firmware's own watchdog fed."""
        key = (self.mode, self.cmd_received_at, self.watchdog_at)
        if key != self._stop_key:
            self._stop_key, self._stop_since, self._stop_done = key, now, False
        if self._stop_done:
            return
        sip = self.last_sip()
        settled = now - self._stop_since >= self.settings.cycle_s * 1.5   # a SIP after it
        if settled and sip is not None and sip.l_vel == 0 and sip.r_vel == 0:
            self._stop_done = True
            return
        if now - self._stop_since > self.settings.stop_resend_s:
            self._stop_done = True
            log.warning("the robot still reports wheel speeds %d / %d %.0f s after %s; no "
                        "longer re-sending it", sip.l_vel if sip else 0, sip.r_vel if sip else 0,
                        self.settings.stop_resend_s,
                        "ESTOP" if key[0] == MC.MODE_ESTOP else "STOP")
            return
        self.counters["stop_resends"] += 1
        self.send(once=True)

    def check_watchdog(self) -> bool:
        """Stop the robot if the current motion command has expired. Runs from a
        one-shot timer at the exact deadline and from every cycle as a backstop."""
        if self.mode not in MOVING:
            return False
        now = self.clock.monotonic()
        if self.cmd_expires is None or now < self.cmd_expires:
            return False
        self.counters["watchdog_stops"] += 1
        self.watchdog_at = now
        # a commander that asked for a stop (zero velocities) and then went quiet: the robot
        # is already decelerating at the configured rate; STOP keeps that rate (an ESTOP
        # would brake harder than the stop that was asked for)
        stopping = ((self.mode == MC.MODE_VELOCITY and self.sp_v == 0 and self.sp_w == 0)
                    or (self.mode == MC.MODE_WHEEL and self.wheels == (0.0, 0.0)))
        self.stop_state()
        if stopping:
            self.counters["watchdog_after_stop"] += 1
            self.mode = MC.MODE_STOP
            log.info("no fresh motion command for %.2f s after a commanded stop: STOP (the "
                     "configured deceleration)", self.settings.cmd_watchdog_s)
        else:
            self.mode = MC.MODE_ESTOP if self.settings.watchdog_action == "estop" else MC.MODE_STOP
            log.warning("no fresh motion command for %.2f s: %s", self.settings.cmd_watchdog_s,
                        self.settings.watchdog_action.upper())
        self.send(once=True)
        return True

    # -- R<id>_MOTOR_ENABLE --------------------------------------------------
    def on_motor_enable(self, ch, msg):
        c, link = self.counters, self.conn.link
        if not self.gate.admits(msg, ch) or link is None or not link.up:
            c["motor_rejected"] += 1
            return
        c["motor_requests"] += 1
        self.stop_state()
        try:
            link.send(cmds.enable(bool(msg.enable)))
            if msg.enable and msg.standing_command:
                self.send_standing_command()
        except LinkDown as e:
            self.conn.drop(str(e))

    def send_standing_command(self):
        """Thesis Ch. 2.6: an empty motion command right after ENABLE lets the
        controller's start-up response delay run out before the first real command."""
        self.conn.link.send(cmds.vel(0) + cmds.rvel(0))
        self.counters["standing_commands"] += 1
