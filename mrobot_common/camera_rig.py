"""The camera rig: where the landmark board hangs in the room and where the camera sits on
the robot, and the planar-pose algebra both need (dissertation Ch. 3 and 6.1).

Frames: the floor frame F (x, y on the floor, z up; the robot pose (x, y, theta) lives
here); the board (world) frame W of ``host.localizer.board``, in mm, the board plane
Z = 0 with +Z towards the camera. :class:`Rig` places the board in F (ceiling-mounted by
default: W's origin at ``board_xyz_m``, W's +Z pointing down) and the camera on the robot
(position ``mount_xyz_m`` in the robot frame, optical axis at ``mount_yaw_deg`` from the
robot's forward axis and ``mount_elevation_deg`` above the horizon, no roll).

A rig file is a JSON object of these fields (:func:`load_rig`). The localiser fuses
camera fixes through it and ``onboard.calibrate --reference camera`` reads it, so it lives
in ``mrobot_common``.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["Rig", "compose", "relative", "wrap", "load_rig"]


def _axis_rotation(axis: int, angle: float) -> np.ndarray:
    """exp([angle * e_axis]x): a rotation about one coordinate axis."""
    c, s = math.cos(angle), math.sin(angle)
    j, k = (axis + 1) % 3, (axis + 2) % 3
    R = np.eye(3)
    R[j, j], R[j, k], R[k, j], R[k, k] = c, -s, s, c
    return R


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
        base, _, _ = self.robot_pose(R_cw, C_w_mm)
        J = np.zeros((3, 6))
        for i in range(6):
            e = np.zeros(6)
            h = 1.0 if i < 3 else 1e-5
            e[i] = h
            Rp = np.asarray(R_cw) @ _axis_rotation(i - 3, h) if i >= 3 else np.asarray(R_cw)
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
