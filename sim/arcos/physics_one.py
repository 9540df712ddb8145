"""One robot's physics step in Python floats: :meth:`sim.arcos.physics.Fleet.step` for a
fleet of one, without numpy's per-call cost on one-element arrays (a 50 Hz step of one
PatrolBot took some 250 us in ufunc calls, half of ``sim.arcos``'s CPU in an RMMT stack).

Every operation is the vectorised step's, in the same order, with numpy's rules where
Python's differ (``np.clip``, ``np.minimum``, ``np.sign`` and NaN); the results are the
same floats (tests/sim_arcos/test_sim_arcos_physics_one.py steps both side by side).
The world's collision checks still get (one-element) arrays, as in the vectorised step.
Slip noise draws from the fleet's generator in the vectorised step only
(:func:`applies`).
"""
from __future__ import annotations

import math

import numpy as np

from sim.arcos.models import DRIFT_SCALE, REV_UNITS

TWO_PI = 2.0 * math.pi
DEG = math.pi / 180.0
MODE_POS = 1                # physics.MODE_POS
ESTOP_TAU_S = 0.02          # physics.ESTOP_TAU_S (tests/sim_arcos check that both agree)


def applies(fleet) -> bool:
    """A fleet this step serves: one robot, no slip noise."""
    return fleet.n == 1 and not fleet.slip[0]


def wrap_pi(a: float) -> float:
    return (a + math.pi) % TWO_PI - math.pi


def _max(a: float, b: float) -> float:
    """numpy's maximum/clip bound: a NaN ``a`` wins, else the larger (``b`` on a tie)."""
    return a if (a != a or a > b) else b


def _min(a: float, b: float) -> float:
    return a if (a != a or a < b) else b


def _clip(x: float, lo: float, hi: float) -> float:
    return _min(_max(x, lo), hi)


def _sign(x: float) -> float:
    return 1.0 if x > 0 else (-1.0 if x < 0 else (0.0 if x == 0 else x))


def _servo(err, prof, vmax, decel, dt, deadband):
    a = abs(err)
    v = _min(vmax, math.sqrt(2.0 * decel * a))
    if a <= abs(prof) * dt + 1e-12:
        v = a / dt
    if a < deadband:
        v = 0.0
    return _sign(err) * v


def _ramp(cur, des, up, down):
    lim = up if (cur * des >= 0 and abs(des) > abs(cur)) else down
    return cur + _clip(des - cur, -lim, lim)


def _arc(x, y, th, v, w, dt):
    dth = w * dt
    if abs(dth) < 1e-9:
        ax = v * dt * math.cos(th + dth / 2)
        ay = v * dt * math.sin(th + dth / 2)
    else:
        r = v / w
        ax = r * (math.sin(th + dth) - math.sin(th))
        ay = -r * (math.cos(th + dth) - math.cos(th))
    return x + ax, y + ay, th + dth


def _tau(f) -> float:
    tau = float(f.tau[0])
    return _min(tau, ESTOP_TAU_S) if f.braking[0] else tau


def lag_carry(f, dt: float) -> float:
    """:meth:`sim.arcos.physics.Fleet._lag_carry` of the one robot."""
    return dt / math.expm1(dt / _tau(f))


def _desired(f, dt, carry):
    """(v, w) the servo asks for: setpoints or position goals, held at zero while
    disabled or in the start-up delay."""
    rs = 1.0 + float(f.drift[0]) / DRIFT_SCALE
    tmm, rev = float(f.ticks_mm[0]), float(f.rev_count[0])
    dl, dr = float(f.rate_l[0]), float(f.rate_r[0]) * rs
    v_odo, w_odo = (dl + dr) / (2.0 * tmm), math.pi * (dr - dl) / (REV_UNITS * rev)
    vmax, rvmax = float(f.vmax[0]), float(f.rvmax[0])
    if f.tmode[0] == MODE_POS:
        rem = float(f.move_goal[0]) - (float(f.odo_dist[0]) + carry * v_odo)
        v_des = _servo(rem, float(f.v_prof[0]), vmax, float(f.dec[0]), dt, 0.05)
    else:
        v_des = _clip(float(f.v_sp[0]), -vmax, vmax)
    if f.rmode[0] == MODE_POS:
        herr = wrap_pi(float(f.head_goal[0]) - (float(f.odo_th[0]) + carry * w_odo)) / DEG
        w_des = _servo(herr, float(f.w_prof[0]), rvmax, float(f.rdec[0]), dt, 0.01)
    else:
        w_des = _clip(float(f.w_sp[0]), -rvmax, rvmax)
    if not f.enabled[0] or f.t < f.hold_until[0]:
        v_des = w_des = 0.0
    return v_des, w_des


def _motors(f, dt):
    """Profiles, wheel commands and the motors' lag: the new wheel tick rates."""
    rs = 1.0 + float(f.drift[0]) / DRIFT_SCALE
    tmm, rev = float(f.ticks_mm[0]), float(f.rev_count[0])
    tau = _tau(f)
    v_des, w_des = _desired(f, dt, lag_carry(f, dt))
    v_prof = _ramp(float(f.v_prof[0]), v_des, float(f.acc[0]) * dt, float(f.dec[0]) * dt)
    w_prof = _ramp(float(f.w_prof[0]), w_des, float(f.racc[0]) * dt, float(f.rdec[0]) * dt)
    if not f.enabled[0]:
        v_prof = w_prof = 0.0
    f.v_prof, f.w_prof = np.array([v_prof]), np.array([w_prof])
    half = w_prof * DEG * (REV_UNITS * rev / (math.pi * tmm)) / 2.0
    cmd_l = (v_prof - half) * tmm
    cmd_r = (v_prof + half) * tmm / rs
    a = 1.0 - math.exp(-dt / tau)
    rl, rr = float(f.rate_l[0]), float(f.rate_r[0])
    f.rate_l[0] = rl + (cmd_l - rl) * a
    f.rate_r[0] = rr + (cmd_r - rr) * a


def _truth(f, dt):
    """The body's true motion over the step, stopped where the world blocks it."""
    g_l = float(f.rate_l[0]) / float(f.tpm_left[0])
    g_r = float(f.rate_r[0]) / float(f.tpm_right[0])
    v = (g_l + g_r) / 2.0
    w = (g_r - g_l) / float(f.track_true[0])
    x, y, th = float(f.x[0]), float(f.y[0]), float(f.th[0])
    nx, ny, nth = _arc(x, y, th, v / 1000.0, w, dt)
    blocked = np.zeros(1, bool)
    if f.world is not None:
        nxa, nya = np.array([nx]), np.array([ny])
        blocked = f.world.blocked(f.x, f.y, nxa, nya, f.radius)
        blocked |= f.world.tow_blocked(f.x, f.y, f.th, nxa, nya, np.array([nth]),
                                       f.tow_offset, f.tow_radius)
    f.stalled = blocked
    if blocked[0]:
        nx, ny, nth, v, w = x, y, th, 0.0, 0.0
        f.rate_l[0] = f.rate_r[0] = 0.0
    f.x, f.y, f.th = np.array([nx]), np.array([ny]), np.array([wrap_pi(nth)])
    f.v_true, f.w_true = np.array([v]), np.array([w])


def _odometry(f, dt):
    """Encoders and the firmware's odometry from the quantised tick increments."""
    rs = 1.0 + float(f.drift[0]) / DRIFT_SCALE
    tmm, rev = float(f.ticks_mm[0]), float(f.rev_count[0])
    f.enc_l[0] = el = float(f.enc_l[0]) + float(f.rate_l[0]) * dt
    f.enc_r[0] = er = float(f.enc_r[0]) + float(f.rate_r[0]) * dt
    ql, qr = math.floor(el), math.floor(er)
    dl = float(ql - int(f.q_l[0]))
    dr = float(qr - int(f.q_r[0])) * rs
    f.q_l, f.q_r = np.array([ql], np.int64), np.array([qr], np.int64)
    d = (dl + dr) / (2.0 * tmm)
    dth = math.pi * (dr - dl) / (REV_UNITS * rev)
    oth = float(f.odo_th[0])
    mid = oth + dth / 2.0
    f.odo_x[0] += d * math.cos(mid)
    f.odo_y[0] += d * math.sin(mid)
    f.odo_th = np.array([wrap_pi(oth + dth)])
    f.odo_dist[0] += d


def step_one(f, dt: float) -> None:
    """Advance the one robot of ``f`` by ``dt`` seconds (``f.t`` already advanced)."""
    _motors(f, dt)
    _truth(f, dt)
    _odometry(f, dt)
