"""Data-centre floor layouts: a TOML header, a ``---`` line, then a character grid.

A layout file (``layouts/*.layout``) is written and read by people::

    name = "lab"                      # TOML header
    description = "small lab room"
    tile_ft = 2.0                     # edge of one raised-floor tile (default 2 ft)

    [start]                           # optional: where a scan starts (or '@' in the grid)
    tile = "B2"                       # a tile name, or [x, y]
    heading_deg = 0                   # 0 = +x (right on the page), 90 = +y (up)

    [thermal]                         # optional hints for the simulated thermal field
    supply_c = 16.0

    [[hotspot]]                       # optional: extra heat the simulator adds
    tile = [3, 4]
    height_ft = 4.5
    delta_c = 6.0
    ---
    ##########
    #..:::...#
    #.vvvvv..C
    #........#
    ##########

One character per tile, the first grid line is the far side of the room (largest y):

=====  ==========================================================================
``.``  floor tile (free, scannable)
``:``  perforated tile (free, scannable; cold supply air comes up through it)
``@``  floor tile where the scan starts (free; at most one)
``^``  rack whose front (air inlet) faces +y; ``v`` -y, ``>`` +x, ``<`` -x
``C``  CRAC unit (computer-room air conditioner)
``X``  building column
``#``  wall, or outside the room
=====  ==========================================================================

Tile ``(x, y)``: ``x`` counts columns from the left, ``y`` rows from the bottom; its
centre is at ``((x + 0.5) * tile_m, (y + 0.5) * tile_m)`` in the floor frame (metres).
Tile names are column letters and row numbers: ``(0, 0)`` is ``A1``, ``(27, 11)`` is
``AB12``.

Every error names the file, the line and the column (``lab.layout:14:7: unknown tile
character 'Q'``); :class:`LayoutError` is a :class:`~mrobot_common.daemon.ConfigError`,
so a daemon given a bad layout exits 2.

CLI: ``python -m mrobot_common.layout FILE... [--json]`` checks files and prints a
summary. See docs/rmmt.md ("Layouts").
"""
from __future__ import annotations

import argparse
import json
import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

from mrobot_common import tomlfile
from mrobot_common.daemon import ConfigError

FT_M = 0.3048
DEFAULT_TILE_FT = 2.0
SEPARATOR = "---"

FLOOR, PERFORATED, RACK, CRAC, COLUMN, WALL = "floor", "perforated", "rack", "crac", "column", "wall"
FACES = {"^": 90, "v": 270, ">": 0, "<": 180}
CHARS = {".": FLOOR, ":": PERFORATED, "@": FLOOR, "C": CRAC, "X": COLUMN, "#": WALL,
         **{c: RACK for c in FACES}}
FREE_KINDS = (FLOOR, PERFORATED)
_DIRS = {0: (1, 0), 90: (0, 1), 180: (-1, 0), 270: (0, -1)}

HEADER_KEYS = {"name": str, "description": str, "tile_ft": (int, float)}
THERMAL_KEYS = {
    "supply_c": "temperature of the air the CRAC units supply under the floor",
    "plenum_gradient_cpm": "under-floor warming per metre away from the nearest CRAC",
    "left_right_c": "how much warmer the left edge (x = 0) is than the right edge",
    "rack_rise_c": "inlet-to-exhaust temperature rise across a rack",
    "recirculation_c": "extra warming at the top of a cold aisle from hot-air recirculation",
    "room_c": "well-mixed room air temperature at 4 ft away from racks",
    "stratification_cpft": "vertical gradient of the room air per foot of height",
    "ceiling_ft": "height of the ceiling (return air)",
    "rack_height_ft": "height of the racks",
}
HOTSPOT_KEYS = {"tile", "height_ft", "delta_c", "radius_tiles"}


class LayoutError(ConfigError):
    """A layout file that cannot be used; the message names file:line:column."""


@dataclass(frozen=True)
class Rack:
    x: int
    y: int
    face_deg: int                  # direction the front (inlet) faces
    front: tuple[int, int]         # tile in front of the inlet (cold-aisle side)
    back: tuple[int, int]          # tile behind the exhaust (hot-aisle side)


@dataclass(frozen=True)
class RackRow:
    racks: tuple[Rack, ...]
    face_deg: int
    axis: str                      # "x": the row runs along x (faces +-y); "y" likewise

    @property
    def tiles(self) -> list[tuple[int, int]]:
        return [(r.x, r.y) for r in self.racks]

    @property
    def inlet_tiles(self) -> list[tuple[int, int]]:
        return [r.front for r in self.racks]

    @property
    def exhaust_tiles(self) -> list[tuple[int, int]]:
        return [r.back for r in self.racks]


@dataclass(frozen=True)
class Hotspot:
    x: int
    y: int
    height_ft: float = 4.5
    delta_c: float = 5.0
    radius_tiles: float = 1.0


@dataclass
class Layout:
    name: str
    rows: tuple[str, ...]          # grid lines as written (rows[0] is the far side, y = ny-1)
    tile_m: float = DEFAULT_TILE_FT * FT_M
    description: str = ""
    path: str = "<string>"
    start: tuple[int, int, int] | None = None      # x, y, heading_deg
    thermal: dict = field(default_factory=dict)
    hotspots: tuple[Hotspot, ...] = ()
    warnings: list[str] = field(default_factory=list)

    # -- grid ----------------------------------------------------------------
    @property
    def nx(self) -> int:
        return len(self.rows[0])

    @property
    def ny(self) -> int:
        return len(self.rows)

    def in_bounds(self, x: int, y: int) -> bool:
        return 0 <= x < self.nx and 0 <= y < self.ny

    def char(self, x: int, y: int) -> str:
        if not self.in_bounds(x, y):
            return "#"
        return self.rows[self.ny - 1 - y][x]

    def kind(self, x: int, y: int) -> str:
        """floor, perforated, rack, crac, column or wall (outside the grid: wall)."""
        return CHARS[self.char(x, y)]

    def is_free(self, x: int, y: int) -> bool:
        """A tile the cart may stand on and scan (floor or perforated)."""
        return self.kind(x, y) in FREE_KINDS

    def tiles(self, kind: str | None = None) -> list[tuple[int, int]]:
        """Every tile (of one kind), row by row from the bottom-left."""
        return [(x, y) for y in range(self.ny) for x in range(self.nx)
                if kind is None or self.kind(x, y) == kind]

    def free_tiles(self) -> list[tuple[int, int]]:
        return [(x, y) for y in range(self.ny) for x in range(self.nx) if self.is_free(x, y)]

    def neighbours(self, x: int, y: int) -> list[tuple[int, int]]:
        """Free 4-neighbours (the moves a cart can make from a tile)."""
        out = []
        for dx, dy in _DIRS.values():
            if self.is_free(x + dx, y + dy):
                out.append((x + dx, y + dy))
        return out

    def free_array(self):
        """``numpy`` bool array [rows, cols] of free tiles, row 0 = the first grid line
        (the far side, largest y): the picture as written (see :meth:`row_col`)."""
        import numpy as np
        return np.array([[CHARS[c] in FREE_KINDS for c in row] for row in self.rows], dtype=bool)

    def row_col(self, x: int, y: int) -> tuple[int, int]:
        """Tile (x, y) as (row, col) of the picture (row 0 on top); headings agree:
        0 = +x = +col, 90 = +y = up the page (-row)."""
        return self.ny - 1 - y, x

    def xy(self, row: int, col: int) -> tuple[int, int]:
        return col, self.ny - 1 - row

    # -- racks -------------------------------------------------------------
    def racks(self) -> list[Rack]:
        out = []
        for x, y in self.tiles(RACK):
            face = FACES[self.char(x, y)]
            dx, dy = _DIRS[face]
            out.append(Rack(x, y, face, (x + dx, y + dy), (x - dx, y - dy)))
        return out

    def rack_rows(self) -> list[RackRow]:
        """Runs of side-by-side racks facing the same way."""
        by_pos = {(r.x, r.y): r for r in self.racks()}
        seen, rows = set(), []
        for r in self.racks():
            if (r.x, r.y) in seen:
                continue
            axis = "x" if r.face_deg in (90, 270) else "y"
            step = (1, 0) if axis == "x" else (0, 1)
            x, y = r.x, r.y
            while (x - step[0], y - step[1]) in by_pos and by_pos[(x - step[0], y - step[1])].face_deg == r.face_deg:
                x, y = x - step[0], y - step[1]
            run = []
            while (x, y) in by_pos and by_pos[(x, y)].face_deg == r.face_deg:
                run.append(by_pos[(x, y)])
                seen.add((x, y))
                x, y = x + step[0], y + step[1]
            rows.append(RackRow(tuple(run), r.face_deg, axis))
        return rows

    def cold_aisle_tiles(self) -> set[tuple[int, int]]:
        """Free tiles directly in front of a rack's inlet."""
        return {r.front for r in self.racks() if self.is_free(*r.front)}

    def hot_aisle_tiles(self) -> set[tuple[int, int]]:
        """Free tiles directly behind a rack's exhaust."""
        return {r.back for r in self.racks() if self.is_free(*r.back)}

    # -- geometry and names ---------------------------------------------------
    def tile_center(self, x: int, y: int) -> tuple[float, float]:
        return ((x + 0.5) * self.tile_m, (y + 0.5) * self.tile_m)

    def tile_at(self, x_m: float, y_m: float) -> tuple[int, int]:
        return (math.floor(x_m / self.tile_m), math.floor(y_m / self.tile_m))

    @property
    def size_m(self) -> tuple[float, float]:
        return (self.nx * self.tile_m, self.ny * self.tile_m)

    @property
    def room_area_sqft(self) -> float:
        """Area of every tile that is not wall (floor, racks, CRACs, columns)."""
        n = sum(1 for x, y in self.tiles() if self.kind(x, y) != WALL)
        return n * (self.tile_m / FT_M) ** 2

    def summary(self) -> dict:
        rows = self.rack_rows()
        return {"name": self.name, "path": self.path, "nx": self.nx, "ny": self.ny,
                "tile_m": self.tile_m, "room_area_sqft": round(self.room_area_sqft, 1),
                "free_tiles": len(self.free_tiles()),
                "perforated_tiles": len(self.tiles(PERFORATED)), "racks": len(self.racks()),
                "rack_rows": len(rows), "cracs": len(self.tiles(CRAC)),
                "columns": len(self.tiles(COLUMN)), "start": self.start,
                "hotspots": len(self.hotspots), "warnings": list(self.warnings)}

    def to_dict(self) -> dict:
        """Everything a console or planner needs, JSON-ready."""
        d = self.summary()
        d.update(description=self.description, rows=list(self.rows), thermal=dict(self.thermal),
                 racks=[{"x": r.x, "y": r.y, "face_deg": r.face_deg, "front": list(r.front),
                         "back": list(r.back)} for r in self.racks()],
                 rack_row_tiles=[[list(t) for t in row.tiles] for row in self.rack_rows()],
                 hotspot_list=[h.__dict__ for h in self.hotspots])
        return d


# ---------------------------------------------------------------------------
# tile names
# ---------------------------------------------------------------------------

def column_letters(x: int) -> str:
    if x < 0:
        raise ValueError(f"tile column must be >= 0, got {x}")
    s = ""
    x += 1
    while x:
        x, r = divmod(x - 1, 26)
        s = chr(ord("A") + r) + s
    return s


def tile_name(x: int, y: int) -> str:
    """``(0, 0)`` -> ``"A1"``; ``(27, 11)`` -> ``"AB12"``."""
    if y < 0:
        raise ValueError(f"tile row must be >= 0, got {y}")
    return f"{column_letters(x)}{y + 1}"


_NAME_RE = re.compile(r"^([A-Z]+)([0-9]+)$")


def parse_tile_name(name: str) -> tuple[int, int]:
    m = _NAME_RE.match(name.strip().upper())
    if not m or int(m.group(2)) < 1:
        raise ValueError(f"{name!r} is not a tile name (letters then a row number >= 1, e.g. B7)")
    x = 0
    for ch in m.group(1):
        x = x * 26 + (ord(ch) - ord("A") + 1)
    return x - 1, int(m.group(2)) - 1


def tile_heading_arg(text: str) -> tuple[int, int, int]:
    """``argparse`` type of a tile and heading: ``X,Y,HEADING`` (1,1,90) or
    ``NAME,HEADING`` (B2,90); the heading 0, 90, 180 or 270."""
    parts = [p.strip() for p in text.split(",")]
    try:
        if len(parts) == 3:
            x, y, h = (int(p) for p in parts)
        elif len(parts) == 2:
            (x, y), h = parse_tile_name(parts[0]), int(parts[1])
        else:
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected X,Y,HEADING (e.g. 1,1,90) or "
                                         "NAME,HEADING (e.g. B2,90)") from None
    if h % 90 or not 0 <= h < 360 or x < 0 or y < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: tile >= 0 and heading 0, 90, 180 or 270")
    return (x, y, h)


# ---------------------------------------------------------------------------
# parsing
# ---------------------------------------------------------------------------

class _Parser:
    def __init__(self, text: str, path: str):
        self.path = path
        self.lines = text.splitlines()
        self.header = ""                 # the TOML header's text (before the '---' line)

    def err(self, line: int, col: int | None, msg: str) -> LayoutError:
        where = f"{self.path}:{line}" + (f":{col}" if col else "")
        return LayoutError(f"{where}: {msg}")

    def parse(self) -> Layout:
        sep = next((i for i, ln in enumerate(self.lines) if ln.strip() == SEPARATOR), None)
        if sep is None:
            raise self.err(len(self.lines) or 1, None, f"no '{SEPARATOR}' line between the TOML "
                           "header and the tile grid")
        self.header = "\n".join(self.lines[:sep])
        header = self._toml(self.header)
        lay = self._header(header)
        rows, first = self._grid(sep)
        lay.rows = tuple(rows)
        self._start(lay, header, first)
        lay.hotspots = tuple(self._hotspots(lay, header))
        self._check(lay)
        return lay

    def _toml(self, text: str) -> dict:
        try:
            return tomlfile.loads(text)
        except tomlfile.TomlSyntaxError as e:
            raise self.err(e.line or 1, e.column, f"header: {e.message}") from None

    def _line(self, table: str | None, key: str, index: int | None = None) -> int:
        """1-based line of ``key = ...`` in a header table (the ``index``-th of an array of
        tables); the table's own line, else 1, when the key is absent."""
        return (tomlfile.key_line(self.header, table, key, index)
                or (tomlfile.key_line(self.header, table, None, index) if table else None) or 1)

    def _header(self, h: dict) -> Layout:
        known = set(HEADER_KEYS) | {"start", "thermal", "hotspot"}
        for key, value in h.items():
            line = self._line(None, key)
            if key not in known:
                raise self.err(line, None, f"unknown header key '{key}' (known: {', '.join(sorted(known))})")
            want = HEADER_KEYS.get(key)
            if want and (not isinstance(value, want) or isinstance(value, bool)):
                raise self.err(line, None, f"'{key}' must be a {'number' if want != str else 'string'}, "
                               f"got {value!r}")
        name = h.get("name")
        if not name:
            raise self.err(1, None, "header: 'name' is required")
        tile_ft = float(h.get("tile_ft", DEFAULT_TILE_FT))
        if not (math.isfinite(tile_ft) and 0.5 <= tile_ft <= 10.0):
            raise self.err(self._line(None, "tile_ft"), None,
                           f"'tile_ft' must be between 0.5 and 10 ft, got {tile_ft!r}")
        thermal = h.get("thermal", {})
        if not isinstance(thermal, dict):
            raise self.err(self._line(None, "thermal"), None, "'thermal' must be a table")
        for key, value in thermal.items():
            line = self._line("thermal", key)
            if key not in THERMAL_KEYS:
                raise self.err(line, None, f"[thermal]: unknown key '{key}' "
                               f"(known: {', '.join(sorted(THERMAL_KEYS))})")
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise self.err(line, None, f"[thermal] {key} must be a finite number, got {value!r}")
        return Layout(name=str(name), rows=(), tile_m=tile_ft * FT_M,
                      description=str(h.get("description", "")), path=self.path,
                      thermal={k: float(v) for k, v in thermal.items()})

    def _grid(self, sep: int) -> tuple[list[str], int]:
        body = self.lines[sep + 1:]
        while body and not body[-1].strip():
            body.pop()
        first = sep + 2                    # 1-based file line of body[0]
        if not body:
            raise self.err(sep + 1, None, "the tile grid after '---' is empty")
        rows = []
        width = None
        for i, raw in enumerate(body):
            line_no = first + i
            row = raw.rstrip()
            if not row:
                raise self.err(line_no, None, "empty line inside the tile grid")
            for j, ch in enumerate(row):
                if ch not in CHARS:
                    hint = " (tabs and spaces are not tiles: use '#' outside the room)" if ch in " \t" else ""
                    raise self.err(line_no, j + 1, f"unknown tile character {ch!r}{hint}; known: "
                                   + " ".join(f"{c!r}={k}" for c, k in CHARS.items()))
            if width is None:
                width = len(row)
            elif len(row) != width:
                raise self.err(line_no, min(len(row), width) + 1,
                               f"grid row has {len(row)} tiles, the first row has {width}")
            rows.append(row)
        return rows, first

    def _start(self, lay: Layout, h: dict, first: int):
        ats = [(i, j) for i, row in enumerate(lay.rows) for j, ch in enumerate(row) if ch == "@"]
        if len(ats) > 1:
            i, j = ats[1]
            raise self.err(first + i, j + 1, "a second '@' start tile (at most one)")
        start = h.get("start")
        heading = 0
        tile = None
        if ats:
            i, j = ats[0]
            tile = (j, lay.ny - 1 - i)
        if start is not None:
            if not isinstance(start, dict):
                raise self.err(self._line(None, "start"), None, "'start' must be a table")
            for key in start:
                if key not in ("tile", "heading_deg"):
                    raise self.err(self._line("start", key), None,
                                   f"[start]: unknown key '{key}' (known: heading_deg, tile)")
            if "tile" in start:
                if tile is not None:
                    raise self.err(self._line("start", "tile"), None,
                                   "[start] tile given and '@' in the grid: use one")
                tile = self._tile_value(start["tile"], self._line("start", "tile"), "[start] tile")
            heading = start.get("heading_deg", 0)
            line = self._line("start", "heading_deg")
            if isinstance(heading, bool) or not isinstance(heading, int) or heading % 90:
                raise self.err(line, None, f"[start] heading_deg must be 0, 90, 180 or 270, got {heading!r}")
            heading %= 360
        if tile is not None:
            if not lay.is_free(*tile):
                line = self._line("start", "tile")
                raise self.err(line, None, f"start tile {tile_name(*tile)} is a {lay.kind(*tile)}, "
                               "not a free tile")
            lay.start = (tile[0], tile[1], heading)

    def _tile_value(self, v, line: int, what: str) -> tuple[int, int]:
        if isinstance(v, str):
            try:
                return parse_tile_name(v)
            except ValueError as e:
                raise self.err(line, None, f"{what}: {e}") from None
        if (isinstance(v, list) and len(v) == 2
                and all(isinstance(a, int) and not isinstance(a, bool) for a in v)):
            return (v[0], v[1])
        raise self.err(line, None, f"{what} must be a tile name like \"B7\" or [x, y], got {v!r}")

    def _hotspots(self, lay: Layout, h: dict) -> list[Hotspot]:
        spots = h.get("hotspot", [])
        if not isinstance(spots, list):
            raise self.err(self._line(None, "hotspot"), None, "use [[hotspot]] tables")
        out = []
        for n, s in enumerate(spots):
            for key in s:
                if key not in HOTSPOT_KEYS:
                    raise self.err(self._line("hotspot", key, n), None,
                                   f"[[hotspot]] #{n + 1}: unknown key '{key}' "
                                   f"(known: {', '.join(sorted(HOTSPOT_KEYS))})")
            if "tile" not in s:
                raise self.err(self._line("hotspot", "delta_c", n), None,
                               f"[[hotspot]] #{n + 1}: 'tile' is required")
            x, y = self._tile_value(s["tile"], self._line("hotspot", "tile", n),
                                    f"[[hotspot]] #{n + 1} tile")
            if not lay.in_bounds(x, y):
                raise self.err(self._line("hotspot", "tile", n), None,
                               f"[[hotspot]] #{n + 1}: tile {tile_name(x, y)} is outside the grid")
            vals = {}
            for key in ("height_ft", "delta_c", "radius_tiles"):
                if key in s:
                    v = s[key]
                    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                        raise self.err(self._line("hotspot", key, n), None,
                                       f"[[hotspot]] #{n + 1}: {key} must be a number, got {v!r}")
                    vals[key] = float(v)
            if vals.get("radius_tiles", 1.0) <= 0:
                raise self.err(self._line("hotspot", "radius_tiles", n), None,
                               f"[[hotspot]] #{n + 1}: radius_tiles must be > 0")
            out.append(Hotspot(x, y, **vals))
        return out

    def _check(self, lay: Layout):
        if not lay.free_tiles():
            raise self.err(1, None, "the layout has no free tile to scan")
        for r in lay.racks():
            if lay.kind(*r.front) in (RACK, WALL, COLUMN):
                lay.warnings.append(f"rack {tile_name(r.x, r.y)} faces a {lay.kind(*r.front)} "
                                    "(its inlet is blocked)")


def parse(text: str, path: str = "<string>") -> Layout:
    """Parse layout text; raises :class:`LayoutError` naming path:line:column."""
    return _Parser(text, str(path)).parse()


def load(path) -> Layout:
    """Read and parse a layout file (not readable, not UTF-8: :class:`LayoutError`)."""
    p = Path(path)
    return parse(tomlfile.read_text(p, LayoutError, "layout"), str(p))


def to_text(lay: Layout) -> str:
    """Write a layout back (header fields, thermal hints, hotspots, grid)."""
    out = [f"name = {json.dumps(lay.name)}"]
    if lay.description:
        out.append(f"description = {json.dumps(lay.description)}")
    out.append(f"tile_ft = {lay.tile_m / FT_M!r}")
    rows = list(lay.rows)
    if lay.start:
        x, y, h = lay.start
        rows = [r.replace("@", ".") for r in rows]
        out += ["", "[start]", f'tile = "{tile_name(x, y)}"', f"heading_deg = {h}"]
    if lay.thermal:
        out += ["", "[thermal]"] + [f"{k} = {v!r}" for k, v in lay.thermal.items()]
    for s in lay.hotspots:
        out += ["", "[[hotspot]]", f"tile = [{s.x}, {s.y}]", f"height_ft = {s.height_ft!r}",
                f"delta_c = {s.delta_c!r}", f"radius_tiles = {s.radius_tiles!r}"]
    return "\n".join(out + [SEPARATOR] + rows) + "\n"


# ---------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m mrobot_common.layout",
                                description="Check data-centre layout files and print a summary "
                                            "(tiles, free tiles, racks, rack rows, area).",
                                epilog="exit codes: 0 all files good, 2 a file has an error "
                                       "(printed as FILE:LINE:COLUMN: message)")
    p.add_argument("files", nargs="+", metavar="FILE.layout")
    p.add_argument("--json", action="store_true", help="print the full layout as JSON")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    rc = 0
    for f in args.files:
        try:
            lay = load(f)
        except LayoutError as e:
            print(f"error: {e}", file=sys.stderr)
            rc = 2
            continue
        if args.json:
            print(json.dumps(lay.to_dict()))
            continue
        s = lay.summary()
        print(f"{f}: {s['name']}: {s['nx']} x {s['ny']} tiles of {lay.tile_m * 1000:.1f} mm, "
              f"{s['room_area_sqft']:.0f} sq ft; {s['free_tiles']} free ({s['perforated_tiles']} "
              f"perforated), {s['racks']} racks in {s['rack_rows']} rows, {s['cracs']} CRAC tiles, "
              f"{s['columns']} columns; start {s['start']}")
        for w in lay.warnings:
            print(f"{f}: warning: {w}")
    return rc


if __name__ == "__main__":
    sys.exit(main())
