"""The live bridge seen by a ``foxglove.websocket.v1`` client written from the published
protocol spec (text and binary frames, Advertise / Subscribe / Message Data), not from
foxglove-sdk: ``python -m host.foxglove`` runs as its own process on the isolated udpm
bus while a simulated team (three robots driving circles, a camera, a scanning cart)
publishes; the client subscribes to eight channels and decodes every message with the
schema the server advertised (protobuf via Google's protobuf, JSON via jsonschema)."""
import asyncio
import base64
import contextlib
import json
import math
import os
import re
import socket
import struct
import subprocess
import sys
import threading
import time

import cv2
import jsonschema
import lcm
import numpy as np
import pytest

import fxproto
import lcmtypes

SUBPROTOCOL = "foxglove.websocket.v1"
# foxglove-sdk 0.30.3's server selects only its successor name of the same protocol; the
# client offers both, as the spec lets a client list the subprotocols it supports.
SDK_SUBPROTOCOL = "foxglove.sdk.v1"
WANTED = {"/scene", "/R0/camera", "/tf", "/R1/truth", "/R2/odometry", "R0_STATE", "/R0/tiles",
          "/R0/camera_pose"}
RADII = (0.25, 0.1, 0.2)


def _team_pose(i, t):
    a = 0.5 * t + 2.0 * math.pi * i / 3
    return 2.0 * math.cos(a), 2.0 * math.sin(a), a + math.pi / 2


class Team(threading.Thread):
    """Three simulated robots on a real LCM bus at 20 Hz: ground truth, odometry states
    (odometry frame = world), layer depths with neighbours, R0's camera, R0's cart."""

    def __init__(self, url):
        super().__init__(daemon=True)
        self.lc, self.stop, self.t = lcm.LCM(url), threading.Event(), 0.0
        ok, jpg = cv2.imencode(".jpg", np.tile((np.arange(640) % 256).astype(np.uint8), (480, 1)))
        self.jpeg = jpg.tobytes()

    def run(self):
        m = lcmtypes.by_name
        seq = 0
        while not self.stop.is_set():
            seq += 1
            ut = int(time.time() * 1e6)
            poses = [_team_pose(i, self.t) for i in range(3)]
            gt = m("sim_ground_truth_t")()
            gt.utime, gt.seq, gt.sim_time_s, gt.n = ut, seq, self.t, 3
            gt.robot_id = [0, 1, 2]
            gt.x_m, gt.y_m, gt.theta_rad = ([p[k] for p in poses] for k in range(3))
            gt.v_mps, gt.omega_radps, gt.radius_m = [1.0] * 3, [0.5] * 3, list(RADII)
            self.lc.publish("SIM_GROUND_TRUTH", gt.encode())
            for i, (x, y, th) in enumerate(poses):
                st = m("robot_state_t")()
                st.utime, st.seq, st.robot_id = ut, seq, i
                st.x_m, st.y_m, st.theta_rad, st.v_mps = x, y, th, 1.0
                st.pose_source = st.POSE_ENCODER
                self.lc.publish(f"R{i}_STATE", st.encode())
                ld = m("layer_depth_t")()
                ld.utime, ld.seq, ld.robot_id, ld.depth, ld.released = ut, seq, i, i, True
                ld.neighbour_id = [j for j in range(3) if j != i]
                ld.n_neighbours = 2
                self.lc.publish(f"R{i}_LAYER_DEPTH", ld.encode())
            cam = m("camera_frame_t")()
            cam.utime, cam.seq, cam.robot_id, cam.format = ut, seq, 0, "jpeg"
            cam.width_px, cam.height_px, cam.data = 640, 480, self.jpeg
            cam.nbytes = len(self.jpeg)
            self.lc.publish("R0_CAMERA_FRAME", cam.encode())
            cp = m("camera_pose_t")()                    # camera looking along world +x
            cp.utime, cp.seq, cp.robot_id, cp.ok = ut, seq, 0, True
            cp.position_m = [1.0, 2.0, 0.5]
            cp.rotation = [0, -1, 0, 0, 0, -1, 1, 0, 0]  # world -> camera (x right, z ahead)
            self.lc.publish("R0_CAMERA_POSE", cp.encode())
            ts = m("tile_sample_t")()
            ts.utime, ts.seq, ts.robot_id, ts.tile_id = ut, seq, 0, "AA01"
            ts.tile_row, ts.tile_col, ts.x_m, ts.y_m = 0, seq % 4, 0.3 + 0.6 * (seq % 4), 0.3
            ts.temperature_c = [38.0] * 72
            ts.valid_mask_lo, ts.valid_mask_mid, ts.valid_mask_hi = -1, -1, 0xFF
            self.lc.publish("R0_TILE_SAMPLE", ts.encode())
            self.t += 0.05
            time.sleep(0.05)


@contextlib.contextmanager
def _bridge_process(udpm_url, py_env, repo_root, tmp_path):
    """``python -m host.foxglove`` with the demo team's file; yields its port once it serves."""
    assert os.environ.get("MROBOT_ISOLATION") == "netns", \
        "run through `make test` or `python -m sim.isolate -- pytest` (the udpm bus)"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    p = subprocess.Popen([sys.executable, "-m", "host.foxglove", "--port", str(port),
                          "--lcm-url", udpm_url, "--team", str(repo_root / "teams/demo.toml")],
                         env=py_env, stdout=subprocess.PIPE, text=True,
                         stderr=open(tmp_path / "bridge.log", "w"))
    try:
        line = p.stdout.readline()
        assert f"ws://127.0.0.1:{port}" in line, line
        yield port
    finally:
        p.terminate()
        rc = p.wait(10)
    assert rc == 0


@pytest.fixture
def bridge(udpm_url, py_env, repo_root, tmp_path):
    """The bridge with the simulated team publishing (started once the bridge serves)."""
    with _bridge_process(udpm_url, py_env, repo_root, tmp_path) as port:
        team = Team(udpm_url)
        team.start()
        try:
            yield port
        finally:
            team.stop.set()
            team.join(5)


async def _session(port, want, per_topic=3, timeout=60.0, until=lambda got: True):
    """Connect, read serverInfo and advertisements, subscribe to ``want``, collect
    ``per_topic`` decoded messages of each (and until ``until(messages)``). Returns
    (serverInfo, channels, messages)."""
    import aiohttp
    channels, subs, got, info, refused = {}, {}, {t: [] for t in want}, None, []
    async with aiohttp.ClientSession() as s:
        async with s.ws_connect(f"ws://127.0.0.1:{port}",
                                protocols=[SUBPROTOCOL, SDK_SUBPROTOCOL]) as ws:
            assert ws.protocol in (SUBPROTOCOL, SDK_SUBPROTOCOL)
            end = time.monotonic() + timeout
            while any(len(v) < per_topic for v in got.values()) or not until(got):
                assert time.monotonic() < end, (   # what is missing, named (not cut off)
                    f"after {timeout:g} s: topics with fewer than {per_topic} messages "
                    f"{ {t: len(v) for t, v in got.items() if len(v) < per_topic} }, "
                    f"the until condition {'met' if until(got) else 'not met'}, "
                    f"subscriptions refused {refused}, "
                    f"advertised {sorted(c['topic'] for c in channels.values() if c['topic'] in want)}")
                frame = await ws.receive(timeout=end - time.monotonic())
                if frame.type == aiohttp.WSMsgType.TEXT:
                    msg = json.loads(frame.data)
                    if msg["op"] == "serverInfo":
                        info = msg
                    elif msg["op"] == "advertise":
                        channels.update({c["id"]: c for c in msg["channels"]})
                        await _subscribe(ws, subs, [c for c in msg["channels"]
                                                    if c["topic"] in want])
                    elif msg["op"] == "status" and (m := UNKNOWN.match(msg["message"])) \
                            and int(m[1]) in channels:   # refused: subscribe again
                        refused.append(int(m[1]))
                        await _subscribe(ws, subs, [channels[int(m[1])]])
                elif frame.type == aiohttp.WSMsgType.BINARY:
                    op, sub_id, ts_ns = struct.unpack_from("<BIQ", frame.data)
                    if op != 0x01:                   # Message Data only
                        continue
                    ch = subs[sub_id]
                    got[ch["topic"]].append((ts_ns, _decode(ch, frame.data[13:])))
                else:
                    raise AssertionError(f"connection ended: {frame}")
    return info, channels, got


# foxglove-sdk 0.30.3 now and then refuses a subscription to a channel advertised while the
# client is connected (host/foxglove/bridge.py); the client subscribes again, as the spec
# lets it.
UNKNOWN = re.compile(r"Unknown channel ID: (\d+)")


async def _subscribe(ws, subs, chans):
    if chans:
        sub = [{"id": len(subs) + k, "channelId": c["id"]} for k, c in enumerate(chans)]
        subs.update({x["id"]: c for x, c in zip(sub, chans)})
        await ws.send_str(json.dumps({"op": "subscribe", "subscriptions": sub}))


_DECODERS = {}


def _decode(ch, payload):
    d = _DECODERS.get(ch["id"])
    if d is None:
        if ch["encoding"] == "protobuf":
            assert ch["schemaName"].startswith("foxglove.")
            data = base64.b64decode(ch["schema"])
            assert data == fxproto.official_schema(ch["schemaName"])
            d = fxproto.decoder(ch["schemaName"], data)
        else:
            assert ch["encoding"] == "json" and ch.get("schemaEncoding") == "jsonschema"
            v = jsonschema.Draft202012Validator(json.loads(ch["schema"]))

            def d(b):
                obj = json.loads(b)
                v.validate(obj)
                return obj
        _DECODERS[ch["id"]] = d
    return d(payload)


def test_client_decodes_eight_channels_of_a_team_run(bridge):
    port = bridge
    frames = {"R0/odom", "R1/odom", "R2/odom", "R0/camera"}
    info, channels, got = asyncio.run(_session(port, WANTED, until=lambda got: frames <= {
        m["child_frame_id"] for _, m in got["/tf"]}))
    assert info["op"] == "serverInfo"
    # read-only: nothing a client could send to the robots (no publishing, services, parameters)
    assert not set(info.get("capabilities", [])) & {"clientPublish", "services", "parameters",
                                                      "parametersSubscribe", "assets"}
    topics = {c["topic"] for c in channels.values()}
    assert {"SIM_GROUND_TRUTH", "R1_LAYER_DEPTH", "R0_CAMERA_FRAME"} <= topics
    _, scene = got["/scene"][-1]
    ents = {e["id"]: e for e in scene["entities"]}
    assert {"robot0", "robot1", "robot2", "neighbourhood"} <= set(ents)
    assert ents["robot1"]["cylinders"][0]["size"]["x"] == pytest.approx(2 * RADII[1])
    assert "R2 depth 2" in ents["robot2"]["texts"][0]["text"]
    assert len(ents["neighbourhood"]["lines"][0]["points"]) == 6       # three edges
    _, img = got["/R0/camera"][-1]
    pic = cv2.imdecode(np.frombuffer(base64.b64decode(img["data"]), np.uint8),
                       cv2.IMREAD_GRAYSCALE)
    assert img["format"] == "jpeg" and pic.shape == (480, 640)
    assert img["frame_id"] == "R0/camera"
    tfs = {m["child_frame_id"]: m for _, m in got["/tf"]}
    assert set(tfs) == frames
    _, cam_pose = got["/R0/camera_pose"][-1]
    assert cam_pose["frame_id"] == "world"
    assert cam_pose["pose"]["position"] == {"x": 1.0, "y": 2.0, "z": 0.5}
    q = cam_pose["pose"]["orientation"]          # camera z (optical axis) along world +x
    qx, qy, qz, qw = q["x"], q["y"], q["z"], q["w"]
    axis = (2 * (qx * qz + qw * qy), 2 * (qy * qz - qw * qx), 1 - 2 * (qx * qx + qy * qy))
    assert axis == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)
    assert tfs["R0/camera"]["translation"] == cam_pose["pose"]["position"]
    assert tfs["R0/camera"]["rotation"] == q
    for fid, tf in tfs.items():                  # odometry frame = world in this team
        if fid == "R0/camera":
            continue
        assert tf["parent_frame_id"] == "world"
        assert abs(tf["translation"]["x"]) < 0.2 and abs(tf["translation"]["y"]) < 0.2, fid
    for _, p in got["/R1/truth"] + got["/R2/odometry"]:
        r = math.hypot(p["pose"]["position"]["x"], p["pose"]["position"]["y"])
        assert r == pytest.approx(2.0, abs=1e-9)
    assert got["/R2/odometry"][0][1]["frame_id"] == "R2/odom"
    ts_ns, st = got["R0_STATE"][-1]
    assert st["v_mps"] == 1.0 and st["robot_id"] == 0
    assert abs(ts_ns / 1e9 - time.time()) < 60
    _, tiles = got["/R0/tiles"][-1]
    cubes = next(e for e in tiles["entities"] if e["id"] == "tiles0")["cubes"]
    assert 1 <= len(cubes) <= 4
    assert cubes[0]["color"]["r"] > 0.8 > cubes[0]["color"]["b"] + 0.6      # 38 C is hot


def test_garbage_is_counted_and_the_bridge_goes_on(bridge, udpm_url, tmp_path):
    """Random bytes, cut messages and foreign types on registry channels: counted per
    channel in the bridge's log, never fatal; the team's messages still arrive."""
    import random
    rng = random.Random(3)
    lc = lcm.LCM(udpm_url)
    good = lcmtypes.by_name("robot_state_t")().encode()
    for k in range(100):
        lc.publish("R7_STATE", bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 200))))
        lc.publish("R7_FUSED_POSE", good[:rng.randint(0, 40)])
        lc.publish("R7_LAYER_DEPTH", good)                      # another type
        time.sleep(0.002)
    _, _, got = asyncio.run(_session(bridge, {"/scene", "R1_STATE"}, per_topic=2))
    assert got["/scene"] and got["R1_STATE"]
    log = (tmp_path / "bridge.log").read_text()
    assert "Traceback" not in log, log[-3000:]
    for ch in ("R7_STATE", "R7_FUSED_POSE", "R7_LAYER_DEPTH"):
        assert f"{ch}: 100 undecodable message(s)" in log, log[-3000:]


def test_the_team_channels_are_advertised_before_any_message(udpm_url, py_env, repo_root,
                                                             tmp_path):
    """With nothing on the bus, a client connecting is advertised every channel the team
    file's robots will use (foxglove-sdk may refuse a subscription to a channel that appears
    while a client is connected: host/foxglove/bridge.py); no message comes."""
    import aiohttp

    async def advertised(port):
        topics, data = set(), 0
        async with aiohttp.ClientSession() as s:
            async with s.ws_connect(f"ws://127.0.0.1:{port}",
                                    protocols=[SUBPROTOCOL, SDK_SUBPROTOCOL]) as ws:
                end = time.monotonic() + 30.0
                while not EXPECT <= topics:      # advertised in batches
                    try:
                        frame = await ws.receive(timeout=end - time.monotonic())
                    except asyncio.TimeoutError:
                        break
                    if frame.type == aiohttp.WSMsgType.TEXT:
                        msg = json.loads(frame.data)
                        if msg["op"] == "advertise":
                            topics |= {c["topic"] for c in msg["channels"]}
                    else:
                        data += 1
        return topics, data

    # every robot of the team file, every registry channel, and no robot outside it
    EXPECT = WANTED | {"R9_STATE", "/R9/tiles", "SIM_GROUND_TRUTH", "/scene"}
    with _bridge_process(udpm_url, py_env, repo_root, tmp_path) as port:
        topics, data = asyncio.run(advertised(port))
    assert EXPECT - topics == set() and data == 0
    assert not {t for t in topics if t.startswith(("R10_", "/R10/"))}
