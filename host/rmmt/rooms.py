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


def _layout(grid, name: str, what: str, heading: int = 0) -> L.Layout:
    """Parse a generated picture (lists of characters, '@' somewhere free)."""
    text = (f'name = "{name}"\ndescription = "generated: {what}"\n'
            f"[start]\nheading_deg = {heading}\n---\n" + "\n".join("".join(r) for r in grid) + "\n")
    return L.parse(text, f"<{name}>")


def _start_at_first_free(grid):
    for r, row in enumerate(grid):
        for c, ch in enumerate(row):
            if ch in ".:":
                grid[r][c] = "@"
                return


def _walled(rows: int, cols: int, fill: str = "#"):
    return [[fill] * cols for _ in range(rows)]


def corridor_room(rng, rows: int = 21, cols: int = 25) -> L.Layout:
    """Corridors (1 or 2 tiles wide) on a grid, with dead-end alcoves of depth 1-2
    off them and racks between."""
    g = _walled(rows, cols, "^")
    width = int(rng.integers(1, 3))
    pitch = int(rng.integers(4, 7))
    for r in range(0, rows, pitch):
        for w in range(width):
            if r + w < rows:
                g[r + w] = ["." for _ in range(cols)]
    vpitch = int(rng.integers(5, 9))
    for c in list(range(0, cols, vpitch)) + [cols - 1]:
        for r in range(rows):
            g[r][c] = "."
    for _ in range(int(rng.integers(6, 14))):            # alcoves: free stubs into the racks
        r, c = int(rng.integers(0, rows)), int(rng.integers(0, cols))
        if g[r][c] != ".":
            continue
        dr, dc = [(1, 0), (-1, 0), (0, 1), (0, -1)][int(rng.integers(4))]
        depth = int(rng.integers(1, 3))
        cells = [(r + dr * k, c + dc * k) for k in range(1, depth + 1)]
        if all(0 <= a < rows and 0 <= b < cols and g[a][b] == "^" for a, b in cells):
            for a, b in cells:
                g[a][b] = "."
    _start_at_first_free(g)
    return _layout(g, "corridors", f"{rows} x {cols} corridors with alcoves")


def column_room(rng, rows: int = 20, cols: int = 25) -> L.Layout:
    """Rack rows with building columns scattered over the floor."""
    lay = rack_room(rows=rows, cols=cols, end_aisle=int(rng.integers(2, 5)))
    g = [list(r) for r in lay.rows]
    for _ in range(int(rng.integers(6, 16))):
        r, c = int(rng.integers(0, rows)), int(rng.integers(0, cols))
        if g[r][c] in ".:":
            g[r][c] = "X"
    g = [["." if ch == "@" else ch for ch in row] for row in g]
    _start_at_first_free(g)
    return _layout(g, "columns", f"{rows} x {cols} rack rows, scattered columns")


def u_room(rng, rows: int = 22, cols: int = 26) -> L.Layout:
    """U-shaped rack pods (two facing rows closed at one end) in an open room."""
    g = [["."] * cols for _ in range(rows)]
    pod_w = int(rng.integers(6, 10))
    aisle = int(rng.integers(2, 4))
    r = 2
    while r + 2 + aisle <= rows - 2:
        c = int(rng.integers(1, 4))
        while c + pod_w <= cols - 2:
            closed_left = bool(rng.integers(2))
            for cc in range(c, c + pod_w):
                g[r][cc] = "v"
                g[r + 1 + aisle][cc] = "^"
            end = c if closed_left else c + pod_w - 1
            for rr in range(r + 1, r + 1 + aisle):
                g[rr][end] = ">" if closed_left else "<"
                for cc in range(c, c + pod_w):
                    if g[rr][cc] == ".":
                        g[rr][cc] = ":"
            c += pod_w + int(rng.integers(2, 4))
        r += aisle + 2 + int(rng.integers(2, 4))
    _start_at_first_free(g)
    return _layout(g, "u-pods", f"{rows} x {cols} U-shaped rack pods")


def vertical_rows_room(rng, rows: int = 25, cols: int = 20) -> L.Layout:
    """Rack rows running along y (the other way), random aisles and end aisles."""
    lay = rack_room(rows=cols, cols=rows, end_aisle=int(rng.integers(2, 5)),
                    aisle=int(rng.integers(2, 4)), rack_depth=int(rng.integers(1, 3)))
    t = [list(r) for r in zip(*lay.rows)]           # transpose: rows <-> columns
    flip = {"^": "<", "v": ">"}
    g = [["." if ch == "@" else flip.get(ch, ch) for ch in row] for row in t]
    _start_at_first_free(g)
    return _layout(g, "vertical-rows", f"{rows} x {cols} rack rows along y", heading=90)


def big_room(rng) -> L.Layout:
    """About 1200 free tiles: rack rows with a few columns, 36 x 42 tiles."""
    lay = rack_room(rows=36, cols=42, end_aisle=int(rng.integers(3, 5)), aisle=3)
    g = [list(r) for r in lay.rows]
    for _ in range(int(rng.integers(3, 8))):
        r, c = int(rng.integers(0, 36)), int(rng.integers(0, 42))
        if g[r][c] in ".:":
            g[r][c] = "X"
    return _layout(g, "big", "36 x 42 rack rows, columns")


#: room kinds of the benchmark: name -> generator(rng)
KINDS = {"corridors with alcoves": corridor_room, "scattered columns": column_room,
         "U-shaped pods": u_room, "rows along y": vertical_rows_room, "1200-tile room": big_room}


def random_room(kind: str, seed: int) -> L.Layout:
    """A room of ``kind`` (:data:`KINDS`) from a seeded generator (reproducible)."""
    import numpy as np
    return KINDS[kind](np.random.default_rng(seed))
