"""The web layer: aiohttp serving the pages and one WebSocket per page.

One asyncio loop does everything: the LCM file descriptor is a loop reader
(drained without blocking), snapshots, the dead-man check and the stop-all
repeat run on fixed-period timers (missed ticks are skipped, never bunched),
and each page has its own sender task with a latest-wins slot, so a slow page
gets fewer snapshots instead of a growing queue. The scanner carts' tile samples go
to each page in order as direct messages (never dropped: the localisation window
colours every tile scanned), and each robot's camera as an MJPEG stream.
"""
from __future__ import annotations

import asyncio
import json
import logging
from importlib import resources

from aiohttp import WSMsgType, web

log = logging.getLogger("host.console.server")

PAGES = {"/": "team.html", "/team": "team.html", "/scanner": "scanner.html"}
MAX_CLIENT_MESSAGE = 16 * 1024
SAMPLES_PER_MESSAGE = 200
MJPEG_BOUNDARY = "mrobotframe"
MJPEG_POLL_S = 0.05


def static_dir():
    return resources.files("host.console") / "static"


class PageConn:
    """One page's socket: direct replies in order, snapshots latest-wins."""

    def __init__(self, ws: web.WebSocketResponse):
        self.ws = ws
        self.direct: list[str] = []
        self.snapshot: str | None = None
        self.wake = asyncio.Event()
        self.dropped = 0
        self.sent = 0
        self.samples_sent: dict[int, int] = {}      # robot -> samples delivered

    def offer_snapshot(self, text: str):
        if self.snapshot is not None:
            self.dropped += 1
        self.snapshot = text
        self.wake.set()

    def send_direct(self, obj: dict):
        self.direct.append(json.dumps(obj, separators=(",", ":")))
        self.wake.set()

    async def run(self):
        try:
            while not self.ws.closed:
                await self.wake.wait()
                self.wake.clear()
                while self.direct:
                    await self.ws.send_str(self.direct.pop(0))
                if self.snapshot is not None:
                    text, self.snapshot = self.snapshot, None
                    await self.ws.send_str(text)
                    self.sent += 1
        except (ConnectionError, RuntimeError, asyncio.CancelledError):
            pass


async def every(period: float, fn, stopping: asyncio.Event):
    """Call ``fn()`` every ``period`` s on fixed deadlines until ``stopping`` is set."""
    loop = asyncio.get_running_loop()
    t = loop.time() + period
    while not stopping.is_set():
        delay = t - loop.time()
        if delay > 0:
            try:
                await asyncio.wait_for(stopping.wait(), delay)
                return
            except asyncio.TimeoutError:
                pass
        try:
            fn()
        except Exception:
            log.exception("periodic task %s failed", getattr(fn, "__name__", fn))
        t += period
        now = loop.time()
        if t <= now:                                  # fell behind: skip, keep the phase
            t += period * (int((now - t) / period) + 1)


class ConsoleServer:
    def __init__(self, core):
        self.core = core
        self.pages: dict[str, PageConn] = {}
        self.app = web.Application()
        self.app.router.add_get("/ws", self.ws_handler)
        self.app.router.add_get("/api/snapshot", self.api_snapshot)
        for path in PAGES:
            self.app.router.add_get(path, self.page)
        self.app.router.add_get("/api/layout", self.api_layout)
        self.app.router.add_get("/api/scanner", self.api_scanner)
        self.app.router.add_get(r"/video/{rid:\d+}.mjpeg", self.video_stream)
        self.app.router.add_get(r"/video/{rid:\d+}.jpg", self.video_frame)
        self.app.router.add_get("/static/{name}", self.static)
        self.app.router.add_get("/favicon.ico", self.no_icon)
        self.snapshots_built = 0
        self.stopping = None
        self.mjpeg_frames = 0

    # -- http --------------------------------------------------------------------
    async def page(self, request):
        return self._file(PAGES[request.path])

    async def static(self, request):
        return self._file(request.match_info["name"])

    def _file(self, name: str):
        if "/" in name or name.startswith("."):
            raise web.HTTPNotFound()
        f = static_dir() / name
        if not f.is_file():
            raise web.HTTPNotFound()
        ctype = {"html": "text/html", "js": "application/javascript",
                 "css": "text/css", "svg": "image/svg+xml"}.get(name.rsplit(".", 1)[-1],
                                                                "application/octet-stream")
        return web.Response(body=f.read_bytes(), content_type=ctype,
                            headers={"Cache-Control": "no-cache"})

    async def no_icon(self, request):
        return web.Response(status=204)

    async def api_snapshot(self, request):
        return web.json_response(self.core.snapshot())

    async def api_layout(self, request):
        lay = self.core.layout
        if lay is None:
            raise web.HTTPNotFound(text="the console runs without --layout")
        return web.json_response(lay.to_dict())

    async def api_scanner(self, request):
        """The carts (status, links, samples) and the camera frames, for scripts and tests."""
        view = self.core.scanner.view
        return web.json_response({"carts": self.core.scanner.snapshot(),
                                  "samples": {str(r): v for r, v in view.samples.items()},
                                  "camera": self.core.camera.snapshot()})

    async def video_frame(self, request):
        f = self.core.camera.latest(int(request.match_info["rid"]))
        if f is None:
            raise web.HTTPNotFound(text="no frame from this robot's camera yet")
        return web.Response(body=f["jpeg"], content_type="image/jpeg",
                            headers={"Cache-Control": "no-cache"})

    async def video_stream(self, request):
        """``multipart/x-mixed-replace``: every new frame of the robot's camera."""
        rid = int(request.match_info["rid"])
        if self.core.camera.latest(rid) is None:          # nothing to stream: say so, do not hang
            raise web.HTTPNotFound(text="no frame from this robot's camera yet")
        resp = web.StreamResponse(headers={
            "Content-Type": f"multipart/x-mixed-replace; boundary={MJPEG_BOUNDARY}",
            "Cache-Control": "no-cache"})
        await resp.prepare(request)
        last = None
        try:
            while self.stopping is None or not self.stopping.is_set():
                f = self.core.camera.latest(rid)
                if f is not None and f["n"] != last:
                    last = f["n"]
                    head = (f"--{MJPEG_BOUNDARY}\r\nContent-Type: image/jpeg\r\n"
                            f"Content-Length: {len(f['jpeg'])}\r\n\r\n").encode()
                    await resp.write(head + f["jpeg"] + b"\r\n")
                    self.mjpeg_frames += 1
                await asyncio.sleep(MJPEG_POLL_S)
        except (ConnectionError, RuntimeError, asyncio.CancelledError):
            pass
        return resp

    # -- websocket -----------------------------------------------------------------
    async def ws_handler(self, request):
        ws = web.WebSocketResponse(max_msg_size=MAX_CLIENT_MESSAGE)
        await ws.prepare(request)
        cid = self.core.new_client(request.remote or "page")
        conn = self.pages[cid] = PageConn(ws)
        sender = asyncio.create_task(conn.run())
        conn.send_direct(self.core.welcome(cid))
        try:
            async for msg in ws:
                if msg.type == WSMsgType.TEXT:
                    try:
                        data = json.loads(msg.data)
                    except ValueError:
                        data = None
                    reply = self.core.on_client_message(cid, data)
                    if reply is not None:
                        conn.send_direct(reply)
                elif msg.type in (WSMsgType.ERROR, WSMsgType.CLOSE):
                    break
                else:                                         # binary: not part of the protocol
                    conn.send_direct(self.core.on_client_message(cid, None))
        finally:
            self.pages.pop(cid, None)
            self.core.client_gone(cid)
            sender.cancel()
        return ws

    # -- periodic ------------------------------------------------------------------
    def broadcast(self):
        if not self.pages:
            return
        text = json.dumps(self.core.snapshot(), separators=(",", ":"))
        self.snapshots_built += 1
        samples = self.core.scanner.view.samples
        for conn in list(self.pages.values()):
            for rid, items in samples.items():
                n = conn.samples_sent.get(rid, 0)
                while n < len(items):
                    part = items[n:n + SAMPLES_PER_MESSAGE]
                    conn.send_direct({"type": "samples", "robot": rid, "from": n, "items": part})
                    n += len(part)
                conn.samples_sent[rid] = n
            conn.offer_snapshot(text)

    async def run(self, host: str, port: int, stopping: asyncio.Event, ready=None):
        """Serve until ``stopping`` is set. ``ready(port)`` is called once listening."""
        core = self.core
        self.stopping = stopping
        loop = asyncio.get_running_loop()
        fd = core.bus.fileno()
        loop.add_reader(fd, core.bus.drain, 0.0)
        runner = web.AppRunner(self.app, handle_signals=False, access_log=None)
        await runner.setup()
        site = web.TCPSite(runner, host, port, reuse_address=True)
        try:
            await site.start()
        except OSError:
            loop.remove_reader(fd)
            await runner.cleanup()
            raise
        bound = site._server.sockets[0].getsockname()[1] if site._server else port
        if ready:
            ready(bound)
        s = core.settings
        tasks = [asyncio.create_task(every(1.0 / s.snapshot_hz, self.broadcast, stopping)),
                 asyncio.create_task(every(0.1, core.tick_deadman, stopping)),
                 asyncio.create_task(every(1.0 / s.stop_repeat_hz, core.tick_stop, stopping))]
        try:
            await stopping.wait()
        finally:
            for t in tasks:
                t.cancel()
            loop.remove_reader(fd)
            for conn in list(self.pages.values()):
                await conn.ws.close()
            await runner.cleanup()
