"""``make demo-rmmt`` through the real processes (``sim.rmmt.demo`` as a process: sim.arcos,
sim.rmmt, onboard.arcosd, onboard.rmmt_daq and the host's scan), on the simulated clock of
``sim.clock`` (every process in lock-step with the slowest, so the outcome does not depend
on the machine's load): the autonomous scan of the lab end to end, and the scripted
serpentine."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
LAB = REPO / "layouts" / "lab.layout"
BUS_SCALE = 40.0        # at most x40; the clock master goes only as fast as every process keeps up
#: the demo's --trigger for the lab run: the box takes its scan as the trigger rises (the
#: readings are the same for any length), so 0.5 s instead of the thesis's 2 s checks the
#: same scan with 81 simulated s (54 tiles x 1.5 s) less of the stack at work
TRIGGER_S = 0.5


def test_demo_autonomous_scan_of_the_lab_end_to_end(tmp_path, udpm_url, py_env):
    """make demo-rmmt at small scale: the autonomous scan of the lab through the real
    daemons (host.rmmt scan as a process), an obstacle on G4 found during the scan,
    then the maps and the report (a short trigger: TRIGGER_S)."""
    out = tmp_path / "demo"
    res = subprocess.run([sys.executable, "-m", "sim.rmmt.demo", "--layout", str(LAB),
                          "--block", "6,3", "--out", str(out), "--time-source", "bus",
                          "--trigger", str(TRIGGER_S),
                          "--time-scale", str(BUS_SCALE), "--no-console"],
                         capture_output=True, text=True, env=py_env, timeout=600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["mode"] == "autonomous" and s["targets"] == 55
    assert s["obstacle_names"] == ["G4"] and s["skipped_names"] == [] and s["replans"] == 1
    assert s["acquired"] == s["samples"] == s["distinct_tiles"] == 54
    assert s["box_tile_agrees"] == s["true_tile_agrees"] == 54
    assert s["integrity"] == "ok" and s["illegal_transitions"] == 0
    assert s["invalid_readings"] >= 54                    # sensor 13 is dead on every tile
    assert 0 < s["floor_min"] < s["simulated_min"] and s["ratio_to_floor"] > 1.0
    assert "min" in res.stdout and "floor" in res.stdout and "60 min" in res.stdout
    # the map at the six inlet tiles against the simulator's true field: the settled values
    # estimated from the sensors' response are closer to what settled sensors read
    me = s["map_error"]
    assert me["estimated"]["vs_air"]["tiles"] == 6 and len(me["estimated"]["vs_air"]["levels"]) == 8
    assert me["estimated"]["vs_settled_sensors"]["rms_c"] < me["raw"]["vs_settled_sensors"]["rms_c"]
    assert "map error at 6 rack inlets" in res.stdout
    lines = (out / "scan.csv").read_text().splitlines()
    assert len(lines) == 1 + 54 * 72
    assert lines[0].startswith("tile_x,tile_y,heading_deg,level,row,col,temperature_c,utime,"
                               "cycles_left,cycles_right")
    assert len(list((out / "maps").glob("level_*.png"))) == 8
    assert len(list((out / "maps").glob("level_*.csv"))) == 8
    assert sorted(p.name for p in (out / "maps").glob("inlet_row_*.png")) == ["inlet_row_A.png",
                                                                            "inlet_row_B.png"]
    rep = json.loads((out / "report" / "report.json").read_text())
    assert rep["dataset"]["tiles"] == 54 and rep["racks"] == 12
    assert (out / "report" / "report.md").read_text().startswith("# Rack inlet temperatures")


def test_demo_scripted_serpentine(tmp_path, udpm_url, py_env):
    out = tmp_path / "demo"
    res = subprocess.run([sys.executable, "-m", "sim.rmmt.demo", "--scripted", "--tiles", "6",
                          "--lane-length", "3", "--layout", str(LAB), "--out", str(out),
                          "--time-source", "bus", "--time-scale", str(BUS_SCALE), "--no-maps",
                          "--no-console"],
                         capture_output=True, text=True, env=py_env, timeout=600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    s = json.loads((out / "summary.json").read_text())
    assert s["mode"] == "scripted" and s["samples"] == s["distinct_tiles"] == 6
    assert s["box_tile_agrees"] == 6 and s["integrity"] == "ok"
    assert len((out / "scan.csv").read_text().splitlines()) == 1 + 6 * 72
