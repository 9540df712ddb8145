"""``host.replay plot``: the figures of the demo run and of a scan run are drawn, and they
show the data (not blank canvases)."""
import subprocess
import sys

import cv2
import numpy as np

from host.replay import figures, series

from test_replay_metrics import SCAN, STATUS, scan_log

DEMO_FIGURES = {"trajectories.png", "distances.png", "velocities.png", "layer_depths.png",
                "localiser_errors.png"}


def _ink(path) -> float:
    """Fraction of pixels that are not the white background."""
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    assert img is not None and img.shape[0] > 300 and img.shape[1] > 500
    return float(np.mean(img < 200))


def test_demo_run_figures(tmp_path, demo_log):
    res = figures.make_plots(demo_log, tmp_path, channel="R1_LINK")
    names = {p.rsplit("/", 1)[-1] for p in res["written"]}
    assert names == DEMO_FIGURES | {"channel_R1_LINK.png"}
    assert set(res["skipped"]) == {"daq_progress", "scan_path"}
    for n in names:
        assert 0.01 < _ink(tmp_path / n) < 0.6, n


def test_odometry_is_placed_by_ground_truth(demo_log):
    s = series.collect(demo_log)
    for rid in (0, 1, 2):
        odo, truth = s.get("odometry", rid), s.get("truth", rid)
        x, y, th, placed = series.anchored_odometry(odo, truth)
        gx, gy, _ = series.interp_pose(truth, odo["t"])
        ok = np.isfinite(x) & np.isfinite(gx)
        assert placed and ok.sum() > 100
        assert np.max(np.hypot(x[ok] - gx[ok], y[ok] - gy[ok])) < 0.05   # simulated wheels


def test_commanded_velocity_follows_the_measured(demo_log):
    s = series.collect(demo_log)
    odo, cmd = s.get("odometry", 1), s.get("commands", 1)
    t, v, w = series.commanded_velocity(cmd, odo)
    vm = np.interp(t, odo["t"], odo["v_mps"])
    inside = (t > cmd["t"][0] + 1.0) & (t < odo["t"][-1])
    assert np.max(np.abs(v[inside] - vm[inside])) < 0.03 and np.max(np.abs(v)) > 0.05


def test_scan_figures(tmp_path):
    path = tmp_path / "scan.lcmlog"
    scan_log(path, SCAN, bad={3}, statuses=STATUS)
    res = figures.make_plots(path, tmp_path / "f")
    names = {p.rsplit("/", 1)[-1] for p in res["written"]}
    assert names == {"daq_progress.png", "scan_path.png"}
    for n in names:
        assert _ink(tmp_path / "f" / n) > 0.01


def test_cli(tmp_path, demo_log, py_env):
    res = subprocess.run([sys.executable, "-m", "host.replay", "plot", str(demo_log), "--out",
                          str(tmp_path), "--start", "2", "--end", "8"],
                         capture_output=True, text=True, env=py_env, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "wrote" in res.stdout and "not drawn (no data in the log): daq_progress, scan_path" \
        in res.stdout
    empty = tmp_path / "e.lcmlog"
    empty.write_bytes(b"")
    res = subprocess.run([sys.executable, "-m", "host.replay", "plot", str(empty), "--out",
                          str(tmp_path / "e")], capture_output=True, text=True, env=py_env)
    assert res.returncode == 1 and "nothing to plot" in res.stderr
