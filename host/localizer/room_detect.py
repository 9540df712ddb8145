"""One camera frame -> board fixes and robot sightings in the room (landmark map).

1. ``cv2.aruco`` finds the tags (the map's dictionary).  A tag id that is a board of the
   map names the board; a robot tag (``robots.robot_tag_base`` and up) names a robot
   and its side; any other id is reported in ``rejected``.
2. Per board: the tag's pose (``SOLVEPNP_IPPE_SQUARE`` on its 4 corners, in the board
   frame) predicts where the board's paper and markers are in the image.  The markers are
   detected (:func:`host.localizer.detect.detect_markers`) inside the predicted paper
   only, so two boards in one frame never mix, and identified with the predicted marker
   pixels as prior (:func:`host.localizer.identify.identify`); the labelled markers give
   the board fix (:func:`host.localizer.room_obs.board_fix`, all-root P3P).
3. Per robot tag: the sighting from its 4 corners
   (:func:`host.localizer.room_obs.sighting_from_corners`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import cv2
import numpy as np

from host.localizer.detect import detect_markers
from host.localizer.fusion import Rig
from host.localizer.identify import identify
from host.localizer.intrinsics import Intrinsics
from host.localizer.landmark_map import LandmarkMap
from host.localizer.room_obs import board_fix, sighting_from_corners

__all__ = ["FrameObservations", "detect_tags", "observe_frame"]


@dataclass
class FrameObservations:
    fixes: list = field(default_factory=list)        # BoardFix
    sightings: list = field(default_factory=list)    # Sighting
    rejected: list = field(default_factory=list)     # (tag id, reason)


@lru_cache(maxsize=8)
def _detector(dict_name: str):
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dict_name))
    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(d, p)


def detect_tags(gray: np.ndarray, dict_name: str):
    """[(tag id, corners [4, 2] distorted px in ArUco order)]."""
    corners, ids, _ = _detector(dict_name).detectMarkers(gray)
    if ids is None:
        return []
    return [(int(i), np.asarray(c, float).reshape(4, 2)) for i, c in zip(ids.ravel(), corners)]


def _board_from_tag(gray, lmap, intr, camera, bid, corners, sigma_px):
    K, dist = intr.opencv()
    obj = lmap.tag_corners_board()
    ok, rvec, tvec = cv2.solvePnP(obj, corners, K, dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        return None, "tag pose failed"
    R, _ = cv2.Rodrigues(rvec)
    half = lmap.paper_half_mm()
    paper = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]])
    cam = paper @ R.T + tvec.ravel()
    if np.any(cam[:, 2] <= 0):
        return None, "board paper behind the camera"
    poly = intr.project(cam)
    mask = np.zeros(gray.shape, np.uint8)
    cv2.fillConvexPoly(mask, np.round(poly).astype(np.int32), 255)
    mask = cv2.dilate(mask, np.ones((9, 9), np.uint8))
    masked = np.where(mask > 0, gray, np.uint8(225)).astype(np.uint8)
    ids = lmap.board.marker_ids()
    pred = intr.project(lmap.board.world(ids) @ R.T + tvec.ravel())
    prior_px = {i: p for i, p in zip(ids, pred) if np.all(np.isfinite(p))}
    det = detect_markers(masked)
    ident = identify(det.centres, intr, masked, lmap.board, prior_px=prior_px)
    if not ident.ok or not ident.labellings:
        return None, f"identification: {ident.error}"
    lab = ident.labellings[0]
    return board_fix(lmap, bid, intr, camera, lab.ids, det.centres[lab.index], sigma_px), ""


def observe_frame(gray: np.ndarray, lmap: LandmarkMap, intr: Intrinsics, camera: Rig,
                  sigma_px: float = 0.5) -> FrameObservations:
    out = FrameObservations()
    for tid, corners in detect_tags(gray, lmap.aruco_dict):
        if tid in lmap.boards:
            fix, why = _board_from_tag(gray, lmap, intr, camera, tid, corners, sigma_px)
            if fix is None:
                out.rejected.append((tid, why))
            elif not fix.ok:
                out.rejected.append((tid, fix.error))
            else:
                out.fixes.append(fix)
        elif lmap.robots.owner(tid) is not None:
            s = sighting_from_corners(lmap, intr, camera, tid, corners, sigma_px)
            (out.sightings.append(s) if s.ok else out.rejected.append((tid, s.error)))
        else:
            out.rejected.append((tid, "tag id neither a board of the map nor a robot tag"))
    return out
