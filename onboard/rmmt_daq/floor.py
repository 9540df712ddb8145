"""The floor frame, tiles and the cart's place behind the robot.

* **Floor frame**: metres, x along the layout's columns, y along its rows; tile
  ``(tx, ty)`` has its centre at ``((tx + 0.5) * tile_m, (ty + 0.5) * tile_m)``;
  heading 0 = +x, 90 deg = +y.
* **Anchor**: the robot's odometry (``R<id>_STATE`` x, y, theta: arcosd's own encoder
  odometry, starting wherever the robot was) is mapped into the floor frame by the
  rigid transform that puts one odometry pose onto one floor pose (the cart on its
  start tile, or where the operator declares it with CMD_SET_TILE).
* **Cart**: rigidly attached, same heading as the robot, its centre displaced along
  the heading by ``offset_m`` (negative: behind the robot, as a pulled cart is), as
  the thesis localises it (Ch. 5.2.2).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

TILE_M = 0.6096
HEADINGS = (0, 90, 180, 270)
DIRS = {0: (1, 0), 90: (0, 1), 180: (-1, 0), 270: (0, -1)}


def wrap(a: float) -> float:
    """Angle in (-pi, pi]."""
    return -math.remainder(-a, 2 * math.pi)


def snap_heading(theta: float) -> int:
    """Nearest of 0, 90, 180, 270 degrees."""
    return int(round(math.degrees(theta) / 90.0)) % 4 * 90


@dataclass(frozen=True)
class Anchor:
    odo: tuple[float, float, float]      # an odometry pose (m, m, rad)
    floor: tuple[float, float, float]    # the floor pose it corresponds to

    def to_floor(self, x: float, y: float, th: float) -> tuple[float, float, float]:
        ox, oy, oth = self.odo
        fx, fy, fth = self.floor
        d = fth - oth
        c, s = math.cos(d), math.sin(d)
        dx, dy = x - ox, y - oy
        return (fx + c * dx - s * dy, fy + s * dx + c * dy, wrap(th + d))

    def as_json(self) -> dict:
        return {"odo": list(self.odo), "floor": list(self.floor)}

    @classmethod
    def from_json(cls, d: dict) -> "Anchor":
        return cls(tuple(d["odo"]), tuple(d["floor"]))


@dataclass(frozen=True)
class Geometry:
    tile_m: float = TILE_M
    offset_m: float = -0.75             # cart centre along the heading from the robot centre

    def tile_center(self, tx: int, ty: int) -> tuple[float, float]:
        return ((tx + 0.5) * self.tile_m, (ty + 0.5) * self.tile_m)

    def tile_of(self, x: float, y: float) -> tuple[int, int]:
        return (math.floor(x / self.tile_m), math.floor(y / self.tile_m))

    def cart_of_robot(self, x: float, y: float, th: float) -> tuple[float, float]:
        return (x + self.offset_m * math.cos(th), y + self.offset_m * math.sin(th))

    def robot_for_cart(self, cx: float, cy: float, th: float) -> tuple[float, float]:
        return (cx - self.offset_m * math.cos(th), cy - self.offset_m * math.sin(th))

    def anchor_for(self, odo_pose, tx: int, ty: int, heading_deg: int) -> Anchor:
        """The anchor that puts the cart of the robot at ``odo_pose`` on tile (tx, ty)."""
        th = math.radians(heading_deg)
        rx, ry = self.robot_for_cart(*self.tile_center(tx, ty), th)
        return Anchor(tuple(odo_pose), (rx, ry, wrap(th)))

    def offset_from_center(self, cx: float, cy: float) -> float:
        """Distance of a cart position from the centre of the tile it is on."""
        tx, ty = self.tile_of(cx, cy)
        ux, uy = self.tile_center(tx, ty)
        return math.hypot(cx - ux, cy - uy)
