"""Which tiles a scanner (robot + towed cart) covers, and when two scanners conflict.

Geometry (docs/rmmt.md; sim.arcos's PatrolBot and ``--cart``): the cart is rigidly
attached ``offset_m`` along the robot's heading (-0.75 m: behind), a robot disc of
``robot_radius_m`` (0.3 m); tiles of ``tile_m`` (2 ft). Tiles are (row, col) of the
layout's picture, headings as heading indices k (:data:`host.rmmt.grid.STEPS`).

* **Standing** on tile T facing k: the cart's tile T and the tiles the robot's disc
  reaches along the heading: its centre is ``|offset| / tile_m`` = 1.23 tiles ahead,
  its disc to 1.72, so T + d and T + 2 d (d = the heading's unit step; behind the
  cart with a positive offset).
* **A move** T -> T +- d: both standing footprints (what lies between is in them).
* **A turn** on T: the daemon's manoeuvre backs the robot up by the offset (its centre
  over T, the cart 0.75 m behind), spins, drives out again: the cart's centre stays
  within ``|offset|`` of T's centre, so the 3 x 3 block around T, and both standing
  footprints (before and after).

Two scanners **conflict** when their footprints overlap or are adjacent (a tile of one
within one tile, diagonals included, of a tile of the other): the one-tile margin holds
the bodies' reach beyond their centre tiles (the cart's half-width, its swing's corners)
and the tracking error apart. A parked scanner (its daemon dead) keeps the same margin:
where it really stopped is known only from its last status.
"""
from __future__ import annotations

import math

from .grid import STEPS

OFFSET_M, ROBOT_RADIUS_M, TILE_M = -0.75, 0.3, 0.6096


def robot_reach(offset_m: float = OFFSET_M, robot_radius_m: float = ROBOT_RADIUS_M,
                tile_m: float = TILE_M) -> int:
    """How many tiles beyond the cart's the robot's disc reaches (2 for the PatrolBot)."""
    return max(0, math.floor((abs(offset_m) + robot_radius_m) / tile_m + 0.5))


class Footprints:
    """The footprint sets of one scanner geometry (sets of (row, col), possibly outside the
    grid: the robot may overhang a wall)."""

    def __init__(self, offset_m: float = OFFSET_M, robot_radius_m: float = ROBOT_RADIUS_M,
                 tile_m: float = TILE_M):
        self.reach = robot_reach(offset_m, robot_radius_m, tile_m)
        self.sign = -1 if offset_m < 0 else 1          # the robot lies -sign along the heading
        self.swing = max(1, math.ceil(abs(offset_m) / tile_m - 0.5))

    def standing(self, rc, k: int) -> frozenset:
        r, c = rc
        dr, dc = STEPS[k]
        s = -self.sign
        return frozenset((r + s * i * dr, c + s * i * dc) for i in range(self.reach + 1))

    def command(self, rc0, k0: int, rc1, k1: int) -> frozenset:
        """Footprint of the command taking the cart from (rc0, k0) to (rc1, k1)."""
        out = set(self.standing(rc0, k0)) | self.standing(rc1, k1)
        if k0 != k1:                                     # a turn in the tile
            r, c = rc0
            w = self.swing
            out |= {(r + i, c + j) for i in range(-w, w + 1) for j in range(-w, w + 1)}
        return frozenset(out)


def dilate(tiles) -> set:
    """The tiles and their eight neighbours."""
    return {(r + i, c + j) for r, c in tiles for i in (-1, 0, 1) for j in (-1, 0, 1)}


def conflict(a, b) -> bool:
    """Footprints ``a`` and ``b`` overlap or are adjacent (8-neighbourhood)."""
    if not a or not b:
        return False
    if len(a) > len(b):
        a, b = b, a
    bs = b if isinstance(b, (set, frozenset)) else set(b)
    return any(t in bs for t in dilate(a))
