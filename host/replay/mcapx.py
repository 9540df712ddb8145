"""MCAP export (``export --format mcap``) through the ``mcap`` package.

Topics:

- every LCM channel under its own name: JSON messages (:func:`host.replay.schema.to_json`)
  with the type's JSON Schema (``mrobot.<type>``, encoding ``jsonschema``);
- ``/R<id>/odometry``, ``/R<id>/fused``, ``/R<id>/truth``: ``foxglove.PoseInFrame`` from
  ``R<id>_STATE`` (the pose its ``pose_source`` names, frame ``R<id>/odom``),
  ``R<id>_FUSED_POSE`` and ``SIM_GROUND_TRUTH`` (frame ``world``);
- ``/tf``: ``foxglove.FrameTransform`` world -> ``R<id>/odom``, placing each robot's
  odometry origin where the ground truth had the robot at its first state (identity
  without ground truth);
- ``/R<id>/camera``: ``foxglove.CompressedImage`` of ``R<id>_CAMERA_FRAME``;
- ``/scene``: ``foxglove.SceneUpdate`` of the team: one entity per robot (a disc of its
  radius with an arrow for its heading, and its layer depth as text), and one entity of
  neighbourhood edges (from the planner's ``R<id>_LAYER_DEPTH`` neighbour lists). Poses
  from the ground truth when the log has it, else the fused poses, else odometry; one
  update per ground-truth message, or every 0.1 s of log time.

Log time is the recorder's timestamp; publish time the message's own ``utime``.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

from mrobot_common import channels
from mrobot_common.robot_pose import robot_pose
from host.replay import foxglove as fx
from host.replay import logread, schema
from host.replay.export import Progress

ROBOT_COLORS = [(0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16),
                (0.58, 0.4, 0.74), (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5),
                (0.74, 0.74, 0.13), (0.09, 0.75, 0.81)]
SCENE_PERIOD_US = 100_000


def robot_color(rid: int, a: float = 0.8) -> dict:
    return fx.color(*ROBOT_COLORS[rid % len(ROBOT_COLORS)], a)


class _Out:
    """Schemas and channels registered on first use."""

    def __init__(self, writer):
        self.w, self.schemas, self.channels, self.seq, self.counts = writer, {}, {}, {}, {}

    def _schema(self, name: str, doc: dict) -> int:
        sid = self.schemas.get(name)
        if sid is None:
            sid = self.schemas[name] = self.w.register_schema(
                name=name, encoding="jsonschema", data=json.dumps(doc).encode())
        return sid

    def write(self, topic: str, schema_name: str, schema_doc, obj, log_us: int, pub_us: int):
        cid = self.channels.get(topic)
        if cid is None:
            sid = self._schema(schema_name, schema_doc() if callable(schema_doc) else schema_doc)
            cid = self.channels[topic] = self.w.register_channel(
                topic=topic, message_encoding="json", schema_id=sid)
        n = self.seq.get(topic, 0)
        self.seq[topic] = n + 1
        self.counts[topic] = n + 1
        data = json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()
        self.w.add_message(channel_id=cid, log_time=int(log_us) * 1000, data=data,
                           publish_time=int(pub_us if pub_us > 0 else log_us) * 1000, sequence=n)


def _pose_ok(*v) -> bool:
    return all(isinstance(a, float) and math.isfinite(a) for a in v)


class Scene:
    """Team scene state: latest pose, radius, depth and neighbours of every robot."""

    def __init__(self, source: str):
        self.source = source
        self.pose: dict[int, tuple] = {}
        self.radius: dict[int, float] = {}
        self.depth: dict[int, tuple] = {}
        self.last_us = None

    def update_msg(self, ts) -> dict | None:
        if not self.pose:
            return None
        ents = []
        for rid, (x, y, th) in sorted(self.pose.items()):
            r = self.radius.get(rid, 0.3)
            c = robot_color(rid)
            d = self.depth.get(rid)
            label = f"R{rid}" + (f" depth {d[0]}{'' if d[1] else ' held'}" if d else "")
            ents.append(fx.entity(ts, "world", f"robot{rid}",
                                  cylinders=[fx.disc(x, y, r, c)],
                                  arrows=[fx.arrow(x, y, th, max(r, 0.15), fx.color(0, 0, 0, 0.9))],
                                  texts=[fx.text(x, y, 0.35, label, c)]))
        pts = []
        done = set()
        for rid, (_, _, nbs) in sorted(self.depth.items()):
            for j in nbs:
                key = (min(rid, j), max(rid, j))
                if key in done or rid not in self.pose or j not in self.pose:
                    continue
                done.add(key)
                pts += [self.pose[rid][:2], self.pose[j][:2]]
        edges = [fx.line_list(pts, fx.color(0.3, 0.3, 0.3, 0.8))] if pts else []
        ents.append(fx.entity(ts, "world", "neighbourhood", lines=edges))
        self.last_us = ts
        return {"deletions": [], "entities": ents}


def _scene_source(path, start_us, end_us) -> str:
    """truth > fused > odometry, judged from the first records of the window."""
    seen = set()
    for k, ev in enumerate(logread.events(path, only={"SIM_GROUND_TRUTH", "FUSED_POSE"},
                                          decode=False, start_us=start_us, end_us=end_us)):
        seen.add("truth" if ev.channel == "SIM_GROUND_TRUTH" else "fused")
        if "truth" in seen or k > 2000:
            break
    return "truth" if "truth" in seen else ("fused" if "fused" in seen else "odometry")


def export_mcap(path, out, channel_regex=None, start_s=None, end_s=None, progress=True) -> dict:
    from mcap.writer import Writer
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    target = out / (Path(path).stem + ".mcap")
    t0 = logread.first_timestamp(path) or 0
    start_us = None if start_s is None else t0 + round(start_s * 1e6)
    end_us = None if end_s is None else t0 + round(end_s * 1e6)
    scene = Scene(_scene_source(path, start_us, end_us))
    stats = logread.ReadStats()
    prog = Progress(os.path.getsize(path), "export mcap") if progress else None
    unknown = 0
    with open(target, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="mrobot host.replay")
        o = _Out(w)
        conv = _Converter(o, scene)
        for ev in logread.events(path, stats, channel_regex=channel_regex, start_us=start_us,
                                 end_us=end_us):
            if ev.msg is None:
                unknown += channels.lookup(ev.channel) is None
                continue
            cls = type(ev.msg)
            o.write(ev.channel, f"mrobot.{cls.__name__}", lambda c=cls: schema.json_schema(c),
                    schema.to_json(ev.msg), ev.utime, getattr(ev.msg, "utime", 0))
            conv.convert(ev)
            if prog is not None:
                prog.update(stats.position)
        w.finish()
    rows = {k: v for k, v in o.counts.items()}
    return {"format": "mcap", "files": [str(target)], "rows": rows, "scene_source": scene.source,
            "undecodable": stats.decode_errors, "unknown_channel_events": unknown,
            "resyncs": stats.resyncs, "truncated": stats.truncated}


class _Converter:
    """LCM messages -> Foxglove well-known messages."""

    def __init__(self, out: _Out, scene: Scene):
        self.o, self.scene = out, scene
        self.truth: dict[int, tuple] = {}
        self.tf_done: set[int] = set()

    def _write(self, topic, name, obj, ts, pub):
        self.o.write(topic, name, lambda: fx.schema(name), obj, ts, pub)

    def convert(self, ev):
        m, ts, rid = ev.msg, ev.utime, ev.robot_id
        kind = type(m).__name__
        sc = self.scene
        if kind == "sim_ground_truth_t":
            for k in range(m.n):
                i = int(m.robot_id[k])
                p = (m.x_m[k], m.y_m[k], m.theta_rad[k])
                if not _pose_ok(*p):
                    continue
                self.truth[i] = p
                self._write(f"/R{i}/truth", "foxglove.PoseInFrame",
                            fx.pose_in_frame(m.utime or ts, "world", *p), ts, m.utime)
                if sc.source == "truth":
                    sc.pose[i] = p
                    if m.radius_m[k] > 0:
                        sc.radius[i] = m.radius_m[k]
            if sc.source == "truth":
                self._scene(ts, force=True)
        elif kind == "robot_state_t" and rid is not None and robot_pose(m) is not None:
            p = robot_pose(m)[:3]               # the pose the state names (pose_source)
            self._odometry_tf(rid, ts, p)
            self._write(f"/R{rid}/odometry", "foxglove.PoseInFrame",
                        fx.pose_in_frame(m.utime or ts, f"R{rid}/odom", *p), ts, m.utime)
            if sc.source == "odometry":
                sc.pose[rid] = p
                self._scene(ts)
        elif kind == "fused_pose_t" and rid is not None and _pose_ok(m.x_m, m.y_m, m.theta_rad):
            self._write(f"/R{rid}/fused", "foxglove.PoseInFrame",
                        fx.pose_in_frame(m.utime or ts, "world", m.x_m, m.y_m, m.theta_rad),
                        ts, m.utime)
            if sc.source == "fused":
                sc.pose[rid] = (m.x_m, m.y_m, m.theta_rad)
                self._scene(ts)
        elif kind == "camera_frame_t" and rid is not None:
            import base64
            img = {"timestamp": fx.stamp(m.utime or ts), "frame_id": f"R{rid}/camera",
                   "data": base64.b64encode(bytes(m.data)).decode("ascii"),
                   "format": m.format or "jpeg"}
            self._write(f"/R{rid}/camera", "foxglove.CompressedImage", img, ts, m.utime)
        elif kind == "layer_depth_t" and rid is not None:
            sc.depth[rid] = (int(m.depth), bool(m.released), [int(j) for j in m.neighbour_id])

    def _scene(self, ts, force=False):
        sc = self.scene
        if force or sc.last_us is None or ts - sc.last_us >= SCENE_PERIOD_US:
            msg = sc.update_msg(ts)
            if msg is not None:
                self._write("/scene", "foxglove.SceneUpdate", msg, ts, ts)

    def _odometry_tf(self, rid, ts, pose):
        if rid in self.tf_done:
            return
        if rid in self.truth:
            gx, gy, gth = self.truth[rid]
            ox, oy, oth = pose
            th = gth - oth
            c, s = math.cos(th), math.sin(th)
            x, y = gx - (c * ox - s * oy), gy - (s * ox + c * oy)
        elif self.scene.source == "truth":
            return                      # wait for this robot's first ground truth
        else:
            x = y = th = 0.0
        self.tf_done.add(rid)
        self._write("/tf", "foxglove.FrameTransform",
                    fx.frame_transform(ts, "world", f"R{rid}/odom", x, y, th), ts, ts)
