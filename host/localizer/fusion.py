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

import math
from bisect import bisect_left
from collections import deque
from dataclasses import dataclass

import numpy as np

from mrobot_common.camera_rig import Rig, compose, load_rig, relative, wrap

__all__ = ["Rig", "FilterParams", "PoseFilter", "compose", "relative", "wrap", "load_rig"]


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
