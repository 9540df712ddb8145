"""Layout files: the shipped rooms, the API the console and planner use, and bad files
rejected with file:line:column."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from mrobot_common import layout as L

REPO = Path(__file__).resolve().parents[2]
GOOD = """name = "t"
tile_ft = 2
[start]
tile = "B2"
heading_deg = 90
---
#####
#.:.#
#.^.#
#...#
#####
"""


def test_southbury_is_a_2000_sqft_room_of_rack_rows():
    lay = L.load(REPO / "layouts" / "southbury.layout")
    assert lay.room_area_sqft == pytest.approx(2000.0)
    assert 480 <= lay.nx * lay.ny - len(lay.tiles(L.WALL)) <= 520      # about 500 tiles of 2 ft
    assert lay.tile_m == pytest.approx(0.6096)
    rows = lay.rack_rows()
    assert len(rows) == 6 and all(len(r.racks) == 12 and r.axis == "x" for r in rows)
    # hot and cold aisles alternate: every cold-aisle tile faces racks' inlets, and no
    # free tile is both in front of one rack and behind another
    cold, hot = lay.cold_aisle_tiles(), lay.hot_aisle_tiles()
    assert cold and hot and not (cold & hot)
    assert all(lay.kind(*t) == L.PERFORATED for t in cold)
    assert lay.tiles(L.CRAC) and all(x >= lay.nx - 3 for x, _ in lay.tiles(L.CRAC))
    assert lay.start == (1, 1, 90) and lay.is_free(1, 1)
    assert not lay.warnings


def test_lab_room_and_the_api():
    lay = L.load(REPO / "layouts" / "lab.layout")
    assert lay.room_area_sqft < 500 and len(lay.free_tiles()) == 55
    (front, back) = lay.rack_rows()
    assert {front.face_deg, back.face_deg} == {90, 270}
    assert set(front.inlet_tiles) == set(back.inlet_tiles)          # one shared cold aisle
    x, y = lay.free_tiles()[0]
    cx, cy = lay.tile_center(x, y)
    assert lay.tile_at(cx, cy) == (x, y)
    assert lay.tile_at(cx + 0.3, cy - 0.3) == (x, y)
    assert set(lay.neighbours(*lay.start[:2])) <= set(lay.free_tiles())
    d = lay.to_dict()
    assert d["rows"] == list(lay.rows) and len(d["racks"]) == 12


def test_picture_coordinates_for_grid_users():
    lay = L.parse(GOOD, "t.layout")
    free = lay.free_array()
    assert free.shape == (lay.ny, lay.nx) and free.sum() == len(lay.free_tiles())
    for x, y in lay.tiles():
        r, c = lay.row_col(x, y)
        assert free[r, c] == lay.is_free(x, y) and lay.xy(r, c) == (x, y)
    assert lay.row_col(2, 2) == (2, 2) and lay.rows[2][2] == "^"


def test_coordinates_count_rows_from_the_bottom():
    lay = L.parse(GOOD, "t.layout")
    assert (lay.nx, lay.ny) == (5, 5)
    assert lay.kind(2, 2) == L.RACK and lay.racks()[0].face_deg == 90
    assert lay.kind(2, 3) == L.PERFORATED                         # the line above the rack
    assert lay.racks()[0].front == (2, 3) and lay.racks()[0].back == (2, 1)
    assert lay.kind(-1, 0) == L.WALL and lay.kind(9, 9) == L.WALL
    assert lay.start == (1, 1, 90)


@pytest.mark.parametrize("x,y,name", [(0, 0, "A1"), (25, 9, "Z10"), (26, 0, "AA1"), (27, 11, "AB12"),
                                      (701, 2, "ZZ3"), (702, 0, "AAA1")])
def test_tile_names(x, y, name):
    assert L.tile_name(x, y) == name
    assert L.parse_tile_name(name) == (x, y)
    assert L.parse_tile_name(name.lower()) == (x, y)


@pytest.mark.parametrize("bad", ["", "7", "A0", "1A", "A-1", "Ä1"])
def test_bad_tile_names(bad):
    with pytest.raises(ValueError):
        L.parse_tile_name(bad)


def test_round_trip_through_text():
    lay = L.load(REPO / "layouts" / "southbury.layout")
    again = L.parse(L.to_text(lay), "again")
    assert again.rows == tuple(r.replace("@", ".") for r in lay.rows)
    assert again.start == lay.start and again.thermal == lay.thermal
    assert again.tile_m == pytest.approx(lay.tile_m)


BAD = [
    ("unknown character", GOOD.replace("#.^.#", "#.Q.#"), ":9:3:", "unknown tile character 'Q'"),
    ("space in the grid", GOOD.replace("#...#", "# ..#"), ":10:2:", "tabs and spaces"),
    ("ragged row", GOOD.replace("#.:.#", "#.:.##"), ":8:6:", "6 tiles, the first row has 5"),
    ("no separator", GOOD.replace("---\n", ""), ":", "no '---' line"),
    ("empty grid", GOOD.split("---")[0] + "---\n\n", ":6:", "empty"),
    ("blank line in grid", GOOD.replace("#...#\n", "#...#\n\n#...#\n"), ":11:", "empty line"),
    ("bad toml", GOOD.replace('name = "t"', 'name = "t'), ":1:", "header"),
    ("unknown key", GOOD.replace("tile_ft = 2", "tile_ft = 2\ncolour = 3"), ":3:", "unknown header key 'colour'"),
    ("tile_ft type", GOOD.replace("tile_ft = 2", 'tile_ft = "2"'), ":2:", "'tile_ft' must be a number"),
    ("tile_ft range", GOOD.replace("tile_ft = 2", "tile_ft = 0"), ":2:", "between 0.5 and 10"),
    ("no name", GOOD.replace('name = "t"\n', ""), ":1:", "'name' is required"),
    ("start on a rack", GOOD.replace('tile = "B2"', "tile = [2, 2]"), ":4:", "is a rack"),
    ("start heading", GOOD.replace("heading_deg = 90", "heading_deg = 45"), ":5:", "0, 90, 180 or 270"),
    ("two @", GOOD.replace("#...#", "#@.@#").replace('tile = "B2"\n', ""), ":9:4:", "second '@'"),
    ("start twice", GOOD.replace("#...#", "#@..#"), ":4:", "use one"),
    ("thermal key", GOOD.replace("[start]", "[thermal]\nhumidity = 3\n[start]"), ":4:", "[thermal]: unknown key"),
    ("thermal value", GOOD.replace("[start]", "[thermal]\nsupply_c = \"cold\"\n[start]"), ":4:",
     "finite number"),
    ("hotspot outside", GOOD.replace("[start]", "[[hotspot]]\ntile = [9, 9]\ndelta_c = 3\n[start]"), ":4:",
     "outside the grid"),
    ("hotspot key", GOOD.replace("[start]", "[[hotspot]]\ntile = [1, 1]\nhot = 3\n[start]"), ":5:",
     "unknown key 'hot'"),
    ("no free tile", 'name = "x"\n---\n###\n#^#\n###\n', "x.layout:1:", "no free tile"),
]


@pytest.mark.parametrize("what,text,where,msg", BAD, ids=[b[0] for b in BAD])
def test_bad_files_name_line_and_column(what, text, where, msg):
    path = "x.layout" if where.startswith("x.layout") else "t.layout"
    prefix = where if where.startswith("x.layout") else path + where
    with pytest.raises(L.LayoutError) as e:
        L.parse(text, path)
    text_err = str(e.value)
    assert text_err.startswith(prefix), text_err
    assert msg in text_err, text_err


def test_warning_for_a_blocked_inlet():
    lay = L.parse('name = "w"\n---\n#####\n#.^.#\n#...#\n#####\n', "w.layout")
    assert any("faces a wall" in w for w in lay.warnings)


def test_cli_checks_files_and_exits_2_on_errors(tmp_path):
    bad = tmp_path / "bad.layout"
    bad.write_text(GOOD.replace("#.^.#", "#.Q.#"))
    env_cmd = [sys.executable, "-m", "mrobot_common.layout"]
    ok = subprocess.run(env_cmd + [str(REPO / "layouts" / "lab.layout")], capture_output=True, text=True,
                        cwd=REPO)
    assert ok.returncode == 0 and "55 free" in ok.stdout
    res = subprocess.run(env_cmd + [str(bad)], capture_output=True, text=True, cwd=REPO)
    assert res.returncode == 2
    assert f"{bad}:9:3: unknown tile character 'Q'" in res.stderr
    assert "Traceback" not in res.stderr
