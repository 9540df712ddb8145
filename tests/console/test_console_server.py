"""The web layer over real sockets: aiohttp's own client talks to the server on
127.0.0.1 (port 0), LCM is memq://. Checks the protocol, the dead-man over a
real socket, bad input, the Origin check and the token, HTTPS, and that the pages need
nothing from the internet."""
import asyncio
import re
import ssl
import subprocess
import time

import aiohttp
import lcm

import lcmtypes
from host.console.access import Access
from host.console.core import ConsoleCore, Settings
from host.console.server import ConsoleServer, static_dir
from mrobot_common.daemon import Clock
from mrobot_common.lcmbus import Bus


TOKEN = "server-test-token-0123456789"


def serve(body, settings=None, ssl_context=None):
    """Run ``await body(base_url, core, stops, bus)`` against a live server (control token
    :data:`TOKEN`)."""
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
        server = ConsoleServer(core, Access(TOKEN, tls=ssl_context is not None), ssl_context)
        task = asyncio.create_task(server.run("127.0.0.1", 0, stopping, port.set_result))
        scheme = "https" if ssl_context else "http"
        try:
            await body(f"{scheme}://127.0.0.1:{await port}", core, stops, bus)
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
        async with aiohttp.ClientSession() as s, s.ws_connect(url + "/ws?token=" + TOKEN) as a, \
                s.ws_connect(url + "/ws?token=" + TOKEN) as b:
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
            async with s.ws_connect(url + "/ws?token=" + TOKEN) as ws:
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


def test_a_websocket_from_another_origin_is_refused():
    async def body(url, core, stops, bus):
        port = url.rsplit(":", 1)[1]
        async with aiohttp.ClientSession() as s:
            for origin in (f"http://127.0.0.1:{int(port) + 1}", "http://evil.example",
                           f"https://127.0.0.1:{port}"):
                try:
                    async with s.ws_connect(f"{url}/ws?token={TOKEN}",
                                            headers={"Origin": origin}):
                        raise AssertionError(f"{origin} was let in")
                except aiohttp.WSServerHandshakeError as e:
                    assert e.status == 403, origin
            # DNS rebinding: Origin and Host agree, but the name is not this machine's
            try:
                async with s.ws_connect(f"{url}/ws", headers={
                        "Origin": f"http://rebind.example:{port}", "Host": f"rebind.example:{port}"}):
                    raise AssertionError("a rebound name was let in")
            except aiohttp.WSServerHandshakeError as e:
                assert e.status == 403
            # a request other than GET from another origin
            async with s.post(f"{url}/api/snapshot", headers={"Origin": "http://evil.example"}) as r:
                assert r.status == 403
            # the console's own origin is let in
            async with s.ws_connect(f"{url}/ws?token={TOKEN}",
                                    headers={"Origin": f"http://127.0.0.1:{port}"}) as ws:
                assert (await next_of(ws, "welcome"))["may_control"] is True
        assert core.arbiter.holders == {} and not stops
    serve(body)


def test_the_token_is_exchanged_for_an_http_only_cookie_and_a_wrong_one_refused():
    async def body(url, core, stops, bus):
        bus.publish("R2_STATE", lcmtypes.robot_state_t())
        async with aiohttp.ClientSession(cookie_jar=aiohttp.CookieJar(unsafe=True)) as s:
            async with s.get(f"{url}/team?token=nope-nope-nope-nope", allow_redirects=False) as r:
                assert r.status == 403 and "Wrong token" in await r.text()
                assert not r.cookies
            async with s.ws_connect(url + "/ws") as ws:                # no token: watching
                assert (await next_of(ws, "welcome"))["may_control"] is False
                await ws.send_json({"type": "stop_all"})
                r = await next_of(ws, "reply")
                assert not r["ok"] and "token" in r["text"] and r["reason"] == "no token"
            async with s.get(f"{url}/team?token={TOKEN}", allow_redirects=False) as r:
                assert r.status == 303 and r.headers["Location"] == "/team"
                head = r.headers["Set-Cookie"]
                assert "HttpOnly" in head and "SameSite=Strict" in head
            async with s.ws_connect(url + "/ws") as ws:                # the cookie: control
                assert (await next_of(ws, "welcome"))["may_control"] is True
                await ws.send_json({"type": "stop_all"})
                assert (await next_of(ws, "reply"))["ok"]
        assert core.stop["engaged"] and core.rejects["no token"] == 1
    serve(body)


def test_every_bad_message_is_refused_with_a_reason_and_counted():
    async def body(url, core, stops, bus):
        bus.publish("R0_STATE", lcmtypes.robot_state_t())
        bad = ['{"type": "take", "resource": NaN}', '{"type": "rmmt", "robot": 1e999, "cmd": "f"}',
               '{"type": "rmmt", "robot": true, "cmd": "forward"}',
               '{"type": "rmmt", "robot": 0.0, "cmd": "forward"}',
               '{"type": "rmmt", "robot": -1, "cmd": "forward"}',
               '{"type": "rmmt", "robot": 0, "cmd": "self-destruct"}',
               '{"type": "stop_all", "speed": 3}', '{"type": "launch"}', '[1, 2]',
               '{"type": "autoscan", "robot": 0, "action": "go"}',
               '{"type": "take", "resource": "team\u0000"}',
               '{"type": "rmmt", "robot": 0, "cmd": "start", "argument": "x\u0007y"}']
        async with aiohttp.ClientSession() as s, s.ws_connect(url + "/ws?token=" + TOKEN) as ws:
            for text in bad:
                await ws.send_str(text)
                r = await next_of(ws, "reply")
                assert not r["ok"] and r["text"] and r["reason"], (text, r)
        assert core.bad_client_messages == len(bad) and sum(core.rejects.values()) == len(bad)
        assert core.snapshot()["rejects"] == dict(core.rejects)
        assert not stops and core.arbiter.holders == {} and not core.stop["engaged"]
    serve(body)


def test_https_with_a_certificate(tmp_path):
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt",
                    "ec_paramgen_curve:prime256v1", "-nodes", "-days", "1", "-subj", "/CN=localhost",
                    "-addext", "subjectAltName=IP:127.0.0.1", "-keyout", str(key), "-out", str(cert)],
                   check=True, capture_output=True)
    ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    ctx.load_cert_chain(cert, key)
    client = ssl.create_default_context(cafile=str(cert))

    async def body(url, core, stops, bus):
        assert url.startswith("https://")
        async with aiohttp.ClientSession() as s:
            async with s.get(f"{url}/team?token={TOKEN}", allow_redirects=False, ssl=client) as r:
                assert r.status == 303 and "Secure" in r.headers["Set-Cookie"]
            async with s.ws_connect(url.replace("https", "wss") + "/ws?token=" + TOKEN,
                                    ssl=client, headers={"Origin": url}) as ws:
                assert (await next_of(ws, "welcome"))["may_control"] is True
            try:                                                   # plain HTTP is not served
                async with s.get(url.replace("https", "http") + "/team") as r:
                    raise AssertionError(f"plain HTTP answered {r.status}")
            except aiohttp.ClientError:
                pass
    serve(body, ssl_context=ctx)


def test_a_session_survives_a_restart_with_the_same_token_only():
    sid = Access(TOKEN).new_session()
    assert Access(TOKEN).session_ok(sid)                       # a restarted console
    assert not Access("another-token-0123456789").session_ok(sid)
    nonce, mac = sid.split(".")
    assert not Access(TOKEN).session_ok(nonce + "x." + mac)
    assert not Access(TOKEN).session_ok(mac) and not Access("").session_ok(sid)
