"""Foxglove's well-known messages, built with Foxglove's own types (``foxglove-sdk``).

The MCAP export (:mod:`host.replay.mcapx`) and the live bridge (:mod:`host.foxglove`)
build their ``foxglove.PoseInFrame``, ``foxglove.FrameTransform``,
``foxglove.CompressedImage`` and ``foxglove.SceneUpdate`` messages here, as instances of
``foxglove.messages``: the package's constructors accept only the fields of Foxglove's
schemas, and the messages are encoded (protobuf) by the package against the schema it
ships (:func:`schema`: name, encoding ``protobuf``, the serialized ``FileDescriptorSet``).
Nothing here types a schema by hand. Time is ``Timestamp(sec, nsec)``; lengths are
metres; orientations are quaternions.
"""
from __future__ import annotations

import math

from foxglove import messages as fm

from mrobot_common.robot_pose import robot_pose


def schema(msg_or_cls):
    """The package's schema of a message (or message class): ``.name .encoding .data``."""
    cls = msg_or_cls if isinstance(msg_or_cls, type) else type(msg_or_cls)
    return cls.get_schema()


def schema_name(msg) -> str:
    return schema(msg).name


# ---------------------------------------------------------------------- builders
def stamp(utime_us: int) -> fm.Timestamp:
    utime_us = max(int(utime_us), 0)
    return fm.Timestamp(utime_us // 1_000_000, (utime_us % 1_000_000) * 1000)


def yaw_quaternion(theta: float) -> fm.Quaternion:
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2.0), w=math.cos(theta / 2.0))


def matrix_quaternion(R) -> fm.Quaternion:
    """Unit quaternion of a 3x3 rotation matrix (rows)."""
    (a, b, c), (d, e, f), (g, h, i) = R
    tr = a + e + i
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = ((h - f) / s, (c - g) / s, (d - b) / s, 0.25 * s)
    elif a > e and a > i:
        s = 2.0 * math.sqrt(1.0 + a - e - i)
        q = (0.25 * s, (b + d) / s, (c + g) / s, (h - f) / s)
    elif e > i:
        s = 2.0 * math.sqrt(1.0 + e - a - i)
        q = ((b + d) / s, 0.25 * s, (f + h) / s, (c - g) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + i - a - e)
        q = ((c + g) / s, (f + h) / s, 0.25 * s, (d - b) / s)
    return fm.Quaternion(**dict(zip("xyzw", q)))


def point(x, y, z=0.0) -> fm.Point3:
    return fm.Point3(x=float(x), y=float(y), z=float(z))


def pose(x, y, z=0.0, q=None) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(x=float(x), y=float(y), z=float(z)),
                   orientation=q or fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))


def pose_in_frame(utime_us, frame, x, y, theta) -> fm.PoseInFrame:
    return fm.PoseInFrame(timestamp=stamp(utime_us), frame_id=frame,
                          pose=pose(x, y, 0.0, yaw_quaternion(theta)))


def frame_transform(utime_us, parent, child, x, y, theta) -> fm.FrameTransform:
    return fm.FrameTransform(timestamp=stamp(utime_us), parent_frame_id=parent,
                             child_frame_id=child,
                             translation=fm.Vector3(x=float(x), y=float(y), z=0.0),
                             rotation=yaw_quaternion(theta))


def compressed_image(utime_us, frame, data: bytes, fmt: str) -> fm.CompressedImage:
    return fm.CompressedImage(timestamp=stamp(utime_us), frame_id=frame, data=bytes(data),
                              format=fmt or "jpeg")


def color(r, g, b, a=1.0) -> fm.Color:
    return fm.Color(r=float(r), g=float(g), b=float(b), a=float(a))


def entity(utime_us, frame, ident, **prims) -> fm.SceneEntity:
    return fm.SceneEntity(timestamp=stamp(utime_us), frame_id=frame, id=ident,
                          lifetime=fm.Duration(0, 0), frame_locked=False, **prims)


def scene_update(entities) -> fm.SceneUpdate:
    return fm.SceneUpdate(deletions=[], entities=list(entities))


def disc(x, y, radius, c, height=0.05) -> fm.CylinderPrimitive:
    return fm.CylinderPrimitive(pose=pose(x, y, height / 2.0),
                                size=fm.Vector3(x=2 * radius, y=2 * radius, z=height),
                                bottom_scale=1.0, top_scale=1.0, color=c)


def cube(x, y, z, sx, sy, sz, c) -> fm.CubePrimitive:
    return fm.CubePrimitive(pose=pose(x, y, z), size=fm.Vector3(x=sx, y=sy, z=sz), color=c)


def arrow(x, y, theta, length, c, z=0.06) -> fm.ArrowPrimitive:
    return fm.ArrowPrimitive(pose=pose(x, y, z, yaw_quaternion(theta)),
                             shaft_length=0.7 * length, shaft_diameter=0.03,
                             head_length=0.3 * length, head_diameter=0.08, color=c)


def line_list(points, c, thickness=0.02) -> fm.LinePrimitive:
    return fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineList, pose=pose(0, 0),
                            thickness=thickness, scale_invariant=False,
                            points=[point(px, py, 0.02) for px, py in points], color=c)


def text(x, y, z, s, c, size=0.15) -> fm.TextPrimitive:
    return fm.TextPrimitive(pose=pose(x, y, z), billboard=True, font_size=size,
                            scale_invariant=False, color=c, text=s)


# ---------------------------------------------------------------------- LCM -> Foxglove
ROBOT_COLORS = [(0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16),
                (0.58, 0.4, 0.74), (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5),
                (0.74, 0.74, 0.13), (0.09, 0.75, 0.81)]
SCENE_PERIOD_US = 100_000
TILE_M = 0.6096                         # a 2 ft data-centre floor tile
TEMP_RANGE_C = (15.0, 40.0)             # blue .. red in the tile colours


def robot_color(rid: int, a: float = 0.8) -> fm.Color:
    return color(*ROBOT_COLORS[rid % len(ROBOT_COLORS)], a)


def temperature_color(t_c: float | None) -> fm.Color:
    """Blue (cold) -> red (hot) over TEMP_RANGE_C; grey when no sensor was valid."""
    if t_c is None:
        return color(0.5, 0.5, 0.5, 0.6)
    lo, hi = TEMP_RANGE_C
    u = min(max((t_c - lo) / (hi - lo), 0.0), 1.0)
    return color(u, 0.2 + 0.6 * (1.0 - abs(2.0 * u - 1.0)), 1.0 - u, 0.9)


def tile_mean_c(m) -> float | None:
    """Mean of the valid, finite sensors of a tile sample (None when there is none)."""
    mask = ((m.valid_mask_hi & 0xFF) << 64) | ((m.valid_mask_mid & 0xFFFFFFFF) << 32) \
        | (m.valid_mask_lo & 0xFFFFFFFF)
    vals = [t for i, t in enumerate(m.temperature_c) if mask >> i & 1 and math.isfinite(t)]
    return sum(vals) / len(vals) if vals else None


def _pose_ok(*v) -> bool:
    return all(isinstance(a, float) and math.isfinite(a) for a in v)


class Scene:
    """Team scene state: latest pose, radius, depth and neighbours of every robot."""

    def __init__(self, source: str):
        self.source = source            # "truth", "fused" or "odometry"
        self.pose: dict[int, tuple] = {}
        self.radius: dict[int, float] = {}
        self.depth: dict[int, tuple] = {}
        self.last_us = None

    def update_msg(self, ts) -> fm.SceneUpdate | None:
        if not self.pose:
            return None
        ents = []
        for rid, (x, y, th) in sorted(self.pose.items()):
            r = self.radius.get(rid, 0.3)
            c = robot_color(rid)
            d = self.depth.get(rid)
            label = f"R{rid}" + (f" depth {d[0]}{'' if d[1] else ' held'}" if d else "")
            ents.append(entity(ts, "world", f"robot{rid}", cylinders=[disc(x, y, r, c)],
                               arrows=[arrow(x, y, th, max(r, 0.15), color(0, 0, 0, 0.9))],
                               texts=[text(x, y, 0.35, label, c)]))
        pts = []
        done = set()
        for rid, (_, _, nbs) in sorted(self.depth.items()):
            for j in nbs:
                key = (min(rid, j), max(rid, j))
                if key in done or rid not in self.pose or j not in self.pose:
                    continue
                done.add(key)
                pts += [self.pose[rid][:2], self.pose[j][:2]]
        edges = [line_list(pts, color(0.3, 0.3, 0.3, 0.8))] if pts else []
        ents.append(entity(ts, "world", "neighbourhood", lines=edges))
        self.last_us = ts
        return scene_update(ents)


def typed_topics(robot_ids) -> list[tuple[str, type]]:
    """Every topic :class:`Converter` can emit for these robots (and the team's own), with
    the class of its messages: the live bridge creates them before a client connects."""
    out = [("/scene", fm.SceneUpdate), ("/tf", fm.FrameTransform)]
    for r in robot_ids:
        out += [(f"/R{r}/odometry", fm.PoseInFrame), (f"/R{r}/fused", fm.PoseInFrame),
                (f"/R{r}/truth", fm.PoseInFrame), (f"/R{r}/camera_pose", fm.PoseInFrame),
                (f"/R{r}/camera", fm.CompressedImage), (f"/R{r}/tiles", fm.SceneUpdate)]
    return out


class Converter:
    """LCM messages -> Foxglove messages, shared by the MCAP export and the live bridge.

    :meth:`convert` takes one decoded LCM message (its receive time ``ts`` in us and the
    robot id of its channel) and returns ``(topic, message, publish_us)`` tuples.
    """

    def __init__(self, scene: Scene, tile_m: float = TILE_M):
        self.scene, self.tile_m = scene, tile_m
        self.truth: dict[int, tuple] = {}
        self.tf_done: set[int] = set()
        self.tiles: dict[int, dict] = {}        # robot -> {(row, col): (x, y, mean_c)}

    def convert(self, m, ts: int, rid: int | None) -> list[tuple]:
        out: list[tuple] = []
        kind = type(m).__name__
        if kind == "sim_ground_truth_t":
            self._truth(m, ts, out)
        elif kind == "robot_state_t" and rid is not None:
            self._state(m, ts, rid, out)
        elif kind == "fused_pose_t" and rid is not None and _pose_ok(m.x_m, m.y_m, m.theta_rad):
            out.append((f"/R{rid}/fused",
                        pose_in_frame(m.utime or ts, "world", m.x_m, m.y_m, m.theta_rad),
                        m.utime))
            if self.scene.source == "fused":
                self.scene.pose[rid] = (m.x_m, m.y_m, m.theta_rad)
                self._scene(ts, out)
        elif kind == "camera_frame_t" and rid is not None:
            out.append((f"/R{rid}/camera", compressed_image(m.utime or ts, f"R{rid}/camera",
                                                            m.data, m.format), m.utime))
        elif kind == "layer_depth_t" and rid is not None:
            self.scene.depth[rid] = (int(m.depth), bool(m.released),
                                     [int(j) for j in m.neighbour_id])
        elif kind == "camera_pose_t" and rid is not None and m.ok \
                and _pose_ok(*m.position_m, *m.rotation):
            self._camera_pose(m, ts, rid, out)
        elif kind == "tile_sample_t" and rid is not None and _pose_ok(m.x_m, m.y_m):
            out.append((f"/R{rid}/tiles", self._tiles(m, ts, rid), m.utime))
        return out

    def _truth(self, m, ts, out):
        sc = self.scene
        for k in range(m.n):
            i = int(m.robot_id[k])
            p = (m.x_m[k], m.y_m[k], m.theta_rad[k])
            if not _pose_ok(*p):
                continue
            self.truth[i] = p
            out.append((f"/R{i}/truth", pose_in_frame(m.utime or ts, "world", *p), m.utime))
            if sc.source == "truth":
                sc.pose[i] = p
                if m.radius_m[k] > 0:
                    sc.radius[i] = m.radius_m[k]
        if sc.source == "truth":
            self._scene(ts, out, force=True)

    def _camera_pose(self, m, ts, rid, out):
        """The localiser's camera pose: ``/R<id>/camera_pose`` in the world and the
        transform world -> ``R<id>/camera`` (the frame of the camera's images)."""
        r = m.rotation                          # world -> camera, rows; camera -> world is R^T
        q = matrix_quaternion(((r[0], r[3], r[6]), (r[1], r[4], r[7]), (r[2], r[5], r[8])))
        x, y, z = m.position_m
        stamp_ = stamp(m.utime or ts)
        out.append((f"/R{rid}/camera_pose", fm.PoseInFrame(
            timestamp=stamp_, frame_id="world", pose=pose(x, y, z, q)), m.utime))
        out.append(("/tf", fm.FrameTransform(
            timestamp=stamp_, parent_frame_id="world", child_frame_id=f"R{rid}/camera",
            translation=fm.Vector3(x=x, y=y, z=z), rotation=q), m.utime))

    def _state(self, m, ts, rid, out):
        p = robot_pose(m)
        if p is None:
            return
        p = p[:3]                               # the pose the state names (pose_source)
        self._odometry_tf(rid, ts, p, out)
        out.append((f"/R{rid}/odometry", pose_in_frame(m.utime or ts, f"R{rid}/odom", *p),
                    m.utime))
        if self.scene.source == "odometry":
            self.scene.pose[rid] = p
            self._scene(ts, out)

    def _scene(self, ts, out, force=False):
        sc = self.scene
        if force or sc.last_us is None or ts - sc.last_us >= SCENE_PERIOD_US:
            msg = sc.update_msg(ts)
            if msg is not None:
                out.append(("/scene", msg, ts))

    def _odometry_tf(self, rid, ts, pose_, out):
        if rid in self.tf_done:
            return
        if rid in self.truth:
            gx, gy, gth = self.truth[rid]
            ox, oy, oth = pose_
            th = gth - oth
            c, s = math.cos(th), math.sin(th)
            x, y = gx - (c * ox - s * oy), gy - (s * ox + c * oy)
        elif self.scene.source == "truth":
            return                      # wait for this robot's first ground truth
        else:
            x = y = th = 0.0
        self.tf_done.add(rid)
        out.append(("/tf", frame_transform(ts, "world", f"R{rid}/odom", x, y, th), ts))

    def _tiles(self, m, ts, rid) -> fm.SceneUpdate:
        """The tiles this robot has sampled, coloured by mean temperature, and its cart."""
        tiles = self.tiles.setdefault(rid, {})
        tiles[(m.tile_row, m.tile_col)] = (m.x_m, m.y_m, tile_mean_c(m))
        s = 0.95 * self.tile_m
        cubes = [cube(x, y, 0.005, s, s, 0.01, temperature_color(t))
                 for x, y, t in tiles.values()]
        labels = [text(x, y, 0.05, f"{t:.1f} C", color(0, 0, 0, 1), 0.08)
                  for x, y, t in tiles.values() if t is not None]
        cart = entity(ts, "world", f"cart{rid}",
                      cubes=[cube(m.x_m, m.y_m, 0.15, 0.5, 0.4, 0.3, robot_color(rid, 0.9))],
                      arrows=[arrow(m.x_m, m.y_m, m.heading_rad, 0.4, color(0, 0, 0, 0.9),
                                    0.32)])
        return scene_update([entity(ts, "world", f"tiles{rid}", cubes=cubes, texts=labels),
                             cart])
