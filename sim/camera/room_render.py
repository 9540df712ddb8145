"""Render a room's landmark map and the other robots from one robot's camera.

Every pixel's ray (through the Bouguet distortion, :func:`sim.camera.render.ray_map`) is
intersected in the room frame with every board plane (paper square) and every other
robot's body box; a depth buffer keeps the nearest surface, so robots hide the boards
and each other.  A board's pixels come from :func:`sim.camera.render.render` of that
board alone (anti-aliased discs and checkerboard) with its ArUco id tag (OpenCV's
``cv2.aruco.generateImageMarker``) drawn on its paper; a robot is a grey box with its
tag on each face, on a white panel (the tag's quiet zone).  Tags are sampled nearest-
neighbour; ``blur_sigma`` smooths them like a lens.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from host.localizer.fusion import Rig
from host.localizer.intrinsics import Intrinsics
from host.localizer.landmark_map import LandmarkMap
from sim.camera.render import Pose, board_target, ray_map, render

__all__ = ["render_room", "camera_in_room"]

BACKGROUND = 110.0
BODY = 60.0
WHITE = 225.0
BLACK = 25.0


def camera_in_room(camera: Rig, pose):
    """(R_FC camera axes as columns in the room frame, centre [3] m) of a robot's camera."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return Rz @ camera.R_BC, np.array([pose[0], pose[1], 0.0]) + Rz @ np.asarray(camera.mount_xyz_m, float)


def _tag_bits(lmap: LandmarkMap, tag_id: int) -> np.ndarray:
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, lmap.aruco_dict))
    n = d.markerSize + 2
    return cv2.aruco.generateImageMarker(d, int(tag_id), n) > 127      # True = white cell


def _sample_tag(bits, u, v):
    """Tag cells at (u, v) in [0, 1) (u right, v down); True where white."""
    n = bits.shape[0]
    i = np.clip((v * n).astype(int), 0, n - 1)
    j = np.clip((u * n).astype(int), 0, n - 1)
    return bits[i, j]


def render_room(lmap: LandmarkMap, intr: Intrinsics, camera: Rig, pose, others=None, *,
                blur_sigma: float = 0.7, noise_sigma: float = 0.0, rng=None) -> np.ndarray:
    """uint8 grey image of the room from the camera of a robot at ``pose``; ``others`` is
    {robot id: (x, y, theta)} of the robots that can be seen (and occlude)."""
    w, h = intr.width, intr.height
    xn, yn = ray_map(intr, w, h)
    R_FC, C = camera_in_room(camera, pose)
    D = np.stack([xn, yn, np.ones_like(xn)], axis=-1) @ R_FC.T       # ray directions, room
    img = np.full((h, w), BACKGROUND)
    zbuf = np.full((h, w), np.inf)
    for bid, pl in lmap.boards.items():
        _draw_board(img, zbuf, lmap, intr, pl, R_FC, C, D)
    for rid, op in (others or {}).items():
        _draw_robot(img, zbuf, lmap, rid, np.asarray(op, float), C, D)
    if blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
    if noise_sigma > 0:
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        img = img + gen.normal(0.0, noise_sigma, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _draw_board(img, zbuf, lmap, intr, pl, R_FC, C, D):
    Cw = pl.to_board(C[None])[0]                     # camera centre, board frame mm
    Dw = D @ pl.R_FW                                 # ray directions in board axes
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -(Cw[2] / 1000.0) / Dw[..., 2]           # metres of ray (per unit direction)
    a = Cw[0] + 1000.0 * t * Dw[..., 0]
    b = Cw[1] + 1000.0 * t * Dw[..., 1]
    half = lmap.paper_half_mm()
    hit = np.isfinite(t) & (t > 0) & (np.abs(a) <= half) & (np.abs(b) <= half) & (t < zbuf)
    if not hit.any():
        return
    R_wc = (pl.R_FW.T @ R_FC).T                      # board -> camera
    target = board_target(lmap.board, margin_mm=lmap.margin_mm)
    board_img = render(target, intr, Pose(R=R_wc, C=Cw)).astype(float)
    img[hit] = board_img[hit]
    zbuf[hit] = t[hit]
    cx, cy = lmap.tag_xy_mm
    s = lmap.tag_mm
    u = (a - (cx - s / 2)) / s
    v = ((cy + s / 2) - b) / s
    on = hit & (u >= 0) & (u < 1) & (v >= 0) & (v < 1)
    if on.any():
        white = _sample_tag(_tag_bits(lmap, pl.id), u[on], v[on])
        img[on] = np.where(white, WHITE, BLACK)


def _draw_robot(img, zbuf, lmap, rid, op, C, D):
    L, W, H = lmap.robots.body_m
    c, s = math.cos(op[2]), math.sin(op[2])
    Rt = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])      # room -> robot
    A = Rt @ (C - np.array([op[0], op[1], 0.0]))
    Dl = D @ Rt.T
    lo, hi = np.array([-L / 2, -W / 2, 0.0]), np.array([L / 2, W / 2, H])
    t0 = np.zeros(D.shape[:2])
    t1 = np.full(D.shape[:2], np.inf)
    face = np.full(D.shape[:2], -1)
    for k in range(3):
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (lo[k] - A[k]) / Dl[..., k]
            tb = (hi[k] - A[k]) / Dl[..., k]
        tmin, tmax = np.minimum(ta, tb), np.maximum(ta, tb)
        par = ~np.isfinite(tmin)
        inside = lo[k] <= A[k] <= hi[k]
        tmin = np.where(par, -np.inf if inside else np.inf, tmin)
        tmax = np.where(par, np.inf if inside else -np.inf, tmax)
        # which face is entered: the slab whose entry is the latest
        kface = np.where(ta < tb, k * 2, k * 2 + 1)           # 0 -x, 1 +x, 2 -y, 3 +y, 4 z0, 5 top
        better = tmin > t0
        face = np.where(better, kface, face)
        t0, t1 = np.maximum(t0, tmin), np.minimum(t1, tmax)
    hit = (t0 <= t1) & (t0 > 0) & (t0 < zbuf)
    if not hit.any():
        return
    P = A + np.where(hit, t0, 0.0)[..., None] * Dl             # hit point, robot frame
    shade = np.choose(np.clip(face, 0, 5), [0.8, 1.0, 0.9, 0.9, 0.5, 1.2]) * BODY
    img[hit] = shade[hit]
    zbuf[hit] = t0[hit]
    # tags: side 0 front (+x, face 1), 1 left (+y, 3), 2 back (-x, 0), 3 right (-y, 2)
    for side, fcode in ((0, 1), (1, 3), (2, 0), (3, 2)):
        m = hit & (face == fcode)
        if not m.any():
            continue
        centre, _, xaxis = lmap.robots.face_frame(side)
        rel = P[m] - centre
        x = rel @ xaxis
        z = rel[:, 2]
        size = lmap.robots.tag_mm / 1000.0
        panel = (np.abs(x) <= 0.75 * size) & (np.abs(z) <= 0.75 * size)
        u = x / size + 0.5
        v = 0.5 - z / size
        in_tag = (u >= 0) & (u < 1) & (v >= 0) & (v < 1)
        vals = np.where(panel, WHITE, img[m])
        bits = _tag_bits(lmap, lmap.robots.tag_id(rid, side))
        vals = np.where(in_tag, np.where(_sample_tag(bits, u, v), WHITE, BLACK), vals)
        img[m] = vals


def _pose3(text, name):
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise ValueError(f"{name}: expected X,Y,THETA (3 finite numbers), got {text!r}")
    return np.array(v)


def main(argv=None) -> int:
    """``python -m sim.camera.room_render --map room.toml --pose X,Y,TH [--robot ID:X,Y,TH]
    --out f.png``: one frame of the room from a robot's forward camera (exit 2: bad input)."""
    import argparse
    import sys
    from host.localizer.landmark_map import MapError, load_map
    from sim.camera.team_world import FORWARD_INTRINSICS, FORWARD_RIG
    ap = argparse.ArgumentParser(prog="python -m sim.camera.room_render", description=main.__doc__)
    ap.add_argument("--map", required=True, help="landmark map (TOML or JSON)")
    ap.add_argument("--pose", required=True, help="X,Y,THETA of the camera's robot [m, m, rad]")
    ap.add_argument("--robot", action="append", default=[], help="ID:X,Y,THETA of another robot")
    ap.add_argument("--noise", type=float, default=2.0, help="grey-level noise sigma")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    try:
        lmap = load_map(a.map)
        pose = _pose3(a.pose, "--pose")
        others = {}
        for spec in a.robot:
            rid, _, xyz = spec.partition(":")
            if not rid.isdigit():
                raise ValueError(f"--robot: expected ID:X,Y,THETA, got {spec!r}")
            others[int(rid)] = _pose3(xyz, "--robot")
        if not (math.isfinite(a.noise) and a.noise >= 0):
            raise ValueError("--noise: must be a finite number >= 0")
    except (MapError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    img = render_room(lmap, FORWARD_INTRINSICS, FORWARD_RIG, pose, others, noise_sigma=a.noise, rng=0)
    if not cv2.imwrite(a.out, img):
        print(f"error: cannot write {a.out}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
