"""A console process for the drawing tests, and the LCM messages they feed it with known
values (tile samples, robot states, commands, layer depths, ground truth), published on
the isolated network's bus so the console hears them as it hears the daemons."""
from __future__ import annotations

import contextlib
import json
import math
import os
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import lcm

import lcmtypes
from console_browser import free_port, wait_until

REPO = Path(__file__).resolve().parents[2]
LAB = REPO / "layouts" / "lab.layout"


@contextlib.contextmanager
def console(tmp: Path, *args: str):
    """``python -m host.console`` on a free port; yields its base URL and stdout lines."""
    port = free_port()
    out = open(tmp / "console.out", "w")
    proc = subprocess.Popen([sys.executable, "-m", "host.console", "--port", str(port),
                             "--insecure", *args], cwd=REPO, stdout=out,
                            stderr=open(tmp / "console.log", "w"))
    url = f"http://127.0.0.1:{port}"

    def up():
        with urllib.request.urlopen(url + "/api/snapshot", timeout=2) as r:
            return json.loads(r.read())
    try:
        wait_until(up, 20, "the console's /api/snapshot")
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
        out.close()


class Feed:
    def __init__(self):
        self.lc = lcm.LCM(os.environ["LCM_DEFAULT_URL"])
        self.seq = 0

    def _pub(self, ch, m):
        self.seq += 1
        m.seq = self.seq
        self.lc.publish(ch, m.encode())

    def sample(self, robot, col, row, level_means, utime=None, invalid_levels=(), heading=0.0):
        m = lcmtypes.tile_sample_t()
        m.utime = utime or int(time.time() * 1e6)
        m.robot_id, m.tile_col, m.tile_row = robot, col, row
        m.tile_id = f"{chr(65 + col)}{row + 1}"
        m.heading_rad = heading
        t = []
        for k, v in enumerate(level_means):
            t += [math.nan if k in invalid_levels else v] * 9
        m.temperature_c = t
        n = sum(1 for v in t if math.isfinite(v))
        m.valid_mask_lo, m.valid_mask_mid, m.valid_mask_hi = -1, -1, 0xFF if n == 72 else 0
        self._pub(f"R{robot}_TILE_SAMPLE", m)

    def truth(self, poses, v=None):
        """poses: {robot: (x, y, theta, radius)}"""
        m = lcmtypes.sim_ground_truth_t()
        m.utime = int(time.time() * 1e6)
        ids = sorted(poses)
        m.n = len(ids)
        m.robot_id = ids
        m.x_m = [poses[i][0] for i in ids]
        m.y_m = [poses[i][1] for i in ids]
        m.theta_rad = [poses[i][2] for i in ids]
        m.radius_m = [poses[i][3] for i in ids]
        m.v_mps = [(v or {}).get(i, 0.0) for i in ids]
        m.omega_radps = [0.0] * m.n
        self._pub("SIM_GROUND_TRUTH", m)

    def state(self, robot, x, y, th, v=0.0):
        m = lcmtypes.robot_state_t()
        m.utime = int(time.time() * 1e6)
        m.robot_id, m.x_m, m.y_m, m.theta_rad, m.v_mps = robot, x, y, th, v
        m.battery_v, m.motors_enabled, m.link_state = 12.5, True, 2
        m.pose_source = lcmtypes.robot_state_t.POSE_ENCODER
        self._pub(f"R{robot}_STATE", m)

    def team_pose(self, robot, x, y, th, sd=0.05):
        m = lcmtypes.team_pose_t()
        m.utime = int(time.time() * 1e6)
        m.robot_id, m.x_m, m.y_m, m.theta_rad = robot, x, y, th
        m.covariance = [sd * sd / 2, 0, 0, 0, sd * sd / 2, 0, 0, 0, 0.01]
        self._pub(f"R{robot}_TEAM_POSE", m)

    def cmd(self, robot, mode, a=0.0, vmax=0.0, v=0.0):
        m = lcmtypes.motion_cmd_t()
        m.utime = int(time.time() * 1e6)
        m.robot_id, m.mode, m.accel_mps2, m.max_v_mps, m.v_mps = robot, mode, a, vmax, v
        self._pub(f"R{robot}_MOTION_CMD", m)

    def depth(self, robot, depth, nbrs=(), released=True):
        m = lcmtypes.layer_depth_t()
        m.utime = int(time.time() * 1e6)
        m.robot_id, m.depth, m.released = robot, depth, released
        m.n_neighbours, m.neighbour_id = len(nbrs), list(nbrs)
        self._pub(f"R{robot}_LAYER_DEPTH", m)
