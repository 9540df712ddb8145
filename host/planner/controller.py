"""One control cycle of the decentralised deployment controller.

:func:`control` turns the sensed state of a set of robots (one team, a batch
of independent teams, or one robot's local view) into generalised forces,
collision-avoidance flags and layer depths. Every robot's output depends only
on robots within its communication range (neighbourhood) and its alert
distance (collision sensing). :mod:`sim` integrates the result; :mod:`live`
turns it into motion commands.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import avoidance, laws, native, neighbours
from .dynamics import State, accelerations
from .params import Params


@dataclass
class Controls:
    fx: np.ndarray
    fy: np.ndarray
    ft: np.ndarray
    alert: np.ndarray       # CA I active
    depth: np.ndarray       # layer depth (1 = border), 0 if not computed
    released: np.ndarray    # CA II: allowed to move
    guard: np.ndarray       # contact guard active
    src: np.ndarray         # neighbourhood edges
    dst: np.ndarray
    dist: np.ndarray
    radius: np.ndarray
    sense_pairs: tuple | None   # (src, dst) within the guard's sensing range
    dropped: int = 0            # robots left out (non-finite state or masked)


def control(state: State, p: Params, radius, group=None, valid=None,
            released=None, depth_needed: bool = True, path: str = "auto") -> Controls:
    """Forces of every robot for one cycle.

    ``radius`` (per robot) is used by the contact guard; ``valid`` masks robots
    that are dropped (bad or stale state); ``released`` is the latched CA II
    release state from the previous cycle (None = nobody released yet).
    ``depth_needed=False`` skips the layer depths once every robot is released
    (they no longer affect the control; depths are then returned as zeros).

    ``path``: ``"auto"`` uses the native kernel (:mod:`native`) when it is available,
    ``"numpy"`` this module's reference implementation, ``"dense"``/``"spatial"``
    force the kernel's all-pairs or grid candidate search.
    """
    if path != "numpy":
        dense_max = {"dense": 1 << 62, "spatial": 0}.get(path)
        out = native.control(state, p, radius, group, valid, released, depth_needed, dense_max)
        if out is not None:
            return Controls(out["fx"], out["fy"], out["ft"], out["alert"].view(bool),
                            out["depth"], out["released"].view(bool), out["guard"].view(bool),
                            out["src"], out["dst"], out["dist"],
                            np.asarray(radius, dtype=float),
                            (out["ssrc"], out["sdst"]) if p.avoidance != "none" and p.guard
                            else None, out["dropped"])
        if path != "auto":
            raise RuntimeError("native planner kernel unavailable")
    n = len(state.x)
    x, y = state.x, state.y
    pts = np.column_stack([x, y])
    finite = np.isfinite(pts).all(axis=1) & np.isfinite(state.th) & \
        np.isfinite(state.vx) & np.isfinite(state.vy) & np.isfinite(state.om)
    valid = finite if valid is None else (np.asarray(valid, dtype=bool) & finite)
    src, dst = neighbours.neighbour_edges(p.neighbourhood, pts, p.comm_range, group, valid)
    fx, fy, ft = laws.forces(x, y, state.th, src, dst, p)
    dist = np.hypot(x[src] - x[dst], y[src] - y[dst])

    alert = np.zeros(n, dtype=bool)
    guard = np.zeros(n, dtype=bool)
    sense_pairs = None
    depth = np.zeros(n, dtype=np.int64)
    rel = np.ones(n, dtype=bool)
    if p.avoidance != "none":
        rmax = float(np.max(radius)) if len(radius) else 0.0
        sense = max(p.alert_distance_m, guard_range(rmax, p) if p.guard else 0.0, 1e-9)
        gsrc, gdst = neighbours.range_edges(pts, sense, group, valid)
        dd = np.hypot(x[gsrc] - x[gdst], y[gsrc] - y[gdst])
        inside = dd < p.alert_distance_m
        alert = avoidance.alert_flags(x, y, state.vx, state.vy, gsrc[inside], gdst[inside], n)
        rx, ry = avoidance.resistive_force(state.vx, state.vy, p.k_c, alert)
        fx = fx + rx
        fy = fy + ry
        if p.guard:
            sense_pairs = (gsrc, gdst)
    if p.avoidance == "layered":
        prev = np.zeros(n, dtype=bool) if released is None else released
        if depth_needed or not prev.all():
            depth, _ = avoidance.layer_depths(x, y, src, dst, n, p.max_sector_rad)
            rel = avoidance.release(prev, depth, dist, src, dst, n, p.release_distance,
                                    p.release_rule, p.release_latch)
    # a dropped robot exerts and receives nothing, and is not driven
    bad = ~valid
    if bad.any():
        fx = np.where(bad, 0.0, fx)
        fy = np.where(bad, 0.0, fy)
        ft = np.where(bad, 0.0, ft)
    return Controls(fx, fy, ft, alert, depth, rel, guard, src, dst, dist, radius, sense_pairs,
                    int(np.count_nonzero(bad)))


def stopping_path(speed, p: Params):
    """Worst-case path length of a robot moving at ``speed`` that may accelerate
    for one more step and then brakes at (90 % of) the acceleration limit."""
    s = np.abs(speed) + p.a_max * p.dt
    a = 0.9 * p.a_max
    return s * p.dt + s * s / (2.0 * a)


def guard_range(radius_max: float, p: Params) -> float:
    """Centre distance within which the contact guard must sense other robots."""
    return 2.0 * radius_max + p.guard_margin_m + 2.0 * float(stopping_path(p.v_max, p))


def turn_margin(speed, p: Params):
    """Largest separating speed that turning can take away from a nonholonomic
    robot before it stops: its velocity direction may rotate by up to
    ``omega_max * T`` within its stopping time ``T = |v| / (0.9 a_max) + dt``."""
    if p.robot != "nonholonomic":
        return np.zeros_like(speed)
    T = np.abs(speed) / (0.9 * p.a_max) + p.dt
    return np.abs(speed) * np.sin(np.minimum(p.omega_max * T, np.pi / 2))


def contact_guard(state: State, radius, gsrc, gdst, ax, ay, p: Params):
    """Braking guard (an addition to CA I, see docs/planner.md).

    Robot i brakes at the acceleration limit when, for some robot j, the gap
    ``d_ij - r_i - r_j - margin`` is no larger than the sum of both robots'
    worst-case stopping paths and the pair would be approaching after this
    step's commanded accelerations (the test of 4.18 on the predicted
    velocities). For nonholonomic robots "approaching" includes separating more
    slowly than turning could undo before they stop (:func:`turn_margin`), so
    that robots sliding past each other at close range brake too. The test is
    symmetric, so both robots of a pair brake; each then travels at most its
    stopping path.
    """
    n = len(state.x)
    if len(gsrc) == 0:
        return np.zeros(n, dtype=bool)
    x, y = state.x, state.y
    vx = state.vx + ax * p.dt
    vy = state.vy + ay * p.dt
    px, py = x[gdst] - x[gsrc], y[gdst] - y[gsrc]
    d = np.hypot(px, py)
    sep = (px * (vx[gdst] - vx[gsrc]) + py * (vy[gdst] - vy[gsrc])) / np.maximum(d, 1e-9)
    speed = np.hypot(state.vx, state.vy)
    kappa = turn_margin(speed, p)
    app = sep < kappa[gsrc] + kappa[gdst] - avoidance.APPROACH_EPS
    stop = stopping_path(speed, p)
    gap = d - radius[gsrc] - radius[gdst] - p.guard_margin_m
    danger = app & (gap <= stop[gsrc] + stop[gdst])
    return np.bincount(gsrc[danger], minlength=n) > 0


def step_accelerations(state: State, c: Controls, mass, inertia, p: Params,
                       path: str = "auto"):
    """Accelerations of one step: the law through (4.5) and the limits; robots
    held by CA II and robots the guard stops brake instead (native kernel unless
    ``path="numpy"``)."""
    if path != "numpy":
        released = c.released if p.avoidance == "layered" else np.ones(len(state.x), bool)
        out = native.accelerations(state, c.fx, c.fy, c.ft, released, c.radius, mass, inertia,
                                   c.sense_pairs, p)
        if out is not None:
            ax, ay, alpha, at, c.guard = out
            return ax, ay, alpha, at
    hold = None
    if p.avoidance == "layered":
        hold = ~c.released
    ax, ay, alpha, at = accelerations(state, c.fx, c.fy, c.ft, mass, inertia, p, hold=hold)
    if c.sense_pairs is not None:
        # braking changes the predicted velocities, so repeat until the braking
        # set is stable (it only grows; a few rounds at most)
        guard = np.zeros(len(state.x), dtype=bool)
        cur = (ax, ay, alpha, at)
        first = contact_guard(state, c.radius, c.sense_pairs[0], c.sense_pairs[1], ax, ay, p)
        if first.any():
            bx, by, balpha, bat = accelerations(state, c.fx, c.fy, c.ft, mass, inertia, p,
                                                hold=np.ones(len(state.x), dtype=bool))
        for _ in range(len(state.x) + 1 if first.any() else 0):
            g = contact_guard(state, c.radius, c.sense_pairs[0], c.sense_pairs[1],
                              cur[0], cur[1], p) | guard
            if np.array_equal(g, guard):
                break
            guard = g
            # braking robots keep their commanded turn (a nonholonomic robot
            # stopped by the guard can still re-orient)
            cur = (np.where(guard, bx, ax), np.where(guard, by, ay), alpha,
                   np.where(guard, bat, at))
        c.guard = guard
        ax, ay, alpha, at = cur
    return ax, ay, alpha, at
