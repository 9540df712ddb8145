"""The coverage planner's view of a floor: which tiles are free, where the cart
starts and which way it faces, built from a data-centre layout
(:mod:`mrobot_common.layout`).

Tiles are ``(row, col)`` of the layout's picture (row 0 is its first grid line, the
far side of the room: :meth:`~mrobot_common.layout.Layout.row_col`). Headings are
degrees, counter-clockwise from +col: 0 = east (+col = +x), 90 = north (-row = +y),
180 = west, 270 = south, the layout's and the scanner's convention. Free tiles are
the layout's floor and perforated tiles; racks, CRAC units, columns and walls are
blocked.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mrobot_common.layout import tile_name

#: heading index k (0..3) <-> degrees 90 k; unit steps (drow, dcol)
STEPS = ((0, 1), (-1, 0), (0, -1), (1, 0))
HEADINGS_DEG = (0, 90, 180, 270)


def heading_index(deg: float) -> int:
    k = round((deg % 360) / 90.0) % 4
    if abs(((deg % 360) - 90 * k + 180) % 360 - 180) > 1e-6:
        raise ValueError(f"heading must be a multiple of 90 deg, got {deg!r}")
    return k


@dataclass
class Grid:
    free: np.ndarray                 # bool [rows, cols]
    start: tuple[int, int]           # (row, col)
    heading_deg: float = 0.0

    def __post_init__(self):
        self.free = np.asarray(self.free, dtype=bool)
        if self.free.ndim != 2 or self.free.size == 0:
            raise ValueError("free must be a non-empty 2-D array")
        r, c = self.start
        if not (0 <= r < self.free.shape[0] and 0 <= c < self.free.shape[1]):
            raise ValueError(f"start {self.start} is outside the {self.free.shape} grid")
        if not self.free[r, c]:
            raise ValueError(f"start {self.start} is not a free tile")
        heading_index(self.heading_deg)

    @property
    def shape(self):
        return self.free.shape

    def xy(self, rc) -> tuple[int, int]:
        """Layout tile (x, y) of picture tile (row, col)."""
        return int(rc[1]), int(self.free.shape[0] - 1 - rc[0])

    def rc(self, xy) -> tuple[int, int]:
        return int(self.free.shape[0] - 1 - xy[1]), int(xy[0])

    def name(self, rc) -> str:
        return tile_name(*self.xy(rc))

    def blocked_copy(self, tiles) -> "Grid":
        """The same floor with ``tiles`` (row, col) blocked."""
        f = self.free.copy()
        for r, c in tiles:
            f[r, c] = False
        return Grid(f, self.start, self.heading_deg)


def from_layout(layout, start=None) -> Grid:
    """The planner's grid of a :class:`~mrobot_common.layout.Layout`; ``start`` =
    ``(x, y, heading_deg)`` (default: the layout's start)."""
    start = start or layout.start
    if start is None:
        raise ValueError(f"layout {layout.name!r} ({layout.path}) has no start tile: give one "
                         f"([start] in the file, '@' in the grid, or --start X,Y,HEADING)")
    x, y, h = start
    if not layout.is_free(x, y):
        raise ValueError(f"start tile ({x}, {y}) is {layout.kind(x, y)}, not free floor")
    return Grid(layout.free_array(), layout.row_col(x, y), float(h))
