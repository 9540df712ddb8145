"""ASHRAE inlet report and the maps on a field with known hot spots, read from a dataset
in the acquisition daemon's format, through ``python -m host.rmmt``."""
import csv
import json

import numpy as np
import pytest

from host.rmmt import cli, report, thermal
from thermal_field import COLD, HOT, RACK_COLS, layout, write_dataset


@pytest.fixture
def room(tmp_path):
    lay, path = layout(tmp_path)
    return lay, path, thermal.Room.from_layout(lay)


def _load(tmp_path, room, **kw):
    lay, path, rm = room
    db = write_dataset(tmp_path / "scan.sqlite", lay, **kw)
    scan, info = thermal.load_scan(db, rm)
    return db, scan, info


def test_room_from_the_layout_names_rows_and_racks(room):
    lay, _, rm = room
    assert sorted({rk.row_name for rk in rm.racks}) == ["A", "B"]
    a = [rk for rk in rm.racks if rk.row_name == "A"]
    assert [rk.name for rk in a] == [f"A{i:02d}" for i in range(1, 9)]
    assert a[0].tiles == [(2, 2)] and a[0].front_deg == 90          # picture (row, col), faces +y
    assert rm.name((2, 2)) == "C6" and rm.xy((2, 2)) == [2, 5]


def test_report_finds_exactly_the_hot_spots_and_every_out_of_range_reading(tmp_path, room):
    db, scan, info = _load(tmp_path, room, rescans=[(1, RACK_COLS[2]), (6, RACK_COLS[6])])
    assert info["tiles"] == 80 and info["samples"] == 82 and info["off_layout"] == []
    out = tmp_path / "rep.json"
    assert cli.main(["report", str(db), "--layout", str(room[1]), "--json", str(out)]) == 0
    rep = json.loads(out.read_text())
    spots = {(sp["row"], tuple(sp["racks"]), tuple(sp["heights_ft"])) for sp in rep["hot_spots"]}
    assert spots == {("A", ("A03", "A04"), (5.5, 6.5)), ("B", ("B07",), (7.5,))}
    assert rep["hot_spots"][0]["peak_c"] == pytest.approx(33.5, abs=0.2)   # sorted by peak
    assert rep["hot_spots"][0]["peak_rack"] == "B07"
    got = {(o["rack"], o["level"]): o["class"] for o in rep["out_of_range"]}
    want = {(f"{row}{i + 1:02d}", k): report.classify(v) for (row, i, k), v in {**HOT, **COLD}.items()}
    assert got == want
    assert got[("B07", 7)] == "above allowable A1" and got[("A03", 6)] == "above recommended"
    assert got[("B01", 0)] == "below recommended"
    assert rep["verdict"] == "outside allowable A1" and rep["inlet_missing"] == 0
    b07 = next(o for o in rep["out_of_range"] if o["rack"] == "B07")
    assert b07["tile_id"] == "I3" and b07["inlet_tile_id"] == "I2"     # layout tile names
    assert rep["dataset"]["scans"] == ["hotspots"] and rep["dataset"]["free_tiles"] == 80


def test_rise_per_row_is_exhaust_minus_inlet(tmp_path, room):
    _, scan, _ = _load(tmp_path, room)
    rep = report.build(room[2], scan)
    rows = {r["row"]: r for r in rep["rows"]}
    for name in ("A", "B"):
        r = rows[name]
        assert r["rise_c"] == pytest.approx(r["mean_exhaust_c"] - r["mean_inlet_c"], abs=0.02)
        assert 10.0 < r["rise_c"] < 16.0          # hot aisle ~35 C over cold aisle ~21 C
        assert r["inlet_readings"] == len(RACK_COLS) * thermal.LEVELS


def test_missing_inlets_and_open_thermocouples_are_listed_not_passed(tmp_path, room):
    opens = [((6, RACK_COLS[3]), 2, sr, sc) for sr in range(3) for sc in range(3)]
    _, scan, _ = _load(tmp_path, room, missing=[(1, RACK_COLS[0])], open_tc=opens)
    rep = report.build(room[2], scan)
    miss = {(m["rack"], m["level"]) for m in rep["missing"]}
    assert miss == {("A01", k) for k in range(thermal.LEVELS)} | {("B04", 2)}
    assert rep["inlet_missing"] == 9 and rep["verdict"] == "outside allowable A1"
    # one open sensor drops only itself: the level's mean is over the other eight
    (tmp_path / "one").mkdir()
    (tmp_path / "none").mkdir()
    _, scan1, _ = _load(tmp_path / "one", room, open_tc=[((6, RACK_COLS[3]), 2, 0, 0)])
    _, scan0, _ = _load(tmp_path / "none", room)
    t = (6, RACK_COLS[3])
    assert not scan1.valid[t][2, 0, 0] and np.isnan(scan1.temps[t][2, 0, 0])
    assert scan1.level_value(t, 2) == pytest.approx(scan0.level_value(t, 2), abs=0.1)


def test_report_formats_carry_the_same_findings(tmp_path, room):
    db, _, _ = _load(tmp_path, room)
    out = tmp_path / "rep"
    assert cli.main(["report", str(db), "--layout", str(room[1]), "--out", str(out)]) == 0
    md = (out / "report.md").read_text()
    assert "## Hot spots (2)" in md and "B07" in md and "above allowable A1" in md
    page = (out / "report.html").read_text()
    assert page.count("<table>") == 3 and "B07" in page and "http" not in page
    back = json.loads((out / "report.json").read_text())
    assert len(back["hot_spots"]) == 2


def test_maps_png_and_csv_with_missing_tiles(tmp_path, room, capsys):
    db, scan, _ = _load(tmp_path, room, missing=[(0, 0), (7, 11)])
    out = tmp_path / "maps"
    assert cli.main(["maps", str(db), "--layout", str(room[1]), "--out", str(out)]) == 0
    pngs = sorted(out.glob("level_*.png"))
    assert len(pngs) == 8 and all(p.stat().st_size > 10000 for p in pngs)
    assert sorted(p.name for p in out.glob("inlet_row_*.png")) == ["inlet_row_A.png",
                                                                   "inlet_row_B.png"]
    with open(out / "level_6_6.5ft.csv") as f:
        grid = list(csv.reader(f))
    assert grid[0][:3] == ["y\\x", "0", "1"] and grid[1][0] == "7"     # top row is y = 7
    assert grid[1][1] == ""                       # (0, 0) missing: empty, not interpolated
    assert grid[3][1 + RACK_COLS[0]] == "rack"
    assert float(grid[2][1 + RACK_COLS[2]]) == pytest.approx(30.0, abs=0.2)   # hot spot inlet
    vmin, vmax = thermal.colour_range(scan, room[2].free.shape)
    assert vmin <= 16.5 and vmax >= 38.0          # one scale for all levels
    assert "8 level maps" in capsys.readouterr().out


def test_maps_mark_missing_tiles_in_the_picture(tmp_path, room):
    import matplotlib.image as mpimg
    _, scan, _ = _load(tmp_path, room)
    rm = room[2]
    full = thermal.level_maps(rm, scan, tmp_path / "full", levels=[0])[0]
    (tmp_path / "p").mkdir()
    _, part_scan, _ = _load(tmp_path / "p", room, missing=[(r, c) for r in range(2) for c in range(12)])
    part = thermal.level_maps(rm, part_scan, tmp_path / "part", levels=[0])[0]
    a, b = mpimg.imread(full), mpimg.imread(part)
    assert a.shape == b.shape and np.abs(a - b).mean() > 0.01


def test_inlet_face_3d_view(tmp_path, room):
    _, scan, _ = _load(tmp_path, room)
    rm = room[2]
    names, vals = thermal.inlet_face(rm, scan, "A")
    assert names == [f"A{i:02d}" for i in range(1, 9)]
    assert vals[2, 6] == pytest.approx(30.0, abs=0.2) and np.isfinite(vals).all()
    p = thermal.inlet_face_3d(rm, scan, "A", tmp_path / "row_A.png")
    assert p.stat().st_size > 20000
    with pytest.raises(ValueError, match="rows"):
        thermal.inlet_face(rm, scan, "Z")


def test_a_dataset_of_another_layout_or_not_a_dataset_is_refused(tmp_path, room, capsys):
    db, _, _ = _load(tmp_path, room)
    other = tmp_path / "other.layout"
    other.write_text(room[1].read_text().replace('name = "hotspots"', 'name = "lab2"'))
    assert cli.main(["report", str(db), "--layout", str(other)]) == 2
    assert "recorded on layout 'hotspots'" in capsys.readouterr().err
    junk = tmp_path / "junk.sqlite"
    junk.write_bytes(b"not sqlite at all" * 100)
    assert cli.main(["maps", str(junk), "--layout", str(room[1]), "--out", str(tmp_path / "m")]) == 1
    assert "error:" in capsys.readouterr().err
    assert cli.main(["maps", str(db), "--layout", str(room[1]), "--out", str(tmp_path / "m"),
                     "--row", "Q"]) == 2
    assert "no such rack row" in capsys.readouterr().err
