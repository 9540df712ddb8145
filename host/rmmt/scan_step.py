"""What the autonomous scan (:mod:`host.rmmt.executor`) is made of: one daemon command
of the plan (:class:`Step`), the failure that ends a scan (:class:`ScanFailed`), and the
scan's tile frame (layout ``(x, y)`` with y up, grid ``(row, col)`` with row 0 at the
top)."""
from __future__ import annotations

from dataclasses import dataclass

from mrobot_common.layout import tile_name


@dataclass
class Step:
    word: str                        # daemon command word
    code: int
    pose: tuple                      # (x, y, heading) after the command
    acquire: bool
    pose0: tuple | None = None       # (x, y, heading) before it
    seq: int = -1
    sent_t: float | None = None
    accepted: bool = False
    clears: bool = False             # a fleet's step that clears another scanner's way


class ScanFailed(Exception):
    pass


class TileFrame:
    """Layout tile ``(x, y)`` <-> grid ``(row, col)`` of a scan with ``self.ny`` rows."""

    def _rc(self, xy) -> tuple[int, int]:
        return self.ny - 1 - int(xy[1]), int(xy[0])

    def _xy(self, rc) -> tuple[int, int]:
        return int(rc[1]), int(self.ny - 1 - rc[0])

    @staticmethod
    def _name(xy) -> str:
        return tile_name(*xy) if min(xy) >= 0 else str(tuple(xy))
