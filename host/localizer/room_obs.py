"""From identified pixels to planar measurements in the room: a board fix (the robot's
pose in the room frame from one board of the map) and a sighting (another robot's pose
relative to the observer, from the tag on one of its faces), each with its covariance.

Both robots stand on the floor, so a sighting has 3 degrees of freedom: the target's
(dx, dy, dtheta) in the observer's robot frame.  It is fitted to the tag's 4 corner
pixels by Gauss-Newton from OpenCV's two IPPE_SQUARE solutions (the planar tag's
ambiguity), the lower reprojection cost wins; its covariance is
``sigma_px^2 (J^T J)^-1`` at the solution.  A board fix goes through the all-root P3P
solver of :mod:`host.localizer.solver` and the board's rig of the map.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from host.localizer.fusion import Rig, wrap
from host.localizer.intrinsics import Intrinsics
from host.localizer.landmark_map import LandmarkMap
from host.localizer.solver import solve

__all__ = ["BoardFix", "Sighting", "board_fix", "sighting_from_corners", "camera_in_robot",
           "predict_tag_pixels"]


@dataclass
class BoardFix:
    ok: bool
    board_id: int
    pose: np.ndarray | None = None        # robot (x, y, theta) in the room frame
    cov: np.ndarray | None = None         # 3x3 (m, m, rad)
    height_err_m: float = float("nan")
    tilt_rad: float = float("nan")
    reprojection_px: float = float("nan")
    n_landmarks: int = 0
    error: str = ""


@dataclass
class Sighting:
    ok: bool
    target_id: int
    tag_id: int
    side: int
    rel: np.ndarray | None = None         # target pose in the observer's robot frame
    cov: np.ndarray | None = None
    reprojection_px: float = float("nan")
    error: str = ""


def camera_in_robot(rig: Rig):
    """(R_BC camera axes as columns in the robot frame, camera centre [3] m)."""
    return rig.R_BC, np.asarray(rig.mount_xyz_m, float)


def board_fix(lmap: LandmarkMap, board_id: int, intr: Intrinsics, camera: Rig, ids, pixels,
              sigma_px: float = 0.5, prior_pose=None, floor_sigma=(0.01, 0.01, math.radians(0.3))):
    """Robot pose in the room from landmarks ``ids`` (board marker ids) of board ``board_id``
    seen at distorted ``pixels``.  ``prior_pose`` (room frame) chooses among P3P roots when
    only 3 landmarks are given."""
    if int(board_id) not in lmap.boards:
        return BoardFix(False, int(board_id), error=f"board id {board_id} is not in the map")
    rig = lmap.rig(board_id, camera)
    prior = None
    if prior_pose is not None:
        R, C = rig.camera_pose(prior_pose)
        prior = {"position": C, "rotation": R}
    sol = solve(intr, lmap.board.world(ids), pixels, prior=prior, sigma_px=sigma_px)
    if not sol.ok:
        return BoardFix(False, int(board_id), error=sol.error or "solver failed")
    z, herr, tilt = rig.robot_pose(sol.rotation, sol.position)
    cov = sol.covariance
    if cov is None or not np.all(np.isfinite(cov)):
        return BoardFix(False, int(board_id), error="solver gave no covariance")
    R3 = rig.fix_covariance(sol.rotation, sol.position, cov) + np.diag(np.square(floor_sigma))
    return BoardFix(True, int(board_id), z, R3, herr, tilt, float(sol.reprojection_px), len(ids))


def _tag_pixels(intr, camera: Rig, corners_target, rel):
    R_BC, t_BC = camera_in_robot(camera)
    c, s = math.cos(rel[2]), math.sin(rel[2])
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    P_obs = corners_target @ Rz.T + np.array([rel[0], rel[1], 0.0])
    P_cam = (P_obs - t_BC) @ R_BC            # = R_BC^T (P - t)
    if np.any(P_cam[:, 2] <= 1e-6):
        return None
    return intr.project(P_cam)


def predict_tag_pixels(lmap: LandmarkMap, intr, camera: Rig, side: int, rel):
    """Distorted pixels [4, 2] of the target's tag on ``side`` at relative pose ``rel``
    (None if behind the camera)."""
    return _tag_pixels(intr, camera, lmap.robots.tag_corners_robot(side), np.asarray(rel, float))


def _gauss_newton(intr, camera, corners_t, px, rel, iters=12):
    rel = np.array(rel, float)
    for _ in range(iters):
        p0 = _tag_pixels(intr, camera, corners_t, rel)
        if p0 is None:
            return None
        r = (px - p0).ravel()
        J = np.empty((8, 3))
        for i, h in enumerate((1e-5, 1e-5, 1e-6)):
            d = np.zeros(3)
            d[i] = h
            p1 = _tag_pixels(intr, camera, corners_t, rel + d)
            if p1 is None:
                return None
            J[:, i] = (p1 - p0).ravel() / h
        H = J.T @ J
        try:
            step = np.linalg.solve(H, J.T @ r)
        except np.linalg.LinAlgError:
            return None
        rel = rel + step
        rel[2] = wrap(rel[2])
        if np.abs(step[:2]).max() < 1e-7 and abs(step[2]) < 1e-8:
            break
    p0 = _tag_pixels(intr, camera, corners_t, rel)
    if p0 is None:
        return None
    return rel, float(np.sqrt(np.mean(np.sum((px - p0) ** 2, axis=1)))), H


def _ippe_starts(lmap, intr, camera, side, px):
    """Planar starts (dx, dy, dth) from OpenCV's IPPE_SQUARE solutions."""
    h = lmap.robots.tag_mm / 2000.0
    obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], np.float64)
    K, dist = intr.opencv()
    n, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, px.astype(np.float64), K, dist,
                                             flags=cv2.SOLVEPNP_IPPE_SQUARE)
    R_BC, t_BC = camera_in_robot(camera)
    centre, normal, _ = lmap.robots.face_frame(side)
    starts = []
    for rv, tv in zip(rvecs[:n], tvecs[:n]):
        R_ct, _ = cv2.Rodrigues(rv)
        t_obs = R_BC @ tv.ravel() + t_BC                   # tag centre, observer frame
        n_obs = R_BC @ (R_ct @ np.array([0.0, 0.0, 1.0]))  # tag +z (out of the face)
        yaw_face = math.atan2(n_obs[1], n_obs[0])
        dth = wrap(yaw_face - math.atan2(normal[1], normal[0]))
        c, s = math.cos(dth), math.sin(dth)
        off = np.array([c * centre[0] - s * centre[1], s * centre[0] + c * centre[1]])
        starts.append(np.array([t_obs[0] - off[0], t_obs[1] - off[1], dth]))
    return starts


def sighting_from_corners(lmap: LandmarkMap, intr: Intrinsics, camera: Rig, tag_id: int,
                          corners_px, sigma_px: float = 0.5, max_rms_px: float = 3.0) -> Sighting:
    """Relative pose of the robot carrying ``tag_id`` from its 4 corner pixels (ArUco order)."""
    owner = lmap.robots.owner(tag_id)
    if owner is None:
        return Sighting(False, -1, int(tag_id), -1, error=f"tag {tag_id} is not a robot tag")
    rid, side = owner
    px = np.asarray(corners_px, float).reshape(4, 2)
    if not np.all(np.isfinite(px)):
        return Sighting(False, rid, int(tag_id), side, error="corner pixels not finite")
    corners_t = lmap.robots.tag_corners_robot(side)
    best = None
    for start in _ippe_starts(lmap, intr, camera, side, px):
        res = _gauss_newton(intr, camera, corners_t, px, start)
        if res is not None and (best is None or res[1] < best[1]):
            best = res
    if best is None:
        return Sighting(False, rid, int(tag_id), side, error="no planar fit")
    rel, rms, H = best
    if rms > max_rms_px:
        return Sighting(False, rid, int(tag_id), side, rel, None, rms,
                        error=f"reprojection {rms:.2f} px > {max_rms_px} px: not a floor robot")
    try:
        cov = sigma_px ** 2 * np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return Sighting(False, rid, int(tag_id), side, rel, None, rms, error="singular fit")
    return Sighting(True, rid, int(tag_id), side, rel, cov, rms)
