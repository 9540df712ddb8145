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
MOVE_S = 3.3                   # a one-tile move, rest to rest (firmware simulator, at its limits)


_U = (np.arange(32) + 0.5) / 32
_W = np.minimum(_U, 1.0 - _U)
_W = _W / _W.sum()                     # triangular speed profile over the movement


def _followed(t0: float, t1: float, t: float, tau_s: float) -> float:
    """Mean of exp(-(t - s) / tau) over the movement s in [t0, t1] (triangular weights)."""
    s = t0 + _U * max(0.0, t1 - t0)
    return float(np.sum(_W * np.exp(-np.maximum(0.0, t - s) / tau_s)))


def settled(times, settles, values, tau_s: float = TAU_S, trigger_s: float = TRIGGER_S,
            poses=None):
    """Estimated settled values, ``[samples, sensors]``, of samples in the order they
    were taken: ``times`` their registration times (s), ``settles`` their settle times
    (s, rest to trigger), ``values`` the readings (NaN = invalid). ``poses``: each
    sample's ``(tile_x, tile_y, heading_deg)``; with them a sample taken after a transit
    (the last sample neither on this tile nor on a neighbouring one along the heading) is
    estimated from the tile the cart came from (:func:`_after_transit`), and after a turn
    only the last ``MOVE_S`` before the rest count as the move."""
    vals = np.asarray(values, float)
    out = vals.copy()
    if tau_s <= 0 or len(vals) < 2:
        return out
    latch = np.asarray(times, float) - trigger_s + LATCH_S
    rest = latch - LATCH_S - np.asarray(settles, float)
    seen = {}                                   # tile -> index of its latest sample
    for k in range(len(vals)):
        if poses is not None:
            came = _approach_tiles(poses[k])
            if k and tuple(poses[k - 1][:2]) not in came | {tuple(poses[k][:2])}:
                _after_transit(k, [seen[t] for t in came if t in seen], vals, out, latch, rest, tau_s)
                seen[tuple(poses[k][:2])] = k
                continue
            seen[tuple(poses[k][:2])] = k
        if k == 0:
            continue
        dt = latch[k] - latch[k - 1]
        if not (0 < dt < GAP_S) or rest[k] < latch[k - 1]:
            continue
        e = math.exp(-dt / tau_s)
        depart = latch[k - 1] - LATCH_S + trigger_s
        if poses is not None:                   # a turn before the move: the move is the last MOVE_S
            depart = max(depart, rest[k] - MOVE_S)
        g = _followed(depart, rest[k], latch[k], tau_s)
        est = (vals[k] - (vals[k - 1] - out[k - 1]) * e - out[k - 1] * g) / (1.0 - g)
        ok = np.isfinite(est)
        out[k, ok] = est[ok]
    return out


def _approach_tiles(pose):
    """The two tiles a cart with this pose can have come from: one tile back or ahead."""
    x, y, h = int(pose[0]), int(pose[1]), int(round(pose[2])) % 360
    dx, dy = {0: (1, 0), 90: (0, 1), 180: (-1, 0), 270: (0, -1)}.get(h, (0, 0))
    return {(x - dx, y - dy), (x + dx, y + dy)}


def _after_transit(k, src, vals, out, latch, rest, tau_s):
    """Sample ``k`` came through tiles already scanned: its last move (``MOVE_S``, to its
    rest) started on one of the tiles along its heading; with their settled values ``A_n``
    (the mean if both were scanned) as the air it came from, ``A = (s - A_n g) / (1 - g)``
    (what the sensor still lagged at the move's start, unknown, is taken as settled).
    Without a scanned neighbour the raw reading stays."""
    if not src or rest[k] - MOVE_S < latch[k - 1]:
        return
    a_n = np.mean([out[j] for j in src], axis=0)
    g = _followed(rest[k] - MOVE_S, rest[k], latch[k], tau_s)
    est = (vals[k] - a_n * g) / (1.0 - g)
    ok = np.isfinite(est)
    out[k, ok] = est[ok]
