"""Merging several scanners' datasets: every tile once, a tile in two datasets keeps its
latest sample (and is reported), each cart's samples stay one scan in the order taken,
and the maps' reader takes the result."""
from __future__ import annotations

import subprocess
import sys

import pytest

from host.rmmt import merge as merge_mod
from host.rmmt.thermal import Room, load_scan
from mrobot_common import layout as L
from mrobot_common.rmmt_dataset import Dataset, Sample
from sim.rmmt.procs import REPO

LAB = REPO / "layouts" / "lab.layout"


def _write(path, robot, layout, tiles, t0, value, name="lab-auto"):
    ds = Dataset(path, robot_id=robot, layout=layout, tile_m=0.6096)
    sid = ds.open_scan(name, t0)["id"]
    for i, (x, y) in enumerate(tiles):
        vals = [value + i + 0.01 * k for k in range(72)]
        st = ["ok"] * 72
        st[13] = "open"
        vals[13] = None
        s = Sample((x, y), L.tile_name(x, y), 0, t0 + 10_000_000 * i, (x * 0.61, y * 0.61, 0.0),
                   i + 1, (582 * 4 * i, -582 * 4 * i), (582 * 4 * i, -582 * 4 * i), 1.5, False,
                   vals, st, "rmmt-scan@base", i)
        ds.add_sample(sid, s, {"seq": i, "pose": [x, y, 0]})
    ds.stop_scan(sid, t0 + 10_000_000 * len(tiles))
    ds.close()


def _two(tmp_path):
    lay = L.load(LAB)
    free = sorted(lay.free_tiles())
    a, b = free[:30], free[29:]                   # free[29] in both: robot 1 later
    _write(tmp_path / "r0.sqlite", 0, "lab", a, 1_000_000_000, 20.0)
    _write(tmp_path / "r1.sqlite", 1, "lab", b, 1_000_000_000 + 400_000_000, 30.0)
    return lay, free, free[29]


def test_every_tile_once_and_the_latest_sample_wins(tmp_path):
    lay, free, both = _two(tmp_path)
    res = merge_mod.merge([tmp_path / "r0.sqlite", tmp_path / "r1.sqlite"], tmp_path / "m.sqlite", lay)
    assert res["tiles"] == len(free) and res["missing"] == [] and res["integrity"] == "ok"
    assert [d["tile"] for d in res["duplicates"]] == [list(both)]
    d = res["duplicates"][0]
    assert d["kept"]["robot_id"] == "1" and d["dropped"][0]["robot_id"] == "0"
    assert d["kept"]["utime"] > d["dropped"][0]["utime"]
    ds = Dataset(tmp_path / "m.sqlite", create=False)
    rows = ds.samples(current_only=False)
    assert len(rows) == len(free)                 # the dropped sample is not in the merged one
    cur = {(r["tile_x"], r["tile_y"]): r for r in ds.samples(current_only=True)}
    assert set(cur) == set(free)
    # the kept sample is robot 1's (its first: 30 C plus the sensor's 0.01 steps)
    sensor, temp, status = ds.readings(cur[both]["id"])[0]
    assert (sensor, status) == (0, "ok") and temp == pytest.approx(30.0)
    assert ds.readings(cur[both]["id"])[13][1:] == (None, "open")
    names = [n for (n,) in ds.db.execute("SELECT name FROM scans ORDER BY id")]
    assert names == ["lab-auto@R0", "lab-auto@R1"]
    per_scan = ds.db.execute("SELECT scan_id, utime FROM samples ORDER BY id").fetchall()
    for sid in {s for s, _ in per_scan}:
        ts = [u for s, u in per_scan if s == sid]
        assert ts == sorted(ts)
    assert ds.meta["robot_id"] == "0,1"
    ds.close()
    scan, info = load_scan(tmp_path / "m.sqlite", Room.from_layout(lay))
    assert info["tiles"] == len(free) and info["off_layout"] == []


def test_refuses_another_layout_and_an_existing_output(tmp_path):
    lay, free, _ = _two(tmp_path)
    _write(tmp_path / "other.sqlite", 2, "southbury", [(2, 2)], 5, 20.0)
    with pytest.raises(merge_mod.MergeError, match="southbury"):
        merge_mod.merge([tmp_path / "r0.sqlite", tmp_path / "other.sqlite"], tmp_path / "m.sqlite", lay)
    (tmp_path / "exists.sqlite").write_text("")
    with pytest.raises(merge_mod.MergeError, match="exists"):
        merge_mod.merge([tmp_path / "r0.sqlite"], tmp_path / "exists.sqlite", lay)


def test_the_command_line_names_the_duplicate(tmp_path):
    _two(tmp_path)
    res = subprocess.run([sys.executable, "-m", "host.rmmt", "merge", str(tmp_path / "m.sqlite"),
                          str(tmp_path / "r0.sqlite"), str(tmp_path / "r1.sqlite"), "--layout", str(LAB)],
                         capture_output=True, text=True, cwd=REPO)
    assert res.returncode == 0, res.stderr
    lay = L.load(LAB)
    both = sorted(lay.free_tiles())[29]
    assert f"1 tile(s) in more than one (latest kept: {L.tile_name(*both)})" in res.stdout
    assert f"{len(lay.free_tiles())} of {len(lay.free_tiles())} free tiles" in res.stdout
    bad = subprocess.run([sys.executable, "-m", "host.rmmt", "merge", str(tmp_path / "m2.sqlite"),
                          str(tmp_path / "nope.sqlite"), "--layout", str(LAB)],
                         capture_output=True, text=True, cwd=REPO)
    assert bad.returncode == 1 and "no such dataset" in bad.stderr
