"""What the RMMT cart's camera sees in a simulated data centre: the layout's floor tiles
(perforated ones lighter, with their holes), racks as boxes with the front (inlet) face
dark blue with lit rows, walls, CRAC units and columns, and the localisation landmark
board on the ceiling (the rig's ``board_xyz_m``), rendered from the cart's pose.

A painter's renderer: every face is a convex polygon in the floor frame (metres), moved
into the camera frame, clipped at a near plane, projected through a wide pinhole (90 deg across, no
distortion: the picture is for people, not for calibration),
and filled far to near with OpenCV, shaded by the angle to a fixed light and faded with
distance.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


BOX = {"rack": 2.0, "wall": 2.6, "crac": 1.9, "column": 2.6}
COLOUR = {"floor": (200, 204, 208), "perf": (226, 214, 190), "grout": (150, 154, 158),
          "rack": (96, 96, 96), "front": (120, 60, 20), "wall": (170, 175, 180),
          "crac": (70, 90, 120), "column": (60, 60, 60), "board": (235, 235, 235),
          "marker": (20, 20, 20), "sky": (58, 52, 48)}        # BGR
KIND = {".": "floor", "@": "floor", ":": "perf", "C": "crac", "X": "column", "#": "wall",
        "^": "rack", "v": "rack", ">": "rack", "<": "rack"}
FACE = {"^": (0, 1), "v": (0, -1), ">": (1, 0), "<": (-1, 0)}
FLOOR = ("grout", "floor", "perf")
NEAR_M = 0.05
FAR_M = 12.0


@dataclass
class CartCamera:
    """The cart's camera: ``height_m`` above the floor at the cart's centre, looking
    along the cart's heading (``yaw_deg`` to the left of it), ``pitch_deg`` below the
    horizon."""
    height_m: float = 1.5
    pitch_deg: float = 20.0
    yaw_deg: float = 0.0
    forward_m: float = 0.3          # ahead of the cart's centre


def _faces(lay, board_xyz=None, board_radius_m=0.4):
    """(polygon Nx3 in metres, BGR, kind) for every visible face of the layout."""
    t = lay.tile_m
    out = []
    for i, row in enumerate(lay.rows):
        y = lay.ny - 1 - i
        for x, ch in enumerate(row):
            kind = KIND.get(ch, "floor")
            x0, y0, x1, y1 = x * t, y * t, (x + 1) * t, (y + 1) * t
            if kind in ("floor", "perf"):
                g = 0.02 * t
                out.append((np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]], float),
                            COLOUR["grout"], "grout"))
                out.append((np.array([[x0 + g, y0 + g, 0], [x1 - g, y0 + g, 0], [x1 - g, y1 - g, 0],
                                      [x0 + g, y1 - g, 0]], float), COLOUR[kind], kind))
                continue
            h = BOX[kind]
            front = FACE.get(ch)
            corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
            for k in range(4):                          # sides: outward normal (nx, ny)
                (ax, ay), (bx, by) = corners[k], corners[(k + 1) % 4]
                n = (round((by - ay) / t), round(-(bx - ax) / t))
                col = COLOUR["front"] if front and n == front else COLOUR[kind]
                out.append((np.array([[ax, ay, 0], [bx, by, 0], [bx, by, h], [ax, ay, h]], float),
                            col, "front" if front and n == front else kind))
            out.append((np.array([[x0, y0, h], [x1, y0, h], [x1, y1, h], [x0, y1, h]], float),
                        COLOUR[kind], kind))
    if board_xyz is not None:                           # the ceiling board, facing down
        bx, by, bz = board_xyz
        ring = [(bx + board_radius_m * math.cos(a), by + board_radius_m * math.sin(a), bz)
                for a in np.linspace(0, 2 * math.pi, 24, endpoint=False)]
        out.append((np.array(ring, float), COLOUR["board"], "board"))
        for rad in (0.244, 0.2928, 0.3416):
            for j in range(12):
                a = 2 * math.pi * j / 12
                cx, cy = bx + rad * math.cos(a), by + rad * math.sin(a)
                disc = [(cx + 0.012 * math.cos(b), cy + 0.012 * math.sin(b), bz - 0.001)
                        for b in np.linspace(0, 2 * math.pi, 8, endpoint=False)]
                out.append((np.array(disc, float), COLOUR["marker"], "marker"))
    return out


def _normal(p):
    n = np.cross(p[1] - p[0], p[2] - p[0])
    return n / (np.linalg.norm(n) or 1.0)


def _clip_near(pc):
    """Sutherland-Hodgman against z >= NEAR_M (camera frame)."""
    out = []
    n = len(pc)
    for k in range(n):
        a, b = pc[k], pc[(k + 1) % n]
        ina, inb = a[2] >= NEAR_M, b[2] >= NEAR_M
        if ina:
            out.append(a)
        if ina != inb:
            s = (NEAR_M - a[2]) / (b[2] - a[2])
            out.append(a + s * (b - a))
    return np.array(out) if len(out) >= 3 else None


class CartView:
    def __init__(self, lay, width=320, height=240, hfov_deg=90.0, camera: CartCamera | None = None,
                 board_xyz=(0.0, 0.0, 2.2)):
        self.lay, self.cam = lay, camera or CartCamera()
        self.width, self.height = width, height
        f = 0.5 * width / math.tan(math.radians(hfov_deg) / 2)   # a wide lens: the surroundings
        self.f, self.c = (f, f), ((width - 1) / 2, (height - 1) / 2)
        self.faces = _faces(lay, board_xyz)
        self.verts = np.concatenate([p for p, _, _ in self.faces])
        ends = np.cumsum([len(p) for p, _, _ in self.faces])
        self.starts = np.concatenate([[0], ends[:-1]]).astype(int)
        self.spans = list(zip(self.starts, ends))
        self.centres = np.array([p.mean(axis=0) for p, _, _ in self.faces])
        self.normals = np.array([_normal(p) for p, _, _ in self.faces])
        self.p0 = np.array([p[0] for p, _, _ in self.faces])
        self.floor = np.array([k in FLOOR for _, _, k in self.faces])
        self.two_sided = np.array([k in ("board", "marker") for _, _, k in self.faces])
        light = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
        self.shade = 0.55 + 0.45 * np.abs(self.normals @ light)

    def camera_pose(self, cart_pose):
        """Cart pose (x, y, theta) on the floor -> (R floor->camera, centre in metres)."""
        x, y, th = cart_pose
        c = self.cam
        az = th + math.radians(c.yaw_deg)
        el = -math.radians(c.pitch_deg)
        C = np.array([x + c.forward_m * math.cos(th), y + c.forward_m * math.sin(th), c.height_m])
        z = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        xr = np.cross(z, [0.0, 0.0, 1.0])
        xr /= np.linalg.norm(xr)
        yd = np.cross(z, xr)
        return np.stack([xr, yd, z]), C

    def render(self, cart_pose) -> np.ndarray:
        """A BGR image of the scene seen from the cart at ``cart_pose``."""
        R, C = self.camera_pose(cart_pose)
        img = np.empty((self.height, self.width, 3), np.uint8)
        horizon = int(np.clip(self.c[1] - self.f[1] * math.tan(math.radians(self.cam.pitch_deg)),
                              0, self.height))
        img[:horizon] = COLOUR["sky"]
        img[horizon:] = (90, 92, 94)
        cam = (self.verts - C) @ R.T
        z = np.maximum(cam[:, 2], NEAR_M)
        uv = np.stack([self.f[0] * cam[:, 0] / z + self.c[0], self.f[1] * cam[:, 1] / z + self.c[1]], 1)
        d = np.linalg.norm(self.centres - C, axis=1)
        front = np.einsum("ij,ij->i", self.normals, C - self.p0) > 0
        keep = (d <= FAR_M) & (front | self.two_sided)
        # in view: some vertex ahead of the near plane, and (unless clipped) inside the image
        st = self.starts
        zmin, zmax = np.minimum.reduceat(cam[:, 2], st), np.maximum.reduceat(cam[:, 2], st)
        umin, umax = np.minimum.reduceat(uv[:, 0], st), np.maximum.reduceat(uv[:, 0], st)
        vmin, vmax = np.minimum.reduceat(uv[:, 1], st), np.maximum.reduceat(uv[:, 1], st)
        inside = (umax >= 0) & (umin <= self.width) & (vmax >= 0) & (vmin <= self.height)
        keep &= (zmax >= NEAR_M) & (inside | (zmin < NEAR_M))
        fog = np.minimum(1.0, d / FAR_M) ** 1.5
        # the floor first (coplanar tiles never hide each other), then far to near
        idx = np.flatnonzero(keep & self.floor).tolist()
        rest = np.flatnonzero(keep & ~self.floor)
        idx += rest[np.argsort(-d[rest])].tolist()
        sky = np.array(COLOUR["sky"], float)
        W, H = self.width, self.height
        for k in idx:
            a, b = self.spans[k]
            zc = cam[a:b, 2]
            if zc.max() < NEAR_M:
                continue
            if zc.min() < NEAR_M:                     # crosses the near plane: clip
                pc = _clip_near(cam[a:b])
                if pc is None:
                    continue
                pts = np.stack([self.f[0] * pc[:, 0] / pc[:, 2] + self.c[0],
                                self.f[1] * pc[:, 1] / pc[:, 2] + self.c[1]], 1)
            else:
                pts = uv[a:b]
            if pts[:, 0].max() < 0 or pts[:, 0].min() > W or pts[:, 1].max() < 0 or pts[:, 1].min() > H:
                continue
            pts = np.clip(pts, -4 * W, 5 * W)
            _, col, kind = self.faces[k]
            bgr = ((1 - fog[k]) * self.shade[k] * np.array(col, float) + fog[k] * sky).astype(int).tolist()
            cv2.fillConvexPoly(img, np.round(pts * 16).astype(np.int32), bgr, cv2.LINE_AA, shift=4)
            if kind == "front":
                self._lights(img, self.faces[k][0], C, R, d[k])
        return img

    def _lights(self, img, poly, C, R, dist):
        """A rack's front face: a few rows of green status lights."""
        if dist > 6.0:
            return
        a, b = poly[0], poly[1]
        pts = np.array([a + s * (b - a) + np.array([0, 0, h]) for h in (0.5, 0.9, 1.3, 1.7)
                        for s in (0.3, 0.7)])
        pc = (pts - C) @ R.T
        r = max(1, int(round(3 / max(dist, 0.8))))
        for p in pc:
            if p[2] > NEAR_M:
                u, v = self.f[0] * p[0] / p[2] + self.c[0], self.f[1] * p[1] / p[2] + self.c[1]
                if 0 <= u < self.width and 0 <= v < self.height:
                    cv2.circle(img, (int(u), int(v)), r, (80, 230, 80), -1)
