"""ASHRAE inlet report and the maps on a field with known hot spots."""
import csv
import json

import numpy as np
import pytest

from host.rmmt import report, thermal
from thermal_field import COLD, HOT, RACK_COLS, scan


def test_report_finds_exactly_the_hot_spots_and_every_out_of_range_reading():
    rm, s = scan()
    rep = report.build(rm, s)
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


def test_rise_per_row_is_exhaust_minus_inlet():
    rm, s = scan()
    rep = report.build(rm, s)
    rows = {r["row"]: r for r in rep["rows"]}
    for name in ("A", "B"):
        r = rows[name]
        assert r["rise_c"] == pytest.approx(r["mean_exhaust_c"] - r["mean_inlet_c"], abs=0.02)
        assert 10.0 < r["rise_c"] < 16.0          # hot aisle ~35 C over cold aisle ~21 C
        assert r["inlet_readings"] == len(RACK_COLS) * thermal.LEVELS


def test_missing_inlets_are_listed_not_passed():
    rm, s = scan(missing=[(1, RACK_COLS[0])], open_tc=[((6, RACK_COLS[3]), 2, sr, sc)
                                                        for sr in range(3) for sc in range(3)])
    rep = report.build(rm, s)
    miss = {(m["rack"], m["level"]) for m in rep["missing"]}
    assert miss == {("A01", k) for k in range(thermal.LEVELS)} | {("B04", 2)}
    assert rep["inlet_missing"] == 9
    # an open thermocouple is never a number: one open sensor only drops itself
    rm, s = scan(open_tc=[((6, RACK_COLS[3]), 2, 0, 0)])
    assert s.level_value((6, RACK_COLS[3]), 2) == pytest.approx(
        thermal.Scan.level_value(scan()[1], (6, RACK_COLS[3]), 2), abs=0.1)


def test_markdown_html_and_json_carry_the_same_findings(tmp_path):
    rm, s = scan()
    rep = report.build(rm, s)
    md = report.to_markdown(rep)
    assert "## Hot spots (2)" in md and "B07" in md and "above allowable A1" in md
    page = report.to_html(rep)
    assert page.count("<table>") == 3 and "B07" in page and "http" not in page
    back = json.loads(report.to_json(rep))
    assert back["hot_spots"] == rep["hot_spots"]


def test_level_maps_png_and_csv_with_missing_tiles(tmp_path):
    rm, s = scan(missing=[(0, 0), (7, 11)])
    pngs = thermal.level_maps(rm, s, tmp_path)
    assert len(pngs) == 8 and all(p.stat().st_size > 10000 for p in pngs)
    with open(tmp_path / "level_6_6.5ft.csv") as f:
        grid = list(csv.reader(f))
    assert grid[0][:3] == ["row\\col", "0", "1"]
    assert grid[1][1] == ""                       # (0, 0) missing: empty, not interpolated
    assert grid[3][1 + RACK_COLS[0]] == "rack"
    assert float(grid[2][1 + RACK_COLS[2]]) == pytest.approx(30.0, abs=0.2)   # hot spot inlet
    vmin, vmax = thermal.colour_range(s, rm.free.shape)
    assert vmin <= 16.5 and vmax >= 38.0          # one scale for all levels


def test_maps_mark_missing_tiles_in_the_picture(tmp_path):
    import matplotlib.image as mpimg
    rm, s = scan()
    full = thermal.level_maps(rm, s, tmp_path / "full", levels=[0])[0]
    rm, s2 = scan(missing=[(r, c) for r in range(2) for c in range(12)])
    part = thermal.level_maps(rm, s2, tmp_path / "part", levels=[0])[0]
    a, b = mpimg.imread(full), mpimg.imread(part)
    assert a.shape == b.shape and np.abs(a - b).mean() > 0.01


def test_inlet_face_3d_view(tmp_path):
    rm, s = scan()
    names, vals = thermal.inlet_face(rm, s, "A")
    assert names == [f"A{i:02d}" for i in range(1, 9)]
    assert vals[2, 6] == pytest.approx(30.0, abs=0.2) and np.isfinite(vals).all()
    p = thermal.inlet_face_3d(rm, s, "A", tmp_path / "row_A.png")
    assert p.stat().st_size > 20000
    with pytest.raises(ValueError, match="rows"):
        thermal.inlet_face(rm, s, "Z")
