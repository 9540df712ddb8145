"""Blocked tiles in simulation: a floor obstacle the towed cart meets.

The firmware simulator (``sim.arcos --cart OFFSET,RADIUS --cart-obstacle X0,Y0,X1,Y1``)
stalls a robot whose towed cart would go deeper into an obstacle box; a blocked tile
of a layout is the box of that tile. The cart's contact disc is small
(:data:`CART_CONTACT_M`): its centre meets the box a few centimetres before entering
the tile, on a straight move onto it or when a turn in a neighbouring tile swings the
cart across it.
"""
from __future__ import annotations

#: radius of the towed cart's contact disc in the firmware simulator (metres)
CART_CONTACT_M = 0.05


def tile_boxes(layout, tiles) -> list[list[float]]:
    """Floor boxes [x0, y0, x1, y1] (metres) of layout tiles (x, y)."""
    m = layout.tile_m
    return [[x * m, y * m, (x + 1) * m, (y + 1) * m] for x, y in tiles]


def parse_tile(text: str) -> tuple[int, int]:
    """``X,Y`` or a tile name (``G4``) -> (x, y)."""
    from mrobot_common.layout import parse_tile_name
    parts = [p.strip() for p in text.split(",")]
    if len(parts) == 2:
        return int(parts[0]), int(parts[1])
    return parse_tile_name(text)
