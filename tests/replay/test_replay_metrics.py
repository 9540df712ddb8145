"""``host.replay metrics``: the batch experiments' numbers for the same trajectories, and
the scan metrics of thermal-scanner runs."""
import json
import math
import subprocess
import sys

import lcm
import numpy as np
import pytest

import lcmtypes
from host.planner.experiment import run_experiment
from host.planner.params import preset
from host.replay import metrics, scan

T0 = 1_700_000_000_000_000


def truth_log(path, x, y, th, radius, dt):
    """The trajectories as the simulator publishes them: one SIM_GROUND_TRUTH per step."""
    log = lcm.EventLog(str(path), "w", overwrite=True)
    S, N = x.shape
    for k in range(S):
        m = lcmtypes.sim_ground_truth_t()
        m.utime, m.seq, m.sim_time_s, m.n = T0 + round(k * dt * 1e6), k, k * dt, N
        m.robot_id = list(range(N))
        m.x_m, m.y_m, m.theta_rad = x[k].tolist(), y[k].tolist(), th[k].tolist()
        m.v_mps, m.omega_radps = [0.0] * N, [0.0] * N
        m.radius_m = [float(radius)] * N
        log.write_event(m.utime + 50, "SIM_GROUND_TRUTH", m.encode())
    log.close()


BATCH_KEYS = ["max_simultaneous_collisions", "contact_events", "closest_gap_m",
              "collisions_disappear_step", "settling_step", "settling_time_s",
              "equilibrium_mean_distance_m", "final_mean_distance_m", "E_l", "E_a", "energy",
              "coverage_area_m2", "components_final"]


@pytest.mark.parametrize("cfg", [
    dict(preset="ch4.3.1", law="4.7", neighbourhood="gabriel", avoidance="none", robots=9,
         side=1.6, steps=80),
    dict(preset="ch4.3.3", law="4.8", neighbourhood="range", avoidance="layered", robots=7,
         side=1.2, steps=60),
])
def test_metrics_equal_the_batch_experiments(tmp_path, cfg):
    p = preset(cfg["preset"], law=cfg["law"], neighbourhood=cfg["neighbourhood"],
               avoidance=cfg["avoidance"])
    rep, arrays, m = run_experiment(p, trials=1, robots=cfg["robots"], steps=cfg["steps"],
                                    seed=5, side=cfg["side"], jobs=1, progress=False)
    x, y, th = arrays[0][0], arrays[0][1], arrays[0][2]
    path = tmp_path / "run.lcmlog"
    truth_log(path, x, y, th, m.radius_m, p.dt)
    res = metrics.compute(path, comm_range=p.comm_range, w_a=rep["w_a"],
                          neighbourhood=p.neighbourhood)
    batch = rep["per_trial"][0]
    assert res["samples"] == cfg["steps"] + 1 and res["source"] == "SIM_GROUND_TRUTH"
    for k in BATCH_KEYS:
        a, b = res[k], batch[k]
        if isinstance(b, float):
            assert a == pytest.approx(b, rel=1e-12, abs=1e-12), k
        else:
            assert a == b, k
    assert batch["max_simultaneous_collisions"] > 0 or batch["closest_gap_m"] > 0


def test_metrics_of_the_demo_run(demo_log):
    res = metrics.compute(demo_log, desired=1.3)
    assert res["robots"] == [0, 1, 2] and res["max_simultaneous_collisions"] == 0
    assert 0 < res["closest_gap_m"] < 1.5 and res["energy"] > 0


# ---------------------------------------------------------------------- scan metrics
def scan_log(path, tiles, bad=(), statuses=()):
    """tiles: [(row, col, heading_deg)] in order; bad: sample indices with a dead sensor."""
    log = lcm.EventLog(str(path), "w", overwrite=True)
    for k, (r, c, h) in enumerate(tiles):
        m = lcmtypes.tile_sample_t()
        m.utime, m.seq, m.robot_id = T0 + k * 3_000_000, k, 4
        m.tile_id, m.tile_row, m.tile_col = f"{chr(65 + r)}{c}", r, c
        m.heading_rad, m.x_m, m.y_m = math.radians(h), 0.6 * c, 0.6 * r
        m.temperature_c = [20.0 + 0.1 * i for i in range(72)]
        m.valid_mask_lo, m.valid_mask_mid, m.valid_mask_hi = -1, -1, 0xFF
        if k in bad:
            m.valid_mask_mid = -1 ^ (1 << 5)
        log.write_event(m.utime, "R4_TILE_SAMPLE", m.encode())
    for t_s, state, done, total, nbad in statuses:
        d = lcmtypes.daq_status_t()
        d.utime, d.robot_id, d.state = T0 + int(t_s * 1e6), 4, state
        d.dataset_path, d.last_error = "/data/scan1", ""
        d.tiles_done, d.tiles_total, d.samples_bad = done, total, nbad
        d.samples_recorded = done
        log.write_event(d.utime, "R4_DAQ_STATUS", d.encode())
    log.close()


D = lcmtypes.daq_status_t
SCAN = [(0, 0, 0), (0, 1, 0), (0, 2, 0), (0, 2, 90), (1, 2, 90), (1, 1, 180), (1, 0, 180),
        (0, 0, 270), (0, 1, 0)]
STATUS = [(-2.0, D.STATE_IDLE, 0, 6, 0), (-1.0, D.STATE_MOVING, 0, 6, 0),
          (10.0, D.STATE_ACQUIRING, 4, 6, 1), (30.0, D.STATE_DONE, 6, 6, 2)]


def test_scan_metrics(tmp_path):
    path = tmp_path / "scan.lcmlog"
    scan_log(path, SCAN, bad={3, 7}, statuses=STATUS)
    (s,) = scan.compute(path)
    assert s["robot_id"] == 4 and s["samples"] == 9 and s["tiles"] == 6
    assert s["tiles_total"] == 6 and s["coverage"] == 1.0
    assert s["repeats"] == 1                    # (0,2) sampled at two headings
    assert s["revisits"] == 2                   # back to (0,0) and (0,1)
    assert s["turns"] == 4                      # 0->90, 90->180, 180->270, 270->0
    assert s["turned_deg"] == pytest.approx(360.0)
    assert s["scan_time_s"] == pytest.approx(24.0) and s["daq_time_s"] == pytest.approx(31.0)
    assert s["samples_flagged"] == 2 and s["daq_samples_bad"] == 2
    assert s["path_m"] == pytest.approx(0.6 * 7)          # seven moves of one tile


def test_scan_log_without_poses_gets_scan_metrics_only(tmp_path, py_env):
    path = tmp_path / "scan.lcmlog"
    scan_log(path, SCAN[:4], statuses=STATUS[:2])
    res = subprocess.run([sys.executable, "-m", "host.replay", "metrics", str(path), "--json"],
                         capture_output=True, text=True, env=py_env)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["source"] is None and out["scan"][0]["tiles"] == 3
    assert out["scan"][0]["daq_time_s"] is None                 # never reached done
    res = subprocess.run([sys.executable, "-m", "host.replay", "metrics", str(path)],
                         capture_output=True, text=True, env=py_env)
    assert "scan R4: samples 4, tiles 3" in res.stdout


def test_turn_threshold(tmp_path):
    path = tmp_path / "scan.lcmlog"
    scan_log(path, [(0, 0, 0), (0, 1, 30), (0, 2, 60), (0, 3, 150)])
    assert scan.compute(path)[0]["turns"] == 1
    assert scan.compute(path, turn_deg=20)[0]["turns"] == 3
    assert np.isclose(scan.compute(path)[0]["turned_deg"], 150.0)


@pytest.mark.parametrize("kind,comm", [("gabriel", 1e9), ("gabriel", 1.5), ("range", 2.0),
                                       ("range", 1e9)])
def test_batched_average_distance_equals_the_per_sample_one(kind, comm):
    from host.planner import metrics as pm
    rng = np.random.default_rng(4)
    x = rng.uniform(0, 5, (700, 12)).cumsum(axis=0) * 0.01 + rng.uniform(0, 5, 12)
    y = rng.uniform(0, 5, (700, 12))
    x[rng.random(x.shape) < 0.05] = np.nan                  # robots not seen at a sample
    x[10] = np.nan                                          # nobody seen
    a = metrics.average_distance(x, y, kind, comm, chunk=128)
    b = pm.average_neighbour_distance(x, y, kind, comm)
    assert np.array_equal(np.isnan(a), np.isnan(b)) and np.isnan(a[10])
    assert np.nanmax(np.abs(a - b)) < 1e-12


def _dataset_scan(path, turn_deg=45.0):
    """The scan metrics from the daemon's dataset itself (SQLite), by the same
    definitions, computed here from the samples table."""
    import sqlite3
    db = sqlite3.connect(path)
    rows = db.execute("SELECT tile_x, tile_y, heading_deg, utime, cart_x_m, cart_y_m, n_valid, "
                      "settle_s FROM samples ORDER BY id").fetchall()
    seen, repeats, revisits, turns, path_m = set(), 0, 0, 0, 0.0
    for k, (x, y, h, _, cx, cy, _, _) in enumerate(rows):
        if k:
            px, py, ph, _, pcx, pcy, _, _ = rows[k - 1]
            turns += int(min(abs(h - ph), 360 - abs(h - ph)) > turn_deg)
            path_m += math.hypot(cx - pcx, cy - pcy)
            if (x, y) == (px, py):
                repeats += 1
            elif (x, y) in seen:
                revisits += 1
        seen.add((x, y))
    (started, ended), = db.execute("SELECT started_utime, ended_utime FROM scans").fetchall()
    return {"samples": len(rows), "tiles": len(seen), "repeats": repeats, "revisits": revisits,
            "turns": turns, "path_m": path_m, "scan_time_s": (rows[-1][3] - rows[0][3]) / 1e6,
            "samples_flagged": sum(1 for r in rows if r[6] < 72),
            "settle_min_s": min(r[7] for r in rows), "scan_open_s": (ended - started) / 1e6}


def test_scan_metrics_of_a_recorded_rig_scan_equal_its_dataset(tmp_path, py_env):
    """A real scan (the acquisition daemon with arcosd, the firmware simulator and the
    simulated box and board, sim/rmmt/rig.py), logged as lcm-logger would: `metrics` on
    the log gives what the daemon's dataset holds."""
    from mrobot_common import layout as L
    from sim.rmmt.riglog import record_scan
    from sim.rmmt.script import serpentine
    C = lcmtypes.rmmt_cmd_t
    from host.replay.rmmt_spec import REPO
    lay = L.load(REPO / "layouts" / "lab.layout")
    cmds, tiles = serpentine(lay, lay.start, 2, 2, first_turn="left")
    # a left turn and a step onto the start tile again (a revisit), then a re-scan (a repeat)
    cmds += [(C.CMD_TURN_LEFT, {}), (C.CMD_FORWARD, {}), (C.CMD_ACQUIRE, {})]

    def faults(rig):
        rig.world.box.open_prob = 0.01          # intermittent open thermocouples

    res = record_scan(tmp_path / "rig", tmp_path / "scan.lcmlog", cmds, setup=faults)
    out = subprocess.run([sys.executable, "-m", "host.replay", "metrics", res["log"], "--json"],
                         capture_output=True, text=True, env=py_env)
    assert out.returncode == 0, out.stderr
    (s,) = json.loads(out.stdout)["scan"]
    want = _dataset_scan(res["dataset"])
    assert (want["samples"], want["tiles"], want["revisits"], want["repeats"], want["turns"]) == \
        (6, 4, 1, 1, 3)                         # what the commands make, in the dataset
    for k in ("samples", "tiles", "repeats", "revisits", "turns", "samples_flagged"):
        assert s[k] == want[k], k
    assert 0 < s["samples_flagged"] < s["samples"]      # the intermittent sensors, seeded
    assert s["daq_samples_recorded"] == want["samples"] and s["tiles_total"] == len(lay.free_tiles())
    assert s["path_m"] == pytest.approx(want["path_m"], abs=1e-9)
    assert s["scan_time_s"] == pytest.approx(want["scan_time_s"], abs=1e-6)
    assert s["settle_min_s"] == pytest.approx(want["settle_min_s"], abs=1e-9)
    assert s["scan_closed"] and abs(s["scan_open_s"] - want["scan_open_s"]) < 0.01
    assert s["obstacles"] == 0 and s["pulse_mismatches"] == 0 and s["cmds_rejected"] == 0


def test_scan_metrics_of_the_rmmt_replay_input():
    """The checked-in rig scan (the process-replay input): the daemon's own statuses."""
    from host.replay.rmmt_spec import INPUT_LOG
    (s,) = scan.compute(INPUT_LOG)
    assert (s["samples"], s["tiles"], s["repeats"], s["revisits"], s["turns"]) == (8, 6, 1, 1, 3)
    assert s["daq_time_s"] is None and s["scan_closed"] and s["scan_open_s"] > s["scan_time_s"]
