"""Where IBM's mapping software (Tmapr, thesis Ch. 5.1.2, 5.3.2) puts the cart from pulses.

It knows only the encoder counts the box decodes and the starting tile. From Table 5.1:
one tile (609.6 mm) is 582 cycles on each wheel; a 90-degree turn in the tile is 810
cycles on one wheel with the other still. So, per update of the counts:

* heading change = (right forward cycles - left forward cycles) / 810 quarter turns
  (forward = CW on the left wheel, CCW on the right);
* travel = the cycles both wheels share (the smaller forward count when the cart
  goes forward, the larger when it backs up), at 582 cycles per tile;

and at every acquisition ("at every stop, Tmapr evaluates the pulses ... with
knowledge of its location at the last stop") the position is snapped to a tile and the
heading to one of four directions, which is the tile the data are registered with.
"""
from __future__ import annotations

import math

TILE_MM = 609.6
CYCLES_TILE = 582.0
CYCLES_QUARTER = 810.0


class TmaprModel:
    def __init__(self, start_tile=(0, 0), heading_deg: int = 0, counts=(0, 0)):
        self.x = (start_tile[0] + 0.5) * TILE_MM
        self.y = (start_tile[1] + 0.5) * TILE_MM
        self.th = math.radians(heading_deg)
        self.prev = tuple(counts)             # x4 counts, CW positive
        self.updates = 0

    def update(self, counts_cw):
        dl = (counts_cw[0] - self.prev[0]) / 4.0      # left CW = forward
        dr = -(counts_cw[1] - self.prev[1]) / 4.0     # right CCW = forward
        self.prev = tuple(counts_cw)
        if dl == 0 and dr == 0:
            return
        self.updates += 1
        dth = (dr - dl) / CYCLES_QUARTER * (math.pi / 2)
        shared = min(dl, dr) if dl + dr >= 0 else max(dl, dr)
        ds = shared / CYCLES_TILE * TILE_MM
        mid = self.th + dth / 2
        self.x += ds * math.cos(mid)
        self.y += ds * math.sin(mid)
        self.th += dth

    def snap(self) -> tuple[int, int, int]:
        """Tile and heading at a stop; the model continues from the snapped pose."""
        tx, ty = math.floor(self.x / TILE_MM), math.floor(self.y / TILE_MM)

        h = int(round(math.degrees(self.th) / 90.0)) % 4 * 90
        self.x, self.y, self.th = (tx + 0.5) * TILE_MM, (ty + 0.5) * TILE_MM, math.radians(h)
        return tx, ty, h
