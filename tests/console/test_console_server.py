"""The web layer over real sockets: aiohttp's own client talks to the server on
127.0.0.1 (port 0), LCM is memq://. Checks the protocol, the dead-man over a
real socket, bad input, and that the pages need nothing from the internet."""
import asyncio
import re
import time

import aiohttp
import lcm

import lcmtypes
from host.console.core import ConsoleCore, Settings
from host.console.server import ConsoleServer, static_dir
from mrobot_common.daemon import Clock
from mrobot_common.lcmbus import Bus


def serve(body, settings=None):
    """Run ``await body(base_url, core, stops)`` against a live server."""
    lc = lcm.LCM("memq://")
    clock = Clock()
    bus = Bus(lc, clock.monotonic, clock.utime)
    core = ConsoleCore(bus, clock, settings or Settings(heartbeat_timeout_s=0.5))
    stops = []
    lc.subscribe("^R[0-9]+_MOTION_CMD$",
                 lambda ch, d: stops.append((ch, lcmtypes.motion_cmd_t.decode(d).mode)))

    async def main():
        stopping = asyncio.Event()
        port = asyncio.get_running_loop().create_future()
        task = asyncio.create_task(ConsoleServer(core).run("127.0.0.1", 0, stopping,
                                                           port.set_result))
        try:
            await body(f"http://127.0.0.1:{await port}", core, stops, bus)
        finally:
            stopping.set()
            await task
    asyncio.run(asyncio.wait_for(main(), 30))


async def until(pred, timeout=5.0):
    t = time.monotonic() + timeout
    while time.monotonic() < t:
        if pred():
            return True
        await asyncio.sleep(0.02)
    return False


async def next_of(ws, kind):
    while True:
        m = await asyncio.wait_for(ws.receive_json(), 5)
        if m["type"] == kind:
            return m


def test_pages_and_static_files_are_served_from_the_package():
    async def body(url, core, stops, bus):
        async with aiohttp.ClientSession() as s:
            for path in ("/", "/team", "/static/team.js", "/static/console.css"):
                async with s.get(url + path) as r:
                    assert r.status == 200, path
            for page in ("/team", "/scanner"):          # every script and sheet a page loads
                async with s.get(url + page) as r:
                    refs = re.findall(r'(?:src|href)="(/static/[^"]+)"', await r.text())
                assert "/static/common.js" in refs and len(refs) >= 3, (page, refs)
                for path in refs:
                    async with s.get(url + path) as r:
                        assert r.status == 200, (page, path)
            for path in ("/static/nope.js", "/static/..%2fcore.py", "/static/.hidden"):
                async with s.get(url + path) as r:
                    assert r.status == 404, path
            async with s.get(url + "/api/snapshot") as r:
                assert (await r.json())["type"] == "snapshot"
    serve(body)


def test_static_files_load_nothing_from_outside():
    for f in static_dir().iterdir():
        text = f.read_text()
        assert not re.search(r"(src|href)\s*=\s*[\"'](https?:)?//", text), f.name
        assert "cdn" not in text.lower(), f.name


def test_snapshots_reach_the_page_with_the_robots_heard():
    async def body(url, core, stops, bus):
        m = lcmtypes.robot_state_t()
        m.robot_id, m.x_m = 4, 1.25
        bus.publish("R4_STATE", m)
        async with aiohttp.ClientSession() as s, s.ws_connect(url + "/ws") as ws:
            w = await next_of(ws, "welcome")
            assert w["heartbeat_s"] < w["timeout_s"]
            snap = await next_of(ws, "snapshot")
            assert [r["id"] for r in snap["robots"]] == [4]
            assert snap["robots"][0]["odo"][0] == 1.25
    serve(body)


def test_dead_man_over_a_real_socket_heartbeat_then_silence():
    async def body(url, core, stops, bus):
        async with aiohttp.ClientSession() as s, s.ws_connect(url + "/ws") as a, \
                s.ws_connect(url + "/ws") as b:
            bus.publish("R0_STATE", lcmtypes.robot_state_t())
            await a.send_json({"type": "take", "resource": "team"})
            assert (await next_of(a, "reply"))["ok"]
            await b.send_json({"type": "take", "resource": "team"})
            assert not (await next_of(b, "reply"))["ok"]
            for _ in range(8):                     # 0.8 s of heartbeats: control kept
                await a.send_json({"type": "hb"})
                await asyncio.sleep(0.1)
            assert not core.stop["engaged"]
            # a goes silent with its socket open (a frozen page)
            assert await until(lambda: core.stop["engaged"], 3.0)
            assert "heartbeat" in core.stop["by"]
            assert await until(lambda: ("R0_MOTION_CMD", 4) in stops)
            while True:                            # b watches it happen
                snap = await next_of(b, "snapshot")
                if snap["stop_all"]["engaged"]:
                    break
            assert snap["control"] == {} and "dead-man" in snap["events"][-1]["text"]
    serve(body)


def test_dead_man_when_the_socket_closes_and_bad_frames_are_answered():
    async def body(url, core, stops, bus):
        m = lcmtypes.robot_state_t()
        m.robot_id = 3
        bus.publish("R3_STATE", m)
        async with aiohttp.ClientSession() as s:
            async with s.ws_connect(url + "/ws") as ws:
                await ws.send_str("{not json")
                r = await next_of(ws, "reply")
                assert not r["ok"] and "malformed" in r["text"]
                await ws.send_bytes(b"\x00\x01")
                assert not (await next_of(ws, "reply"))["ok"]
                await ws.send_json({"type": "take", "resource": "team"})
                assert (await next_of(ws, "reply"))["ok"]
            assert await until(lambda: core.stop["engaged"], 3.0)
            assert "closed" in core.stop["by"]
            assert await until(lambda: ("R3_MOTION_CMD", 4) in stops)
            assert core.bad_client_messages == 2
    serve(body)
