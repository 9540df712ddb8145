"""The demo through the full stack: the firmware simulator with 10 robots, one
onboard.arcosd per robot over its own TCP link, the live planner and the log
recorder, all in the isolated network (Ch. 4.3.3). The recorded log must show zero
ground-truth collisions and convergence to the desired 1.3 m +- 5 %. The demo runs on the
simulated clock (``--time-source bus``): its 45 s are simulated seconds, and a loaded
machine makes it slower, not different. 35 s, not the demo's 60: the team spreads from its
compact start (where collisions are possible) in the first 10 s and is in the 5 % band
from about 25 s on (the metrics' settling time: 21-28 s in the fault and loss runs of
tests/safety/test_safe_faults.py); the last 25 s of a 60 s run add nothing the checks look
at, and 35 s still give every robot's state and command counts the margins below."""
import json
import subprocess
import sys
from pathlib import Path

from mrobot_common import isolation as isolate

REPO = Path(__file__).resolve().parents[2]
DURATION_S = 35.0


def test_demo_team_deploys_without_collisions(tmp_path, py_env):
    out = tmp_path / "demo"
    argv, env, mode = isolate.isolated_command(
        [sys.executable, "-m", "mrobot_launch.demo", "--team", str(REPO / "teams" / "demo.toml"),
         "--duration", str(DURATION_S), "--out", str(out), "--no-console", "--time-source", "bus"],
        require=True)
    env["PYTHONPATH"] = py_env["PYTHONPATH"]
    res = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=1500)
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-4000:]
    clock = json.loads((out / "sim_clock_summary.json").read_text())
    print(json.dumps({k: clock[k] for k in ("sim_s", "wall_s", "ratio", "max_lag_s")}))
    assert clock["sim_s"] >= DURATION_S and clock["max_lag_s"] <= clock["lookahead_s"]
    m = json.loads((out / "metrics.json").read_text())
    print(json.dumps({k: m[k] for k in ("max_simultaneous_collisions", "contact_events",
                                         "closest_gap_m", "settling_time_s",
                                         "final_mean_distance_m", "final_error_pct", "energy")}))
    assert m["source"] == "ground_truth" or "truth" in str(m["source"]).lower()
    assert len(m["robots"]) == 10
    assert m["max_simultaneous_collisions"] == 0 and m["contact_events"] == 0
    assert m["closest_gap_m"] > 0
    assert abs(m["final_error_pct"]) <= 5.0
    assert m["settling_step"] is not None
    for fig in ("initial_configuration.png", "final_configuration.png", "average_distance.png"):
        assert (out / fig).stat().st_size > 1000
    # every robot's daemon published its state and received planner commands
    info = json.loads(subprocess.run([sys.executable, "-m", "host.replay", "info", "--json",
                                      str(out / "run.lcmlog")], capture_output=True, text=True,
                                     env=py_env).stdout)
    chans = {r["channel"]: r for r in info["channels"]}
    for i in range(10):
        assert chans[f"R{i}_STATE"]["count"] > 300, f"R{i}_STATE"
        assert chans[f"R{i}_MOTION_CMD"]["count"] > 150, f"R{i}_MOTION_CMD"
        assert chans[f"R{i}_STATE"]["decode_errors"] == 0
