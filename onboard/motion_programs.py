"""The motion test programs of thesis Ch. 2.3-2.5 and the analysis of Ch. 2.3-2.6.

Programs are stages of linearly ramped velocity set-points (mm/s, deg/s), sent
continuously, one set-point per SIP (Ch. 2.7: on the Pioneer a desired acceleration
is followed only through a stream of velocity set-points):

* ``linear`` (Ch. 2.3): 0 -> 40 mm/s in 4 s (10 mm/s^2), 40 -> 0 in 4 s, 8 s at rest,
  0 -> 40, 40 -> 0: five stages, 24 s. The text says "5 movements in sequence, each
  movement lasts 4 seconds" but then gives an 8 s rest; we keep the explicit durations
  (the rest is one 8 s stage), so five stages but 24 s, not 20 s.
* ``rotational`` (Ch. 2.4): seven 4 s stages, 0 -> +40 deg/s (CCW), +40 -> -40,
  -40 -> +80, +80 -> +40, +40 -> +80, +80 -> 0, 0 -> -40; 28 s as the text says.
* ``mixed`` (Ch. 2.5): six 4 s stages, v 0 -> 80 mm/s, 80 -> 0, omega 0 -> 40 deg/s,
  40 -> 0, v 0 -> 80, 80 -> 0; 24 s.

``stage_s`` scales every stage (the 8 s rest is two stages' worth); the thesis's is 4 s.

Analysis, per sample k at SIP time t_k with measured velocity v_k:

* acceleration by differences: ``a_k = (v_k - v_{k-1}) / (t_k - t_{k-1})``;
* Eq. 2.1, the accumulated average acceleration of the stage: ``a_r = (v_c - v_s) /
  (t_c - t_s)``, with ``t_s, v_s`` the first sample of the stage;
* Eq. 2.2, distance per cycle ``d_c = (v_s + v_e) t_cycle / 2`` from the measured
  velocities at both ends of the cycle, heading likewise from omega, integrated into a
  trajectory (x += d cos(th + dth/2), ...) compared with the odometry's;
* start-up delay (Ch. 2.6): the onset of motion (first sample whose velocity, in the
  commanded direction, reaches ``eps``) after the first stage starts, minus the same
  onset in a later stage that repeats the first one from rest with warm motors.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Stage:
    duration_s: float
    v0_mmps: float = 0.0
    v1_mmps: float = 0.0
    w0_degps: float = 0.0
    w1_degps: float = 0.0
    label: str = ""

    @property
    def accel_mmps2(self) -> float:
        return (self.v1_mmps - self.v0_mmps) / self.duration_s

    @property
    def alpha_degps2(self) -> float:
        return (self.w1_degps - self.w0_degps) / self.duration_s

    def at(self, tau: float) -> tuple[float, float]:
        f = min(1.0, max(0.0, tau / self.duration_s))
        return (self.v0_mmps + f * (self.v1_mmps - self.v0_mmps),
                self.w0_degps + f * (self.w1_degps - self.w0_degps))


@dataclass(frozen=True)
class Program:
    name: str
    stages: tuple
    repeat_of_first: int        # index of a later stage that repeats stage 0 from rest
    axis: str                   # "v" or "w": the axis the first stage moves

    @property
    def duration_s(self) -> float:
        return sum(s.duration_s for s in self.stages)

    def starts(self) -> list[float]:
        out, t = [], 0.0
        for s in self.stages:
            out.append(t)
            t += s.duration_s
        return out

    def setpoint(self, t: float):
        """(stage index, v mm/s, omega deg/s, a mm/s^2, alpha deg/s^2) at time t;
        index len(stages) and zeros after the end."""
        for k, (t0, s) in enumerate(zip(self.starts(), self.stages)):
            if t < t0 + s.duration_s:
                v, w = s.at(t - t0)
                return k, v, w, s.accel_mmps2, s.alpha_degps2
        return len(self.stages), 0.0, 0.0, 0.0, 0.0


PROGRAM_NAMES = ("linear", "rotational", "mixed")


def program(name: str, stage_s: float = 4.0) -> Program:
    d = float(stage_s)
    if name == "linear":
        st = (Stage(d, 0, 40, label="0 -> 40 mm/s"), Stage(d, 40, 0, label="40 -> 0 mm/s"),
              Stage(2 * d, label="rest"), Stage(d, 0, 40, label="0 -> 40 mm/s"),
              Stage(d, 40, 0, label="40 -> 0 mm/s"))
        return Program(name, st, 3, "v")
    if name == "rotational":
        pts = (0, 40, -40, 80, 40, 80, 0, -40)
        st = tuple(Stage(d, w0_degps=a, w1_degps=b, label=f"{a:+d} -> {b:+d} deg/s")
                   for a, b in zip(pts[:-1], pts[1:]))
        return Program(name, st, 6, "w")
    if name == "mixed":
        st = (Stage(d, 0, 80, label="v 0 -> 80 mm/s"), Stage(d, 80, 0, label="v 80 -> 0 mm/s"),
              Stage(d, w0_degps=0, w1_degps=40, label="w 0 -> 40 deg/s"),
              Stage(d, w0_degps=40, w1_degps=0, label="w 40 -> 0 deg/s"),
              Stage(d, 0, 80, label="v 0 -> 80 mm/s"), Stage(d, 80, 0, label="v 80 -> 0 mm/s"))
        return Program(name, st, 4, "v")
    raise ValueError(f"unknown program {name!r} (known: {', '.join(PROGRAM_NAMES)})")


# ---------------------------------------------------------------------------
# analysis

def differences(t, v) -> np.ndarray:
    """Acceleration by differences; NaN for the first sample (and zero time steps)."""
    t, v = np.asarray(t, float), np.asarray(v, float)
    a = np.full(len(v), np.nan)
    if len(v) > 1:
        dt = np.diff(t)
        with np.errstate(divide="ignore", invalid="ignore"):
            a[1:] = np.where(dt > 0, np.diff(v) / dt, np.nan)
    return a


def accumulated_average(t, v, stage) -> np.ndarray:
    """Eq. 2.1 per stage: (v_c - v_s) / (t_c - t_s) from the stage's first sample."""
    t, v, stage = np.asarray(t, float), np.asarray(v, float), np.asarray(stage)
    out = np.full(len(v), np.nan)
    for k in np.unique(stage):
        idx = np.flatnonzero(stage == k)
        s = idx[0]
        dt = t[idx] - t[s]
        with np.errstate(divide="ignore", invalid="ignore"):
            out[idx] = np.where(dt > 0, (v[idx] - v[s]) / dt, np.nan)
    return out


def integrate_eq22(t, v_mmps, w_degps, start=(0.0, 0.0, 0.0)):
    """Eq. 2.2 trajectory: per cycle d = (v_s + v_e) dt / 2 (heading likewise)."""
    t = np.asarray(t, float)
    v, w = np.asarray(v_mmps, float), np.radians(np.asarray(w_degps, float))
    n = len(t)
    x, y, th = np.zeros(n), np.zeros(n), np.zeros(n)
    if n == 0:
        return x, y, th
    x[0], y[0], th[0] = start
    for k in range(1, n):
        dt = t[k] - t[k - 1]
        d = (v[k - 1] + v[k]) * dt / 2.0
        dth = (w[k - 1] + w[k]) * dt / 2.0
        mid = th[k - 1] + dth / 2.0
        x[k] = x[k - 1] + d * math.cos(mid)
        y[k] = y[k - 1] + d * math.sin(mid)
        th[k] = th[k - 1] + dth
    return x, y, th


def onset(t, v, t_start: float, direction: float, eps: float, t_end: float = math.inf):
    """Time of the first sample in [t_start, t_end) whose velocity in ``direction``
    reaches ``eps``; None if there is none."""
    t, v = np.asarray(t, float), np.asarray(v, float) * (1.0 if direction >= 0 else -1.0)
    idx = np.flatnonzero((t >= t_start) & (t < t_end) & (v >= eps))
    return float(t[idx[0]]) if len(idx) else None


def crossing(t, v, level: float, t_start: float, direction: float = 1.0):
    """Time (interpolated between samples) the velocity in ``direction`` first reaches
    ``level`` after ``t_start``; None if never."""
    t = np.asarray(t, float)
    v = np.asarray(v, float) * (1.0 if direction >= 0 else -1.0)
    idx = np.flatnonzero((t >= t_start) & (v >= level))
    if not len(idx):
        return None
    k = idx[0]
    if k == 0 or t[k - 1] < t_start or v[k] == v[k - 1]:
        return float(t[k])
    return float(t[k - 1] + (level - v[k - 1]) * (t[k] - t[k - 1]) / (v[k] - v[k - 1]))
