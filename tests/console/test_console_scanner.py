"""The Scanner page's core over a real memq:// bus: carts from real messages, scanner
commands through the one publisher only from the page in control, the dead-man's
CMD_STOP re-sent until the daemon confirms it, samples and camera frames served."""
import asyncio
import json
import math
from pathlib import Path

import aiohttp
import cv2
import lcm
import numpy as np
import pytest

import lcmtypes
from host.console.core import ConsoleCore, Settings
from host.console.server import ConsoleServer
from mrobot_common import layout as L
from mrobot_common.daemon import Clock, FakeClock
from mrobot_common.lcmbus import Bus

C = lcmtypes.rmmt_cmd_t
LAB = Path(__file__).resolve().parents[2] / "layouts" / "lab.layout"


@pytest.fixture
def rig():
    lc = lcm.LCM("memq://")
    clock = FakeClock()
    bus = Bus(lc, clock.monotonic, clock.utime)
    core = ConsoleCore(bus, clock, Settings(heartbeat_timeout_s=1.0), layout=L.load(LAB),
                       scanners=[3])
    cmds = []
    lc.subscribe("^R[0-9]+_RMMT_CMD$", lambda ch, d: cmds.append((ch, C.decode(d))))
    return core, bus, clock, cmds, lambda: bus.drain(0.0)


def status(rid=0, done=-1, **kw):
    m = lcmtypes.rmmt_status_t()
    m.robot_id, m.ready, m.last_done_seq, m.state = rid, True, done, m.STATE_READY
    m.tile_x, m.tile_y, m.heading_deg, m.tile_id = 2, 2, 0, "C3"
    m.last_sample_mean_c = m.last_sample_min_c = m.last_sample_max_c = math.nan
    for k, v in kw.items():
        setattr(m, k, v)
    return m


def sample(rid, x, y, temps):
    m = lcmtypes.tile_sample_t()
    m.robot_id, m.tile_col, m.tile_row, m.tile_id = rid, x, y, L.tile_name(x, y)
    m.temperature_c = list(temps)
    return m


def test_carts_appear_when_heard_and_commands_need_control(rig):
    core, bus, clock, cmds, pump = rig
    assert "scanner:R3" in core.arbiter.actions                 # given on the command line
    bus.publish("R0_RMMT_STATUS", status(0))
    pump()
    assert "scanner:R0" in core.arbiter.actions and core.snapshot()["scanner"]["0"]["status"]["tile_id"] == "C3"
    a, b = core.new_client("a", may_control=True), core.new_client("b", may_control=True)
    r = core.on_client_message(a, {"type": "rmmt", "robot": 0, "cmd": "forward"})
    assert not r["ok"] and "take control" in r["text"]
    assert core.on_client_message(a, {"type": "take", "resource": "scanner:R0"})["ok"]
    r = core.on_client_message(a, {"type": "rmmt", "robot": 0, "cmd": "forward"})
    assert r["ok"]
    r2 = core.on_client_message(a, {"type": "rmmt", "robot": 0, "cmd": "start", "argument": "hall"})
    assert r2["ok"]
    pump()
    (ch, m), (_, m2) = cmds
    assert ch == "R0_RMMT_CMD" and m.command == C.CMD_FORWARD and m.seq == r["seq"]
    assert m.auth.sender_id == "console@base" and m.robot_id == 0 and m.utime > 0
    assert m2.command == C.CMD_START and m2.argument == "hall" and m2.seq > m.seq
    # the watcher may not move the cart but may stop it
    assert not core.on_client_message(b, {"type": "rmmt", "robot": 0, "cmd": "turn-left"})["ok"]
    assert core.on_client_message(b, {"type": "rmmt", "robot": 0, "cmd": "stop"})["ok"]
    pump()
    assert cmds[-1][1].command == C.CMD_STOP
    for bad in ({"type": "rmmt", "robot": 0, "cmd": "teleport"}, {"type": "rmmt", "robot": 9, "cmd": "stop"},
                {"type": "rmmt", "robot": "0", "cmd": "stop"}):
        assert not core.on_client_message(a, bad)["ok"]
    assert core.bad_client_messages == 3 and len(cmds) == 3


def test_the_dead_man_stops_the_cart_until_the_daemon_confirms(rig):
    core, bus, clock, cmds, pump = rig
    bus.publish("R0_RMMT_STATUS", status(0))
    pump()
    a = core.new_client("a", may_control=True)
    core.on_client_message(a, {"type": "take", "resource": "scanner:R0"})
    core.client_gone(a)                                        # the controlling page closed
    pump()
    assert [m.command for _, m in cmds] == [C.CMD_STOP]
    seq = cmds[0][1].seq
    for _ in range(3):                                          # re-sent every 0.5 s, same seq
        clock.advance(0.55)
        core.tick_deadman()
    pump()
    assert len(cmds) == 4 and {m.seq for _, m in cmds} == {seq}
    bus.publish("R0_RMMT_STATUS", status(0, done=seq))          # the daemon has taken it
    pump()
    clock.advance(0.55)
    core.tick_deadman()
    pump()
    assert len(cmds) == 4 and 0 not in core.scanner.stops
    assert any("dead-man" in e["text"] and "scanner:R0" in e["text"] for e in core.events)


def test_samples_keep_each_levels_mean_of_the_valid_sensors(rig):
    core, bus, clock, cmds, pump = rig
    t = [20.0 + k for k in range(8) for _ in range(9)]
    t[9 * 2] = math.nan                                          # an open thermocouple
    t[9 * 5:9 * 6] = [math.nan] * 9                              # a whole level open
    bus.publish("R0_TILE_SAMPLE", sample(0, 3, 2, t))
    pump()
    s = core.scanner.view.samples[0][0]
    assert s["tile"] == [3, 2] and s["tile_id"] == "D3" and s["valid"] == 72 - 10
    assert s["levels"][2] == 22.0 and s["levels"][5] is None and s["levels"][7] == 27.0


def test_autonomous_scan_needs_control_and_a_layout(rig):
    core, bus, clock, cmds, pump = rig
    bus.publish("R0_RMMT_STATUS", status(0))
    pump()
    a = core.new_client("a", may_control=True)
    assert not core.on_client_message(a, {"type": "autoscan", "robot": 0, "action": "start"})["ok"]
    core.on_client_message(a, {"type": "take", "resource": "scanner:R0"})
    r = core.on_client_message(a, {"type": "autoscan", "robot": 0, "action": "start"})
    assert r["ok"], r
    pump()
    assert cmds[-1][1].command == C.CMD_START and cmds[-1][1].argument == "lab-auto"
    r = core.on_client_message(a, {"type": "rmmt", "robot": 0, "cmd": "forward"})
    assert not r["ok"] and "autonomous scan is running" in r["text"]
    core.client_gone(a)                                         # dead-man: the scan is aborted
    pump()
    assert core.scanner.scans[0].phase == "failed" and "dead-man" in core.scanner.scans[0].error
    assert cmds[-1][1].command == C.CMD_STOP
    core.layout = core.scanner.layout = None
    b = core.new_client("b", may_control=True)
    core.on_client_message(b, {"type": "take", "resource": "scanner:R0"})
    r = core.on_client_message(b, {"type": "autoscan", "robot": 0, "action": "start"})
    assert not r["ok"] and "--layout" in r["text"]


def test_samples_and_camera_frames_reach_a_page(tmp_path):
    lc = lcm.LCM("memq://")
    clock = Clock()
    bus = Bus(lc, clock.monotonic, clock.utime)
    core = ConsoleCore(bus, clock, Settings(), layout=L.load(LAB))
    img = np.zeros((48, 64, 3), np.uint8)
    img[10:20, 10:30] = (0, 0, 255)

    def frame(fmt):
        ok, buf = cv2.imencode(".png" if fmt == "png" else ".jpg", img)
        m = lcmtypes.camera_frame_t()
        m.robot_id, m.camera_id, m.format, m.width_px, m.height_px = 0, "sim0", fmt, 64, 48
        m.data = buf.tobytes()
        m.nbytes = len(m.data)
        return m

    async def body(url):
        bus.publish("R0_RMMT_STATUS", status(0))
        for i in range(3):
            bus.publish("R0_TILE_SAMPLE", sample(0, 2 + i, 2, [21.0] * 72))
        bus.publish("R0_CAMERA_FRAME", frame("png"))
        async with aiohttp.ClientSession() as s:
            async with s.ws_connect(f"{url}/ws") as ws:
                got = []
                while sum(len(m["items"]) for m in got) < 3:
                    m = await asyncio.wait_for(ws.receive_json(), 5)
                    if m["type"] == "samples":
                        got.append(m)
                items = [i for m in got for i in m["items"]]
                assert [i["n"] for i in items] == [0, 1, 2] and got[0]["from"] == 0
                assert [i["tile"] for i in items] == [[2, 2], [3, 2], [4, 2]]
            async with s.get(f"{url}/api/layout") as r:
                lay = await r.json()
                assert lay["name"] == "lab" and lay["free_tiles"] == 55
            async with s.get(f"{url}/video/0.jpg") as r:
                data = await r.read()
                assert r.content_type == "image/jpeg" and data[:2] == b"\xff\xd8"
                back = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
                assert back.shape == (48, 64, 3) and back[15, 20, 2] > 200    # the red patch
            async with s.get(f"{url}/video/0.mjpeg") as r:
                assert r.headers["Content-Type"].startswith("multipart/x-mixed-replace")
                head = await asyncio.wait_for(r.content.readuntil(b"\r\n\r\n"), 5)
                assert b"Content-Type: image/jpeg" in head
                n = int(head.split(b"Content-Length: ")[1].split(b"\r\n")[0])
                part = await r.content.readexactly(n)
                assert part[:2] == b"\xff\xd8"
            async with s.get(f"{url}/video/5.jpg") as r:
                assert r.status == 404
            async with s.get(f"{url}/scanner") as r:
                page = await r.text()
                assert "scanner.js" in page and "http" not in page.replace("http-equiv", "")
            async with s.get(f"{url}/api/scanner") as r:
                j = await r.json()
                assert j["camera"]["0"]["frames"] == 1 and len(j["samples"]["0"]) == 3

    async def main():
        stopping = asyncio.Event()
        port = asyncio.get_running_loop().create_future()
        task = asyncio.create_task(ConsoleServer(core).run("127.0.0.1", 0, stopping, port.set_result))
        try:
            await body(f"http://127.0.0.1:{await port}")
        finally:
            stopping.set()
            await task
    asyncio.run(asyncio.wait_for(main(), 30))
    assert json.dumps(core.snapshot())                       # the snapshot stays JSON-ready


def test_release_means_stop_and_refusals_come_back_in_words(rig):
    core, bus, clock, cmds, pump = rig
    bus.publish("R0_RMMT_STATUS", status(0))
    pump()
    a = core.new_client("a", may_control=True)
    core.on_client_message(a, {"type": "take", "resource": "scanner:R0"})
    r = core.on_client_message(a, {"type": "rmmt", "robot": 0, "cmd": "forward"})
    assert r["ok"] and "waiting" in r["text"]
    # the daemon refuses it (no scan open): an event says so, with what to do next
    bus.publish("R0_RMMT_STATUS", status(0, last_reject_seq=r["seq"], cmds_rejected=1,
                                          last_reject_reason="no scan open: send CMD_START first"))
    pump()
    assert core.events[-1]["text"] == "R0 refused forward (from a #1): no scan open: press Start scan"
    # a command the daemon never answers
    r = core.on_client_message(a, {"type": "rmmt", "robot": 0, "cmd": "turn-left"})
    for _ in range(7):
        clock.advance(0.5)
        core.on_client_message(a, {"type": "hb"})
        core.tick_deadman()
    assert "no answer to turn-left" in core.events[-1]["text"]
    # release: the cart is stopped and its queue dropped, resent until done
    pump()
    n = len(cmds)
    assert core.on_client_message(a, {"type": "release", "resource": "scanner:R0"})["ok"]
    pump()
    assert [m.command for _, m in cmds[n:]] == [C.CMD_STOP]
    assert "release" in core.events[-1]["text"] and "stopping the cart" in core.events[-1]["text"]
    assert 0 in core.scanner.stops
