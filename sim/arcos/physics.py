"""Vectorised differential-drive physics and firmware motion servo for N robots.

One :class:`Fleet` holds every robot's state in numpy arrays and advances all
of them by a fixed step. Per robot and step:

1. **Firmware servo** (what the controller computes): a setpoint per axis,
   either a velocity (VEL/RVEL/VEL2) or a position goal (MOVE, HEAD/DHEAD,
   profiled so the robot stops at the goal with the deceleration limit), clipped
   to the working maximum and ramped at the working acceleration/deceleration.
   Until the start-up response delay after a motor enable has elapsed the
   profile is held at zero.
2. **Wheel commands** in encoder ticks/s from the firmware's calibration:
   ``left = (v - w*B/2) * TicksMM``, ``right = (v + w*B/2) * TicksMM / (1 + DriftFactor/8192)``
   with ``B = 8*RevCount/(pi*TicksMM)`` the track the firmware believes in.
3. **Motors**: first-order lag (``tau``) from command to actual tick rate,
   optional multiplicative slip noise.
4. **Truth**: each wheel's ground speed = tick rate / true ticks-per-mm of that
   wheel (wheel diameter imbalance and tick-scale error), body speed and yaw
   rate from the true track; exact arc integration.
5. **Encoders** accumulate true ticks; the firmware's odometry integrates the
   quantised tick increments with its own calibration (so wrong TicksMM,
   DriftFactor or RevCount show up as odometry-vs-truth error, as on a real robot).

Collisions are resolved by :mod:`sim.arcos.world` between steps 4 and 5.
"""
from __future__ import annotations

import math

import numpy as np

from sim.arcos import physics_one
from sim.arcos.models import DRIFT_SCALE, REV_UNITS, RobotSpec

TWO_PI = 2.0 * math.pi
DEG = math.pi / 180.0

MODE_VEL = 0        # axis follows a velocity setpoint
MODE_POS = 1        # axis drives to a position goal (MOVE / HEAD)


def wrap_pi(a):
    return (a + math.pi) % TWO_PI - math.pi


#: Time constant of the wheels' decay after an ESTOP (motor braking; the working
#: deceleration and the velocity loop's lag are bypassed). UNCONFIRMED: chosen so a
#: P3-DX at 0.4 m/s stops within ~0.1 s, as an emergency stop should.
ESTOP_TAU_S = 0.02


class Fleet:
    """State of N robots as arrays; index i is robot i."""

    def __init__(self, specs: list[RobotSpec], rng: np.random.Generator | None = None):
        self.specs = list(specs)
        n = self.n = len(specs)
        self.rng = rng or np.random.default_rng(0)
        z = lambda: np.zeros(n)  # noqa: E731
        m = [s.model for s in specs]
        # --- truth ------------------------------------------------------
        self.x = np.array([s.start[0] for s in specs], float)
        self.y = np.array([s.start[1] for s in specs], float)
        self.th = np.array([wrap_pi(s.start[2] * DEG) for s in specs], float)
        self.radius = np.array([s.radius for s in specs], float)
        tpm = np.array([mm.ticks_mm * (1 + s.tick_scale_error) for mm, s in zip(m, specs)])
        imb = np.array([s.wheel_imbalance for s in specs])
        self.tpm_left = tpm / (1 + imb / 2)       # bigger wheel -> fewer ticks per mm
        self.tpm_right = tpm / (1 - imb / 2)
        self.track_true = np.array([mm.track_mm * (1 + s.track_error) for mm, s in zip(m, specs)])
        self.tau = np.array([max(1e-3, s.motor_tau_s) for s in specs])
        self.slip = np.array([s.slip_noise for s in specs])
        self.v_true = z()          # mm/s
        self.w_true = z()          # rad/s
        # --- firmware working values -----------------------------------
        self.ticks_mm = np.array([float(mm.ticks_mm) for mm in m])
        self.drift = np.array([float(mm.drift_factor) for mm in m])
        self.rev_count = np.array([float(mm.rev_count) for mm in m])
        self.vmax = np.array([float(mm.trans_vel_max) for mm in m])
        self.rvmax = np.array([float(mm.rot_vel_max) for mm in m])       # deg/s
        self.acc = np.array([float(mm.trans_accel) for mm in m])
        self.dec = np.array([float(mm.trans_decel) for mm in m])
        self.racc = np.array([float(mm.rot_accel) for mm in m])          # deg/s^2
        self.rdec = np.array([float(mm.rot_decel) for mm in m])
        self.vtop = np.array([float(mm.trans_vel_top) for mm in m])
        self.rvtop = np.array([float(mm.rot_vel_top) for mm in m])
        # --- servo state ----------------------------------------------------
        self.enabled = np.zeros(n, bool)
        self.braking = np.zeros(n, bool)          # ESTOP: motors brake, bypassing the lag
        self.hold_until = np.full(n, -np.inf)     # start-up delay end (sim time)
        self.delay_armed = np.zeros(n, bool)      # delay starts with first motion cmd
        self.delay_s = np.array([s.startup_delay_s[0] for s in specs], float)
        self.tmode = np.zeros(n, np.int8)
        self.rmode = np.zeros(n, np.int8)
        self.v_sp = z()            # mm/s setpoint (velocity mode)
        self.w_sp = z()            # deg/s setpoint
        self.move_goal = z()       # odometric distance goal (mm)
        self.head_goal = z()       # odometric heading goal (rad)
        self.v_prof = z()          # profiled mm/s
        self.w_prof = z()          # profiled deg/s
        self.rate_l = z()          # actual motor tick rates (ticks/s)
        self.rate_r = z()
        self.stalled = np.zeros(n, bool)
        # --- encoders and odometry -------------------------------------------
        self.enc_l = z()           # accumulated true ticks (float)
        self.enc_r = z()
        self.q_l = np.zeros(n, np.int64)   # quantised counts already integrated
        self.q_r = np.zeros(n, np.int64)
        self.odo_x = z()           # mm
        self.odo_y = z()
        self.odo_th = z()          # rad
        self.odo_dist = z()        # signed distance travelled (mm), for MOVE
        self.t = 0.0
        self.world = None          # set by the simulator (collisions)
        self.tow_offset = np.full(n, np.nan)   # towed cart: centre along the heading (m)
        self.tow_radius = z()

    # ------------------------------------------------------------------
    # derived firmware quantities
    def fw_track_mm(self):
        return REV_UNITS * self.rev_count / (math.pi * self.ticks_mm)

    def right_scale(self):
        return 1.0 + self.drift / DRIFT_SCALE

    def wheel_vel_mm(self):
        """Wheel velocities the firmware measures (mm/s), as reported in the SIP."""
        return self.rate_l / self.ticks_mm, self.rate_r * self.right_scale() / self.ticks_mm

    # ------------------------------------------------------------------
    # commands (called by the firmware for robot i)
    def arm_motion(self, i: int):
        """A motion command releases an ESTOP brake; the first one after enable
        starts the start-up delay."""
        self.braking[i] = False
        if self.enabled[i] and self.delay_armed[i]:
            self.delay_armed[i] = False
            self.hold_until[i] = self.t + self.delay_s[i]

    def set_vel(self, i, v=None, w=None):
        if v is not None:
            self.tmode[i] = MODE_VEL
            self.v_sp[i] = v
        if w is not None:
            self.rmode[i] = MODE_VEL
            self.w_sp[i] = w
        self.arm_motion(i)

    def move(self, i, dist_mm):
        self.tmode[i] = MODE_POS
        self.move_goal[i] = self.odo_dist[i] + dist_mm
        self.arm_motion(i)

    def head(self, i, heading_rad):
        self.rmode[i] = MODE_POS
        self.head_goal[i] = wrap_pi(heading_rad)
        self.arm_motion(i)

    def stop(self, i):
        self.tmode[i] = self.rmode[i] = MODE_VEL
        self.v_sp[i] = self.w_sp[i] = 0.0

    def estop(self, i):
        self.stop(i)
        self.v_prof[i] = self.w_prof[i] = 0.0
        self.braking[i] = True

    def enable(self, i, on: bool, delay_s: float | None = None):
        if on and not self.enabled[i]:
            self.delay_armed[i] = True
            if delay_s is not None:
                self.delay_s[i] = delay_s
        self.enabled[i] = on
        if not on:
            self.estop(i)

    def reset_odometry(self, i):
        """SETO: odometry origin to here; a pending heading goal keeps its
        offset from the current heading, so the reset causes no motion."""
        self.head_goal[i] = wrap_pi(self.head_goal[i] - self.odo_th[i])
        self.odo_x[i] = self.odo_y[i] = self.odo_th[i] = 0.0

    # ------------------------------------------------------------------
    def step(self, dt: float):
        """Advance every robot by ``dt`` seconds."""
        self.t += dt
        if physics_one.applies(self):          # one robot: the same step in Python floats
            physics_one.step_one(self, dt)
        else:
            self._step_arrays(dt)

    def _step_arrays(self, dt: float):
        """:meth:`step` on the arrays (``t`` already advanced)."""
        # 1. setpoints (velocity or position goal), clipped to working maxima.
        # Position goals servo on the odometry *predicted* once the wheels have
        # spun down (odometry + what the motors' lag still carries), so the
        # robot stops at the goal instead of overshooting by the lag (the part a
        # firmware PID's velocity term plays); see _servo.
        carry = self._lag_carry(dt)
        v_odo, w_odo = self.odo_rates()
        rem = self.move_goal - (self.odo_dist + carry * v_odo)
        v_pos = _servo(rem, self.v_prof, self.vmax, self.dec, dt, 0.05)
        v_des = np.where(self.tmode == MODE_POS, v_pos, np.clip(self.v_sp, -self.vmax, self.vmax))
        herr = wrap_pi(self.head_goal - (self.odo_th + carry * w_odo)) / DEG
        w_pos = _servo(herr, self.w_prof, self.rvmax, self.rdec, dt, 0.01)
        w_des = np.where(self.rmode == MODE_POS, w_pos, np.clip(self.w_sp, -self.rvmax, self.rvmax))
        hold = (~self.enabled) | (self.t < self.hold_until)
        v_des[hold] = 0.0
        w_des[hold] = 0.0
        # 2. acceleration-limited profile
        self.v_prof = _ramp(self.v_prof, v_des, self.acc * dt, self.dec * dt)
        self.w_prof = _ramp(self.w_prof, w_des, self.racc * dt, self.rdec * dt)
        self.v_prof[~self.enabled] = 0.0
        self.w_prof[~self.enabled] = 0.0
        # 3. wheel commands in ticks/s from the firmware's calibration
        half = self.w_prof * DEG * self.fw_track_mm() / 2.0
        cmd_l = (self.v_prof - half) * self.ticks_mm
        cmd_r = (self.v_prof + half) * self.ticks_mm / self.right_scale()
        # 4. motor lag
        # an ESTOP brakes with the motors shorted: a much shorter time constant
        a = 1.0 - np.exp(-dt / np.where(self.braking, np.minimum(self.tau, ESTOP_TAU_S), self.tau))
        self.rate_l += (cmd_l - self.rate_l) * a
        self.rate_r += (cmd_r - self.rate_r) * a
        # 5. truth
        g_l = self.rate_l / self.tpm_left
        g_r = self.rate_r / self.tpm_right
        if self.slip.any():
            g_l = g_l * (1.0 + self.slip * self.rng.standard_normal(self.n))
            g_r = g_r * (1.0 + self.slip * self.rng.standard_normal(self.n))
        v = (g_l + g_r) / 2.0
        w = (g_r - g_l) / self.track_true
        nx, ny, nth = _arc(self.x, self.y, self.th, v / 1000.0, w, dt)
        blocked = np.zeros(self.n, bool)
        if self.world is not None:
            blocked = self.world.blocked(self.x, self.y, nx, ny, self.radius)
            blocked |= self.world.tow_blocked(self.x, self.y, self.th, nx, ny, nth,
                                              self.tow_offset, self.tow_radius)
        self.stalled = blocked
        if blocked.any():
            nx[blocked] = self.x[blocked]
            ny[blocked] = self.y[blocked]
            nth[blocked] = self.th[blocked]
            v[blocked] = 0.0
            w[blocked] = 0.0
            self.rate_l[blocked] = 0.0
            self.rate_r[blocked] = 0.0
        self.x, self.y, self.th = nx, ny, wrap_pi(nth)
        self.v_true, self.w_true = v, w
        # 6. encoders (wheel rotation) and firmware odometry
        self.enc_l += self.rate_l * dt
        self.enc_r += self.rate_r * dt
        ql = np.floor(self.enc_l).astype(np.int64)
        qr = np.floor(self.enc_r).astype(np.int64)
        dl = (ql - self.q_l).astype(float)
        dr = (qr - self.q_r).astype(float) * self.right_scale()
        self.q_l, self.q_r = ql, qr
        d = (dl + dr) / (2.0 * self.ticks_mm)
        dth = math.pi * (dr - dl) / (REV_UNITS * self.rev_count)
        mid = self.odo_th + dth / 2.0
        self.odo_x += d * np.cos(mid)
        self.odo_y += d * np.sin(mid)
        self.odo_th = wrap_pi(self.odo_th + dth)
        self.odo_dist += d

    def _lag_carry(self, dt):
        """Seconds of the current wheel speed the first-order motor lag still adds
        after the command drops to zero: sum_k (1-a)^k dt = dt / (exp(dt/tau) - 1)."""
        tau = np.where(self.braking, np.minimum(self.tau, ESTOP_TAU_S), self.tau)
        return dt / np.expm1(dt / tau)

    def odo_rates(self):
        """(mm/s, rad/s) the firmware's odometry integrates at the current wheel rates."""
        dl = self.rate_l
        dr = self.rate_r * self.right_scale()
        return ((dl + dr) / (2.0 * self.ticks_mm),
                math.pi * (dr - dl) / (REV_UNITS * self.rev_count))

    def moving(self):
        return (np.abs(self.rate_l) > 1.0) | (np.abs(self.rate_r) > 1.0)


def _servo(err, prof, vmax, decel, dt, deadband):
    """Velocity toward a position goal ``err`` away (per robot): the fastest speed
    from which ``decel`` still stops at the goal, at most ``vmax``; on the last
    step the exact speed that lands on it (never past it)."""
    a = np.abs(err)
    v = np.minimum(vmax, np.sqrt(2.0 * decel * a))
    land = a <= np.abs(prof) * dt + 1e-12
    v = np.where(land, a / dt, v)
    v[a < deadband] = 0.0
    return np.sign(err) * v


def _ramp(cur, des, up, down):
    """Move ``cur`` toward ``des``: speeding up (same sign, larger magnitude) by at
    most ``up``, otherwise by at most ``down`` per step."""
    speeding = (cur * des >= 0) & (np.abs(des) > np.abs(cur))
    lim = np.where(speeding, up, down)
    return cur + np.clip(des - cur, -lim, lim)


def _arc(x, y, th, v, w, dt):
    """Exact constant-(v, w) integration over dt (v in m/s, w in rad/s)."""
    dth = w * dt
    small = np.abs(dth) < 1e-9
    safe_w = np.where(small, 1.0, w)
    r = v / safe_w
    ax = np.where(small, v * dt * np.cos(th + dth / 2), r * (np.sin(th + dth) - np.sin(th)))
    ay = np.where(small, v * dt * np.sin(th + dth / 2), -r * (np.cos(th + dth) - np.cos(th)))
    return x + ax, y + ay, th + dth
