"""The MMT cart's 72 K-type thermocouples: where they are and how they respond.

Geometry (thesis Ch. 5.2.2): 8 levels one foot apart, 0.5 ft ... 7.5 ft above the
floor, each a 3 x 3 grid equally spaced over the 2 ft x 2 ft footprint (8 in apart).
Sensor index ``i = 9 * level + 3 * row + col``: row 0..2 from the cart's front to its
back, col 0..2 from its left to its right, facing the cart's heading. Interface-box
channel ``101 + i``.

Response: first-order lag towards the air temperature where the sensor is
(``tau_s``, 2.6 s by default), a fixed bias per sensor drawn uniformly within
``+-bias_c`` (2.2 C: the standard tolerance of a K-type thermocouple), and white
noise of ``noise_c`` per reading.
"""
from __future__ import annotations

import math

import numpy as np

FT = 0.3048
N_LEVELS, N_ROWS, N_COLS = 8, 3, 3
N_SENSORS = N_LEVELS * N_ROWS * N_COLS
SPACING_M = 8 * 0.0254

_idx = np.arange(N_SENSORS)
LEVEL = _idx // 9
ROW = (_idx // 3) % 3
COL = _idx % 3
#: offsets in the cart frame: forward, left, up (metres)
OFFSET_FWD = (1 - ROW) * SPACING_M
OFFSET_LEFT = (1 - COL) * SPACING_M
HEIGHT_M = (LEVEL + 0.5) * FT


def sensor_positions(x_m: float, y_m: float, theta: float):
    """Floor-frame positions of the 72 sensors of a cart centred at (x, y) facing theta."""
    c, s = math.cos(theta), math.sin(theta)
    px = x_m + c * OFFSET_FWD - s * OFFSET_LEFT
    py = y_m + s * OFFSET_FWD + c * OFFSET_LEFT
    return px, py, HEIGHT_M


class CartSensors:
    def __init__(self, field, rng: np.random.Generator, tau_s: float = 2.6, bias_c: float = 2.2,
                 noise_c: float = 0.1):
        self.field = field
        self.rng = rng
        self.tau_s = float(tau_s)
        self.noise_c = float(noise_c)
        self.bias = rng.uniform(-bias_c, bias_c, N_SENSORS) if bias_c > 0 else np.zeros(N_SENSORS)
        self.temp = None            # lagged sensor temperatures (no bias, no noise)
        self.pose = None
        self.t = None
        self.rest_pose = None       # where the cart stands before any pose is known
        self._air = (None, None)    # (pose, its air temperatures): the field is static

    def air(self, pose=None) -> np.ndarray:
        """Air temperature at the 72 sensors (read-only; the last pose's is kept: a cart at
        rest is asked for the same pose at every ground-truth message and reading)."""
        pose = tuple(pose or self.pose)
        if self._air[0] != pose:
            vals = self.field.temperature(*sensor_positions(*pose))
            vals.flags.writeable = False
            self._air = (pose, vals)
        return self._air[1]

    def set_pose(self, pose, t: float):
        """The cart is at ``pose`` from time ``t`` on (integrates the lag up to ``t``)."""
        if self.pose is None:
            self.pose, self.t = tuple(pose), t
            self.temp = self.air()
            return
        self.advance(t)
        self.pose = tuple(pose)

    def advance(self, t: float):
        if self.t is None or t <= self.t:
            return
        a = 1.0 - math.exp(-(t - self.t) / self.tau_s) if self.tau_s > 0 else 1.0
        self.temp = self.temp + a * (self.air() - self.temp)
        self.t = t

    def read(self, t: float) -> np.ndarray:
        """What the thermocouples read at ``t`` (lag, bias, noise)."""
        if self.pose is None and self.rest_pose is not None:
            self.set_pose(self.rest_pose, t)    # no robot yet: the cart stands where it starts
        self.advance(t)
        return self.temp + self.bias + self.rng.normal(0.0, self.noise_c, N_SENSORS)
