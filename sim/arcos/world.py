"""The shared 2-D world: wall segments, robot discs, collisions, sonar ranges.

Units: metres and radians for poses, millimetres for sonar ranges. Robots are
discs; walls are line segments (a wall is hit when a disc's centre comes
closer than its radius). A robot whose next step would bring it deeper into
another robot or a wall is blocked for that step (its wheels stall).

A robot may tow a cart (the RMMT cart, docs/rmmt.md): a disc rigidly attached
``offset`` metres along its heading (negative: behind). *Cart obstacles* are
axis-aligned boxes on the floor that only towed carts meet (a blocked tile of a
data-centre layout: the robot's own body is not checked against the room's racks
either); a step that would bring a cart deeper into one is blocked, so the robot
stalls pulling it.
"""
from __future__ import annotations

import math

import numpy as np

_EPS = 1e-12


class World:
    def __init__(self, walls=None, cart_obstacles=None):
        w = np.asarray(walls if walls is not None and len(walls) else np.zeros((0, 4)), float)
        if w.ndim != 2 or w.shape[1] != 4:
            raise ValueError("walls must be a list of [x1, y1, x2, y2] segments (metres)")
        self.walls = w
        b = np.asarray(cart_obstacles if cart_obstacles is not None and len(cart_obstacles)
                       else np.zeros((0, 4)), float)
        if b.ndim != 2 or b.shape[1] != 4:
            raise ValueError("cart obstacles must be a list of [x0, y0, x1, y1] boxes (metres)")
        self.boxes = np.c_[np.minimum(b[:, 0], b[:, 2]), np.minimum(b[:, 1], b[:, 3]),
                           np.maximum(b[:, 0], b[:, 2]), np.maximum(b[:, 1], b[:, 3])]
        self.cart_contacts = 0
        self._pairs_prev = None
        self.block_pairs = None
        self.contact_events = 0
        self.collisions_now = 0

    # ------------------------------------------------------------------
    def wall_distance(self, x, y):
        """Distance from each point to every wall, shape (N, M)."""
        if not len(self.walls):
            return np.full((len(x), 0), np.inf)
        ax, ay, bx, by = (self.walls[:, k][None, :] for k in range(4))
        ex, ey = bx - ax, by - ay
        l2 = ex * ex + ey * ey
        px, py = x[:, None] - ax, y[:, None] - ay
        s = np.clip((px * ex + py * ey) / np.maximum(l2, _EPS), 0.0, 1.0)
        dx, dy = px - s * ex, py - s * ey
        return np.hypot(dx, dy)

    def blocked(self, x, y, nx, ny, radius, max_iter: int = 4):
        """Robots whose move (x, y) -> (nx, ny) would deepen a contact.

        A robot is blocked when its own step would bring it deeper into another
        robot (at that robot's candidate position: new if it moves, old if it is
        blocked; iterated until stable) or into a wall. Pairs that blocked each
        other are kept in :attr:`block_pairs` for contact counting.
        """
        n = len(x)
        out = np.zeros(n, bool)
        self.block_pairs = np.zeros((n, n), bool)
        if len(self.walls):
            dn = self.wall_distance(nx, ny)
            do = self.wall_distance(x, y)
            out |= ((dn < radius[:, None]) & (dn < do - 1e-9)).any(axis=1)
        if n > 1:
            rr = radius[:, None] + radius[None, :]
            for _ in range(max_iter):
                px = np.where(out, x, nx)
                py = np.where(out, y, ny)
                d_new = np.hypot(nx[:, None] - px[None, :], ny[:, None] - py[None, :])
                d_old = np.hypot(x[:, None] - px[None, :], y[:, None] - py[None, :])
                hit = (d_new < rr) & (d_new < d_old - 1e-9)
                np.fill_diagonal(hit, False)
                self.block_pairs |= hit
                more = hit.any(axis=1) & ~out
                if not more.any():
                    break
                out |= more
        return out

    def box_distance(self, x, y):
        """Distance from each point to every cart obstacle (0 inside), shape (N, M)."""
        b = self.boxes
        dx = np.maximum(np.maximum(b[None, :, 0] - x[:, None], 0.0), x[:, None] - b[None, :, 2])
        dy = np.maximum(np.maximum(b[None, :, 1] - y[:, None], 0.0), y[:, None] - b[None, :, 3])
        return np.hypot(dx, dy)

    def tow_blocked(self, x, y, th, nx, ny, nth, offset, radius):
        """Robots whose towed cart (``offset`` m along the heading, NaN = none) would go
        deeper into a cart obstacle with the step (x, y, th) -> (nx, ny, nth)."""
        n = len(x)
        tows = np.isfinite(offset)
        if not len(self.boxes) or not tows.any():
            return np.zeros(n, bool)
        off = np.where(tows, offset, 0.0)
        d_old = self.box_distance(x + off * np.cos(th), y + off * np.sin(th))
        d_new = self.box_distance(nx + off * np.cos(nth), ny + off * np.sin(nth))
        hit = ((d_new < radius[:, None]) & (d_new < d_old - 1e-9)).any(axis=1) & tows
        self.cart_contacts += int(hit.sum())
        return hit

    def update_contacts(self, x, y, radius, slack=0.002):
        """Count robot pairs in contact now and contacts begun (rising edges).

        A pair is in contact when the discs are within ``slack`` of touching, or
        when one blocked the other's step in the last :meth:`blocked` call.
        """
        n = len(x)
        if n < 2:
            self.collisions_now = 0
            return 0
        d = np.hypot(x[:, None] - x[None, :], y[:, None] - y[None, :])
        touching = d < radius[:, None] + radius[None, :] + slack
        bp = self.block_pairs
        if bp is not None and bp.shape == touching.shape:
            touching |= bp | bp.T
        pairs = np.triu(touching, 1)
        if self._pairs_prev is not None and self._pairs_prev.shape == pairs.shape:
            self.contact_events += int((pairs & ~self._pairs_prev).sum())
        else:
            self.contact_events += int(pairs.sum())
        self._pairs_prev = pairs
        self.collisions_now = int(pairs.sum())
        return self.collisions_now

    # ------------------------------------------------------------------
    def ray_ranges(self, ox, oy, ang, owner, x, y, radius, max_range):
        """Range (m) along each ray to the nearest robot disc (not its owner) or wall.

        ``ox, oy, ang, owner`` are per-ray arrays; rays that hit nothing get
        ``max_range`` (per ray or scalar).
        """
        ux, uy = np.cos(ang), np.sin(ang)
        best = np.full(len(ox), np.inf)
        if len(x):
            fx = ox[:, None] - x[None, :]
            fy = oy[:, None] - y[None, :]
            b = fx * ux[:, None] + fy * uy[:, None]
            c = fx * fx + fy * fy - radius[None, :] ** 2
            disc = b * b - c
            ok = disc >= 0
            sq = np.sqrt(np.where(ok, disc, 0.0))
            t1 = -b - sq
            t2 = -b + sq
            t = np.where(t1 >= 0, t1, np.where(t2 >= 0, 0.0, np.inf))
            t = np.where(ok, t, np.inf)
            t[np.arange(len(ox)), owner] = np.inf
            best = np.minimum(best, t.min(axis=1))
        if len(self.walls):
            ax, ay, bx, by = (self.walls[:, k][None, :] for k in range(4))
            ex, ey = bx - ax, by - ay
            denom = ux[:, None] * ey - uy[:, None] * ex
            qx, qy = ax - ox[:, None], ay - oy[:, None]
            safe = np.where(np.abs(denom) < _EPS, 1.0, denom)
            t = (qx * ey - qy * ex) / safe
            s = (qx * uy[:, None] - qy * ux[:, None]) / safe
            hit = (np.abs(denom) >= _EPS) & (t >= 0) & (s >= 0) & (s <= 1)
            best = np.minimum(best, np.where(hit, t, np.inf).min(axis=1))
        return np.minimum(best, max_range)


def sonar_rays(x, y, th, poses_mm):
    """Sonar origins and headings for one robot: ``poses_mm`` rows (x, y, deg)."""
    p = np.asarray(poses_mm, float)
    c, s = math.cos(th), math.sin(th)
    px, py = p[:, 0] / 1000.0, p[:, 1] / 1000.0
    return x + c * px - s * py, y + s * px + c * py, th + np.radians(p[:, 2])
