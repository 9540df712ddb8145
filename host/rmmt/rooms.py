"""Generated data-centre rooms in the layout format (benchmarks, tests, examples).

:func:`rack_room` writes the text of a layout file (``mrobot_common.layout``) for a
room of rack rows and parses it, so a generated room is a
:class:`~mrobot_common.layout.Layout` like any shipped one (``to_text`` writes it to
a file). Rack rows run along x; consecutive rows face opposite ways, so the aisles
alternate hot (exhausts) and cold (inlets, perforated tiles).
"""
from __future__ import annotations

from mrobot_common import layout as L


def rack_room(rows: int = 20, cols: int = 25, rack_len: int | None = None, end_aisle: int = 2,
              aisle: int = 2, rack_depth: int = 1, top: int = 2, gap_at: int | None = None,
              name: str = "rack-room") -> L.Layout:
    """``rows`` x ``cols`` tiles: a ``top`` aisle, then rack rows ``rack_depth`` tiles
    deep separated by ``aisle``-wide aisles, ``end_aisle`` free columns at both ends of
    every rack row and optionally a one-tile cross-aisle at column ``gap_at`` through
    every rack row. The scan starts at the top-left tile facing +x."""
    if rows < 1 or cols < 1:
        raise ValueError("a room needs at least one row and one column")
    rack_len = cols - 2 * end_aisle if rack_len is None else rack_len
    c0 = (cols - rack_len) // 2
    grid = [["."] * cols for _ in range(rows)]
    r, k = top, 0
    while r + rack_depth + top <= rows:
        face = "^" if k % 2 == 0 else "v"
        for rr in range(r, r + rack_depth):
            for c in range(c0, c0 + rack_len):
                grid[rr][c] = face if gap_at != c else "."
        # the inlet side of a rack row is a cold aisle: perforated tiles there
        cold = r - 1 if face == "^" else r + rack_depth
        if 0 <= cold < rows:
            for c in range(c0, c0 + rack_len):
                if grid[cold][c] == ".":
                    grid[cold][c] = ":"
        r += rack_depth + aisle
        k += 1
    grid[0][0] = "@" if grid[0][0] in ".:" else grid[0][0]
    text = (f'name = "{name}"\ndescription = "generated: {rows} x {cols} tiles, rack rows"\n'
            f"[start]\nheading_deg = 0\n---\n" + "\n".join("".join(row) for row in grid) + "\n")
    return L.parse(text, f"<{name}>")
