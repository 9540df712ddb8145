"""Time series of a log for the figures, collected in one pass (numpy arrays per robot).

Sources, by message type so any channel of that type counts: ``robot_state_t`` (the
robot's own pose, the one its ``pose_source`` names; measured velocities),
``fused_pose_t``, ``sim_ground_truth_t`` (per robot, with
radii), ``motion_cmd_t``, ``layer_depth_t``, ``daq_status_t``, ``tile_sample_t``.
Times are seconds after the log's first record.
"""
from __future__ import annotations

import math
from array import array
from dataclasses import dataclass, field

import numpy as np

from mrobot_common.robot_pose import robot_pose
from host.replay import logread

FIELDS = {
    "robot_state_t": ("odometry", ("x_m", "y_m", "theta_rad", "v_mps", "omega_radps")),
    "fused_pose_t": ("fused", ("x_m", "y_m", "theta_rad")),
    "motion_cmd_t": ("commands", ("mode", "v_mps", "omega_radps", "accel_mps2", "alpha_radps2",
                                  "max_v_mps", "max_omega_radps", "valid_for_s")),
    "layer_depth_t": ("depth", ("depth", "released")),
    "daq_status_t": ("daq", ("state", "tiles_done", "tiles_total", "samples_recorded",
                             "samples_bad")),
}


@dataclass
class Series:
    t0_us: int = 0
    per: dict = field(default_factory=dict)        # (kind, robot) -> {"t": [...], name: [...]}
    radius: dict = field(default_factory=dict)
    samples: dict = field(default_factory=dict)    # robot -> list of tile samples
    stats: logread.ReadStats = field(default_factory=logread.ReadStats)

    def get(self, kind: str, rid: int) -> dict | None:
        d = self.per.get((kind, rid))
        if d is None:
            return None
        if not isinstance(d["t"], np.ndarray):
            for k in d:
                d[k] = np.asarray(d[k], dtype=float)
        return d

    def robots(self, kind: str) -> list[int]:
        return sorted(r for k, r in self.per if k == kind)

    def _add(self, kind, rid, t, values: dict):
        d = self.per.get((kind, rid))
        if d is None:       # compact arrays: a long log's series fit in memory
            d = self.per[(kind, rid)] = {"t": array("d"), **{k: array("d") for k in values}}
        d["t"].append(t)
        for k, v in values.items():
            d[k].append(v)


def collect(path, start_us=None, end_us=None) -> Series:
    s = Series()
    s.t0_us = logread.first_timestamp(path) or 0
    wanted = set(FIELDS) | {"sim_ground_truth_t", "tile_sample_t"}
    for ev in logread.events(path, s.stats, start_us=start_us, end_us=end_us):
        m = ev.msg
        kind = type(m).__name__
        if m is None or kind not in wanted:
            continue
        t = (ev.utime - s.t0_us) / 1e6
        if kind == "sim_ground_truth_t":
            for k in range(m.n):
                rid = int(m.robot_id[k])
                s._add("truth", rid, t, {"x_m": m.x_m[k], "y_m": m.y_m[k],
                                         "theta_rad": m.theta_rad[k], "v_mps": m.v_mps[k]})
                if m.radius_m[k] > 0:
                    s.radius[rid] = m.radius_m[k]
        elif kind == "tile_sample_t":
            s.samples.setdefault(ev.robot_id, []).append(m)
        elif kind == "robot_state_t" and ev.robot_id is not None:
            p = robot_pose(m) or (math.nan, math.nan, math.nan)     # per pose_source
            s._add("odometry", ev.robot_id, t, {"x_m": p[0], "y_m": p[1], "theta_rad": p[2],
                                                "v_mps": m.v_mps, "omega_radps": m.omega_radps})
        elif ev.robot_id is not None:
            name, cols = FIELDS[kind]
            s._add(name, ev.robot_id, t, {c: float(getattr(m, c)) for c in cols})
    return s


def interp_pose(src: dict, t):
    """Pose of ``src`` (t, x_m, y_m, theta_rad) at times ``t`` (heading unwrapped)."""
    th = np.unwrap(src["theta_rad"])
    x = np.interp(t, src["t"], src["x_m"], left=np.nan, right=np.nan)
    y = np.interp(t, src["t"], src["y_m"], left=np.nan, right=np.nan)
    return x, y, np.interp(t, src["t"], th, left=np.nan, right=np.nan)


def anchored_odometry(odo: dict, truth: dict | None):
    """Odometry (own frame) placed in the world by the ground truth at its first sample."""
    x, y, th = odo["x_m"], odo["y_m"], odo["theta_rad"]
    ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(th)
    if truth is None or not ok.any():
        return x, y, th, False
    k = int(np.flatnonzero(ok)[0])
    gx, gy, gth = (float(v[0]) for v in interp_pose(truth, np.array([odo["t"][k]])))
    if not all(math.isfinite(v) for v in (gx, gy, gth)):
        return x, y, th, False
    a = gth - th[k]
    c, s_ = math.cos(a), math.sin(a)
    X = gx + c * (x - x[k]) - s_ * (y - y[k])
    Y = gy + s_ * (x - x[k]) + c * (y - y[k])
    return X, Y, th + a, True


def commanded_velocity(cmd: dict, odo: dict | None, horizon_s: float = 0.5):
    """Velocity set-points implied by the commands, on a 0.05 s grid: velocity mode as
    given, acceleration mode integrated (clamped to its limits) from the measured
    velocity, zero after stop or once a command is older than its validity."""
    t_end = cmd["t"][-1] + horizon_s
    grid = np.arange(cmd["t"][0], t_end, 0.05)
    v = np.zeros_like(grid)
    w = np.zeros_like(grid)
    j, sp_v, sp_w, mode, last = -1, 0.0, 0.0, None, -math.inf
    for i, t in enumerate(grid):
        while j + 1 < len(cmd["t"]) and cmd["t"][j + 1] <= t:
            j += 1
            new = int(cmd["mode"][j])
            if new == 2 and mode != 2:           # MODE_ACCEL starts from the measured speed
                sp_v = float(np.interp(t, odo["t"], odo["v_mps"])) if odo else 0.0
                sp_w = float(np.interp(t, odo["t"], odo["omega_radps"])) if odo else 0.0
            mode, last = new, cmd["t"][j]
        valid = cmd["valid_for_s"][j] if j >= 0 and cmd["valid_for_s"][j] > 0 else horizon_s
        if mode is None or mode in (0, 4) or t - last > valid:
            sp_v = sp_w = 0.0
        elif mode == 1:
            sp_v, sp_w = cmd["v_mps"][j], cmd["omega_radps"][j]
        elif mode == 2 and i:
            dt = t - grid[i - 1]
            mv = cmd["max_v_mps"][j] or 0.5
            mw = cmd["max_omega_radps"][j] or 1.0
            sp_v = min(mv, max(-mv, sp_v + cmd["accel_mps2"][j] * dt))
            sp_w = min(mw, max(-mw, sp_w + cmd["alpha_radps2"][j] * dt))
        v[i], w[i] = sp_v, sp_w
    return grid, v, w
