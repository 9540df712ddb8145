"""MCAP export (``export --format mcap``) through the ``mcap`` package.

Topics:

- every LCM channel under its own name: JSON messages (:func:`host.replay.schema.to_json`)
  with the type's JSON Schema (``mrobot.<type>``, encoding ``jsonschema``);
- Foxglove's well-known messages, built by :class:`host.replay.foxglove.Converter` (the
  live bridge :mod:`host.foxglove` uses the same) with the ``foxglove-sdk`` types: protobuf
  with the package's own schemas:
- ``/R<id>/odometry``, ``/R<id>/fused``, ``/R<id>/truth``: ``foxglove.PoseInFrame`` from
  ``R<id>_STATE`` (the pose its ``pose_source`` names, frame ``R<id>/odom``),
  ``R<id>_FUSED_POSE`` and ``SIM_GROUND_TRUTH`` (frame ``world``);
- ``/tf``: ``foxglove.FrameTransform`` world -> ``R<id>/odom``, placing each robot's
  odometry origin where the ground truth had the robot at its first state (identity
  without ground truth);
- ``/R<id>/camera``: ``foxglove.CompressedImage`` of ``R<id>_CAMERA_FRAME``;
- ``/R<id>/camera_pose`` (``foxglove.PoseInFrame``, frame ``world``) and ``/tf`` world ->
  ``R<id>/camera`` from the localiser's ``R<id>_CAMERA_POSE`` (solved poses only);
- ``/scene``: ``foxglove.SceneUpdate`` of the team: one entity per robot (a disc of its
  radius with an arrow for its heading, and its layer depth as text), and one entity of
  neighbourhood edges (from the planner's ``R<id>_LAYER_DEPTH`` neighbour lists). Poses
  from the ground truth when the log has it, else the fused poses, else odometry; one
  update per ground-truth message, or every 0.1 s of log time;
- ``/R<id>/tiles``: ``foxglove.SceneUpdate`` of a thermal scan: the tiles sampled, each
  a square coloured by its mean valid temperature, and the cart at the last sample.

Log time is the recorder's timestamp; publish time the message's own ``utime``.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

from mrobot_common import channels
from host.replay import foxglove as fx
from host.replay import logread, schema
from host.replay.export import Progress


class _Out:
    """Schemas and channels registered on first use."""

    def __init__(self, writer):
        self.w, self.schemas, self.channels, self.seq, self.counts = writer, {}, {}, {}, {}

    def _schema(self, name: str, encoding: str, data) -> int:
        sid = self.schemas.get(name)
        if sid is None:
            sid = self.schemas[name] = self.w.register_schema(
                name=name, encoding=encoding, data=data() if callable(data) else data)
        return sid

    def _add(self, topic, encoding, schema_id, data: bytes, log_us: int, pub_us: int):
        cid = self.channels.get(topic)
        if cid is None:
            cid = self.channels[topic] = self.w.register_channel(
                topic=topic, message_encoding=encoding, schema_id=schema_id())
        n = self.seq.get(topic, 0)
        self.seq[topic] = n + 1
        self.counts[topic] = n + 1
        self.w.add_message(channel_id=cid, log_time=int(log_us) * 1000, data=data,
                           publish_time=int(pub_us if pub_us > 0 else log_us) * 1000, sequence=n)

    def write_json(self, topic: str, schema_name: str, schema_doc, obj, log_us, pub_us):
        """An LCM message as JSON with its type's JSON Schema (``schema_doc()``)."""
        data = json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()
        self._add(topic, "json", lambda: self._schema(
            schema_name, "jsonschema", lambda: json.dumps(schema_doc()).encode()),
            data, log_us, pub_us)

    def write_foxglove(self, topic: str, msg, log_us, pub_us):
        """A ``foxglove.messages`` message, protobuf with the package's own schema."""
        sch = fx.schema(msg)
        self._add(topic, "protobuf", lambda: self._schema(sch.name, sch.encoding, sch.data),
                  msg.encode(), log_us, pub_us)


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
    scene = fx.Scene(_scene_source(path, start_us, end_us))
    stats = logread.ReadStats()
    prog = Progress(os.path.getsize(path), "export mcap") if progress else None
    unknown = 0
    with open(target, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="mrobot host.replay")
        o = _Out(w)
        conv = fx.Converter(scene)
        for ev in logread.events(path, stats, channel_regex=channel_regex, start_us=start_us,
                                 end_us=end_us):
            if ev.msg is None:
                unknown += channels.lookup(ev.channel) is None
                continue
            cls = type(ev.msg)
            o.write_json(ev.channel, f"mrobot.{cls.__name__}",
                         lambda c=cls: schema.json_schema(c), schema.to_json(ev.msg), ev.utime,
                         getattr(ev.msg, "utime", 0))
            for topic, msg, pub_us in conv.convert(ev.msg, ev.utime, ev.robot_id):
                o.write_foxglove(topic, msg, ev.utime, pub_us)
            if prog is not None:
                prog.update(stats.position)
        w.finish()
    rows = {k: v for k, v in o.counts.items()}
    return {"format": "mcap", "files": [str(target)], "rows": rows, "scene_source": scene.source,
            "undecodable": stats.decode_errors, "unknown_channel_events": unknown,
            "resyncs": stats.resyncs, "truncated": stats.truncated}
