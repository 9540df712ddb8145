"""Experiment / tables CLIs (subprocess, tiny sizes) and replay metrics on a real log."""
import argparse
import json
import os
import subprocess
import sys

import lcm
import numpy as np
import pytest

import lcmtypes
from host.replay import metrics as rmetrics

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def run(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def test_experiment_cli_tiny(tmp_path):
    out = tmp_path / "r.json"
    npz = tmp_path / "t.npz"
    csvf = tmp_path / "t.csv"
    r = run("host.planner.experiment", "--law", "4.8", "--neighbourhood", "gabriel", "--order", "2",
            "--avoidance", "layered", "--robot", "nonholonomic", "--trials", "2", "--robots", "8",
            "--steps", "40", "--seed", "3", "--json", str(out), "--trajectories", str(npz),
            "--csv", str(csvf), "--plots", str(tmp_path / "plots"), "--jobs", "2")
    assert r.returncode == 0, r.stderr
    assert "step 40/40" in r.stderr
    rep = json.loads(out.read_text())
    assert rep["seeds"] == [[3, 0], [3, 1]]
    assert len(rep["per_trial"]) == 2 and rep["config"]["avoidance"] == "layered"
    assert rep["w_a_calibration"]["seed"] == [3, 1_000_000]
    for key in ("max_simultaneous_collisions", "contact_events", "closest_gap_m", "settling_step",
                "energy", "coverage_area_m2", "components_final"):
        assert key in rep["per_trial"][0]
    z = np.load(npz)
    assert z["x"].shape == (2, 41, 8) and z["theta"].shape == (2, 41, 8)
    assert z["radius"].shape == (8,) and float(z["dt"]) == pytest.approx(0.2)
    assert len(csvf.read_text().splitlines()) == 3
    assert sorted(os.listdir(tmp_path / "plots"))[0].endswith(".png")
    # trajectories reproduce the reported energy
    from host.planner.metrics import energy
    El, _ = energy(z["x"][0], z["y"][0], z["theta"][0])
    assert El == pytest.approx(rep["per_trial"][0]["E_l"])


def test_experiment_cli_rejects_bad_values():
    r = run("host.planner.experiment", "--trials", "0", "--quiet")
    assert r.returncode == 2
    r = run("host.planner.experiment", "--order", "-1", "--quiet")
    assert r.returncode == 2 and "order" in r.stderr


def test_tables_cli_no_guard_areas_and_energy_variants():
    r = run("host.planner.tables", "--trials", "1", "--steps", "30", "--robots", "8",
            "--only", "4.4,4.8", "--no-guard", "--energy-variants", "--areas", "--quiet",
            "--jobs", "1", timeout=300)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "CA I alone" in out and "up to 4 collisions at some moments, within the first 300" \
        in out and "1 to 2 collisions consistently" in out
    assert "collisions completely avoided" in out
    assert "Table 4.8 variants" in out and "release when the outer neighbours are released" in out
    assert "Start areas of Ch. 4.2.2" in out
    for side in ("5.0", "6.0", "7.0", "8.0"):
        assert f"  {side}  " in out


def test_tables_cli_quick():
    r = run("host.planner.tables", "--trials", "1", "--steps", "30", "--robots", "8",
            "--only", "4.4,4.8", "--quiet", "--jobs", "1")
    assert r.returncode == 0, r.stderr
    assert "Table 4.4" in r.stdout and "171" in r.stdout and "356" in r.stdout
    assert "27.1668" in r.stdout and "29.3%" in r.stdout


def _write_log(path, with_truth):
    log = lcm.EventLog(str(path), "w", overwrite=True)
    t0 = 1_700_000_000_000_000
    # two robots approach, touch for two samples, separate; a third far away
    xs = [2.0, 1.0, 0.5, 0.55, 1.2, 2.0, 2.0, 2.0]
    for k, xb in enumerate(xs):
        ut = t0 + k * 200_000
        if with_truth:
            m = lcmtypes.sim_ground_truth_t()
            m.utime = ut; m.sim_time_s = k * 0.2; m.n = 3
            m.robot_id = [1, 2, 3]; m.x_m = [0.0, xb, 10.0]; m.y_m = [0.0, 0.0, 0.0]
            m.theta_rad = [0.0, 3.1 if k % 2 else -3.1, 0.0]
            m.v_mps = [0.0] * 3; m.omega_radps = [0.0] * 3; m.radius_m = [0.3, 0.3, 0.3]
            log.write_event(ut, "SIM_GROUND_TRUTH", m.encode())
        for rid, x in ((1, 0.0), (2, xb), (3, 10.0)):
            s = lcmtypes.robot_state_t()
            s.utime = ut; s.robot_id = rid; s.x_m = x
            log.write_event(ut + 10, f"R{rid}_STATE", s.encode())
    log.write_event(t0, "FOREIGN", b"not a message")
    log.close()


@pytest.mark.parametrize("truth", [True, False])
def test_replay_metrics_from_eventlog(tmp_path, truth):
    path = tmp_path / "run.lcm"
    _write_log(path, truth)
    res = rmetrics.compute(str(path))
    assert res["source"] == ("SIM_GROUND_TRUTH" if truth else "R*_STATE")
    assert res["max_simultaneous_collisions"] == 1
    assert res["contact_events"] == 1
    assert res["closest_gap_m"] == pytest.approx(-0.1)
    assert res["final_mean_distance_m"] > 1.0
    assert res["energy"] > 0 and "settling_step" in res and "settling_time_s" in res
    if truth:
        assert res["E_a"] == pytest.approx(7 * (2 * np.pi - 6.2) ** 2)


def test_replay_register_and_cli(tmp_path, capsys):
    path = tmp_path / "run.lcm"
    _write_log(path, True)
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="command")
    rmetrics.register(sub)
    args = ap.parse_args(["metrics", str(path), "--json", "--plots", str(tmp_path / "p"),
                          "--desired-distance", "4.0"])
    assert args.func(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["max_simultaneous_collisions"] == 1
    assert out["final_error_pct"] == pytest.approx(25.0)    # Gabriel edges 2 m and 8 m: mean 5
    assert os.path.exists(tmp_path / "p" / "average_distance.png")
    with pytest.raises(ValueError):
        empty = tmp_path / "empty.lcm"
        lcm.EventLog(str(empty), "w", overwrite=True).close()
        rmetrics.compute(str(empty))


def test_replay_bad_input_counted(tmp_path):
    path = tmp_path / "bad.lcm"
    log = lcm.EventLog(str(path), "w", overwrite=True)
    t0 = 1_700_000_000_000_000
    for k in range(20):
        ut = t0 + k * 200_000
        for rid in (1, 2):
            if rid == 2 and k >= 5:
                continue                                   # robot 2 vanishes
            s = lcmtypes.robot_state_t(); s.utime = ut; s.robot_id = rid
            s.x_m = float("nan") if (rid == 1 and k == 3) else 2.0 * rid
            log.write_event(ut, f"R{rid}_STATE", s.encode())
    m = lcmtypes.sim_ground_truth_t()
    log.close()
    res = rmetrics.compute(str(path))
    assert res["bad_states"] == 1
    assert res["stale_samples"] > 0
    assert res["max_simultaneous_collisions"] == 0
    # ground truth with a duplicated id
    path2 = tmp_path / "dup.lcm"
    log = lcm.EventLog(str(path2), "w", overwrite=True)
    m.n = 3; m.robot_id = [1, 2, 2]; m.x_m = [0.0, 3.0, 0.1]; m.y_m = [0.0] * 3
    m.theta_rad = [0.0] * 3; m.v_mps = [0.0] * 3; m.omega_radps = [0.0] * 3; m.radius_m = [0.3] * 3
    for k in range(3):
        m.sim_time_s = 0.2 * k
        log.write_event(t0 + k, "SIM_GROUND_TRUTH", m.encode())
    log.close()
    res = rmetrics.compute(str(path2))
    assert res["duplicate_ids"] == 3 and res["max_simultaneous_collisions"] == 0


def test_experiment_single_robot_gives_strict_json(tmp_path):
    out = tmp_path / "one.json"
    r = run("host.planner.experiment", "--robots", "1", "--trials", "1", "--steps", "10",
            "--avoidance", "layered", "--quiet", "--jobs", "1", "--json", str(out))
    assert r.returncode == 0, r.stderr

    def bad(c):
        raise ValueError(c)
    rep = json.loads(out.read_text(), parse_constant=bad)
    assert rep["per_trial"][0]["settling_step"] is None
    assert rep["per_trial"][0]["max_simultaneous_collisions"] == 0
