"""The layout corrected from what the cart found (dissertation Ch. 6: "detect errors
and inaccuracy of the old map and correct them automatically").

The acquisition daemon journals every move it found blocked (``aborted`` with
``reason: blocked`` and the ``blocked_tile``, docs/rmmt.md). A tile the layout calls
free floor but the cart could not enter is written as ``X``, the layout's fixed
obstacle: the cart's wheels cannot tell a rack from a box or a column, so the change
names the rack row it continues, if any (a rack beside it along that row: perhaps a
rack where the layout has floor), for the operator to decide. The scan forbids
turns next to ``X`` tiles as next to obstacles it finds (the turn manoeuvre swings
the cart over the neighbouring tiles). The corrected layout keeps the original's name, so
the dataset and the report still belong to it; the diff is the operator's to read.
A rescan with the corrected layout plans around the changes.
"""
from __future__ import annotations

import dataclasses
import difflib
import json
import sqlite3

from mrobot_common import layout as L

ROW_ALONG_X = "^v"                # racks facing +-y: the row runs along x
ROW_ALONG_Y = "<>"


def found_blocked(dataset) -> list[tuple[int, int]]:
    """Tiles the daemon found blocked, in the order found (each once), from the
    dataset's journal."""
    try:
        db = sqlite3.connect(f"file:{dataset}?mode=ro", uri=True)
        try:
            rows = db.execute("SELECT data FROM journal WHERE kind = 'aborted' ORDER BY id").fetchall()
        finally:
            db.close()
    except sqlite3.Error as e:
        raise OSError(f"{dataset}: {e}") from None
    out = []
    for (data,) in rows:
        d = json.loads(data)
        t = d.get("blocked_tile")
        if d.get("reason") == "blocked" and t is not None and tuple(t) not in out:
            out.append(tuple(int(v) for v in t))
    return out


def _beside_rack(lay: L.Layout, x: int, y: int) -> str:
    """The rack (a tile name) beside (x, y) along its row, or ''."""
    for dx, dy, kinds in ((1, 0, ROW_ALONG_X), (-1, 0, ROW_ALONG_X), (0, 1, ROW_ALONG_Y),
                          (0, -1, ROW_ALONG_Y)):
        if lay.in_bounds(x + dx, y + dy) and lay.char(x + dx, y + dy) in kinds:
            return L.tile_name(x + dx, y + dy)
    return ""


def correct(lay: L.Layout, blocked, why: dict | None = None) -> tuple[L.Layout, list[dict]]:
    """The layout with the free ``blocked`` tiles (x, y) blocked, and the changes made
    (tile, tile_id, was, now, char, why). Tiles already blocked, or off the grid, are
    no change."""
    rows = [list(r) for r in lay.rows]
    changes = []
    for x, y in blocked:
        if not lay.in_bounds(x, y) or not lay.is_free(x, y):
            continue
        if lay.start and (x, y) == tuple(lay.start[:2]):
            continue                                   # the cart stood there: not blocked
        r, c = lay.row_col(x, y)
        rows[r][c] = "X"
        rack = _beside_rack(lay, x, y)
        changes.append({"tile": [x, y], "tile_id": L.tile_name(x, y), "was": lay.kind(x, y),
                        "now": "column", "char": "X", "continues_rack_row_of": rack,
                        "why": (why or {}).get((x, y), "the cart was blocked entering it")
                        + (f"; in line with rack {rack}: a rack where the layout has floor?"
                           if rack else "")})
    if not changes:
        return lay, []
    desc = lay.description + ("; " if lay.description else "") + \
        "corrected: " + ", ".join(f"{c['tile_id']} blocked" for c in changes)
    fixed = dataclasses.replace(lay, rows=tuple("".join(r) for r in rows), description=desc)
    new = L.parse(L.to_text(fixed), f"{lay.path} (corrected)")
    return new, changes


def diff(old: L.Layout, new: L.Layout, old_name="layout", new_name="corrected") -> str:
    return "".join(difflib.unified_diff(L.to_text(old).splitlines(True), L.to_text(new).splitlines(True),
                                        old_name, new_name))


def from_dataset(dataset, lay: L.Layout) -> tuple[L.Layout, list[dict]]:
    return correct(lay, found_blocked(dataset))
