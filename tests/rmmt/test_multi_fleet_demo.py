"""``make demo-rmmt DEMO_ARGS="--scanners 2 --time-source bus"``: two scanners in one small
room through the real processes on one simulated clock (``sim.rmmt.demo`` as a process),
watched from the simulators' ground truth (tests/rmmt/fleetrun.py)."""
from __future__ import annotations

import json
import sqlite3
import subprocess
import sys

import fleetrun as fr
from sim.rmmt.procs import truth_url


def test_demo_with_two_scanners_on_one_clock_no_conflict_every_tile_once(tmp_path, udpm_url, py_env):
    """make demo-rmmt DEMO_ARGS="--scanners 2 --time-source bus" on a small room (a short
    dwell: SETTLE, TRIGGER of tests/rmmt/fleetrun.py), watched from
    the simulators' ground truth: two stacks on one clock master, the fleet (no conflict
    between the carts' true poses), the merge (every tile exactly once, on its true tile),
    the maps and the report of the merged dataset, the summary's time and map error."""
    lay, path, _ = fr.room(tmp_path)
    out = tmp_path / "demo"
    truth = fr.Truth([truth_url(udpm_url, i) for i in range(2)])   # the demo's ground-truth buses
    truth.start()
    try:
        run = subprocess.run([sys.executable, "-m", "sim.rmmt.demo", "--layout", str(path),
                              "--scanners", "2", "--out", str(out), "--time-source", "bus",
                              "--settle", str(fr.SETTLE), "--trigger", str(fr.TRIGGER),
                              "--time-scale", str(fr.BUS_SCALE), "--no-console"],
                             capture_output=True, text=True, env=py_env, timeout=900)
    finally:
        truth.running = False
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    res = json.loads((out / "scan_result.json").read_text())
    fr.check_fleet_run(res, lay, truth)
    s = json.loads((out / "summary.json").read_text())
    n = len(lay.free_tiles())
    assert s["time_source"] == "bus" and s["sim_clock"]["sim_s"] >= s["simulated_s"] > 0
    for i, p in enumerate(res["parts"]):                       # each cart's dataset, ground truth
        rows, agree = fr.true_tiles_agree(out / f"r{i}")
        assert agree and len(rows) == p["tiles"]
    assert all(c["rmmt_daq"] == 0 for c in s["exit_codes"] if "rmmt_daq" in c)
    assert sum("rmmt_daq" in c for c in s["exit_codes"]) == 2
    db = sqlite3.connect(out / "scan.sqlite")                  # the merged dataset
    cur = db.execute("SELECT tile_x, tile_y FROM current_samples").fetchall()
    assert sorted(cur) == sorted(lay.free_tiles())             # every tile exactly once
    assert len(cur) == len(set(cur)) == db.execute("SELECT COUNT(*) FROM samples").fetchone()[0]
    m = json.loads((out / "merge.json").read_text())
    assert m["missing"] == [] and m["duplicates"] == [] and m["integrity"] == "ok"
    assert db.execute("SELECT COUNT(*) FROM readings").fetchone()[0] == 72 * n
    scans = [name for (name,) in db.execute("SELECT name FROM scans ORDER BY id")]
    assert scans == ["twin-auto@R0", "twin-auto@R1"]
    assert s["mode"] == "fleet" and s["scanners"] == 2 and s["samples"] == n
    assert s["merge"]["tiles"] == n and s["merge"]["missing_names"] == [] and not s["dead"]
    assert [c["robot_id"] for c in s["carts"]] == [0, 1]
    for i in range(len(res["parts"])):                         # where each cart's time went
        assert s["timeline"][str(i)]["commands"] > 0 and s["timeline"][str(i)]["total_min"] > 0
        assert f"where R{i}'s time went" in run.stdout
    assert all(c["true_tile_agrees"] == c["samples"] > 0.4 * n for c in s["carts"])
    assert 0 < s["floor_min"] < s["simulated_min"] and s["manual_cart_min"] == 60.0
    me = s["map_error"]["estimated"]["vs_air"]
    assert me["tiles"] == len(fr.maperror_inlets(lay)) and len(me["levels"]) == 8
    assert "2 scanners" in run.stdout and "per level" in run.stdout
    assert len(list((out / "maps").glob("level_*.png"))) == 8
    rep = json.loads((out / "report" / "report.json").read_text())
    assert rep["dataset"]["tiles"] == n
