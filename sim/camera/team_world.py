"""A simulated room with a landmark map and a team of robots, for the team localisation.

Ground truth: robots drive random waypoints on the floor (unicycle, 10 Hz steps); their
odometry has a per-robot scale error and heading drift plus random noise.  Each robot
has one forward-looking camera (:class:`host.localizer.fusion.Rig` with elevation 0).

Detections are *synthesised* here (the rendered path is :mod:`sim.camera.room_render`):
which board markers and robot tags a camera sees is decided geometrically -- inside the
image, within range and viewing angle, and not hidden behind another robot's body box
(a 3-D segment / box test per marker or tag corner) -- and their pixels are the
projections through the Bouguet camera model with Gaussian pixel noise (``sigma_px``,
the thesis's Sec. 3.2 figure).  Those pixels then go through the same code as real
detections: :func:`host.localizer.room_obs.board_fix` (the all-root P3P solver) and
:func:`host.localizer.room_obs.sighting_from_corners`.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from host.localizer.fusion import Rig, compose, relative, wrap
from host.localizer.intrinsics import THESIS_INTRINSICS, Intrinsics
from host.localizer.landmark_map import LandmarkMap, map_from_dict
from host.localizer.room_obs import board_fix, sighting_from_corners

__all__ = ["FORWARD_INTRINSICS", "FORWARD_RIG", "room_map", "World", "WorldParams"]

# The thesis camera model (its distortion, 640 x 480) with a wider lens (fc 800 px,
# 44 deg horizontal field of view) so that robots see each other.
FORWARD_INTRINSICS = dataclasses.replace(THESIS_INTRINSICS, fc=(800.0, 800.0),
                                         cc=(320.0, 240.0), id="forward800")
FORWARD_RIG = Rig(mount_xyz_m=(0.15, 0.0, 0.7), mount_yaw_deg=0.0, mount_elevation_deg=0.0)


def room_map(size_m=(12.0, 10.0), height_m=0.55) -> LandmarkMap:
    """Four wall boards, one in the middle of each wall, facing into the room."""
    w, h = size_m
    return map_from_dict({"board": [
        {"id": 1, "xyz_m": [w, h / 2, height_m], "facing": "wall", "yaw_deg": 180.0},
        {"id": 2, "xyz_m": [w / 2, h, height_m], "facing": "wall", "yaw_deg": -90.0},
        {"id": 3, "xyz_m": [0.0, h / 2, height_m], "facing": "wall", "yaw_deg": 0.0},
        {"id": 4, "xyz_m": [w / 2, 0.0, height_m], "facing": "wall", "yaw_deg": 90.0}]})


@dataclass
class WorldParams:
    n_robots: int = 10
    size_m: tuple = (12.0, 10.0)
    wall_clearance_m: float = 1.0
    speed_mps: tuple = (0.15, 0.3)
    dt_s: float = 0.1
    scale_err: float = 0.03          # per-robot odometry scale error, uniform +-
    heading_drift: float = 0.003     # per-robot heading drift rad/s, uniform +-
    odo_noise: tuple = (0.005, 0.002)   # m per sqrt(m), rad per sqrt(step)
    sigma_px: float = 0.5
    board_range_m: tuple = (1.0, 4.0)
    board_max_angle_deg: float = 50.0
    min_markers: int = 8
    robot_range_m: tuple = (0.8, 6.0)
    tag_max_angle_deg: float = 65.0
    max_board_fraction: float = 0.3  # at most this share of the robots sees a board at a time
    p_wrong_robot_id: float = 0.02   # a sighting reported with another robot's tag id
    p_wrong_board_id: float = 0.02   # a board fix solved with another board's placement
    blind: tuple = ()                # robots whose board detections are switched off
    seed: int = 1


@dataclass
class Robot:
    rid: int
    truth: np.ndarray
    odom: np.ndarray
    speed: float
    goal: np.ndarray
    scale: float
    drift: float


@dataclass
class Observations:
    fixes: list = field(default_factory=list)        # (rid, BoardFix, true board id)
    sightings: list = field(default_factory=list)    # (observer, Sighting, true target)
    board_seers_before_cap: int = 0


class World:
    def __init__(self, p: WorldParams | None = None, lmap: LandmarkMap | None = None,
                 intr: Intrinsics = FORWARD_INTRINSICS, camera: Rig = FORWARD_RIG):
        self.p = p or WorldParams()
        self.map = lmap or room_map(self.p.size_m)
        self.intr, self.camera = intr, camera
        self.rng = np.random.default_rng(self.p.seed)
        self.t = 0.0
        ids = self.map.board.marker_ids()
        self.marker_ids = np.array(ids)
        self.marker_room = {b: pl.to_room(self.map.board.world(ids)) for b, pl in self.map.boards.items()}
        self.robots = [self._new_robot(i + 1) for i in range(self.p.n_robots)]
        # the distortion polynomial folds rays far outside the field of view back into the
        # image: only rays inside the undistorted image corners are visible
        w, h = self.intr.width - 1, self.intr.height - 1
        xn = self.intr.undistort_normalized(self.intr.pixels_to_normalized(
            np.array([[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]])), iterations=30)
        self.r_max = float(np.hypot(xn[:, 0], xn[:, 1]).max())

    def _rand_point(self):
        c = self.p.wall_clearance_m
        return np.array([self.rng.uniform(c, self.p.size_m[0] - c), self.rng.uniform(c, self.p.size_m[1] - c)])

    def _new_robot(self, rid):
        xy = self._rand_point()
        pose = np.array([xy[0], xy[1], self.rng.uniform(-math.pi, math.pi)])
        return Robot(rid, pose, np.zeros(3), self.rng.uniform(*self.p.speed_mps), self._rand_point(),
                     1.0 + self.rng.uniform(-self.p.scale_err, self.p.scale_err),
                     self.rng.uniform(-self.p.heading_drift, self.p.heading_drift))

    # ------------------------------------------------------------ motion
    def step(self):
        dt = self.p.dt_s
        for r in self.robots:
            to = r.goal - r.truth[:2]
            if np.hypot(*to) < 0.3:
                r.goal = self._rand_point()
                r.speed = self.rng.uniform(*self.p.speed_mps)
                to = r.goal - r.truth[:2]
            err = wrap(math.atan2(to[1], to[0]) - r.truth[2])
            w = max(-0.6, min(0.6, 1.5 * err))
            v = r.speed * max(0.0, math.cos(err))
            d = np.array([v * dt * math.cos(w * dt / 2), v * dt * math.sin(w * dt / 2), w * dt])
            r.truth = compose(r.truth, d)
            dist = math.hypot(d[0], d[1])
            n_d, n_r = self.p.odo_noise
            dm = d.copy()
            dm[:2] = d[:2] * r.scale + self.rng.normal(0.0, n_d * math.sqrt(dist) + 1e-12, 2)
            dm[2] += r.drift * dt + self.rng.normal(0.0, n_r * math.sqrt(dt))
            r.odom = compose(r.odom, dm)
        self.t += dt

    # ------------------------------------------------------------ geometry
    def _cam(self, pose):
        """(R world->camera, camera centre [3]) in the room frame."""
        c, s = math.cos(pose[2]), math.sin(pose[2])
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        R_FC = Rz @ self.camera.R_BC
        C = np.array([pose[0], pose[1], 0.0]) + Rz @ np.asarray(self.camera.mount_xyz_m, float)
        return R_FC.T, C

    def _project(self, pose, pts):
        R, C = self._cam(pose)
        pc = (pts - C) @ R.T
        px = np.full((len(pts), 2), np.nan)
        front = pc[:, 2] > 0.05
        front[front] = np.hypot(pc[front, 0], pc[front, 1]) / pc[front, 2] <= self.r_max
        if front.any():
            px[front] = self.intr.project(pc[front])
        inside = (front & (px[:, 0] >= 2) & (px[:, 0] <= self.intr.width - 3)
                  & (px[:, 1] >= 2) & (px[:, 1] <= self.intr.height - 3))
        return px, inside

    def _occluded(self, C, pts, skip):
        """Mask [n]: the segment camera C -> point crosses another robot's body box."""
        L, W, H = self.map.robots.body_m
        half = np.array([L / 2, W / 2])
        occ = np.zeros(len(pts), bool)
        for r in self.robots:
            if r.rid in skip:
                continue
            c, s = math.cos(r.truth[2]), math.sin(r.truth[2])
            Rt = np.array([[c, s], [-s, c]])
            a = Rt @ (C[:2] - r.truth[:2])
            b = (pts[:, :2] - r.truth[:2]) @ Rt.T
            occ |= _segment_hits_box(a, C[2], b, pts[:, 2], half, H)
        return occ

    # ------------------------------------------------------------ observations
    def observe(self) -> Observations:
        out = Observations()
        seers = []
        for r in self.robots:
            if r.rid in self.p.blind:
                continue
            for bid, pts in self.marker_room.items():
                vis = self._visible_markers(r, bid, pts)
                if vis is not None:
                    seers.append((np.hypot(*(self.map.boards[bid].xyz_m[:2] - r.truth[:2])), r, bid, vis))
        out.board_seers_before_cap = len({s[1].rid for s in seers})
        cap = int(math.floor(self.p.max_board_fraction * len(self.robots) + 1e-9))
        used = set()
        for _, r, bid, (px, ids) in sorted(seers, key=lambda s: s[0]):
            if r.rid in used or len(used) >= cap:
                continue
            used.add(r.rid)
            claimed = bid
            if self.rng.random() < self.p.p_wrong_board_id:
                claimed = int(self.rng.choice([b for b in self.map.boards if b != bid]))
            noisy = px + self.rng.normal(0, self.p.sigma_px, px.shape)
            out.fixes.append((r.rid, board_fix(self.map, claimed, self.intr, self.camera, ids, noisy,
                                               self.p.sigma_px), bid))
        for r in self.robots:
            for t in self.robots:
                if t is not r:
                    s = self._sight(r, t)
                    if s is not None:
                        out.sightings.append((r.rid, s, t.rid))
        return out

    def _visible_markers(self, r, bid, pts):
        pl = self.map.boards[bid]
        R, C = self._cam(r.truth)
        to_board = np.asarray(pl.xyz_m) - C
        rng_ = np.linalg.norm(to_board)
        if not self.p.board_range_m[0] <= rng_ <= self.p.board_range_m[1]:
            return None
        normal = pl.R_FW[:, 2]
        if math.degrees(math.acos(np.clip(-to_board @ normal / rng_, -1, 1))) > self.p.board_max_angle_deg:
            return None
        tag = pl.to_room(self.map.tag_corners_board())
        _, tag_in = self._project(r.truth, tag)
        if not tag_in.all() or self._occluded(C, tag, {r.rid}).any():
            return None                      # the board's id tag must be seen
        px, inside = self._project(r.truth, pts)
        ok = inside & ~self._occluded(C, pts, {r.rid})
        if ok.sum() < self.p.min_markers:
            return None
        return px[ok], self.marker_ids[ok]

    def _sight(self, r, t):
        R, C = self._cam(r.truth)
        rel = relative(r.truth, t.truth)
        dist = math.hypot(rel[0], rel[1])
        if not self.p.robot_range_m[0] <= dist <= self.p.robot_range_m[1]:
            return None
        side = int(round(wrap(math.atan2(-rel[1], -rel[0]) - rel[2]) / (math.pi / 2))) % 4
        _, n, _ = self.map.robots.face_frame(side)
        n_obs = np.array([math.cos(rel[2] + side * math.pi / 2), math.sin(rel[2] + side * math.pi / 2)])
        if math.degrees(math.acos(np.clip(-(n_obs @ rel[:2]) / dist, -1, 1))) > self.p.tag_max_angle_deg:
            return None
        c, s = math.cos(t.truth[2]), math.sin(t.truth[2])
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        corners = np.array([t.truth[0], t.truth[1], 0.0]) + self.map.robots.tag_corners_robot(side) @ Rz.T
        px, inside = self._project(r.truth, corners)
        if not inside.all() or self._occluded(C, corners, {r.rid, t.rid}).any():
            return None
        claimed = t.rid
        if self.rng.random() < self.p.p_wrong_robot_id:
            claimed = int(self.rng.choice([q.rid for q in self.robots if q.rid not in (r.rid, t.rid)]))
        noisy = px + self.rng.normal(0, self.p.sigma_px, px.shape)
        return sighting_from_corners(self.map, self.intr, self.camera,
                                     self.map.robots.tag_id(claimed, side), noisy, self.p.sigma_px)


def _segment_hits_box(a_xy, a_z, b_xy, b_z, half, height):
    """Segments from one point a to points b [n] against the box |x|,|y| <= half, 0..height
    (slab test); True where they cross it."""
    n = len(b_xy)
    t0, t1 = np.zeros(n), np.ones(n)
    A = np.array([a_xy[0], a_xy[1], a_z])
    B = np.column_stack([b_xy, b_z])
    lo = np.array([-half[0], -half[1], 0.0])
    hi = np.array([half[0], half[1], height])
    D = B - A
    for k in range(3):
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = (lo[k] - A[k]) / D[:, k]
            tb = (hi[k] - A[k]) / D[:, k]
        par = np.abs(D[:, k]) < 1e-12
        inside_slab = (A[k] >= lo[k]) & (A[k] <= hi[k])
        tmin = np.where(par, np.where(inside_slab, -np.inf, np.inf), np.minimum(ta, tb))
        tmax = np.where(par, np.where(inside_slab, np.inf, -np.inf), np.maximum(ta, tb))
        t0, t1 = np.maximum(t0, tmin), np.minimum(t1, tmax)
    return t0 <= t1
