"""Odometry + camera fusion (dissertation Ch. 6.1): an EKF on the planar pose (x, y, theta).

Frames
------
* floor frame F: x, y on the floor, z up; the robot pose (x, y, theta) lives here.
* board (world) frame W of :mod:`host.localizer.board`, in mm: the board plane is Z = 0
  with +Z towards the camera.  :class:`Rig` places the board in F (ceiling-mounted by
  default: W's origin at ``board_xyz_m``, W's +Z pointing down) and the camera on the
  robot (position ``mount_xyz_m`` in the robot frame, optical axis at ``mount_yaw_deg``
  from the robot's forward axis and ``mount_elevation_deg`` above the horizon, no roll).

Filter
------
Prediction from successive odometry poses o_k (any odometry frame): the increment
``d = o_{k-1}^-1 (+) o_k = (dx, dy, dth)`` in the robot frame is composed onto the state,
``x <- x (+) d``, with ``P <- F P F^T + G Q G^T``, ``Q = diag(sd^2, sd^2, sth^2)``,
``sd^2 = k_dist^2 |d| + 1e-8``, ``sth^2 = k_rot^2 |dth| + k_rot_dist^2 |d| + q_theta dt``
(variances grow linearly with distance, turn and time: a random walk loose enough to
cover systematic scale error and heading drift over the gaps between camera fixes).

Correction from a camera fix z (robot pose computed from the camera pose through the
rig) taken at exposure time t_f: z is carried forward to the filter time by the odometry
increment since t_f (latency compensation), then with H = I, innovation
``nu = z - x`` (angle wrapped), ``S = P + R``, Mahalanobis ``d2 = nu^T S^-1 nu``; accepted
if ``d2 <= gate`` (chi-square, 3 dof), else counted as rejected.  R is the solver's 6x6
covariance propagated through the rig (numerical Jacobian) plus a floor for rig errors.
"""
from __future__ import annotations

import json
import math
from bisect import bisect_left
from collections import deque
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["Rig", "FilterParams", "PoseFilter", "compose", "relative", "wrap", "load_rig"]


def wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def compose(p, d):
    """p (+) d for planar poses (x, y, theta)."""
    c, s = math.cos(p[2]), math.sin(p[2])
    return np.array([p[0] + c * d[0] - s * d[1], p[1] + s * d[0] + c * d[1], wrap(p[2] + d[2])])


def relative(a, b):
    """a^-1 (+) b: pose b in the frame of pose a."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, wrap(b[2] - a[2])])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class Rig:
    board_xyz_m: tuple = (0.0, 0.0, 2.2)     # board centre in the floor frame
    board_yaw_deg: float = 0.0               # rotation of board X from floor x, about z
    board_facing_down: bool = True           # ceiling board (W +Z = floor -z)
    mount_xyz_m: tuple = (0.0, 0.0, 0.7)     # camera centre in the robot frame
    mount_yaw_deg: float = 90.0              # optical axis azimuth from robot forward (+ left)
    mount_elevation_deg: float = 45.0        # optical axis above the horizon

    # ---------------------------------------------------------------- frames
    @property
    def R_FW(self):
        R = _rz(math.radians(self.board_yaw_deg))
        if self.board_facing_down:
            R = R @ np.diag([1.0, -1.0, -1.0])
        return R

    @property
    def R_BC(self):
        """Camera axes (x right, y down, z optical) as columns in the robot frame."""
        az, el = math.radians(self.mount_yaw_deg), math.radians(self.mount_elevation_deg)
        z = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        return np.stack([x, y, z], axis=1)

    def camera_pose(self, pose):
        """Robot pose (x, y, theta) -> (R world->camera, camera centre in W [mm])."""
        R_FB = _rz(pose[2])
        t_FB = np.array([pose[0], pose[1], 0.0])
        p_FC = t_FB + R_FB @ np.asarray(self.mount_xyz_m, float)
        R_FC = R_FB @ self.R_BC
        R_WC = self.R_FW.T @ R_FC
        C_w = self.R_FW.T @ (p_FC - np.asarray(self.board_xyz_m, float)) * 1000.0
        return R_WC.T, C_w

    def robot_pose(self, R_cw, C_w_mm):
        """Camera pose -> (robot (x, y, theta), height error m, tilt error rad)."""
        R_FC = self.R_FW @ np.asarray(R_cw, float).T
        p_FC = np.asarray(self.board_xyz_m, float) + self.R_FW @ (np.asarray(C_w_mm, float) / 1000.0)
        R_FB = R_FC @ self.R_BC.T
        t_FB = p_FC - R_FB @ np.asarray(self.mount_xyz_m, float)
        theta = math.atan2(R_FB[1, 0], R_FB[0, 0])
        tilt = math.acos(max(-1.0, min(1.0, R_FB[2, 2])))
        return np.array([t_FB[0], t_FB[1], theta]), float(t_FB[2]), tilt

    def fix_covariance(self, R_cw, C_w_mm, cov6):
        """Propagate a 6x6 (C mm, w rad; R <- R exp([w]x)) covariance to (x, y, theta)."""
        from host.localizer.refine import so3_exp
        base, _, _ = self.robot_pose(R_cw, C_w_mm)
        J = np.zeros((3, 6))
        for i in range(6):
            e = np.zeros(6)
            h = 1.0 if i < 3 else 1e-5
            e[i] = h
            Rp = np.asarray(R_cw) @ so3_exp(e[3:]) if i >= 3 else np.asarray(R_cw)
            p, _, _ = self.robot_pose(Rp, np.asarray(C_w_mm) + e[:3])
            dlt = p - base
            dlt[2] = wrap(dlt[2])
            J[:, i] = dlt / h
        return J @ np.asarray(cov6, float) @ J.T


def load_rig(path) -> Rig:
    """Rig from a JSON object; unknown or malformed fields raise ValueError naming them."""
    with open(path) as f:
        d = json.load(f)
    if not isinstance(d, dict):
        raise ValueError(f"rig file {path}: expected a JSON object")
    names = {f.name: f for f in fields(Rig)}
    for k, v in d.items():
        if k not in names:
            raise ValueError(f"rig file {path}: unknown field '{k}'")
        if k.endswith("_m"):
            if not (isinstance(v, list) and len(v) == 3 and all(isinstance(x, (int, float)) for x in v)):
                raise ValueError(f"rig file {path}: field '{k}' must be 3 numbers")
            d[k] = tuple(float(x) for x in v)
        elif k == "board_facing_down":
            if not isinstance(v, bool):
                raise ValueError(f"rig file {path}: field '{k}' must be true or false")
        elif not isinstance(v, (int, float)) or isinstance(v, bool):
            raise ValueError(f"rig file {path}: field '{k}' must be a number")
    return Rig(**d)


@dataclass
class FilterParams:
    k_dist: float = 0.03          # m per sqrt(m) travelled
    k_rot: float = 0.05           # rad per sqrt(rad) turned
    k_rot_dist: float = 0.02      # rad per sqrt(m) travelled
    q_theta: float = 4e-5         # rad^2/s heading random walk (gyro-free drift allowance)
    max_consecutive_rejects: int = 8   # then re-initialise from the next fix
    gate: float = 16.27           # chi-square 3 dof, p = 0.999
    fix_sigma_floor: tuple = (0.01, 0.01, math.radians(0.3))   # m, m, rad added to R
    max_fix_age_s: float = 5.0    # older fixes than this (vs odometry) are dropped
    history_s: float = 10.0
    init_sigma: tuple = (0.3, 0.3, math.radians(20.0))


class PoseFilter:
    """EKF over (x, y, theta) in the floor frame."""

    def __init__(self, params: FilterParams | None = None):
        self.p = params or FilterParams()
        self.x: np.ndarray | None = None
        self.P = np.diag(np.square(self.p.init_sigma))
        self.last_odom = None        # (utime, pose)
        self.hist: deque = deque()   # (utime, odom pose)
        self.t_us = 0                # filter time
        self.camera_updates = 0
        self.camera_rejected = 0
        self.stale_fixes = 0
        self.consecutive_rejects = 0
        self.resets = 0
        self.last_camera_us = None
        self.last_d2 = float("nan")

    @property
    def initialised(self):
        return self.x is not None

    def initialise(self, pose, sigma=None, t_us=None):
        self.x = np.array(pose, float)
        self.x[2] = wrap(self.x[2])
        self.P = np.diag(np.square(sigma if sigma is not None else self.p.init_sigma))
        if t_us is not None:
            self.t_us = t_us

    # ------------------------------------------------------------- predict
    def odometry(self, t_us: int, odom_pose) -> None:
        odom = np.array(odom_pose, float)
        if self.last_odom is not None and t_us <= self.last_odom[0]:
            return                   # duplicate or out of order: ignore
        if self.last_odom is not None and self.x is not None:
            d = relative(self.last_odom[1], odom)
            dt = (t_us - self.last_odom[0]) * 1e-6
            self._predict(d, dt)
        self.last_odom = (t_us, odom)
        self.t_us = t_us
        self.hist.append((t_us, odom))
        while self.hist and self.hist[0][0] < t_us - self.p.history_s * 1e6:
            self.hist.popleft()

    def _predict(self, d, dt):
        th = self.x[2]
        c, s = math.cos(th), math.sin(th)
        F = np.array([[1.0, 0.0, -s * d[0] - c * d[1]], [0.0, 1.0, c * d[0] - s * d[1]],
                      [0.0, 0.0, 1.0]])
        G = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        dist = math.hypot(d[0], d[1])
        vd = self.p.k_dist ** 2 * dist + 1e-8
        vth = (self.p.k_rot ** 2 * abs(d[2]) + self.p.k_rot_dist ** 2 * dist
               + self.p.q_theta * max(dt, 0.0))
        Q = np.diag([vd, vd, vth])
        self.x = compose(self.x, d)
        self.P = F @ self.P @ F.T + G @ Q @ G.T

    def _odom_at(self, t_us):
        h = self.hist
        if not h or t_us < h[0][0]:
            return None
        if t_us >= h[-1][0]:
            return h[-1][1]
        i = bisect_left([e[0] for e in h], t_us)
        (t0, o0), (t1, o1) = h[i - 1], h[i]
        f = (t_us - t0) / (t1 - t0)
        d = relative(o0, o1)
        return compose(o0, d * f)

    # ------------------------------------------------------------- correct
    def innovation(self, t_us: int, z, Rz):
        """(z carried to filter time, its covariance, nu, S, d2) or None if stale."""
        z = np.array(z, float)
        Rz = np.array(Rz, float) + np.diag(np.square(self.p.fix_sigma_floor))
        if self.hist:
            o_f = self._odom_at(t_us)
            if o_f is None or (self.t_us - t_us) > self.p.max_fix_age_s * 1e6:
                return None
            d = relative(o_f, self.hist[-1][1])
            c, s = math.cos(z[2]), math.sin(z[2])
            Jz = np.array([[1.0, 0.0, -s * d[0] - c * d[1]], [0.0, 1.0, c * d[0] - s * d[1]],
                           [0.0, 0.0, 1.0]])
            z = compose(z, d)
            Rz = Jz @ Rz @ Jz.T
        if self.x is None:
            return z, Rz, None, None, 0.0
        nu = z - self.x
        nu[2] = wrap(nu[2])
        S = self.P + Rz
        d2 = float(nu @ np.linalg.solve(S, nu))
        return z, Rz, nu, S, d2

    def correct(self, t_us: int, z, Rz, force: bool = False) -> bool:
        """Apply a camera fix; returns True if accepted by the gate."""
        inn = self.innovation(t_us, z, Rz)
        if inn is None:
            self.stale_fixes += 1
            return False
        zc, Rc, nu, S, d2 = inn
        self.last_d2 = d2
        if self.x is None:
            self.x = zc
            self.P = Rc
        else:
            if d2 > self.p.gate and not force:
                self.camera_rejected += 1
                self.consecutive_rejects += 1
                if self.consecutive_rejects <= self.p.max_consecutive_rejects:
                    return False
                # the filter has lost track: start again from this fix
                self.resets += 1
                self.x, self.P = zc, Rc
                self.consecutive_rejects = 0
                self.camera_updates += 1
                self.last_camera_us = t_us
                return True
            K = self.P @ np.linalg.inv(S)
            self.x = self.x + K @ nu
            self.x[2] = wrap(self.x[2])
            IK = np.eye(3) - K
            self.P = IK @ self.P @ IK.T + K @ Rc @ K.T      # Joseph form
        self.consecutive_rejects = 0
        self.camera_updates += 1
        self.last_camera_us = t_us
        return True

    def state_dict(self):
        return {"x": None if self.x is None else self.x.tolist(), "P": self.P.tolist(),
                "camera_updates": self.camera_updates, "camera_rejected": self.camera_rejected}
