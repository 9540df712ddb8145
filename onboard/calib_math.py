"""Correction formulas of the Ch. 2.2 calibration under the project's odometry convention.

Convention (docs/arcos.md "Odometry", onboard/odometry.py; UNCONFIRMED choices there)::

    dR' = dR * (1 + DriftFactor / 8192)          right wheel ticks, drift-corrected
    ds  = (dL + dR') / (2 * TicksMM)             mm
    dth = pi * (dR' - dL) / (8 * RevCount)       rad, + CCW

A run gives two planar displacements in the frame of the run's start pose: the
odometry's ``odo = (x, y, th)`` (arcosd's encoder odometry, i.e. the working values
under test) and the reference's ``true = (X, Y, TH)`` (operator, ground truth or camera).
Both are taken as constant-curvature arcs: path length ``S = c * (TH/2) / sin(TH/2)``
with ``c = hypot(X, Y)``; for a straight run the operator gives no heading and
``TH = 2 * atan2(Y, X)`` (the chord of an arc leaves at half the turn).

**DriftFactor** (straight run): wheel travels ``l = S - TH*B/2``, ``r = S + TH*B/2``
(true) and ``l_o, r_o`` the same from the odometry; ``B`` is the track the working
values imply, ``8 * RevCount / (pi * TicksMM)``. The right-wheel scale that makes the
odometry's wheel ratio equal the true one::

    rho = (r / l) / (r_o / l_o)
    DriftFactor' = 8192 * ((1 + DriftFactor / 8192) * rho - 1)

A robot drifting right (``TH < th``) has ``rho < 1``: DriftFactor decreases, as the
thesis says ("if it drifts to right side, reduce value of DriftFactor").

**TicksMM** (straight run): ticks per mm of travel, so ``TicksMM' = TicksMM * s / S``
(``s`` the odometry's path length). A robot that falls short of the commanded
distance (``S < s``) needs a *larger* TicksMM. The thesis's text says the opposite
("if the actual distance is less than [a] meter, then we should decrease value of
Ticksmm"); that contradicts the parameter's definition (ticks per mm) and is not
followed.

**RevCount** (180-degree turn): the odometry's heading is ``dR' - dL`` over RevCount,
so ``RevCount' = RevCount * th / TH``: a robot that turns short needs a *larger*
RevCount. The heading does not involve TicksMM, so RevCount can be calibrated before
or after TicksMM (as the thesis says); it does involve DriftFactor, which is why
DriftFactor comes first.

**Errors against the thesis's achieved accuracy** (Ch. 2.2: under 1 cm per 3 m
straight, under 0.9 deg per 180 deg): a straight run of length ``S`` is scaled to
3 m: the along-track error grows with the distance, ``(S - s) * 3000 / S``; the drift
grows with its square, the lateral offset of an arc of curvature ``(TH - th) / S`` at
3 m, ``(TH - th) / S * 3000**2 / 2``; the linear error is their hypotenuse (the end
point error after 3 m). A turn's error is ``(|TH| - |th|) * 180 / |th|`` degrees
(negative: the robot turns short).

The three values are integers in the firmware. TicksMM's step is ``1/TicksMM`` of the
distance (0.78 % on a P3-DX, 128 ticks/mm): a robot whose true ticks per mm lie near a
half-integer cannot get below about 0.39 % (11.7 mm per 3 m) with TicksMM alone.
:func:`ticks_mm_floor` gives that limit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

DRIFT_SCALE = 8192.0
REV_UNITS = 8.0
THREE_M_MM = 3000.0

#: thesis Ch. 2.2, achieved after calibration
LINEAR_BOUND_MM_PER_3M = 10.0
ROTATION_BOUND_DEG_PER_180 = 0.9


@dataclass(frozen=True)
class Delta:
    """Planar displacement in the frame of the start pose: mm, mm, rad (None: unknown)."""

    x_mm: float
    y_mm: float = 0.0
    th_rad: float | None = None

    def heading(self) -> float:
        """Heading change; from the chord when not measured."""
        if self.th_rad is not None:
            return self.th_rad
        return 2.0 * math.atan2(self.y_mm, self.x_mm)

    def path_mm(self) -> float:
        """Length of the constant-curvature arc from the start to here."""
        c = math.hypot(self.x_mm, self.y_mm)
        half = self.heading() / 2.0
        if abs(half) < 1e-9:
            return c
        return c * half / math.sin(half)


def relative(start, end) -> Delta:
    """``end`` pose (x mm, y mm, th rad) in the frame of ``start``."""
    c, s = math.cos(start[2]), math.sin(start[2])
    dx, dy = end[0] - start[0], end[1] - start[1]
    return Delta(c * dx + s * dy, -s * dx + c * dy, math.remainder(end[2] - start[2], 2 * math.pi))


def track_mm(ticks_mm: float, rev_count: float) -> float:
    """Wheel track the working values imply."""
    return REV_UNITS * rev_count / (math.pi * ticks_mm)


def _wheel_ratio(d: Delta, track: float) -> float:
    s, th = d.path_mm(), d.heading()
    left, right = s - th * track / 2.0, s + th * track / 2.0
    if left <= 0 or right <= 0:
        raise ValueError("not a straight run: a wheel did not move forward")
    return right / left


def drift_factor_exact(drift_factor: float, odo: Delta, true: Delta, track: float) -> float:
    """DriftFactor that makes the odometry's right/left wheel ratio the true one."""
    rho = _wheel_ratio(true, track) / _wheel_ratio(odo, track)
    return DRIFT_SCALE * ((1.0 + drift_factor / DRIFT_SCALE) * rho - 1.0)


def ticks_mm_exact(ticks_mm: float, odo: Delta, true: Delta) -> float:
    """TicksMM that makes the odometry's path length the true one."""
    s_true = true.path_mm()
    if s_true <= 0:
        raise ValueError("the reference shows no forward travel")
    return ticks_mm * odo.path_mm() / s_true


def rev_count_exact(rev_count: float, odo_th: float, true_th: float) -> float:
    """RevCount that makes the odometry's heading change the true one."""
    if true_th == 0 or odo_th * true_th <= 0:
        raise ValueError("the reference shows no turn in the commanded direction")
    return rev_count * odo_th / true_th


@dataclass(frozen=True)
class StraightErrors:
    distance_mm_per_3m: float     # along-track, + = the robot went farther than the odometry says
    drift_mm_per_3m: float        # lateral, + = drifts left of what the odometry says
    linear_mm_per_3m: float       # end-point error after 3 m: hypot of the two

    def as_dict(self) -> dict:
        return {"distance_mm_per_3m": self.distance_mm_per_3m,
                "drift_mm_per_3m": self.drift_mm_per_3m, "linear_mm_per_3m": self.linear_mm_per_3m}


def straight_errors(odo: Delta, true: Delta) -> StraightErrors:
    s_true = true.path_mm()
    if s_true <= 0:
        raise ValueError("the reference shows no forward travel")
    along = (s_true - odo.path_mm()) * THREE_M_MM / s_true
    curvature = (true.heading() - odo.heading()) / s_true
    lateral = curvature * THREE_M_MM ** 2 / 2.0
    return StraightErrors(along, lateral, math.hypot(along, lateral))


def rotation_error_deg_per_180(odo_th: float, true_th: float) -> float:
    """+ = the robot turned farther than the odometry says, - = it turned short."""
    if odo_th == 0:
        raise ValueError("no turn in the odometry")
    return math.degrees(abs(true_th) - abs(odo_th)) * 180.0 / abs(math.degrees(odo_th))


def ticks_mm_floor(true_ticks_mm: float) -> float:
    """Smallest distance error per 3 m an integer TicksMM can reach (mm)."""
    lo = max(1, math.floor(true_ticks_mm))
    return min(abs(1.0 - true_ticks_mm / n) for n in (lo, lo + 1)) * THREE_M_MM


def to_int(name: str, value: float) -> int:
    """Round a corrected value to the firmware's integer, checking its range."""
    lo, hi = {"ticks_mm": (1, 32767), "drift_factor": (-32768, 32767),
              "rev_count": (1, 32767)}[name]
    if not math.isfinite(value):
        raise ValueError(f"{name}: corrected value is not finite")
    v = int(round(value))
    if not lo <= v <= hi:
        raise ValueError(f"{name}: corrected value {v} is outside {lo}..{hi}")
    return v
