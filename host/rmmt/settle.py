"""The settled sensor values of a scan, estimated from the thermocouples' first-order
response instead of waited out (dissertation Ch. 5.2.2: 3 s at each tile with sensors
of time constant ``tau`` about 2.6 s).

Each sample is one box scan, latched at a known time: ``trigger_s`` before the daemon
registers it (``utime``; the box latches 50 ms after the trigger goes high), and
``settle_s`` after the cart came to rest (both in the dataset). Between two samples
the sensor ``i`` reads ``s`` with

    s(t_k) = A_k + (s(t_{k-1}) - A_{k-1}) E + (A_{k-1} - A_k) g

where ``A`` is the settled value (the air where the sensor stands, plus its bias),
``E = exp(-(t_k - t_{k-1}) / tau)`` the decay of what was still unsettled at the last
sample, and ``g`` the part of the change of air not yet followed: the mean of
``exp(-(t_k - t) / tau)`` over the movement (from the last sample's registration to
this one's rest), weighted by a triangular speed profile (a one-tile move at the
firmware's limits accelerates, then brakes): exact where the air changes linearly
along the way. So

    A_k = (s_k - (s_{k-1} - A_{k-1}) E - A_{k-1} g) / (1 - g),

a recursion from the first sample (taken after the cart stood still: ``A = s``). The
bias passes through unchanged; the noise grows by about ``1 / (1 - g)`` (x1.4 at a
1.8 s settle). A reading that is invalid here or at the last sample restarts the
recursion for that sensor from the raw reading.
"""
from __future__ import annotations

import math

import numpy as np

TAU_S = 2.6                    # K thermocouples of the cart (thesis); the simulator's default
TRIGGER_S = 2.0                # the daemon's trigger pulse: latch to registration
LATCH_S = 0.05                 # the box latches this long after the trigger goes high
GAP_S = 120.0                  # a longer gap between samples (a pause): start afresh


_U = (np.arange(32) + 0.5) / 32
_W = np.minimum(_U, 1.0 - _U)
_W = _W / _W.sum()                     # triangular speed profile over the movement


def _followed(t0: float, t1: float, t: float, tau_s: float) -> float:
    """Mean of exp(-(t - s) / tau) over the movement s in [t0, t1] (triangular weights)."""
    s = t0 + _U * max(0.0, t1 - t0)
    return float(np.sum(_W * np.exp(-np.maximum(0.0, t - s) / tau_s)))


def settled(times, settles, values, tau_s: float = TAU_S, trigger_s: float = TRIGGER_S):
    """Estimated settled values, ``[samples, sensors]``, of samples in the order they
    were taken: ``times`` their registration times (s), ``settles`` their settle times
    (s, rest to trigger), ``values`` the readings (NaN = invalid)."""
    vals = np.asarray(values, float)
    out = vals.copy()
    if tau_s <= 0 or len(vals) < 2:
        return out
    latch = np.asarray(times, float) - trigger_s + LATCH_S
    rest = latch - LATCH_S - np.asarray(settles, float)
    for k in range(1, len(vals)):
        dt = latch[k] - latch[k - 1]
        if not (0 < dt < GAP_S) or rest[k] < latch[k - 1]:
            continue
        e = math.exp(-dt / tau_s)
        g = _followed(latch[k - 1] - LATCH_S + trigger_s, rest[k], latch[k], tau_s)
        est = (vals[k] - (vals[k - 1] - out[k - 1]) * e - out[k - 1] * g) / (1.0 - g)
        ok = np.isfinite(est)
        out[k, ok] = est[ok]
    return out
