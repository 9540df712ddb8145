"""LCM -> Foxglove WebSocket (``foxglove.websocket.v1``), through foxglove-sdk's server.

Every LCM message heard on a registry channel is logged on the topic of the channel's
name as JSON with its type's JSON Schema (``mrobot.<type>``, as in the MCAP export), and
converted by :class:`host.replay.foxglove.Converter` (the MCAP export's converter) into
Foxglove's well-known messages: ``/scene``, ``/tf``, ``/R<id>/odometry|fused|truth``,
``/R<id>/camera`` and ``/R<id>/tiles``, protobuf with the package's own schemas. So a live
run and a recording look the same in Foxglove.

The server is read-only: it advertises no capability (no client publishing, services,
parameters or assets), so a WebSocket client can subscribe and nothing else.

The odometry frames' transforms (``/tf`` world -> ``R<id>/odom``, set once per robot)
are sent again every second, so a client that connects later has them too; the camera
transforms (world -> ``R<id>/camera``) come with every camera pose.

The scene's poses: the ground truth once it is heard (simulation), else the fused poses,
else odometry; a better source replaces a worse one when it appears.

The team's channels exist before any client connects (:meth:`Bridge.declare`, from the
team file): every registry channel of each robot, the global ones and the Foxglove topics
the converter can emit. foxglove-sdk 0.30.3 refuses, now and then, a client's subscription
to a channel that appeared while that client was connected ("Unknown channel ID": 8 of
about 1200 new channels, and 7 of 200 clients connecting while 20 channels appeared, in a
probe that subscribed at each advertisement; 0 of 300 clients when the channels existed
before they connected). The channel then stays silent for that client until it subscribes
again. A channel of a robot outside the team file still appears with its first message.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import foxglove
from foxglove import channels as fxch

from mrobot_common import channels
from host.replay import foxglove as fx
from host.replay import schema

log = logging.getLogger("host.foxglove")

TF_REPEAT_US = 1_000_000
_RANK = {"odometry": 0, "fused": 1, "truth": 2}
_SOURCE_OF = {"sim_ground_truth_t": "truth", "fused_pose_t": "fused"}


@dataclass
class BridgeStats:
    received: int = 0
    logged: dict = field(default_factory=dict)     # topic -> messages logged
    errors: int = 0


class Bridge:
    """Owns a foxglove-sdk context and server; :meth:`on_message` is the LCM callback."""

    def __init__(self, utime, host: str = "127.0.0.1", port: int = 8765, team=None,
                 tile_m: float = fx.TILE_M, name: str = "mrobot"):
        self.utime = utime
        self.ctx = foxglove.Context()
        self.scene = fx.Scene("odometry")
        for e in team or []:
            self.scene.radius[e.robot_id] = e.model.radius_m
        self.conv = fx.Converter(self.scene, tile_m)
        self._json: dict[str, foxglove.Channel] = {}
        self._typed: dict[str, object] = {}
        self._tf: dict[int, object] = {}            # robot -> its odometry FrameTransform
        self._tf_sent_us = 0
        self.stats = BridgeStats()
        self.declare([e.robot_id for e in team or []])
        try:
            self.server = foxglove.start_server(name=name, host=host, port=port,
                                                capabilities=[], context=self.ctx)
        except RuntimeError as e:       # the SDK's FoxgloveError: bind failed
            raise OSError(f"cannot serve on {host}:{port}: {e}") from None

    @property
    def port(self) -> int:
        return self.server.port

    def close(self):
        self.server.stop()

    def on_message(self, ch: str, msg) -> None:
        try:
            self._bridge(ch, msg)
        except Exception:               # one bad message must not stop the bridge
            self.stats.errors += 1
            if self.stats.errors in (1, 10, 100) or self.stats.errors % 1000 == 0:
                log.exception("%s: %d message(s) not bridged", ch, self.stats.errors)

    def _bridge(self, ch: str, msg) -> None:
        ts = self.utime()
        self.stats.received += 1
        entry = channels.lookup(ch)
        rid = entry[1] if entry else None
        self._log_json(ch, msg, ts)
        self._upgrade_source(type(msg).__name__)
        for topic, fmsg, _pub in self.conv.convert(msg, ts, rid):
            self._log_typed(topic, fmsg, ts)
            if topic == "/tf" and type(msg).__name__ == "robot_state_t":   # set once
                self._tf[rid] = fmsg
                self._tf_sent_us = ts
        if self._tf and ts - self._tf_sent_us >= TF_REPEAT_US:
            for fmsg in self._tf.values():
                self._log_typed("/tf", fmsg, ts)
            self._tf_sent_us = ts

    def declare(self, robot_ids) -> None:
        """Create now the channels these robots' messages will be logged on: the registry's
        (per robot for each id, and the global ones) and the converter's topics."""
        for entry in channels.all_channels():
            names = [entry.name(r) for r in robot_ids] if entry.per_robot else [entry.name()]
            for ch in names:
                self._json_channel(ch, entry.type)
        for topic, cls in fx.typed_topics(robot_ids):
            self._typed_channel(topic, cls)

    def _json_channel(self, ch, cls):
        c = self._json.get(ch)
        if c is None:
            c = self._json[ch] = foxglove.Channel(
                ch, schema=foxglove.Schema(name=f"mrobot.{cls.__name__}", encoding="jsonschema",
                                           data=_json_bytes(schema.json_schema(cls))),
                message_encoding="json", context=self.ctx)
        return c

    def _typed_channel(self, topic, cls):
        c = self._typed.get(topic)
        if c is None:
            c = self._typed[topic] = getattr(fxch, cls.__name__ + "Channel")(topic, context=self.ctx)
        return c

    def _log_json(self, ch, msg, ts):
        self._json_channel(ch, type(msg)).log(_json_bytes(schema.to_json(msg)), log_time=ts * 1000)
        self._count(ch)

    def _log_typed(self, topic, fmsg, ts):
        self._typed_channel(topic, type(fmsg)).log(fmsg, log_time=ts * 1000)
        self._count(topic)

    def _count(self, topic):
        self.stats.logged[topic] = self.stats.logged.get(topic, 0) + 1

    def _upgrade_source(self, kind: str):
        src = _SOURCE_OF.get(kind)
        if src and _RANK[src] > _RANK[self.scene.source]:
            log.info("scene poses from %s from now on", src)
            self.scene.source = src
            self.scene.pose.clear()


def _json_bytes(obj) -> bytes:
    import json
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def subscription_regex() -> str:
    """Every channel of the registry."""
    return "|".join(c.regex() for c in channels.all_channels())
