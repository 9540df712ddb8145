"""Landmark board of dissertation Fig. 3.2: a checkerboard plus three concentric circles
of 12 markers each (measured radii 244, 292.8 and 341.6 mm; 48.8 mm checker squares, 7 x 6 of them here).

World (board) frame: origin at the common centre of the circles, board in the plane Z = 0,
camera on the +Z side looking towards -Z (as in Tables 3.1-3.5, where every camera has
z > 0 and an optical axis with a negative Z component).

Landmark ids: ``100 * circle + index`` with circle 1..3 (inner to outer) and index 1..12
(thesis numbering).  Landmark ``index`` lies at angle ``(index - 1) * 30 deg`` from +X,
counter-clockwise about +Z.  The thesis does not state where landmark 1 is; what matters
(and what Tables 3.1-3.5 fix) is that the numbering runs counter-clockwise in the frame in
which the poses are given: using group (g, g+4, g+8) instead of (1, 5, 9) appears in the
tables as the camera rotated by -30 deg * (g - 1) about Z.

Checkerboard corner ids: ``1000 + row * n_cols + col`` over the inner corners.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Board", "THESIS_BOARD", "landmark_id", "split_id", "group_frame_rotation"]


def landmark_id(circle: int, index: int) -> int:
    if not (1 <= circle <= 9 and 1 <= index <= 99):
        raise ValueError(f"landmark circle/index out of range: {circle}, {index}")
    return 100 * circle + index


def split_id(lid: int) -> tuple[int, int]:
    return lid // 100, lid % 100


def rot_z(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def group_frame_rotation(first_index: int, n_per_circle: int = 12) -> np.ndarray:
    """Rotation taking board coordinates into the frame of group (g, ...), g = first_index.

    In that frame the group's landmarks sit where (1, ...) sit in the board frame; this is
    the frame of each row of Tables 3.1-3.17.
    """
    return rot_z(-2.0 * np.pi * (first_index - 1) / n_per_circle)


@dataclass(frozen=True)
class Board:
    radii_mm: tuple = (244.0, 292.8, 341.6)
    n_per_circle: int = 12
    square_mm: float = 48.8
    # Checkerboard squares (columns along X, rows along Y), centred on the origin.
    # UNCONFIRMED: the thesis gives only the square size.  Odd x even (7 x 6) makes the
    # board asymmetric: a half turn swaps the colours, so one image fixes the absolute
    # rotation of the 12-fold marker pattern.  341.6 x 292.8 mm: its corners (225.0 mm
    # from the centre) stay inside the inner circle's discs (234 mm), and the nearest
    # marker edge (index 2 at 30 deg) is 30.5 mm from it; see checker_clearance_mm().
    squares: tuple = (7, 6)
    marker_radius_mm: float = 10.0  # printed disc radius, for rendering (UNCONFIRMED)
    first_angle_deg: float = 0.0    # angle of landmark 1 (UNCONFIRMED, see module doc)

    # ---------------------------------------------------------------- markers
    def marker_ids(self) -> list[int]:
        return [landmark_id(c + 1, j + 1) for c in range(len(self.radii_mm))
                for j in range(self.n_per_circle)]

    def marker_angle(self, index: int) -> float:
        return np.deg2rad(self.first_angle_deg) + 2.0 * np.pi * (index - 1) / self.n_per_circle

    def marker_xyz(self, lid: int) -> np.ndarray:
        circle, index = split_id(int(lid))
        if not (1 <= circle <= len(self.radii_mm) and 1 <= index <= self.n_per_circle):
            raise KeyError(f"unknown landmark id {lid}")
        r, a = self.radii_mm[circle - 1], self.marker_angle(index)
        return np.array([r * np.cos(a), r * np.sin(a), 0.0])

    def markers(self) -> dict[int, np.ndarray]:
        """All 36 markers: id -> world [x, y, z] mm."""
        return {lid: self.marker_xyz(lid) for lid in self.marker_ids()}

    def world(self, ids) -> np.ndarray:
        """World coordinates [k, 3] of the given landmark ids (markers or corners)."""
        out = []
        corners = None
        for lid in ids:
            lid = int(lid)
            if lid >= 1000:
                if corners is None:
                    corners = self.corners()
                if lid not in corners:
                    raise KeyError(f"unknown corner id {lid}")
                out.append(corners[lid])
            else:
                out.append(self.marker_xyz(lid))
        return np.array(out, dtype=float).reshape(-1, 3)

    def group(self, circle: int, first_index: int, n: int = 3) -> list[int]:
        """Thesis landmark group: n markers evenly spread on one circle starting at
        first_index, e.g. (circle 1, 1, 3) -> ids of 1, 5, 9; (1, 1, 4) -> 1, 4, 7, 10."""
        step = self.n_per_circle // n
        return [landmark_id(circle, (first_index - 1 + i * step) % self.n_per_circle + 1)
                for i in range(n)]

    # ------------------------------------------------------------ checkerboard
    @property
    def checker_symmetric_half_turn(self) -> bool:
        """True if a 180 deg rotation maps the checkerboard onto itself colours included
        (then one image cannot tell a labelling from its half-turn twin)."""
        cols, rows = self.squares
        return (cols + rows) % 2 == 0

    def checker_clearance_mm(self) -> float:
        """Smallest distance from any marker's printed edge to the checkerboard area
        (negative: they overlap)."""
        hx, hy = 0.5 * self.square_mm * np.asarray(self.squares, float)
        xy = np.array([self.marker_xyz(i)[:2] for i in self.marker_ids()])
        d = np.hypot(np.maximum(np.abs(xy[:, 0]) - hx, 0.0), np.maximum(np.abs(xy[:, 1]) - hy, 0.0))
        return float(d.min()) - self.marker_radius_mm

    @property
    def inner_corner_shape(self) -> tuple[int, int]:
        """(columns, rows) of inner corners (OpenCV pattern size)."""
        return self.squares[0] - 1, self.squares[1] - 1

    def corners(self) -> dict[int, np.ndarray]:
        """Inner checkerboard corners: id -> world [x, y, 0] mm, row-major from -X,-Y."""
        nc, nr = self.inner_corner_shape
        s = self.square_mm
        x0 = -(nc - 1) / 2.0 * s
        y0 = -(nr - 1) / 2.0 * s
        return {1000 + r * nc + c: np.array([x0 + c * s, y0 + r * s, 0.0])
                for r in range(nr) for c in range(nc)}

    def square_cells(self):
        """Yield (x0, y0, x1, y1) of the black squares (for rendering)."""
        cols, rows = self.squares
        s = self.square_mm
        xs = -cols / 2.0 * s
        ys = -rows / 2.0 * s
        for r in range(rows):
            for c in range(cols):
                if (r + c) % 2 == 0:
                    yield (xs + c * s, ys + r * s, xs + (c + 1) * s, ys + (r + 1) * s)


THESIS_BOARD = Board()
