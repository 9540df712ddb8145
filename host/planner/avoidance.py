"""Collision avoidance I (slowing down, Ch. 4.3) and II (layer-by-layer
spreading out, Ch. 4.4).

CA I. A robot that senses another robot within the alerting distance checks
whether the two are approaching with the angle (4.18)::

    alpha = arccos( v_ij . p_ij / (|v_ij| |p_ij|) )

with ``p_ij = p_j - p_i`` (position of R_j relative to R_i) and
``v_ij = v_j - v_i``; they get closer iff alpha > 90 deg (Fig. 4.7a), pass by at
90 deg, move apart below 90 deg. (The text calls v_ij "the velocity of R_i
relative to R_j"; with that vector the inequality would be reversed. The sign
used here is the one for which d|p_ij|/dt < 0 <=> alpha > 90 deg.) A robot with
at least one approaching robot inside the alert distance adds the resistive force
(4.19) ``f_r = -k_c v_i``.

CA II. Layer depth: a robot whose neighbours all lie in one sector of angle at
most ``max_sector`` (1.2 pi by default, Figs. 4.26/4.27) is on the border, depth 1;
every other robot takes the smallest depth among its neighbours plus one.
Iterated (synchronous rounds, each robot reading only its neighbours' depths)
to convergence. Robots without neighbours are on the border. Depths are
1-based as in the thesis figures (``layer_depth_t`` publishes ``depth - 1`` so
that 0 is the outer layer).

Release rule (the thesis says inner robots "keep stationary" until "space is
left out" by the outer ones; the exact trigger is not given): a robot at depth
1 is released; a deeper robot is released once every neighbour with a smaller
depth is at least ``release_distance`` away (default a/2). Release latches.
"""
from __future__ import annotations

import numpy as np

UNSET = np.iinfo(np.int32).max // 2


def approach_angle(px_ij, py_ij, vx_ij, vy_ij):
    """(4.18) angle between p_ij and v_ij in radians; nan when either is zero."""
    num = px_ij * vx_ij + py_ij * vy_ij
    den = np.hypot(px_ij, py_ij) * np.hypot(vx_ij, vy_ij)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
    return np.arccos(np.clip(c, -1.0, 1.0))


#: closing rates this close to zero (m^2/s for p_ij . v_ij, m/s for the guard) are
#: rounding residues of robots at rest, not an approach
APPROACH_EPS = 1e-9


def approaching(px_ij, py_ij, vx_ij, vy_ij):
    """True where alpha > 90 deg, i.e. the pair is getting closer (dot < 0); robots at
    rest to rounding (|dot| <= APPROACH_EPS) are not approaching."""
    return (px_ij * vx_ij + py_ij * vy_ij) < -APPROACH_EPS


def alert_flags(x, y, vx, vy, src, dst, n):
    """Per robot: at least one robot of the (alert-distance) pair list approaching.

    ``src, dst`` are directed pairs already within the alert distance."""
    if len(src) == 0:
        return np.zeros(n, dtype=bool)
    app = approaching(x[dst] - x[src], y[dst] - y[src], vx[dst] - vx[src], vy[dst] - vy[src])
    return np.bincount(src[app], minlength=n) > 0


def resistive_force(vx, vy, k_c, alert):
    """(4.19) ``f_r = -k_c v`` where alerted, 0 elsewhere."""
    s = np.where(alert, -k_c, 0.0)
    return s * vx, s * vy


def border_flags(x, y, src, dst, n, max_sector):
    """True for robots whose neighbours all lie in one sector <= max_sector.

    Equivalent test: the largest angular gap between consecutive neighbour
    bearings is at least ``2 pi - max_sector``. Robots with 0 or 1 neighbours
    are on the border."""
    border = np.ones(n, dtype=bool)
    if len(src) == 0:
        return border
    ang = np.arctan2(y[dst] - y[src], x[dst] - x[src])
    order = np.lexsort((ang, src))
    s, a = src[order], ang[order]
    start = np.r_[0, np.flatnonzero(s[1:] != s[:-1]) + 1]
    end = np.r_[start[1:], len(s)]
    gaps = np.diff(a, append=np.nan)
    last = end - 1
    gaps[last] = a[start] + 2 * np.pi - a[last]       # wrap-around gap
    maxgap = np.maximum.reduceat(gaps, start)
    nodes = s[start]
    border[nodes] = maxgap >= (2 * np.pi - max_sector) - 1e-12
    return border


def layer_depths(x, y, src, dst, n, max_sector, max_rounds: int | None = None):
    """Distributed layer depth, iterated to convergence. Returns (depth, rounds)."""
    border = border_flags(x, y, src, dst, n, max_sector)
    depth = np.where(border, 1, UNSET).astype(np.int64)
    rounds = 0
    limit = n + 1 if max_rounds is None else max_rounds
    while rounds < limit:
        best = np.full(n, UNSET, dtype=np.int64)
        if len(src):
            np.minimum.at(best, src, depth[dst])
        new = np.where(border, 1, np.minimum(best + 1, UNSET))
        rounds += 1
        if np.array_equal(new, depth):
            break
        depth = new
    # components without a border robot (cannot happen for finite sets) stay UNSET
    return np.where(depth >= UNSET, 0, depth), rounds


def layer_round(border, depth_prev, src, dst, n):
    """One round of the depth exchange (what each robot computes from the depths
    its neighbours last announced): 1 on the border, else min neighbour + 1."""
    best = np.full(n, UNSET, dtype=np.int64)
    if len(src):
        np.minimum.at(best, src, np.where(depth_prev[dst] > 0, depth_prev[dst], UNSET))
    return np.where(border, 1, np.where(best >= UNSET, 0, best + 1))


def release(released, depth, dist, src, dst, n, release_distance, rule="distance",
            latch=True):
    """Release of held robots (CA II). A robot at depth 1 is released; a deeper one is
    released when no neighbour with a smaller depth holds it: ``rule="distance"``
    holds while such a neighbour is closer than ``release_distance``,
    ``rule="released"`` while such a neighbour is not released itself (``released``
    is the previous cycle's state). With ``latch`` a released robot stays released."""
    prev = np.asarray(released, dtype=bool)
    rel = (prev if latch else np.zeros(n, dtype=bool)) | (depth <= 1)
    if len(src):
        outer = depth[dst] < depth[src]
        if rule == "distance":
            blocking = outer & (dist < release_distance)
        else:
            blocking = outer & ~prev[dst]
        held = np.bincount(src[blocking], minlength=n) > 0
        rel = rel | ~held
    else:
        rel = np.ones(n, dtype=bool)
    return rel
