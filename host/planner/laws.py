"""Control laws (4.7) and (4.8): generalised forces f_ix, f_iy, f_itheta (4.6).

All functions work on directed edge lists ``(src, dst)`` (see :mod:`neighbours`),
so one call serves one robot, one team or a batch of teams.

Sign convention. The thesis writes the unit vector as ``x_ij / d_ij`` with
``x_ij = x_j - x_i``; with that vector a positive ``sign(a - d) |a - d|^c`` would
pull R_i *towards* R_j when it is too close, the opposite of the stated intent
("when d_ij < a_ij a repulsive force pushes the robots apart"). The laws are
implemented with the unit vector from R_j to R_i, ``u_ij = (p_i - p_j) / d_ij``,
which gives the behaviour the text describes (repulsion below a_ij, attraction
above it; for 4.8 zero force at d = a when b = 2a, c_r = c_a, k_r = k_a).

Torque. ``f_itheta = chi (atan2(sum_j w_ij y_j - y_i, sum_j w_ij x_j - x_i) - theta_i)``
with the angle difference wrapped to (-pi, pi]. (The printed ``atan2(x, y)``
argument order would measure the bearing from the y axis; the standard
``atan2(dy, dx)`` is used so that the torque turns R_i towards the centre of its
neighbourhood, as the text says.)

Weights. ``weights="uniform"`` gives w_ij = 1/|N_i| (so that sum_j w_ij = 1, as
(4.7) requires); ``"unit"`` gives w_ij = 1 (the "w_ij = 1" of Ch. 4.3.1 read
literally) for the forces; the neighbourhood centre always uses normalised weights.

Poduri's critical neighbours (Ch. 4.2.5, "number of critical connections k = 6"):
in (4.8) the attractive term acts only on the K nearest neighbours of R_i (all
of them when R_i has at most K); the repulsive term acts on every neighbour.
"""
from __future__ import annotations

import numpy as np

from .params import Params


#: distance below which a robot counts as standing at its neighbourhood's centre
CENTRE_EPS_M = 1e-9


def wrap(a):
    """Angle(s) wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)


def power_law(d, a, k, c):
    """(4.7) pair magnitude ``k sign(a - d) |a - d|^c`` (positive = repulsive)."""
    e = a - np.asarray(d, dtype=float)
    return k * np.sign(e) * np.abs(e) ** c


def inverse_power_law(d, b, k_r, k_a, c_r, c_a, critical=True, eps=1e-6):
    """(4.8) pair magnitude ``k_r / d^c_r - k_a sign(b - d) / |b - d|^c_a``
    (positive = repulsive). The attraction is only applied where ``critical``.
    For d >= b the attraction is held at its value at ``b - eps`` (the printed
    formula flips sign past b; holding it keeps a stretched link attractive)."""
    d = np.maximum(np.asarray(d, dtype=float), eps)
    gap = np.maximum(b - d, eps)
    rep = k_r / d ** c_r
    att = k_a / gap ** c_a
    return rep - np.where(critical, att, 0.0)


def critical_mask(src, dist, K: int):
    """True for edges to one of the K nearest neighbours of ``src`` (ties by order)."""
    if K <= 0 or len(src) == 0:
        return np.ones(len(src), dtype=bool)
    order = np.lexsort((dist, src))
    s = src[order]
    start = np.r_[0, np.flatnonzero(s[1:] != s[:-1]) + 1]
    counts = np.diff(np.r_[start, len(s)])
    rank = np.arange(len(s)) - np.repeat(start, counts)
    mask = np.empty(len(src), dtype=bool)
    mask[order] = rank < K
    return mask


def edge_weights(src, n: int, kind: str):
    deg = np.bincount(src, minlength=n).astype(float)
    if kind == "unit":
        return np.ones(len(src)), deg
    return 1.0 / deg[src], deg


def pair_magnitudes(dist, src, p: Params):
    """Per-edge signed force magnitude of the configured law (positive = repulsive),
    clamped to ``p.pair_force_max_n``."""
    if p.law == "4.7":
        m = power_law(dist, p.a, p.k, p.order)
    else:
        crit = critical_mask(src, dist, p.critical_neighbours)
        m = inverse_power_law(dist, p.b, p.k_r, p.k_a, p.order, p.order, crit)
    return np.clip(m, -p.pair_force_max_n, p.pair_force_max_n)


def forces(x, y, theta, src, dst, p: Params):
    """Generalised forces (f_x, f_y, f_theta) of every point from its edges.

    Points without neighbours get zero force and zero torque. Coincident pairs
    (d = 0) contribute nothing (no direction is defined).
    """
    n = len(x)
    fx = np.zeros(n)
    fy = np.zeros(n)
    ft = np.zeros(n)
    if len(src) == 0:
        return fx, fy, ft
    dx = x[src] - x[dst]
    dy = y[src] - y[dst]
    d = np.hypot(dx, dy)
    ok = d > 1e-9
    dsafe = np.where(ok, d, 1.0)
    w, deg = edge_weights(src, n, p.weights)
    mag = np.where(ok, pair_magnitudes(d, src, p) * w / dsafe, 0.0)
    fx = np.bincount(src, weights=mag * dx, minlength=n)
    fy = np.bincount(src, weights=mag * dy, minlength=n)
    # torque towards the (normalised-weight) centre of the neighbourhood
    wn = 1.0 / deg[src]
    cx = np.bincount(src, weights=wn * x[dst], minlength=n)
    cy = np.bincount(src, weights=wn * y[dst], minlength=n)
    # a robot at the centre of its neighbourhood (to rounding, e.g. inside a symmetric
    # lattice) has no direction to turn to: no torque
    ex, ey = cx - x, cy - y
    has = (deg > 0) & (np.hypot(ex, ey) > CENTRE_EPS_M)
    bearing = np.arctan2(ey, ex)
    ft = np.where(has, p.chi * wrap(bearing - theta), 0.0)
    return fx, fy, ft
