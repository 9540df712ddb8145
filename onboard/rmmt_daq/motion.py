"""Motion through onboard.arcosd: straight runs and spins closed on the robot's odometry.

arcosd takes velocity set-points (``motion_cmd_t`` MODE_VELOCITY, re-sent on every
robot state, each valid for ``valid_for_s`` so the robot stops by itself when this
daemon stops sending). :class:`MotionController` turns one goal at a time into those
set-points from the robot's pose in the floor frame:

* **straight**: reach a robot position on a line through it at a fixed heading:
  speed from a braking profile ``v = sqrt(2 a (|s| - |v| t_lat))`` on the distance
  left ``s`` (capped at ``max_speed``, a creep speed for the last centimetres), yaw
  rate from the heading error and the cross-track error (line following);
* **spin**: turn in place to a heading with the same profile on the angle left.

A goal is done when the remaining error is within tolerance (the stop sent) and the
robot's reported speed has fallen below ``stop_mps`` / ``stop_degps``: the firmware
brakes the last millimetre by itself (from 2 cm/s at its 0.3 m/s^2: 70 ms, 0.7 mm),
while the next goal starts or the sensors settle; waiting for ``rest_mps`` (the wheels
still, :meth:`MotionController.at_rest`) took one to three more robot states per drive.
The acquisition waits for rest before it triggers. A goal fails on a timeout. When robot states stop arriving the robot is stopped
and the goal waits (:meth:`MotionController.hold`); the daemon gives it up after
``robot_lost_s``.

**Obstacles.** A goal is *blocked* (it fails with ``blocked`` set and the robot is
stopped) when the firmware reports a wheel stall (``robot_state_t.stall_left/right``:
the wheels cannot turn, e.g. the towed cart is against something) for
``stall_s``, or when the remaining distance (angle), while more than
``progress_from_m`` (``progress_from_deg``), has not shrunk by ``progress_m``
(``progress_deg``) within ``progress_s`` while set-points are sent. (Closer to the goal
a creep delayed by the command loop may hunt around it; the goal's timeout rules
there.)
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from mrobot_common import cmdcheck
from onboard.rmmt_daq.floor import wrap


@dataclass
class MotionLimits:
    max_speed_mps: float = 0.5
    accel_mps2: float = 0.25            # braking profile (below the firmware's 0.3 m/s^2)
    creep_mps: float = 0.03
    creep_zone_m: float = 0.02
    tol_m: float = 0.004
    max_turn_degps: float = 60.0
    turn_accel_degps2: float = 80.0     # below the firmware's 100 deg/s^2
    creep_degps: float = 3.0
    creep_zone_deg: float = 2.0
    tol_deg: float = 0.3
    latency_s: float = 0.16             # state to effect (SIP age, hold, transport)
    heading_gain: float = 2.0           # 1/s
    track_gain: float = 3.0             # rad/s per m of cross-track error (times v)
    max_track_degps: float = 15.0
    rest_mps: float = 0.002             # at rest: the trigger may be raised
    rest_degps: float = 0.5
    stop_mps: float = 0.02              # a reached goal is done (the firmware brakes the rest)
    stop_degps: float = 2.0
    valid_for_s: float = 0.4            # each set-point's validity at arcosd
    stall_s: float = 0.3                # wheel stall reported this long: blocked
    progress_s: float = 2.5             # no progress for this long: blocked
    progress_m: float = 0.01
    progress_deg: float = 1.0
    progress_from_m: float = 0.1        # no-progress counts only this far from the goal: closer,
    progress_from_deg: float = 5.0      # a lagging creep may hunt around it (the timeout rules)

    def straight_time(self, d: float) -> float:
        """Time of a run of ``d`` metres with this profile (for timeouts)."""
        a, v = self.accel_mps2, self.max_speed_mps
        d = abs(d)
        t = 2 * math.sqrt(d / a) if d < v * v / a else d / v + v / a
        return t + self.creep_zone_m / self.creep_mps

    def spin_time(self, ang_rad: float) -> float:
        a, w = math.radians(self.turn_accel_degps2), math.radians(self.max_turn_degps)
        d = abs(ang_rad)
        t = 2 * math.sqrt(d / a) if d < w * w / a else d / w + w / a
        return t + math.radians(self.creep_zone_deg) / math.radians(self.creep_degps)


@dataclass
class Goal:
    kind: str                    # "straight" or "spin"
    heading: float               # rad, floor frame
    x: float = 0.0               # straight: robot target (floor frame)
    y: float = 0.0
    timeout_s: float = 30.0
    started: float = 0.0
    reached: bool = False        # within tolerance, stop sent
    reached_t: float | None = None   # when it was reached
    done: bool = False
    failed: str = ""
    rest_since: float | None = None
    held: bool = False           # robot states stopped coming: stopped, waiting for them
    last_t: float | None = None  # time of the last robot state seen by this goal
    blocked: bool = False        # stopped by an obstacle (stall or no progress)
    watch_stall: bool = True     # False while backing away from an obstacle (the firmware
                                 # reports the stall until its profile has turned round)
    progress_s: float = 2.5
    stall_since: float | None = None
    best: float | None = None    # smallest remaining error so far (m or rad)
    best_t: float = 0.0          # when it was last improved by the progress step


class MotionController:
    """``send(v_mps, omega_radps)`` publishes a set-point; ``stop()`` a stop."""

    def __init__(self, send, stop, limits: MotionLimits | None = None):
        self.send = send
        self.stop = stop
        self.lim = limits or MotionLimits()
        self.goal: Goal | None = None
        self.last = None                 # (x, y, th, v, w) floor frame
        self.sent = 0
        self.holds = 0                   # goals stopped because robot states stopped coming
        self.refused = 0                 # non-finite set-points refused (the goal failed)

    @property
    def active(self) -> bool:
        return self.goal is not None and not self.goal.done

    def straight(self, x: float, y: float, heading: float, now: float, backing: bool = False) -> Goal:
        """``backing``: undoing a blocked move (no stall watch, a longer progress window)."""
        d = math.hypot(x - self.last[0], y - self.last[1]) if self.last else 1.0
        self.goal = Goal("straight", heading, x, y, started=now,
                         timeout_s=3.0 * self.lim.straight_time(d) + 20.0, watch_stall=not backing,
                         progress_s=self.lim.progress_s * (3.0 if backing else 1.0))
        return self.goal

    def spin(self, heading: float, now: float, backing: bool = False) -> Goal:
        ang = wrap(heading - self.last[2]) if self.last else math.pi
        self.goal = Goal("spin", heading, started=now, timeout_s=3.0 * self.lim.spin_time(ang) + 20.0,
                         watch_stall=not backing,
                         progress_s=self.lim.progress_s * (3.0 if backing else 1.0))
        return self.goal

    def at_rest(self, v: float, w: float) -> bool:
        """A robot state's speeds (m/s, rad/s) show the wheels still (below ``rest_mps``
        and ``rest_degps``)."""
        return abs(v) < self.lim.rest_mps and abs(w) < math.radians(self.lim.rest_degps)

    def hold(self):
        """Robot states stopped arriving: stop the robot and wait (the goal goes on
        from wherever the robot is when they come back)."""
        g = self.goal
        if g is not None and not g.done and not g.held:
            g.held = True
            self.holds += 1
            self.stop()

    def abort(self, reason: str = "aborted"):
        if self.goal is not None and not self.goal.done:
            self.goal.failed = reason
            self.goal.done = True
        self.stop()

    def on_state(self, x, y, th, v, w, now, stalled: bool = False):
        """One robot state (floor frame): update the running goal."""
        self.last = (x, y, th, v, w)
        g = self.goal
        if g is None or g.done:
            return
        if g.held:                        # states are back: progress is measured afresh, and
            g.best, g.stall_since = None, None   # the time held does not count against
            if g.last_t is not None:             # the goal's timeout
                g.started += max(0.0, now - g.last_t)
        g.held = False
        g.last_t = now
        lim = self.lim
        if now - g.started > g.timeout_s:
            self.abort(f"{g.kind} not done after {g.timeout_s:.0f} s")
            return
        if not g.reached and self._obstructed(g, x, y, th, now, stalled):
            return
        if g.reached:
            if abs(v) < lim.stop_mps and abs(w) < math.radians(lim.stop_degps):
                if g.rest_since is None:
                    g.rest_since = now
                g.done = True
            else:
                self.stop()
            return
        if g.kind == "straight":
            self._straight(g, x, y, th, v)
        else:
            self._spin(g, th, w)

    def _remaining(self, g: Goal, x, y, th) -> float:
        if g.kind == "straight":
            return abs((g.x - x) * math.cos(g.heading) + (g.y - y) * math.sin(g.heading))
        return abs(wrap(g.heading - th))

    def _obstructed(self, g: Goal, x, y, th, now, stalled) -> bool:
        """Stall or no progress: stop, mark the goal blocked (True)."""
        lim = self.lim
        why = ""
        if stalled and g.watch_stall:
            if g.stall_since is None:
                g.stall_since = now
            elif now - g.stall_since >= lim.stall_s:
                why = f"wheels stalled for {now - g.stall_since:.1f} s"
        else:
            g.stall_since = None
        rem = self._remaining(g, x, y, th)
        straight = g.kind == "straight"
        step = lim.progress_m if straight else math.radians(lim.progress_deg)
        near = rem <= (lim.progress_from_m if straight else math.radians(lim.progress_from_deg))
        if g.best is None or rem < g.best - step or near:
            g.best, g.best_t = rem, now
        elif not why and now - g.best_t > g.progress_s:
            unit = f"{rem:.3f} m" if g.kind == "straight" else f"{math.degrees(rem):.1f} deg"
            why = f"no progress for {now - g.best_t:.1f} s ({unit} to go)"
        if not why:
            return False
        g.blocked = True
        self.abort(f"{g.kind} blocked: {why}")
        return True

    def _profile(self, rem, vel, vmax, acc, creep, zone):
        """Signed set-point for ``rem`` left: braking profile, creep speed near the end."""
        brake = math.sqrt(2.0 * acc * max(0.0, abs(rem) - abs(vel) * self.lim.latency_s))
        mag = creep if abs(rem) < zone else max(creep, min(vmax, brake))
        return math.copysign(mag, rem)

    def _straight(self, g: Goal, x, y, th, v):
        lim = self.lim
        hx, hy = math.cos(g.heading), math.sin(g.heading)
        s = (g.x - x) * hx + (g.y - y) * hy
        e = -(x - g.x) * hy + (y - g.y) * hx
        psi = wrap(g.heading - th)
        if abs(s) <= lim.tol_m:
            g.reached, g.reached_t = True, g.last_t
            self.stop()
            return
        vc = self._profile(s, v, lim.max_speed_mps, lim.accel_mps2, lim.creep_mps, lim.creep_zone_m)
        wc = lim.heading_gain * psi - lim.track_gain * e * math.copysign(1.0, vc)
        wmax = math.radians(lim.max_track_degps)
        if self._nonfinite(vc, wc):
            return
        self.send(vc, cmdcheck.finite_clamp(wc, -wmax, wmax))
        self.sent += 1

    def _nonfinite(self, v, w) -> bool:
        """A set-point that is not finite (a pose or goal that is not) is never clamped
        into a bound (a clamp of NaN returns the bound: full scale): the goal fails and the
        robot stops."""
        if math.isfinite(v) and math.isfinite(w):
            return False
        self.refused += 1
        self.abort(f"non-finite set-point v={v!r} m/s, omega={w!r} rad/s")
        return True

    def _spin(self, g: Goal, th, w):
        lim = self.lim
        psi = wrap(g.heading - th)
        if abs(psi) <= math.radians(lim.tol_deg):
            g.reached, g.reached_t = True, g.last_t
            self.stop()
            return
        wc = self._profile(psi, w, math.radians(lim.max_turn_degps), math.radians(lim.turn_accel_degps2),
                           math.radians(lim.creep_degps), math.radians(lim.creep_zone_deg))
        if self._nonfinite(0.0, wc):
            return
        self.send(0.0, wc)
        self.sent += 1
