"""The minimal floor interface of the coverage planner: a 2-D array of tiles that
are free (the cart may stand there) or blocked, a start tile and a heading.

Tiles are ``(row, col)``; row 0 is the top of the map. Headings are degrees,
counter-clockwise from +col: 0 = east (+col), 90 = north (-row), 180 = west,
270 = south (+row). The data-centre layout module builds a :class:`Grid` from a
layout file (free = floor and perforated tiles; blocked = racks, CRAC units,
columns, walls); tests build one from a character picture with :func:`from_text`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
    start: tuple[int, int]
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

    def blocked_copy(self, tiles) -> "Grid":
        f = self.free.copy()
        for r, c in tiles:
            f[r, c] = False
        return Grid(f, self.start, self.heading_deg)


def from_text(text: str, heading_deg: float = 0.0) -> Grid:
    """A grid from a picture: ``.`` free, ``S`` the start (free), anything else blocked."""
    lines = [ln for ln in text.strip("\n").splitlines()]
    width = max(len(ln) for ln in lines)
    free = np.zeros((len(lines), width), dtype=bool)
    start = None
    for r, ln in enumerate(lines):
        for c, ch in enumerate(ln):
            free[r, c] = ch in ".S"
            if ch == "S":
                start = (r, c)
    if start is None:
        raise ValueError("the picture has no start tile 'S'")
    return Grid(free, start, heading_deg)


def rack_rows(rows: int = 20, cols: int = 25, rack_len: int | None = None, end_aisle: int = 2,
              aisle: int = 2, rack_depth: int = 1, top: int = 2, gap_at: int | None = None,
              start=(0, 0)) -> Grid:
    """A room of rack rows along the columns: a ``top`` aisle, then rack rows of
    ``rack_depth`` tiles separated by ``aisle``-wide aisles (hot and cold
    alternately), ``end_aisle`` free columns at both ends of every rack row, and
    optionally a cross-aisle gap one tile wide at column ``gap_at``."""
    free = np.ones((rows, cols), dtype=bool)
    rack_len = cols - 2 * end_aisle if rack_len is None else rack_len
    c0 = (cols - rack_len) // 2
    r = top
    while r + rack_depth + top <= rows:
        free[r:r + rack_depth, c0:c0 + rack_len] = False
        if gap_at is not None:
            free[r:r + rack_depth, gap_at] = True
        r += rack_depth + aisle
    return Grid(free, start, 0.0)
